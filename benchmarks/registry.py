"""
Every experiment of the benchmarks by name, as data: what runs it expands to, where its rows go, the summary they
feed. ``python -m benchmarks run --list`` prints them; ``python -m benchmarks run NAME`` runs one
(:mod:`benchmarks.engine`), ``python -m benchmarks summarize NAME`` writes its summary from the rows.

The studies declare their experiments where their settings live (``paper_table.EXPERIMENTS``,
``learning.EXPERIMENTS``, ``stability.VARIANTS``); this module only gathers them under one type. A run's id hashes its spec
(``benchmarks.runner.RunSpec.run_id``), so the names change nothing of the committed rows and checkpoints.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Callable

from benchmarks.runner import RunSpec

__all__ = ["Experiment", "experiment", "registry"]

#: A small experiment to try an engine or a cluster on: three short Pendulum-v1 runs of FRPO's default step,
#: checkpointed every evaluation, their rows in the user's folder (``--out``), never in the committed results.
SMOKE_OUT = os.path.join("runs", "smoke")


@dataclasses.dataclass(frozen=True)
class Experiment:
    """
    One experiment: a name, the runs it expands to, the rows' files, the summary they feed.

    :param name: the name ``python -m benchmarks run`` takes
    :param study: the study that declares it (``paper_table``, ``learning``, ...)
    :param description: one line: what it runs and why
    :param expand: ``(envs, seeds) -> runs``, each of the experiment's own (``None``: all of them)
    :param csv: the learning rows' CSV
    :param diag_csv: the diagnostics' CSV
    :param diagnostics: which diagnostics the runs write (``benchmarks.runner.DIAGNOSTICS``)
    :param summarize: writes the summary from the rows and returns the files written (``None``: the rows alone)
    """

    name: str
    study: str
    description: str
    expand: Callable[[list[str] | None, list[int] | None], list[RunSpec]]
    csv: str
    diag_csv: str
    diagnostics: str = "runs"
    summarize: Callable[[], list[str]] | None = None

    def runs(self, envs: list[str] | None = None, seeds: list[int] | None = None) -> list[RunSpec]:
        """The experiment's runs, or those on ``envs`` with ``seeds``."""
        return self.expand(envs, seeds)

    def line(self) -> str:
        """The experiment in one line (``run --list``)."""
        return f"{self.name:34} {self.study:12} {self.description}"


def _paper_table() -> list[Experiment]:
    from benchmarks import paper_table

    out: list[Experiment] = []
    for name, line in paper_table.EXPERIMENTS.items():
        csv, diag = os.path.join(line.out, "learning.csv"), os.path.join(line.out, "diagnostics.csv")

        def summarize(line=line, csv=csv, diag=diag) -> list[str]:
            from benchmarks.paper_table_report import write_report

            reference = None if os.path.abspath(line.out) == os.path.abspath(paper_table.OUT) else paper_table.OUT
            reference_csv = None if reference is None else os.path.join(reference, "learning.csv")
            return write_report(csv, diag, line.out, budget=line.steps, reference_csv=reference_csv)

        runs = "; ".join(f"{env} seeds {' '.join(map(str, seeds))}" for env, seeds in line.runs)
        out.append(
            Experiment(
                name,
                "paper_table",
                f"{line.mode}, {line.steps // 1000}k steps, {runs}: {line.issue}",
                lambda envs, seeds, line=line: line.run_specs(envs, seeds),
                csv,
                diag,
                summarize=summarize,
            )
        )
    return out


