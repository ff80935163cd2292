"""FRPO: f-divergence-regularized policy optimization, online (Algorithm 1)."""

from __future__ import annotations

import io
import pathlib
from typing import Any, TypeVar

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.noise import ActionNoise
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback, Schedule
from stable_baselines3.her.her_replay_buffer import HerReplayBuffer

from sb3_frpo.common.buffers import (
    DictMonteCarloReplayBuffer,
    HerMonteCarloReplayBuffer,
    MonteCarloReplayBuffer,
    MonteCarloReturnsMixin,
)
from sb3_frpo.common.frpo_base import FRPOBase
from sb3_frpo.common.lambda_controllers import PAPER_LAMBDA_LR, PAPER_TARGET_CLIP_RATIO
from sb3_frpo.common.migration import MOVED_ARGUMENTS, step_argument_aliases, upgrade_arguments
from sb3_frpo.common.policies import FRPOPolicy
from sb3_frpo.common.policy_steps import PER_STATE_MIN_STD, PerStateStep, PolicyStep, ReplayStep, make_policy_step
from sb3_frpo.common.utils import check_finite_scalar
from sb3_frpo.common.value_objectives import MonteCarloValue
from sb3_frpo.divergences import Divergence

__all__ = [
    "AWR_ENV_SETTINGS",
    "AWR_RECIPE",
    "FRPO",
    "PAPER_LAMBDA_LR",
    "PAPER_TARGET_CLIP_RATIO",
    "PER_STATE_MIN_STD",
    "RECOMMENDED_ONLINE",
    "PerStateStep",
    "ReplayStep",
    "awr_recipe",
]

#: The setting the docs recommend for online use: the per-state policy step with its defaults, bf16 where the device
#: has it natively (the per-state step's rows on docs/results_online.md; the online suite and its stability study there
#: settle the step's defaults). ``sb3-frpo train`` and the zoo's MuJoCo entries (hyperparams/frpo.yml) train it;
#: ``FRPO(...)``'s own default is the same step, in float32 (``precision="auto"`` is the one key it
#: adds); the paper's Algorithm 1 as written is ``policy_step="replay"``.
RECOMMENDED_ONLINE: dict[str, Any] = {"policy_step": "per_state", "precision": "auto"}

#: AWR's implementation (Peng et al., 2019; xbpeng/awr, ``awr_configs.py`` "Hopper-v2") as FRPO's arguments: with
#: it, ``FRPO(...)`` runs the paper's Algorithm 1 (the replay step, Eq. 32's advantage unless the step's
#: ``advantage="td_lambda"``) on AWR's recipe; ``FRPO(..., divergence="kl", **awr_recipe(env_id, advantage="td_lambda"))``
#: is AWR itself (:class:`sb3_frpo.AWR`). Each choice, with its source: replay 50k (``replay_buffer_size``), 2048 env steps
#: per iteration (``samples_per_iter``, ``train_freq``), then 200 critic and 1000 actor steps of batch 256
#: (``critic_steps``, ``actor_steps``; ``learning/awr_agent.py``: ``_update``), SGD with momentum 0.9 (``*_momentum``),
#: actor lr 1e-4 (Hopper's ``actor_stepsize``; other envs: ``awr_recipe(env_id)``) and critic lr 1e-2
#: (``critic_stepsize``) on values in units of 1/(1 − γ) (``learning/rl_agent.py``: ``_build_normalizer_val``),
#: [128, 64] ReLU networks, the actor's output layer initialised in [-0.01, 0.01] (``actor_init_output_scale``),
#: σ fixed at 0.4 (``action_std``), a linear mean with the action-bound penalty of weight 10 and actions stored as
#: drawn (``rl_agent.py``: ``_build_action_pd``, ``_action_bound_loss``; ``awr_agent.py``: ``_actor_bound_loss_weight``),
#: observations normalised by running statistics frozen after 300k samples (``normalizer_samples``; saved with the
#: model), weights capped at 20 (``weight_clip``), τ = 1 (``temp``), γ 0.99, AWR's advantages z-scored over the
#: buffer (Eq. 32's keep the step's ``advantage_normalization``), no random warm-up (AWR acts with its
#: policy from the start). Evaluation with the mean action is ``predict(deterministic=True)``. Where the zoo's
#: yaml needs it: ``sb3_frpo/hyperparams/frpo_awr.yml``. **The paper mode's documented recipe**:
#: ``FRPO("MlpPolicy", env, divergence="pearson", **AWR_RECIPE)``, Algorithm 1 as written on AWR's implementation,
#: learns Hopper-v5 where SB3's off-policy defaults around the same step plateau (the Results page has the rows).
AWR_RECIPE: dict[str, Any] = {
    "policy_step": "replay",
    "policy_step_kwargs": {"temperature": 1.0, "max_weight": 20.0, "action_bound_penalty": 10.0},
    "buffer_size": 50_000,
    "train_freq": 2048,
    "learning_starts": 0,
    "critic_gradient_steps": 200,
    "actor_gradient_steps": 1000,
    "batch_size": 256,
    "learning_rate": 1e-4,
    "critic_learning_rate": 1e-2,
    "gamma": 0.99,
    "policy_kwargs": {
        "net_arch": [128, 64],
        "optimizer_class": th.optim.SGD,
        "optimizer_kwargs": {"momentum": 0.9},
        "fixed_std": 0.4,
        "actor_init_output_scale": 0.01,
        "squash_mean": False,
        "clip_actions": False,
        "value_output_scale": 100.0,
        "normalize_observations": True,
        "normalizer_samples": 300_000,
    },
}

