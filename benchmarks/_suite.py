"""
The online suite: its protocol, its runs and its aggregates, shared by the studies that use them
(benchmarks/stability.py, the per-state step's study; benchmarks/offline_protocol.py, which reads its aggregates):
the suites (:data:`SUITES`) and their runs (:func:`suite_specs`), a random policy's return (:func:`measure_random`),
a run's score (the mean of its last 5 evaluations, :func:`run_scores`), the normalized scores
(:func:`score_matrices`), rliable's IQM, mean and P(X > Y) (:func:`aggregates`), and ``summary.md`` with its plots
(:func:`write_summary`).

Suite ``mujoco-100k``: Hopper-v5, Walker2d-v5, HalfCheetah-v5 (``--env Ant-v5`` adds Ant-v5), 100k env steps,
learning starts 10k for every learner (the RL Zoo's SAC MuJoCo setting), evaluation every 5k steps with 10
deterministic episodes on a separate env, seeds 0-4 (TD3, as context, seeds 0-1). Learners, each an experiment:

- ``suite-frpo``: FRPO in the setting the docs recommend online, the variant the stability study's rule made the
  default, in float32 (:data:`PER_STATE_BASE`; the study's runs were bf16, so none of them is a suite run);
- ``suite-sac``: SB3's SAC with the zoo's MuJoCo hyperparameters (SB3's defaults, learning starts 10k);
- ``suite-td3``: SB3's TD3 with the zoo's MuJoCo hyperparameters (learning rate 1e-3, net [400, 300], Gaussian action
  noise 0.1, learning starts 10k).

Scores: a run's score is the mean of its last 5 evaluations (the paper's protocol); per env it is normalized as
(score - random) / (reference - random), the reference being the RL Zoo's SAC at 1M steps (REFERENCES.md: Hopper
2326, Walker2d 3863, HalfCheetah 9536, Ant 4616). ``summary.md`` gives the IQM and the mean over the suite with
stratified-bootstrap 95% intervals, P(FRPO > SAC) with its interval, per-env scores, a performance profile and
per-env curves (mean and min..max band over seeds).

    python -m benchmarks run suite-frpo suite-sac suite-td3 --jobs 2   # runs what is missing, then the summary
    python -m benchmarks summarize suite-frpo                          # the summary from the CSVs
"""

from __future__ import annotations

import os
from collections import defaultdict

import numpy as np

from benchmarks._common import append_csv, git_commit, mean_sd, plot_bands
from benchmarks._metrics import iqm, probability_of_improvement
from benchmarks.runner import RunSpec, locked, read_rows

#: The RL Zoo's SAC at 1M steps (v3 envs, one agent each; REFERENCES.md): the normalization's 1.0.
ZOO_SAC_1M = {"Hopper-v5": 2326.0, "Walker2d-v5": 3863.0, "HalfCheetah-v5": 9536.0, "Ant-v5": 4616.0}
SUITES = {
    "mujoco-100k": dict(
        envs=["Hopper-v5", "Walker2d-v5", "HalfCheetah-v5"],
        steps=100_000,
        eval_freq=5_000,
        learning_starts=10_000,
        seeds=[0, 1, 2, 3, 4],
        context_seeds=[0, 1],
    ),
}
#: The zoo's TD3 MuJoCo entry (rl_zoo3/hyperparams/td3.yml, Hopper-v4 and the others): beside learning starts.
ZOO_TD3 = {"learning_rate": 1e-3, "batch_size": 256, "policy_kwargs": {"net_arch": [400, 300]}, "action_noise_std": 0.1}
#: The stability study's base (benchmarks/stability.py): the per-state step with the defaults it had before the study,
#: bf16 (native on the first machine, where Q and V were rounded to bfloat16; on the AVX2 one it falls back
#: to float32 with a warning). Pinned: the study's run ids hash it.
STUDY_BASE = {"policy_actions": "policy", "precision": "bf16"}
#: The suite's per-state setting since the float32-output fix: the same step in float32 (its rows with bf16 before
#: the fix are in ``docs/results/suite/learning_bf16_before_fix.csv``). The setting the docs recommend online is
#: sb3_frpo.RECOMMENDED_ONLINE, decided by the study's rows; ``suite-frpo`` runs it.
PER_STATE_BASE = {"policy_actions": "policy", "precision": "float32"}
RANDOM_FIELDS = ["commit", "env", "episodes", "mean_return", "std_return"]
LAST_N = 5
#: the suite's rows and summary
OUT = os.path.join("docs", "results", "suite")


