"""Resume after kill -9, crash-safe checkpoints, numerical safety (property tests), bad input, and a soak test."""

import math
import os
import signal
import subprocess
import sys
import time
import zipfile

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from hypothesis import given, settings
from hypothesis import strategies as st

from sb3_frpo import FRPO
from sb3_frpo.common.checkpoints import atomic_write, latest_checkpoint
from sb3_frpo.common.objectives import lambda_update, regression_weights
from sb3_frpo.common.train_stats import NonFiniteTrainingError
from sb3_frpo.divergences import AlphaDivergence, get_divergence

NAMES = ["kl", "reverse_kl", "pearson", "neyman", "hellinger"]


def cli(*args, cwd):
    env = dict(os.environ, PYTHONUNBUFFERED="1", OMP_NUM_THREADS="1")
    return [sys.executable, "-m", "sb3_frpo", *args], dict(cwd=cwd, env=env)


def test_kill_minus_nine_then_resume(tmp_path):
    """A training process killed with SIGKILL resumes from its last checkpoint with the same λ, optimizer and steps."""
    common = [
        "train",
        "--timesteps",
        "1400",
        "--checkpoint-freq",
        "300",
        "--eval-freq",
        "0",
        "--no-progress-bar",
        "--log-dir",
        "runs",
        "--hyperparams",
        '{"learning_starts": 100, "batch_size": 32}',
    ]
    cmd, kw = cli(*common, cwd=tmp_path)
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, **kw)
    ckpt_dir = tmp_path / "runs" / "Pendulum-v1_pearson_seed0" / "checkpoint"
    deadline = time.time() + 300
    state = None
    while time.time() < deadline:
        state = latest_checkpoint(str(ckpt_dir))
        if state is not None and state["num_timesteps"] >= 600:
            break
        assert proc.poll() is None, proc.stderr.read()[-3000:]
        time.sleep(0.2)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert proc.returncode == -signal.SIGKILL
    state = latest_checkpoint(str(ckpt_dir))
    assert state is not None and state["replay_buffer"] is not None
    saved = FRPO.load(state["model"])
    assert saved.num_timesteps == state["num_timesteps"] and saved._n_updates == state["n_updates"]

    cmd, kw = cli(*common, "--resume", cwd=tmp_path)
    result = subprocess.run(cmd, capture_output=True, text=True, timeout=600, **kw)
    assert result.returncode == 0, result.stderr[-3000:]
    assert (  # the per-state step has no scalar λ to report
        f"Resuming from {os.path.join('runs', 'Pendulum-v1_pearson_seed0', 'checkpoint')} "
        f"at step {state['num_timesteps']} ({saved._n_updates} gradient steps)" in result.stdout
    )
    final = FRPO.load(tmp_path / "runs" / "Pendulum-v1_pearson_seed0" / "model.zip")
    assert final.num_timesteps == 1400
    assert final._n_updates == saved._n_updates + (1400 - saved.num_timesteps)


def test_resumed_state_is_the_saved_state(tmp_path):
    """Loading a checkpoint gives back λ, the controller, Adam's moments, the advantage scale and the counters."""
    model = FRPO("MlpPolicy", "Pendulum-v1", learning_starts=50, batch_size=32, buffer_size=2000, seed=0, policy_step="replay")
    model.learn(300)
    model.save(tmp_path / "m")
    loaded = FRPO.load(tmp_path / "m")
    assert loaded.lambda_ == model.lambda_ != 0.0 and loaded._n_updates == model._n_updates
    assert float(loaded.adv_running_var) == float(model.adv_running_var)
    for (_k1, s1), (_k2, s2) in zip(model.policy.optimizer.state.items(), loaded.policy.optimizer.state.items(), strict=False):
        assert th.equal(s1["exp_avg"], s2["exp_avg"]) and th.equal(s1["exp_avg_sq"], s2["exp_avg_sq"])