#: AWR's per-env settings where they differ from Hopper's (``AWR_RECIPE``), from xbpeng/awr ``awr_configs.py`` at its
#: last commit (748452d): the actor's ``actor_stepsize`` (lines 5, 31, 83, 135) and ``action_std`` (line 10); every
#: other setting is the same for the five MuJoCo tasks. Keyed by the env's name without its version.
AWR_ENV_SETTINGS: dict[str, dict[str, Any]] = {
    "Hopper": {},
    "HalfCheetah": {"learning_rate": 5e-5},
    "Walker2d": {"learning_rate": 2.5e-5},
    "Ant": {"learning_rate": 5e-5, "policy_kwargs": {"fixed_std": 0.2}},
    "Humanoid": {"learning_rate": 1e-5},
}


def awr_recipe(env_id: str, **step_kwargs: Any) -> dict[str, Any]:
    """
    ``AWR_RECIPE`` with AWR's own settings for ``env_id`` (``AWR_ENV_SETTINGS``: the actor's learning rate, and σ on
    Ant), as ``sb3_frpo/hyperparams/frpo_awr.yml`` has them; a new dict each call. ``step_kwargs`` join the replay
    step's arguments: ``awr_recipe("Hopper-v5", advantage="td_lambda")`` (AWR's advantage),
    ``awr_recipe("Hopper-v5", weighting="uniform")`` (a control).

    :raises ValueError: for an env AWR has no config for, naming the ones it has
    """
    import copy

    name = env_id.split("-")[0]
    if name not in AWR_ENV_SETTINGS:
        raise ValueError(f"AWR's awr_configs.py has no settings for {env_id!r}; it has {sorted(AWR_ENV_SETTINGS)}")
    recipe = copy.deepcopy(AWR_RECIPE)
    settings = copy.deepcopy(AWR_ENV_SETTINGS[name])
    recipe["policy_kwargs"].update(settings.pop("policy_kwargs", {}))
    recipe["policy_step_kwargs"].update(step_kwargs)
    recipe.update(settings)
    return recipe


#: The name of ``PER_STATE_MIN_STD`` in earlier versions (kept for imports of it).
POLICY_MODE_MIN_STD = PER_STATE_MIN_STD

SelfFRPO = TypeVar("SelfFRPO", bound="FRPO")


