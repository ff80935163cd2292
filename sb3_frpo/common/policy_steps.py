"""
The policy step of FRPO as an object, the way a :class:`~sb3_frpo.divergences.Divergence` or a λ controller is one:
it owns its arguments (and their checks), its state, how that state is saved, and what it does after each gradient
step; the algorithm knows none of its knobs.

- :class:`PerStateStep` (``policy_step="per_state"``, ``FRPO``'s default; ours, docs/objective.md):
  actions of the current policy at each replayed state, λ(s) solved exactly per state, no V; the critics evaluate the
  current policy. ``FRPO(policy_step=PerStateStep(n_samples=16))``.
- :class:`ReplayStep` (``policy_step="replay"``; OfflineFRPO's only step): **the paper's Algorithm 1 as written**.
  The replayed actions, weighted by Eq. (22) with one scalar λ steered by Eq. (31), V regressed on Monte-Carlo
  returns online (Eq. 33) or by an expectile offline (Eq. 35), the critics on ``r + γV̂(s')``.

One gradient step reads in two methods, in order, as SAC's ``train()`` does: :meth:`PolicyStep.gradient_step` (the
targets, the losses, one optimizer step, the new state, the Polyak update) and the step's own :meth:`PolicyStep.losses`
(every loss: the critics', V's where there is one, the weights and the policy's). ``losses`` is pure: it takes the
step's state (a dict of tensors: λ, the advantage scale, τ, σ's reference and multiplier) and returns the losses,
statistics and the new state, which ``gradient_step`` applies (as rlax's ``mpo_ops`` returns its new dual
variables); it is what ``compile_update`` compiles. The state tensors are attributes of
the step (:attr:`PolicyStep.state_names`; λ, ``"lambda"``, is its λ controller's), saved with the model
as ``policy_step.<name>``; the step itself is rebuilt on load from its class and
:meth:`PolicyStep.get_constructor_parameters` (as SB3 rebuilds the policy from ``policy_class`` and
``policy_kwargs``). A user-defined step subclasses :class:`PolicyStep`; its own state saves and loads the same way.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from typing import TYPE_CHECKING, Any, ClassVar, Protocol, cast

import torch as th
from gymnasium import spaces
from stable_baselines3.common.type_aliases import PyTorchObs

from sb3_frpo.common.lambda_controllers import (
    PAPER_LAMBDA_LR,
    PAPER_TARGET_CLIP_RATIO,
    ClipRatioController,
    LambdaController,
)
from sb3_frpo.common.objectives import (
    ADVANTAGE_NORMALIZATIONS,
    AWR_MAX_WEIGHT,
    AWR_TD_LAMBDA,
    DEFAULT_CLIP_MARGIN,
    LOG_TEMPERATURE_BOUNDS,
    MEAN_TRUST_INIT_LOG_MULTIPLIER,
    TEMPERATURE_DUAL_LR,
    Weights,
    action_bound_loss,
    advantage,
    candidate_advantages,
    clip_bounds,
    matching_clip_margin,
    mean_trust_region_penalty,
    per_state_actor_loss,
    per_state_weights,
    q_target,
    regression_weights,
    scale_advantages,
    scaled_critic_loss,
    std_trust_region_penalty,
    temperature_dual_update,
    weighted_log_likelihood_loss,
)
from sb3_frpo.common.torch_layers import Candidates
from sb3_frpo.common.utils import check_finite_scalar
from sb3_frpo.common.value_objectives import Targets  # re-exported: the steps' targets are V's objective's

if TYPE_CHECKING:
    from sb3_frpo.common.fused import FusedActorUpdate
    from sb3_frpo.common.objectives import PerStateWeights
    from sb3_frpo.common.policies import CategoricalActor, Critic, FRPOPolicy, GaussianActor, ValueNetwork
    from sb3_frpo.common.value_objectives import ValueObjective
    from sb3_frpo.divergences import Divergence

__all__ = [
    "POLICY_STEPS",
    "STEP_NAMES",
    "PerStatePolicyStep",
    "PerStateStep",
    "PolicyStep",
    "ReplayPolicyStep",
    "ReplayStep",
    "Targets",
    "WeightedStep",
    "get_policy_step",
    "make_policy_step",
]


class StepAlgorithm(Protocol):
    """What a policy step reads from its algorithm (``sb3_frpo.common.frpo_base.FRPOBase`` is one)."""

    #: the networks' owner: its ``optimizer`` (one, every network's parameter groups) and ``value_output_scale``
    policy: FRPOPolicy
    actor: GaussianActor | CategoricalActor
    critic: Critic
    critic_target: Critic
    value_net: ValueNetwork | None
    value_target: ValueNetwork | None
    #: V's targets and loss, the online/offline axis (sb3_frpo.common.value_objectives): the replay step's
    value_objective: ValueObjective
    #: the f-divergence of Eq. (22): the algorithm's (``FRPO(divergence=...)``), which every step weighs by
    divergence: Divergence
    actor_target: GaussianActor | CategoricalActor | None
    action_space: spaces.Space
    device: th.device
    gamma: float
    #: gradient steps taken (SB3's counter)
    _n_updates: int

    def mixed_precision(self) -> th.autocast:
        """The gradient step's autocast (``precision``): bfloat16 matrix products, or a disabled context."""

    def step_losses(self) -> Any:
        """The step's :meth:`PolicyStep.losses` as the gradient step calls it (compiled with ``compile_update``)."""

    def update_targets(self) -> None:
        """Algorithm 1, line 14: the Polyak averages of the target networks, every ``target_update_interval`` steps."""


#: The state a step carries, as ``name -> tensor`` (λ is ``"lambda"``).
State = dict[str, th.Tensor]
#: The floor on σ that the per-state step puts on a Box action space's Gaussian unless ``policy_kwargs`` sets
#: ``min_std`` (``None``: no floor) or ``fixed_std`` (ours; chosen by the exploration study of docs/results_online.md).
PER_STATE_MIN_STD = 0.1