def test_crash_while_saving_keeps_the_previous_checkpoint(tmp_path):
    path = str(tmp_path / "model.zip")
    atomic_write(path, lambda f: f.write(b"first checkpoint"))

    def crash(f):
        f.write(b"half of a new checkp")
        raise KeyboardInterrupt  # the process dies mid-write

    with pytest.raises(KeyboardInterrupt):
        atomic_write(path, crash)
    assert open(path, "rb").read() == b"first checkpoint"


class NaNRewardAfter(gym.Wrapper):
    def __init__(self, env, steps):
        super().__init__(env)
        self.left = steps

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        self.left -= 1
        return obs, (float("nan") if self.left <= 0 else reward), terminated, truncated, info


def test_nan_stops_training_and_names_the_quantity():
    env = NaNRewardAfter(gym.make("Pendulum-v1"), steps=150)
    model = FRPO("MlpPolicy", env, learning_starts=50, batch_size=256, buffer_size=2000, seed=0)
    with pytest.raises(NonFiniteTrainingError, match=r"training stopped at gradient step \d+: non-finite .*train/critic_loss"):
        model.learn(1000)
    assert model.num_timesteps < 1000


@pytest.mark.parametrize("name", NAMES)
def test_extreme_advantages_give_finite_weights(name):
    div = get_divergence(name)
    adv = th.tensor([-1e6, -1e3, -1.0, 0.0, 1.0, 1e3, 1e6])
    for lam in (-1e6, 0.0, 1e6):
        w = regression_weights(adv, th.tensor(lam), 1.0, div, max_weight=100.0)
        assert th.isfinite(w.weights).all() and (w.weights >= 0).all() and (w.weights <= 100.0).all()
        assert 0.0 <= float(w.clip_ratio) <= 1.0


def test_huge_rewards_keep_parameters_finite():
    class Huge(gym.RewardWrapper):
        def reward(self, reward):
            return reward * 1e6

    for step in ("per_state", "replay"):
        env = Huge(gym.make("Pendulum-v1"))
        model = FRPO("MlpPolicy", env, learning_starts=50, batch_size=64, buffer_size=2000, seed=0, policy_step=step)
        model.learn(400)
        assert all(th.isfinite(p).all() for p in model.policy.parameters())
        state = model.policy_step.get_state(model)  # λ (the replay step's), the advantage scale, τ
        assert all(th.isfinite(value).all() for value in state.values()), step


def test_near_zero_policy_std():
    model = FRPO(
        "MlpPolicy",
        "Pendulum-v1",
        policy_actions="replay",
        learning_starts=50,
        batch_size=64,
        buffer_size=2000,
        seed=0,
        policy_kwargs=dict(log_std_init=-20.0),
    )
    model.learn(300)
    assert float(model.actor.get_std().min()) == pytest.approx(math.exp(-5.0), rel=1e-5)  # IQL's clip
    assert all(th.isfinite(p).all() for p in model.policy.parameters())


@settings(max_examples=200, deadline=None)
@given(
    name=st.sampled_from(NAMES),
    adv=st.lists(st.floats(-1e6, 1e6, allow_nan=False), min_size=1, max_size=64),
    lam=st.floats(-1e3, 1e3, allow_nan=False),
    temperature=st.floats(1e-3, 1e3),
    margin=st.floats(1e-4, 0.5),
)
def test_property_weights_are_finite_and_clip_ratio_is_a_fraction(name, adv, lam, temperature, margin):
    w = regression_weights(th.tensor(adv, dtype=th.float64), lam, temperature, get_divergence(name), margin, 100.0)
    assert th.isfinite(w.weights).all() and (w.weights >= 0).all()
    c = float(w.clip_ratio)
    assert 0.0 <= c <= 1.0
    # the weights never decrease with the advantage (the target policy prefers better actions)
    order = th.argsort(w.y)
    assert (th.diff(w.weights[order]) >= -1e-9).all()


