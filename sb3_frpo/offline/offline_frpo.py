"""OfflineFRPO: fRPO as the policy-extraction step of IQL, trained on a fixed dataset (Sec. 3.5, Eq. 35, Sec. 4.2)."""

from __future__ import annotations

import math
import time
import warnings
from collections import deque
from typing import Any, NamedTuple, TypeVar

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.callbacks import BaseCallback, CallbackList, ProgressBarCallback
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback, Schedule
from stable_baselines3.common.utils import configure_logger

from sb3_frpo.common.frpo_base import FRPOBase
from sb3_frpo.common.lambda_controllers import LambdaController
from sb3_frpo.common.objectives import DEFAULT_CLIP_MARGIN, IQL_MAX_WEIGHT
from sb3_frpo.common.policies import FRPOPolicy
from sb3_frpo.common.policy_steps import ReplayStep
from sb3_frpo.common.utils import check_action_space, check_finite_scalar, scale_action
from sb3_frpo.common.value_objectives import ExpectileValue
from sb3_frpo.datasets.core import Dataset, DatasetError
from sb3_frpo.datasets.formats import load_dataset
from sb3_frpo.divergences import KL, Divergence, ReverseKL, get_divergence

SelfOfflineFRPO = TypeVar("SelfOfflineFRPO", bound="OfflineFRPO")

#: IQL clips dataset actions to ±(1 - 1e-5) before computing log-likelihoods (ikostrikov/implicit_q_learning).
ACTION_CLIP = 1.0 - 1e-5
#: IQL's locomotion reward scaling: rewards · 1000 / (max episode return - min episode return).
IQL_RETURN_RANGE = 1000.0
REWARD_SCALINGS = ("iql", "none")
#: The paper's offline temperatures: 1/15 (Sec. 4.2), and 1/3 for KL, IQL's inverse temperature β = 3.
OFFLINE_TEMPERATURE = 1.0 / 15.0
KL_TEMPERATURE = 1.0 / 3.0
ACTOR_LR_SCHEDULES = ("cosine", "constant")
#: The divergences whose critics and V get a LayerNorm after each hidden layer unless ``policy_kwargs`` says
#: ``critic_layer_norm`` (the offline protocol's rule on hopper-medium and -medium-expert, docs/results_offline.md;
#: LayerNorm in Q and V is IDQL's IQL and ReBRAC's critic). The other divergences keep plain MLPs: no rows decided them.
LAYER_NORM_DIVERGENCES: tuple[Divergence, ...] = (ReverseKL(),)


class OfflineSamples(NamedTuple):
    observations: th.Tensor
    actions: th.Tensor
    next_observations: th.Tensor
    dones: th.Tensor
    rewards: th.Tensor


class OfflineSampler:
    """
    The dataset as tensors on the model's device, sampled uniformly with torch's generator (seeded by SB3's
    ``set_random_seed``), so a gradient step never goes through numpy or the host. It takes the replay buffer's place
    (``OfflineFRPO.replay_buffer``), with the same ``sample`` call.

    :param dataset: the transitions
    :param action_space: the Box the actions are scaled from to [-1, 1], or a Discrete space (indices are kept)
    :param device: torch device
    :param reward_scale: factor applied to every reward
    """

    def __init__(self, dataset: Dataset, action_space: Any, device: th.device, reward_scale: float = 1.0):
        self.size = len(dataset)
        self.device = device
        self.observations = th.as_tensor(dataset.observations, dtype=th.float32, device=device)
        self.next_observations = th.as_tensor(dataset.next_observations, dtype=th.float32, device=device)
        if isinstance(action_space, spaces.Discrete):
            self.actions = th.as_tensor(dataset.actions.reshape(-1, 1), dtype=th.long, device=device)  # the indices
        else:
            scaled = scale_action(action_space, dataset.actions)  # SB3's [low, high] -> [-1, 1]
            self.actions = th.as_tensor(np.clip(scaled, -ACTION_CLIP, ACTION_CLIP), dtype=th.float32, device=device)
        self.rewards = th.as_tensor(dataset.rewards * reward_scale, dtype=th.float32, device=device).reshape(-1, 1)
        # Time-limit ends are not terminals (IQL): only terminals stop the bootstrap of Eq. (34).
        self.dones = th.as_tensor(dataset.terminals, dtype=th.float32, device=device).reshape(-1, 1)

    def sample(self, batch_size: int, env: Any = None) -> OfflineSamples:
        """``batch_size`` uniformly drawn transitions (``env``, SB3's VecNormalize argument, is not used)."""
        idx = th.randint(0, self.size, (batch_size,), device=self.device)
        return OfflineSamples(
            self.observations[idx], self.actions[idx], self.next_observations[idx], self.dones[idx], self.rewards[idx]
        )


