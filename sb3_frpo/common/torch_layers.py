"""
The critics of FRPO and OfflineFRPO and the batched layers they are built from.

Every critic answers the same questions, whatever the action space, so the algorithms never test which kind they
hold:

- :meth:`q_values` ``(obs, actions) -> (B, n_critics)``: each critic's ``Q(s, a)`` at the given actions (Eq. 34's
  regression, Eq. 32's ``min_i Q̂_i(s, a)``);
- :meth:`candidate_q_values` ``(obs, candidates) -> (B, N, n_critics)``: ``Q(s, a_i)`` at the N candidate actions of
  each state that the actor proposes (:meth:`~sb3_frpo.common.policies.GaussianActor.candidates`): N sampled actions
  for Box actions, every action for Discrete ones.

The twin critics are one batched MLP (:class:`BatchedMLP`: one ``baddbmm`` per layer for all of them), each member
initialized as ``nn.Linear`` layers would be: the arithmetic of ``n_critics`` separate MLPs.
"""

from __future__ import annotations

import itertools
from typing import Any, NamedTuple, cast

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.policies import BaseModel, ContinuousCritic
from stable_baselines3.common.preprocessing import get_action_dim
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor, create_mlp
from stable_baselines3.common.type_aliases import PyTorchObs
from torch import nn

__all__ = [
    "BatchedLayerNorm",
    "BatchedLinear",
    "BatchedMLP",
    "Candidates",
    "Float32OutputSequential",
    "FusedContinuousCritic",
    "FusedDiscreteCritic",
    "NormalizedExtractor",
    "ObservationNormalizer",
    "SB3ContinuousCritic",
    "float32_output",
]


def float32_output(layer: nn.Module, h: th.Tensor) -> th.Tensor:
    """
    ``layer(h)`` computed in float32, outside any ``torch.autocast``: the output layers of Q, V and the
    actor's mean run here, so that under ``precision="bf16"`` only the hidden layers' products are bfloat16. An
    output computed in bfloat16 keeps 8 significant bits: at Q ≈ 300 its spacing is 2, coarser than the advantage and
    the differences between sampled actions (0.1-1) that the policy step acts on. ``h`` (bfloat16 out of a hidden
    layer) is cast up first; without autocast this is ``layer(h)`` with the same arithmetic.
    """
    if not th.is_autocast_enabled(h.device.type):  # nothing to leave (entering a context costs more than the layer)
        return layer(h.float())
    with th.autocast(h.device.type, enabled=False):
        return layer(h.float())


class Float32OutputSequential(nn.Sequential):
    """
    An ``nn.Sequential`` whose last module runs in float32 outside autocast (:func:`float32_output`); the others as
    ``nn.Sequential`` runs them. The same children, so the same state dict as the ``nn.Sequential`` it replaces.
    """

    def forward(self, x: th.Tensor) -> th.Tensor:
        *hidden, last = self
        for module in hidden:
            x = module(x)
        return float32_output(last, x)


class Candidates(NamedTuple):
    """
    The actions of the per-state policy step at each state, from the current policy π_k (the actor's
    ``candidates``): ``B`` states, ``N`` actions each.
    """

    #: ``log π_θ(a_i|s)``, ``(B, N)``, with gradient (θ = θ_k at this step: π_θ and π_k coincide in value)
    log_prob: th.Tensor
    #: ``π_k(a_i|s)`` when the candidates are every action of a Discrete space, ``(B, N)``; ``None`` for N samples
    #: (each then weighs 1/N)
    probs: th.Tensor | None
    #: the sampled actions, ``(B, N, d)``, as drawn (unclipped); ``None`` for every action of a Discrete space
    actions: th.Tensor | None
    #: a Gaussian's μ_θ(s), ``(B, d)``, with gradient (for the mean's trust region); None otherwise
    mean: th.Tensor | None = None
    #: the mean and log σ of the policy the actions were drawn from (π̂ where there is a target policy, else π_k)
    prior_mean: th.Tensor | None = None
    prior_log_std: th.Tensor | None = None


