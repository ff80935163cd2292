"""
The policies of FRPO and OfflineFRPO: an actor fitted by weighted log-likelihood (Eq. 27) — Gaussian for Box
actions, categorical for Discrete ones —, twin Q critics with targets (Eq. 34, the critics in
:mod:`sb3_frpo.common.torch_layers`) and a state-value network V with a target (Eqs. 33-35).

Both actors answer the same questions, so the policy steps never test which kind they hold: ``log_prob(obs, a)``
(Eq. 27 on replayed actions), :meth:`~GaussianActor.candidates` (the per-state step's actions of π_k at each state)
and :meth:`~GaussianActor.policy_value` (``E_{a~π}[min_i Q̂_i(s, a)]``, the per-state step's bootstrap value).
"""

from __future__ import annotations

import math
from typing import Any

import torch as th
from gymnasium import spaces
from stable_baselines3.common.policies import BaseModel, BasePolicy
from stable_baselines3.common.preprocessing import get_action_dim
from stable_baselines3.common.torch_layers import (
    BaseFeaturesExtractor,
    CombinedExtractor,
    FlattenExtractor,
    NatureCNN,
    create_mlp,
)
from stable_baselines3.common.type_aliases import PyTorchObs, Schedule
from torch import nn

from sb3_frpo.common.torch_layers import (
    Candidates,
    Float32OutputSequential,
    FusedContinuousCritic,
    FusedDiscreteCritic,
    NormalizedExtractor,
    ObservationNormalizer,
    SB3ContinuousCritic,
    float32_output,
)

__all__ = [
    "CategoricalActor",
    "CnnPolicy",
    "FRPOPolicy",
    "GaussianActor",
    "MlpPolicy",
    "MultiInputPolicy",
    "ValueNetwork",
    "gaussian_log_prob",
]

#: A critic of this module's policies: every one answers ``q_values`` and ``candidate_q_values``.
Critic = FusedContinuousCritic | FusedDiscreteCritic | SB3ContinuousCritic

#: IQL clips its learned log-std to [-5, 2] (ikostrikov/implicit_q_learning, policy.py).
LOG_STD_MIN, LOG_STD_MAX = -5.0, 2.0
_LOG_2PI = math.log(2 * math.pi)


def gaussian_log_prob(mean: th.Tensor, log_std: th.Tensor, actions: th.Tensor) -> th.Tensor:
    """
    ``log N(a; mean, diag σ²)`` summed over the last (action) axis.

    :param mean: shape ``(..., d)``, broadcast against ``actions``
    :param log_std: shape ``(d,)``
    :param actions: shape ``(..., d)``
    :return: shape ``(...)`` with the action axis kept as size 1 (``keepdim``)
    """
    z = (actions - mean) * th.exp(-log_std)
    return (-0.5 * z.pow(2) - log_std - 0.5 * _LOG_2PI).sum(dim=-1, keepdim=True)


