"""FRPO: f-divergence-regularized policy optimization, online (Algorithm 1)."""

from __future__ import annotations

import io
import pathlib
import warnings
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
from sb3_frpo.common.lambda_controllers import LambdaController
from sb3_frpo.common.objectives import AWR_MAX_WEIGHT, DEFAULT_CLIP_MARGIN
from sb3_frpo.common.policies import FRPOPolicy
from sb3_frpo.common.policy_steps import PER_STATE_MIN_STD, PerStateStep, PolicyStep, ReplayStep, make_policy_step
from sb3_frpo.common.utils import check_finite_scalar
from sb3_frpo.common.value_objectives import MonteCarloValue
from sb3_frpo.divergences import Divergence

__all__ = [
    "AWR_ENV_SETTINGS",
    "AWR_RECIPE",
    "FRPO",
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
#: adds); the paper's Algorithm 1 as written is ``policy_actions="replay"``.
RECOMMENDED_ONLINE: dict[str, Any] = {"policy_actions": "policy", "precision": "auto"}

#: AWR's implementation (Peng et al., 2019; xbpeng/awr, ``awr_configs.py`` "Hopper-v2") as FRPO's arguments: with
#: it, ``FRPO(...)`` runs the paper's Algorithm 1 (the replay step, Eq. 32's advantage unless
#: ``advantage_estimator="td_lambda"``) on AWR's recipe; ``{**AWR_RECIPE, "divergence": "kl", "advantage_estimator":
#: "td_lambda"}`` is AWR itself. Each choice, with its source: replay 50k (``replay_buffer_size``), 2048 env steps
#: per iteration (``samples_per_iter``, ``train_freq``), then 200 critic and 1000 actor steps of batch 256
#: (``critic_steps``, ``actor_steps``; ``learning/awr_agent.py``: ``_update``), SGD with momentum 0.9 (``*_momentum``),
#: actor lr 1e-4 (Hopper's ``actor_stepsize``; other envs: ``awr_recipe(env_id)``) and critic lr 1e-2
#: (``critic_stepsize``) on values in units of 1/(1 − γ) (``learning/rl_agent.py``: ``_build_normalizer_val``),
#: [128, 64] ReLU networks, the actor's output layer initialised in [-0.01, 0.01] (``actor_init_output_scale``),
#: σ fixed at 0.4 (``action_std``), a linear mean with the action-bound penalty of weight 10 and actions stored as
#: drawn (``rl_agent.py``: ``_build_action_pd``, ``_action_bound_loss``; ``awr_agent.py``: ``_actor_bound_loss_weight``),
#: observations normalised by running statistics frozen after 300k samples (``normalizer_samples``; saved with the
#: model), weights capped at 20 (``weight_clip``), τ = 1 (``temp``), γ 0.99, AWR's advantages z-scored over the
#: buffer (Eq. 32's keep FRPO's ``advantage_normalization``), no random warm-up (AWR acts with its
#: policy from the start). Evaluation with the mean action is ``predict(deterministic=True)``. Where the zoo's
#: yaml needs it: ``sb3_frpo/hyperparams/frpo_awr.yml``. **The paper mode's documented recipe**:
#: ``FRPO("MlpPolicy", env, divergence="pearson", **AWR_RECIPE)``, Algorithm 1 as written on AWR's implementation,
#: learns Hopper-v5 where SB3's off-policy defaults around the same step plateau (the Results page has the rows).
AWR_RECIPE: dict[str, Any] = {
    "policy_actions": "replay",
    "buffer_size": 50_000,
    "train_freq": 2048,
    "learning_starts": 0,
    "critic_gradient_steps": 200,
    "actor_gradient_steps": 1000,
    "batch_size": 256,
    "learning_rate": 1e-4,
    "critic_learning_rate": 1e-2,
    "gamma": 0.99,
    "temperature": 1.0,
    "max_weight": 20.0,
    "action_bound_penalty": 10.0,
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


def awr_recipe(env_id: str) -> dict[str, Any]:
    """
    ``AWR_RECIPE`` with AWR's own settings for ``env_id`` (``AWR_ENV_SETTINGS``: the actor's learning rate, and σ on
    Ant), as ``sb3_frpo/hyperparams/frpo_awr.yml`` has them; a new dict each call.

    :raises ValueError: for an env AWR has no config for, naming the ones it has
    """
    import copy

    name = env_id.split("-")[0]
    if name not in AWR_ENV_SETTINGS:
        raise ValueError(f"AWR's awr_configs.py has no settings for {env_id!r}; it has {sorted(AWR_ENV_SETTINGS)}")
    recipe = copy.deepcopy(AWR_RECIPE)
    settings = copy.deepcopy(AWR_ENV_SETTINGS[name])
    recipe["policy_kwargs"].update(settings.pop("policy_kwargs", {}))
    recipe.update(settings)
    return recipe


#: C_target and β of Eq. (31), the paper's online values: the replay step's λ controller's defaults
PAPER_TARGET_CLIP_RATIO = 0.15
PAPER_LAMBDA_LR = 0.1

#: The name of ``PER_STATE_MIN_STD`` in earlier versions (kept for imports of it).
POLICY_MODE_MIN_STD = PER_STATE_MIN_STD

SelfFRPO = TypeVar("SelfFRPO", bound="FRPO")


class FRPO(FRPOBase):
    """
    f-Divergence-Regularized Policy Optimization (fRPO), online.

    Two policy steps (:mod:`sb3_frpo.common.policy_steps`), chosen by ``policy_actions`` or given as ``policy_step``:

    - **the per-state step** (``policy_actions="policy"``, the default;
      :class:`~sb3_frpo.common.policy_steps.PerStateStep`, ours, docs/objective.md): at each replayed state, N actions
      of the current policy, weighted by Eq. (22) with λ(s) solved exactly per state, the policy fitted by Eq. (27)
      on them; the critics evaluate the current policy; no V (the Results page compares the two steps);
    - **the paper's Algorithm 1 as written** (``policy_actions="replay"``,
      :class:`~sb3_frpo.common.policy_steps.ReplayStep`). Each gradient step samples a mini-batch from a replay
      buffer that stores Monte-Carlo returns, then

      1. estimates the advantage ``A = min_i Q̂_i(s, a) - V(s)`` (Eq. 32);
      2. forms ``y = (A - λ)/τ``, clips it into ``dom f*`` (Table 1) and measures the clipping ratio C;
      3. moves λ by Eq. (31) toward ``C = C_target`` (plus for an upper-bounded domain, minus for a lower-bounded
         one);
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
    :param replay_buffer_class: with ``policy_actions="replay"``, a buffer that gives Monte-Carlo returns:
        :class:`~sb3_frpo.common.buffers.MonteCarloReplayBuffer` or its Dict variant (selected automatically when
        ``None``), or SB3's ``HerReplayBuffer`` (replaced by :class:`~sb3_frpo.common.buffers.HerMonteCarloReplayBuffer`,
        which recomputes each relabelled goal's return); with ``policy_actions="policy"``, any SB3 replay buffer
    :param replay_buffer_kwargs: Keyword arguments to pass to the replay buffer on creation
    :param optimize_memory_usage: store each observation once (SB3's memory-saving layout; the buffer keeps the
        terminal observations truncations bootstrap from in a side table). Not for Dict observations.
    :param divergence: the f-divergence: ``"pearson"`` (default, the paper's best online), ``"kl"``,
        ``"reverse_kl"``, ``"neyman"``, ``"hellinger"``, ``"alpha:<a>"``, or a
        :class:`~sb3_frpo.divergences.Divergence` instance
    :param temperature: τ of Eq. (19) > 0, the strength of the divergence regularization; the paper uses 1 online
    :param target_clip_ratio: the replay step's C_target of Eq. (31) in (0, 1); ``None``: the paper's 0.15
    :param lambda_lr: the replay step's β of Eq. (31) > 0; ``None``: the paper's 0.1
    :param lambda_init: the replay step's initial λ; ``None``: 0
    :param lambda_controller: a :class:`~sb3_frpo.common.lambda_controllers.LambdaController` the replay step calls at
        every gradient step with C; when given, ``target_clip_ratio``, ``lambda_lr`` and ``lambda_init`` are not used.
        Defaults to :class:`~sb3_frpo.common.lambda_controllers.ClipRatioController` (Eq. 31). The per-state step
        solves λ per state and reads none of the four: giving one with it warns (``UserWarning``).
    :param clip_margin: ε > 0 below an upper domain bound (see above), or ``"auto"``: the ε at which the clipped
        weight equals ``max_weight`` (:func:`~sb3_frpo.common.objectives.matching_clip_margin`), so C counts the
        capped samples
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
        see docs/performance.md for what it buys; with ``policy_actions="policy"`` and Box actions the sampled
        actions come from inductor's own random stream, the eager one's under
        ``torch._inductor.config.fallback_random = True``). Off by default.
    :param policy_actions: which policy step: ``"policy"`` (default, the per-state step; ours, docs/objective.md):
        actions of the current policy at each replayed state — ``n_policy_samples`` samples for Box actions, every
        action for Discrete ones —, weighted by Eq. (22) with λ(s) solved exactly per state (no scalar λ, no Eq. 31),
        the policy fitted by Eq. (27) on them, and the critics evaluating the current policy,
        ``r + γ(1 - done) E_{a'~π}[min_i Q̂_i(s', a')]``: no V, no Monte-Carlo return, so any SB3 replay buffer works
        (``HerReplayBuffer`` too). With Box actions this step floors the learned σ at ``PER_STATE_MIN_STD`` = 0.1
        unless ``policy_kwargs`` sets ``min_std`` (``None`` for no floor) or ``fixed_std``. ``"replay"``: **the
        paper's Algorithm 1 as written**, the replayed actions (above), which ``**AWR_RECIPE`` runs on AWR's
        implementation. A file saved without a step spec, whose default was ``"replay"``, loads with that step
    :param policy_step: the step by name, ``"per_state"`` or ``"replay"``, or a
        :class:`~sb3_frpo.common.policy_steps.PolicyStep` subclass, built with ``policy_step_kwargs`` (as SB3 builds
        ``replay_buffer_class`` with ``replay_buffer_kwargs``); or the step as an object, e.g.
        ``PerStateStep(n_samples=16, target_divergence=0.1)`` or a user-defined step (its state saves and loads with
        the model)
    :param policy_step_kwargs: the arguments of the step ``policy_step`` names, e.g. ``dict(n_samples=4)`` for
        ``"per_state"``, ``dict(advantage="td_lambda")`` or ``dict(weighting="uniform")`` for ``"replay"``
    :param n_policy_samples: the per-state step's ``n_samples`` (default 8), given flat as in earlier versions (and
        the zoo's yaml); likewise ``target_divergence``, ``std_trust_region``, ``target_policy_interval``,
        ``target_policy_tau``, ``act_with_target_policy`` and ``mean_trust_region``, documented on
        :class:`~sb3_frpo.common.policy_steps.PerStateStep`. ``None``: the step's default. Not with ``policy_step``
    :param target_divergence: see ``n_policy_samples``
    :param std_trust_region: see ``n_policy_samples`` (a floor on σ is ``policy_kwargs=dict(min_std=...)``)
    :param target_policy_interval: see ``n_policy_samples``
    :param target_policy_tau: see ``n_policy_samples``
    :param act_with_target_policy: see ``n_policy_samples``
    :param mean_trust_region: see ``n_policy_samples``
    :param advantage_estimator: the replay step's advantage, given flat (``ReplayStep(advantage=...)``): ``"q"``
        (Eq. 32, the default) or ``"td_lambda"`` (AWR's ``R^λ − V`` over the buffer; see
        :class:`~sb3_frpo.common.policy_steps.ReplayStep`). ``None``: the step's default
    :param td_lambda: the replay step's λ of AWR's TD(λ) returns (``ReplayStep(td_lambda=...)``; AWR: 0.95)
    :param critic_learning_rate: the learning rate of Q and V (their optimizer groups) when it differs from the
        actor's ``learning_rate`` (AWR: critic 1e-2, actor 1e-4 on Hopper; xbpeng/awr ``awr_configs.py``). ``None``:
        ``learning_rate`` for all
    :param critic_gradient_steps: with ``actor_gradient_steps``, AWR's data loop (``learning/awr_agent.py``:
        ``_update``): each ``train()`` takes this many steps of Q and V only, recomputes what the step reads from the
        buffer (AWR's returns with the new V), then ``actor_gradient_steps`` steps of the actor only, instead of
        ``gradient_steps`` steps of every network at once (AWR: 200 and 1000 per 2048 env steps, ``train_freq``).
        ``None``: Algorithm 1's joint step
    :param actor_gradient_steps: see ``critic_gradient_steps``
    :param action_bound_penalty: with the replay step and Box actions, add AWR's penalty on the mean outside
        ``[-1, 1]``, ``w·0.5·E[Σ_d (out-of-bound part of μ_d)²]``, to the actor's loss (AWR: w = 10 with a linear
        mean, ``policy_kwargs=dict(squash_mean=False)``; ``learning/rl_agent.py``: ``_action_bound_loss``). ``None``:
        no penalty
    :param precision: ``"float32"`` (default) or ``"bf16"``: the gradient step's hidden layers in bfloat16
        (``torch.autocast``), where the CPU (AVX512-BF16/AMX) or GPU has native bfloat16; elsewhere float32, with a
        warning. The output layers of Q, Q̂, V, V̂ and the actor (its mean, or its logits) compute in float32 on
        float32 inputs outside the autocast (``common/torch_layers.py: float32_output``), so the values the step
        subtracts — ``min Q̂ − V`` (Eq. 32), the sampled actions' Q within a state, the targets ``r + γV̂(s')`` — are
        not rounded to bfloat16's 8 significant bits (at Q ≈ 300 those are spaced by 2; the hidden layers'
        rounding leaves ~2% of the within-state spread, ``tests/test_precision.py``); weights, optimizer state and
        losses stay float32. ``"auto"``: bf16 where it is native, float32 elsewhere, no warning (resolved on the
        machine that runs the model, loaded ones too)
    :param _init_setup_model: Whether or not to build the network at the creation of the instance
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
        temperature: float = 1.0,
        target_clip_ratio: float | None = None,
        lambda_lr: float | None = None,
        lambda_init: float | None = None,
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
        policy_actions: str | PolicyStep | None = None,
        policy_step: PolicyStep | str | type[PolicyStep] | None = None,
        policy_step_kwargs: dict[str, Any] | None = None,
        n_policy_samples: int | None = None,
        target_divergence: float | None = None,
        std_trust_region: float | None = None,
        target_policy_interval: int | None = None,
        target_policy_tau: float | None = None,
        act_with_target_policy: bool = False,
        mean_trust_region: float | None = None,
        advantage_estimator: str | None = None,
        td_lambda: float | None = None,
        critic_learning_rate: float | None = None,
        critic_gradient_steps: int | None = None,
        actor_gradient_steps: int | None = None,
        action_bound_penalty: float | None = None,
        precision: str = "float32",
        _init_setup_model: bool = True,
    ):
        step = make_policy_step(
            policy_step,
            policy_actions,
            default=PerStateStep.name,
            policy_step_kwargs=policy_step_kwargs,
            n_policy_samples=n_policy_samples,
            target_divergence=target_divergence,
            std_trust_region=std_trust_region,
            target_policy_interval=target_policy_interval,
            target_policy_tau=target_policy_tau,
            act_with_target_policy=act_with_target_policy,
            mean_trust_region=mean_trust_region,
            advantage_estimator=advantage_estimator,
            td_lambda=td_lambda,
        )
        lambda_arguments = {
            "target_clip_ratio": target_clip_ratio,
            "lambda_lr": lambda_lr,
            "lambda_init": lambda_init,
            "lambda_controller": lambda_controller,
        }
        unused = [name for name, value in lambda_arguments.items() if value is not None]
        if unused and "lambda" not in step.state_names:  # the step never reads the λ controller
            warnings.warn(
                f"{', '.join(unused)}: not used by {type(step).__name__}, which solves λ per state; they steer the "
                "replay step's λ (Eq. 31, policy_step='replay')",
                UserWarning,
                stacklevel=2,
            )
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
        if action_bound_penalty is not None:
            check_finite_scalar("action_bound_penalty", action_bound_penalty, 0.0)
        self.critic_learning_rate = critic_learning_rate
        #: AWR's data loop: the critics' and V's steps, then the actor's, per train() (None: every network at once)
        self.gradient_phases = None if critic_gradient_steps is None else (critic_gradient_steps, actor_gradient_steps)
        self.action_bound_penalty = action_bound_penalty
        super().__init__(
            policy,
            env,
            divergence=divergence,
            temperature=temperature,
            target_clip_ratio=PAPER_TARGET_CLIP_RATIO if target_clip_ratio is None else target_clip_ratio,
            lambda_lr=PAPER_LAMBDA_LR if lambda_lr is None else lambda_lr,
            lambda_init=0.0 if lambda_init is None else lambda_init,
            lambda_controller=lambda_controller,
            clip_margin=clip_margin,
            max_weight=max_weight,
            advantage_normalization=advantage_normalization,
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
                "with policy_actions='policy' any SB3 replay buffer works"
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