class BatchedLinear(nn.Module):
    """
    ``n`` independent linear layers applied to ``n`` stacked inputs in one ``baddbmm``; member ``i`` is initialized
    exactly as ``nn.Linear(in_features, out_features)`` would be.

    :param n: number of members
    :param in_features: input size
    :param out_features: output size
    """

    def __init__(self, n: int, in_features: int, out_features: int):
        super().__init__()
        self.n, self.in_features, self.out_features = n, in_features, out_features
        weights, biases = [], []
        for _ in range(n):
            layer = nn.Linear(in_features, out_features)
            weights.append(layer.weight.detach().t())
            biases.append(layer.bias.detach().unsqueeze(0))
        self.weight = nn.Parameter(th.stack(weights).contiguous())  # (n, in, out)
        self.bias = nn.Parameter(th.stack(biases).contiguous())  # (n, 1, out)

    def forward(self, x: th.Tensor) -> th.Tensor:
        """:param x: ``(n, B, in)``  :return: ``(n, B, out)``"""
        return th.baddbmm(self.bias, x, self.weight)

    def extra_repr(self) -> str:
        return f"n={self.n}, in_features={self.in_features}, out_features={self.out_features}"


class BatchedLayerNorm(nn.Module):
    """
    ``n`` independent ``nn.LayerNorm(dim)`` on ``n`` stacked inputs: each member normalized over its last axis, with
    its own gain and bias (initialized at 1 and 0, as ``nn.LayerNorm``).

    :param n: number of members
    :param dim: the normalized size
    :param eps: as ``nn.LayerNorm``
    """

    def __init__(self, n: int, dim: int, eps: float = 1e-5):
        super().__init__()
        self.n, self.dim, self.eps = n, dim, eps
        self.weight = nn.Parameter(th.ones(n, 1, dim))
        self.bias = nn.Parameter(th.zeros(n, 1, dim))

    def forward(self, x: th.Tensor) -> th.Tensor:
        """:param x: ``(n, B, dim)``  :return: ``(n, B, dim)``"""
        return th.nn.functional.layer_norm(x, (self.dim,), eps=self.eps) * self.weight + self.bias

    def extra_repr(self) -> str:
        return f"n={self.n}, dim={self.dim}, eps={self.eps}"


class BatchedMLP(BaseModel):
    """
    The base of the fused critics: ``n_critics`` MLPs of the same shape over the features extractor's output, as
    one stack of :class:`BatchedLinear` layers (``self.layers``) with ``activation_fn`` between them. A subclass says
    what the MLPs take and give (:meth:`mlp_sizes`).

    :param observation_space: Observation space
    :param action_space: Action space
    :param net_arch: hidden layer sizes
    :param features_extractor: Network to extract features
    :param features_dim: Number of features
    :param activation_fn: Activation function
    :param normalize_images: Whether to normalize images or not, dividing by 255.0
    :param n_critics: Number of critic networks
    :param share_features_extractor: the features extractor is the actor's: the critic loss does not train it (as
        SB3's ContinuousCritic)
    :param layer_norm: a LayerNorm after each hidden layer, before its activation (RLPD's critic; ours to offer,
        ``policy_kwargs=dict(critic_layer_norm=True)``)
    """

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        net_arch: list[int],
        features_extractor: BaseFeaturesExtractor,
        features_dim: int,
        activation_fn: type[nn.Module] = nn.ReLU,
        normalize_images: bool = True,
        n_critics: int = 2,
        share_features_extractor: bool = False,
        layer_norm: bool = False,
        output_scale: float | None = None,
    ):
        super().__init__(
            observation_space, action_space, features_extractor=features_extractor, normalize_images=normalize_images
        )
        self.output_scale = output_scale  # Q = output_scale · MLP (AWR's value units, FRPOPolicy's value_output_scale)
        self.share_features_extractor = share_features_extractor
        self.n_critics = n_critics
        input_dim, output_dim = self.mlp_sizes(features_dim, action_space)
        sizes = [input_dim, *net_arch, output_dim]
        self.layers = nn.ModuleList(BatchedLinear(n_critics, a, b) for a, b in itertools.pairwise(sizes))
        self.activation = activation_fn()
        self.layer_norm = layer_norm
        if layer_norm:  # only then: the state dict of a critic without it is as it always was
            self.norms = nn.ModuleList(BatchedLayerNorm(n_critics, size) for size in net_arch)

    @staticmethod
    def mlp_sizes(features_dim: int, action_space: spaces.Space) -> tuple[int, int]:
        """The MLPs' input and output sizes."""
        raise NotImplementedError

    def features(self, obs: PyTorchObs) -> th.Tensor:
        """The features of ``obs`` (no gradient into a shared extractor)."""
        assert self.features_extractor is not None
        with th.set_grad_enabled(th.is_grad_enabled() and not self.share_features_extractor):
            return self.extract_features(obs, self.features_extractor)

    def mlp(self, x: th.Tensor) -> th.Tensor:
        """:param x: the input of every member, ``(B, input_dim)``  :return: ``(n_critics, B, output_dim)``"""
        h = x.unsqueeze(0).expand(self.n_critics, *x.shape)
        *hidden, output = self.layers
        for i, layer in enumerate(hidden):
            h = layer(h)
            if self.layer_norm:
                h = self.norms[i](h)
            h = self.activation(h)
        out = float32_output(output, h)  # float32 under bf16 autocast too
        return out if self.output_scale is None else out * self.output_scale


