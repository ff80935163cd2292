"""
Learning curves: FRPO with each divergence against SB3's SAC and TD3 at equal env-step budgets and seeds.

Every ``--eval-freq`` steps each run is evaluated (deterministic, ``--eval-episodes`` episodes) and a row
``(commit, algo, divergence, env, seed, step, mean_return, std_return)`` is appended to ``--csv``, so results
accumulate over several runs. For FRPO the same evaluations also record the controller's state (``--sanity-csv``):
λ, the clipping ratio C, the mean weight on a replay batch, the f-divergence between the policy now and at the
previous evaluation (a Monte-Carlo estimate on replay states) and the policy's standard deviation. ``--plot`` draws
the curves (mean and spread over seeds) to PNG files next to the CSV; ``--save-dir`` keeps the final models (the
offline benchmark takes one as its expert).

On this 2-core machine (one process per core at most, one torch thread each; a Hopper-v5 run of 100k steps took
35-51 min for FRPO and 53 min for SAC with two runs side by side, see ``wall_s`` in docs/results/learning.csv):

    python -m benchmarks.learning --envs Pendulum-v1 --steps 10000 --eval-freq 2000 --seeds 0 1 --plot
    python -m benchmarks.learning --envs InvertedDoublePendulum-v5 --steps 10000 --eval-freq 2000 --seeds 0 \
        --divergences pearson --learning-starts 1000 --plot
    python -m benchmarks.learning --envs Hopper-v5 --steps 100000 --eval-freq 10000 --seeds 0 --algos frpo sac \
        --divergences pearson --learning-starts 10000 --save-dir benchmarks/models --plot
    python -m benchmarks.learning --envs CartPole-v1 Acrobot-v1 --steps 50000 --eval-freq 5000 --seeds 0 1 \
        --algos frpo dqn qrdqn --divergences pearson --variant policy --frpo-kwargs '{"policy_actions": "policy"}'

DQN and QR-DQN take the RL Zoo's tuned hyperparameters for the env (``--learning-starts`` is not passed to them).

The paper's full scale (a bigger machine; 1M steps, seeds 1-3, five MuJoCo tasks, all five divergences):

    python -m benchmarks.learning --envs Hopper-v5 HalfCheetah-v5 Walker2d-v5 Ant-v5 Humanoid-v5 \\
        --steps 1000000 --eval-freq 10000 --seeds 1 2 3 --learning-starts 10000 --plot
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import time

import gymnasium as gym
import numpy as np
import torch as th
from stable_baselines3 import SAC, TD3
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.monitor import Monitor

from benchmarks._common import ZOO_ONLY_KEYS, append_csv, git_commit, plot_bands
from sb3_frpo import FRPO

FIELDS = ["commit", "algo", "divergence", "variant", "env", "seed", "step", "mean_return", "std_return", "wall_s"]
SANITY_FIELDS = [
    "commit",
    "divergence",
    "variant",
    "env",
    "seed",
    "step",
    "lambda",
    "clip_ratio",
    "weight_capped_ratio",
    "weight_mean",
    "policy_divergence",
    "policy_std",
    "weight_ess",
    "temperature",
]


def policy_f_divergence(model: FRPO, old_actor: th.nn.Module, obs: th.Tensor, n_samples: int = 16) -> float:
    """``E_s E_{a~π_old}[f(π_new(a|s)/π_old(a|s))]``, the paper's D_f(π_new || π_old) (Eq. 9), by sampling."""
    with th.no_grad():
        if not hasattr(old_actor, "mean_log_std"):  # categorical: the exact sum over actions
            p_old = th.softmax(old_actor.logits(obs), dim=-1)
            ratio = th.softmax(model.actor.logits(obs), dim=-1) / p_old.clamp(min=1e-12)
            return float((p_old * model.divergence.f(ratio.clamp(1e-6, 1e6))).sum(-1).mean())
        mean_old, log_std_old = old_actor.mean_log_std(obs)
        actions = mean_old.unsqueeze(0) + th.exp(log_std_old) * th.randn((n_samples, *mean_old.shape))
        flat_obs = obs.repeat(n_samples, 1)
        flat_actions = actions.reshape(-1, actions.shape[-1])
        ratio = th.exp(model.actor.log_prob(flat_obs, flat_actions) - old_actor.log_prob(flat_obs, flat_actions))
        return float(model.divergence.f(ratio.clamp(1e-6, 1e6)).mean())