class PolicyStep(ABC):
    """
    A policy step of FRPO: subclass it, give it a ``name`` and implement :meth:`targets`, :meth:`losses` and
    :meth:`diagnostics` (:meth:`gradient_step` takes the optimizer step on what :meth:`losses` returns). Its
    arguments are its constructor's (returned by :meth:`get_constructor_parameters`, which
    rebuilds it on load), its state the tensors named by :attr:`state_names` (attributes of the step, made by
    :meth:`initial_state` when the model is set up, saved with the model).

    :cvar name: the step's name (``model.policy_actions``; ``"policy"`` is the per-state step's)
    :cvar uses_value_network: whether the step needs V and its target (Eqs. 33-35)
    :cvar state_names: the state it carries between gradient steps: its own tensors, and ``"lambda"`` for the λ of
        its :attr:`lambda_controller`
    """

    name: ClassVar[str]
    uses_value_network: ClassVar[bool]
    state_names: ClassVar[tuple[str, ...]]
    #: the step's λ controller, where it has a scalar λ (``"lambda"`` in :attr:`state_names`); saved with the model
    #: by its state_dict, as ``lambda_controller``
    lambda_controller: LambdaController | None = None

    def get_constructor_parameters(self) -> dict[str, Any]:
        """The arguments that rebuild this step (``type(step)(**step.get_constructor_parameters())``)."""
        return {}

    @property
    def own_state_names(self) -> tuple[str, ...]:
        """The names of :attr:`state_names` that are the step's own tensors (all but the controller's λ)."""
        return tuple(name for name in self.state_names if name != "lambda")

    def configure_policy_kwargs(self, policy_kwargs: dict[str, Any], action_space: spaces.Space) -> dict[str, Any]:
        """The ``policy_kwargs`` the policy is built with (a copy: the user's dict is left alone)."""
        return dict(policy_kwargs)

    def initial_state(self, algo: StepAlgorithm) -> State:
        """The state of a new model: a tensor for each of :attr:`own_state_names`, on the algorithm's device."""
        return {}

    def setup(self, algo: StepAlgorithm) -> None:
        """
        After the policy is built (a new model, or a loaded one before its saved state is put back): the state
        tensors the step does not hold yet, from :meth:`initial_state`.
        """
        if self.lambda_controller is not None:  # λ's sign from the divergence's domain (Sec. 3.5), λ on the device
            self.lambda_controller.setup(algo.divergence, algo.device)
        missing = [name for name in self.own_state_names if getattr(self, name, None) is None]
        if missing:
            initial = self.initial_state(algo)
            for name in missing:
                setattr(self, name, initial[name])

    def get_state(self, algo: StepAlgorithm) -> State:
        """The step's state as it is now (``"lambda"``: its controller's λ)."""
        return {name: self._controller().lambda_ if name == "lambda" else getattr(self, name) for name in self.state_names}

    def set_state(self, algo: StepAlgorithm, state: State) -> None:
        """Apply the new state that :meth:`losses` returned."""
        for name, value in state.items():
            if name == "lambda":
                self._controller().lambda_ = value
            else:
                setattr(self, name, value)

    def _controller(self) -> LambdaController:
        if self.lambda_controller is None:
            raise TypeError(f"{type(self).__name__} carries 'lambda' in its state_names: it needs a lambda_controller")
        return self.lambda_controller

    #: whether the step forms its critic-side and its policy losses apart (:meth:`critic_losses`,
    #: :meth:`actor_losses`), as AWR's data loop trains them in separate phases; without it each phase takes the
    #: joint :meth:`losses` and drops the other networks' gradients
    splits_phases: ClassVar[bool] = False

    def critic_losses(
        self, algo: StepAlgorithm, observations: PyTorchObs, actions: th.Tensor, targets: Targets
    ) -> tuple[th.Tensor, dict[str, th.Tensor]]:
        """
        With :attr:`splits_phases`: the part of :meth:`losses` that trains networks other than the actor (V's, where
        the step has one), for the critic phase of AWR's data loop, beside the critics' own loss (Eq. 34).

        :return: the loss (0 where there is none) and its statistics
        """
        raise NotImplementedError(f"{type(self).__name__} does not split its losses by phase (splits_phases)")

    def actor_losses(self, algo: StepAlgorithm, data: Any, state: State) -> tuple[th.Tensor, dict[str, th.Tensor], State]:
        """
        With :attr:`splits_phases`: the part of :meth:`losses` that trains the actor, on a batch ``data`` of the
        buffer, with the other networks read without gradient (the actor phase of AWR's data loop).

        :return: the actor's loss, its statistics and the step's new state
        """
        raise NotImplementedError(f"{type(self).__name__} does not split its losses by phase (splits_phases)")

    def before_train(self, algo: StepAlgorithm) -> None:  # noqa: B027  (a hook: by default nothing)
        """Called at the start of each ``train()`` (each data-collection iteration), before its gradient steps."""

    def after_update(self, algo: StepAlgorithm) -> None:  # noqa: B027  (a hook: by default nothing)
        """Called after each gradient step's optimizer step (``algo._n_updates`` counts it), before the Polyak update."""

    @abstractmethod
    def targets(self, algo: StepAlgorithm, data: Any) -> Targets:
        """The no-grad regression targets of a batch: the critics' bootstrap value of s' (Eq. 34) and V's target."""

    def gradient_step(self, algo: StepAlgorithm, data: Any, moves: tuple[str, ...] | None = None) -> dict[str, th.Tensor]:
        """
        One gradient step on the mini-batch ``data`` (Algorithm 1, line 7 drew it), in order: the no-grad targets,
        every loss (:meth:`losses`), one optimizer step for every network, the step's new state, the Polyak update.

        :param moves: only the optimizer's parameter groups of these names move (AWR's data loop for a step without
            :attr:`splits_phases`): the others' gradients are dropped before the optimizer's step, which skips
            parameters without one, and the new state is kept only where the actor moves. ``None``: every network
        :return: the step's statistics (0-dim tensors; keys ending in ``_max`` are logged as maxima)
        """
        with algo.mixed_precision():  # the networks return float32: every loss and target is formed in float32
            targets = self.targets(algo, data)  # lines 8-9: the critics' bootstrap value of s' (Eq. 34), V's target
            loss, stats, new_state = algo.step_losses()(  # lines 8-13 and 15: every loss, the new state
                algo, data.observations, data.actions, data.rewards, data.dones, targets, self.get_state(algo)
            )
        # Lines 12, 13 and 15 in one step: the losses touch disjoint parameters and their targets carry no gradient,
        # so one backward of their sum gives each network exactly its own loss's gradient.
        optimizer = algo.policy.optimizer
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        if moves is not None:  # a phase of AWR's data loop
            for group in optimizer.param_groups:
                if group.get("name") not in moves:
                    for param in group["params"]:
                        param.grad = None
        optimizer.step()
        if moves is None or "actor" in moves:
            self.set_state(algo, new_state)  # λ (line 11), the advantage scale, τ and σ's reference
        algo._n_updates += 1
        self.after_update(algo)  # the per-state step's π̂ (ours, after acme's MPO), if it has one
        algo.update_targets()  # line 14: Polyak averages of Q̂ and V̂
        return stats

    def critic_loss(
        self,
        algo: StepAlgorithm,
        observations: PyTorchObs,
        actions: th.Tensor,
        rewards: th.Tensor,
        dones: th.Tensor,
        targets: Targets,
    ) -> th.Tensor:
        """The twin critics' loss on ``r + γ(1 − done)·next_value`` (Eq. 34; in AWR's value units where V has them)."""
        y = q_target(rewards, dones, targets.next_values, algo.gamma)  # Eq. (34)
        return scaled_critic_loss(algo.critic.q_values(observations, actions), y, algo.policy.value_output_scale)

    @abstractmethod
    def losses(
        self,
        algo: StepAlgorithm,
        observations: PyTorchObs,
        actions: th.Tensor,
        rewards: th.Tensor,
        dones: th.Tensor,
        targets: Targets,
        state: State,
    ) -> tuple[th.Tensor, dict[str, th.Tensor], State]:
        """
        Every loss of one gradient step on a batch, in order (the critics', V's where the step has one, the
        policy's), with ``state`` as it is before this gradient step and ``targets`` from :meth:`targets`. Pure: it
        moves nothing (:meth:`gradient_step` applies the new state), which is what lets ``compile_update`` compile it.

        :return: the sum of the losses, the statistics (0-dim tensors) and the step's new state
        """

    @abstractmethod
    def diagnostics(self, algo: StepAlgorithm, observations: PyTorchObs, actions: th.Tensor) -> dict[str, float]:
        """
        λ, C, the capped share and the mean weight that the current state gives on a batch, read without moving
        any state (for benchmarks' evaluations).
        """

    def __repr__(self) -> str:
        arguments = ", ".join(f"{k}={v!r}" for k, v in self.get_constructor_parameters().items())
        return f"{type(self).__name__}({arguments})"


