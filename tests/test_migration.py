"""
The step's arguments in the step (``policy_step``, ``policy_step_kwargs``) and the flat spelling of earlier versions
through sb3_frpo.common.migration: a DeprecationWarning that spells the new call, the same step, the same training,
and the model files of the last version that took them flat (tests/fixtures/step_models) loading with their arguments.
"""

from __future__ import annotations

import inspect
import json
import os
import warnings

import numpy as np
import pytest
import torch as th
from stable_baselines3.common.env_util import make_vec_env

from sb3_frpo import AWR, FRPO, FixedLambda, OfflineFRPO, PerStateStep, ReplayStep
from sb3_frpo.common.migration import MOVED_ARGUMENTS

SMALL = dict(learning_starts=64, batch_size=32, buffer_size=1000, seed=0, policy_kwargs=dict(net_arch=[16]))
HERE = os.path.join(os.path.dirname(os.path.abspath(__file__)), "fixtures", "step_models")
with open(os.path.join(HERE, "expected.json")) as f:
    EXPECTED = json.load(f)

#: a value off the default for each flat argument, with the step that takes it
OLD_VALUES = {
    "n_policy_samples": ("per_state", 4),
    "target_divergence": ("per_state", 0.05),
    "std_trust_region": ("per_state", 0.01),
    "target_policy_interval": ("per_state", 10),
    "target_policy_tau": ("per_state", 0.1),
    "act_with_target_policy": ("per_state", True),
    "mean_trust_region": ("per_state", 0.01),
    "advantage_estimator": ("replay", "td_lambda"),
    "td_lambda": ("replay", 0.9),
    "target_clip_ratio": ("replay", 0.2),
    "lambda_lr": ("replay", 0.05),
    "lambda_init": ("replay", 0.5),
    "lambda_controller": ("replay", FixedLambda(0.25)),
    "action_bound_penalty": ("replay", 10.0),
    "temperature": ("replay", 0.5),
    "clip_margin": ("replay", 0.05),
    "max_weight": ("replay", 5.0),
    "advantage_normalization": ("replay", "batch_std"),
}


def test_frpo_takes_about_as_many_arguments_as_sac():
    parameters = [p for p in inspect.signature(FRPO.__init__).parameters if p != "self"]
    assert len(parameters) <= 33, parameters
    assert "policy_actions" not in parameters and not set(MOVED_ARGUMENTS) & set(parameters)
    assert set(OLD_VALUES) == set(MOVED_ARGUMENTS)  # every moved argument is tried below


@pytest.mark.parametrize("old", sorted(OLD_VALUES))
def test_each_flat_argument_warns_with_the_new_spelling_and_builds_the_same_step(old):
    step, value = OLD_VALUES[old]
    extra = {"target_policy_interval": 10} if old in ("act_with_target_policy", "mean_trust_region") else {}
    own = MOVED_ARGUMENTS[old][1]
    with pytest.warns(DeprecationWarning, match=rf"write FRPO\(policy_step='{step}', policy_step_kwargs=dict\(.*{own}="):
        flat = FRPO("MlpPolicy", "Pendulum-v1", policy_step=step, **{old: value}, **extra, **SMALL)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the new spelling warns of nothing
        new = FRPO("MlpPolicy", "Pendulum-v1", policy_step=step, policy_step_kwargs={own: value, **extra}, **SMALL)
    assert repr(flat.policy_step) == repr(new.policy_step)
    assert getattr(flat, old) == getattr(new, old)  # the old name reads the step's argument, for either spelling


def test_policy_actions_warns_and_names_its_step():
    with pytest.warns(
        DeprecationWarning, match=r"FRPO\(policy_actions='replay'\) is deprecated: write FRPO\(policy_step='replay'\)"
    ):
        model = FRPO("MlpPolicy", "Pendulum-v1", policy_actions="replay", **SMALL)
    assert type(model.policy_step) is ReplayStep and model.policy_actions == "replay"
    with pytest.warns(DeprecationWarning):
        assert type(FRPO("MlpPolicy", "Pendulum-v1", policy_actions="policy", **SMALL).policy_step) is PerStateStep


def test_the_two_spellings_train_bit_for_bit_alike():
    flat_arguments = dict(policy_actions="replay", temperature=0.5, max_weight=10.0, target_clip_ratio=0.3)
    with pytest.warns(DeprecationWarning):
        flat = FRPO("MlpPolicy", "Pendulum-v1", **flat_arguments, **SMALL)
    flat.learn(300)  # each built and trained in turn: SB3 seeds torch's global generator when it builds one
    step_kwargs = dict(temperature=0.5, max_weight=10.0, target_clip_ratio=0.3)
    new = FRPO("MlpPolicy", "Pendulum-v1", policy_step="replay", policy_step_kwargs=step_kwargs, **SMALL)
    new.learn(300)
    assert flat._n_updates == new._n_updates > 200
    for a, b in zip(flat.policy.parameters(), new.policy.parameters(), strict=True):
        assert th.equal(a, b)
    assert float(flat.lambda_controller.lambda_) == float(new.lambda_controller.lambda_) != 0.0