class EvalRecorder(BaseCallback):
    def __init__(self, args, algo: str, divergence: str, env_id: str, seed: int, commit: str):
        super().__init__()
        self.a, self.algo, self.divergence, self.env_id, self.seed, self.commit = args, algo, divergence, env_id, seed, commit
        self.eval_env = make_env(env_id, seed=10_000 + seed, training=False)
        if not is_atari(env_id):
            self.eval_env.reset(seed=10_000 + seed)
        self.start = time.perf_counter()
        self.old_actor = None

    def _on_step(self) -> bool:
        if self.num_timesteps % self.a.eval_freq != 0:
            return True
        mean, std = evaluate_policy(self.model, self.eval_env, n_eval_episodes=self.a.eval_episodes, deterministic=True)
        variant = self.a.variant if self.algo == "frpo" else ""
        row = dict(
            commit=self.commit,
            algo=self.algo,
            divergence=self.divergence,
            variant=variant,
            env=self.env_id,
            seed=self.seed,
            step=self.num_timesteps,
            mean_return=round(float(mean), 2),
            std_return=round(float(std), 2),
            wall_s=round(time.perf_counter() - self.start, 1),
        )
        append_csv(self.a.csv, FIELDS, row, echo=True)
        if isinstance(self.model, FRPO) and self.model.replay_buffer.size() > self.model.batch_size:
            self._sanity()
        return True

    def _sanity(self) -> None:
        import copy

        model: FRPO = self.model
        data = model.replay_buffer.sample(min(1024, model.replay_buffer.size()))
        # the weights FRPO's state gives on a fresh batch; neither λ, τ nor the advantage scale moves
        read = model.policy_step.diagnostics(model, data.observations, data.actions)
        per_state = "weight_ess" in read  # the per-state step's effective sample size and τ (its dual variable)
        extra = {k: round(read[k], 4) if per_state else "" for k in ("weight_ess", "temperature")}
        div = policy_f_divergence(model, self.old_actor, data.observations) if self.old_actor is not None else float("nan")
        self.old_actor = copy.deepcopy(model.actor)
        append_csv(
            self.a.sanity_csv,
            SANITY_FIELDS,
            dict(
                commit=self.commit,
                divergence=self.divergence,
                variant=self.a.variant,
                env=self.env_id,
                seed=self.seed,
                step=self.num_timesteps,
                **{"lambda": round(read["lambda"], 4)},
                clip_ratio=round(read["clip_ratio"], 4),
                weight_capped_ratio=round(read["weight_capped_ratio"], 4),
                weight_mean=round(read["weight_mean"], 4),
                policy_divergence=round(div, 6),
                policy_std=round(float(model.actor.get_std().detach().mean()), 4) if hasattr(model.actor, "get_std") else "",
                **extra,
            ),
        )


#: Baselines that take the RL Zoo's tuned hyperparameters for the env (rl_zoo3/hyperparams/<algo>.yml).
ZOO_BASELINES = ("dqn", "qrdqn")


def zoo_hyperparameters(algo: str, env_id: str) -> dict:
    """The RL Zoo's hyperparameters of ``algo`` for ``env_id`` (its ``atari`` entry for ALE games), as constructor
    arguments (``policy_kwargs`` evaluated, ``lin_`` schedules made linear as the zoo does)."""
    import rl_zoo3
    import yaml

    with open(os.path.join(os.path.dirname(rl_zoo3.__file__), "hyperparams", f"{algo}.yml")) as f:
        entries = yaml.safe_load(f)
    entry = entries.get(env_id) or (entries["atari"] if "NoFrameskip" in env_id or env_id.startswith("ALE/") else None)
    if entry is None:
        raise SystemExit(f"the RL Zoo has no {algo} hyperparameters for {env_id}")
    kwargs = {k: v for k, v in entry.items() if k not in ZOO_ONLY_KEYS}
    if isinstance(kwargs.get("policy_kwargs"), str):
        kwargs["policy_kwargs"] = eval(kwargs["policy_kwargs"])
    return zoo_schedules(kwargs)


def zoo_schedules(kwargs: dict) -> dict:
    """``"lin_<x>"`` values made linear schedules from x to 0, as the RL Zoo reads them (also in ``--frpo-kwargs``)."""
    from benchmarks.runner import zoo_schedule

    return {k: zoo_schedule(v) for k, v in kwargs.items()}


def is_atari(env_id: str) -> bool:
    return "NoFrameskip" in env_id or env_id.startswith("ALE/")