class WeightedStep(PolicyStep):
    """
    A step that weighs actions by Eq. (22), ``w = (f*)'((A − λ)/τ)``, with line 10's clip and a weight cap: the
    arguments of those weights, which both of FRPO's steps take (a subclass adds its own).

    :param temperature: τ > 0 of Eq. (22) (the paper's online value, and AWR's: 1)
    :param clip_margin: ε > 0, how far below an upper bound of dom f* line 10 clips y; or ``"auto"`` (ours): the ε
        at which the clipped weight equals ``max_weight`` (for a divergence whose dom f* has an upper bound)
    :param max_weight: cap on a weight (AWR: 20; ``None``: no cap)
    :param advantage_normalization: how the advantage is scaled before Eq. (22): ``"running_std"`` (default, divided
        by a running std), ``"batch_std"`` (the mini-batch's) or ``"none"``
    """

    def __init__(
        self,
        temperature: float = 1.0,
        clip_margin: float | str = DEFAULT_CLIP_MARGIN,
        max_weight: float | None = AWR_MAX_WEIGHT,
        advantage_normalization: str = "running_std",
    ):
        check_finite_scalar("temperature", temperature, 0.0)
        if max_weight is not None:
            check_finite_scalar("max_weight", max_weight, 0.0)
        if isinstance(clip_margin, str):
            if clip_margin != "auto":
                raise ValueError(f"clip_margin must be a positive number or 'auto', got {clip_margin!r}")
        else:
            check_finite_scalar("clip_margin", clip_margin, 0.0)
        if advantage_normalization not in ADVANTAGE_NORMALIZATIONS:
            raise ValueError(
                f"unknown advantage_normalization {advantage_normalization!r}; choose one of {list(ADVANTAGE_NORMALIZATIONS)}"
            )
        self.temperature = float(temperature)
        self.clip_margin: float | str = clip_margin if clip_margin == "auto" else float(clip_margin)
        self.max_weight = None if max_weight is None else float(max_weight)
        self.advantage_normalization = advantage_normalization
        #: ε as used (``"auto"`` resolved against the divergence) and where line 10 clips: set by :meth:`setup`
        self.margin = DEFAULT_CLIP_MARGIN if clip_margin == "auto" else float(clip_margin)
        self.clip_bounds: tuple[float | None, float | None] = (None, None)

    def weight_parameters(self) -> dict[str, Any]:
        """The arguments of this class, for a subclass's :meth:`get_constructor_parameters`."""
        return dict(
            temperature=self.temperature,
            clip_margin=self.clip_margin,
            max_weight=self.max_weight,
            advantage_normalization=self.advantage_normalization,
        )

    def setup(self, algo: StepAlgorithm) -> None:
        # Which side of dom f* clips (Algorithm 1, line 10) is fixed by the divergence: once.
        domain = algo.divergence.domain
        if self.clip_margin == "auto":  # ours: the clip at an upper bound and the weight cap at the same weight
            upper = domain[1] != float("inf")
            cap = self.max_weight
            self.margin = matching_clip_margin(algo.divergence, cap) if upper and cap else DEFAULT_CLIP_MARGIN
        self.clip_bounds = clip_bounds(domain, self.margin)
        super().setup(algo)


