"""
Why a run on Humanoid-v5's default observation stops: its contact forces as AWR's state normalizer sees them, and
its next training iterations resumed from a checkpoint as they are, with the contact forces zeroed, and with the
normalized inputs clipped.

Reads a run's checkpoint (by default AWR itself on Humanoid-v5, seed 1, at 280k: the checkpoint before its critic
loss became non-finite; ``python -m benchmarks run awr-ant-humanoid --env Humanoid-v5 --seeds 1`` makes it, then stops
there) and writes ``docs/results/paper_table/contact_forces.md``:

    python -m benchmarks.contact_forces [--run RUN_ID] [--step STEP] [--iterations 4]

Each part of the observation (Gymnasium's ``observation_structure``): the floor-hitting share of its normalizer's std
(AWR's floor 0.01), and over the checkpoint's replay buffer the largest normalized magnitude ``|(s − mean) / std|``,
its 99.9th percentile and the share above 10. Then the run resumed from the checkpoint exactly as the runner resumes it
(a fresh env and generators seeded from the run's seed and the step) for ``--iterations`` data-collection iterations,
three ways: ``as is``; ``contact forces zeroed`` (in the env, the buffer and the normalizer: a constant 0 input, as the
paper's Humanoid-v2 had them on mujoco-py 2); ``inputs clipped at ±10`` (the normalized observations, AWR's
normalizer's ``clip`` argument). Each either stays finite or stops with the training's own error.
"""

from __future__ import annotations

import argparse
import functools
import glob
import os

import numpy as np

from benchmarks._common import ROOT
from benchmarks.checkpoints import default_checkpoint_root

OUT = os.path.join(ROOT, "docs", "results", "paper_table", "contact_forces.md")
#: AWR itself on Humanoid-v5's default observation, seed 1 (``awr-ant-humanoid``)
DEFAULT_RUN = "frpo-kl-awr-recipe+td-lambda-Humanoid-v5-s1-1000000-45e9a6c356"
MODES = ("as is", "contact forces zeroed", "inputs clipped at ±10")
CLIP = 10.0


def observation_groups(env_id: str, env_kwargs: dict | None = None) -> dict[str, slice]:
    """The parts of ``env_id``'s observation by name and position (Gymnasium's ``observation_structure``, the
    positions the env leaves out skipped)."""
    import gymnasium as gym

    env = gym.make(env_id, **(env_kwargs or {}))
    try:
        structure = env.unwrapped.observation_structure
    finally:
        env.close()
    groups, at = {}, 0
    for name, size in structure.items():
        if name.startswith("skipped") or not size:
            continue
        groups[name] = slice(at, at + size)
        at += size
    return groups


def normalized_extremes(
    observations: np.ndarray, mean: np.ndarray, std: np.ndarray, groups: dict[str, slice], floor: float = 0.01
) -> dict[str, dict[str, float]]:
    """
    Per part of the observation: the share of its std at ``floor`` (AWR's normalizer floors it there), and of the
    normalized observations ``|(s − mean) / std|`` the largest, the 99.9th percentile and the share above 10.
    """
    z = np.abs((observations - mean) / std)
    out = {}
    for name, part in groups.items():
        zz = z[:, part]
        out[name] = {
            "at_floor": float(np.mean(std[part] <= floor * (1 + 1e-6))),
            "max": float(zz.max()),
            "p999": float(np.quantile(zz, 0.999)),
            "over_10": float(np.mean(zz > 10.0)),
        }
    return out


