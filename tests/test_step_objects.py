"""
The policy step as an object that owns its arguments, state, saving and hooks, FRPO's default step, and
the callback side of the λ controller.
"""

from __future__ import annotations

import csv
import itertools

import pytest
import torch as th
from stable_baselines3.common.logger import configure
from stable_baselines3.common.utils import get_linear_fn

from sb3_frpo import FRPO, LambdaControllerSchedule, PerStateStep, PolicyStep, ReplayStep
from sb3_frpo.common.policy_steps import State

SMALL = dict(learning_starts=64, batch_size=32, buffer_size=1000, seed=0, policy_kwargs=dict(net_arch=[16]))


def test_the_default_step_is_the_per_state_step_and_replay_is_algorithm_1():
    model = FRPO("MlpPolicy", "Pendulum-v1", **SMALL)
    assert type(model.policy_step) is PerStateStep and model.policy_actions == "policy"
    assert model.value_net is None and model.n_policy_samples == 8
    replay = FRPO("MlpPolicy", "Pendulum-v1", policy_actions="replay", **SMALL)
    assert type(replay.policy_step) is ReplayStep and replay.value_net is not None and replay.n_policy_samples is None


def test_a_step_object_and_the_flat_arguments_build_the_same_step():
    flat = FRPO("MlpPolicy", "Pendulum-v1", n_policy_samples=4, target_policy_interval=10, **SMALL)
    flat.learn(100)  # each model built and trained in turn: SB3 seeds torch's global generator when it builds one
    given = FRPO("MlpPolicy", "Pendulum-v1", policy_step=PerStateStep(n_samples=4, target_policy_interval=10), **SMALL)
    given.learn(100)
    assert flat.policy_step.get_constructor_parameters() == given.policy_step.get_constructor_parameters()
    assert given.n_policy_samples == 4 and given.target_policy_interval == 10 and given.actor_target is not None
    for a, b in zip(flat.policy.parameters(), given.policy.parameters(), strict=True):
        assert th.equal(a, b)  # the same seed, the same step: the same arithmetic


@pytest.mark.parametrize(
    "kwargs,error,match",
    [
        (dict(policy_step=PerStateStep(), n_policy_samples=4), ValueError, "n_policy_samples: with policy_step="),
        (dict(policy_step=PerStateStep(), policy_actions="replay"), ValueError, "names another step"),
        (dict(policy_step=42), TypeError, "policy_step must be a step's name, a PolicyStep subclass or instance"),
        (dict(policy_actions="replay", n_policy_samples=4), ValueError, "n_policy_samples controls the per-state"),
        (dict(policy_step="replay", policy_step_kwargs=dict(temperature=2.0), temperature=0.5), ValueError, "give one"),
        (dict(policy_step=ReplayStep(), target_divergence=0.1), ValueError, "target_divergence: with policy_step="),
    ],
)
def test_conflicting_step_arguments_are_refused_by_name(kwargs, error, match):
    with pytest.raises(error, match=match):
        FRPO("MlpPolicy", "Pendulum-v1", **{**SMALL, **kwargs})


def test_the_step_checks_its_own_arguments():
    with pytest.raises(ValueError, match=r"^n_samples must be an integer of at least 2, got 1"):  # its own name
        PerStateStep(n_samples=1)
    with pytest.raises(ValueError, match=r"^n_policy_samples must be an integer of at least 2, got 1"):  # as given
        FRPO("MlpPolicy", "Pendulum-v1", policy_actions="policy", n_policy_samples=1)
    with pytest.raises(ValueError, match=r"^n_samples must be an integer of at least 2, got 1"):
        FRPO("MlpPolicy", "Pendulum-v1", policy_step="per_state", policy_step_kwargs=dict(n_samples=1))
    with pytest.raises(ValueError, match="mean_trust_region needs a target policy"):
        PerStateStep(mean_trust_region=0.01)


class EmaLossStep(PerStateStep):
    """A user's step with state of its own: the per-state step, plus an average of its actor loss and a counter."""

    name = "ema-loss"
    state_names = (*PerStateStep.state_names, "loss_ema", "hook_calls")

    def __init__(self, rate: float = 0.1, **kwargs):
        super().__init__(**kwargs)
        self.rate = rate

    def get_constructor_parameters(self):
        return {**super().get_constructor_parameters(), "rate": self.rate}

    def initial_state(self, algo) -> State:
        return {**super().initial_state(algo), "loss_ema": th.zeros(()), "hook_calls": th.zeros(())}

    def losses(self, algo, observations, actions, rewards, dones, targets, state):
        loss, stats, new_state = super().losses(algo, observations, actions, rewards, dones, targets, state)
        new_state["loss_ema"] = (1 - self.rate) * state["loss_ema"] + self.rate * stats["actor_loss"]
        new_state["hook_calls"] = state["hook_calls"]
        return loss, stats, new_state

    def after_update(self, algo) -> None:
        super().after_update(algo)
        self.hook_calls = self.hook_calls + 1