def suite_specs(
    suite: str,
    learners: list[str],
    envs: list[str] | None,
    seeds: list[int] | None,
    frpo_kwargs: dict,
    variant: str,
    divergence: str = "pearson",
) -> list[RunSpec]:
    """
    The runs of ``suite``: each env, learner and seed (TD3 on the suite's context seeds), in the order they run: seed
    by seed, every env and learner of a seed before the next seed, the context learner (TD3) last — a suite cut short
    has whole seeds to aggregate.
    """
    if suite not in SUITES:
        raise SystemExit(f"unknown suite {suite!r}; choose one of {sorted(SUITES)}")
    cfg = SUITES[suite]
    specs = []
    for env_id in envs or cfg["envs"]:
        for algo in learners:
            run_seeds = seeds if seeds is not None else (cfg["context_seeds"] if algo == "td3" else cfg["seeds"])
            # checkpoints every 10k steps (a killed run loses at most 10k steps)
            base = dict(
                algo=algo, env=env_id, steps=cfg["steps"], eval_freq=cfg["eval_freq"], eval_episodes=10, checkpoint_freq=10_000
            )
            kwargs: dict = {"learning_starts": cfg["learning_starts"]}
            if algo == "frpo":
                kwargs.update(frpo_kwargs)
                base.update(divergence=divergence, variant=variant)
            elif algo == "td3":
                kwargs.update(ZOO_TD3)
            elif algo != "sac":
                raise SystemExit(f"unknown learner {algo!r}; choose among frpo, sac, td3")
            specs += [RunSpec(seed=seed, kwargs=kwargs, **base) for seed in run_seeds]
    env_order, learner_order = {e: i for i, e in enumerate(envs or cfg["envs"])}, {a: i for i, a in enumerate(learners)}
    return sorted(specs, key=lambda s: (s.algo == "td3", s.seed, env_order[s.env], learner_order[s.algo]))


def measure_random(envs: list[str], path: str, episodes: int = 10) -> None:
    """A uniformly random policy's return per env (``episodes`` episodes, seeded), unless ``path`` has the env."""
    for env_id in envs:
        with locked(path + ".measure"):  # two commands at once: one measures, the other finds its row
            if env_id not in {r["env"] for r in read_rows(path)}:
                measure_one_random(env_id, path, episodes)


def measure_one_random(env_id: str, path: str, episodes: int) -> None:
    """:func:`measure_random` of one env: its row appended to ``path``."""
    import gymnasium as gym

    env = gym.make(env_id)
    env.action_space.seed(0)
    returns = []
    for episode in range(episodes):
        env.reset(seed=episode)
        total, finished = 0.0, False
        while not finished:
            _, reward, terminated, truncated, _ = env.step(env.action_space.sample())
            total += float(reward)
            finished = terminated or truncated
        returns.append(total)
    append_csv(
        path,
        RANDOM_FIELDS,
        dict(
            commit=git_commit(),
            env=env_id,
            episodes=episodes,
            mean_return=round(float(np.mean(returns)), 2),
            std_return=round(float(np.std(returns)), 2),
        ),
        echo=True,
    )


# --- the aggregates ------------------------------------------------------------------------------------------------


def learner_label(algo: str, divergence: str, variant: str) -> str:
    return f"FRPO [{variant}]" if algo == "frpo" else algo.upper()


def finished_runs(rows: list[dict], budget: int) -> dict[str, dict[str, dict[int, list[float]]]]:
    """``learner -> env -> seed -> evaluation returns in step order`` of the runs whose final evaluation is in."""
    curves: dict = defaultdict(lambda: defaultdict(lambda: defaultdict(list)))
    for r in rows:
        curves[learner_label(r["algo"], r["divergence"], r.get("variant") or "")][r["env"]][int(r["seed"])].append(
            (int(r["step"]), float(r["mean_return"]))
        )
    out: dict = defaultdict(lambda: defaultdict(dict))
    for learner, envs in curves.items():
        for env_id, seeds in envs.items():
            for seed, points in seeds.items():
                points.sort()
                if points[-1][0] >= budget:
                    out[learner][env_id][seed] = [v for _, v in points]
    return out


def run_scores(rows: list[dict], budget: int, last_n: int = LAST_N) -> dict[str, dict[str, dict[int, float]]]:
    """``learner -> env -> seed -> score`` (the mean of the last ``last_n`` evaluations) of the runs that finished."""
    runs = finished_runs(rows, budget)
    return {
        learner: {env_id: {seed: float(np.mean(v[-last_n:])) for seed, v in seeds.items()} for env_id, seeds in envs.items()}
        for learner, envs in runs.items()
    }


def run_swings(rows: list[dict], budget: int, last_n: int = LAST_N) -> dict[str, dict[str, dict[int, tuple[float, float]]]]:
    """
    Whether a finished run kept its gains: ``learner -> env -> seed -> (best evaluation - mean of the last
    ``last_n``, std of the last ``last_n``)``.
    """
    runs = finished_runs(rows, budget)
    return {
        learner: {
            env_id: {seed: (max(v) - float(np.mean(v[-last_n:])), float(np.std(v[-last_n:]))) for seed, v in seeds.items()}
            for env_id, seeds in envs.items()
        }
        for learner, envs in runs.items()
    }


