"""FRPO: f-divergence-regularized policy optimization, online (Algorithm 1)."""

from __future__ import annotations

import io
import pathlib
from typing import Any, ClassVar, TypeVar

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.noise import ActionNoise
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback, PyTorchObs, Schedule
from stable_baselines3.common.utils import get_parameters_by_name, polyak_update

from sb3_frpo.common.buffers import DictMonteCarloReplayBuffer, MonteCarloReplayBuffer, _MonteCarloReturns
from sb3_frpo.common.divergences import Divergence, get_divergence
from sb3_frpo.common.lambda_controllers import ClipRatioController, LambdaController
from sb3_frpo.common.logging import TrainStats
from sb3_frpo.common.objectives import (
    AWR_MAX_WEIGHT,
    DEFAULT_CLIP_MARGIN,
    Weights,
    advantage,
    check_finite_scalar,
    critic_loss,
    monte_carlo_value_loss,
    q_target,
    regression_weights,
    update_running_variance,
    weighted_log_likelihood_loss,
)
from sb3_frpo.frpo.policies import (
    CnnPolicy,
    FRPOPolicy,
    GaussianActor,
    MlpPolicy,
    MultiInputPolicy,
    ValueNetwork,
    critic_q_values,
)

SelfFRPO = TypeVar("SelfFRPO", bound="FRPO")

#: How advantages are put on the scale where τ = 1 means what it means in AWR.
ADVANTAGE_NORMALIZATIONS = ("none", "batch_std", "running_std")
#: Rate of the running advantage variance (an exponential average over ~1/rate gradient steps, a stand-in for AWR's
#: normalization over its 50k-sample buffer).
ADVANTAGE_EMA_RATE = 1e-3
#: The training statistics are checked for NaN/inf every this many gradient steps (one host read each time) and at
#: every log dump, so no gradient step waits for the host.
NONFINITE_CHECK_INTERVAL = 100
_EPS = 1e-8


def concat_obs(first: PyTorchObs, second: PyTorchObs) -> PyTorchObs:
    """Stack two batches of (possibly Dict) observations along the batch axis, for one forward pass."""
    if isinstance(first, dict):
        assert isinstance(second, dict)
        return {key: th.cat([first[key], second[key]], dim=0) for key in first}
    assert isinstance(second, th.Tensor)
    return th.cat([first, second], dim=0)


