"""LayerNorm in the critics and V (``policy_kwargs=dict(critic_layer_norm=True)``): both policy steps, OfflineFRPO."""

from __future__ import annotations

import numpy as np
import pytest
import torch as th
from torch import nn

from sb3_frpo import FRPO, OfflineFRPO
from sb3_frpo.common.torch_layers import BatchedLayerNorm
from sb3_frpo.datasets import collect

SMALL = dict(learning_starts=64, batch_size=32, buffer_size=1000, seed=0)


def test_batched_layer_norm_is_each_member_s_layer_norm():
    th.manual_seed(0)
    norm = BatchedLayerNorm(3, 8)
    with th.no_grad():
        norm.weight.uniform_(0.5, 1.5)
        norm.bias.uniform_(-1, 1)
    x = th.randn(3, 5, 8)
    for i in range(3):
        ref = nn.LayerNorm(8)
        with th.no_grad():
            ref.weight.copy_(norm.weight[i, 0])
            ref.bias.copy_(norm.bias[i, 0])
        assert th.allclose(norm(x)[i], ref(x[i]), atol=1e-6)


@pytest.mark.parametrize(
    "env_id, policy_actions, fused",
    [
        ("Pendulum-v1", "replay", True),
        ("Pendulum-v1", "policy", True),
        ("Pendulum-v1", "replay", False),
        ("CartPole-v1", "policy", True),
    ],
)
def test_layer_norm_critics_train_save_and_load(env_id, policy_actions, fused, tmp_path):
    kwargs = dict(net_arch=[16, 16], critic_layer_norm=True, fused_critic=fused)
    model = FRPO("MlpPolicy", env_id, policy_actions=policy_actions, policy_kwargs=kwargs, **SMALL)
    norms = [m for m in model.critic.modules() if isinstance(m, (BatchedLayerNorm, nn.LayerNorm))]
    assert len(norms) == (2 if fused else 4)  # two hidden layers (per member when not fused)
    if model.value_net is not None:
        assert sum(isinstance(m, nn.LayerNorm) for m in model.value_net.modules()) == 2
    model.learn(200)
    model.save(tmp_path / "m")
    loaded = FRPO.load(tmp_path / "m", device="cpu")
    assert loaded.policy.critic_layer_norm
    for a, b in zip(model.critic.state_dict().values(), loaded.critic.state_dict().values(), strict=True):
        assert th.equal(a, b)


def test_layer_norm_offline_and_the_default_state_dict_is_unchanged():
    data = collect("Pendulum-v1", "random", 400, seed=0)
    model = OfflineFRPO(
        "MlpPolicy", None, dataset=data, batch_size=32, seed=0, policy_kwargs=dict(net_arch=[16], critic_layer_norm=True)
    )
    model.learn(20)
    assert any(isinstance(m, BatchedLayerNorm) for m in model.critic.modules())
    assert any(isinstance(m, nn.LayerNorm) for m in model.value_net.modules())
    plain = FRPO("MlpPolicy", "Pendulum-v1", policy_kwargs=dict(net_arch=[16]), **SMALL)
    assert not any("norm" in k for k in plain.policy.state_dict())
    with pytest.raises(TypeError, match="critic_layer_norm must be True or False, got 'yes'"):
        FRPO("MlpPolicy", "Pendulum-v1", policy_kwargs=dict(critic_layer_norm="yes"), **SMALL)
    assert np.isfinite(model.lambda_)  # trained without NaN


def test_offline_reverse_kl_defaults_to_layer_norm_critics_and_the_others_stay_plain(tmp_path):
    data = collect("Pendulum-v1", "random", 400, seed=0)
    given = dict(net_arch=[16])
    default = OfflineFRPO("MlpPolicy", None, dataset=data, batch_size=32, seed=0, policy_kwargs=given)
    assert given == dict(net_arch=[16])  # the caller's dict is not touched
    assert default.policy.critic_layer_norm
    assert any(isinstance(m, BatchedLayerNorm) for m in default.critic.modules())
    assert any(isinstance(m, nn.LayerNorm) for m in default.value_net.modules())
    for kwargs in (dict(divergence="kl"), dict(divergence="pearson"), dict(policy_kwargs=dict(critic_layer_norm=False))):
        plain = OfflineFRPO("MlpPolicy", None, dataset=data, batch_size=32, seed=0, **kwargs)
        assert not plain.policy.critic_layer_norm, kwargs
        assert not any("norm" in k for k in plain.policy.state_dict()), kwargs
    # a file keeps the networks it was saved with: a plain reverse-KL model loads plain
    plain = OfflineFRPO("MlpPolicy", None, dataset=data, batch_size=32, seed=0, policy_kwargs=dict(critic_layer_norm=False))
    plain.save(tmp_path / "plain")
    loaded = OfflineFRPO.load(tmp_path / "plain", device="cpu")
    assert not loaded.policy.critic_layer_norm
    default.save(tmp_path / "default")
    assert OfflineFRPO.load(tmp_path / "default", device="cpu").policy.critic_layer_norm
