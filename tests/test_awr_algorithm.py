"""AWR as an algorithm of its own: AWR's defaults, FRPO's machinery, SB3's behaviour."""

import numpy as np
import pytest
import torch as th

from sb3_frpo import AWR, FRPO, awr_recipe


def test_awr_trains_exactly_as_frpo_kl_on_awr_s_recipe():
    """AWR(...) and FRPO(divergence="kl", **awr_recipe(env, advantage="td_lambda")): the same parameters after two
    iterations of AWR's data loop (the KL member of fRPO's family with AWR's advantage)."""
    awr = AWR("MlpPolicy", "Pendulum-v1", train_freq=512, critic_gradient_steps=20, actor_gradient_steps=50, seed=3)
    awr.learn(1024)  # each built and trained in turn: the seed sets the global streams they draw from
    recipe = {**awr_recipe("Hopper-v5", advantage="td_lambda"), "train_freq": 512, "critic_gradient_steps": 20}
    recipe["actor_gradient_steps"] = 50
    frpo = FRPO("MlpPolicy", "Pendulum-v1", divergence="kl", seed=3, **recipe)
    frpo.learn(1024)
    assert awr._n_updates == frpo._n_updates == 2 * 70
    before = FRPO("MlpPolicy", "Pendulum-v1", divergence="kl", seed=3, **recipe)
    moved = False
    for (name, p), q, r in zip(
        awr.policy.state_dict().items(), frpo.policy.state_dict().values(), before.policy.state_dict().values(), strict=True
    ):
        assert th.equal(p, q), name
        moved |= not th.equal(p, r)
    assert moved  # the comparison is of trained networks
    assert float(awr.lambda_controller.lambda_) == float(frpo.lambda_controller.lambda_) == 0.0


def test_awr_defaults_are_awr_s_hopper_config():
    """awr_configs.py, "Hopper-v2": actor_stepsize 1e-4, critic_stepsize 0.01, batch 256, 1000 actor and 200 critic
    steps, 2048 samples per iteration, replay 50k, discount 0.99, weight_clip 20, td_lambda 0.95, temp 1, action_std
    0.4, [128, 64] networks, SGD with momentum 0.9, normalizer_samples 300k."""
    model = AWR("MlpPolicy", "Pendulum-v1")
    assert model.learning_rate == 1e-4 and model.critic_learning_rate == 0.01 and model.batch_size == 256
    assert model.gradient_phases == (200, 1000) and model.train_freq.frequency == 2048 and model.buffer_size == 50_000
    assert model.gamma == 0.99 and model.max_weight == 20.0 and model.temperature == 1.0 and model.learning_starts == 0
    assert model.policy_step.advantage == "td_lambda" and model.policy_step.td_lambda == 0.95
    assert model.divergence.name == "kl" and model.action_bound_penalty == 10.0
    kwargs = model.policy_kwargs
    assert kwargs["fixed_std"] == 0.4 and kwargs["net_arch"] == [128, 64] and kwargs["normalizer_samples"] == 300_000
    assert kwargs["optimizer_class"] is th.optim.SGD and kwargs["optimizer_kwargs"] == {"momentum": 0.9}
    ant = AWR("MlpPolicy", "Pendulum-v1", learning_rate=5e-5, policy_kwargs=dict(fixed_std=0.2))  # Ant's
    assert ant.policy_kwargs["fixed_std"] == 0.2 and ant.policy_kwargs["net_arch"] == [128, 64]


def test_awr_saves_loads_and_predicts_as_awr(tmp_path):
    model = AWR("MlpPolicy", "Pendulum-v1", train_freq=256, critic_gradient_steps=5, actor_gradient_steps=5, seed=0)
    model.learn(512)
    obs = np.zeros((1, 3), dtype=np.float32)
    action, _ = model.predict(obs, deterministic=True)
    model.save(tmp_path / "awr")
    loaded = AWR.load(tmp_path / "awr")
    assert type(loaded) is AWR and loaded.policy_step.advantage == "td_lambda" and tuple(loaded.gradient_phases) == (5, 5)
    assert np.array_equal(loaded.predict(obs, deterministic=True)[0], action)
    loaded.set_env(model.get_env())
    loaded.learn(256, reset_num_timesteps=False)
    assert loaded.num_timesteps == 768


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(td_lambda=1.5), "td_lambda must be a number in \\[0, 1\\], got 1.5"),
        (dict(max_weight=-1.0), "max_weight"),
        (dict(critic_gradient_steps=0), "critic_gradient_steps must be a positive integer"),
    ],
)
def test_awr_bad_arguments_are_named(kwargs, match):
    with pytest.raises(ValueError, match=match):
        AWR("MlpPolicy", "Pendulum-v1", **kwargs)


def test_awr_zoo_entries_are_awr_s_per_env_settings(tmp_path):
    """hyperparams/awr.yml builds, per env, the model of FRPO(divergence="kl", **awr_recipe(env_id,
    advantage="td_lambda")): the same learning rate and policy arguments; an FRPO-only key is refused."""
    import os

    import yaml

    from sb3_frpo import awr_recipe
    from sb3_frpo.zoo import HYPERPARAMS_DIR, ZOO_KEYS, check_yaml_entry

    path = os.path.join(HYPERPARAMS_DIR, "awr.yml")
    with open(path) as f:
        text = f.read()
    for env_id, entry in yaml.safe_load(text).items():
        check_yaml_entry(path, env_id, "awr")
        kwargs = {k: v for k, v in entry.items() if k not in ZOO_KEYS}
        if "policy_kwargs" in kwargs:
            kwargs["policy_kwargs"] = eval(kwargs["policy_kwargs"], {"dict": dict})  # the zoo's own reading
        model = AWR(entry["policy"], env_id, _init_setup_model=False, **kwargs)
        recipe = awr_recipe(env_id)
        assert model.learning_rate == recipe["learning_rate"] and model.policy_kwargs == recipe["policy_kwargs"], env_id
    bad = tmp_path / "awr.yml"
    bad.write_text(text.replace("Hopper-v5:\n", "Hopper-v5:\n  divergence: 'pearson'\n", 1))
    with pytest.raises(ValueError, match="unknown hyperparameter\\(s\\) \\['divergence'\\] for awr"):
        check_yaml_entry(str(bad), "Hopper-v5", "awr")


def test_awr_refuses_discrete_actions_by_name():
    with pytest.raises(TypeError, match=r"AWR supports only continuous actions .*got Discrete\(2\)"):
        AWR("MlpPolicy", "CartPole-v1")
