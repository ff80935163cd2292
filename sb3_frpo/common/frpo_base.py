"""
What FRPO and OfflineFRPO share: the policy step (Eqs. 22, 27, 31, 32), the critics and their targets (Eq. 34), λ,
the training statistics, the checks, saving. The two algorithms are siblings on this base, the way SB3's DDPG and TD3
share one ``train``: each adds only where V's target comes from and where the data comes from.

One gradient step reads top to bottom, as SAC's ``train()`` does:

1. :meth:`FRPOBase.train` samples a batch (``self.replay_buffer``: a replay buffer online, the dataset offline);
2. ``self.policy_step.gradient_step`` (:class:`~sb3_frpo.common.policy_steps.PolicyStep`) takes the step: the no-grad
   regression targets (the critics' bootstrap value of s', Eq. 34; V's target where the step has a V), every loss
   (the step's ``losses``, the one pure function ``compile_update`` compiles: the critics' loss, Eq. 34, V's, the
   weights and the policy's; Algorithm 1's in ``ReplayStep``, the per-state one in ``PerStateStep``), one optimizer
   step on their sum, the step's new state, the Polyak update of the targets (:meth:`FRPOBase.update_targets`);
3. ``train`` adds the step's statistics.
"""

from __future__ import annotations

import contextvars
import json
import zipfile
from typing import Any, ClassVar

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.save_util import load_from_zip_file
from stable_baselines3.common.type_aliases import GymEnv, PyTorchObs
from stable_baselines3.common.utils import get_parameters_by_name, polyak_update

from sb3_frpo.common.buffers import BufferTensors, buffer_tensors
from sb3_frpo.common.fused import FusedActorUpdate
from sb3_frpo.common.lambda_controllers import LambdaController
from sb3_frpo.common.migration import MOVED_ARGUMENTS, saved_step_spec, step_attribute
from sb3_frpo.common.objectives import ADVANTAGE_EMA_RATE, ADVANTAGE_NORMALIZATIONS
from sb3_frpo.common.policies import (
    CategoricalActor,
    CnnPolicy,
    Critic,
    FRPOPolicy,
    GaussianActor,
    MlpPolicy,
    MultiInputPolicy,
    ValueNetwork,
)
from sb3_frpo.common.policy_steps import POLICY_STEPS, PolicyStep
from sb3_frpo.common.train_stats import TrainStats
from sb3_frpo.common.utils import PRECISIONS, check_action_space, resolve_precision
from sb3_frpo.common.value_objectives import Targets, ValueObjective
from sb3_frpo.divergences import Divergence, get_divergence

__all__ = ["ADVANTAGE_EMA_RATE", "ADVANTAGE_NORMALIZATIONS", "FRPOBase", "Targets"]

#: The training statistics are checked for NaN/inf every this many gradient steps (one host read each time) and at
#: every log dump, so no gradient step waits for the host.
NONFINITE_CHECK_INTERVAL = 100