class FRPO(FRPOBase):
    """
    f-Divergence-Regularized Policy Optimization (fRPO), online.

    The policy step is an object chosen as SB3 chooses a replay buffer (``policy_step``, ``policy_step_kwargs``;
    :mod:`sb3_frpo.common.policy_steps`), which owns its arguments:

    - ``"per_state"`` (default, :class:`~sb3_frpo.common.policy_steps.PerStateStep`; ours, docs/objective.md): at
      each replayed state, actions of the current policy weighted by Eq. (22) with λ(s) solved exactly per state,
      fitted by Eq. (27); the critics evaluate the current policy; no V, so any SB3 replay buffer works;
    - ``"replay"`` (:class:`~sb3_frpo.common.policy_steps.ReplayStep`): **the paper's Algorithm 1 as written**, the
      replayed actions weighted by Eq. (22) with one λ steered by Eq. (31), V on the Monte-Carlo return (Eq. 33), the
      critics on ``r + γV̂(s')`` (Eq. 34). ``FRPO("MlpPolicy", env, divergence="pearson", **AWR_RECIPE)`` runs it on
      AWR's implementation (:func:`awr_recipe` per env).

    Where the paper is silent the choices are its ancestors' (AWR online; MPO for the sampled-action step) and are
    arguments of the step; docs/objective.md states each, the Results pages what they measure.

    Paper: "f-Divergence Regularized Policy Optimization" (fRPO). AWR: https://arxiv.org/abs/1910.00177

    :param policy: The policy model to use (MlpPolicy, CnnPolicy, MultiInputPolicy)
    :param env: The environment to learn from (if registered in Gym, can be str)
    :param learning_rate: learning rate for the optimizer, the same for actor, critics and value network;
        it can be a function of the current progress remaining (from 1 to 0)
    :param buffer_size: size of the replay buffer
    :param learning_starts: how many steps of the model to collect transitions for before learning starts
    :param batch_size: Minibatch size for each gradient update
    :param tau: the soft update coefficient ("Polyak update", between 0 and 1) of the Q and V target networks
        (SB3's meaning; the paper's temperature τ is the step's ``temperature``)
    :param gamma: the discount factor
    :param train_freq: Update the model every ``train_freq`` steps. Alternatively pass a tuple of frequency and unit
        like ``(5, "step")`` or ``(2, "episode")``.
    :param gradient_steps: How many gradient steps to do after each rollout (``-1``: as many as environment steps)
    :param action_noise: extra action noise (None by default; the Gaussian policy explores by itself)
    :param replay_buffer_class: with the replay step, a buffer that gives Monte-Carlo returns:
        :class:`~sb3_frpo.common.buffers.MonteCarloReplayBuffer` or its Dict variant (selected automatically when
        ``None``), or SB3's ``HerReplayBuffer`` (replaced by :class:`~sb3_frpo.common.buffers.HerMonteCarloReplayBuffer`,
        which recomputes each relabelled goal's return); with the per-state step, any SB3 replay buffer
    :param replay_buffer_kwargs: Keyword arguments to pass to the replay buffer on creation
    :param optimize_memory_usage: store each observation once (SB3's memory-saving layout; the buffer keeps the
        terminal observations truncations bootstrap from in a side table). Not for Dict observations.
    :param divergence: the f-divergence: ``"pearson"`` (default, the paper's best online), ``"kl"``,
        ``"reverse_kl"``, ``"neyman"``, ``"hellinger"``, ``"alpha:<a>"``, or a
        :class:`~sb3_frpo.divergences.Divergence` instance
    :param policy_step: the step by name, ``"per_state"`` (default) or ``"replay"``, or a
        :class:`~sb3_frpo.common.policy_steps.PolicyStep` subclass, built with ``policy_step_kwargs``; or a step
        object (e.g. ``PerStateStep(n_samples=16)``, or a user-defined step: its state saves and loads with the model)
    :param policy_step_kwargs: the arguments of the step ``policy_step`` names: the weights' ``temperature`` (τ of
        Eq. 19, 1 online), ``clip_margin``, ``max_weight`` and ``advantage_normalization`` for both; the per-state
        step's ``n_samples`` and its MPO-style options; the replay step's ``advantage``, ``weighting``, λ's controller
        (``target_clip_ratio``, ``lambda_lr``, ``lambda_init`` or ``lambda_controller``) and ``action_bound_penalty``
        (each documented on its class)
    :param target_update_interval: update the target networks every ``target_update_interval`` gradient steps
    :param stats_window_size: Window size for the rollout logging
    :param tensorboard_log: the log location for tensorboard (if None, no logging)
    :param policy_kwargs: additional arguments to be passed to the policy on creation
        (``net_arch``, ``fixed_std``, ``log_std_init``, ...; the per-state step floors a Box policy's σ at
        ``PER_STATE_MIN_STD`` = 0.1 unless ``min_std`` or ``fixed_std`` is set)
    :param verbose: Verbosity level: 0 for no output, 1 for info messages, 2 for debug messages
    :param seed: Seed for the pseudo random generators
    :param device: Device (cpu, cuda, ...) on which the code should be run
    :param compile_update: run the gradient step's losses through ``torch.compile`` (the same arithmetic; the first
        gradient step compiles, tens of seconds; docs/performance.md). Off by default.
    :param critic_learning_rate: the learning rate of Q and V when it differs from the actor's ``learning_rate`` (AWR:
        critic 1e-2, actor 1e-4 on Hopper; xbpeng/awr ``awr_configs.py``). ``None``: ``learning_rate`` for all
    :param critic_gradient_steps: with ``actor_gradient_steps``, AWR's data loop (``learning/awr_agent.py``:
        ``_update``): each ``train()`` takes this many steps of Q and V only, recomputes what the step reads from the
        buffer, then ``actor_gradient_steps`` steps of the actor only (AWR: 200 and 1000 per 2048 env steps).
        ``None``: every network at once, ``gradient_steps`` times
    :param actor_gradient_steps: see ``critic_gradient_steps``
    :param precision: ``"float32"`` (default) or ``"bf16"``: the gradient step's hidden layers in bfloat16
        (``torch.autocast``) where the CPU (AVX512-BF16/AMX) or GPU has it natively, float32 elsewhere with a warning;
        the output layers of Q, V and the actor stay float32, so the values the step subtracts keep float32
        resolution (docs/performance.md). ``"auto"``: bf16 where it is native, float32 elsewhere, no warning
    :param _init_setup_model: Whether or not to build the network at the creation of the instance
    :param deprecated_arguments: the flat step arguments of earlier versions (``policy_actions``,
        ``n_policy_samples``, ``temperature``, ...): still accepted, with a ``DeprecationWarning`` that spells the new
        call (:mod:`sb3_frpo.common.migration`)
    """

    policy: FRPOPolicy
    replay_buffer: MonteCarloReplayBuffer | DictMonteCarloReplayBuffer  # type: ignore[assignment]

    def __init__(
        self,
        policy: str | type[FRPOPolicy],
        env: GymEnv | str | None,
        learning_rate: float | Schedule = 3e-4,
        buffer_size: int = 1_000_000,
        learning_starts: int = 100,
        batch_size: int = 256,
        tau: float = 0.005,
        gamma: float = 0.99,
        train_freq: int | tuple[int, str] = 1,
        gradient_steps: int = 1,
        action_noise: ActionNoise | None = None,
        replay_buffer_class: type[ReplayBuffer] | None = None,
        replay_buffer_kwargs: dict[str, Any] | None = None,
        optimize_memory_usage: bool = False,
        divergence: str | float | Divergence = "pearson",
        policy_step: PolicyStep | str | type[PolicyStep] | None = None,
        policy_step_kwargs: dict[str, Any] | None = None,
        target_update_interval: int = 1,
        stats_window_size: int = 100,
        tensorboard_log: str | None = None,
        policy_kwargs: dict[str, Any] | None = None,
        verbose: int = 0,
        seed: int | None = None,
        device: th.device | str = "auto",
        compile_update: bool = False,
        critic_learning_rate: float | None = None,
        critic_gradient_steps: int | None = None,
        actor_gradient_steps: int | None = None,
        precision: str = "float32",
        _init_setup_model: bool = True,
        **deprecated_arguments: Any,
    ):
        if deprecated_arguments:
            unknown = sorted(set(deprecated_arguments) - {"policy_actions", *MOVED_ARGUMENTS})
            if unknown:
                raise TypeError(f"{type(self).__name__}.__init__() got an unexpected keyword argument {unknown[0]!r}")
            upgraded = upgrade_arguments(
                type(self).__name__,
                {"policy_step": policy_step, "policy_step_kwargs": policy_step_kwargs, **deprecated_arguments},
                default="per_state",
            )
            policy_step, policy_step_kwargs = upgraded.get("policy_step"), upgraded.get("policy_step_kwargs")
        try:
            step = make_policy_step(policy_step, policy_step_kwargs, default="per_state")
        except ValueError as e:  # an error names the argument as it was given: n_policy_samples, not n_samples
            message = str(e)
            for own, old in step_argument_aliases(deprecated_arguments).items():
                if message.startswith(f"{own} "):
                    message = old + message[len(own) :]
            raise ValueError(message) from None
        if critic_learning_rate is not None:
            check_finite_scalar("critic_learning_rate", critic_learning_rate, 0.0)
        if (critic_gradient_steps is None) != (actor_gradient_steps is None):
            raise ValueError(
                f"critic_gradient_steps ({critic_gradient_steps!r}) and actor_gradient_steps ({actor_gradient_steps!r}) "
                "go together (AWR's data loop): give both or neither"
            )
        for name, value in (("critic_gradient_steps", critic_gradient_steps), ("actor_gradient_steps", actor_gradient_steps)):
            if value is not None and (type(value) is not int or value < 1):
                raise ValueError(f"{name} must be a positive integer or None, got {value!r}")
        self.critic_learning_rate = critic_learning_rate
        #: AWR's data loop: the critics' and V's steps, then the actor's, per train() (None: every network at once)
        self.gradient_phases = None if critic_gradient_steps is None else (critic_gradient_steps, actor_gradient_steps)
        super().__init__(
            policy,
            env,
            divergence=divergence,
            target_update_interval=target_update_interval,
            compile_update=compile_update,
            policy_step=step,
            precision=precision,
            _init_setup_model=_init_setup_model,
            learning_rate=learning_rate,
            buffer_size=buffer_size,
            learning_starts=learning_starts,
            batch_size=batch_size,
            tau=tau,
            gamma=gamma,
            train_freq=train_freq,
            gradient_steps=gradient_steps,
            action_noise=action_noise,
            replay_buffer_class=replay_buffer_class,
            replay_buffer_kwargs=replay_buffer_kwargs,
            optimize_memory_usage=optimize_memory_usage,
            stats_window_size=stats_window_size,
            tensorboard_log=tensorboard_log,
            policy_kwargs=policy_kwargs,
            verbose=verbose,
            seed=seed,
            device=device,
        )

    def _setup_replay_buffer_class(self) -> None:
        if not self.policy_step.uses_value_network:  # no V, no Monte-Carlo returns: any SB3 replay buffer works
            if self.replay_buffer_class is None and self.optimize_memory_usage:
                # SB3's ReplayBuffer refuses its memory-saving layout with time-limit handling; this one keeps both
                self.replay_buffer_class = MonteCarloReplayBuffer
                self.replay_buffer_kwargs.setdefault("gamma", self.gamma)
            return
        # V regresses on Monte-Carlo returns (Eq. 33): the replay buffer must give them.
        if self.replay_buffer_class is None:
            self.replay_buffer_class = (
                DictMonteCarloReplayBuffer if isinstance(self.observation_space, spaces.Dict) else MonteCarloReplayBuffer
            )
        elif self.replay_buffer_class is HerReplayBuffer:  # SB3's HER, with each goal's returns recomputed
            self.replay_buffer_class = HerMonteCarloReplayBuffer
        elif not issubclass(self.replay_buffer_class, (MonteCarloReturnsMixin, HerMonteCarloReplayBuffer)):
            raise TypeError(
                f"FRPO needs a replay buffer that gives Monte-Carlo returns (Eq. 33): MonteCarloReplayBuffer, "
                f"DictMonteCarloReplayBuffer or HerReplayBuffer (or subclasses), got {self.replay_buffer_class.__name__}; "
                "with policy_step='per_state' any SB3 replay buffer works"
            )
        self.replay_buffer_kwargs.setdefault("gamma", self.gamma)

    def _value_objective(self) -> MonteCarloValue:
        """Algorithm 1, line 12 (online): V on the Monte-Carlo return, Eq. (33) (or AWR's R^λ, the replay step's
        target); with ``policy_kwargs=dict(value_output_scale=s)`` in AWR's units, ``0.5·E[((G − V)/s)²]``."""
        return MonteCarloValue(getattr(self.policy, "value_output_scale", None))

    def train(self, gradient_steps: int, batch_size: int = 256) -> None:
        normalizer = getattr(self.policy, "obs_normalizer", None)
        if normalizer is not None:  # AWR: the states of the new data folded in before each iteration's updates
            normalizer.update()
        super().train(gradient_steps, batch_size)

    def _store_transition(
        self,
        replay_buffer: ReplayBuffer,
        buffer_action: np.ndarray,
        new_obs: np.ndarray | dict[str, np.ndarray],
        reward: np.ndarray,
        dones: np.ndarray,
        infos: list[dict[str, Any]],
    ) -> None:
        normalizer = getattr(self.policy, "obs_normalizer", None)
        if normalizer is not None:  # AWR records the states of its paths (before VecNormalize's, if any)
            raw = self._last_original_obs if self._last_original_obs is not None else self._last_obs
            normalizer.record(raw)
        super()._store_transition(replay_buffer, buffer_action, new_obs, reward, dones, infos)

    def _update_learning_rate(self, optimizers: list[th.optim.Optimizer] | th.optim.Optimizer) -> None:
        # SB3's (every group at the schedule's lr), then the critics' and V's groups at critic_learning_rate
        super()._update_learning_rate(optimizers)
        if self.__dict__.get("critic_learning_rate") is not None:
            for group in self.policy.optimizer.param_groups:
                if group.get("name") in ("critic", "value"):
                    group["lr"] = self.critic_learning_rate
            self.logger.record("train/critic_learning_rate", self.critic_learning_rate)

    def _setup_learn(
        self,
        total_timesteps: int,
        callback: MaybeCallback = None,
        reset_num_timesteps: bool = True,
        tb_log_name: str = "run",
        progress_bar: bool = False,
    ) -> Any:
        # Mirrors OffPolicyAlgorithm._setup_learn, which resets the environment: the buffer's open episodes end
        # here, as truncations (a reset is one).
        buffer = self.replay_buffer
        if (
            not isinstance(buffer, MonteCarloReturnsMixin)
            or not (reset_num_timesteps or self._last_obs is None)
            or not (buffer.full or buffer.pos > 0)
        ):
            return super()._setup_learn(total_timesteps, callback, reset_num_timesteps, tb_log_name, progress_bar)
        buffer.truncate_open_episodes()
        last = (buffer.pos - 1) % buffer.buffer_size
        codes = buffer.dones[last].copy()
        out = super()._setup_learn(total_timesteps, callback, reset_num_timesteps, tb_log_name, progress_bar)
        # SB3 marks the last transition of a memory-saving buffer done to cut its trajectory; this buffer has cut it
        # already, as a truncation, and keeps that.
        buffer.dones[last] = codes
        return out

    def learn(
        self: SelfFRPO,
        total_timesteps: int,
        callback: MaybeCallback = None,
        log_interval: int = 4,
        tb_log_name: str = "FRPO",
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
    ) -> SelfFRPO:
        return super().learn(
            total_timesteps=int(total_timesteps),
            callback=callback,
            log_interval=log_interval,
            tb_log_name=tb_log_name,
            reset_num_timesteps=reset_num_timesteps,
            progress_bar=progress_bar,
        )

    def load_replay_buffer(self, path: str | pathlib.Path | io.BufferedIOBase, truncate_last_traj: bool = True) -> None:
        super().load_replay_buffer(path, truncate_last_traj)
        with_returns = (MonteCarloReturnsMixin, HerMonteCarloReplayBuffer)
        if self.policy_step.uses_value_network and not isinstance(self.replay_buffer, with_returns):
            raise TypeError(
                f"{path!r} holds a {type(self.replay_buffer).__name__}, but FRPO needs a MonteCarloReplayBuffer "
                "(saved by FRPO.save_replay_buffer); convert an SB3 buffer with sb3_frpo's dataset tools"
            )