def test_a_user_defined_step_with_state_of_its_own_saves_and_loads(tmp_path):
    model = FRPO("MlpPolicy", "Pendulum-v1", policy_step=EmaLossStep(rate=0.2, n_samples=4), **SMALL)
    model.learn(200)
    step = model.policy_step
    assert float(step.hook_calls) == model._n_updates > 100  # the hook ran after every gradient step
    assert float(step.loss_ema) != 0.0
    model.save(tmp_path / "user_step")
    loaded = FRPO.load(tmp_path / "user_step", device="cpu")
    assert type(loaded.policy_step) is EmaLossStep and loaded.policy_actions == "ema-loss"
    assert loaded.policy_step.rate == 0.2 and loaded.policy_step.n_samples == 4
    for name in EmaLossStep.state_names:
        assert th.equal(getattr(loaded.policy_step, name), getattr(step, name)), name
    loaded.set_env(model.get_env())
    loaded.learn(10, reset_num_timesteps=False)
    assert float(loaded.policy_step.hook_calls) == float(step.hook_calls) + 10


def test_the_base_class_names_no_step_knob_and_shows_each_step_s_names():
    """common/frpo_base.py names none of a step's arguments or state; each step declares its own, and the algorithm
    shows them under the flat names of earlier versions, read-only, for whichever step it trains. (The λ controller
    is the one the base saves, by its state_dict: its name and arguments are the base's to show.)"""
    import inspect
    import re

    import sb3_frpo.common.frpo_base as base

    with open(base.__file__) as f:
        source = f.read()
    controller = {"lambda_controller", "target_clip_ratio", "lambda_lr", "lambda_init"}
    for step in (PerStateStep, ReplayStep):
        own = [*inspect.signature(step).parameters, *step.state_names]

        def used(n: str) -> bool:  # read, named or passed in code (not a word of prose)
            return any(re.search(p, source) for p in (rf"\.{n}\b", rf"[\"']{n}[\"']", rf"\b{n}="))

        named = [n for n in own if n != "lambda" and n not in controller and used(n)]
        assert not named, f"frpo_base.py names {step.__name__}'s {named}"
    model = FRPO("MlpPolicy", "Pendulum-v1", policy_step=PerStateStep(n_samples=4, target_policy_interval=100))
    assert model.n_policy_samples == 4 and model.target_policy_interval == 100 and model.mean_trust_region is None
    assert model.log_temperature.shape == ()
    replay = FRPO("MlpPolicy", "Pendulum-v1", policy_actions="replay")
    assert replay.n_policy_samples is None and float(replay.adv_running_var) == 1.0
    with pytest.raises(AttributeError):
        model.n_policy_samples = 16  # read-only: the step owns it


def test_a_step_that_is_not_a_policy_step_subclass_is_refused():
    class Mine:
        name = "mine"

    with pytest.raises(TypeError, match="policy_step must be a step's name, a PolicyStep subclass or instance"):
        FRPO("MlpPolicy", "Pendulum-v1", policy_step=Mine(), **SMALL)
    assert issubclass(EmaLossStep, PolicyStep)


def test_the_schedule_callback_moves_c_target_and_logs_lambda(tmp_path):
    model = FRPO("MlpPolicy", "Pendulum-v1", policy_actions="replay", **SMALL)
    model.set_logger(configure(str(tmp_path), ["csv"]))
    schedule = get_linear_fn(0.3, 0.1, 1.0)  # progress remaining 1 -> 0.3, 0 -> 0.1
    model.learn(600, callback=LambdaControllerSchedule({"target_clip_ratio": schedule}, update_every=100), log_interval=1)
    final = model.lambda_controller.target_clip_ratio
    assert final == pytest.approx(0.1, abs=1e-3)  # set last at the final step, progress remaining ~0
    with open(tmp_path / "progress.csv") as f:
        rows = [r for r in csv.DictReader(f) if r.get("train/target_clip_ratio")]
    values = [float(r["train/target_clip_ratio"]) for r in rows]
    assert values[0] > values[-1] and all(a >= b for a, b in itertools.pairwise(values))
    assert all(r.get("train/lambda") not in (None, "") for r in rows)
    # the saved model keeps the controller as it is now
    model.save(tmp_path / "scheduled")
    assert FRPO.load(tmp_path / "scheduled", device="cpu").lambda_controller.target_clip_ratio == final


def test_the_schedule_callback_names_bad_hyperparameters():
    model = FRPO("MlpPolicy", "Pendulum-v1", policy_actions="replay", **SMALL)
    with pytest.raises(ValueError, match=r"ClipRatioController has no hyperparameter 'c_target'; it has \["):
        model.learn(10, callback=LambdaControllerSchedule({"c_target": 0.2}))
    with pytest.raises(ValueError, match=r"target_clip_ratio must lie in \(0, 1\)"):
        model.learn(10, callback=LambdaControllerSchedule({"target_clip_ratio": 1.5}))
    with pytest.raises(ValueError, match="update_every must be a positive integer"):
        LambdaControllerSchedule({"target_clip_ratio": 0.2}, update_every=0)


def test_the_cli_names_the_steps_there_are():
    from sb3_frpo.cli import POLICY_ACTIONS
    from sb3_frpo.common.policy_steps import POLICY_STEPS

    assert sorted(POLICY_ACTIONS) == sorted(POLICY_STEPS)
