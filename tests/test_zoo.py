"""RL Zoo integration end to end with the real rl_zoo3 and Optuna: train, enjoy, -params, bad yaml, distributed tuning."""

import os
import subprocess
import sys

import gymnasium as gym
import numpy as np
import optuna
import pytest
import yaml

from sb3_frpo import FRPO
from sb3_frpo.zoo import HYPERPARAMS_DIR, check_yaml_entry

pytest.importorskip("rl_zoo3")


def zoo(*args, cwd, timeout=300):
    env = dict(os.environ, PYTHONUNBUFFERED="1", OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")
    return subprocess.run(
        [sys.executable, "-m", "sb3_frpo.zoo", *args], cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout
    )


def test_yaml_ships_with_the_package_and_reads_numbers():
    """Every shipped entry names only its algorithm's arguments, and PyYAML reads its numbers as numbers."""
    for conf, algo in (("frpo.yml", "frpo"), ("frpo_awr.yml", "frpo"), ("awr.yml", "awr")):
        path = os.path.join(HYPERPARAMS_DIR, conf)
        with open(path) as f:
            entries = yaml.safe_load(f)
        for env_id, entry in entries.items():
            check_yaml_entry(path, env_id, algo)
            for key in ("n_timesteps", "temperature", "buffer_size", "batch_size", "gamma", "max_weight"):
                if key in entry:
                    assert isinstance(entry[key], int | float) and not isinstance(entry[key], bool), (conf, env_id, key)
            rate = entry.get("learning_rate")
            assert rate is None or isinstance(rate, float) or str(rate).startswith("lin_"), (conf, env_id)


@pytest.mark.parametrize("conf", ["frpo.yml", "frpo_awr.yml"])
def test_every_entry_passes_only_what_its_step_reads(conf):
    """Each shipped entry builds its model without FRPO's warning about arguments its step does not read."""
    import warnings

    import torch as th

    from sb3_frpo.zoo import ZOO_KEYS

    with open(os.path.join(HYPERPARAMS_DIR, conf)) as f:
        entries = yaml.safe_load(f)
    for env_id, entry in entries.items():
        if env_id == "default":
            continue
        kwargs = {k: v for k, v in entry.items() if k not in ZOO_KEYS}
        if isinstance(entry.get("policy_kwargs"), str):
            kwargs["policy_kwargs"] = eval(entry["policy_kwargs"], {"dict": dict, "th": th})  # the zoo's own reading
        if isinstance(kwargs.get("learning_rate"), str):
            kwargs.pop("learning_rate")  # lin_<x>: the zoo's schedule
        env = env_id
        try:
            gym.make(env_id).close()
        except gym.error.DependencyNotInstalled:
            # LunarLanderContinuous needs Box2D, which the tests extra leaves out: the check is of the entry's
            # arguments, so a continuous-action env without that dependency stands in for it.
            env = "Pendulum-v1"
        with warnings.catch_warnings():
            warnings.simplefilter("error", UserWarning)
            FRPO(entry["policy"], env, _init_setup_model=False, **kwargs)


def test_awr_yaml_is_awr_recipe_per_env():
    """hyperparams/frpo_awr.yml's entries are sb3_frpo.awr_recipe(env_id), setting for setting."""
    import torch as th

    from sb3_frpo import AWR_ENV_SETTINGS, awr_recipe
    from sb3_frpo.zoo import ZOO_KEYS

    with open(os.path.join(HYPERPARAMS_DIR, "frpo_awr.yml")) as f:
        entries = yaml.safe_load(f)
    assert {env_id.split("-")[0] for env_id in entries} == set(AWR_ENV_SETTINGS)
    for env_id, entry in entries.items():
        kwargs = {k: v for k, v in entry.items() if k not in ZOO_KEYS and k != "divergence"}
        kwargs["policy_kwargs"] = eval(entry["policy_kwargs"], {"dict": dict, "th": th})
        assert kwargs == awr_recipe(env_id), env_id
    assert awr_recipe("Walker2d-v5")["learning_rate"] == 2.5e-5 and awr_recipe("Ant-v5")["policy_kwargs"]["fixed_std"] == 0.2
    with pytest.raises(ValueError, match="no settings for 'Swimmer-v5'; it has \\['Ant', 'HalfCheetah'"):
        awr_recipe("Swimmer-v5")


def test_zoo_trains_and_enjoys_awr(tmp_path):
    params = ["train_freq:128", "critic_gradient_steps:2", "actor_gradient_steps:2"]
    result = zoo("train", "--algo", "awr", "--env", "Hopper-v5", "-f", "logs", "-n", "256", "--eval-freq", "-1",
                 "-params", *params, cwd=tmp_path)  # fmt: skip
    assert result.returncode == 0, result.stderr[-3000:]
    from sb3_frpo import AWR

    model = AWR.load(tmp_path / "logs" / "awr" / "Hopper-v5_1" / "Hopper-v5.zip")
    assert type(model) is AWR and model.num_timesteps == 256 and model.policy_step.advantage == "td_lambda"
    assert tuple(model.gradient_phases) == (2, 2) and model.learning_rate == 1e-4  # awr.yml's Hopper-v5: AWR's own
    result = zoo("enjoy", "--algo", "awr", "--env", "Hopper-v5", "-f", "logs", "-n", "50", "--no-render", cwd=tmp_path)
    assert result.returncode == 0, result.stderr[-3000:]


def test_train_params_enjoy(tmp_path):
    result = zoo(
        "train",
        "--algo",
        "frpo",
        "--env",
        "Pendulum-v1",
        "-f",
        "logs",
        "-n",
        "300",
        "--eval-freq",
        "150",
        "--eval-episodes",
        "1",
        "--seed",
        "3",
        "--tensorboard-log",
        "tb",
        "--save-freq",
        "150",
        "-params",
        "learning_starts:50",
        "batch_size:32",
        "policy_step_kwargs:dict(temperature=0.5)",
        "divergence:'neyman'",
        cwd=tmp_path,
    )
    assert result.returncode == 0, result.stderr[-3000:]
    run = tmp_path / "logs" / "frpo" / "Pendulum-v1_1"
    assert (run / "Pendulum-v1.zip").exists() and (run / "best_model.zip").exists()
    assert (run / "rl_model_150_steps.zip").exists()
    assert (run / "evaluations.npz").exists() and list((tmp_path / "tb" / "Pendulum-v1").glob("FRPO_*"))
    with open(run / "Pendulum-v1" / "config.yml") as f:
        saved = dict(yaml.load(f, Loader=yaml.UnsafeLoader))
    assert saved["policy_step_kwargs"] == {"temperature": 0.5} and saved["divergence"] == "neyman"
    model = FRPO.load(run / "Pendulum-v1.zip")
    # the -params overrides reached the model
    assert model.temperature == 0.5 and model.divergence.name == "neyman" and model.batch_size == 32
    assert model.num_timesteps == 300

    result = zoo("enjoy", "--algo", "frpo", "--env", "Pendulum-v1", "-f", "logs", "-n", "250", "--no-render", cwd=tmp_path)
    assert result.returncode == 0, result.stderr[-3000:]
    assert "Mean reward" in result.stdout or "Episode Reward" in result.stdout


@pytest.mark.parametrize("env_id", ["CartPole-v1", "Acrobot-v1"])
def test_train_discrete_entries(env_id, tmp_path):
    """The zoo's discrete entries (a categorical policy, the per-state step) train, save and load as the zoo does."""
    result = zoo(
        "train",
        "--algo",
        "frpo",
        "--env",
        env_id,
        "-f",
        "logs",
        "-n",
        "300",
        "--eval-freq",
        "-1",
        "-params",
        "learning_starts:100",
        cwd=tmp_path,
    )
    assert result.returncode == 0, result.stderr[-3000:]
    model = FRPO.load(tmp_path / "logs" / "frpo" / f"{env_id}_1" / f"{env_id}.zip")
    with open(os.path.join(HYPERPARAMS_DIR, "frpo.yml")) as f:
        entry = yaml.safe_load(f)[env_id]
    assert entry["policy_step"] == "per_state" and model.policy_actions == "policy" and model.num_timesteps == 300
    assert model.action_space.n == {"CartPole-v1": 2, "Acrobot-v1": 3}[env_id]
    if env_id == "CartPole-v1":  # lin_1e-3: the zoo's linear schedule from 1e-3 to 0
        assert model.lr_schedule(1.0) == pytest.approx(1e-3) and model.lr_schedule(0.5) == pytest.approx(5e-4)


def test_bad_yaml_key_fails_clearly(tmp_path):
    conf = tmp_path / "bad.yml"
    conf.write_text("Pendulum-v1:\n  n_timesteps: 100\n  policy: MlpPolicy\n  temprature: 0.5\n")
    result = zoo("train", "--algo", "frpo", "--env", "Pendulum-v1", "--conf-file", str(conf), "-f", "logs", cwd=tmp_path)
    assert result.returncode == 2
    assert "unknown hyperparameter(s) ['temprature'] for frpo" in result.stderr
    conf.write_text("Pendulum-v1:\n  n_timesteps: 100\n  policy: MlpPolicy\n  temperature: 1e-3\n")
    result = zoo("train", "--algo", "frpo", "--env", "Pendulum-v1", "--conf-file", str(conf), "-f", "logs", cwd=tmp_path)
    assert result.returncode == 2 and "temperature is the string '1e-3'" in result.stderr


def test_two_workers_share_one_study(tmp_path):
    """Distributed tuning is the zoo's own: two processes, one journal storage, one study holding both."""
    storage = str(tmp_path / "frpo_study.log")
    args = [
        "train",
        "--algo",
        "frpo",
        "--env",
        "Pendulum-v1",
        "-optimize",
        "--n-trials",
        "1",
        "--storage",
        storage,
        "--study-name",
        "frpo-pendulum",
        "-n",
        "150",
        "--sampler",
        "random",
        "--pruner",
        "none",
        "--n-evaluations",
        "1",
        "--eval-episodes",
        "1",
        "-f",
        "logs",
        "-params",
        "learning_starts:50",
    ]
    env = dict(os.environ, PYTHONUNBUFFERED="1", OMP_NUM_THREADS="1")
    workers = [
        subprocess.Popen(
            [sys.executable, "-m", "sb3_frpo.zoo", *args, "--seed", str(seed)],
            cwd=tmp_path,
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for seed in (1, 2)
    ]
    outputs = [w.communicate(timeout=400) for w in workers]
    for w, (_out, err) in zip(workers, outputs, strict=False):
        assert w.returncode == 0, err[-3000:]
    study = optuna.load_study(
        study_name="frpo-pendulum",
        storage=optuna.storages.JournalStorage(optuna.storages.journal.JournalFileBackend(storage)),
    )
    complete = [t for t in study.trials if t.state == optuna.trial.TrialState.COMPLETE]
    assert len(complete) == 2  # one per worker, in the same study
    assert all(np.isfinite(t.value) for t in complete)
    assert all("divergence" in t.params and "temperature" in t.params for t in complete)