class FusedContinuousCritic(BatchedMLP):
    """
    ``n_critics`` Q networks on Box actions evaluated as one batched MLP over features and action, a drop-in for
    SB3's :class:`~stable_baselines3.common.policies.ContinuousCritic`: ``forward`` returns a tuple of ``(B, 1)``
    tensors, :meth:`q_values` the ``(B, n_critics)`` matrix without splitting it. Arguments as :class:`BatchedMLP`.
    """

    @staticmethod
    def mlp_sizes(features_dim: int, action_space: spaces.Space) -> tuple[int, int]:
        return features_dim + get_action_dim(action_space), 1

    def q_values(self, obs: PyTorchObs, actions: th.Tensor) -> th.Tensor:
        """:return: every critic's ``Q(s, a)``, shape ``(B, n_critics)``"""
        return self.q_values_of_input(th.cat([self.features(obs), actions], dim=1))

    def q_values_of_input(self, x: th.Tensor) -> th.Tensor:
        """:param x: features and actions, concatenated, ``(B, F + d)``  :return: ``(B, n_critics)``"""
        return self.mlp(x).squeeze(-1).t()

    def candidate_q_values(self, obs: PyTorchObs, candidates: Candidates) -> th.Tensor:
        """
        ``Q(s, a_i)`` of the N sampled actions of each state, clipped to ``[-1, 1]`` as the env sees them, each
        state's features extracted once: shape ``(B, N, n_critics)``.
        """
        assert candidates.actions is not None
        actions = candidates.actions.clamp(-1.0, 1.0)
        b, n = actions.shape[:2]
        x = th.cat([self.features(obs).repeat_interleave(n, dim=0), actions.reshape(b * n, -1)], dim=1)
        return self.q_values_of_input(x).reshape(b, n, -1)

    def forward(self, obs: PyTorchObs, actions: th.Tensor) -> tuple[th.Tensor, ...]:
        return tuple(self.q_values(obs, actions).split(1, dim=1))

    def q1_forward(self, obs: PyTorchObs, actions: th.Tensor) -> th.Tensor:
        return self.q_values(obs, actions)[:, :1]


class FusedDiscreteCritic(BatchedMLP):
    """
    ``n_critics`` Q networks over a Discrete action space, each with one output per action (``Q(s, ·)``), evaluated
    as one batched MLP. Arguments as :class:`BatchedMLP`.
    """

    @staticmethod
    def mlp_sizes(features_dim: int, action_space: spaces.Space) -> tuple[int, int]:
        assert isinstance(action_space, spaces.Discrete)
        return features_dim, int(action_space.n)

    def q_all(self, obs: PyTorchObs) -> th.Tensor:
        """:return: every critic's ``Q(s, a)`` for every action, shape ``(B, n_critics, n_actions)``"""
        return self.mlp(self.features(obs)).transpose(0, 1)

    def q_values(self, obs: PyTorchObs, actions: th.Tensor) -> th.Tensor:
        """:param actions: indices ``(B, 1)``  :return: every critic's ``Q(s, a)``, shape ``(B, n_critics)``"""
        q = self.q_all(obs)
        return q.gather(2, actions.long().reshape(-1, 1, 1).expand(-1, self.n_critics, 1)).squeeze(-1)

    def candidate_q_values(self, obs: PyTorchObs, candidates: Candidates) -> th.Tensor:
        """``Q(s, a)`` of every action (the candidates of a Discrete space): shape ``(B, n_actions, n_critics)``."""
        return self.q_all(obs).transpose(1, 2)

    def forward(self, obs: PyTorchObs, actions: th.Tensor) -> tuple[th.Tensor, ...]:
        return tuple(self.q_values(obs, actions).split(1, dim=1))


