"""
Every experiment of the benchmarks by name, as data: what runs it expands to, where its rows go, the summary they
feed. ``python -m benchmarks run --list`` prints them; ``python -m benchmarks run NAME`` runs one
(:mod:`benchmarks.engine`), ``python -m benchmarks summarize NAME`` writes its summary from the rows.

The studies declare their experiments where their settings live (``paper_table.EXPERIMENTS``,
``learning.EXPERIMENTS``, ``stability.VARIANTS``, ``_suite.SUITES``, ``offline_protocol.EXPERIMENTS``,
``offline.EXPERIMENTS``, ``her.COMMITTED``, ``behaviour.COMMITTED``); this module only gathers them under one type.
An experiment whose runs a rule decides (``stability-confirm``, ``offline-protocol-confirm``) expands to the runs the
rule waits for now, read from the rows: run it again until it expands to none. A run's id hashes its spec
(``benchmarks.runner.RunSpec.run_id``), so the names change nothing of the committed rows and checkpoints.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Callable

from benchmarks.runner import OfflineRunSpec, RunSpec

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
    :param data_dir: offline runs: where their datasets ``<env>-<kind>.hdf5`` lie (``None``: the runner's default,
        ``$SB3_FRPO_DATA`` or ``~/.cache/sb3-frpo/data/d4rl``)
    :param prepare: made before the runs start (the datasets an offline experiment builds itself): returns the folder
        of its datasets, in ``data_dir``'s place
    """

    name: str
    study: str
    description: str
    expand: Callable[[list[str] | None, list[int] | None], list[RunSpec] | list[OfflineRunSpec]]
    csv: str
    diag_csv: str
    diagnostics: str = "runs"
    summarize: Callable[[], list[str]] | None = None
    data_dir: str | None = None
    prepare: Callable[[], str] | None = None

    def runs(self, envs: list[str] | None = None, seeds: list[int] | None = None) -> list[RunSpec] | list[OfflineRunSpec]:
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
            return learning.run_specs(line, _chosen("env", envs, line.envs), _chosen("seeds", seeds, line.seeds))

        def summarize(line=line) -> list[str]:
            learning.plot(*line.out)  # the curves beside the rows, and their learning_summary.md
            return [os.path.join(os.path.dirname(line.out[0]), "learning_summary.md")]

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


def _chosen(what: str, given: list | None, allowed: list | tuple) -> list:
    """``given`` (``--env`` or ``--seeds``) where each is one of the experiment's ``allowed``, else all of these."""
    unknown = sorted(set(given or ()) - set(allowed), key=str)
    if unknown:
        raise SystemExit(f"--{what} {unknown} are not this experiment's {what} {list(allowed)}")
    return list(given) if given else list(allowed)


def _stability_confirm() -> list[Experiment]:
    from benchmarks import stability

    def expand(envs: list[str] | None, seeds: list[int] | None) -> list[RunSpec]:
        _chosen("env", envs, [stability.CONFIRM_ENV])
        return stability.confirmation_specs(stability.OUT, _chosen("seeds", seeds, list(range(stability.SEEDS))))

    csv, diag = os.path.join(stability.OUT, "learning.csv"), os.path.join(stability.OUT, "diagnostics.csv")
    return [
        Experiment(
            "stability-confirm",
            "stability",
            f"what the study's rule waits for on {stability.CONFIRM_ENV} (the base and its best variant), from the rows",
            expand,
            csv,
            diag,
        )
    ]


def _suite() -> list[Experiment]:
    from benchmarks import _suite as suite

    folder = suite.OUT
    cfg = suite.SUITES["mujoco-100k"]
    csv, diag, random = (os.path.join(folder, name) for name in ("learning.csv", "diagnostics.csv", "random.csv"))

    def summarize() -> list[str]:
        envs = sorted({row["env"] for row in suite.read_rows(csv)}) or list(cfg["envs"])
        suite.measure_random(envs, random)
        print(suite.write_summary(csv, random, folder, cfg["steps"]))
        return [folder]

    def expand(envs: list[str] | None, seeds: list[int] | None, learner: str) -> list[RunSpec]:
        frpo_kwargs, variant = {}, ""
        if learner == "frpo":  # the setting the stability study's rule made the default, on the suite's float32 base
            from benchmarks.stability import decided_setting, setting

            frpo_kwargs, variant = setting(decided_setting(), base=suite.PER_STATE_BASE)
        return suite.suite_specs("mujoco-100k", [learner], envs, seeds, frpo_kwargs, variant)

    what = {"frpo": "FRPO in the setting the docs recommend online", "sac": "SB3's SAC", "td3": "SB3's TD3 (context)"}
    return [
        Experiment(
            f"suite-{learner}",
            "suite",
            f"{what[learner]}, mujoco-100k ({', '.join(cfg['envs'])}; --env Ant-v5 adds Ant), scored against the zoo's SAC",
            lambda envs, seeds, learner=learner: expand(envs, seeds, learner),
            csv,
            diag,
            summarize=summarize,
        )
        for learner in ("frpo", "sac", "td3")
    ]