def resume(run_dir: str, step: int, mode: str, iterations: int, contact: slice) -> str:
    """The run resumed from its checkpoint of ``step`` as the runner resumes it, ``mode`` one of :data:`MODES`, for
    ``iterations`` data-collection iterations: ``"finite"``, or the training's error."""
    import gymnasium as gym
    import torch as th

    from benchmarks.runner import resumed_model
    from benchmarks.specs import spec_from_json
    from sb3_frpo import NonFiniteTrainingError

    if mode not in MODES:
        raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
    with open(os.path.join(run_dir, "spec.json")) as f:
        spec = spec_from_json(f.read())

    class ZeroContact(gym.ObservationWrapper):
        def observation(self, observation: np.ndarray) -> np.ndarray:
            observation = observation.copy()
            observation[contact] = 0.0
            return observation

    zeroed = mode == "contact forces zeroed"
    zeroed_env = functools.partial(spec.resumed_env, wrapper_class=ZeroContact)  # each observation's forces set to 0
    model = resumed_model(spec, os.path.join(run_dir, f"ckpt-{step}"), step, zeroed_env if zeroed else None)
    normalizer = model.policy.obs_normalizer
    if zeroed:
        buffer = model.replay_buffer
        buffer.observations[..., contact] = 0.0
        if getattr(buffer, "next_observations", None) is not None:
            buffer.next_observations[..., contact] = 0.0
        with th.no_grad():  # a constant 0 normalizes to 0
            normalizer.mean[contact] = 0.0
            normalizer.mean_sq[contact] = 0.0
            normalizer.std[contact] = normalizer.eps
    elif mode == "inputs clipped at ±10":
        forward = normalizer.forward
        normalizer.forward = lambda observations: forward(observations).clamp(-CLIP, CLIP)
    try:
        model.learn(iterations * model.train_freq.frequency, reset_num_timesteps=False)
    except NonFiniteTrainingError as e:
        return f"{type(e).__name__}: {str(e).split(';')[0]}"
    return "finite"


def report(run_dir: str, step: int, iterations: int) -> str:
    """The Markdown of ``contact_forces.md``: the normalized observation's parts, then the three resumptions."""
    import pickle

    import torch as th

    from benchmarks._common import git_commit
    from benchmarks.specs import spec_from_json
    from sb3_frpo import FRPO

    with open(os.path.join(run_dir, "spec.json")) as f:
        spec = spec_from_json(f.read())
    checkpoint = os.path.join(run_dir, f"ckpt-{step}")
    groups = observation_groups(spec.env, spec.env_kwargs)
    model = FRPO.load(os.path.join(checkpoint, "model.zip"), device="cpu")
    normalizer = model.policy.obs_normalizer
    with open(os.path.join(checkpoint, "replay_buffer.pkl"), "rb") as f:
        buffer = pickle.load(f)
    n = buffer.buffer_size if buffer.full else buffer.pos
    observations = buffer.observations[:n].reshape(n, -1)
    with th.no_grad():
        mean, std = normalizer.mean.numpy(), normalizer.std.numpy()
    extremes = normalized_extremes(observations, mean, std, groups, normalizer.eps)
    lines = [
        f"`python -m benchmarks.contact_forces --run {spec.run_id} --step {step} --iterations {iterations}` at "
        f"{git_commit()}: {spec.env} ({observations.shape[1]} observation values), {n} transitions in the buffer of "
        f"the checkpoint at {step // 1000}k, normalized as the run normalizes them (the std floored at "
        f"{normalizer.eps:g}).",
        "",
        "| part | values | std at the floor | largest \\|z\\| | 99.9th percentile | share above 10 |",
        "|---|---|---|---|---|---|",
    ]
    for name, part in groups.items():
        e = extremes[name]
        lines.append(
            f"| {name} | {part.stop - part.start} | {e['at_floor']:.2f} | {e['max']:.1f} | {e['p999']:.1f} | "
            f"{e['over_10']:.4f} |"
        )
    lines += [
        "",
        f"Resumed from the checkpoint as the runner resumes it, {iterations} iterations of "
        f"{model.train_freq.frequency} env steps and their training:",
        "",
        "| resumed | the training |",
        "|---|---|",
    ]
    for mode in MODES:
        lines.append(f"| {mode} | {resume(run_dir, step, mode, iterations, groups['cfrc_ext'])} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--run", default=DEFAULT_RUN, help="the run's id (its folder in the checkpoint root)")
    parser.add_argument("--step", type=int, default=None, help="the checkpoint's step (default: the run's latest)")
    parser.add_argument("--iterations", type=int, default=4)
    parser.add_argument("--runs", default=None, help="the checkpoint root (default: the runner's)")
    parser.add_argument("--out", default=OUT)
    args = parser.parse_args(argv)
    run_dir = os.path.join(args.runs or default_checkpoint_root(), args.run)
    found = sorted(int(p.rsplit("-", 1)[1]) for p in glob.glob(os.path.join(run_dir, "ckpt-*")))
    if not found:
        raise SystemExit(f"{run_dir} has no checkpoint: run it first (python -m benchmarks run ...)")
    step = found[-1] if args.step is None else args.step
    if step not in found:
        raise SystemExit(f"--step {step}: {run_dir} has checkpoints at {found}")
    text = report(run_dir, step, args.iterations)
    with open(args.out, "w") as f:
        f.write(text)
    print(text)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