def make_env(env_id: str, seed: int, training: bool = True):
    """The env as its id names it; an ALE game as the RL Zoo makes one (AtariWrapper, 4 stacked frames; the
    evaluation env keeps the unclipped rewards, which Monitor reports)."""
    if not is_atari(env_id):
        return env_id if training else Monitor(gym.make(env_id))
    import ale_py
    from stable_baselines3.common.env_util import make_atari_env
    from stable_baselines3.common.vec_env import VecFrameStack

    gym.register_envs(ale_py)
    return VecFrameStack(make_atari_env(env_id, n_envs=1, seed=seed), n_stack=4)


def run(args, algo: str, divergence: str, env_id: str, seed: int, commit: str) -> None:
    common = dict(seed=seed, learning_starts=args.learning_starts, verbose=0)
    policy = "CnnPolicy" if is_atari(env_id) else "MlpPolicy"
    env = make_env(env_id, seed)
    if algo == "frpo":
        model = FRPO(policy, env, divergence=divergence, **common, **frpo_arguments(args.frpo_kwargs, args.variant))
    elif algo in ZOO_BASELINES:
        from sb3_contrib import QRDQN
        from stable_baselines3 import DQN

        kwargs = {**zoo_hyperparameters(algo, env_id), **json.loads(args.baseline_kwargs)}
        model = {"dqn": DQN, "qrdqn": QRDQN}[algo](policy, env, seed=seed, verbose=0, **kwargs)
    else:
        model = {"sac": SAC, "td3": TD3}[algo](policy, env, **common)
    model.learn(args.steps, callback=EvalRecorder(args, algo, divergence, env_id, seed, commit))
    if args.save_dir:
        # the trained agents double as behaviour/expert policies for the offline datasets (benchmarks/offline.py)
        os.makedirs(args.save_dir, exist_ok=True)
        model.save(os.path.join(args.save_dir, f"{algo}-{divergence}-{env_id}-seed{seed}-{args.steps}"))


def frpo_arguments(frpo_kwargs: str, variant: str) -> dict:
    """
    FRPO's arguments of ``--frpo-kwargs``, with the step its rows' label names: the rows' convention (older than the
    per-state step) is that a variant starting with ``policy`` is the per-state step and any other (``""`` included)
    Algorithm 1, the replay step, so ``policy_actions`` is ``"replay"`` unless given, and a label that names the other
    step is an error (FRPO's default is the per-state step since issue #46: the commands of the committed rows keep
    training the step their rows name).
    """
    kwargs = zoo_schedules(json.loads(frpo_kwargs))
    kwargs.setdefault("policy_actions", "replay")
    if (kwargs["policy_actions"] == "policy") != variant.startswith("policy"):
        raise SystemExit(
            f"--variant {variant!r} with policy_actions={kwargs['policy_actions']!r}: the rows name the per-state step "
            "by a variant starting with 'policy' and the replay step by any other; label the rows by the step they train"
        )
    return kwargs


def learner(row: dict) -> tuple[str, str, str]:
    """(algo, divergence, variant) of a CSV row (rows written before the variant column are the replay mode)."""
    return row["algo"], row["divergence"], row.get("variant") or ""


def learner_name(key: tuple[str, str, str]) -> str:
    algo, divergence, variant = key
    if algo != "frpo":
        return algo.upper()
    return f"FRPO {divergence}" + (f" [{variant}]" if variant else "")


def write_summary(rows: list[dict], path: str) -> None:
    """A Markdown table: for each env and learner, the mean return at each evaluated step (mean over seeds)."""
    lines = []
    for env_id in sorted({r["env"] for r in rows}):
        learners = sorted({learner(r) for r in rows if r["env"] == env_id})
        steps = sorted({int(r["step"]) for r in rows if r["env"] == env_id})
        names = [learner_name(key) for key in learners]
        lines += [
            f"**{env_id}** (mean evaluation return; commits {sorted({r['commit'] for r in rows if r['env'] == env_id})})",
            "",
        ]
        lines += ["| steps | " + " | ".join(names) + " |", "|---|" + "---|" * len(names)]
        for step in steps:
            cells = []
            for key in learners:
                vals = [
                    float(r["mean_return"])
                    for r in rows
                    if r["env"] == env_id and learner(r) == key and int(r["step"]) == step
                ]
                cells.append(f"{np.mean(vals):.0f} (n={len(vals)})" if vals else "")
            lines.append(f"| {step} | " + " | ".join(cells) + " |")
        lines.append("")
    with open(path, "w") as f:
        f.write("\n".join(lines) + "\n")