class SB3ContinuousCritic(ContinuousCritic):
    """
    SB3's :class:`~stable_baselines3.common.policies.ContinuousCritic` (``policy_kwargs=dict(fused_critic=False)``:
    one MLP per critic, the same parameters and state dict), with the critics' common questions; ``layer_norm``
    rebuilds each MLP with a LayerNorm after each hidden layer (SB3's ``create_mlp(post_linear_modules=...)``).
    Each MLP's output layer runs in float32 under bf16 autocast (:class:`Float32OutputSequential`).
    """

    def __init__(self, layer_norm: bool = False, output_scale: float | None = None, **kwargs: Any):  # SB3's, by keyword
        super().__init__(**kwargs)
        self.layer_norm = layer_norm
        self.output_scale = output_scale  # Q = output_scale · MLP (AWR's value units)
        if layer_norm:
            input_dim = kwargs["features_dim"] + get_action_dim(self.action_space)
            activation_fn = kwargs.get("activation_fn", nn.ReLU)
            layers = [
                create_mlp(input_dim, 1, kwargs["net_arch"], activation_fn, post_linear_modules=[nn.LayerNorm])
                for _ in range(self.n_critics)
            ]
        else:  # SB3's own layers, as it initialized them
            layers = [list(cast(nn.Sequential, q_net)) for q_net in self.q_networks]
        self.q_networks = []
        for idx, modules in enumerate(layers):
            q_net = Float32OutputSequential(*modules)  # the same children: the same state dict
            self.add_module(f"qf{idx}", q_net)
            self.q_networks.append(q_net)

    def forward(self, obs: PyTorchObs, actions: th.Tensor) -> tuple[th.Tensor, ...]:
        q = super().forward(obs, actions)  # type: ignore[arg-type]  # SB3 annotates a Tensor; Dict observations work
        return q if self.output_scale is None else tuple(v * self.output_scale for v in q)

    def q_values(self, obs: PyTorchObs, actions: th.Tensor) -> th.Tensor:
        """:return: every critic's ``Q(s, a)``, shape ``(B, n_critics)``"""
        return th.cat(self(obs, actions), dim=1)

    def candidate_q_values(self, obs: PyTorchObs, candidates: Candidates) -> th.Tensor:
        """``Q(s, a_i)`` of the N sampled actions (clipped to ``[-1, 1]``), shape ``(B, N, n_critics)``."""
        assert candidates.actions is not None
        actions = candidates.actions.clamp(-1.0, 1.0)
        b, n = actions.shape[:2]
        features = self.extract_features(obs, self.features_extractor)
        x = th.cat([features.repeat_interleave(n, dim=0), actions.reshape(b * n, -1)], dim=1)
        q = th.cat([q_net(x) for q_net in self.q_networks], dim=1).reshape(b, n, -1)
        return q if self.output_scale is None else q * self.output_scale