class GaussianActor(BasePolicy):
    """
    ``π_θ(a|s) = N(tanh(μ_θ(s)), diag(σ²))`` on the scaled action space ``[-1, 1]^d`` (IQL's policy). ``σ`` is
    state-independent: learned (``log σ`` clipped to ``[log_std_min, log_std_max]``, as IQL) unless ``fixed_std``
    is given (AWR fixes it, at 0.4). Sampled actions are clipped to ``[-1, 1]``; the deterministic action is the mean.

    :param observation_space: Observation space
    :param action_space: Action space (a bounded Box)
    :param net_arch: hidden layer sizes
    :param features_extractor: Network to extract features
    :param features_dim: Number of features
    :param activation_fn: Activation function
    :param log_std_init: initial ``log σ`` when it is learned
    :param fixed_std: a constant ``σ`` instead of a learned one
    :param log_std_min: lower clip of the learned ``log σ``
    :param log_std_max: upper clip of the learned ``log σ``
    :param normalize_images: Whether to normalize images or not, dividing by 255.0
    :param squash_mean: ``μ = tanh(MLP)`` (IQL's, the default); ``False``: AWR's linear mean ``μ = MLP``, held
        near ``[-1, 1]`` by an action-bound penalty instead (``FRPO(action_bound_penalty=...)``; xbpeng/awr
        ``learning/rl_agent.py``: ``_build_action_pd``, ``_action_bound_loss``)
    :param clip_actions: clip sampled actions to ``[-1, 1]`` (the default); ``False`` keeps them as drawn, as AWR
        stores them (the env clips what it applies)
    :param init_output_scale: initialize the mean's output layer uniformly in ``[-s, s]`` with a zero bias (AWR:
        ``actor_init_output_scale`` 0.01); ``None``: PyTorch's default initialization
    """

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Box,
        net_arch: list[int],
        features_extractor: nn.Module,
        features_dim: int,
        activation_fn: type[nn.Module] = nn.ReLU,
        log_std_init: float = 0.0,
        fixed_std: float | None = None,
        log_std_min: float = LOG_STD_MIN,
        log_std_max: float = LOG_STD_MAX,
        normalize_images: bool = True,
        squash_mean: bool = True,
        clip_actions: bool = True,
        init_output_scale: float | None = None,
    ):
        super().__init__(
            observation_space,
            action_space,
            features_extractor=features_extractor,
            normalize_images=normalize_images,
            squash_output=True,
        )
        if fixed_std is not None and not (math.isfinite(fixed_std) and fixed_std > 0):
            raise ValueError(f"fixed_std must be a positive number or None, got {fixed_std!r}")
        if not log_std_min < log_std_max:
            raise ValueError(f"log_std_min must be below log_std_max, got {log_std_min!r} and {log_std_max!r}")
        self.net_arch = net_arch
        self.features_dim = features_dim
        self.activation_fn = activation_fn
        self.log_std_init = log_std_init
        self.fixed_std = fixed_std
        self.log_std_min = log_std_min
        self.log_std_max = log_std_max
        if init_output_scale is not None and not (math.isfinite(init_output_scale) and init_output_scale > 0):
            raise ValueError(f"init_output_scale must be a positive number or None, got {init_output_scale!r}")
        self.squash_mean = bool(squash_mean)
        self.clip_actions = bool(clip_actions)
        self.init_output_scale = init_output_scale

        action_dim = get_action_dim(self.action_space)
        self.latent_pi = nn.Sequential(*create_mlp(features_dim, -1, net_arch, activation_fn))
        last_dim = net_arch[-1] if len(net_arch) > 0 else features_dim
        self.mu = nn.Linear(last_dim, action_dim)
        if init_output_scale is not None:  # AWR's: uniform in [-s, s], zero bias (rl_agent.py, _build_action_pd)
            nn.init.uniform_(self.mu.weight, -init_output_scale, init_output_scale)
            nn.init.zeros_(self.mu.bias)
        if fixed_std is None:
            self.log_std = nn.Parameter(th.full((action_dim,), float(log_std_init)))
        else:
            self.register_buffer("log_std", th.full((action_dim,), math.log(fixed_std)))

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.update(
            dict(
                net_arch=self.net_arch,
                features_dim=self.features_dim,
                activation_fn=self.activation_fn,
                log_std_init=self.log_std_init,
                fixed_std=self.fixed_std,
                log_std_min=self.log_std_min,
                log_std_max=self.log_std_max,
                squash_mean=self.squash_mean,
                clip_actions=self.clip_actions,
                init_output_scale=self.init_output_scale,
                features_extractor=self.features_extractor,
            )
        )
        return data

    def mean_log_std(self, obs: PyTorchObs) -> tuple[th.Tensor, th.Tensor]:
        """
        :param obs: observations
        :return: ``(mean, log σ)``, shapes ``(B, d)`` and ``(d,)``
        """
        features = self.extract_features(obs, self.features_extractor)
        mean = float32_output(self.mu, self.latent_pi(features))  # float32 under bf16 autocast too
        if self.squash_mean:  # IQL's tanh; AWR's mean is linear
            mean = th.tanh(mean)
        log_std: th.Tensor = self.log_std
        if self.fixed_std is None:
            log_std = log_std.clamp(self.log_std_min, self.log_std_max)
        return mean, log_std

    def log_prob(self, obs: PyTorchObs, actions: th.Tensor) -> th.Tensor:
        """
        ``log π_θ(a|s)`` of a diagonal Gaussian, summed over action dimensions.

        :param obs: observations
        :param actions: scaled actions in ``[-1, 1]``, shape ``(B, d)``
        :return: shape ``(B, 1)``
        """
        mean, log_std = self.mean_log_std(obs)
        return gaussian_log_prob(mean, log_std, actions)

    def log_prob_and_mean(self, obs: PyTorchObs, actions: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
        """:meth:`log_prob` and the mean it was formed from, of one forward pass (for a loss that reads both)."""
        mean, log_std = self.mean_log_std(obs)
        return gaussian_log_prob(mean, log_std, actions), mean

    def sample(self, mean: th.Tensor, log_std: th.Tensor, n: int) -> th.Tensor:
        """
        ``n`` actions per state from ``N(mean, diag σ²)``, *not* clipped to ``[-1, 1]`` (the caller clips where the
        env, or a critic, sees them).

        :param mean: shape ``(B, d)``
        :param log_std: shape ``(d,)``
        :param n: actions per state
        :return: shape ``(B, n, d)``
        """
        noise = th.randn((mean.shape[0], n, mean.shape[1]), device=mean.device, dtype=mean.dtype)
        return mean.unsqueeze(1) + th.exp(log_std) * noise

    def forward(self, obs: PyTorchObs, deterministic: bool = False) -> th.Tensor:
        mean, log_std = self.mean_log_std(obs)
        if deterministic:
            return mean
        sample = mean + th.exp(log_std) * th.randn_like(mean)
        return th.clamp(sample, -1.0, 1.0) if self.clip_actions else sample

    def _predict(self, observation: PyTorchObs, deterministic: bool = False) -> th.Tensor:
        return self(observation, deterministic)

    def get_std(self) -> th.Tensor:
        """The current ``σ`` per action dimension."""
        log_std = self.log_std if self.fixed_std is not None else self.log_std.clamp(self.log_std_min, self.log_std_max)
        return th.exp(log_std)

    def candidates(self, obs: PyTorchObs, n: int, sampler: GaussianActor | None = None) -> Candidates:
        """
        The per-state step's actions (ours, docs/objective.md): ``n`` samples ``a_i ~ π_k(·|s)`` per state (no
        gradient), each weighing 1/n, and ``log π_θ(a_i|s)`` with gradient (θ = θ_k at this step); with ``sampler``
        (a target policy π̂) the actions are drawn from it instead.
        """
        mean, log_std = self.mean_log_std(obs)
        with th.no_grad():
            prior_mean, prior_log_std = (mean.detach(), log_std.detach()) if sampler is None else sampler.mean_log_std(obs)
            sampled = self.sample(prior_mean, prior_log_std, n)  # a_i ~ π_k(·|s), or π̂(·|s)
        log_prob = gaussian_log_prob(mean.unsqueeze(1), log_std, sampled).squeeze(-1)  # (B, n), unclipped samples
        return Candidates(log_prob, None, sampled, mean, prior_mean, prior_log_std)

    def policy_value(self, critic: Critic, obs: PyTorchObs) -> th.Tensor:
        """
        ``min_i Q̂_i(s, a)`` at one action ``a ~ π_θ(·|s)`` (clipped to ``[-1, 1]`` as the env sees it): a sample of
        the current policy's value, shape ``(B, 1)`` (the per-state step's bootstrap value, (P4)).
        """
        return critic.q_values(obs, self(obs)).min(dim=1, keepdim=True).values


class CategoricalActor(BasePolicy):
    """
    ``π_θ(a|s) = softmax(logits_θ(s))`` over a Discrete action space; the deterministic action is the most probable one.

    :param observation_space: Observation space
    :param action_space: Action space (Discrete)
    :param net_arch: hidden layer sizes
    :param features_extractor: Network to extract features
    :param features_dim: Number of features
    :param activation_fn: Activation function
    :param normalize_images: Whether to normalize images or not, dividing by 255.0
    """

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Discrete,
        net_arch: list[int],
        features_extractor: nn.Module,
        features_dim: int,
        activation_fn: type[nn.Module] = nn.ReLU,
        normalize_images: bool = True,
    ):
        super().__init__(
            observation_space, action_space, features_extractor=features_extractor, normalize_images=normalize_images
        )
        self.net_arch = net_arch
        self.features_dim = features_dim
        self.activation_fn = activation_fn
        self.latent_pi = nn.Sequential(*create_mlp(features_dim, -1, net_arch, activation_fn))
        self.action_logits = nn.Linear(net_arch[-1] if len(net_arch) > 0 else features_dim, int(action_space.n))

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.update(
            dict(
                net_arch=self.net_arch,
                features_dim=self.features_dim,
                activation_fn=self.activation_fn,
                features_extractor=self.features_extractor,
            )
        )
        return data

    def logits(self, obs: PyTorchObs) -> th.Tensor:
        """:return: the logits of every action, shape ``(B, n_actions)``"""
        return float32_output(self.action_logits, self.latent_pi(self.extract_features(obs, self.features_extractor)))

    def log_prob(self, obs: PyTorchObs, actions: th.Tensor) -> th.Tensor:
        """
        :param actions: action indices, shape ``(B, 1)`` (any dtype holding integers)
        :return: ``log π_θ(a|s)``, shape ``(B, 1)``
        """
        return th.log_softmax(self.logits(obs), dim=-1).gather(1, actions.long().reshape(-1, 1))

    def forward(self, obs: PyTorchObs, deterministic: bool = False) -> th.Tensor:
        logits = self.logits(obs)
        if deterministic:
            return logits.argmax(dim=-1)
        return th.distributions.Categorical(logits=logits).sample()

    def candidates(self, obs: PyTorchObs, n: int | None = None, sampler: CategoricalActor | None = None) -> Candidates:
        """
        The per-state step's actions: every action, with its probability ``π_k(a|s)`` (no gradient; ``π̂(a|s)`` of
        a target policy ``sampler``) and ``log π_θ(a|s)`` with gradient, shape ``(B, n_actions)`` each (``n`` is not
        used).
        """
        log_prob = th.log_softmax(self.logits(obs), dim=-1)  # θ = θ_k at this step
        if sampler is None:
            return Candidates(log_prob, th.exp(log_prob.detach()), None)
        with th.no_grad():
            return Candidates(log_prob, th.softmax(sampler.logits(obs), dim=-1), None)

    def policy_value(self, critic: Critic, obs: PyTorchObs) -> th.Tensor:
        """``Σ_a π_θ(a|s) min_i Q̂_i(s, a)`` over every action, shape ``(B, 1)`` ((P4), exact)."""
        probs = th.softmax(self.logits(obs), dim=-1)
        q = critic.candidate_q_values(obs, Candidates(probs, probs, None)).min(dim=-1).values  # (B, n_actions)
        return (probs * q).sum(dim=-1, keepdim=True)

    def _predict(self, observation: PyTorchObs, deterministic: bool = False) -> th.Tensor:
        return self(observation, deterministic)