#: True while :meth:`FRPOBase.load` builds a model (SB3's ``load`` calls the constructor, then puts the file's
#: attributes in place): the constructor then leaves ``policy_step_spec`` to the file.
_LOADING_FILE: contextvars.ContextVar[bool] = contextvars.ContextVar("sb3_frpo_loading_file", default=False)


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
    actor: GaussianActor | CategoricalActor
    critic: Critic
    critic_target: Critic
    value_net: ValueNetwork | None
    value_target: ValueNetwork | None
    policy_step: PolicyStep
    _online_params: list[th.Tensor]
    _target_params: list[th.Tensor]

    def __init__(
        self,
        policy: str | type[FRPOPolicy],
        env: GymEnv | str | None,
        *,
        divergence: str | float | Divergence,
        target_update_interval: int,
        compile_update: bool,
        _init_setup_model: bool,
        policy_step: PolicyStep,
        precision: str = "float32",
        **off_policy_kwargs: Any,
    ):
        if not isinstance(compile_update, bool):
            raise TypeError(f"compile_update must be True or False, got {compile_update!r}")
        if type(target_update_interval) is not int or target_update_interval < 1:
            raise ValueError(f"target_update_interval must be a positive integer, got {target_update_interval!r}")
        self.divergence = get_divergence(divergence)
        self.compile_update = compile_update
        #: AWR's data loop on its fast path (each phase's own losses, mini-batches from the buffer as tensors, the
        #: replay step's actor steps by sb3_frpo.common.fused where the model allows): the same losses and updates as
        #: the plain path (False: the joint losses with the other networks' gradients dropped, SB3's sampling)
        self.fast_data_loop = True
        self.policy_step = policy_step  # the constructors build it (make_policy_step): its arguments are its own
        # What rebuilds the step on load (its class and arguments; its state tensors are saved as policy_step.<name>).
        # While load builds the model, the file's spec is what counts (sb3_frpo.common.migration reads older ones).
        spec = (type(policy_step), policy_step.get_constructor_parameters())
        self.policy_step_spec = None if _LOADING_FILE.get() else spec
        if precision not in PRECISIONS:
            raise ValueError(f"unknown precision {precision!r}; choose one of {list(PRECISIONS)}")
        self.precision = precision
        super().__init__(
            policy,
            env,  # type: ignore[arg-type]  # None: OfflineFRPO learns without an env, as SB3 allows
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
        self._resolve_policy_step()
        # the one place policy_kwargs is rewritten: the step's needs (no V, σ's floor, a target actor π̂)
        self.policy_kwargs = self.policy_step.configure_policy_kwargs(self.policy_kwargs, self.action_space)
        self._setup_replay_buffer_class()
        super()._setup_model()
        self.actor = self.policy.actor
        self.critic = self.policy.critic
        self.critic_target = self.policy.critic_target
        self.value_net = self.policy.value_net
        self.value_target = self.policy.value_target
        self.actor_target = getattr(self.policy, "actor_target", None)
        self.value_objective = self._value_objective()  # rebuilt from the arguments on load, not saved
        # its clip bounds and λ's sign from the divergence; its state tensors (a loaded model's are put back next)
        self.policy_step.setup(self)
        self._train_stats = TrainStats()
        self._compiled_losses: Any = None  # compile_update: torch.compile(self.policy_step.losses), made on first use
        # precision="bf16": the gradient step's matrix products in bfloat16 (torch.autocast), where the device has it
        bf16 = resolve_precision(self.precision, self.device, type(self).__name__) == "bf16"
        self._autocast_dtype = th.bfloat16 if bf16 else None
        if self.precision == "auto" and self.verbose >= 1:
            print(f"precision='auto': {'bf16' if bf16 else 'float32'} on {self.device}")
        online = [net for net in (self.critic, self.value_net) if net is not None]
        targets = [net for net in (self.critic_target, self.value_target) if net is not None]
        self._online_params = [p for net in online for p in net.parameters()]
        self._target_params = [p for net in targets for p in net.parameters()]
        self.batch_norm_stats = [p for net in online for p in get_parameters_by_name(net, ["running_"])]
        self.batch_norm_stats_target = [p for net in targets for p in get_parameters_by_name(net, ["running_"])]

    def _setup_replay_buffer_class(self) -> None:
        """Where the data comes from (a hook: FRPO picks a buffer that gives V's targets where its step has a V)."""

    def _resolve_policy_step(self) -> None:
        """
        The step the model trains: the constructor's, or on ``load`` the file's, rebuilt from its class and arguments
        (:func:`~sb3_frpo.common.migration.saved_step_spec`, which also reads the files of earlier versions).
        """
        if not _LOADING_FILE.get():  # a new model: the constructor's step
            return
        spec = saved_step_spec(self.__dict__)
        if spec is None:
            raise ValueError(f"the file holds no policy step of {type(self).__name__} (policy_step_spec)")
        self.policy_step_spec = spec
        cls, kwargs = spec
        self.policy_step = cls(**kwargs)

    # --- the policy step's arguments and state under the algorithm's names of earlier versions (read-only) ----------

    @property
    def policy_actions(self) -> str:
        """The step's name: ``"policy"`` (the per-state step) or ``"replay"`` (Algorithm 1), or a custom step's."""
        return self.policy_step.name

    @property
    def lambda_controller(self) -> LambdaController | None:
        """The step's λ controller (the replay step's; ``None`` for a step without a scalar λ)."""
        return self.policy_step.lambda_controller

    def _step_argument(self, name: str) -> Any:
        """The step's argument under the algorithm's name ``name`` of earlier versions; None where it has none."""
        return getattr(self.policy_step, step_attribute(name), None)

    def _step_state(self, name: str) -> th.Tensor:
        """
        The step's state tensor ``name``; for a name the step does not carry, a scratch tensor (files of earlier
        versions saved every step's names whatever the step, and SB3's ``load`` writes each into
        ``model.<name>.data``).
        """
        value = getattr(self.policy_step, name, None)
        if value is None:
            scratch = self.__dict__.setdefault("_legacy_state_scratch", {})
            value = scratch.setdefault(name, th.zeros((), device=self.device))
        return value

    @property
    def lambda_(self) -> float:
        """The current λ (reads the device); NaN for a step without a scalar λ (the per-state step's is per state)."""
        controller = self.lambda_controller
        return float("nan") if controller is None else float(controller.lambda_)

    @property
    def target_clip_ratio(self) -> float | None:
        """C_target of the step's controller (None for a controller without one)."""
        return getattr(self.lambda_controller, "target_clip_ratio", None)

    @property
    def lambda_lr(self) -> float | None:
        """β of Eq. (31) of the step's controller (None for a controller without one)."""
        return getattr(self.lambda_controller, "lambda_lr", None)

    @property
    def lambda_init(self) -> float | None:
        """The step's controller's initial λ (None for a step without one)."""
        return getattr(self.lambda_controller, "lambda_init", None)

    def train(self, gradient_steps: int, batch_size: int = 256) -> None:
        self.policy.set_training_mode(True)
        self._update_learning_rate(self.policy.optimizer)

        assert self.replay_buffer is not None
        n_before = self._n_updates
        self.policy_step.before_train(self)  # e.g. AWR's returns over the buffer, once per data-collection iteration
        phases = getattr(self, "gradient_phases", None)
        if phases is None:  # Algorithm 1's step: every network at once, gradient_steps times
            for _ in range(gradient_steps):
                data = self.replay_buffer.sample(batch_size, env=self._vec_normalize_env)  # Algorithm 1, line 7
                self._train_stats.add(**self.policy_step.gradient_step(self, data))  # lines 8-15
        else:  # AWR's data loop: the critics' steps, the returns again with the new V, then the actor's steps
            critic_steps, actor_steps = phases
            self._phase_steps("critic", critic_steps, batch_size)
            self.policy_step.before_train(self)
            self._phase_steps("actor", actor_steps, batch_size)
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        if self._n_updates // NONFINITE_CHECK_INTERVAL > n_before // NONFINITE_CHECK_INTERVAL:
            for train_stats in self._all_train_stats():
                train_stats.check_finite(self._n_updates)

    def _all_train_stats(self) -> list[TrainStats]:
        """The joint step's statistics and, in AWR's data loop, each phase's (their keys differ)."""
        return [self._train_stats, *self.__dict__.get("_phase_stats", {}).values()]

    def _phase_steps(self, phase: str, steps: int, batch_size: int) -> None:
        """
        ``steps`` gradient steps of one phase of AWR's data loop: ``"critic"`` (Q by Eq. 34 and the step's own
        critic-side losses, e.g. V by Eq. 33) or ``"actor"`` (the step's policy loss, Eq. 27, with λ by Eq. 31).

        Each phase forms only the losses of the networks it moves (:meth:`PolicyStep.critic_losses`,
        :meth:`PolicyStep.actor_losses`): the gradients of the moved networks are those of the joint step's losses,
        whose other parts the phase would drop. The mini-batches are drawn from the buffer converted once per phase
        (:func:`~sb3_frpo.common.buffers.buffer_tensors`; a buffer it does not know is sampled as usual), with a
        torch generator seeded from numpy's global stream, which SB3's ``seed`` sets. A step without
        ``splits_phases``, or a model with ``fast_data_loop = False``, trains each phase on its joint losses, the other
        networks' gradients dropped, from SB3's ``sample``.
        """
        groups = ("critic", "value") if phase == "critic" else ("actor",)
        assert self.replay_buffer is not None
        if not (self.policy_step.splits_phases and self.__dict__.get("fast_data_loop", True)):
            for _ in range(steps):  # the joint gradient step, only this phase's networks moving
                data = self.replay_buffer.sample(batch_size, env=self._vec_normalize_env)  # Algorithm 1, line 7
                self._train_stats.add(**self.policy_step.gradient_step(self, data, moves=groups))
            return
        batches = buffer_tensors(self.replay_buffer, self._vec_normalize_env)
        generator = th.Generator().manual_seed(int(np.random.randint(0, 2**31 - 1)))
        stats_of = self.__dict__.setdefault("_phase_stats", {})
        train_stats = stats_of.setdefault(phase, TrainStats())
        if phase == "actor" and batches is not None:
            fused = FusedActorUpdate.for_model(self)
            fused_step = getattr(self.policy_step, "fused_actor_step", None)
            if fused is not None and fused_step is not None:
                self._fused_actor_steps(fused, batches, generator, steps, batch_size, train_stats)
                return
        frozen = [p for g in self.policy.optimizer.param_groups if g.get("name") not in groups for p in g["params"]]
        mixed = self.mixed_precision()
        for _ in range(steps):
            if batches is not None:
                data = batches.sample(batch_size, generator)
            else:
                data = self.replay_buffer.sample(batch_size, env=self._vec_normalize_env)  # Algorithm 1, line 7
            state = None
            with mixed:  # the networks return float32: every loss and target is formed in float32
                if phase == "critic":
                    loss, stats = self._critic_phase_losses(data)
                else:
                    loss, stats, state = self.policy_step.actor_losses(self, data, self._get_step_state())
            self.policy.optimizer.zero_grad(set_to_none=True)
            loss.backward()
            for param in frozen:  # a features extractor shared with the actor is the actor's to train (as SAC)
                param.grad = None
            self.policy.optimizer.step()
            if state is not None:
                self._set_step_state(state)  # λ (line 11), the advantage scale
            self._n_updates += 1
            self.policy_step.after_update(self)
            self.update_targets()  # line 14: Polyak averages of Q̂ and V̂
            train_stats.add(**stats)

    def _fused_actor_steps(
        self,
        fused: FusedActorUpdate,
        batches: BufferTensors,
        generator: th.Generator,
        steps: int,
        batch_size: int,
        train_stats: TrainStats,
    ) -> None:
        """
        The actor phase with the actor's step written out (:class:`~sb3_frpo.common.fused.FusedActorUpdate`): the
        same losses and update as :meth:`PolicyStep.actor_losses` and SGD, without autograd. V(s) and the actor's
        features of every row are computed once (neither moves in this phase); Q̂ moves (Polyak) and is read per step.
        """
        assert self.value_net is not None
        fields = batches.fields
        observations, actions = fields["observations"], fields["actions"]
        assert isinstance(observations, th.Tensor) and isinstance(actions, th.Tensor)
        with th.no_grad():
            values = th.cat([self.value_net(chunk) for chunk in observations.split(8192)])
        features = fused.features(observations)
        given = self.policy_step.data_advantages(fields)  # type: ignore[attr-defined]  # AWR's, where the step reads them
        step = self.policy_step.fused_actor_step  # type: ignore[attr-defined]
        for _ in range(steps):
            rows = batches.draw(batch_size, generator)  # Algorithm 1, line 7
            stats, state = step(
                self,
                fused,
                observations[rows],
                features[rows],
                actions[rows],
                values[rows],
                None if given is None else given[rows],
                self._get_step_state(),
            )
            self._set_step_state(state)  # λ (line 11), the advantage scale
            self._n_updates += 1
            self.policy_step.after_update(self)
            self.update_targets()  # line 14: Polyak averages of Q̂ and V̂
            train_stats.add(**stats)

    def _critic_phase_losses(self, data: Any) -> tuple[th.Tensor, dict[str, th.Tensor]]:
        """The critic phase's losses: the critics' (Eq. 34) and the step's own critic-side ones (V's, Eq. 33)."""
        targets = self.policy_step.targets(self, data)
        critic_loss_value = self.policy_step.critic_loss(
            self, data.observations, data.actions, data.rewards, data.dones, targets
        )
        step_loss, stats = self.policy_step.critic_losses(self, data.observations, data.actions, targets)
        return critic_loss_value + step_loss, {"critic_loss": critic_loss_value.detach(), **stats}

    def update_targets(self) -> None:
        """
        Algorithm 1, line 14, after every ``target_update_interval``-th gradient step: the Polyak averages of the
        target critics and V̂ (one foreach lerp over every target parameter; batch norm's statistics copied, as SAC).
        """
        if self._n_updates % self.target_update_interval == 0:
            with th.no_grad():
                th._foreach_lerp_(self._target_params, self._online_params, self.tau)
            polyak_update(self.batch_norm_stats, self.batch_norm_stats_target, 1.0)

    def step_losses(self) -> Any:
        """The policy step's ``losses`` as its gradient step calls them: ``torch.compile``-d once with ``compile_update``."""
        if not self.compile_update:
            return self.policy_step.losses
        if self._compiled_losses is None:
            self._compiled_losses = th.compile(self.policy_step.losses)
        return self._compiled_losses

    def mixed_precision(self) -> th.autocast:
        """
        The gradient step's autocast: bfloat16 matrix products where ``precision`` resolved to bf16, else a disabled
        context (float32). The output layers of Q, V and the actor's mean leave it (``float32_output``).
        """
        dtype = self._autocast_dtype
        return th.autocast(self.device.type, dtype=dtype or th.float32, enabled=dtype is not None)

    def _get_step_state(self) -> dict[str, th.Tensor]:
        """The policy step's state as it is now (``"lambda"``: the controller's λ)."""
        return self.policy_step.get_state(self)

    def _set_step_state(self, state: dict[str, th.Tensor]) -> None:
        """Apply the policy step's new state (returned by its ``losses``)."""
        self.policy_step.set_state(self, state)

    def _value_objective(self) -> ValueObjective:
        """V's objective for the replay step (Algorithm 1, line 12; the critics' bootstrap, Eq. 34): each algorithm
        builds its own from its arguments (Eq. 33 online, Eq. 35 offline; sb3_frpo.common.value_objectives)."""
        raise NotImplementedError

    def _target_q_values(self, observations: PyTorchObs, actions: th.Tensor) -> th.Tensor:
        """``Q̂_i(s, a)`` of every target critic, shape ``(B, n_critics)``."""
        with th.no_grad():
            return self.critic_target.q_values(observations, actions)

    @classmethod
    def _wrap_env(cls, env: GymEnv, verbose: int = 0, monitor_wrapper: bool = True) -> Any:  # type: ignore[override]
        # Mirrors BaseAlgorithm._wrap_env, which SB3 calls on every env given to __init__, set_env and load: the
        # declared supported_action_spaces (and bounded boxes) are checked here first, with an error that says what
        # is allowed, instead of SB3's assertion after it.
        check_action_space(env.action_space, cls.__name__, cls.supported_action_spaces)
        return super()._wrap_env(env, verbose, monitor_wrapper)

    def dump_logs(self) -> None:
        for train_stats in self._all_train_stats():
            train_stats.record(self.logger, prefix="train/", step=self._n_updates)
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        get_std = getattr(self.actor, "get_std", None)  # a Gaussian's σ
        if get_std is not None:
            self.logger.record("train/std", float(get_std().detach().mean()))
        super().dump_logs()

    @classmethod
    def load(  # type: ignore[override]
        cls,
        path: Any,
        env: GymEnv | None = None,
        device: th.device | str = "auto",
        custom_objects: dict[str, Any] | None = None,
        print_system_info: bool = False,
        force_reset: bool = True,
        **kwargs: Any,
    ) -> Any:
        """
        SB3's ``load``; the policy step is the file's (its spec, or in older files what they saved of it). A file that
        is not a whole model (truncated, or with a garbled entry) raises ``ValueError`` naming it.
        """
        token = _LOADING_FILE.set(True)
        try:
            return super().load(path, env, device, custom_objects, print_system_info, force_reset, **kwargs)
        except (AssertionError, json.JSONDecodeError, zipfile.BadZipFile, EOFError) as e:
            what = f"{type(e).__name__}: {e}" if str(e) else type(e).__name__
            raise ValueError(f"{str(path)!r} is not a readable {cls.__name__} model file ({what})") from e
        finally:
            _LOADING_FILE.reset(token)

    def save(self, path: Any, exclude: Any = None, include: Any = None) -> None:
        # BaseAlgorithm.save, with the step's class and arguments as they are now (load rebuilds it from them)
        self.policy_step_spec = (type(self.policy_step), self.policy_step.get_constructor_parameters())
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
            "_phase_stats",
            "_online_params",
            "_target_params",
            "actor_target",
            "_compiled_losses",
            "value_objective",
            "_autocast_dtype",
            "policy_step",
            "_legacy_state_scratch",
        ]

    def _get_torch_save_params(self) -> tuple[list[str], list[str]]:
        # the step's λ controller (where it has one) by its own state_dict; the step's state as policy_step.<name>
        # (files of earlier versions: <name>, read through the properties that _step_names_as_properties adds)
        state_dicts = ["policy", "policy.optimizer"]
        if self.lambda_controller is not None:
            state_dicts.append("lambda_controller")
        return state_dicts, [f"policy_step.{name}" for name in self.policy_step.own_state_names]

    def set_parameters(
        self, load_path_or_dict: str | dict[str, Any], exact_match: bool = True, device: th.device | str = "auto"
    ) -> None:
        # SB3's; files of earlier versions saved a λ controller beside every step: a step without one drops it
        if self.lambda_controller is None:
            if not isinstance(load_path_or_dict, dict):
                _, load_path_or_dict, _ = load_from_zip_file(load_path_or_dict, device=device)
                assert load_path_or_dict is not None
            load_path_or_dict = {k: v for k, v in load_path_or_dict.items() if k != "lambda_controller"}
        super().set_parameters(load_path_or_dict, exact_match, device)


#: every registered step's own state tensors (files of earlier versions saved them on the algorithm)
_STEP_STATE = tuple(dict.fromkeys(name for step in POLICY_STEPS.values() for name in step.state_names if name != "lambda"))


def _step_names_as_properties(cls: type) -> None:
    """
    The steps' arguments and state under the algorithm's names of earlier versions, as read-only properties of
    ``cls`` (their files and SB3's ``load`` use them): the base names none of them itself; the migration module lists
    the arguments (``MOVED_ARGUMENTS``), each step its state (``PolicyStep.state_names``).
    """

    def argument(name: str) -> property:
        return property(lambda self: self._step_argument(name), doc=f"the step's {name} (read-only)")

    def state(name: str) -> property:
        return property(lambda self: self._step_state(name), doc=f"the step's {name} (read-only)")

    for name in MOVED_ARGUMENTS:
        if not hasattr(cls, name):  # λ's controller and its arguments: the properties above
            setattr(cls, name, argument(name))
    for name in _STEP_STATE:
        setattr(cls, name, state(name))


_step_names_as_properties(FRPOBase)
