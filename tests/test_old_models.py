"""Model files saved by an earlier version (tests/fixtures/models, written by make_models.py) load and predict the same."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest
from stable_baselines3.common.env_util import make_vec_env

from sb3_frpo import FRPO, OfflineFRPO

HERE = os.path.join(os.path.dirname(os.path.abspath(__file__)), "fixtures", "models")
with open(os.path.join(HERE, "expected.json")) as f:
    EXPECTED = json.load(f)


@pytest.mark.parametrize("name", sorted(EXPECTED["models"]))
def test_an_old_model_file_loads_predicts_the_same_and_trains_on(name):
    case = EXPECTED["models"][name]
    cls = {"FRPO": FRPO, "OfflineFRPO": OfflineFRPO}[case["algo"]]
    env = make_vec_env(case["env"], n_envs=1, seed=0) if cls is FRPO else None
    model = cls.load(os.path.join(HERE, name), env=env, device="cpu")
    # the step it was saved with, whatever today's default (FRPO's was the replay step when they were written)
    assert model.policy_actions == ("policy" if "_policy_" in name else "replay")
    assert type(model.policy_step).__name__ == ("PerStateStep" if "_policy_" in name else "ReplayStep")
    actions, _ = model.predict(np.array(case["observations"], dtype=np.float32), deterministic=True)
    # the same up to float32 rounding: another CPU's kernels (AVX2 against AVX-512) may round one action by an ulp
    # (1.2e-7 seen), while a changed weight, layer or squashing moves them by orders of magnitude more
    np.testing.assert_allclose(actions, np.array(case["actions"], dtype=actions.dtype), rtol=1e-6, atol=1e-6)
    if model.lambda_controller is not None:  # the replay step's λ; the per-state step has none (its λ is per state)
        assert model.lambda_ == pytest.approx(case["lambda"], abs=0)
    else:
        assert np.isnan(model.lambda_) and "_policy_" in name
    if cls is FRPO:  # and it trains on
        model.learn(100, reset_num_timesteps=False)
        assert model.num_timesteps == 400