@settings(max_examples=200, deadline=None)
@given(alpha=st.floats(-3, 3).filter(lambda a: abs(a - 1) > 1e-3), u=st.floats(0.05, 0.95))
def test_property_alpha_family_identities(alpha, u):
    div = AlphaDivergence(alpha)
    low, high = div.domain
    lo, hi = max(low, -5.0), min(high, 5.0)
    y = th.tensor(lo + u * (hi - lo), dtype=th.float64)
    x = div.conjugate_prime(y)
    assert float(x) > 0
    assert float(div.f_prime(x)) == pytest.approx(float(y), abs=1e-6)
    assert float(div.conjugate(y)) == pytest.approx(float(x * y - div.f(x)), abs=1e-6, rel=1e-6)


@settings(max_examples=300, deadline=None)
@given(
    lam=st.floats(-1e6, 1e6, allow_nan=False),
    c=st.floats(0.0, 1.0),
    target=st.floats(0.01, 0.99),
    lr=st.floats(1e-4, 1.0),
    sign=st.sampled_from([-1, 0, 1]),
)
def test_property_lambda_update(lam, c, target, lr, sign):
    new = float(lambda_update(th.tensor(lam, dtype=th.float64), th.tensor(c, dtype=th.float64), target, lr, sign))
    assert math.isfinite(new)
    step = new - lam
    # bounded: at most β(1 - Ct)/Ct up, β down (times the sign)
    assert abs(step) <= lr * max(1.0, (1 - target) / target) + 1e-6 * max(1.0, abs(lam))
    if sign != 0 and abs(c - target) > 1e-9:
        assert np.sign(step) == sign * np.sign(c - target) or abs(step) < 1e-9 * max(1.0, abs(lam))


def test_bad_files_and_calls(tmp_path):
    model = FRPO("MlpPolicy", "Pendulum-v1", learning_starts=50, buffer_size=500, seed=0)
    with pytest.raises(FileNotFoundError):
        FRPO.load(tmp_path / "missing.zip")
    model.save(tmp_path / "good.zip")
    data = (tmp_path / "good.zip").read_bytes()
    (tmp_path / "truncated.zip").write_bytes(data[: len(data) // 2])
    with pytest.raises((zipfile.BadZipFile, ValueError, EOFError, RuntimeError)):
        FRPO.load(tmp_path / "truncated.zip")
    assert (tmp_path / "truncated.zip").read_bytes() == data[: len(data) // 2]  # left untouched
    (tmp_path / "notabuffer.pkl").write_bytes(b"\x80\x04K\x01.")  # a pickled int
    with pytest.raises((AssertionError, TypeError)):
        model.load_replay_buffer(tmp_path / "notabuffer.pkl")
    with pytest.raises((TypeError, ValueError)):
        model.learn("many")
    from stable_baselines3.common.envs import IdentityEnvMultiBinary

    with pytest.raises(TypeError, match=r"supports only gymnasium\.spaces\.Box and gymnasium\.spaces\.Discrete"):
        model.set_env(IdentityEnvMultiBinary(dim=2))


@pytest.mark.slow
def test_soak_memory_is_flat_with_8_subproc_envs():
    """A few thousand steps with 8 SubprocVecEnv workers and a 1M buffer: RSS stops growing after warm-up."""
    psutil = pytest.importorskip("psutil")
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import SubprocVecEnv

    env = make_vec_env("Pendulum-v1", n_envs=8, seed=0, vec_env_cls=SubprocVecEnv)
    model = FRPO("MlpPolicy", env, buffer_size=1_000_000, learning_starts=800, batch_size=256, seed=0)
    process = psutil.Process()
    model.learn(1600)  # warm-up: buffer pages for these steps, optimizer state, allocator pools
    rss = []
    for _ in range(4):
        model.learn(800, reset_num_timesteps=False)
        rss.append(process.memory_info().rss / 2**20)
    env.close()
    growth = rss[-1] - rss[0]
    print(f"RSS after warm-up (MiB): {[round(r, 1) for r in rss]}, growth {growth:.1f} MiB")
    # the buffer itself grows by 2 obs + action + 4 scalars per transition: 2400 transitions * 8 envs ~ 0.5 MiB
    assert growth < 20.0, rss
