"""
The policy step of FRPO as an object, the way a :class:`~sb3_frpo.divergences.Divergence` is one: what the actor is
fitted to, what the critics bootstrap from, and the state the step carries from one gradient step to the next.

- :class:`ReplayPolicyStep` (``policy_actions="replay"``, the default; OfflineFRPO's only step): the paper's
  Algorithm 1. The replayed actions, weighted by Eq. (22) with one scalar λ steered by Eq. (31), V regressed on
  Monte-Carlo returns online (Eq. 33) or by an expectile offline (Eq. 35), the critics on ``r + γV̂(s')``.
- :class:`PerStatePolicyStep` (``policy_actions="policy"``, ours, docs/objective.md): actions of the current policy
  at each replayed state, λ(s) solved exactly per state, no V; the critics evaluate the current policy.

A step is pure: :meth:`PolicyStep.losses` takes the step's state (a dict of tensors: λ, the advantage scale, τ,
σ's reference and multiplier) and returns its losses, statistics and the new state, which ``FRPOBase.train``
applies beside the Polyak update (as rlax's ``mpo_ops`` returns its new dual variables). The state lives on the
algorithm under the names it has always had (``adv_running_var``, ``log_temperature``, ...; λ in the
``lambda_controller``), so it is saved with the model as SAC saves ``log_ent_coef``.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import TYPE_CHECKING, Any, ClassVar, NamedTuple, Protocol, cast

import torch as th
from gymnasium import spaces
from stable_baselines3.common.type_aliases import PyTorchObs

from sb3_frpo.common.objectives import (
    LOG_TEMPERATURE_BOUNDS,
    TEMPERATURE_DUAL_LR,
    Weights,
    advantage,
    candidate_advantages,
    mean_trust_region_penalty,
    per_state_actor_loss,
    per_state_weights,
    regression_weights,
    scale_advantages,
    std_trust_region_penalty,
    temperature_dual_update,
    weighted_log_likelihood_loss,
)
from sb3_frpo.common.torch_layers import Candidates

if TYPE_CHECKING:
    from sb3_frpo.common.lambda_controllers import LambdaController
    from sb3_frpo.common.objectives import PerStateWeights
    from sb3_frpo.common.policies import CategoricalActor, Critic, GaussianActor, ValueNetwork
    from sb3_frpo.divergences import Divergence

__all__ = ["POLICY_STEPS", "PerStatePolicyStep", "PolicyStep", "ReplayPolicyStep", "Targets", "get_policy_step"]


class Targets(NamedTuple):
    """The no-grad regression targets of one batch (:meth:`PolicyStep.targets`)."""

    #: the bootstrap value of s' in the critics' target ``r + γ(1 - done)·next_value`` (Eq. 34), ``(B, 1)``
    next_values: th.Tensor
    #: V's regression target where it has one (the Monte-Carlo return of Eq. 33), ``(B, 1)``, else None
    value_targets: th.Tensor | None = None
    #: 1 where ``value_targets`` is known, ``(B, 1)``, else None
    value_mask: th.Tensor | None = None


class StepAlgorithm(Protocol):
    """What a policy step reads from its algorithm (``sb3_frpo.common.frpo_base.FRPOBase`` is one)."""

    actor: GaussianActor | CategoricalActor
    critic_target: Critic
    value_net: ValueNetwork | None
    lambda_controller: LambdaController
    divergence: Divergence
    temperature: float
    clip_margin: float
    max_weight: float | None
    advantage_normalization: str
    n_policy_samples: int
    target_divergence: float | None
    std_trust_region: float | None
    mean_trust_region: float | None
    actor_target: GaussianActor | CategoricalActor | None
    log_temperature: th.Tensor
    _clip_bounds: tuple[float | None, float | None]

    @property
    def lambda_(self) -> float: ...

    def _target_q_values(self, observations: PyTorchObs, actions: th.Tensor) -> th.Tensor: ...

    def _value_loss(self, values: th.Tensor, q_targets: th.Tensor, targets: Targets) -> th.Tensor: ...

    def _replay_targets(self, data: Any) -> Targets: ...

    def _get_step_state(self) -> dict[str, th.Tensor]: ...


#: The state a step carries, as ``name -> tensor`` (λ is ``"lambda"``).
State = dict[str, th.Tensor]
#: The floor on σ that the per-state step puts on a Box action space's Gaussian unless ``policy_kwargs`` sets
#: ``min_std`` (``None``: no floor) or ``fixed_std`` (ours; chosen by the exploration study of docs/results.md).
PER_STATE_MIN_STD = 0.1


class PolicyStep(ABC):
    """
    A policy step of FRPO: subclass it, give it a ``name`` and implement :meth:`targets` and :meth:`losses`.

    :cvar name: the value of ``policy_actions`` that selects it
    :cvar uses_value_network: whether the step needs V and its target (Eqs. 33-35)
    :cvar state_names: the state it carries between gradient steps (attributes of the algorithm; ``"lambda"`` is
        the controller's λ)
    """

    name: ClassVar[str]
    uses_value_network: ClassVar[bool]
    state_names: ClassVar[tuple[str, ...]]

    def check_arguments(self, **arguments: Any) -> None:  # noqa: B027  (a hook: by default every argument is fine)
        """Refuse the algorithm's arguments that this step cannot honour (called by the constructor)."""

    def configure_policy_kwargs(self, policy_kwargs: dict[str, Any], action_space: spaces.Space) -> dict[str, Any]:
        """The ``policy_kwargs`` the policy is built with (a copy: the user's dict is left alone)."""
        return dict(policy_kwargs)

    def initial_state(self, algo: StepAlgorithm) -> State:
        """The state of a new model, for the names of :attr:`state_names` that the algorithm does not hold yet."""
        return {}

    @abstractmethod
    def targets(self, algo: StepAlgorithm, data: Any) -> Targets:
        """The no-grad regression targets of a batch: the critics' bootstrap value of s' (Eq. 34) and V's target."""

    @abstractmethod
    def losses(
        self, algo: StepAlgorithm, observations: PyTorchObs, actions: th.Tensor, targets: Targets, state: State
    ) -> tuple[th.Tensor, dict[str, th.Tensor], State]:
        """
        The step's losses on a batch (the actor's, and V's where there is one), with ``state`` as it is before this
        gradient step.

        :return: the sum of the step's losses, its statistics (0-dim tensors) and its new state
        """

    @abstractmethod
    def diagnostics(self, algo: StepAlgorithm, observations: PyTorchObs, actions: th.Tensor) -> dict[str, float]:
        """
        λ, C, the capped share and the mean weight that the current state gives on a batch, read without moving
        any state (for benchmarks' evaluations).
        """

    def __repr__(self) -> str:
        return f"{type(self).__name__}()"


class ReplayPolicyStep(PolicyStep):
    """
    Algorithm 1 of the paper: the replayed actions, the advantage ``A = min_i Q̂_i(s, a) - V(s)`` (Eq. 32), the
    weights of Eq. (22) with the clip of line 10, λ by Eq. (31), the weighted log-likelihood of Eq. (27), V on its
    algorithm's target (Eq. 33 online, Eq. 35 offline) and the critics on ``r + γV̂(s')``.
    """

    name = "replay"
    uses_value_network = True
    state_names = ("lambda", "adv_running_var", "adv_update_count")

    def check_arguments(self, **arguments: Any) -> None:
        for key in (
            "target_divergence",
            "std_trust_region",
            "target_policy_interval",
            "target_policy_tau",
            "mean_trust_region",
        ):
            if arguments.get(key) is not None:
                raise ValueError(f"{key} controls the per-state policy step: it needs policy_actions='policy'")

    def targets(self, algo: StepAlgorithm, data: Any) -> Targets:
        return algo._replay_targets(data)

    def weights(
        self, algo: StepAlgorithm, q_targets: th.Tensor, values: th.Tensor, state: State, update: bool = True
    ) -> tuple[th.Tensor, Weights, State]:
        """
        Algorithm 1, lines 8-11: the advantage (Eq. 32), y, the clip, the weights, then λ's new value (Eq. 31).
        ``update=False`` reads the weights the current state gives (the advantage scale does not move).

        :return: the advantages, the weights and the new state
        """
        with th.no_grad():
            advantages = advantage(q_targets, values.detach())  # Eq. (32)
            scaled, running_var, count = scale_advantages(
                advantages, algo.advantage_normalization, state["adv_running_var"], state["adv_update_count"], update
            )
            weights = regression_weights(  # Eq. (22) with line 10's clip and the weight cap
                scaled,
                state["lambda"],
                algo.temperature,
                algo.divergence,
                algo.clip_margin,
                algo.max_weight,
                bounds=algo._clip_bounds,
            )
            new_lambda = algo.lambda_controller.next_lambda(weights.clip_ratio)  # Eq. (31)
        return advantages, weights, {"lambda": new_lambda, "adv_running_var": running_var, "adv_update_count": count}

    def losses(
        self, algo: StepAlgorithm, observations: PyTorchObs, actions: th.Tensor, targets: Targets, state: State
    ) -> tuple[th.Tensor, dict[str, th.Tensor], State]:
        assert algo.value_net is not None
        values = algo.value_net(observations)
        q_targets = algo._target_q_values(observations, actions)
        advantages, weights, new_state = self.weights(algo, q_targets, values, state)  # lines 8-11
        value_loss = algo._value_loss(values, q_targets, targets)  # line 12: Eq. (33) online, Eq. (35) offline
        actor_loss = weighted_log_likelihood_loss(algo.actor.log_prob(observations, actions), weights.weights)  # Eq. (27)
        stats = {
            "actor_loss": actor_loss.detach(),
            "value_loss": value_loss.detach(),
            "lambda": new_state["lambda"],
            "clip_ratio": weights.clip_ratio,
            "weight_mean": weights.weights.mean(),
            "weight_capped_ratio": weights.capped_ratio,
            "advantage_mean": advantages.mean(),
            "advantage_std": advantages.std(unbiased=False),
            "weight_max": weights.weights.max(),
        }
        return value_loss + actor_loss, stats, new_state

    def diagnostics(self, algo: StepAlgorithm, observations: PyTorchObs, actions: th.Tensor) -> dict[str, float]:
        assert algo.value_net is not None
        with th.no_grad():
            q_targets, values = algo._target_q_values(observations, actions), algo.value_net(observations)
            _, weights, _ = self.weights(algo, q_targets, values, algo._get_step_state(), update=False)
        return {
            "lambda": algo.lambda_,
            "clip_ratio": float(weights.clip_ratio),
            "weight_capped_ratio": float(weights.capped_ratio),
            "weight_mean": float(weights.weights.mean()),
            "temperature": algo.temperature,
        }


class PerStatePolicyStep(PolicyStep):
    """
    The per-state step (ours, docs/objective.md, (P1)-(P7)): Eq. (22) at actions of the current policy π_k —
    ``n_policy_samples`` samples for Box actions, every action for Discrete ones (the actor's ``candidates``) — with
    λ(s) solved exactly per state, fitted by Eq. (27) on those actions; the critics evaluate the current policy,
    ``r + γ(1 - done) E_{a'~π}[min_i Q̂_i(s', a')]``. Its arguments on the algorithm: ``n_policy_samples``,
    ``target_divergence`` (τ's dual step, (P5)), ``std_trust_region`` (σ's trust region, (P6)), a target policy π̂
    in π_k's place (``target_policy_interval`` or ``target_policy_tau``) and ``mean_trust_region`` ((P7)).
    """

    name = "policy"
    uses_value_network = False
    state_names = (
        "adv_running_var",
        "adv_update_count",
        "log_temperature",
        "log_std_reference",
        "log_std_multiplier",
        "log_mean_multiplier",
    )

    def check_arguments(self, **arguments: Any) -> None:
        max_weight = arguments.get("max_weight")
        if max_weight is not None and max_weight < 1.0:
            raise ValueError(
                f"max_weight must be at least 1 with policy_actions='policy' (the weights average 1), got {max_weight!r}"
            )

    def configure_policy_kwargs(self, policy_kwargs: dict[str, Any], action_space: spaces.Space) -> dict[str, Any]:
        # No V and no Monte-Carlo returns in this step: any SB3 replay buffer works (HerReplayBuffer too).
        kwargs = {"value_network": False, **policy_kwargs}
        if isinstance(action_space, spaces.Box) and "fixed_std" not in kwargs:
            # Without a floor the fit shrinks σ to 0.015 by 40k Hopper-v5 steps (docs/results.md, "Exploration")
            kwargs.setdefault("min_std", PER_STATE_MIN_STD)
        return kwargs

    def targets(self, algo: StepAlgorithm, data: Any) -> Targets:
        with th.no_grad():  # (P4): one sample of π_θ at s' (Box), or the exact sum over every action (Discrete)
            return Targets(algo.actor.policy_value(algo.critic_target, data.next_observations))

    def candidate_weights(
        self, algo: StepAlgorithm, observations: PyTorchObs, state: State, update: bool = True
    ) -> tuple[Candidates, th.Tensor, PerStateWeights, State]:
        """
        The candidate actions of π_k, their advantages within each state (P1) and weights (P2), and the new state
        (the advantage scale; τ after its dual step (P5) with ``target_divergence``). ``update=False`` moves nothing.

        :return: the candidates (``log π_θ`` with gradient), the advantages ``(B, N)``, the weights, the new state
        """
        # the actions of π_k, or of the target policy π̂ where there is one (MPO as acme implements it)
        candidates = algo.actor.candidates(observations, algo.n_policy_samples, algo.actor_target)  # type: ignore[arg-type]
        with th.no_grad():
            q = algo.critic_target.candidate_q_values(observations, candidates).min(dim=-1).values  # min_i Q̂_i(s, a_i)
            advantages = candidate_advantages(q, candidates.probs)  # (P1): A = Q̂ - V^{π_k} within the state
            scaled, running_var, count = scale_advantages(
                advantages, algo.advantage_normalization, state["adv_running_var"], state["adv_update_count"], update
            )
            log_temperature = state["log_temperature"]
            weights = per_state_weights(  # (P2): λ(s) exact per state
                scaled,
                algo.divergence,
                th.exp(log_temperature),
                algo.clip_margin,
                probs=candidates.probs,
                max_weight=algo.max_weight,
            )
            if update and algo.target_divergence is not None:  # (P5): τ grows when D_f > ε
                log_temperature = temperature_dual_update(
                    log_temperature,
                    weights.extras.divergence,
                    algo.target_divergence,
                    TEMPERATURE_DUAL_LR,
                    LOG_TEMPERATURE_BOUNDS,
                )
        new_state = {**state, "adv_running_var": running_var, "adv_update_count": count, "log_temperature": log_temperature}
        return candidates, advantages, weights, new_state

    def losses(
        self, algo: StepAlgorithm, observations: PyTorchObs, actions: th.Tensor, targets: Targets, state: State
    ) -> tuple[th.Tensor, dict[str, th.Tensor], State]:
        candidates, advantages, weights, new_state = self.candidate_weights(algo, observations, state)
        actor_loss = per_state_actor_loss(candidates.log_prob, weights.weights, candidates.probs)  # (P3): Eq. (27)
        if algo.std_trust_region is not None:  # (P6): σ held near its lagged average
            penalty, reference, multiplier = std_trust_region_penalty(
                th.log(cast("GaussianActor", algo.actor).get_std()),  # Box actions: the arguments checked it
                state["log_std_reference"],
                state["log_std_multiplier"],
                algo.std_trust_region,
            )
            actor_loss = actor_loss + penalty
            new_state.update(log_std_reference=reference, log_std_multiplier=multiplier)
        if algo.mean_trust_region is not None:  # (P7): the mean held near the target policy's, per action dimension
            assert candidates.mean is not None and candidates.prior_mean is not None
            assert candidates.prior_log_std is not None
            penalty, mean_multiplier = mean_trust_region_penalty(
                candidates.mean,
                candidates.prior_mean,
                candidates.prior_log_std,
                state["log_mean_multiplier"],
                algo.mean_trust_region,
            )
            actor_loss = actor_loss + penalty
            new_state["log_mean_multiplier"] = mean_multiplier
        stats = {
            "actor_loss": actor_loss.detach(),
            "lambda": weights.extras.lambdas.mean(),
            "clip_ratio": weights.extras.clip_ratio,
            "weight_capped_ratio": weights.extras.capped_ratio,
            "policy_divergence": weights.extras.divergence,
            "weight_ess": weights.extras.ess,
            "temperature": th.exp(new_state["log_temperature"]),
            "advantage_std": advantages.std(unbiased=False),
            "weight_max": weights.weights.max(),
        }
        return actor_loss, stats, new_state

    def diagnostics(self, algo: StepAlgorithm, observations: PyTorchObs, actions: th.Tensor) -> dict[str, float]:
        with th.no_grad():
            _, _, weights, _ = self.candidate_weights(algo, observations, algo._get_step_state(), update=False)
        return {
            "lambda": float(weights.extras.lambdas.mean()),
            "clip_ratio": float(weights.extras.clip_ratio),
            "weight_capped_ratio": float(weights.extras.capped_ratio),
            "weight_mean": float(weights.weights.mean()),
            "weight_ess": float(weights.extras.ess),
            "temperature": float(th.exp(algo.log_temperature)),
        }


#: The steps by their ``policy_actions`` name.
POLICY_STEPS: dict[str, type[PolicyStep]] = {"replay": ReplayPolicyStep, "policy": PerStatePolicyStep}


def get_policy_step(policy_actions: str | PolicyStep) -> PolicyStep:
    """``"replay"``, ``"policy"`` or a :class:`PolicyStep` instance, as a step."""
    if isinstance(policy_actions, PolicyStep):
        return policy_actions
    if isinstance(policy_actions, str) and policy_actions in POLICY_STEPS:
        return POLICY_STEPS[policy_actions]()
    raise ValueError(
        f"unknown policy_actions {policy_actions!r}; choose one of {list(POLICY_STEPS)} or pass a PolicyStep instance"
    )