class ReplayStep(WeightedStep):
    """
    **The paper's Algorithm 1 as written** (``policy_step="replay"``): the replayed actions, the advantage
    ``A = min_i Q̂_i(s, a) - V(s)`` (Eq. 32), the weights of Eq. (22) with the clip of line 10, λ by Eq. (31), the
    weighted log-likelihood of Eq. (27), V on its algorithm's target (Eq. 33 online, Eq. 35 offline) and the critics
    on ``r + γV̂(s')``. Its arguments: the advantage (Eq. 32's, or AWR's), the weights' (:class:`WeightedStep`), λ's
    controller, and AWR's action-bound penalty.
    """

    name = "replay"
    uses_value_network = True
    state_names = ("lambda", "adv_running_var", "adv_update_count")
    #: ``advantage``: Eq. (32)'s ``min_i Q̂_i(s, a) − V(s)``, or AWR's ``R^λ(s) − V(s)``
    ADVANTAGES = ("q", "td_lambda")
    adv_running_var: th.Tensor
    adv_update_count: th.Tensor

    #: ``weighting``: the weights of Eq. (22) from the advantage (Algorithm 1), or one of the controls (ours)
    WEIGHTINGS = ("advantage", "uniform", "state", "within_state", "shuffled")
    #: actions of the policy per state in the controls' ``b(s) = E_{a~π}[min_i Q̂_i(s, a)] − V(s)``
    STATE_BASELINE_ACTIONS = 8

    def __init__(
        self,
        advantage: str = "q",
        td_lambda: float = AWR_TD_LAMBDA,
        weighting: str = "advantage",
        temperature: float = 1.0,
        clip_margin: float | str = DEFAULT_CLIP_MARGIN,
        max_weight: float | None = AWR_MAX_WEIGHT,
        advantage_normalization: str = "running_std",
        target_clip_ratio: float | None = None,
        lambda_lr: float | None = None,
        lambda_init: float | None = None,
        lambda_controller: LambdaController | None = None,
        action_bound_penalty: float | None = None,
    ):
        """
        :param advantage: ``"q"`` (default): Eq. (32), ``A = min_i Q̂_i(s, a) − V(s)``. ``"td_lambda"``: AWR's
            advantage (Peng et al., 2019; xbpeng/awr ``learning/awr_agent.py``, ``_update``): at every
            data-collection iteration (each ``train()`` call: use it with AWR's data loop, ``train_freq`` of
            thousands of steps) the TD(λ) return ``R^λ`` of every row of the buffer is recomputed with the current V,
            ``A = R^λ(s) − V(s)`` is z-scored over the buffer (AWR's scaling: the algorithm's
            ``advantage_normalization`` applies to Eq. (32)'s advantage only) and held for the iteration's gradient
            steps, and V regresses on ``R^λ`` instead of Eq. (33)'s Monte-Carlo return (AWR's critic). Online only
            (:class:`~sb3_frpo.common.buffers.MonteCarloReplayBuffer`)
        :param td_lambda: λ of the TD(λ) returns in [0, 1] (AWR: 0.95; 1 is the Monte-Carlo return)
        :param weighting: what the regression weights respond to. ``"advantage"`` (default): Algorithm 1, Eq. (22) of
            the advantage. The others are controls (ours, docs/objective.md, "Controls of the weights"), each
            changing only the weights: ``"uniform"``, ``w ≡ 1`` (behaviour cloning of the buffer; λ does not move);
            ``"state"``, Eq. (22) of ``b(s) = E_{a~π}[min_i Q̂_i(s, a)] − V(s)`` alone (the part of Eq. (32)'s
            advantage that depends on the state; ``STATE_BASELINE_ACTIONS`` actions of the policy as it acts);
            ``"within_state"``, Eq. (22) of ``A − b(s)`` alone; ``"shuffled"``, the weights of the advantage
            permuted across the mini-batch's rows (the same distribution, the pairing with the actions broken).
            ``"state"`` and ``"within_state"`` need Eq. (32)'s advantage (``advantage="q"``) and Box actions
        :param temperature: see :class:`WeightedStep` (also ``clip_margin``, ``max_weight``, ``advantage_normalization``)
        :param target_clip_ratio: C_target in (0, 1) of Eq. (31), the clipping ratio λ steers toward (``None``: the
            paper's 0.15)
        :param lambda_lr: β of Eq. (31), λ's step size (``None``: the paper's 0.1)
        :param lambda_init: the initial λ (``None``: 0)
        :param lambda_controller: a :class:`~sb3_frpo.common.lambda_controllers.LambdaController` in place of Eq. (31)'s
            (e.g. ``FixedLambda(0.0)``); it then owns λ, and the three arguments above stay ``None``
        :param action_bound_penalty: AWR's penalty on the Gaussian mean outside [-1, 1] (xbpeng/awr
            ``learning/awr_agent.py``, ``action_bound_weight`` 10), added to Eq. (27) for Box actions. ``None``: none
        """
        super().__init__(temperature, clip_margin, max_weight, advantage_normalization)
        if advantage not in self.ADVANTAGES:
            raise ValueError(f"unknown advantage {advantage!r}; choose one of {list(self.ADVANTAGES)}")
        if isinstance(td_lambda, bool) or not isinstance(td_lambda, int | float) or not 0.0 <= td_lambda <= 1.0:
            raise ValueError(f"td_lambda must be a number in [0, 1], got {td_lambda!r}")
        if weighting not in self.WEIGHTINGS:
            raise ValueError(f"unknown weighting {weighting!r}; choose one of {list(self.WEIGHTINGS)}")
        if weighting in ("state", "within_state") and advantage != "q":
            raise ValueError(f"weighting={weighting!r} splits Eq. (32)'s advantage: it needs advantage='q', got {advantage!r}")
        if action_bound_penalty is not None:
            check_finite_scalar("action_bound_penalty", action_bound_penalty, 0.0)
        shortcuts = {"target_clip_ratio": target_clip_ratio, "lambda_lr": lambda_lr, "lambda_init": lambda_init}
        if lambda_controller is None:  # Eq. (31) with the paper's values where not given (it validates them)
            lambda_controller = ClipRatioController(
                PAPER_TARGET_CLIP_RATIO if target_clip_ratio is None else target_clip_ratio,
                PAPER_LAMBDA_LR if lambda_lr is None else lambda_lr,
                0.0 if lambda_init is None else lambda_init,
            )
        elif not isinstance(lambda_controller, LambdaController):
            raise TypeError(
                f"lambda_controller must be a sb3_frpo.LambdaController (e.g. ClipRatioController, FixedLambda), "
                f"got {type(lambda_controller).__name__}"
            )
        elif any(value is not None for value in shortcuts.values()):
            given = ", ".join(f"{name}={value!r}" for name, value in shortcuts.items() if value is not None)
            raise ValueError(f"{given}: with lambda_controller={lambda_controller!r}, give them to the controller")
        self.advantage = advantage
        self.td_lambda = float(td_lambda)
        self.weighting = weighting
        self.lambda_controller = lambda_controller
        self.action_bound_penalty = None if action_bound_penalty is None else float(action_bound_penalty)

    def get_constructor_parameters(self) -> dict[str, Any]:
        controller = self.lambda_controller
        assert controller is not None
        parameters: dict[str, Any] = {"advantage": self.advantage, "td_lambda": self.td_lambda}
        if self.weighting != "advantage":
            parameters["weighting"] = self.weighting
        return {
            **parameters,
            **self.weight_parameters(),
            # a new controller of the same class and arguments (its λ is saved apart, by its state_dict)
            "lambda_controller": type(controller)(**controller.get_constructor_parameters()),
            "action_bound_penalty": self.action_bound_penalty,
        }

    def configure_policy_kwargs(self, policy_kwargs: dict[str, Any], action_space: spaces.Space) -> dict[str, Any]:
        if self.weighting in ("state", "within_state") and not isinstance(action_space, spaces.Box):
            raise ValueError(f"weighting={self.weighting!r} samples the Gaussian policy's actions: it needs Box actions")
        return super().configure_policy_kwargs(policy_kwargs, action_space)

    def baseline_for(self, algo: StepAlgorithm, observations: PyTorchObs, values: th.Tensor) -> th.Tensor | None:
        """The batch's :meth:`state_baseline` where ``weighting`` reads it, else ``None``."""
        if self.weighting not in ("state", "within_state"):
            return None
        return self.state_baseline(algo, observations, values)

    def state_baseline(self, algo: StepAlgorithm, observations: PyTorchObs, values: th.Tensor) -> th.Tensor:
        """
        ``b(s) = E_{a~π}[min_i Q̂_i(s, a)] − V(s)`` (ours, as the replay step's readings define it): the mean over
        :attr:`STATE_BASELINE_ACTIONS` actions of the policy as it acts (``actor(s)``: clipped where it clips its
        actions), shape ``(B, 1)``, no gradient.
        """
        n = self.STATE_BASELINE_ACTIONS
        with th.no_grad():
            actor = cast("GaussianActor", algo.actor)
            mean, log_std = actor.mean_log_std(observations)
            actions = actor.sample(mean, log_std, n)  # (B, n, d)
            if actor.clip_actions:
                actions = actions.clamp(-1.0, 1.0)
            b, d = mean.shape
            repeated = cast(th.Tensor, observations).repeat_interleave(n, dim=0)
            q = algo.critic_target.q_values(repeated, actions.reshape(b * n, d)).min(dim=1).values.reshape(b, n)
            return q.mean(dim=1, keepdim=True) - values.detach()

    def initial_state(self, algo: StepAlgorithm) -> State:
        return {"adv_running_var": th.ones((), device=algo.device), "adv_update_count": th.zeros((), device=algo.device)}

    def before_train(self, algo: StepAlgorithm) -> None:
        if self.advantage != "td_lambda":
            return
        buffer: Any = getattr(algo, "replay_buffer", None)
        if not callable(getattr(buffer, "compute_td_lambda", None)):
            raise TypeError(
                f"ReplayStep(advantage='td_lambda') recomputes AWR's returns over the replay buffer: it needs FRPO's "
                f"MonteCarloReplayBuffer, got {type(buffer).__name__}"
            )
        assert algo.value_net is not None
        value_net = algo.value_net

        def values(obs: Any) -> Any:
            out = []
            with th.no_grad():
                for start in range(0, len(obs), 8192):
                    batch = th.as_tensor(obs[start : start + 8192], dtype=th.float32, device=algo.device)
                    out.append(value_net(batch).flatten().cpu())
            return th.cat(out).numpy()

        buffer.compute_td_lambda(values, self.td_lambda, env=getattr(algo, "_vec_normalize_env", None))

    def targets(self, algo: StepAlgorithm, data: Any) -> Targets:
        assert algo.value_target is not None
        targets = algo.value_objective.targets(algo.value_target, data)
        if self.advantage != "td_lambda":
            return targets
        # AWR: V regresses on R^λ, the advantage is the buffer's z-scored R^λ − V (fixed for the iteration)
        known = th.ones_like(data.td_returns)
        return targets._replace(value_targets=data.td_returns, value_mask=known, advantages=data.td_advantages)

    def weights(
        self,
        algo: StepAlgorithm,
        q_targets: th.Tensor,
        values: th.Tensor,
        state: State,
        update: bool = True,
        given: th.Tensor | None = None,
        baseline: th.Tensor | None = None,
    ) -> tuple[th.Tensor, Weights, State]:
        """
        Algorithm 1, lines 8-11: the advantage (Eq. 32, or ``given``: AWR's from the data), y, the clip, the
        weights, then λ's new value (Eq. 31). ``update=False`` reads the weights the current state gives (the
        advantage scale does not move). ``baseline``: the batch's :meth:`state_baseline`, which the ``"state"`` and
        ``"within_state"`` controls (``weighting``) weigh by instead of the advantage.

        :return: the advantages, the weights and the new state
        """
        with th.no_grad():
            if given is None:
                advantages = advantage(q_targets, values.detach())  # Eq. (32)
                if self.weighting in ("state", "within_state"):  # the controls: one part of Eq. (32)'s advantage
                    assert baseline is not None, f"weighting={self.weighting!r} needs the batch's state baseline b(s)"
                    advantages = baseline if self.weighting == "state" else advantages - baseline
                scaled, running_var, count = scale_advantages(
                    advantages, self.advantage_normalization, state["adv_running_var"], state["adv_update_count"], update
                )
            else:  # AWR's, already z-scored over the buffer (awr_agent.py: _calc_adv): no second scaling
                advantages, scaled = given, given
                running_var, count = state["adv_running_var"], state["adv_update_count"]
            weights = regression_weights(  # Eq. (22) with line 10's clip and the weight cap
                scaled,
                state["lambda"],
                self.temperature,
                algo.divergence,
                self.margin,
                self.max_weight,
                bounds=self.clip_bounds,
            )
            new_lambda = self._controller().next_lambda(weights.clip_ratio)  # Eq. (31)
            if self.weighting == "uniform":  # the control: w ≡ 1, nothing clipped, λ where it was
                zero = th.zeros((), device=weights.weights.device)
                weights = Weights(th.ones_like(weights.weights), weights.y, zero, zero)
                new_lambda = state["lambda"]
            elif self.weighting == "shuffled":  # the control: the same weights, their rows permuted
                order = th.randperm(weights.weights.shape[0], device=weights.weights.device)
                weights = weights._replace(weights=weights.weights[order])
        return advantages, weights, {"lambda": new_lambda, "adv_running_var": running_var, "adv_update_count": count}

    splits_phases = True

    def losses(
        self,
        algo: StepAlgorithm,
        observations: PyTorchObs,
        actions: th.Tensor,
        rewards: th.Tensor,
        dones: th.Tensor,
        targets: Targets,
        state: State,
    ) -> tuple[th.Tensor, dict[str, th.Tensor], State]:
        """Algorithm 1, lines 8-13 and 15, on one batch: the critics, V, the advantage and weights, λ, the policy."""
        assert algo.value_net is not None
        # Line 15: the twin critics on r + γ(1 − done)·V̂(s')
        critic_loss = self.critic_loss(algo, observations, actions, rewards, dones, targets)  # Eq. (34)
        # Line 12: V on its algorithm's target
        values = algo.value_net(observations)
        with th.no_grad():
            q_targets = algo.critic_target.q_values(observations, actions)  # Q̂_i(s, a), every target critic
        value_loss = algo.value_objective.loss(values, q_targets, targets)  # Eq. (33) online, Eq. (35) offline
        # Lines 8-11: the advantage (Eq. 32, or AWR's from the targets), y, line 10's clip, the weights (Eq. 22), λ
        # after Eq. (31)
        baseline = self.baseline_for(algo, observations, values)
        advantages, weights, new_state = self.weights(
            algo, q_targets, values, state, given=targets.advantages, baseline=baseline
        )
        # Line 13: the weighted log-likelihood of the replayed actions
        actor_loss = self.policy_loss(algo, observations, actions, weights.weights)  # Eq. (27)
        stats = {
            "critic_loss": critic_loss.detach(),
            "actor_loss": actor_loss.detach(),
            "value_loss": value_loss.detach(),
            **self._actor_stats(actor_loss, weights, advantages, new_state),
        }
        return value_loss + actor_loss + critic_loss, stats, new_state

    def critic_losses(
        self, algo: StepAlgorithm, observations: PyTorchObs, actions: th.Tensor, targets: Targets
    ) -> tuple[th.Tensor, dict[str, th.Tensor]]:
        assert algo.value_net is not None
        values = algo.value_net(observations)
        q_targets = None
        if algo.value_objective.reads_q_targets:  # Eq. (35)'s expectile of min Q̂ − V; Eq. (33) reads the return
            with th.no_grad():
                q_targets = algo.critic_target.q_values(observations, actions)
        value_loss = algo.value_objective.loss(values, q_targets, targets)  # line 12: Eq. (33) online, (35) offline
        return value_loss, {"value_loss": value_loss.detach()}

    def actor_losses(self, algo: StepAlgorithm, data: Any, state: State) -> tuple[th.Tensor, dict[str, th.Tensor], State]:
        assert algo.value_net is not None
        with th.no_grad():
            values = algo.value_net(data.observations)
            q_targets = algo.critic_target.q_values(data.observations, data.actions)  # Q̂_i(s, a), every target critic
        given = data.td_advantages if self.advantage == "td_lambda" else None  # AWR's, over the buffer
        return self._actor_loss(algo, data.observations, data.actions, q_targets, values, state, given)

    def _actor_loss(
        self,
        algo: StepAlgorithm,
        observations: PyTorchObs,
        actions: th.Tensor,
        q_targets: th.Tensor,
        values: th.Tensor,
        state: State,
        given: th.Tensor | None,
    ) -> tuple[th.Tensor, dict[str, th.Tensor], State]:
        """Algorithm 1, lines 8-11 and 13: the weights, λ's new value and the weighted log-likelihood (Eq. 27)."""
        baseline = self.baseline_for(algo, observations, values)
        advantages, weights, new_state = self.weights(algo, q_targets, values, state, given=given, baseline=baseline)
        actor_loss = self.policy_loss(algo, observations, actions, weights.weights)  # Eq. (27)
        return actor_loss, self._actor_stats(actor_loss, weights, advantages, new_state), new_state

    def policy_loss(self, algo: StepAlgorithm, observations: PyTorchObs, actions: th.Tensor, weights: th.Tensor) -> th.Tensor:
        """Eq. (27) on the replayed actions, with AWR's action-bound penalty where the step has one (Box actions)."""
        penalty = self.action_bound_penalty
        if penalty is not None and isinstance(algo.action_space, spaces.Box):  # AWR's, with its linear mean
            log_prob, mean = cast("GaussianActor", algo.actor).log_prob_and_mean(observations, actions)
            return weighted_log_likelihood_loss(log_prob, weights) + penalty * action_bound_loss(mean)  # Eq. (27)
        return weighted_log_likelihood_loss(algo.actor.log_prob(observations, actions), weights)  # Eq. (27)

    def data_advantages(self, fields: dict[str, Any]) -> th.Tensor | None:
        """The advantages the step reads from the buffer's rows (``fields``), AWR's; ``None`` for Eq. (32)'s."""
        return fields.get("td_advantages") if self.advantage == "td_lambda" else None

    def fused_actor_step(
        self,
        algo: StepAlgorithm,
        update: FusedActorUpdate,
        observations: th.Tensor,
        features: th.Tensor,
        actions: th.Tensor,
        values: th.Tensor,
        given: th.Tensor | None,
        state: State,
    ) -> tuple[dict[str, th.Tensor], State]:
        """
        The actor phase's gradient step of :meth:`actor_losses`, taken by ``update``
        (:class:`~sb3_frpo.common.fused.FusedActorUpdate`: the same loss, its gradients in closed form, SGD applied):
        the weights and λ as :meth:`actor_losses` forms them, from ``values`` ``V(s)`` read once per phase (V does
        not move in the actor phase) and the actor's ``features`` of the batch.

        :return: the step's statistics and its new state
        """
        with th.no_grad():
            q_targets = algo.critic_target.q_values(observations, actions)  # Q̂_i(s, a), every target critic
        baseline = self.baseline_for(algo, observations, values)
        advantages, weights, new_state = self.weights(algo, q_targets, values, state, given=given, baseline=baseline)
        penalty = self.action_bound_penalty
        loss = update.step(features, actions, weights.weights, penalty)  # Eq. (27), with AWR's penalty
        return self._actor_stats(loss, weights, advantages, new_state), new_state

    @staticmethod
    def _actor_stats(actor_loss: th.Tensor, weights: Weights, advantages: th.Tensor, new_state: State) -> dict[str, th.Tensor]:
        """The actor's statistics of a gradient step (0-dim tensors)."""
        return {
            "actor_loss": actor_loss.detach(),
            "lambda": new_state["lambda"],
            "clip_ratio": weights.clip_ratio,
            "weight_mean": weights.weights.mean(),
            "weight_capped_ratio": weights.capped_ratio,
            "advantage_mean": advantages.mean(),
            "advantage_std": advantages.std(unbiased=False),
            "weight_max": weights.weights.max(),
        }

    def diagnostics(
        self, algo: StepAlgorithm, observations: PyTorchObs, actions: th.Tensor, advantages: th.Tensor | None = None
    ) -> dict[str, float]:
        """As :meth:`PolicyStep.diagnostics`; ``advantages``: the batch's AWR advantages (``advantage="td_lambda"``:
        the sampled rows' ``td_advantages``), read in place of Eq. (32)'s."""
        assert algo.value_net is not None
        with th.no_grad():
            q_targets, values = algo.critic_target.q_values(observations, actions), algo.value_net(observations)
            state = self.get_state(algo)
            baseline = self.baseline_for(algo, observations, values)
            _, weights, _ = self.weights(algo, q_targets, values, state, update=False, given=advantages, baseline=baseline)
        return {
            "lambda": float(self._controller().lambda_),
            "clip_ratio": float(weights.clip_ratio),
            "weight_capped_ratio": float(weights.capped_ratio),
            "weight_mean": float(weights.weights.mean()),
            "temperature": self.temperature,
        }