class ValueNetwork(BaseModel):
    """
    State-value network ``V_φ(s)``.

    :param observation_space: Observation space
    :param action_space: Action space
    :param net_arch: hidden layer sizes
    :param features_extractor: Network to extract features
    :param features_dim: Number of features
    :param activation_fn: Activation function
    :param normalize_images: Whether to normalize images or not, dividing by 255.0
    :param share_features_extractor: the features extractor is the actor's: V's loss does not train it (as SAC's
        critic with a shared extractor)
    :param layer_norm: a LayerNorm after each hidden layer, before its activation (as the critics with
        ``critic_layer_norm``)
    :param output_scale: ``V(s) = output_scale · MLP(s)``: the network learns values in units of ``output_scale``
        (AWR's value normalizer, std ``1/(1 − γ)``; xbpeng/awr ``learning/rl_agent.py``: ``_build_normalizer_val``);
        ``None``: the MLP's output itself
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
        share_features_extractor: bool = False,
        layer_norm: bool = False,
        output_scale: float | None = None,
    ):
        super().__init__(
            observation_space, action_space, features_extractor=features_extractor, normalize_images=normalize_images
        )
        self.share_features_extractor = share_features_extractor
        post: list[type[nn.Module]] | None = [nn.LayerNorm] if layer_norm else None
        self.v_net = Float32OutputSequential(*create_mlp(features_dim, 1, net_arch, activation_fn, post_linear_modules=post))
        if output_scale is not None and not (math.isfinite(output_scale) and output_scale > 0):
            raise ValueError(f"value_output_scale must be a positive number or None, got {output_scale!r}")
        self.output_scale = output_scale

    def forward(self, obs: PyTorchObs) -> th.Tensor:
        """:return: ``V(s)``, shape ``(B, 1)``"""
        assert self.features_extractor is not None
        with th.set_grad_enabled(th.is_grad_enabled() and not self.share_features_extractor):
            features = self.extract_features(obs, self.features_extractor)
        values = self.v_net(features)  # its output layer in float32 under bf16 autocast too
        return values if self.output_scale is None else values * self.output_scale


def _split_net_arch(net_arch: list[int] | dict[str, list[int]]) -> tuple[list[int], list[int], list[int]]:
    if isinstance(net_arch, list):
        return net_arch, net_arch, net_arch
    if isinstance(net_arch, dict):
        unknown = set(net_arch) - {"pi", "qf", "vf"}
        missing = {"pi", "qf"} - set(net_arch)
        if unknown or missing:
            raise ValueError(
                f"net_arch dict takes the keys 'pi', 'qf' and optionally 'vf' (defaults to 'qf'), got {sorted(net_arch)}"
            )
        return net_arch["pi"], net_arch["qf"], net_arch.get("vf", net_arch["qf"])
    raise TypeError(f"net_arch must be a list of ints or a dict with keys pi/qf/vf, got {net_arch!r}")


class FRPOPolicy(BasePolicy):
    """
    Policy class (actor, twin critics, value network and their targets) for FRPO and OfflineFRPO.

    Each network has its own features extractor (as SAC's default) unless ``share_features_extractor=True``; either way
    the three losses touch disjoint parameters (a shared extractor gets gradient from the actor's loss only).

    :param observation_space: Observation space
    :param action_space: Action space
    :param lr_schedule: Learning rate schedule (could be constant)
    :param net_arch: hidden sizes shared by all networks (a list), or a dict with keys ``pi`` (actor), ``qf``
        (critics) and ``vf`` (value network, defaults to ``qf``)
    :param activation_fn: Activation function
    :param log_std_init: initial ``log σ`` of the actor when σ is learned
    :param fixed_std: a constant exploration/policy ``σ`` (AWR uses 0.4) instead of a learned one
    :param features_extractor_class: Features extractor to use
    :param features_extractor_kwargs: Keyword arguments to pass to the features extractor
    :param normalize_images: Whether to normalize images or not, dividing by 255.0
    :param optimizer_class: The optimizer to use, ``th.optim.Adam`` by default
    :param optimizer_kwargs: Additional keyword arguments, excluding the learning rate, to pass to the optimizer
    :param n_critics: Number of critic networks (the min over them is Eq. 32's ``min_i Q̂_i``)
    :param fused_critic: evaluate the critics as one batched MLP (:class:`FusedContinuousCritic`, faster, the same
        arithmetic) instead of SB3's ``ContinuousCritic``
    :param share_features_extractor: the critics and V use the actor's features extractor (SAC's option; it halves
        the image encoders' cost with ``CnnPolicy``): it is trained by the actor's loss only, the critic and value
        parameter groups leave it out, and the target networks keep their own copy
    :param min_std: a floor on the learned ``σ`` (``None``: IQL's clip of ``log σ`` at -5)
    :param value_network: build V and its target (``False`` where the algorithm needs no V: FRPO with
        ``policy_step="per_state"``; then ``value_net`` and ``value_target`` are None)
    :param critic_layer_norm: a LayerNorm after each hidden layer of the critics and of V, before the activation
        (RLPD: "LayerNorm layers in the critic prevent exploding values"; SimBa, BRO; IDQL's IQL; ours to offer,
        off by default)
    :param target_actor: build ``actor_target``, a lagged copy of the actor (the target policy π̂ of FRPO's
        ``target_policy_interval``/``target_policy_tau``, which set it)
    :param act_with_target_actor: ``predict`` (and so the rollouts) use ``actor_target``
    :param squash_mean: the Gaussian's mean through tanh (default) or linear (AWR's; see :class:`GaussianActor`)
    :param clip_actions: clip sampled actions to ``[-1, 1]`` (default) or keep them as drawn (AWR's)
    :param actor_init_output_scale: AWR's uniform ``[-s, s]`` initialization of the mean's output layer (AWR: 0.01)
    :param value_output_scale: ``V = s·MLP`` and ``Q = s·MLP``, their losses in units of ``s`` (AWR: ``1/(1 − γ)``;
        see :class:`ValueNetwork`): with AWR's SGD at lr 1e-2 the critics' raw targets (hundreds) diverge
    :param normalize_observations: AWR's running observation normalizer before every network
        (:class:`~sb3_frpo.common.torch_layers.ObservationNormalizer`; FRPO records the observations it collects and
        folds them in at each ``train()``), saved with the policy
    :param normalizer_samples: observations recorded before the normalizer freezes (AWR: 300k)

    All parameters are trained by one optimizer (``policy.optimizer``) with three parameter groups, ``actor``,
    ``critic`` and ``value`` (when V is built) in that order: Adam is per-parameter, so this is the arithmetic of
    three optimizers in a single (fused, where torch supports it) step. ``optimizer_kwargs`` default to
    ``fused=True`` for Adam.
    """

    actor: GaussianActor | CategoricalActor
    critic: Critic
    critic_target: Critic
    value_net: ValueNetwork | None
    value_target: ValueNetwork | None
    actor_target: GaussianActor | CategoricalActor | None

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Box,
        lr_schedule: Schedule,
        net_arch: list[int] | dict[str, list[int]] | None = None,
        activation_fn: type[nn.Module] = nn.ReLU,
        log_std_init: float = 0.0,
        fixed_std: float | None = None,
        features_extractor_class: type[BaseFeaturesExtractor] = FlattenExtractor,
        features_extractor_kwargs: dict[str, Any] | None = None,
        normalize_images: bool = True,
        optimizer_class: type[th.optim.Optimizer] = th.optim.Adam,
        optimizer_kwargs: dict[str, Any] | None = None,
        n_critics: int = 2,
        fused_critic: bool = True,
        share_features_extractor: bool = False,
        min_std: float | None = None,
        value_network: bool = True,
        critic_layer_norm: bool = False,
        target_actor: bool = False,
        act_with_target_actor: bool = False,
        squash_mean: bool = True,
        clip_actions: bool = True,
        actor_init_output_scale: float | None = None,
        value_output_scale: float | None = None,
        normalize_observations: bool = False,
        normalizer_samples: int = 300_000,
    ):
        if optimizer_kwargs is None and optimizer_class is th.optim.Adam:
            optimizer_kwargs = {"fused": True}
        super().__init__(
            observation_space,
            action_space,
            features_extractor_class,
            features_extractor_kwargs,
            optimizer_class=optimizer_class,
            optimizer_kwargs=optimizer_kwargs,
            squash_output=isinstance(action_space, spaces.Box),
            normalize_images=normalize_images,
        )
        if net_arch is None:
            net_arch = [256, 256]
        if not isinstance(n_critics, int) or n_critics < 1:
            raise ValueError(f"n_critics must be a positive integer, got {n_critics!r}")
        actor_arch, critic_arch, value_arch = _split_net_arch(net_arch)
        self.net_arch = net_arch
        self.activation_fn = activation_fn
        self.log_std_init = log_std_init
        self.fixed_std = fixed_std
        self.n_critics = n_critics
        self.fused_critic = fused_critic
        if min_std is not None and not (math.isfinite(min_std) and 0 < min_std < math.exp(LOG_STD_MAX)):
            raise ValueError(f"min_std must be a positive number below exp({LOG_STD_MAX:g}) or None, got {min_std!r}")
        self.min_std = min_std
        self.value_network = value_network
        if not isinstance(critic_layer_norm, bool):
            raise TypeError(f"critic_layer_norm must be True or False, got {critic_layer_norm!r}")
        self.critic_layer_norm = critic_layer_norm
        if act_with_target_actor and not target_actor:
            raise ValueError("act_with_target_actor needs target_actor=True")
        self.target_actor = target_actor
        self.act_with_target_actor = act_with_target_actor
        common = dict(
            observation_space=self.observation_space,
            action_space=self.action_space,
            activation_fn=activation_fn,
            normalize_images=normalize_images,
        )
        self.discrete = isinstance(self.action_space, spaces.Discrete)
        if self.discrete:
            if min_std is not None or fixed_std is not None:
                raise ValueError("min_std and fixed_std set the Gaussian policy's σ: they do not apply to Discrete actions")
            if not fused_critic:
                raise ValueError(
                    "fused_critic=False selects SB3's ContinuousCritic, which is for Box actions; Discrete critics are "
                    "always batched (FusedDiscreteCritic)"
                )
            self.actor_kwargs = dict(common, net_arch=actor_arch)
        else:
            self.actor_kwargs = dict(
                common,
                net_arch=actor_arch,
                log_std_init=log_std_init,
                fixed_std=fixed_std,
                squash_mean=squash_mean,
                clip_actions=clip_actions,
                init_output_scale=actor_init_output_scale,
            )
        if min_std is not None and not self.discrete:
            self.actor_kwargs["log_std_min"] = math.log(min_std)
        self.share_features_extractor = share_features_extractor
        self.critic_kwargs = dict(
            common,
            net_arch=critic_arch,
            n_critics=n_critics,
            share_features_extractor=share_features_extractor,
            layer_norm=critic_layer_norm,
            output_scale=value_output_scale,
        )
        self.squash_mean, self.clip_actions = squash_mean, clip_actions
        self.normalize_observations, self.normalizer_samples = normalize_observations, normalizer_samples
        self.obs_normalizer: ObservationNormalizer | None = None
        if normalize_observations:  # AWR's: one normalizer before every network's extractor, saved with the policy
            if not isinstance(self.observation_space, spaces.Box):
                raise ValueError(f"normalize_observations needs a Box observation space, got {self.observation_space!r}")
            self.obs_normalizer = ObservationNormalizer(tuple(self.observation_space.shape), normalizer_samples)
        self.actor_init_output_scale, self.value_output_scale = actor_init_output_scale, value_output_scale
        self.value_kwargs = dict(
            common,
            net_arch=value_arch,
            share_features_extractor=share_features_extractor,
            layer_norm=critic_layer_norm,
            output_scale=value_output_scale,
        )
        self._build(lr_schedule)

    def _build(self, lr_schedule: Schedule) -> None:
        self.actor = self.make_actor()
        shared = self.actor.features_extractor if self.share_features_extractor else None
        self.critic = self.make_critic(features_extractor=shared)
        self.critic_target = self.make_critic(features_extractor=None)  # the targets keep their own extractor
        self.critic_target.load_state_dict(self.critic.state_dict())
        self.value_net = self.make_value(features_extractor=shared) if self.value_network else None
        self.value_target = self.make_value(features_extractor=None) if self.value_network else None
        self.actor_target = self.make_actor(features_extractor=None) if self.target_actor else None
        if self.actor_target is not None:  # π̂ starts as the actor, with its own extractor, and is never trained
            self.actor_target.load_state_dict(self.actor.state_dict())

        def own(net: nn.Module) -> list[nn.Parameter]:  # a shared extractor is the actor's to train (as SAC)
            return [p for name, p in net.named_parameters() if not (shared is not None and "features_extractor" in name)]

        groups = [
            {"params": list(self.actor.parameters()), "name": "actor"},
            {"params": own(self.critic), "name": "critic"},
        ]
        if self.value_net is not None and self.value_target is not None:
            self.value_target.load_state_dict(self.value_net.state_dict())
            groups.append({"params": own(self.value_net), "name": "value"})
        try:
            self.optimizer = self.optimizer_class(groups, lr=lr_schedule(1), **self.optimizer_kwargs)  # type: ignore[call-arg]
        except (RuntimeError, TypeError):
            if not self.optimizer_kwargs.get("fused"):
                raise
            # a torch build without a fused Adam for this device: the multi-tensor one has the same arithmetic
            self.optimizer_kwargs = {**self.optimizer_kwargs, "fused": False, "foreach": True}
            self.optimizer = self.optimizer_class(groups, lr=lr_schedule(1), **self.optimizer_kwargs)  # type: ignore[call-arg]

        # Target networks are never trained directly
        for target in (self.critic_target, self.value_target, self.actor_target):
            if target is not None:
                target.set_training_mode(False)
                target.requires_grad_(False)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.update(
            dict(
                net_arch=self.net_arch,
                activation_fn=self.activation_fn,
                log_std_init=self.log_std_init,
                fixed_std=self.fixed_std,
                n_critics=self.n_critics,
                fused_critic=self.fused_critic,
                share_features_extractor=self.share_features_extractor,
                min_std=self.min_std,
                critic_layer_norm=self.critic_layer_norm,
                target_actor=self.target_actor,
                act_with_target_actor=self.act_with_target_actor,
                squash_mean=self.squash_mean,
                clip_actions=self.clip_actions,
                actor_init_output_scale=self.actor_init_output_scale,
                value_output_scale=self.value_output_scale,
                normalize_observations=self.normalize_observations,
                normalizer_samples=self.normalizer_samples,
                value_network=self.value_network,
                lr_schedule=self._dummy_schedule,
                optimizer_class=self.optimizer_class,
                optimizer_kwargs=self.optimizer_kwargs,
                features_extractor_class=self.features_extractor_class,
                features_extractor_kwargs=self.features_extractor_kwargs,
            )
        )
        return data

    def make_features_extractor(self) -> BaseFeaturesExtractor:
        inner = super().make_features_extractor()
        if self.obs_normalizer is None:
            return inner
        return NormalizedExtractor(self.observation_space, inner, self.obs_normalizer)

    def make_actor(self, features_extractor: BaseFeaturesExtractor | None = None) -> GaussianActor | CategoricalActor:
        kwargs = self._update_features_extractor(self.actor_kwargs, features_extractor)
        return (CategoricalActor if self.discrete else GaussianActor)(**kwargs).to(self.device)

    def make_critic(self, features_extractor: BaseFeaturesExtractor | None = None) -> Critic:
        kwargs = self._update_features_extractor(self.critic_kwargs, features_extractor)
        if self.discrete:
            return FusedDiscreteCritic(**kwargs).to(self.device)
        cls = FusedContinuousCritic if self.fused_critic else SB3ContinuousCritic
        return cls(**kwargs).to(self.device)

    def make_value(self, features_extractor: BaseFeaturesExtractor | None = None) -> ValueNetwork:
        kwargs = self._update_features_extractor(self.value_kwargs, features_extractor)
        return ValueNetwork(**kwargs).to(self.device)

    def forward(self, obs: PyTorchObs, deterministic: bool = False) -> th.Tensor:
        return self._predict(obs, deterministic=deterministic)

    def _predict(self, observation: PyTorchObs, deterministic: bool = False) -> th.Tensor:
        actor = self.actor_target if self.act_with_target_actor and self.actor_target is not None else self.actor
        return actor(observation, deterministic)

    def set_training_mode(self, mode: bool) -> None:
        # SB3's BasePolicy.set_training_mode walks self.modules(), which includes the target networks: those stay in
        # evaluation mode, as SAC's do. SB3 calls it before every action (predict) and every train(): where every
        # module already has the mode and none has a train() of its own to call, the walk would change nothing and is
        # skipped (reading the flags costs a third of setting them; a module added or replaced since is read too).
        if self.training == mode and self._modes_already(mode):
            return
        self.actor.set_training_mode(mode)
        self.critic.set_training_mode(mode)
        if self.value_net is not None:
            self.value_net.set_training_mode(mode)
        self.training = mode

    def _modes_already(self, mode: bool) -> bool:
        """Whether every module of the actor, the critics and V has ``training == mode`` and none overrides
        ``nn.Module.train`` (such a module is called on every switch, as SB3 calls it)."""
        for net in (self.actor, self.critic, self.value_net):
            if net is None:
                continue
            for module in net.modules():
                if module.training != mode or type(module).train is not nn.Module.train:
                    return False
        return True


MlpPolicy = FRPOPolicy


class CnnPolicy(FRPOPolicy):
    """FRPOPolicy with a NatureCNN features extractor (image observations)."""

    def __init__(self, *args: Any, features_extractor_class: type[BaseFeaturesExtractor] = NatureCNN, **kwargs: Any):
        super().__init__(*args, features_extractor_class=features_extractor_class, **kwargs)  # type: ignore[misc]


class MultiInputPolicy(FRPOPolicy):
    """FRPOPolicy with a CombinedExtractor (Dict observations)."""

    def __init__(self, *args: Any, features_extractor_class: type[BaseFeaturesExtractor] = CombinedExtractor, **kwargs: Any):
        super().__init__(*args, features_extractor_class=features_extractor_class, **kwargs)  # type: ignore[misc]
