"""
What FRPO and OfflineFRPO share: the policy step (Eqs. 22, 27, 31, 32), the critics and their targets (Eq. 34), λ,
the training statistics, the checks, saving. The two algorithms are siblings on this base, the way SB3's DDPG and TD3
share one ``train``: each adds only where V's target comes from and where the data comes from.

One gradient step (:meth:`FRPOBase.train`) reads top to bottom:

1. sample a batch (``self.replay_buffer``: a replay buffer online, the dataset offline);
2. :meth:`FRPOBase._targets`: the no-grad regression targets (V̂(s') of Eq. 34; online also the Monte-Carlo return
   of Eq. 33);
3. :meth:`FRPOBase._losses`: every loss of the step (the one method ``compile_update`` compiles); its only variant
   point is :meth:`FRPOBase._value_loss` (Eq. 33 online, Eq. 35 offline);
4. one optimizer step on the sum of the losses, the Polyak update of the targets, the statistics.
"""

from __future__ import annotations

import inspect
from typing import Any, ClassVar, NamedTuple

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import GymEnv, PyTorchObs
from stable_baselines3.common.utils import get_parameters_by_name, polyak_update

from sb3_frpo.common.lambda_controllers import ClipRatioController, LambdaController
from sb3_frpo.common.objectives import (
    DEFAULT_CLIP_MARGIN,
    PerStateWeights,
    Weights,
    advantage,
    clip_bounds,
    critic_loss,
    matching_clip_margin,
    per_state_weights,
    q_target,
    regression_weights,
    update_running_variance,
    weighted_log_likelihood_loss,
)
from sb3_frpo.common.train_stats import TrainStats
from sb3_frpo.common.utils import PRECISIONS, check_action_space, check_finite_scalar, resolve_precision
from sb3_frpo.divergences import Divergence, get_divergence
from sb3_frpo.frpo.policies import (
    CategoricalActor,
    CnnPolicy,
    FRPOPolicy,
    GaussianActor,
    MlpPolicy,
    MultiInputPolicy,
    ValueNetwork,
    critic_q_values,
    critic_q_values_n,
    gaussian_log_prob,
)

__all__ = ["ADVANTAGE_EMA_RATE", "ADVANTAGE_NORMALIZATIONS", "FRPOBase", "Targets", "base_arguments"]

#: How advantages are put on the scale where τ = 1 means what it means in AWR.
ADVANTAGE_NORMALIZATIONS = ("none", "batch_std", "running_std")
#: Where the policy step's actions come from: the replay buffer (Algorithm 1) or the current policy (ours).
POLICY_ACTIONS = ("replay", "policy")
#: Step of the dual update of log τ in the constrained form of Eq. (19) (``target_divergence``): log τ moves by this
#: times the relative excess ``D_f / ε - 1`` per gradient step (τ doubles in ~70 steps when D_f = 2ε).
TEMPERATURE_DUAL_LR = 1e-2
#: log τ stays in [log 1e-3, log 1e3] under the dual update.
LOG_TEMPERATURE_BOUNDS = (-6.907755278982137, 6.907755278982137)
#: ``std_trust_region``: rate of the exponential average of log σ that the fit's σ is held near (the lagged π_old of
#: MPO's M-step; MPO copies its target policy every ~100 steps, this average lags by ~1/rate = 200 steps) ...
STD_REFERENCE_RATE = 5e-3
#: ... and the step of the dual update of the penalty's log multiplier (as for τ: log α moves by this times KL/ε - 1).
STD_TRUST_DUAL_LR = 1e-2
#: Rate of the running advantage variance (an exponential average over ~1/rate gradient steps, a stand-in for AWR's
#: normalization over its 50k-sample buffer).
ADVANTAGE_EMA_RATE = 1e-3
#: The training statistics are checked for NaN/inf every this many gradient steps (one host read each time) and at
#: every log dump, so no gradient step waits for the host.
NONFINITE_CHECK_INTERVAL = 100
_EPS = 1e-8