class PerStateStep(WeightedStep):
    """
    The per-state step (ours, docs/objective.md, (P1)-(P7); ``policy_step="per_state"``, FRPO's default): Eq. (22) at
    actions of the current policy π_k — ``n_samples`` samples for Box actions, every action for Discrete ones (the
    actor's ``candidates``) — with λ(s) solved exactly per state, fitted by Eq. (27) on those actions; the critics
    evaluate the current policy, ``r + γ(1 - done) E_{a'~π}[min_i Q̂_i(s', a')]``. Where the paper is silent the
    choices follow MPO (Abdolmaleki et al., 2018), the sampled-action step it is closest to, as acme implements it.

    :param n_samples: actions sampled per state (Box actions), at least 2 (acme's MPO: 20; ours 8, docs/results_online.md)
    :param target_divergence: read Eq. (19) in its constrained form: τ (starting at ``temperature``)
        takes a dual step toward ``D_f(π*‖π_k) = target_divergence`` at each gradient step, (P5), as MPO's
        temperature (acme: ε = 0.1). ``None``: τ fixed
    :param std_trust_region: hold the learned σ within this KL of its lagged average (MPO's decoupled bound on the
        covariance, acme: 1e-5...1e-3), (P6). ``None``: no bound
    :param target_policy_interval: a target policy π̂ (MPO as acme implements it): the candidates are drawn from π̂
        in π_k's place, and π̂ is a hard copy of the actor every this many gradient steps (acme: 100). ``None``: no π̂
    :param target_policy_tau: instead, π̂ a Polyak average of the actor with this rate per gradient step
    :param act_with_target_policy: act (``predict``, rollouts) with π̂, as acme's actors do
    :param mean_trust_region: with a target policy and Box actions, MPO's decoupled bound on the mean, (P7): the actor
        loss gains ``Σ_d α_d KL(π̂_d ‖ N(μ_θ,d, σ̂_d))`` per action dimension, each α_d by a dual step toward this ε_μ
        (acme: 2.5e-3). ``None``: no bound
    :param temperature: τ of (P2) (see :class:`WeightedStep`; also ``clip_margin``, ``advantage_normalization``)
    :param max_weight: cap on a weight, at least 1 (the weights average 1 within a state); ``None``: no cap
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
    adv_running_var: th.Tensor
    adv_update_count: th.Tensor
    log_temperature: th.Tensor
    log_std_reference: th.Tensor
    log_std_multiplier: th.Tensor
    log_mean_multiplier: th.Tensor

    def __init__(
        self,
        n_samples: int = 8,
        target_divergence: float | None = None,
        std_trust_region: float | None = None,
        target_policy_interval: int | None = None,
        target_policy_tau: float | None = None,
        act_with_target_policy: bool = False,
        mean_trust_region: float | None = None,
        temperature: float = 1.0,
        clip_margin: float | str = DEFAULT_CLIP_MARGIN,
        max_weight: float | None = AWR_MAX_WEIGHT,
        advantage_normalization: str = "running_std",
    ):
        super().__init__(temperature, clip_margin, max_weight, advantage_normalization)
        if max_weight is not None and max_weight < 1.0:
            raise ValueError(
                f"max_weight must be at least 1 in the per-state step (the weights average 1), got {max_weight!r}"
            )
        if type(n_samples) is not int or n_samples < 2:
            raise ValueError(f"n_samples must be an integer of at least 2, got {n_samples!r}")
        for name, value in (
            ("target_divergence", target_divergence),
            ("std_trust_region", std_trust_region),
            ("mean_trust_region", mean_trust_region),
        ):
            if value is not None:
                check_finite_scalar(name, value, 0.0)
        if target_policy_interval is not None and (type(target_policy_interval) is not int or target_policy_interval < 1):
            raise ValueError(f"target_policy_interval must be a positive integer or None, got {target_policy_interval!r}")
        if target_policy_tau is not None:
            check_finite_scalar("target_policy_tau", target_policy_tau, 0.0, 1.0 + 1e-12)
        if target_policy_interval is not None and target_policy_tau is not None:
            raise ValueError(
                f"target_policy_interval ({target_policy_interval!r}) copies the target policy, target_policy_tau "
                f"({target_policy_tau!r}) averages it: choose one"
            )
        if not isinstance(act_with_target_policy, bool):
            raise TypeError(f"act_with_target_policy must be True or False, got {act_with_target_policy!r}")
        target_policy = target_policy_interval is not None or target_policy_tau is not None
        for name, value in (
            ("act_with_target_policy", act_with_target_policy or None),
            ("mean_trust_region", mean_trust_region),
        ):
            if value is not None and not target_policy:
                raise ValueError(f"{name} needs a target policy: set target_policy_interval or target_policy_tau")
        self.n_samples = n_samples
        self.target_divergence = target_divergence
        self.std_trust_region = std_trust_region
        self.target_policy_interval = target_policy_interval
        self.target_policy_tau = target_policy_tau
        self.act_with_target_policy = act_with_target_policy
        self.mean_trust_region = mean_trust_region
        self._actor_params: list[th.Tensor] = []
        self._actor_target_params: list[th.Tensor] = []

    def get_constructor_parameters(self) -> dict[str, Any]:
        return dict(
            n_samples=self.n_samples,
            target_divergence=self.target_divergence,
            std_trust_region=self.std_trust_region,
            target_policy_interval=self.target_policy_interval,
            target_policy_tau=self.target_policy_tau,
            act_with_target_policy=self.act_with_target_policy,
            mean_trust_region=self.mean_trust_region,
            **self.weight_parameters(),
        )

    @property
    def uses_target_policy(self) -> bool:
        """Whether there is a target policy π̂ (``target_policy_interval`` or ``target_policy_tau``)."""
        return self.target_policy_interval is not None or self.target_policy_tau is not None

    def configure_policy_kwargs(self, policy_kwargs: dict[str, Any], action_space: spaces.Space) -> dict[str, Any]:
        if isinstance(action_space, spaces.Discrete) and self.std_trust_region is not None:
            raise ValueError("std_trust_region holds the Gaussian policy's σ: it does not apply to Discrete actions")
        if isinstance(action_space, spaces.Discrete) and self.mean_trust_region is not None:
            raise ValueError("mean_trust_region holds the Gaussian policy's mean: it does not apply to Discrete actions")
        # No V and no Monte-Carlo returns in this step: any SB3 replay buffer works (HerReplayBuffer too).
        kwargs = {"value_network": False, **policy_kwargs}
        if isinstance(action_space, spaces.Box) and "fixed_std" not in kwargs:
            # Without a floor the fit shrinks σ to 0.015 by 40k Hopper-v5 steps (docs/results_online.md, "Exploration")
            kwargs.setdefault("min_std", PER_STATE_MIN_STD)
        if self.uses_target_policy:  # π̂: a lagged copy of the actor (MPO as acme implements it), built by the policy
            kwargs.update(target_actor=True, act_with_target_actor=self.act_with_target_policy)
        return kwargs

    def initial_state(self, algo: StepAlgorithm) -> State:
        get_std = getattr(algo.actor, "get_std", None)  # a Gaussian's σ; a categorical policy has none
        reference = get_std().detach().log() if get_std is not None else th.zeros(1)
        shape = algo.action_space.shape if isinstance(algo.action_space, spaces.Box) else (1,)
        return {
            "adv_running_var": th.ones((), device=algo.device),
            "adv_update_count": th.zeros((), device=algo.device),
            "log_temperature": th.tensor(float(math.log(self.temperature)), device=algo.device),  # τ's dual variable
            "log_std_reference": reference.clone().to(algo.device),  # std_trust_region: the lagged log σ and log α
            "log_std_multiplier": th.zeros((), device=algo.device),
            "log_mean_multiplier": th.full(shape, MEAN_TRUST_INIT_LOG_MULTIPLIER, device=algo.device),  # log α_μ
        }

    def setup(self, algo: StepAlgorithm) -> None:
        super().setup(algo)
        if self.uses_target_policy:
            assert algo.actor_target is not None
            self._actor_params = list(algo.actor.parameters())
            self._actor_target_params = list(algo.actor_target.parameters())

    def after_update(self, algo: StepAlgorithm) -> None:
        if self._actor_target_params:  # π̂ (ours, after acme's MPO): Polyak-averaged, or copied every K steps
            with th.no_grad():
                if self.target_policy_tau is not None:
                    th._foreach_lerp_(self._actor_target_params, self._actor_params, self.target_policy_tau)
                elif self.target_policy_interval and algo._n_updates % self.target_policy_interval == 0:
                    th._foreach_copy_(self._actor_target_params, self._actor_params)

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
        candidates = algo.actor.candidates(observations, self.n_samples, algo.actor_target)  # type: ignore[arg-type]
        with th.no_grad():
            q = algo.critic_target.candidate_q_values(observations, candidates).min(dim=-1).values  # min_i Q̂_i(s, a_i)
            advantages = candidate_advantages(q, candidates.probs)  # (P1): A = Q̂ - V^{π_k} within the state
            scaled, running_var, count = scale_advantages(
                advantages, self.advantage_normalization, state["adv_running_var"], state["adv_update_count"], update
            )
            log_temperature = state["log_temperature"]
            weights = per_state_weights(  # (P2): λ(s) exact per state
                scaled,
                algo.divergence,
                th.exp(log_temperature),
                self.margin,
                probs=candidates.probs,
                max_weight=self.max_weight,
            )
            if update and self.target_divergence is not None:  # (P5): τ grows when D_f > ε
                log_temperature = temperature_dual_update(
                    log_temperature,
                    weights.extras.divergence,
                    self.target_divergence,
                    TEMPERATURE_DUAL_LR,
                    LOG_TEMPERATURE_BOUNDS,
                )
        new_state = {**state, "adv_running_var": running_var, "adv_update_count": count, "log_temperature": log_temperature}
        return candidates, advantages, weights, new_state

    splits_phases = True

    def critic_losses(
        self, algo: StepAlgorithm, observations: PyTorchObs, actions: th.Tensor, targets: Targets
    ) -> tuple[th.Tensor, dict[str, th.Tensor]]:
        return th.zeros((), device=algo.device), {}  # no V: the critics' own loss is the whole critic phase

    def actor_losses(self, algo: StepAlgorithm, data: Any, state: State) -> tuple[th.Tensor, dict[str, th.Tensor], State]:
        return self._actor_loss(algo, data.observations, state)  # (P1)-(P7) read no target of the batch

    def losses(
        self,
        algo: StepAlgorithm,
        observations: PyTorchObs,
        actions: th.Tensor,
        rewards: th.Tensor,
        dones: th.Tensor,
        targets: Targets,
        state: State,
    ) -> tuple[th.Tensor, dict[str, th.Tensor], State]:
        """(P1)-(P4) on one batch, with (P5)-(P7) where they are set: the critics of π_k, then the policy's fit."""
        # (P4): the twin critics on r + γ(1 − done)·min_i Q̂_i(s', a'), a' ~ π_θ(·|s') (every action for Discrete)
        critic_loss = self.critic_loss(algo, observations, actions, rewards, dones, targets)  # Eq. (34)
        # (P1)-(P3), (P5)-(P7): the candidates' weights within each state and the actor's loss on them
        actor_loss, stats, new_state = self._actor_loss(algo, observations, state)
        return actor_loss + critic_loss, {"critic_loss": critic_loss.detach(), **stats}, new_state

    def _actor_loss(
        self, algo: StepAlgorithm, observations: PyTorchObs, state: State
    ) -> tuple[th.Tensor, dict[str, th.Tensor], State]:
        """(P1)-(P3), with (P5)-(P7) where they are set: the per-state weights and the actor's loss."""
        candidates, advantages, weights, new_state = self.candidate_weights(algo, observations, state)
        actor_loss = per_state_actor_loss(candidates.log_prob, weights.weights, candidates.probs)  # (P3): Eq. (27)
        if self.std_trust_region is not None:  # (P6): σ held near its lagged average
            penalty, reference, multiplier = std_trust_region_penalty(
                th.log(cast("GaussianActor", algo.actor).get_std()),  # Box actions: the arguments checked it
                state["log_std_reference"],
                state["log_std_multiplier"],
                self.std_trust_region,
            )
            actor_loss = actor_loss + penalty
            new_state.update(log_std_reference=reference, log_std_multiplier=multiplier)
        if self.mean_trust_region is not None:  # (P7): the mean held near the target policy's, per action dimension
            assert candidates.mean is not None and candidates.prior_mean is not None
            assert candidates.prior_log_std is not None
            penalty, mean_multiplier = mean_trust_region_penalty(
                candidates.mean,
                candidates.prior_mean,
                candidates.prior_log_std,
                state["log_mean_multiplier"],
                self.mean_trust_region,
            )
            actor_loss = actor_loss + penalty
            new_state["log_mean_multiplier"] = mean_multiplier
        stats = {  # the per-state step's own readings, under their own names (no scalar λ, no C_target here)
            "actor_loss": actor_loss.detach(),
            "state_lambda_mean": weights.extras.lambdas.mean(),
            "candidate_clip_share": weights.extras.clip_ratio,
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
            _, _, weights, _ = self.candidate_weights(algo, observations, self.get_state(algo), update=False)
        return {
            "lambda": float(weights.extras.lambdas.mean()),
            "clip_ratio": float(weights.extras.clip_ratio),
            "weight_capped_ratio": float(weights.extras.capped_ratio),
            "weight_mean": float(weights.weights.mean()),
            "weight_ess": float(weights.extras.ess),
            "temperature": float(th.exp(self.log_temperature)),
        }


#: The names of the two steps in earlier versions (model files pickle the class by name: they must keep loading).
ReplayPolicyStep = ReplayStep
PerStatePolicyStep = PerStateStep

#: The steps by their ``policy_actions`` name.
POLICY_STEPS: dict[str, type[PolicyStep]] = {"replay": ReplayStep, "policy": PerStateStep}


def get_policy_step(policy_actions: str | PolicyStep) -> PolicyStep:
    """``"replay"``, ``"policy"`` or a :class:`PolicyStep` instance, as a step."""
    if isinstance(policy_actions, PolicyStep):
        return policy_actions
    if isinstance(policy_actions, str) and policy_actions in POLICY_STEPS:
        return POLICY_STEPS[policy_actions]()
    raise ValueError(
        f"unknown policy_actions {policy_actions!r}; choose one of {list(POLICY_STEPS)} or pass a PolicyStep instance"
    )


#: The steps by the name ``policy_step`` takes (``"policy"``: the per-state step's ``policy_actions`` name).
STEP_NAMES: dict[str, type[PolicyStep]] = {"per_state": PerStateStep, "replay": ReplayStep, "policy": PerStateStep}


def make_policy_step(
    policy_step: PolicyStep | str | type[PolicyStep] | None,
    policy_step_kwargs: dict[str, Any] | None = None,
    default: str = "per_state",
) -> PolicyStep:
    """
    The step a constructor was given, chosen as SB3 chooses ``replay_buffer_class`` with ``replay_buffer_kwargs``:
    ``policy_step`` a step's name (``"per_state"``, ``"replay"``) or a :class:`PolicyStep` subclass, built with
    ``policy_step_kwargs``; or a :class:`PolicyStep` instance, used as it is; ``None``: the step named ``default``.
    """
    if policy_step is None:
        policy_step = default
    if isinstance(policy_step, str):
        if policy_step not in STEP_NAMES:
            raise ValueError(
                f"unknown policy_step {policy_step!r}; choose one of {list(STEP_NAMES)[:2]} or a PolicyStep subclass"
            )
        policy_step = STEP_NAMES[policy_step]
    if not isinstance(policy_step_kwargs, dict | None):
        raise TypeError(f"policy_step_kwargs must be a dict, got {policy_step_kwargs!r}")
    if isinstance(policy_step, type):
        if not issubclass(policy_step, PolicyStep):
            raise TypeError(f"policy_step must be a sb3_frpo PolicyStep subclass, got {policy_step!r}")
        return policy_step(**(policy_step_kwargs or {}))
    if not isinstance(policy_step, PolicyStep):
        raise TypeError(f"policy_step must be a step's name, a PolicyStep subclass or instance, got {policy_step!r}")
    if policy_step_kwargs:
        raise ValueError(
            f"policy_step_kwargs={policy_step_kwargs!r} build a step named by policy_step ('per_state', 'replay' or a "
            f"PolicyStep subclass); policy_step={policy_step!r} is built already: give them to its constructor"
        )
    return policy_step