class ObservationNormalizer(nn.Module):
    """
    AWR's state normalizer (xbpeng/awr, ``util/normalizer.py``; ``learning/rl_agent.py``: ``_build_normalizer_state``,
    ``_record_normalizers``, ``_update_normalizers``): ``(s − mean)/std`` with the mean and std of every observation
    recorded so far (count-weighted, not a moving average), the std floored at ``eps``; :meth:`record` collects the
    observations of the data as they come and :meth:`update` folds them in once per iteration; a batch is recorded
    whole while fewer than ``samples`` observations have been (AWR records whole paths), and the statistics are frozen
    from then on. Starts at mean 0, std 1 (AWR's, for an
    unbounded observation space). Its statistics are buffers: saved with the model.

    :param shape: the observation's shape
    :param samples: observations recorded before the statistics freeze (AWR: 300k on MuJoCo)
    :param eps: the floor on the std (AWR's 0.01)
    """

    mean: th.Tensor
    mean_sq: th.Tensor
    std: th.Tensor
    count: th.Tensor
    recorded: th.Tensor
    new_count: th.Tensor
    new_sum: th.Tensor
    new_sum_sq: th.Tensor

    def __init__(self, shape: tuple[int, ...], samples: int = 300_000, eps: float = 0.01):
        super().__init__()
        if type(samples) is not int or samples < 1:
            raise ValueError(f"normalizer_samples must be a positive integer, got {samples!r}")
        self.samples, self.eps = samples, float(eps)
        f64 = th.float64
        self.register_buffer("mean", th.zeros(shape, dtype=f64))
        self.register_buffer("mean_sq", th.ones(shape, dtype=f64))
        self.register_buffer("std", th.ones(shape, dtype=f64))
        for name in ("count", "recorded", "new_count"):
            self.register_buffer(name, th.zeros((), dtype=f64))
        self.register_buffer("new_sum", th.zeros(shape, dtype=f64))
        self.register_buffer("new_sum_sq", th.zeros(shape, dtype=f64))

    def record(self, observations: Any) -> None:
        """Collect a batch of observations ``(N, *shape)`` (nothing once ``samples`` have been recorded)."""
        pending = self.__dict__.get("_pending")
        if pending is None:  # (count, sum, sum of squares) since the last flush, kept in numpy: one env step is cheap
            if float(self.recorded) >= self.samples:
                return
            pending = self.__dict__["_pending"] = [0, 0.0, 0.0]
        elif float(self.recorded) + pending[0] >= self.samples:
            return
        x = np.asarray(observations, dtype=np.float64).reshape(-1, *self.mean.shape)
        pending[0] += x.shape[0]
        pending[1] = pending[1] + x.sum(0)
        pending[2] = pending[2] + np.square(x).sum(0)

    def _flush(self) -> None:
        """Add the observations recorded since the last flush to the statistics' buffers (``new_*``, ``recorded``)."""
        pending = self.__dict__.pop("_pending", None)
        if pending is None or pending[0] == 0:
            return
        to = th.as_tensor
        self.new_count += pending[0]
        self.recorded += pending[0]
        self.new_sum += to(np.asarray(pending[1], dtype=np.float64).reshape(self.mean.shape), device=self.mean.device)
        self.new_sum_sq += to(np.asarray(pending[2], dtype=np.float64).reshape(self.mean.shape), device=self.mean.device)

    def _save_to_state_dict(self, destination: Any, prefix: str, keep_vars: bool) -> None:
        self._flush()  # a model saved between two updates keeps what was recorded
        super()._save_to_state_dict(destination, prefix, keep_vars)

    def _load_from_state_dict(self, *args: Any, **kwargs: Any) -> None:
        self.__dict__.pop("_pending", None)  # the file's statistics replace what this one recorded
        super()._load_from_state_dict(*args, **kwargs)

    def update(self) -> None:
        """Fold the recorded observations into the mean and std (AWR's ``Normalizer.update``)."""
        self._flush()
        if float(self.new_count) == 0:
            return
        total = self.count + self.new_count
        w_old, w_new = self.count / total, self.new_count / total
        self.mean.copy_(w_old * self.mean + w_new * self.new_sum / self.new_count)
        self.mean_sq.copy_(w_old * self.mean_sq + w_new * self.new_sum_sq / self.new_count)
        self.count.copy_(total)
        self.std.copy_(th.sqrt(th.clamp(self.mean_sq - self.mean.pow(2), min=0.0)).clamp(min=self.eps))
        self.new_count.zero_()
        self.new_sum.zero_()
        self.new_sum_sq.zero_()

    def forward(self, observations: th.Tensor) -> th.Tensor:
        mean, std = self._statistics(observations.dtype)
        return (observations - mean) / std

    def _statistics(self, dtype: th.dtype) -> tuple[th.Tensor, th.Tensor]:
        """The mean and std in ``dtype``, converted once for each value they take (they change at :meth:`update`)."""
        key = (dtype, id(self.mean), self.mean._version, id(self.std), self.std._version)
        cached = self.__dict__.get("_cast")
        if cached is None or cached[0] != key:
            cached = self.__dict__["_cast"] = (key, self.mean.to(dtype), self.std.to(dtype))
        return cached[1], cached[2]


class NormalizedExtractor(BaseFeaturesExtractor):
    """A features extractor behind an :class:`ObservationNormalizer` that the policy's networks share."""

    def __init__(self, observation_space: spaces.Space, inner: BaseFeaturesExtractor, normalizer: ObservationNormalizer):
        super().__init__(observation_space, inner.features_dim)
        self.inner = inner
        self.normalizer = normalizer

    def forward(self, observations: th.Tensor) -> th.Tensor:
        return self.inner(self.normalizer(observations))