def _learning() -> list[Experiment]:
    from benchmarks import learning

    out: list[Experiment] = []
    for name, line in learning.EXPERIMENTS.items():

        def expand(envs: list[str] | None, seeds: list[int] | None, line=line) -> list[RunSpec]:
            args = learning.build_parser().parse_args(line.argv())
            if envs:
                unknown = sorted(set(envs) - set(args.envs))
                if unknown:
                    raise SystemExit(f"--env {unknown} are not this experiment's envs {args.envs}")
                args.envs = list(envs)
            if seeds:
                unknown_seeds = sorted(set(seeds) - set(args.seeds))
                if unknown_seeds:
                    raise SystemExit(f"--seeds {unknown_seeds} are not this experiment's seeds {args.seeds}")
                args.seeds = list(seeds)
            return learning.run_specs(args)

        def summarize(line=line) -> list[str]:
            learning.plot(*line.out)
            return list(line.out)

        what = f"{'/'.join(line.algos)} on {', '.join(line.envs)}, seeds {' '.join(map(str, line.seeds))}"
        out.append(
            Experiment(
                f"learning-{name}",
                "learning",
                f"{what}, {line.steps // 1000}k steps" + (f": {line.note}" if line.note else ""),
                expand,
                line.out[0],
                line.out[1],
                diagnostics="sanity",
                summarize=summarize,
            )
        )
    return out


def _stability() -> list[Experiment]:
    from benchmarks import stability

    csv, diag = os.path.join(stability.OUT, "learning.csv"), os.path.join(stability.OUT, "diagnostics.csv")
    envs_of = (stability.STUDY_ENV, stability.CONFIRM_ENV)

    def summarize() -> list[str]:
        from benchmarks._suite import measure_random

        measure_random(list(envs_of), os.path.join(stability.OUT, "random.csv"))
        print(stability.write_study_summary(stability.OUT))
        return [stability.OUT]

    out: list[Experiment] = []
    for name, arguments in stability.VARIANTS.items():

        def expand(envs: list[str] | None, seeds: list[int] | None, name=name) -> list[RunSpec]:
            unknown = sorted(set(envs or ()) - set(envs_of))
            if unknown:
                raise SystemExit(f"--env {unknown} are not the stability study's envs {list(envs_of)}")
            chosen = seeds or list(range(stability.SEEDS))
            return [spec for env in envs or envs_of for spec in stability.study_specs(env, chosen, [name])]

        out.append(
            Experiment(
                f"stability-{name}",
                "stability",
                f"the per-state step's 100k suite on {' and '.join(envs_of)}, variant {name} {arguments or '(the base)'}",
                expand,
                csv,
                diag,
                summarize=summarize,
            )
        )
    return out


def _smoke() -> list[Experiment]:
    def expand(envs: list[str] | None, seeds: list[int] | None) -> list[RunSpec]:
        if envs and envs != ["Pendulum-v1"]:
            raise SystemExit(f"--env {envs}: the smoke experiment runs Pendulum-v1 only")
        chosen = seeds or [0, 1, 2]
        return [
            RunSpec(
                algo="frpo",
                env="Pendulum-v1",
                seed=seed,
                steps=1_500,
                eval_freq=300,
                eval_episodes=1,
                checkpoint_freq=300,
                divergence="pearson",
                variant="smoke",
                kwargs={"learning_starts": 100, "batch_size": 64, "policy_kwargs": {"net_arch": [32, 32]}},
            )
            for seed in chosen
        ]

    return [
        Experiment(
            "smoke",
            "engine",
            "three 1.5k-step Pendulum-v1 runs of FRPO, checkpointed every 300 steps: try an engine or a cluster",
            expand,
            os.path.join(SMOKE_OUT, "learning.csv"),
            os.path.join(SMOKE_OUT, "diagnostics.csv"),
        )
    ]


def registry() -> dict[str, Experiment]:
    """Every experiment by name (the studies' own, gathered; a name is unique across them)."""
    found: dict[str, Experiment] = {}
    for gather in (_paper_table, _learning, _stability, _smoke):
        for item in gather():
            if item.name in found:
                raise ValueError(f"two experiments are named {item.name!r}: {found[item.name].study} and {item.study}")
            found[item.name] = item
    return found


def experiment(name: str) -> Experiment:
    """The experiment ``name``; an unknown name is an error that says how to list them."""
    known = registry()
    if name not in known:
        close = [n for n in known if name in n or n in name][:5]
        hint = f"; did you mean {close}?" if close else ""
        raise SystemExit(f"unknown experiment {name!r}{hint} (python -m benchmarks run --list lists them)")
    return known[name]
