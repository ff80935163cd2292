"""
``compile_update=True``: the gradient step through torch.compile does the same arithmetic as the eager one (the
online case against the plain reference is in test_equivalence.py), saves and loads, and is validated.
"""

import numpy as np
import pytest
import torch as th
from pendulum_expert import swing_up

from sb3_frpo import FRPO, OfflineFRPO
from sb3_frpo.datasets import collect

SMALL = dict(batch_size=32, policy_kwargs=dict(net_arch=[32, 32]))


def flat(model):
    return th.cat([p.detach().reshape(-1) for p in model.policy.parameters()])


@pytest.mark.parametrize("cls", [FRPO, OfflineFRPO])
def test_compile_update_must_be_a_bool(cls):
    kwargs = {"env": "Pendulum-v1"} if cls is FRPO else {}
    with pytest.raises(TypeError, match="compile_update must be True or False, got 'yes'"):
        cls("MlpPolicy", compile_update="yes", **kwargs)


def test_offline_compiled_steps_equal_eager_steps(tmp_path):
    data = collect("Pendulum-v1", swing_up, 400, noise_std=0.3, seed=0, kind="medium")
    eager = OfflineFRPO("MlpPolicy", None, dataset=data, divergence="neyman", seed=0, **SMALL)
    eager.learn(30)
    # Built and trained after the eager model: the seed resets torch's generator, so both see the same batches.
    compiled = OfflineFRPO("MlpPolicy", None, dataset=data, divergence="neyman", seed=0, compile_update=True, **SMALL)
    compiled.learn(30)
    assert compiled._compiled_losses is not None  # the compiled path ran
    assert th.allclose(flat(compiled), flat(eager), atol=1e-5)
    assert compiled.lambda_ == pytest.approx(eager.lambda_, abs=1e-5)

    compiled.save(tmp_path / "compiled")
    loaded = OfflineFRPO.load(tmp_path / "compiled", dataset=data)
    assert loaded.compile_update is True and loaded._compiled_losses is None
    obs = data.observations[:5]
    assert np.allclose(loaded.predict(obs, deterministic=True)[0], compiled.predict(obs, deterministic=True)[0])


@pytest.mark.parametrize("env_id", ["Pendulum-v1", "CartPole-v1"])
def test_per_state_step_compiles_into_one_graph_and_equals_eager(env_id):
    """The per-state step (bisection included) compiles without a graph break and does the eager arithmetic (with
    inductor drawing its random numbers as eager does: by default its own generator samples other actions)."""
    from torch._dynamo.utils import counters
    from torch._inductor import config as inductor_config

    kwargs = dict(policy_actions="policy", learning_starts=40, seed=0, **SMALL)
    eager = FRPO("MlpPolicy", env_id, divergence="neyman", **kwargs)
    eager.learn(60)
    counters.clear()
    compiled = FRPO("MlpPolicy", env_id, divergence="neyman", compile_update=True, **kwargs)
    with inductor_config.patch(fallback_random=True):
        compiled.learn(60)
    assert compiled._compiled_losses is not None
    assert sum(counters["graph_break"].values()) == 0, dict(counters["graph_break"])
    assert th.allclose(flat(compiled), flat(eager), atol=1e-4)