class Targets(NamedTuple):
    """The no-grad regression targets of one batch (:meth:`FRPOBase._targets`)."""

    #: the bootstrap value of s' in the critics' target ``r + γ(1 - done)·next_value`` (Eq. 34), ``(B, 1)``
    next_values: th.Tensor
    #: V's regression target where it has one (the Monte-Carlo return of Eq. 33), ``(B, 1)``, else None
    value_targets: th.Tensor | None = None
    #: 1 where ``value_targets`` is known, ``(B, 1)``, else None
    value_mask: th.Tensor | None = None


def base_arguments(arguments: dict[str, Any], **overrides: Any) -> dict[str, Any]:
    """
    The arguments of :class:`FRPOBase` (and through it of SB3's ``OffPolicyAlgorithm``) picked by name from a
    subclass constructor's ``locals()``, with ``overrides`` replacing or adding values. FRPO and OfflineFRPO keep
    full SB3-style signatures and forward them with ``super().__init__(**base_arguments(locals(), ...))``.

    :param arguments: the subclass constructor's ``locals()``
    :param overrides: arguments whose value the subclass sets itself
    """
    accepted = {*inspect.signature(FRPOBase.__init__).parameters, *inspect.signature(OffPolicyAlgorithm.__init__).parameters}
    accepted -= {"self", "off_policy_kwargs", "use_sde", "sde_support", "supported_action_spaces", "support_multi_env"}
    return {**{name: value for name, value in arguments.items() if name in accepted}, **overrides}