def test_unknown_and_conflicting_arguments_are_refused_by_name():
    with pytest.raises(TypeError, match="unexpected keyword argument 'n_policy_sample'"):
        FRPO("MlpPolicy", "Pendulum-v1", n_policy_sample=4)
    with pytest.raises(ValueError, match=r"temperature=0.5 and policy_step_kwargs\['temperature'\]=2.0: give one"):
        FRPO("MlpPolicy", "Pendulum-v1", temperature=0.5, policy_step_kwargs=dict(temperature=2.0), policy_step="replay")
    with pytest.raises(ValueError, match="td_lambda: an argument of the replay step; it needs policy_step='replay'"):
        FRPO("MlpPolicy", "Pendulum-v1", td_lambda=0.9)
    with pytest.raises(ValueError, match=r"unknown policy_step 'awr'; choose one of"):
        FRPO("MlpPolicy", "Pendulum-v1", policy_step="awr")
    with pytest.raises(ValueError, match=r"lambda_lr=0.2: with lambda_controller=FixedLambda"):
        ReplayStep(lambda_controller=FixedLambda(0.0), lambda_lr=0.2)
    with pytest.raises(ValueError, match="max_weight must be at least 1 in the per-state step"):
        PerStateStep(max_weight=0.5)


def test_the_zoo_s_flat_yaml_of_earlier_versions_still_builds(tmp_path):
    """An RL Zoo yaml entry written for an earlier version (flat step arguments) passes the zoo's check."""
    from sb3_frpo.zoo import check_yaml_entry

    path = tmp_path / "old_frpo.yml"
    path.write_text(
        "Pendulum-v1:\n  policy: 'MlpPolicy'\n  policy_actions: 'replay'\n  temperature: 0.5\n  n_timesteps: 1000\n"
    )
    check_yaml_entry(str(path), "Pendulum-v1")
    path.write_text("Pendulum-v1:\n  policy: 'MlpPolicy'\n  temprature: 0.5\n")
    with pytest.raises(ValueError, match=r"unknown hyperparameter\(s\) \['temprature'\]"):
        check_yaml_entry(str(path), "Pendulum-v1")


@pytest.mark.parametrize("name", sorted(EXPECTED["models"]))
def test_a_file_of_the_flat_version_loads_with_its_step_arguments(name, tmp_path):
    case = EXPECTED["models"][name]
    cls = {"FRPO": FRPO, "AWR": AWR, "OfflineFRPO": OfflineFRPO}[case["algo"]]
    env = make_vec_env(case["env"], n_envs=1, seed=0) if cls is not OfflineFRPO else None
    with warnings.catch_warnings():
        warnings.simplefilter("error", DeprecationWarning)  # a file is read, not re-spelled: nothing to warn about
        model = cls.load(os.path.join(HERE, name), env=env, device="cpu")
    actions, _ = model.predict(np.array(case["observations"], dtype=np.float32), deterministic=True)
    np.testing.assert_allclose(actions, np.array(case["actions"], dtype=actions.dtype), rtol=1e-6, atol=1e-6)
    for key, value in case["step"].items():
        if key == "lambda":
            if model.lambda_controller is not None:  # the per-state step has no scalar λ (its file kept an unused one)
                assert float(model.lambda_controller.lambda_) == value
        else:
            assert getattr(model, key) == value, key
    step = model.policy_step
    assert step.temperature == case["step"]["temperature"]  # type: ignore[attr-defined]  # in the step itself
    if cls is not OfflineFRPO:
        model.learn(300, reset_num_timesteps=False)
    model.save(tmp_path / name)
    again = cls.load(tmp_path / name, device="cpu")
    assert repr(again.policy_step) == repr(model.policy_step)  # saved again in this version's form


def test_a_user_step_of_an_earlier_file_gets_the_arguments_the_algorithm_held():
    """A file of the flat version with a user's step (its spec without τ, which the algorithm held then)."""
    from test_step_objects import EmaLossStep

    from sb3_frpo.common.migration import saved_step_spec

    saved = {
        "policy_step_spec": (EmaLossStep, {"rate": 0.2, "n_samples": 4}),
        "temperature": 0.5,
        "max_weight": 5.0,
        "clip_margin": 0.02,
        "advantage_normalization": "none",
        "lambda_controller_spec": (FixedLambda, {"lambda_init": 0.0}),
        "action_bound_penalty": None,
    }
    cls, kwargs = saved_step_spec(saved)
    step = cls(**kwargs)
    assert cls is EmaLossStep and (step.rate, step.n_samples, step.temperature, step.max_weight) == (0.2, 4, 0.5, 5.0)
    assert (step.clip_margin, step.advantage_normalization) == (0.02, "none")
    assert saved == {}  # read: the step holds them now