class MissingDataset:
    """The replay buffer's place before a dataset is given: sampling says how to give one."""

    def sample(self, batch_size: int, env: Any = None) -> OfflineSamples:
        raise RuntimeError("OfflineFRPO has no dataset: pass dataset= to the constructor, to load(), or set_dataset()")


def iql_reward_scale(dataset: Dataset) -> float:
    """IQL's locomotion scaling ``1000 / (max - min episode return)`` (1.0 when all episodes return the same)."""
    returns = dataset.episode_returns()
    spread = float(returns.max() - returns.min()) if len(returns) else 0.0
    if spread <= 0:
        warnings.warn("all episodes have the same return: reward_scaling='iql' leaves rewards unscaled", stacklevel=3)
        return 1.0
    return IQL_RETURN_RANGE / spread


class _GradientStepProgressBar(ProgressBarCallback):
    """SB3's progress bar, advanced by one per gradient step (there is no training env to count)."""

    def _on_step(self) -> bool:
        self.pbar.update(1)
        return True


class OfflineFRPO(FRPOBase):
    """
    Offline fRPO: IQL (Kostrikov et al., 2022) with fRPO's policy extraction, trained on a fixed dataset.

    Each gradient step (Algorithm 1 with the offline branch):

    1. ``A = min_i Q̂_i(s, a) - V(s)`` (Eq. 32), ``y = (A - λ)/τ`` clipped into ``dom f*``, λ by Eq. (31);
    2. V by the expectile loss ``E[L_ρ2(min_i Q̂_i(s, a) - V(s))]`` (Eq. 35, expectile ρ = 0.7);
    3. the critics on ``r + γ(1 - terminal)V̂(s')`` (Eq. 34), then Polyak updates of Q̂ and V̂;
    4. the policy by the f-weighted log-likelihood of the dataset actions (Eq. 27).

    With ``divergence="kl"`` (whose τ defaults to 1/3) this is IQL's policy extraction ``exp(3·A)``. What IQL does that
    the paper does not mention is an argument, IQL's choice by default:

    - ``reward_scaling="iql"``: rewards · 1000 / (max - min episode return), IQL's locomotion rule (``"none"`` or a
      number for a fixed factor);
    - ``actor_lr_schedule="cosine"``: the actor's learning rate decays on a cosine over ``learn``'s budget
      (``"constant"`` to keep it);
    - ``max_weight=100``: the weight cap (IQL's ``EXP_ADV_MAX``); dataset actions are clipped to ±(1 - 1e-5);
    - ``advantage_normalization="none"``: raw advantages, as IQL (τ = 1/15 is on the scaled-reward advantage).

    With reverse KL (the default divergence) the critics and V have a LayerNorm after each hidden layer unless
    ``policy_kwargs`` sets ``critic_layer_norm`` (ours, from the offline protocol's rows; LayerNorm in Q and V is
    IDQL's IQL and ReBRAC's critic); the other divergences keep plain MLPs.

    ``learn(total_timesteps)`` counts gradient steps; ``num_timesteps`` is the number of gradient steps done, so
    callbacks' frequencies (``EvalCallback(eval_freq=...)``, ``CheckpointCallback(save_freq=...)``) are in gradient
    steps too.

    :param policy: The policy model to use (MlpPolicy)
    :param env: an env for evaluation whose spaces match the dataset, or ``None`` when the dataset carries its spaces
    :param dataset: a D4RL-style ``.hdf5``/``.npz`` path, a local Minari dataset (id or object), a dict of arrays, an
        SB3 ``ReplayBuffer`` or a file written by ``save_replay_buffer``, or a :class:`~sb3_frpo.datasets.Dataset`
    :param learning_rate: learning rate of Adam for all networks (3e-4, IQL's)
    :param batch_size: Minibatch size for each gradient update
    :param tau: Polyak coefficient of the target networks (0.005, IQL's)
    :param gamma: the discount factor
    :param divergence: the f-divergence; ``"reverse_kl"`` by default (the paper's offline pick, Table 3)
    :param temperature: τ > 0; ``None`` (default) takes the paper's offline values: 1/3 for KL (IQL's β = 3, the
        paper's KL row) and 1/15 for every other divergence
    :param target_clip_ratio: C_target in (0, 1); the paper uses 0.15
    :param lambda_lr: β of Eq. (31)
    :param lambda_init: initial λ
    :param lambda_controller: a :class:`~sb3_frpo.common.lambda_controllers.LambdaController`; Eq. (31) by default
    :param expectile: ρ of Eq. (35) in (0, 1); 0.7 as IQL
    :param clip_margin: ε > 0 below an upper domain bound, or ``"auto"`` (the ε at which the clipped weight equals
        ``max_weight``)
    :param max_weight: cap on the regression weight (None: no cap)
    :param advantage_normalization: ``"none"`` (default), ``"batch_std"`` or ``"running_std"``
    :param reward_scaling: ``"iql"``, ``"none"`` or a positive factor
    :param actor_lr_schedule: ``"cosine"`` or ``"constant"``
    :param target_update_interval: update the targets every this many gradient steps
    :param stats_window_size: Window size for the rollout logging
    :param tensorboard_log: the log location for tensorboard (if None, no logging)
    :param policy_kwargs: additional arguments to be passed to the policy on creation (with reverse KL,
        ``critic_layer_norm`` defaults to True)
    :param verbose: Verbosity level
    :param seed: Seed for the pseudo random generators
    :param device: Device (cpu, cuda, ...)
    :param compile_update: run the gradient step's forward passes, losses, weights and λ update through
        ``torch.compile`` (the same arithmetic; the first gradient step compiles, tens of seconds). Off by default.
    :param precision: ``"float32"`` (default), ``"bf16"`` (the hidden layers' matrix products in bfloat16, the output
        layers of Q, V and the actor in float32: see FRPO) or ``"auto"`` (bf16 where the device has it natively)
    :param _init_setup_model: Whether or not to build the network at the creation of the instance
    """

    def __init__(
        self,
        policy: str | type[FRPOPolicy],
        env: GymEnv | str | None = None,
        dataset: Any = None,
        learning_rate: float | Schedule = 3e-4,
        batch_size: int = 256,
        tau: float = 0.005,
        gamma: float = 0.99,
        divergence: str | float | Divergence = "reverse_kl",
        temperature: float | None = None,
        target_clip_ratio: float = 0.15,
        lambda_lr: float = 0.1,
        lambda_init: float = 0.0,
        lambda_controller: LambdaController | None = None,
        expectile: float = 0.7,
        clip_margin: float = DEFAULT_CLIP_MARGIN,
        max_weight: float | None = IQL_MAX_WEIGHT,
        advantage_normalization: str = "none",
        reward_scaling: str | float = "iql",
        actor_lr_schedule: str = "cosine",
        target_update_interval: int = 1,
        stats_window_size: int = 100,
        tensorboard_log: str | None = None,
        policy_kwargs: dict[str, Any] | None = None,
        verbose: int = 0,
        seed: int | None = None,
        device: th.device | str = "auto",
        compile_update: bool = False,
        precision: str = "float32",
        _init_setup_model: bool = True,
    ):
        resolved = get_divergence(divergence)
        if temperature is None:  # the paper fixes τ per divergence offline: KL is IQL (β = 3), the others 1/15
            temperature = KL_TEMPERATURE if resolved == KL() else OFFLINE_TEMPERATURE
        if resolved in LAYER_NORM_DIVERGENCES:  # a copy: the caller's dict stays as it was
            policy_kwargs = {"critic_layer_norm": True, **(policy_kwargs or {})}
        check_finite_scalar("expectile", expectile, 0.0, 1.0)
        if isinstance(reward_scaling, str):
            if reward_scaling not in REWARD_SCALINGS:
                raise ValueError(
                    f"unknown reward_scaling {reward_scaling!r}; choose one of {list(REWARD_SCALINGS)} or a positive number"
                )
        else:
            check_finite_scalar("reward_scaling", reward_scaling, 0.0)
        if actor_lr_schedule not in ACTOR_LR_SCHEDULES:
            raise ValueError(f"unknown actor_lr_schedule {actor_lr_schedule!r}; choose one of {list(ACTOR_LR_SCHEDULES)}")
        if not isinstance(batch_size, int) or batch_size < 1:
            raise ValueError(f"batch_size must be a positive integer, got {batch_size!r}")
        self.expectile = float(expectile)
        self.reward_scaling = reward_scaling
        self.actor_lr_schedule = actor_lr_schedule
        self.reward_scale = 1.0
        # The dataset takes the replay buffer's place and no env is stepped; the dataset may carry the spaces, so it is
        # read before the model is set up.
        super().__init__(
            policy,
            env,
            divergence=divergence,
            target_update_interval=target_update_interval,
            compile_update=compile_update,
            # offline the actions are the data's: Algorithm 1's step (Eq. 35's V), with the offline defaults
            policy_step=ReplayStep(
                temperature=temperature,
                clip_margin=clip_margin,
                max_weight=max_weight,
                advantage_normalization=advantage_normalization,
                **(
                    {"lambda_controller": lambda_controller}
                    if lambda_controller is not None
                    else {"target_clip_ratio": target_clip_ratio, "lambda_lr": lambda_lr, "lambda_init": lambda_init}
                ),
            ),
            precision=precision,
            _init_setup_model=False,
            learning_rate=learning_rate,
            buffer_size=0,
            learning_starts=0,
            batch_size=batch_size,
            tau=tau,
            gamma=gamma,
            train_freq=1,
            gradient_steps=1,
            stats_window_size=stats_window_size,
            tensorboard_log=tensorboard_log,
            policy_kwargs=policy_kwargs,
            verbose=verbose,
            seed=seed,
            device=device,
        )
        if dataset is not None:
            self._read_dataset(dataset)
        if _init_setup_model:
            if getattr(self, "observation_space", None) is None:
                raise ValueError("OfflineFRPO needs a dataset (or an env) to know its observation and action spaces")
            self._setup_model()

    def _read_dataset(self, source: Any) -> Dataset:
        dataset = load_dataset(source, env=self.env)
        if self.env is None:
            if dataset.observation_space is None or dataset.action_space is None:
                raise DatasetError(
                    "the dataset carries no observation/action spaces (a dict or file without them): pass env= "
                    "to OfflineFRPO so its spaces are used"
                )
            if getattr(self, "observation_space", None) is None:
                self.observation_space = dataset.observation_space
                self.action_space = dataset.action_space
            else:
                dataset.check_spaces(self.observation_space, self.action_space, source="dataset vs model")
        check_action_space(self.action_space, type(self).__name__, self.supported_action_spaces)
        if self.env is None and dataset.env_id:
            self._recover_env(dataset.env_id)
        if isinstance(self.reward_scaling, str):
            self.reward_scale = iql_reward_scale(dataset) if self.reward_scaling == "iql" else 1.0
        else:
            self.reward_scale = float(self.reward_scaling)
        self._dataset = dataset
        self.replay_buffer = OfflineSampler(dataset, self.action_space, self.device, self.reward_scale)  # type: ignore[assignment]
        return dataset

    def _recover_env(self, env_id: str) -> None:
        """Make the dataset's env (as Minari's ``recover_environment``) for evaluation and SB3's callbacks."""
        import gymnasium as gym

        try:
            env = gym.make(env_id)
        except Exception as e:
            warnings.warn(f"could not make the dataset's env {env_id!r} ({e}); pass env= to use callbacks", stacklevel=3)
            return
        if getattr(self, "n_envs", None) is None:
            self.n_envs = 1
        self.set_env(env)

    def set_dataset(self, dataset: Any) -> None:
        """Use ``dataset`` (any form accepted by the constructor) from now on; its spaces must match the model's."""
        self._read_dataset(dataset)

    @property
    def dataset(self) -> Dataset | None:
        """The loaded dataset (not saved with the model)."""
        return getattr(self, "_dataset", None)

    @property
    def _sampler(self) -> OfflineSampler | None:
        """The dataset's sampler (in the replay buffer's place), None before a dataset is given."""
        return self.replay_buffer if isinstance(self.replay_buffer, OfflineSampler) else None

    def _setup_model(self) -> None:
        # OffPolicyAlgorithm._setup_model builds a replay buffer only where none is set: the dataset is in its place.
        if self.replay_buffer is None:
            self.replay_buffer = MissingDataset()  # type: ignore[assignment]
        super()._setup_model()

    def _value_objective(self) -> ExpectileValue:
        """Algorithm 1, line 12 (offline): V by the expectile loss on ``min_i Q̂_i(s, a) - V(s)``, Eq. (35)."""
        return ExpectileValue(self.expectile)

    def _update_learning_rate(self, optimizers: list[th.optim.Optimizer] | th.optim.Optimizer) -> None:
        # Mirrors BaseAlgorithm._update_learning_rate (every group at the schedule's lr, logged as train/learning_rate),
        # then sets the actor's group on IQL's cosine decay over the training budget (optax.cosine_decay_schedule).
        super()._update_learning_rate(optimizers)
        lr = self.lr_schedule(self._current_progress_remaining)
        if self.actor_lr_schedule == "cosine":
            lr = lr * 0.5 * (1.0 + math.cos(math.pi * (1.0 - self._current_progress_remaining)))
        for group in self.policy.optimizer.param_groups:
            if group.get("name") == "actor":
                group["lr"] = lr
        self.logger.record("train/actor_learning_rate", lr)

    def _setup_learn(
        self,
        total_timesteps: int,
        callback: MaybeCallback = None,
        reset_num_timesteps: bool = True,
        tb_log_name: str = "run",
        progress_bar: bool = False,
    ) -> tuple[int, BaseCallback]:
        # Mirrors BaseAlgorithm._setup_learn without the env reset (there may be no env, and none is stepped): the
        # counters, the logger and the callbacks, with a progress bar that counts gradient steps.
        self.start_time = time.time_ns()
        if self.ep_info_buffer is None or reset_num_timesteps:
            self.ep_info_buffer = deque(maxlen=self._stats_window_size)
            self.ep_success_buffer = deque(maxlen=self._stats_window_size)
        if reset_num_timesteps:
            self.num_timesteps = 0
            self._episode_num = 0
        else:
            total_timesteps += self.num_timesteps
        self._total_timesteps = total_timesteps
        self._num_timesteps_at_start = self.num_timesteps
        if not self._custom_logger:
            self._logger = configure_logger(self.verbose, self.tensorboard_log, tb_log_name, reset_num_timesteps)
        callback = self._init_callback(callback, progress_bar=False)
        if progress_bar:
            bar = _GradientStepProgressBar()
            bar.init_callback(self)
            callback = CallbackList([callback, bar])
            callback.init_callback(self)
        return total_timesteps, callback

    def learn(  # type: ignore[override]
        self: SelfOfflineFRPO,
        total_timesteps: int,
        callback: MaybeCallback = None,
        log_interval: int = 1000,
        tb_log_name: str = "OfflineFRPO",
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
    ) -> SelfOfflineFRPO:
        """
        Train for ``total_timesteps`` gradient steps on the dataset.

        :param total_timesteps: number of gradient steps
        :param callback: callback(s) called after every gradient step
        :param log_interval: dump the logs every this many gradient steps
        :param tb_log_name: the name of the run for TensorBoard logging
        :param reset_num_timesteps: whether to reset the gradient-step counter
        :param progress_bar: display a progress bar (tqdm and rich)
        """
        if self._sampler is None:
            raise RuntimeError("OfflineFRPO has no dataset: pass dataset= to the constructor, to load(), or set_dataset()")
        total_timesteps, callback = self._setup_learn(
            int(total_timesteps), callback, reset_num_timesteps, tb_log_name, progress_bar
        )
        callback.on_training_start(locals(), globals())
        while self.num_timesteps < total_timesteps:
            self.train(gradient_steps=1, batch_size=self.batch_size)
            self.num_timesteps += 1
            self._update_current_progress_remaining(self.num_timesteps, total_timesteps)
            callback.update_locals(locals())
            if not callback.on_step():
                break
            if log_interval and self.num_timesteps % log_interval == 0:
                self.dump_logs()
        callback.on_training_end()
        return self

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "_dataset"]

    @classmethod
    def load(  # type: ignore[override]
        cls,
        path: Any,
        env: GymEnv | None = None,
        device: th.device | str = "auto",
        custom_objects: dict[str, Any] | None = None,
        print_system_info: bool = False,
        force_reset: bool = True,
        dataset: Any = None,
        **kwargs: Any,
    ) -> OfflineFRPO:
        """SB3's ``load``, plus ``dataset=`` to keep training (the dataset itself is never saved in the model)."""
        model = super().load(
            path,
            env=env,
            device=device,
            custom_objects=custom_objects,
            print_system_info=print_system_info,
            force_reset=force_reset,
            **kwargs,
        )
        if dataset is not None:
            model.set_dataset(dataset)
        return model  # type: ignore[return-value]

    def save_replay_buffer(self, path: Any) -> None:
        raise NotImplementedError("OfflineFRPO has no replay buffer: its data is the dataset (see sb3_frpo.datasets)")

    def load_replay_buffer(self, path: Any, truncate_last_traj: bool = True) -> None:
        raise NotImplementedError(
            "OfflineFRPO has no replay buffer: give it data with dataset= or set_dataset() (a buffer file written by "
            "save_replay_buffer is accepted there)"
        )