def normalized(score: float, env_id: str, random_returns: dict[str, float]) -> float:
    """(score - random) / (the zoo's SAC at 1M - random)."""
    return (score - random_returns[env_id]) / (ZOO_SAC_1M[env_id] - random_returns[env_id])


def score_matrices(scores: dict, random_returns: dict[str, float], envs: list[str]) -> dict[str, np.ndarray]:
    """``learner -> (seeds, envs)`` normalized scores (rliable's layout), for each learner the seeds it has finished
    on every env (a suite still running is aggregated over its whole seeds; ``suite_specs`` runs seed by seed)."""
    out = {}
    for learner, per_env in scores.items():
        seeds = sorted(set.intersection(*(set(per_env.get(env_id, {})) for env_id in envs))) if envs else []
        if seeds:
            out[learner] = np.array(
                [[normalized(per_env[env_id][seed], env_id, random_returns) for env_id in envs] for seed in seeds]
            )
    return out


def aggregates(
    matrices: dict[str, np.ndarray], reps: int = 2000, seed: int = 0, baseline: str = "SAC"
) -> tuple[dict, dict, dict]:
    """
    IQM and mean over runs × envs with stratified-bootstrap 95% intervals (rliable), and P(X > baseline) for every
    other learner X with its interval (rliable's bootstrap; its IQM and P(X > Y) from :mod:`benchmarks._metrics`, the
    same numbers without SciPy's per-call checks).

    :return: ``(points, intervals, improvement)``: ``learner -> (iqm, mean)``, ``learner -> ((lo, hi), (lo, hi))``,
        ``"X > baseline" -> (p, (lo, hi))``
    """
    from rliable import library as rly
    from rliable import metrics

    np.random.seed(seed)  # rliable's bootstrap draws from numpy's global generator

    def iqm_and_mean(x: np.ndarray) -> np.ndarray:
        return np.array([iqm(x), metrics.aggregate_mean(x)])

    points, intervals = rly.get_interval_estimates(matrices, iqm_and_mean, reps=reps)
    improvement = {}
    if baseline in matrices:
        pairs = {f"{name} > {baseline}": (m, matrices[baseline]) for name, m in matrices.items() if name != baseline}
        pairs = {k: v for k, v in pairs.items() if v[0].shape == v[1].shape}  # the same seeds per env
        if pairs:
            p_points, p_intervals = rly.get_interval_estimates(pairs, probability_of_improvement, reps=reps)
            improvement = {k: (float(p_points[k]), tuple(float(x) for x in p_intervals[k][:, 0])) for k in pairs}
    return (
        {k: tuple(float(x) for x in v) for k, v in points.items()},
        {k: (tuple(float(x) for x in v[:, 0]), tuple(float(x) for x in v[:, 1])) for k, v in intervals.items()},
        improvement,
    )


def aggregate_lines(
    matrices: dict[str, np.ndarray], reps: int, baseline: str, runs_label: str, results: tuple | None = None
) -> list[str]:
    """Markdown: each learner's IQM and mean with their intervals (a table), then each P(X > baseline); ``results``:
    what :func:`aggregates` returned for these matrices, if already computed."""
    points, intervals, improvement = results or aggregates(matrices, reps=reps, baseline=baseline)
    lines = [f"| learner | {runs_label} | IQM (95% CI) | mean (95% CI) |", "|---|---|---|---|"]
    for learner in sorted(matrices):
        (iqm, mean), (iqm_ci, mean_ci) = points[learner], intervals[learner]
        lines.append(
            f"| {learner} | {matrices[learner].shape[0]} | **{iqm:.3f}** ({iqm_ci[0]:.3f}, {iqm_ci[1]:.3f}) | "
            f"{mean:.3f} ({mean_ci[0]:.3f}, {mean_ci[1]:.3f}) |"
        )
    for pair, (p, (lo, hi)) in sorted(improvement.items()):
        lines += ["", f"P({pair}) = **{p:.3f}** (95% CI {lo:.3f}, {hi:.3f})"]
    return lines


def protocol_line(random_returns: dict[str, float], envs: list[str], reps: int) -> str:
    """The summary's first paragraph: how a run is scored and normalized, and the intervals."""
    return (
        f"Each run's score is the mean of its last {LAST_N} evaluations; per env it is normalized as (score − random) "
        "/ (the RL Zoo's SAC at 1M steps − random), with the zoo's SAC at 1M (Hopper 2326, Walker2d 3863, "
        "HalfCheetah 9536, Ant 4616; rl-baselines3-zoo's benchmark, REFERENCES.md) and a random policy's return "
        f"measured here ({', '.join(f'{e} {random_returns[e]:.0f}' for e in envs)}). Intervals: rliable's "
        f"stratified bootstrap, 95%, {reps} resamples. Envs: {', '.join(envs)}."
    )