class FRPO(OffPolicyAlgorithm):
    """
    f-Divergence-Regularized Policy Optimization (fRPO), online, Algorithm 1 of the paper.

    Each gradient step samples a mini-batch from a replay buffer that stores Monte-Carlo returns, then

    1. estimates the advantage ``A = min_i Q̂_i(s, a) - V(s)`` (Eq. 32);
    2. forms ``y = (A - λ)/τ``, clips it into ``dom f*`` (Table 1) and measures the clipping ratio C;
    3. moves λ by Eq. (31) toward ``C = C_target`` (plus for an upper-bounded domain, minus for a lower-bounded one);
    4. regresses V on the Monte-Carlo return (Eq. 33) and the twin critics on ``r + γV̂(s')`` (Eq. 34);
    5. updates the target networks by Polyak averaging (``tau``);
    6. fits the Gaussian policy by the weighted log-likelihood ``E[log π_θ(a|s)·(f*)'(clip(y))]`` (Eq. 27).

    Where the paper is silent, the choices come from its online ancestor AWR (Peng et al., 2019) and are arguments:

    - **advantage scaling** (``advantage_normalization="running_std"``): advantages are divided by a running standard
      deviation before ``y`` is formed, since τ = 1 is "AWR's default", which AWR applies to z-scored advantages.
      The mean is not subtracted: λ already shifts ``y``. ``"batch_std"`` uses the mini-batch's std, ``"none"`` the
      raw advantage (then λ and τ are in reward units).
    - **clip margin** (``clip_margin=1e-2``): where ``(f*)'`` diverges at an upper bound ``h``, ``y`` is clipped to
      ``h - ε``; a lower bound (Pearson) clips to the bound itself, where the weight is 0.
    - **weight cap** (``max_weight=20``, AWR's): the final weight is capped, as every reference does.
    - **policy σ** (``policy_kwargs``): a state-independent learned log-std (IQL's, clipped to [-5, 2], initialized at
      ``log_std_init``), or a constant with ``policy_kwargs=dict(fixed_std=0.4)`` (AWR's).
    - **KL**: its domain is all of R, nothing clips, C is always 0 and the default controller keeps λ at
      ``lambda_init`` (the paper uses no C_target for KL): FRPO with ``divergence="kl"`` is AWR's weighting
      ``exp(A/τ)`` with a weight cap.

    Paper: "f-Divergence Regularized Policy Optimization" (fRPO). AWR: https://arxiv.org/abs/1910.00177

    :param policy: The policy model to use (MlpPolicy, CnnPolicy, MultiInputPolicy)
    :param env: The environment to learn from (if registered in Gym, can be str)
    :param learning_rate: learning rate for adam optimizer, the same for actor, critics and value network;
        it can be a function of the current progress remaining (from 1 to 0)
    :param buffer_size: size of the replay buffer
    :param learning_starts: how many steps of the model to collect transitions for before learning starts
    :param batch_size: Minibatch size for each gradient update
    :param tau: the soft update coefficient ("Polyak update", between 0 and 1) of the Q and V target networks
        (SB3's meaning; the paper's temperature τ is ``temperature``)
    :param gamma: the discount factor
    :param train_freq: Update the model every ``train_freq`` steps. Alternatively pass a tuple of frequency and unit
        like ``(5, "step")`` or ``(2, "episode")``.
    :param gradient_steps: How many gradient steps to do after each rollout (``-1``: as many as environment steps)
    :param action_noise: extra action noise (None by default; the Gaussian policy explores by itself)
    :param replay_buffer_class: a subclass of :class:`~sb3_frpo.common.buffers.MonteCarloReplayBuffer` (or of the
        Dict variant); selected automatically when ``None``
    :param replay_buffer_kwargs: Keyword arguments to pass to the replay buffer on creation
    :param optimize_memory_usage: store each observation once (SB3's memory-saving layout; the buffer keeps the
        terminal observations truncations bootstrap from in a side table). Not for Dict observations.
    :param divergence: the f-divergence: ``"pearson"`` (default, the paper's best online), ``"kl"``,
        ``"reverse_kl"``, ``"neyman"``, ``"hellinger"``, ``"alpha:<a>"``, or a
        :class:`~sb3_frpo.divergences.Divergence` instance
    :param temperature: τ of Eq. (19) > 0, the strength of the divergence regularization; the paper uses 1 online
    :param target_clip_ratio: C_target of Eq. (31) in (0, 1); the paper uses 0.15
    :param lambda_lr: β of Eq. (31) > 0; the paper uses 0.1
    :param lambda_init: initial λ
    :param lambda_controller: a :class:`~sb3_frpo.common.lambda_controllers.LambdaController` called at every
        gradient step with C; when given, ``target_clip_ratio``, ``lambda_lr`` and ``lambda_init`` are not used.
        Defaults to :class:`~sb3_frpo.common.lambda_controllers.ClipRatioController` (Eq. 31).
    :param clip_margin: ε > 0 below an upper domain bound (see above)
    :param max_weight: cap on the regression weight (``None``: no cap); AWR's 20 by default
    :param advantage_normalization: ``"running_std"`` (default), ``"batch_std"`` or ``"none"`` (see above)
    :param target_update_interval: update the target networks every ``target_update_interval`` gradient steps
    :param stats_window_size: Window size for the rollout logging
    :param tensorboard_log: the log location for tensorboard (if None, no logging)
    :param policy_kwargs: additional arguments to be passed to the policy on creation
        (``net_arch``, ``fixed_std``, ``log_std_init``, ...)
    :param verbose: Verbosity level: 0 for no output, 1 for info messages, 2 for debug messages
    :param seed: Seed for the pseudo random generators
    :param device: Device (cpu, cuda, ...) on which the code should be run
    :param compile_update: run the gradient step's forward passes, losses, weights and λ update through
        ``torch.compile`` (the same arithmetic; compiled on the first gradient step, which then takes tens of seconds;
        see docs/performance.md for what it buys). Off by default.
    :param _init_setup_model: Whether or not to build the network at the creation of the instance
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {
        "MlpPolicy": MlpPolicy,
        "CnnPolicy": CnnPolicy,
        "MultiInputPolicy": MultiInputPolicy,
    }
    policy: FRPOPolicy
    actor: GaussianActor
    value_net: ValueNetwork
    value_target: ValueNetwork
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
        temperature: float = 1.0,
        target_clip_ratio: float = 0.15,
        lambda_lr: float = 0.1,
        lambda_init: float = 0.0,
        lambda_controller: LambdaController | None = None,
        clip_margin: float = DEFAULT_CLIP_MARGIN,
        max_weight: float | None = AWR_MAX_WEIGHT,
        advantage_normalization: str = "running_std",
        target_update_interval: int = 1,
        stats_window_size: int = 100,
        tensorboard_log: str | None = None,
        policy_kwargs: dict[str, Any] | None = None,
        verbose: int = 0,
        seed: int | None = None,
        device: th.device | str = "auto",
        compile_update: bool = False,
        _init_setup_model: bool = True,
    ):
        self._init_frpo_hyperparameters(
            divergence=divergence,
            temperature=temperature,
            target_clip_ratio=target_clip_ratio,
            lambda_lr=lambda_lr,
            lambda_init=lambda_init,
            lambda_controller=lambda_controller,
            clip_margin=clip_margin,
            max_weight=max_weight,
            advantage_normalization=advantage_normalization,
            target_update_interval=target_update_interval,
            compile_update=compile_update,
        )
        super().__init__(
            policy,
            env,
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
            policy_kwargs=policy_kwargs,
            stats_window_size=stats_window_size,
            tensorboard_log=tensorboard_log,
            verbose=verbose,
            device=device,
            seed=seed,
            use_sde=False,
            sde_support=False,
            supported_action_spaces=None,  # checked in _wrap_env, with an error that says what is allowed
            support_multi_env=True,
        )
        self.target_update_interval = target_update_interval
        if _init_setup_model:
            self._setup_model()

    # ------------------------------------------------------------------ setup

    def _init_frpo_hyperparameters(
        self,
        divergence: str | float | Divergence,
        temperature: float,
        target_clip_ratio: float,
        lambda_lr: float,
        lambda_init: float,
        lambda_controller: LambdaController | None,
        clip_margin: float,
        max_weight: float | None,
        advantage_normalization: str,
        target_update_interval: int = 1,
        compile_update: bool = False,
    ) -> None:
        """Validate and store the hyperparameters FRPO and OfflineFRPO share."""
        if not isinstance(compile_update, bool):
            raise TypeError(f"compile_update must be True or False, got {compile_update!r}")
        self.compile_update = compile_update
        if isinstance(target_update_interval, bool) or not isinstance(target_update_interval, int) or target_update_interval < 1:
            raise ValueError(f"target_update_interval must be a positive integer, got {target_update_interval!r}")
        self.divergence = get_divergence(divergence)
        check_finite_scalar("temperature", temperature, 0.0)
        check_finite_scalar("target_clip_ratio", target_clip_ratio, 0.0, 1.0)
        check_finite_scalar("lambda_lr", lambda_lr, 0.0)
        check_finite_scalar("lambda_init", lambda_init)
        check_finite_scalar("clip_margin", clip_margin, 0.0)
        if max_weight is not None:
            check_finite_scalar("max_weight", max_weight, 0.0)
        if advantage_normalization not in ADVANTAGE_NORMALIZATIONS:
            raise ValueError(
                f"unknown advantage_normalization {advantage_normalization!r}; choose one of {list(ADVANTAGE_NORMALIZATIONS)}"
            )
        if lambda_controller is None:
            lambda_controller = ClipRatioController(target_clip_ratio, lambda_lr, lambda_init)
        elif not isinstance(lambda_controller, LambdaController):
            raise TypeError(
                f"lambda_controller must be a sb3_frpo.LambdaController (e.g. ClipRatioController, FixedLambda), "
                f"got {type(lambda_controller).__name__}"
            )
        self.temperature = float(temperature)
        self.target_clip_ratio = float(target_clip_ratio)
        self.lambda_lr = float(lambda_lr)
        self.lambda_init = float(lambda_init)
        self.lambda_controller = lambda_controller
        self.clip_margin = float(clip_margin)
        self.max_weight = None if max_weight is None else float(max_weight)
        self.advantage_normalization = advantage_normalization

    def _setup_model(self) -> None:
        if self.replay_buffer_class is None:
            self.replay_buffer_class = (
                DictMonteCarloReplayBuffer if isinstance(self.observation_space, spaces.Dict) else MonteCarloReplayBuffer
            )
        elif not issubclass(self.replay_buffer_class, _MonteCarloReturns):
            raise TypeError(
                f"FRPO needs a replay buffer that stores Monte-Carlo returns (Eq. 33): a subclass of "
                f"MonteCarloReplayBuffer or DictMonteCarloReplayBuffer, got {self.replay_buffer_class.__name__}"
            )
        self.replay_buffer_kwargs.setdefault("gamma", self.gamma)
        super()._setup_model()
        self._create_aliases()
        self._setup_frpo_state()

    def _setup_frpo_state(self) -> None:
        """Per-model state that is not a network: λ controller, advantage scale, logged statistics."""
        self.lambda_controller.setup(self.divergence, self.device)
        if getattr(self, "adv_running_var", None) is None:
            self.adv_running_var = th.ones((), device=self.device)
            self.adv_update_count = th.zeros((), device=self.device)
        self._train_stats = TrainStats()
        self._compiled_losses: Any = None  # compile_update: torch.compile(self._losses), made on first use
        self._online_params = [*self.critic.parameters(), *self.value_net.parameters()]
        self._target_params = [*self.critic_target.parameters(), *self.value_target.parameters()]
        self.batch_norm_stats = get_parameters_by_name(self.critic, ["running_"]) + get_parameters_by_name(
            self.value_net, ["running_"]
        )
        self.batch_norm_stats_target = get_parameters_by_name(self.critic_target, ["running_"]) + get_parameters_by_name(
            self.value_target, ["running_"]
        )

    def _create_aliases(self) -> None:
        self.actor = self.policy.actor
        self.critic = self.policy.critic
        self.critic_target = self.policy.critic_target
        self.value_net = self.policy.value_net
        self.value_target = self.policy.value_target

    @property
    def lambda_(self) -> float:
        """The current λ (reads the device)."""
        return float(self.lambda_controller.lambda_)

    # ------------------------------------------------------------------ the update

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

    def _target_q_values(self, observations: PyTorchObs, actions: th.Tensor) -> th.Tensor:
        """``Q̂_i(s, a)`` of every target critic, shape ``(B, n_critics)``."""
        with th.no_grad():
            return critic_q_values(self.critic_target, observations, actions)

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
            )
            if update:
                self.lambda_controller.update(weights.clip_ratio)  # Eq. (31)
        return advantages, weights

    def _value_loss(
        self, values: th.Tensor, q_targets: th.Tensor, returns: th.Tensor | None, mask: th.Tensor | None
    ) -> th.Tensor:
        """Algorithm 1, line 12 (online): regress V on the Monte-Carlo return, Eq. (33)."""
        return monte_carlo_value_loss(values, returns, mask)  # Eq. (33)

    def _critic_loss(
        self, observations: PyTorchObs, actions: th.Tensor, rewards: th.Tensor, dones: th.Tensor, next_values: th.Tensor
    ) -> th.Tensor:
        """Algorithm 1, line 13: twin critics on ``r + γ(1 - done)V̂(s')``, Eq. (34)."""
        target = q_target(rewards, dones, next_values, self.gamma)  # Eq. (34)
        return critic_loss(critic_q_values(self.critic, observations, actions), target)  # Eq. (34)

    def _actor_loss(self, observations: PyTorchObs, actions: th.Tensor, weights: th.Tensor) -> th.Tensor:
        """Algorithm 1, line 15: the f-weighted log-likelihood of Eq. (27)."""
        return weighted_log_likelihood_loss(self.actor.log_prob(observations, actions), weights)  # Eq. (27)

    def _optimize(self, value_loss: th.Tensor, critic_loss_: th.Tensor, actor_loss: th.Tensor) -> None:
        """
        Algorithm 1, lines 12, 13 and 15 in one step: the three losses touch disjoint parameters and their targets carry
        no gradient, so one backward of their sum gives each network exactly its own loss's gradient.
        """
        self.policy.optimizer.zero_grad(set_to_none=True)
        (value_loss + critic_loss_ + actor_loss).backward()
        self.policy.optimizer.step()

    def _update_targets(self) -> None:
        """Algorithm 1, line 14: exponential moving average of Q̂ and V̂ (SB3's Polyak ``tau``)."""
        if self._n_updates % self.target_update_interval == 0:
            with th.no_grad():
                th._foreach_lerp_(self._target_params, self._online_params, self.tau)
            polyak_update(self.batch_norm_stats, self.batch_norm_stats_target, 1.0)

    def _update_learning_rates(self) -> None:
        """SB3's learning-rate schedule on every parameter group (logged as ``train/learning_rate``)."""
        lr = self.lr_schedule(self._current_progress_remaining)
        self.logger.record("train/learning_rate", lr)
        for group in self.policy.optimizer.param_groups:
            group["lr"] = lr

    def _record_step(
        self,
        actor_loss: th.Tensor,
        critic_loss_: th.Tensor,
        value_loss: th.Tensor,
        advantages: th.Tensor,
        weights: Weights,
    ) -> None:
        self._train_stats.add(
            actor_loss=actor_loss,
            critic_loss=critic_loss_,
            value_loss=value_loss,
            **{"lambda": self.lambda_controller.lambda_},
            clip_ratio=weights.clip_ratio,
            weight_mean=weights.weights.mean(),
            weight_capped_ratio=weights.capped_ratio,
            advantage_mean=advantages.mean(),
            advantage_std=advantages.std(unbiased=False),
        )
        self._train_stats.add_max(weight_max=weights.weights.max())

    def train(self, gradient_steps: int, batch_size: int = 256) -> None:
        self.policy.set_training_mode(True)
        self._update_learning_rates()

        n_before = self._n_updates
        for _ in range(gradient_steps):
            self._train_step(self.replay_buffer.sample(batch_size, env=self._vec_normalize_env))  # Algorithm 1, line 7
        self._check_finite_since(n_before)

    def _check_finite_since(self, n_before: int) -> None:
        """Raise on NaN/inf statistics when the last ``train`` call crossed a multiple of ``NONFINITE_CHECK_INTERVAL``."""
        if self._n_updates // NONFINITE_CHECK_INTERVAL > n_before // NONFINITE_CHECK_INTERVAL:
            self._train_stats.check_finite(self._n_updates)

    def _train_step(self, data: Any) -> tuple[th.Tensor, th.Tensor, th.Tensor]:
        """One gradient step (Algorithm 1, lines 8-15) on a sampled mini-batch; returns the (value, critic, actor) losses."""
        with th.no_grad():
            # One forward of V̂ for the Q target's s' (B rows) and the truncated rows' bootstrap state s_{T+1} (K rows)
            all_values = self.value_target(concat_obs(data.next_observations, data.bootstrap_observations))
            n = data.rewards.shape[0]
            next_values, bootstrap_values = all_values[:n], all_values[n:]
            # G(s) of Eq. (33): the stored reward sum, plus γ^(T-t+1)·V̂(s_{T+1}) where the episode was truncated
            returns = data.returns.index_add(0, data.bootstrap_rows, data.bootstrap_discounts * bootstrap_values)
        losses = self._loss_function()(
            data.observations, data.actions, data.rewards, data.dones, next_values, returns, data.returns_mask
        )
        return self._apply_losses(*losses)

    def _losses(
        self,
        observations: PyTorchObs,
        actions: th.Tensor,
        rewards: th.Tensor,
        dones: th.Tensor,
        next_values: th.Tensor,
        returns: th.Tensor | None = None,
        returns_mask: th.Tensor | None = None,
    ) -> tuple[th.Tensor, th.Tensor, th.Tensor, th.Tensor, Weights]:
        """
        Algorithm 1, lines 8-13 and 15 up to the losses (the part ``compile_update`` compiles), online and offline
        alike: only the value loss differs (:meth:`_value_loss`; offline needs no ``returns``).
        """
        values = self.value_net(observations)
        q_targets = self._target_q_values(observations, actions)
        advantages, weights = self._policy_weights(q_targets, values)
        value_loss = self._value_loss(values, q_targets, returns, returns_mask)
        critic_loss_ = self._critic_loss(observations, actions, rewards, dones, next_values)
        actor_loss = self._actor_loss(observations, actions, weights.weights)
        return value_loss, critic_loss_, actor_loss, advantages, weights

    def _loss_function(self) -> Any:
        """:meth:`_losses`, through ``torch.compile`` when ``compile_update`` is set (compiled once per model, never saved)."""
        if not self.compile_update:
            return self._losses
        if self._compiled_losses is None:
            self._compiled_losses = th.compile(self._losses)
        return self._compiled_losses

    def _apply_losses(
        self, value_loss: th.Tensor, critic_loss_: th.Tensor, actor_loss: th.Tensor, advantages: th.Tensor, weights: Weights
    ) -> tuple[th.Tensor, th.Tensor, th.Tensor]:
        """Algorithm 1, lines 12-15 once the losses are formed: one optimizer step, Polyak updates, statistics."""
        self._optimize(value_loss, critic_loss_, actor_loss)
        self._n_updates += 1
        self._update_targets()
        losses = (value_loss.detach(), critic_loss_.detach(), actor_loss.detach())
        self._record_step(losses[2], losses[1], losses[0], advantages, weights)
        return losses

    # ------------------------------------------------------------------ SB3 plumbing

    @classmethod
    def _wrap_env(cls, env: GymEnv, verbose: int = 0, monitor_wrapper: bool = True) -> Any:  # type: ignore[override]
        # Runs before SB3's own assertions, on every env given to __init__, set_env and load
        check_action_space(env.action_space, cls.__name__)
        return super()._wrap_env(env, verbose, monitor_wrapper)

    def _setup_learn(
        self,
        total_timesteps: int,
        callback: MaybeCallback = None,
        reset_num_timesteps: bool = True,
        tb_log_name: str = "run",
        progress_bar: bool = False,
    ) -> Any:
        # The environment is about to be reset: the buffer's open episodes end here, as truncations.
        buffer = self.replay_buffer
        if buffer is None or not (reset_num_timesteps or self._last_obs is None) or not (buffer.full or buffer.pos > 0):
            return super()._setup_learn(total_timesteps, callback, reset_num_timesteps, tb_log_name, progress_bar)
        buffer.truncate_open_episodes()
        last = (buffer.pos - 1) % buffer.buffer_size
        codes = buffer.dones[last].copy()
        out = super()._setup_learn(total_timesteps, callback, reset_num_timesteps, tb_log_name, progress_bar)
        # SB3 marks the last transition of a memory-saving buffer done to cut its trajectory; this buffer has cut it
        # already, as a truncation, and keeps that.
        buffer.dones[last] = codes
        return out

    def dump_logs(self) -> None:
        self._train_stats.record(self.logger, prefix="train/", step=self._n_updates)
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        self.logger.record("train/std", float(self.actor.get_std().detach().mean()))
        super().dump_logs()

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

    def load_replay_buffer(
        self, path: str | pathlib.Path | io.BufferedIOBase, truncate_last_traj: bool = True
    ) -> None:
        super().load_replay_buffer(path, truncate_last_traj)
        if not isinstance(self.replay_buffer, _MonteCarloReturns):
            raise TypeError(
                f"{path!r} holds a {type(self.replay_buffer).__name__}, but FRPO needs a MonteCarloReplayBuffer "
                "(saved by FRPO.save_replay_buffer); convert an SB3 buffer with sb3_frpo's dataset tools"
            )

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
        ]

    def _get_torch_save_params(self) -> tuple[list[str], list[str]]:
        state_dicts = ["policy", "policy.optimizer"]
        return state_dicts, ["adv_running_var", "adv_update_count"]


def check_action_space(action_space: spaces.Space | None, algo: str) -> None:
    """FRPO's Gaussian policy needs a bounded continuous action space."""
    if action_space is None:
        return
    if not isinstance(action_space, spaces.Box):
        raise TypeError(
            f"{algo} supports only continuous actions (gymnasium.spaces.Box), got {action_space!r}; "
            "for discrete actions use an SB3 algorithm such as DQN or PPO"
        )
    if not (np.all(np.isfinite(action_space.low)) and np.all(np.isfinite(action_space.high))):
        raise ValueError(
            f"{algo} needs a bounded action space (finite low and high) to scale actions to [-1, 1], got {action_space!r}"
        )