def plot(csv_path: str, sanity_path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    with open(csv_path) as f:
        rows = list(csv.DictReader(f))
    write_summary(rows, os.path.join(os.path.dirname(csv_path) or ".", "learning_summary.md"))
    for env_id in sorted({r["env"] for r in rows}):
        curves: dict[str, list[tuple[int, float]]] = {}
        for r in rows:
            if r["env"] == env_id:
                curves.setdefault(learner_name(learner(r)), []).append((int(r["step"]), float(r["mean_return"])))
        path = os.path.join(os.path.dirname(csv_path) or ".", f"learning_{env_id}.png")
        plot_bands(path, curves, "env steps", "mean evaluation return", f"{env_id}: mean over seeds, band = min..max")
    if not os.path.exists(sanity_path):
        return
    with open(sanity_path) as f:
        rows = list(csv.DictReader(f))
    for env_id in sorted({r["env"] for r in rows}):
        # 2 rows of 3: a strip of 6 in the page's column was ~120 px high, unreadable (#47)
        fig, grid = plt.subplots(2, 3, figsize=(14, 7.4))
        axes = grid.flatten()
        for key, ax in zip(
            ["lambda", "clip_ratio", "weight_capped_ratio", "weight_mean", "policy_divergence", "policy_std"],
            axes,
            strict=False,
        ):
            for div, variant in sorted({(r["divergence"], r.get("variant") or "") for r in rows if r["env"] == env_id}):
                sel = [
                    r for r in rows if r["env"] == env_id and r["divergence"] == div and (r.get("variant") or "") == variant
                ]
                for seed in sorted({r["seed"] for r in sel}):
                    pts = [(int(r["step"]), float(r[key])) for r in sel if r["seed"] == seed and r.get(key)]
                    xs, ys = zip(*pts, strict=False) if pts else ((), ())  # plot even when empty, to keep one colour per run
                    ax.plot(xs, ys, label=f"{div}{' [' + variant + ']' if variant else ''} s{seed}", alpha=0.8)
            ax.set_title(key)
            ax.set_xlabel("env steps")
        axes[1].axhline(0.15, color="k", ls="--", lw=0.8)
        axes[0].legend(fontsize=6)
        fig.tight_layout()
        fig.savefig(os.path.join(os.path.dirname(sanity_path) or ".", f"sanity_{env_id}.png"), dpi=110)
        plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--envs", nargs="+", default=["Pendulum-v1"])
    parser.add_argument("--algos", nargs="+", default=["frpo", "sac", "td3"])
    parser.add_argument("--divergences", nargs="+", default=["pearson", "kl", "neyman", "reverse_kl", "hellinger"])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0])
    parser.add_argument("--steps", type=int, default=20_000)
    parser.add_argument("--eval-freq", type=int, default=2_000)
    parser.add_argument("--eval-episodes", type=int, default=5)
    parser.add_argument("--learning-starts", type=int, default=100)
    parser.add_argument("--csv", default=os.path.join("docs", "results", "learning.csv"))
    parser.add_argument("--sanity-csv", default=os.path.join("docs", "results", "sanity.csv"))
    parser.add_argument("--plot", action="store_true", help="draw the PNGs after the runs")
    parser.add_argument("--plot-only", action="store_true")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--save-dir", default=None, help="save each final model here (zip)")
    parser.add_argument(
        "--baseline-kwargs",
        default="{}",
        help="JSON dict of arguments that replace the zoo's for DQN/QR-DQN (say why on the results page)",
    )
    parser.add_argument("--variant", default="", help="label of the FRPO variant in the CSVs (e.g. 'policy')")
    parser.add_argument(
        "--frpo-kwargs",
        default="{}",
        help="JSON dict of extra FRPO arguments, for ablations (write those to their own --csv), "
        "e.g. '{\"buffer_size\": 2000}'",
    )
    args = parser.parse_args()
    if "frpo" in args.algos:
        frpo_arguments(args.frpo_kwargs, args.variant)  # a label that names the other step fails before any run
    th.set_num_threads(args.threads)
    os.makedirs(os.path.dirname(args.csv) or ".", exist_ok=True)
    if not args.plot_only:
        commit = git_commit()
        for env_id in args.envs:
            for seed in args.seeds:
                for algo in args.algos:
                    for div in args.divergences if algo == "frpo" else ["-"]:
                        run(args, algo, div, env_id, seed, commit)
    if args.plot or args.plot_only:
        plot(args.csv, args.sanity_csv)


if __name__ == "__main__":
    main()