def swing_lines(rows: list[dict], scores: dict, envs: list[str], random_returns: dict[str, float], budget: int) -> list[str]:
    """Markdown: per env and learner, each finished seed's score, their mean ± sample std, and whether the runs kept their
    gains (the drop from the best evaluation to the last-5 mean, the std of the last 5; means over seeds)."""
    swings = run_swings(rows, budget)
    lines = [
        "",
        f"Whether a run keeps its gains: the drop from its best evaluation to its last-{LAST_N} mean, and the std of its "
        f"last {LAST_N} evaluations (means over seeds).",
        "",
        "| env | learner | finished seeds | score per seed | mean ± sample std | normalized mean | drop from best | "
        f"std of last {LAST_N} |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for env_id in envs:
        for learner in sorted(scores):
            per_seed = scores[learner].get(env_id, {})
            if not per_seed:
                continue
            values = np.array(list(per_seed.values()))
            each = ", ".join(f"{s}: {v:.0f}" for s, v in sorted(per_seed.items()))
            drop, spread = np.mean([list(v) for v in swings[learner][env_id].values()], axis=0)
            lines.append(
                f"| {env_id} | {learner} | {len(per_seed)} | {each} | "
                f"{mean_sd(values)} | {normalized(values.mean(), env_id, random_returns):.3f} | "
                f"{drop:.0f} | {spread:.0f} |"
            )
    return lines


def write_summary(csv_path: str, random_path: str, out: str, budget: int, reps: int = 2000, baseline: str = "SAC") -> str:
    """``summary.md`` and the plots in ``out``, from the CSVs alone; returns the Markdown."""
    rows, random_returns, envs, scores = summary_inputs(csv_path, random_path, budget)
    matrices = score_matrices(scores, random_returns, envs)
    lines = [protocol_line(random_returns, envs, reps), ""]
    if matrices:
        lines += aggregate_lines(matrices, reps, baseline, "runs per env")
        plot_profiles(matrices, os.path.join(out, "performance_profile.png"))
    else:
        lines.append("No learner has finished runs on every env yet: no aggregate.")
    return finish_summary(lines, rows, scores, envs, random_returns, budget, out)


def summary_inputs(csv_path: str, random_path: str, budget: int) -> tuple[list[dict], dict[str, float], list[str], dict]:
    """The rows, each env's random return, the envs with both (in the suite's order) and the finished runs' scores."""
    rows, random_rows = read_rows(csv_path), read_rows(random_path)
    random_returns = {r["env"]: float(r["mean_return"]) for r in random_rows}
    envs = [e for e in ZOO_SAC_1M if e in {r["env"] for r in rows} and e in random_returns]
    return rows, random_returns, envs, run_scores(rows, budget)


def finish_summary(
    lines: list[str], rows: list[dict], scores: dict, envs: list[str], random_returns: dict[str, float], budget: int, out: str
) -> str:
    """``lines`` and the per-run table of :func:`swing_lines` written to ``out``/summary.md, with the curves; returns
    the Markdown."""
    lines = [*lines, *swing_lines(rows, scores, envs, random_returns, budget)]
    plot_curves(rows, out)
    text = "\n".join(lines) + "\n"
    with open(os.path.join(out, "summary.md"), "w") as f:
        f.write(text)
    return text


def plot_profiles(matrices: dict[str, np.ndarray], path: str) -> None:
    """rliable's performance profile: the share of runs whose normalized score exceeds τ, with 95% bands."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from rliable import library as rly
    from rliable import plot_utils

    taus = np.linspace(0.0, 1.5, 61)
    distributions, cis = rly.create_performance_profile(matrices, taus, reps=500)
    fig, ax = plt.subplots(figsize=(7, 4.5))
    plot_utils.plot_performance_profiles(
        distributions, taus, performance_profile_cis=cis, ax=ax, xlabel=r"normalized score $\tau$ (1 = the zoo's SAC at 1M)"
    )
    ax.legend(list(distributions), fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_curves(rows: list[dict], out: str) -> None:
    """One PNG per env: each learner's evaluation return against env steps, mean and min..max over seeds."""
    for env_id in sorted({r["env"] for r in rows}):
        curves: dict[str, list[tuple[int, float]]] = defaultdict(list)
        for r in rows:
            if r["env"] == env_id:
                label = learner_label(r["algo"], r["divergence"], r.get("variant") or "")
                curves[label].append((int(r["step"]), float(r["mean_return"])))
        title = f"{env_id}: mean over seeds, band = min..max"
        plot_bands(os.path.join(out, f"curves_{env_id}.png"), curves, "env steps", "mean evaluation return", title)
