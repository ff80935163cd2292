"""Advantage-Weighted Regression (Peng et al., 2019) on FRPO's machinery: the KL member of fRPO's family."""

from __future__ import annotations

import copy
from typing import Any, ClassVar, TypeVar

import torch as th
from gymnasium import spaces
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback, Schedule

from sb3_frpo.common.lambda_controllers import FixedLambda
from sb3_frpo.common.policy_steps import AWR_TD_LAMBDA, ReplayStep
from sb3_frpo.frpo.frpo import AWR_RECIPE, FRPO
from sb3_frpo.frpo.policies import FRPOPolicy

SelfAWR = TypeVar("SelfAWR", bound="AWR")

#: AWR's networks and policy (``awr_configs.py``, ``learning/rl_agent.py``): [128, 64] ReLU actor and critic, SGD
#: with momentum 0.9, the actor's output layer initialised at scale 0.01, σ fixed at 0.4 (``action_std``), a linear
#: mean, actions stored as drawn, values in units of 1/(1 − γ), observations normalised by running statistics frozen
#: after 300k samples
AWR_POLICY_KWARGS: dict[str, Any] = dict(AWR_RECIPE["policy_kwargs"])


class AWR(FRPO):
    """
    Advantage-Weighted Regression (AWR; Peng, Kumar, Zhang and Levine, 2019, arXiv:1910.00177), as its authors'
    implementation runs it (xbpeng/awr: ``learning/awr_agent.py``, ``awr_configs.py``). Each iteration collects
    ``train_freq`` env steps with the current policy into a replay of ``buffer_size``, then

    1. recomputes the TD(λ) return ``R^λ`` of every row of the buffer with the current V, and trains V on it for
       ``critic_gradient_steps`` mini-batches (``_update``: the critic steps);
    2. recomputes ``R^λ`` with the new V, z-scores ``A = R^λ − V`` over the buffer (``_calc_adv``), and fits the
       policy by ``actor_gradient_steps`` mini-batches of the weighted log-likelihood with weights
       ``min(exp(A / temperature), max_weight)`` (``weight_clip``), plus the action-bound penalty.

    It is fRPO's KL member (Eq. 22 with ``f = KL``, whose λ is a constant factor: fixed at 0) with AWR's advantage,
    so it shares :class:`~sb3_frpo.FRPO`'s machinery: ``AWR(...)`` trains exactly as
    ``FRPO(..., divergence="kl", **awr_recipe("Hopper-v5", advantage="td_lambda"))``. The defaults are AWR's for
    Hopper (``awr_configs.py``); :func:`sb3_frpo.awr_recipe` and ``hyperparams/awr.yml`` have its other MuJoCo envs'.
    Evaluation with the mean action is ``predict(deterministic=True)``. Results: the Results page (Table 2's AWR
    column).

    :param policy: the policy model (``MlpPolicy``, ``CnnPolicy``, ``MultiInputPolicy``)
    :param env: the environment to learn from (if registered in Gym, can be str)
    :param learning_rate: the actor's learning rate (``actor_stepsize``; Hopper's 1e-4), or a schedule
    :param buffer_size: size of the replay buffer (``replay_buffer_size``)
    :param train_freq: env steps collected per iteration (``samples_per_iter``)
    :param batch_size: mini-batch size of both phases (``actor_batch_size``, ``critic_batch_size``)
    :param critic_learning_rate: V's learning rate (``critic_stepsize``)
    :param critic_gradient_steps: V's steps per iteration (``critic_steps``)
    :param actor_gradient_steps: the policy's steps per iteration (``actor_steps``)
    :param gamma: the discount factor (``discount``)
    :param td_lambda: λ of the TD(λ) returns in [0, 1] (``td_lambda``; 1 is the Monte-Carlo return)
    :param temperature: the temperature of ``exp(A / temperature)`` (``temp``)
    :param max_weight: the cap on the weights (``weight_clip``)
    :param action_bound_penalty: the weight of the penalty on mean actions beyond the action bounds
        (``awr_agent.py``: ``_actor_bound_loss_weight``)
    :param replay_buffer_class: a :class:`~sb3_frpo.common.buffers.MonteCarloReplayBuffer` subclass (default: it)
    :param replay_buffer_kwargs: keyword arguments to pass to the replay buffer on creation
    :param stats_window_size: window size for the rollout logging
    :param tensorboard_log: the log location for tensorboard (if None, no logging)
    :param policy_kwargs: arguments of the policy on creation, on top of AWR's (``AWR_POLICY_KWARGS``: e.g.
        ``fixed_std=0.2`` for Ant)
    :param verbose: verbosity level: 0 for no output, 1 for info messages, 2 for debug messages
    :param seed: seed for the pseudo random generators
    :param device: device (cpu, cuda, ...) on which the code should be run
    :param _init_setup_model: whether or not to build the network at the creation of the instance
    """

    #: AWR's Gaussian policy (its discrete-action configs are another policy): Box actions only
    supported_action_spaces: ClassVar[tuple[type[spaces.Space], ...]] = (spaces.Box,)

    def __init__(
        self,
        policy: str | type[FRPOPolicy],
        env: GymEnv | str,
        learning_rate: float | Schedule = AWR_RECIPE["learning_rate"],
        buffer_size: int = AWR_RECIPE["buffer_size"],
        train_freq: int = AWR_RECIPE["train_freq"],
        batch_size: int = AWR_RECIPE["batch_size"],
        critic_learning_rate: float = AWR_RECIPE["critic_learning_rate"],
        critic_gradient_steps: int = AWR_RECIPE["critic_gradient_steps"],
        actor_gradient_steps: int = AWR_RECIPE["actor_gradient_steps"],
        gamma: float = AWR_RECIPE["gamma"],
        td_lambda: float = AWR_TD_LAMBDA,
        temperature: float = AWR_RECIPE["policy_step_kwargs"]["temperature"],
        max_weight: float = AWR_RECIPE["policy_step_kwargs"]["max_weight"],
        action_bound_penalty: float = AWR_RECIPE["policy_step_kwargs"]["action_bound_penalty"],
        replay_buffer_class: type[ReplayBuffer] | None = None,
        replay_buffer_kwargs: dict[str, Any] | None = None,
        stats_window_size: int = 100,
        tensorboard_log: str | None = None,
        policy_kwargs: dict[str, Any] | None = None,
        verbose: int = 0,
        seed: int | None = None,
        device: th.device | str = "auto",
        _init_setup_model: bool = True,
    ):
        super().__init__(
            policy,
            env,
            learning_rate=learning_rate,
            buffer_size=buffer_size,
            learning_starts=0,  # AWR acts with its policy from the start
            batch_size=batch_size,
            gamma=gamma,
            train_freq=train_freq,
            replay_buffer_class=replay_buffer_class,
            replay_buffer_kwargs=replay_buffer_kwargs,
            divergence="kl",
            stats_window_size=stats_window_size,
            tensorboard_log=tensorboard_log,
            policy_kwargs={**copy.deepcopy(AWR_POLICY_KWARGS), **(policy_kwargs or {})},
            verbose=verbose,
            seed=seed,
            device=device,
            policy_step=ReplayStep(
                advantage="td_lambda",
                td_lambda=td_lambda,
                temperature=temperature,
                max_weight=max_weight,
                action_bound_penalty=action_bound_penalty,
                lambda_controller=FixedLambda(0.0),  # KL's λ scales every weight alike: AWR has none
            ),
            critic_learning_rate=critic_learning_rate,
            critic_gradient_steps=critic_gradient_steps,
            actor_gradient_steps=actor_gradient_steps,
            _init_setup_model=_init_setup_model,
        )

    def learn(  # type: ignore[override]
        self: SelfAWR,
        total_timesteps: int,
        callback: MaybeCallback = None,
        log_interval: int = 4,
        tb_log_name: str = "AWR",
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
    ) -> SelfAWR:
        return super().learn(
            total_timesteps=total_timesteps,
            callback=callback,
            log_interval=log_interval,
            tb_log_name=tb_log_name,
            reset_num_timesteps=reset_num_timesteps,
            progress_bar=progress_bar,
        )