class FRPOBase(OffPolicyAlgorithm):
    """
    The base of :class:`~sb3_frpo.FRPO` and :class:`~sb3_frpo.OfflineFRPO`; not used directly. The arguments are
    documented on the two algorithms.
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {
        "MlpPolicy": MlpPolicy,
        "CnnPolicy": CnnPolicy,
        "MultiInputPolicy": MultiInputPolicy,
    }
    #: passed to SB3 as ``supported_action_spaces``; :meth:`_wrap_env` turns a mismatch into a clear error
    supported_action_spaces: ClassVar[tuple[type[spaces.Space], ...]] = (spaces.Box, spaces.Discrete)
    policy: FRPOPolicy
    actor: GaussianActor
    value_net: ValueNetwork
    value_target: ValueNetwork

    def __init__(
        self,
        policy: str | type[FRPOPolicy],
        env: GymEnv | str | None,
        *,
        divergence: str | float | Divergence,
        temperature: float,
        target_clip_ratio: float,
        lambda_lr: float,
        lambda_init: float,
        lambda_controller: LambdaController | None,
        clip_margin: float | str,
        max_weight: float | None,
        advantage_normalization: str,
        target_update_interval: int,
        compile_update: bool,
        _init_setup_model: bool,
        policy_actions: str = "replay",
        n_policy_samples: int = 8,
        target_divergence: float | None = None,
        std_trust_region: float | None = None,
        precision: str = "float32",
        **off_policy_kwargs: Any,
    ):
        if not isinstance(compile_update, bool):
            raise TypeError(f"compile_update must be True or False, got {compile_update!r}")
        if type(target_update_interval) is not int or target_update_interval < 1:
            raise ValueError(f"target_update_interval must be a positive integer, got {target_update_interval!r}")
        self.divergence = get_divergence(divergence)
        check_finite_scalar("temperature", temperature, 0.0)
        if max_weight is not None:
            check_finite_scalar("max_weight", max_weight, 0.0)
        if clip_margin == "auto":  # ours: the clip at an upper bound and the weight cap at the same weight
            upper = self.divergence.domain[1] != float("inf")
            clip_margin = matching_clip_margin(self.divergence, max_weight) if upper and max_weight else DEFAULT_CLIP_MARGIN
        elif isinstance(clip_margin, str):
            raise ValueError(f"clip_margin must be a positive number or 'auto', got {clip_margin!r}")
        check_finite_scalar("clip_margin", clip_margin, 0.0)
        if advantage_normalization not in ADVANTAGE_NORMALIZATIONS:
            raise ValueError(
                f"unknown advantage_normalization {advantage_normalization!r}; choose one of {list(ADVANTAGE_NORMALIZATIONS)}"
            )
        if lambda_controller is None:
            lambda_controller = ClipRatioController(target_clip_ratio, lambda_lr, lambda_init)  # validates them
        elif not isinstance(lambda_controller, LambdaController):
            raise TypeError(
                f"lambda_controller must be a sb3_frpo.LambdaController (e.g. ClipRatioController, FixedLambda), "
                f"got {type(lambda_controller).__name__}"
            )
        self.lambda_controller = lambda_controller
        # What rebuilds the controller on load (as SB3 saves policy_class and policy_kwargs); its state_dict follows
        self.lambda_controller_spec = (type(lambda_controller), lambda_controller.get_constructor_parameters())
        self.temperature = float(temperature)
        self.clip_margin = float(clip_margin)
        self.max_weight = None if max_weight is None else float(max_weight)
        self.advantage_normalization = advantage_normalization
        self.compile_update = compile_update
        if policy_actions not in POLICY_ACTIONS:
            raise ValueError(f"unknown policy_actions {policy_actions!r}; choose one of {list(POLICY_ACTIONS)}")
        if type(n_policy_samples) is not int or n_policy_samples < 2:
            raise ValueError(f"n_policy_samples must be an integer of at least 2, got {n_policy_samples!r}")
        for name, value in (("target_divergence", target_divergence), ("std_trust_region", std_trust_region)):
            if value is not None:
                check_finite_scalar(name, value, 0.0)
                if policy_actions != "policy":
                    raise ValueError(f"{name} controls the per-state policy step: it needs policy_actions='policy'")
        if policy_actions == "policy" and max_weight is not None and max_weight < 1.0:
            raise ValueError(
                f"max_weight must be at least 1 with policy_actions='policy' (the weights average 1), got {max_weight!r}"
            )
        self.policy_actions = policy_actions
        self.n_policy_samples = n_policy_samples
        self.target_divergence = target_divergence
        self.std_trust_region = std_trust_region
        if precision not in PRECISIONS:
            raise ValueError(f"unknown precision {precision!r}; choose one of {list(PRECISIONS)}")
        self.precision = precision
        super().__init__(
            policy,
            env,
            use_sde=False,
            sde_support=False,
            supported_action_spaces=self.supported_action_spaces,
            support_multi_env=True,
            **off_policy_kwargs,
        )
        self.target_update_interval = target_update_interval
        if _init_setup_model:
            self._setup_model()

    def _setup_model(self) -> None:
        check_action_space(self.action_space, type(self).__name__, self.supported_action_spaces)
        if isinstance(self.action_space, spaces.Discrete) and self.std_trust_region is not None:
            raise ValueError("std_trust_region holds the Gaussian policy's σ: it does not apply to Discrete actions")
        super()._setup_model()
        self.actor = self.policy.actor
        self.critic = self.policy.critic
        self.critic_target = self.policy.critic_target
        self.value_net = self.policy.value_net
        self.value_target = self.policy.value_target
        # Which side of dom f* clips (Algorithm 1, line 10) and λ's sign (Sec. 3.5) are fixed by the divergence: once.
        self._clip_bounds = clip_bounds(self.divergence.domain, self.clip_margin)
        controller_class, controller_kwargs = self.lambda_controller_spec
        if type(self.lambda_controller) is not controller_class or (
            self.lambda_controller.get_constructor_parameters() != controller_kwargs
        ):  # load: the saved controller, whose state (λ) set_parameters restores next
            self.lambda_controller = controller_class(**controller_kwargs)
        self.lambda_controller.setup(self.divergence, self.device)
        if getattr(self, "adv_running_var", None) is None:
            self.adv_running_var = th.ones((), device=self.device)
            self.adv_update_count = th.zeros((), device=self.device)
        if getattr(self, "log_temperature", None) is None:  # τ's dual variable (target_divergence)
            self.log_temperature = th.tensor(float(np.log(self.temperature)), device=self.device)
        if getattr(self, "log_std_reference", None) is None:  # std_trust_region: the lagged log σ and log α
            reference = self.actor.get_std().detach().log() if isinstance(self.actor, GaussianActor) else th.zeros(1)
            self.log_std_reference = reference.clone().to(self.device)
            self.log_std_multiplier = th.zeros((), device=self.device)
        self._train_stats = TrainStats()
        self._compiled_losses: Any = None  # compile_update: torch.compile(self._losses), made on first use
        # precision="bf16": the gradient step's matrix products in bfloat16 (torch.autocast), where the device has it
        bf16 = resolve_precision(self.precision, self.device, type(self).__name__) == "bf16"
        self._autocast_dtype = th.bfloat16 if bf16 else None
        online = [net for net in (self.critic, self.value_net) if net is not None]
        targets = [net for net in (self.critic_target, self.value_target) if net is not None]
        self._online_params = [p for net in online for p in net.parameters()]
        self._target_params = [p for net in targets for p in net.parameters()]
        self.batch_norm_stats = [p for net in online for p in get_parameters_by_name(net, ["running_"])]
        self.batch_norm_stats_target = [p for net in targets for p in get_parameters_by_name(net, ["running_"])]

    @property
    def lambda_(self) -> float:
        """The current λ (reads the device)."""
        return float(self.lambda_controller.lambda_)

    @property
    def target_clip_ratio(self) -> float | None:
        """C_target of the controller (None for a controller without one)."""
        return getattr(self.lambda_controller, "target_clip_ratio", None)

    @property
    def lambda_lr(self) -> float | None:
        """β of Eq. (31) of the controller (None for a controller without one)."""
        return getattr(self.lambda_controller, "lambda_lr", None)

    @property
    def lambda_init(self) -> float:
        """The controller's initial λ."""
        return self.lambda_controller.lambda_init

    def train(self, gradient_steps: int, batch_size: int = 256) -> None:
        self.policy.set_training_mode(True)
        self._update_learning_rate(self.policy.optimizer)
        if self.compile_update and self._compiled_losses is None:
            self._compiled_losses = th.compile(self._losses)
        losses = self._compiled_losses if self.compile_update else self._losses

        n_before = self._n_updates
        dtype = self._autocast_dtype
        mixed = th.autocast(self.device.type, dtype=dtype or th.float32, enabled=dtype is not None)
        for _ in range(gradient_steps):
            data = self.replay_buffer.sample(batch_size, env=self._vec_normalize_env)  # Algorithm 1, line 7
            with mixed:  # the networks return float32: every loss and target is formed in float32
                targets = self._targets(data)
                loss, stats = losses(data.observations, data.actions, data.rewards, data.dones, targets)  # lines 8-13, 15
            # Lines 12, 13 and 15 in one step: the losses touch disjoint parameters and their targets carry no
            # gradient, so one backward of their sum gives each network exactly its own loss's gradient.
            self.policy.optimizer.zero_grad(set_to_none=True)
            loss.backward()
            self.policy.optimizer.step()
            self._n_updates += 1
            if self._n_updates % self.target_update_interval == 0:  # line 14: Polyak averages of Q̂ and V̂
                with th.no_grad():
                    th._foreach_lerp_(self._target_params, self._online_params, self.tau)
                polyak_update(self.batch_norm_stats, self.batch_norm_stats_target, 1.0)
            self._train_stats.add(**stats)

        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        if self._n_updates // NONFINITE_CHECK_INTERVAL > n_before // NONFINITE_CHECK_INTERVAL:
            self._train_stats.check_finite(self._n_updates)

    def _targets(self, data: Any) -> Targets:
        """
        The no-grad regression targets of a batch: the critics' bootstrap value of s', ``V̂(s')`` (Eq. 34), or with
        ``policy_actions="policy"`` the value of the current policy there, ``min_i Q̂_i(s', a')``, ``a' ~ π_θ(·|s')``
        (ours: the critics evaluate π_θ, not the replay data's mixture of policies).
        """
        with th.no_grad():
            if self.policy_actions == "policy" and isinstance(self.actor, CategoricalActor):
                # (P4) over all actions: Σ_a' π_θ(a'|s') min_i Q̂_i(s', a')
                probs = th.softmax(self.actor.logits(data.next_observations), dim=-1)
                q_next = self.critic_target.q_all(data.next_observations).min(dim=1).values
                return Targets((probs * q_next).sum(dim=-1, keepdim=True))
            if self.policy_actions == "policy":
                next_actions = self.actor(data.next_observations)  # (P4), one sample, clipped to [-1, 1] as the env sees it
                q_next = critic_q_values(self.critic_target, data.next_observations, next_actions)
                return Targets(q_next.min(dim=1, keepdim=True).values)
            return Targets(self.value_target(data.next_observations))

    def _losses(
        self, observations: PyTorchObs, actions: th.Tensor, rewards: th.Tensor, dones: th.Tensor, targets: Targets
    ) -> tuple[th.Tensor, dict[str, th.Tensor]]:
        """
        Algorithm 1, lines 8-13 and 15 up to the losses (the part ``compile_update`` compiles).

        :return: the sum of the value, critic and actor losses, and the step's statistics (0-dim tensors; keys
            ending in ``_max`` are logged as maxima)
        """
        q_values = critic_q_values(self.critic, observations, actions)
        critic_loss_value = critic_loss(q_values, q_target(rewards, dones, targets.next_values, self.gamma))  # Eq. (34)
        if self.policy_actions == "policy":
            actor_loss, stats = self._policy_samples_step(observations)
            return critic_loss_value + actor_loss, {"critic_loss": critic_loss_value.detach(), **stats}

        values = self.value_net(observations)
        q_targets = self._target_q_values(observations, actions)
        advantages, weights = self._policy_weights(q_targets, values)  # lines 8-11: Eqs. (32), (22), (31)
        value_loss = self._value_loss(values, q_targets, targets)  # line 12: Eq. (33) online, Eq. (35) offline
        actor_loss = weighted_log_likelihood_loss(self.actor.log_prob(observations, actions), weights.weights)  # Eq. (27)
        stats = {
            "actor_loss": actor_loss.detach(),
            "critic_loss": critic_loss_value.detach(),
            "value_loss": value_loss.detach(),
            "lambda": self.lambda_controller.lambda_,
            "clip_ratio": weights.clip_ratio,
            "weight_mean": weights.weights.mean(),
            "weight_capped_ratio": weights.capped_ratio,
            "advantage_mean": advantages.mean(),
            "advantage_std": advantages.std(unbiased=False),
            "weight_max": weights.weights.max(),
        }
        return value_loss + critic_loss_value + actor_loss, stats

    def _policy_samples_step(self, observations: PyTorchObs) -> tuple[th.Tensor, dict[str, th.Tensor]]:
        """
        ``policy_actions="policy"`` (ours, docs/objective.md): Eq. (22) at actions a_i of the current policy π_k —
        ``n_policy_samples`` samples for Box actions, every action for Discrete ones — with λ(s) solved exactly per
        state (no Sec. 3.5 relaxation), fitted by Eq. (27) on those actions: ``-E_s Σ_i p_i w_i log π_θ(a_i|s)``
        with ``p_i = 1/N`` for samples and ``p_i = π_k(a_i|s)`` over all actions (the fit of π* by cross-entropy).
        """
        log_prob, probs, advantages, weights = self._policy_candidates(observations)
        p = 1.0 / log_prob.shape[-1] if probs is None else probs
        actor_loss = -(p * weights.weights * log_prob).sum(dim=-1).mean()  # (P3): Eq. (27) with π_k's own actions
        if self.std_trust_region is not None:
            actor_loss = actor_loss + self._std_trust_region_penalty(th.log(self.actor.get_std()))  # (P6)
        stats = {
            "actor_loss": actor_loss.detach(),
            "lambda": weights.extras.lambdas.mean(),
            "clip_ratio": weights.extras.clip_ratio,
            "weight_capped_ratio": weights.extras.capped_ratio,
            "policy_divergence": weights.extras.divergence,
            "weight_ess": weights.extras.ess,
            "temperature": th.exp(self.log_temperature),
            "advantage_std": advantages.std(unbiased=False),
            "weight_max": weights.weights.max(),
        }
        return actor_loss, stats

    def _policy_candidates(
        self, observations: PyTorchObs, update: bool = True
    ) -> tuple[th.Tensor, th.Tensor | None, th.Tensor, PerStateWeights]:
        """
        The actions of the per-state step and their weights: ``(log π_θ(a_i|s) (B, N) with gradient, π_k(a_i|s)
        (B, N) or None for samples, the advantages within the state (B, N), the per-state weights)``.
        ``update=False`` moves neither τ nor the advantage scale.
        """
        if isinstance(self.actor, CategoricalActor):  # every action, with its probability under π_k
            log_prob = th.log_softmax(self.actor.logits(observations), dim=-1)  # θ = θ_k at this step
            with th.no_grad():
                probs = th.exp(log_prob.detach())
                q = self.critic_target.q_all(observations).min(dim=1).values  # min_i Q̂_i(s, a), (B, n_actions)
                advantages = q - (probs * q).sum(dim=-1, keepdim=True)  # (P1): A = Q̂ - V^{π_k}
                return log_prob, probs, advantages, self._per_state_weights(advantages, probs, update)
        mean, log_std = self.actor.mean_log_std(observations)  # θ = θ_k at this step: π_θ and π_k coincide here
        with th.no_grad():
            sampled = self.actor.sample(mean.detach(), log_std.detach(), self.n_policy_samples)  # a_i ~ π_k(·|s)
            q = critic_q_values_n(self.critic_target, observations, sampled.clamp(-1.0, 1.0)).min(dim=-1).values
            advantages = q - q.mean(dim=-1, keepdim=True)  # (P1) within the state: A(s, a_i) ≈ Q̂(s, a_i) - V^{π_k}(s)
            weights = self._per_state_weights(advantages, None, update)
        log_prob = gaussian_log_prob(mean.unsqueeze(1), log_std, sampled).squeeze(-1)  # (B, N), unclipped samples
        return log_prob, None, advantages, weights

    def _std_trust_region_penalty(self, log_std: th.Tensor) -> th.Tensor:
        """
        ``std_trust_region`` (ours, after MPO's decoupled covariance bound): ``α·KL(N(0, σ_ref²) ‖ N(0, σ_θ²))`` summed
        over action dimensions, with σ_ref an exponential average of σ and α a dual variable that keeps the KL near
        ``std_trust_region``; both move once per gradient step.
        """
        ref = self.log_std_reference
        kl = (log_std - ref + 0.5 * th.exp(2 * (ref - log_std)) - 0.5).sum()  # (P6): KL(N(0, σ_ref²) ‖ N(0, σ_θ²))
        with th.no_grad():
            excess = kl.detach() / self.std_trust_region - 1.0  # (P6): α's dual step
            self.log_std_multiplier = th.clamp(self.log_std_multiplier + STD_TRUST_DUAL_LR * excess, -10.0, 10.0)
            self.log_std_reference = ref + STD_REFERENCE_RATE * (log_std.detach() - ref)
        return th.exp(self.log_std_multiplier) * kl

    def _per_state_weights(
        self, advantages: th.Tensor, probs: th.Tensor | None = None, update: bool = True
    ) -> PerStateWeights:
        """
        The weights of the per-state step on ``(B, N)`` advantages, with the advantage scaling of
        ``advantage_normalization``; with ``target_divergence`` set, τ then takes one dual step toward
        ``D_f(π*‖π_k) = ε`` (Eq. 19 in its constrained form, ours). ``update=False`` moves neither τ nor the scale.
        """
        temperature = th.exp(self.log_temperature)
        weights = per_state_weights(
            self._scale_advantages(advantages, update),
            self.divergence,
            temperature,
            self.clip_margin,
            probs=probs,
            max_weight=self.max_weight,
        )
        if update and self.target_divergence is not None:
            excess = weights.extras.divergence / self.target_divergence - 1.0  # (P5): τ grows when D_f > ε
            self.log_temperature = th.clamp(self.log_temperature + TEMPERATURE_DUAL_LR * excess, *LOG_TEMPERATURE_BOUNDS)
        return weights

    def _value_loss(self, values: th.Tensor, q_targets: th.Tensor, targets: Targets) -> th.Tensor:
        """V's loss (Algorithm 1, line 12); each algorithm defines its own (Eq. 33 online, Eq. 35 offline)."""
        raise NotImplementedError

    def _target_q_values(self, observations: PyTorchObs, actions: th.Tensor) -> th.Tensor:
        """``Q̂_i(s, a)`` of every target critic, shape ``(B, n_critics)``."""
        with th.no_grad():
            return critic_q_values(self.critic_target, observations, actions)

    def _scale_advantages(self, advantages: th.Tensor, update: bool = True) -> th.Tensor:
        """
        Advantage scaling before ``y = (A - λ)/τ`` (see ``advantage_normalization``); ``update=False`` uses the running
        variance without moving it (for diagnostics on batches that are not trained on).
        """
        if self.advantage_normalization == "running_std":
            if update:
                self.adv_running_var, self.adv_update_count = update_running_variance(
                    self.adv_running_var, self.adv_update_count, advantages, ADVANTAGE_EMA_RATE
                )
            return advantages / th.sqrt(self.adv_running_var + _EPS)
        if self.advantage_normalization == "batch_std":
            return advantages / (advantages.std(unbiased=False) + _EPS)
        return advantages

    def _policy_weights(self, q_targets: th.Tensor, values: th.Tensor, update: bool = True) -> tuple[th.Tensor, Weights]:
        """
        Algorithm 1, lines 8-11: advantage (Eq. 32), y, clipping, weights, then the λ update (Eq. 31).
        ``update=False`` reads the weights the current state gives, moving neither λ nor the advantage scale.
        """
        with th.no_grad():
            advantages = advantage(q_targets, values.detach())  # Eq. (32)
            weights = regression_weights(
                self._scale_advantages(advantages, update),
                self.lambda_controller.lambda_,
                self.temperature,
                self.divergence,
                self.clip_margin,
                self.max_weight,
                bounds=self._clip_bounds,
            )
            if update:
                self.lambda_controller.update(weights.clip_ratio)  # Eq. (31)
        return advantages, weights

    @classmethod
    def _wrap_env(cls, env: GymEnv, verbose: int = 0, monitor_wrapper: bool = True) -> Any:  # type: ignore[override]
        # Mirrors BaseAlgorithm._wrap_env, which SB3 calls on every env given to __init__, set_env and load: the
        # declared supported_action_spaces (and bounded boxes) are checked here first, with an error that says what
        # is allowed, instead of SB3's assertion after it.
        check_action_space(env.action_space, cls.__name__, cls.supported_action_spaces)
        return super()._wrap_env(env, verbose, monitor_wrapper)

    def dump_logs(self) -> None:
        self._train_stats.record(self.logger, prefix="train/", step=self._n_updates)
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        if isinstance(self.actor, GaussianActor):
            self.logger.record("train/std", float(self.actor.get_std().detach().mean()))
        super().dump_logs()

    def save(self, path: Any, exclude: Any = None, include: Any = None) -> None:
        # BaseAlgorithm.save, with the controller's class and arguments as they are now (load rebuilds it from them)
        self.lambda_controller_spec = (type(self.lambda_controller), self.lambda_controller.get_constructor_parameters())
        super().save(path, exclude, include)

    def _excluded_save_params(self) -> list[str]:
        return [
            *super()._excluded_save_params(),
            "actor",
            "critic",
            "critic_target",
            "value_net",
            "value_target",
            "batch_norm_stats",
            "batch_norm_stats_target",
            "_train_stats",
            "_online_params",
            "_target_params",
            "_compiled_losses",
            "_autocast_dtype",
        ]

    def _get_torch_save_params(self) -> tuple[list[str], list[str]]:
        # λ's controller is saved once, by its own state_dict (SB3 leaves it out of the pickled attributes)
        state_dicts = ["policy", "policy.optimizer", "lambda_controller"]
        torch_variables = ["adv_running_var", "adv_update_count", "log_temperature", "log_std_reference", "log_std_multiplier"]
        return state_dicts, torch_variables
