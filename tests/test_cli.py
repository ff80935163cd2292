"""``sb3-frpo train``: the recommended online setting by default, the paper's Algorithm 1 one flag away."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest
import yaml

from sb3_frpo import FRPO, RECOMMENDED_ONLINE
from sb3_frpo.cli import describe_setting, setting_of, trains_the_replay_step

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def test_the_train_command_s_settings():
    assert setting_of("policy", {}) == RECOMMENDED_ONLINE and RECOMMENDED_ONLINE["policy_step"] == "per_state"
    assert setting_of("replay", {}) == {"policy_step": "replay"}  # FRPO's own defaults: Algorithm 1
    assert setting_of("policy", {"policy_step_kwargs": {"n_samples": 4}, "precision": "float32"})["precision"] == "float32"
    with pytest.raises(SystemExit, match="--policy-actions must be one of \\['policy', 'replay'\\], got 'nope'"):
        setting_of("nope", {})
    line = describe_setting("policy", setting_of("policy", {}), "cpu")
    assert line.startswith("Setting: the recommended online setting") and "precision='auto: " in line
    assert "--policy-actions replay trains the paper's Algorithm 1" in line
    assert describe_setting("replay", setting_of("replay", {}), "cpu").startswith("Setting: the paper's Algorithm 1")
    # --hyperparams may name the mode too: the line says what is trained
    for named in ({"policy_step": "replay"}, {"policy_actions": "replay"}):  # the older spelling too
        chosen = setting_of("policy", named)
        assert trains_the_replay_step(chosen) and "per_state" not in chosen.values()


@pytest.mark.parametrize("flag, mode", [([], "policy"), (["--policy-actions", "replay"], "replay")])
def test_train_says_its_setting_first_and_trains_it(tmp_path, flag, mode):
    cmd = [sys.executable, "-m", "sb3_frpo", "train", "--timesteps", "300", "--eval-freq", "0", "--eval-episodes", "1"]
    cmd += ["--no-progress-bar", "--log-dir", "runs", "--checkpoint-freq", "0"]
    cmd += ["--hyperparams", '{"learning_starts": 100, "batch_size": 32}', *flag]
    env = dict(os.environ, OMP_NUM_THREADS="1")
    result = subprocess.run(cmd, cwd=tmp_path, capture_output=True, text=True, timeout=600, env=env)
    assert result.returncode == 0, result.stderr[-3000:]
    threads, first = result.stdout.splitlines()[:2]  # the thread count, then the setting
    assert threads.startswith("torch threads: 1 ")
    assert first.startswith("Setting: " + ("the recommended online setting" if mode == "policy" else "the paper's"))
    model = FRPO.load(tmp_path / "runs" / "Pendulum-v1_pearson_seed0" / "model.zip")
    assert model.policy_actions == mode
    assert model.precision == ("auto" if mode == "policy" else "float32")
    assert ("lambda" in result.stdout.splitlines()[-1]) == (mode == "replay")  # per-state: no single λ


def test_zoo_mujoco_entries_carry_the_recommended_setting_and_the_paper_s_is_one_params_away():
    with open(os.path.join(ROOT, "hyperparams", "frpo.yml")) as f:
        entries = yaml.safe_load(f)
    for env_id in ("Hopper-v5", "Walker2d-v5", "HalfCheetah-v5", "Ant-v5", "Humanoid-v5"):
        entry = entries[env_id]
        assert entry["policy_step"] == "per_state" and entry["precision"] == RECOMMENDED_ONLINE["precision"], env_id
        paper = {**entry, "policy_step": "replay", "precision": "float32"}  # the documented -params
        arguments = {k: v for k, v in paper.items() if k not in ("policy", "n_timesteps")}
        model = FRPO(paper["policy"], env_id, _init_setup_model=False, **arguments)
        assert model.policy_actions == "replay" and model.temperature == 1.0
        assert (model.target_clip_ratio, model.lambda_lr) == (0.15, 0.1)  # the paper's, the replay step's defaults
    with open(os.path.join(ROOT, "hyperparams", "frpo.yml")) as f:
        assert "-params policy_step:\"'replay'\" precision:\"'float32'\"" in f.read()


def test_precision_auto_resolves_to_what_the_device_has():
    import torch as th

    from sb3_frpo.common.utils import native_bf16, resolve_precision

    expected = "bf16" if native_bf16(th.device("cpu")) else "float32"
    assert resolve_precision("auto", th.device("cpu"), "FRPO") == expected
    model = FRPO("MlpPolicy", "Pendulum-v1", precision="auto", policy_actions="policy", learning_starts=10)
    assert (model._autocast_dtype is th.bfloat16) == (expected == "bf16")
    with pytest.raises(ValueError, match=r"unknown precision 'fp8'.*'float32', 'bf16', 'auto'"):
        FRPO("MlpPolicy", "Pendulum-v1", precision="fp8")


def _cli(tmp_path, monkeypatch, capsys, *args: str) -> tuple[int, str, str]:
    """``sb3-frpo ARGS`` in ``tmp_path``, in this process: its exit code (``main``'s), stdout and stderr."""
    from sb3_frpo.cli import main

    monkeypatch.chdir(tmp_path)
    code = main(list(args))
    out, err = capsys.readouterr()
    return code, out, err


@pytest.mark.parametrize(
    ("args", "says"),
    [
        (["--env", "NoSuchEnv-v0"], "--env 'NoSuchEnv-v0' is not a registered gymnasium environment"),
        (["--divergence", "nonsense"], "--divergence: unknown divergence 'nonsense'; choose one of"),
        (["--hyperparams", "{bad"], "--hyperparams is not JSON (Expecting property name"),
        (["--hyperparams", '{"no_such_argument": 1}'], "unexpected keyword argument 'no_such_argument'"),
        (["--threads", "0"], "--threads must be a positive integer, got 0"),
    ],
)
def test_train_refuses_a_bad_argument_in_one_line_and_leaves_nothing(tmp_path, monkeypatch, capsys, args, says):
    code, _, err = _cli(tmp_path, monkeypatch, capsys, "train", "--timesteps", "100", *args)
    assert code == 2 and err.strip().splitlines() == [f"sb3-frpo: error: {err.split('sb3-frpo: error: ')[-1].strip()}"]
    assert says in err, err
    assert not (tmp_path / "runs").exists()


def test_evaluate_names_a_truncated_or_garbled_model_file(tmp_path, monkeypatch, capsys):
    import zipfile

    source = os.path.join(os.path.dirname(__file__), "fixtures", "models", "frpo_policy_box.zip")
    with open(source, "rb") as f:
        (tmp_path / "truncated.zip").write_bytes(f.read(2000))
    with zipfile.ZipFile(source) as src, zipfile.ZipFile(tmp_path / "garbled.zip", "w") as out:
        for name in src.namelist():
            out.writestr(name, b"{not json" if name == "data" else src.read(name))
    with zipfile.ZipFile(source) as src, zipfile.ZipFile(tmp_path / "no_data.zip", "w") as out:
        for name in src.namelist():
            if name != "data":
                out.writestr(name, src.read(name))
    for name in ("truncated.zip", "garbled.zip", "no_data.zip", "missing.zip"):
        code, _, err = _cli(tmp_path, monkeypatch, capsys, "evaluate", name, "--eval-episodes", "1")
        assert code == 2 and err.startswith("sb3-frpo: error: ") and name in err and err.count("\n") == 1, err


def test_train_runs_on_one_torch_thread_unless_told(tmp_path, capsys):
    import torch as th

    from sb3_frpo.cli import set_threads

    flags = ["--timesteps", "150", "--eval-freq", "0", "--eval-episodes", "1", "--no-progress-bar", "--checkpoint-freq", "0"]
    done = subprocess.run(
        [sys.executable, "-m", "sb3_frpo", "train", *flags],
        cwd=tmp_path,
        env={**os.environ, "OMP_NUM_THREADS": "2"},  # torch's default here would be 2
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    assert done.returncode == 0, done.stderr
    assert "torch threads: 1 (--threads N to change)" in done.stdout
    threads = th.get_num_threads()
    try:
        assert set_threads(2) == 2 and "torch threads: 2" in capsys.readouterr().out
    finally:
        th.set_num_threads(threads)


def test_train_algo_awr_trains_awr_with_its_settings_for_the_env(tmp_path):
    from sb3_frpo import AWR
    from sb3_frpo.cli import awr_setting_of

    assert awr_setting_of("Walker2d-v5", {}) == {"learning_rate": 2.5e-5}  # awr_configs.py's Walker2d
    assert awr_setting_of("Ant-v5", {"policy_kwargs": {"net_arch": [64]}})["policy_kwargs"] == {
        "fixed_std": 0.2,
        "net_arch": [64],
    }
    cmd = [sys.executable, "-m", "sb3_frpo", "train", "--algo", "awr", "--timesteps", "256", "--eval-freq", "0"]
    cmd += ["--eval-episodes", "1", "--no-progress-bar", "--log-dir", "runs", "--checkpoint-freq", "0"]
    cmd += ["--hyperparams", '{"train_freq": 128, "critic_gradient_steps": 2, "actor_gradient_steps": 2}']
    env = dict(os.environ, OMP_NUM_THREADS="1")
    result = subprocess.run(cmd, cwd=tmp_path, capture_output=True, text=True, timeout=600, env=env)
    assert result.returncode == 0, result.stderr[-3000:]
    assert result.stdout.splitlines()[1].startswith("Setting: AWR")
    model = AWR.load(tmp_path / "runs" / "Pendulum-v1_awr_seed0" / "model.zip")
    assert model.num_timesteps == 256 and model.divergence.name == "kl" and tuple(model.gradient_phases) == (2, 2)
    bad = subprocess.run([*cmd, "--divergence", "pearson"], cwd=tmp_path, capture_output=True, text=True, env=env)
    assert bad.returncode == 2 and "--divergence 'pearson': AWR is KL" in bad.stderr