def _offline_protocol() -> list[Experiment]:
    from benchmarks import offline_protocol as protocol

    csv, diag = os.path.join(protocol.OUT, "learning.csv"), os.path.join(protocol.OUT, "diagnostics.csv")
    env_id = protocol.ENV

    def summarize() -> list[str]:
        print(protocol.write_summary(csv, protocol.OUT))
        return [protocol.OUT]

    def expand(envs: list[str] | None, seeds: list[int] | None, name: str) -> list[OfflineRunSpec]:
        _chosen("env", envs, [env_id])
        if name == "offline-protocol-confirm":  # the rule's next variant on its confirming dataset, with the defaults
            specs = protocol.confirmation_specs(protocol.read_rows(csv), env_id)
            return [spec for spec in specs if spec.seed in _chosen("seeds", seeds, list(protocol.RULE_SEEDS_LIST))]
        runs = protocol.EXPERIMENTS[name]
        _chosen("seeds", seeds, sorted({seed for _, _, declared in runs for seed in declared}))
        specs: list[OfflineRunSpec] = []
        for kind, learner, declared in runs:
            chosen = [seed for seed in declared if not seeds or seed in seeds]
            specs += protocol.protocol_specs(env_id, [kind], [learner], chosen)
        return specs

    names = [*protocol.EXPERIMENTS, "offline-protocol-confirm"]
    return [
        Experiment(
            name,
            "offline",
            "what the defaults' rule waits for on medium, from the rows"
            if name == "offline-protocol-confirm"
            else "the paper's offline protocol (Table 3) on Hopper-v5: "
            + "; ".join(f"{kind} {learner} seeds {' '.join(map(str, s))}" for kind, learner, s in protocol.EXPERIMENTS[name]),
            lambda envs, seeds, name=name: expand(envs, seeds, name),
            csv,
            diag,
            summarize=summarize,
        )
        for name in names
    ]


def _offline_comparison() -> list[Experiment]:
    from benchmarks import offline

    out: list[Experiment] = []
    for name, line in offline.EXPERIMENTS.items():

        def expand(envs: list[str] | None, seeds: list[int] | None, line=line) -> list[OfflineRunSpec]:
            _chosen("env", envs, [line.env])
            return [spec for spec in offline.comparison_specs(line) if not seeds or spec.seed in seeds]

        def summarize(line=line) -> list[str]:
            folder = os.path.dirname(line.csv)
            if os.path.basename(line.csv) == "offline.csv":  # a folder of its own: its table.md beside the rows
                print(offline.write_table(folder), end="")
                return [os.path.join(folder, "table.md"), *offline.plot_curves(line.curve_csv)]
            print(offline.summarize(line.csv, line.curve_csv), end="")
            return offline.plot_curves(line.curve_csv)

        def joined(values: set) -> str:
            return " ".join(map(str, sorted(values)))

        kinds, learners = joined({r[0] for r in line.runs}), joined({r[1] for r in line.runs})
        runs = f"{kinds}: {learners}, seeds {joined({s for r in line.runs for s in r[2]})}"
        out.append(
            Experiment(
                name,
                "offline",
                f"{line.gradient_steps // 1000}k gradient steps, {runs}, {line.frpo_kwargs}",
                expand,
                line.curve_csv,
                line.curve_csv,
                summarize=None if line.build else summarize,
                data_dir=line.dataset_dir,
                prepare=line.prepare if line.build else None,
            )
        )
    return out


def _her() -> list[Experiment]:
    from benchmarks import her

    def expand(envs: list[str] | None, seeds: list[int] | None) -> list[RunSpec]:
        _chosen("env", envs, ["BitFlipping"])
        chosen = _chosen("seeds", seeds, list(her.COMMITTED["seeds"]))
        return list(her.her_specs(**{**her.COMMITTED, "seeds": chosen}))

    bits = her.COMMITTED["bits"]
    what = f"HER on SB3's BitFlippingEnv ({bits} bits, continuous actions): {', '.join(her.LEARNERS)}"
    return [Experiment("her", "her", what, expand, her.CSV, her.CSV)]


def _behaviour() -> list[Experiment]:
    from benchmarks import behaviour

    def expand(envs: list[str] | None, seeds: list[int] | None) -> list[RunSpec]:
        committed = behaviour.COMMITTED
        env_id = _chosen("env", envs, [committed["env"]])[0]
        return [
            behaviour.behaviour_spec(**{**committed, "env": env_id, "seed": seed}) for seed in seeds or [committed["seed"]]
        ]

    what = "the offline datasets' behaviour SAC (D4RL's recipe): its checkpoints, model and buffer"
    return [Experiment("behaviour", "offline", what, expand, behaviour.CSV, behaviour.CSV)]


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
    gatherers = (_paper_table, _learning, _stability, _stability_confirm, _suite, _offline_protocol, _offline_comparison)
    for gather in (*gatherers, _her, _behaviour, _smoke):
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
