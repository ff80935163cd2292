"""
The paper's Table 2 at its budget: FRPO on Hopper-v5, 1M env steps, seeds 1-3, each seed scored by the mean of its
last 5 evaluations (evaluation every 10k steps, 10 deterministic episodes on a separate env).

Settings: the RL Zoo entry of ``hyperparams/frpo.yml`` for the env (the paper's τ = 1, C_target = 0.15, β = 0.1,
Pearson; learning starts 10k, batch 256, learning rate 3e-4), everything else FRPO's default; for speed
``compile_update=True`` (held to the eager step by tests/test_compile.py), in float32 (the earliest rows ran bf16,
whose Q and V were rounded to bfloat16 on machines with native bf16). Mode ``paper`` is Algorithm 1 (the replay
step); ``per-state`` the per-state step with the defaults the online suite settles on (the stability study's
reading, benchmarks/stability.py); ``sac`` SAC in the RL Zoo's MuJoCo setting (SB3's defaults and learning starts
10k), the same protocol: the same-machine context of the published SAC figures; ``awr`` Algorithm 1 on AWR's recipe.

The study's runs are data: :data:`EXPERIMENTS`, one line per experiment (its mode, envs and seeds, budget,
precision, extra arguments, rows folder, and why it was run), run by name; ``--env`` and ``--seeds`` pick some of
its runs. The runs are resumable (benchmarks/runner.py): run the same command again after a stop and it continues
each unfinished run from its last checkpoint (in ``$SB3_FRPO_RUNS`` or ``~/.cache/sb3-frpo/runs``) and skips the
finished ones. One torch thread each, ``--jobs`` at a time:

    python -m benchmarks run --list                                        # every experiment
    python -m benchmarks run per-state --env Walker2d-v5 --seeds 1 2 3 --jobs 2
    python -m benchmarks run sac --env Walker2d-v5 --seeds 1 --jobs 1
    python -m benchmarks summarize paper            # the table, curves and diagnostics from the CSVs

A new choice where the paper is silent is a new line of :data:`EXPERIMENTS` (``_investigation`` writes one: one
seed, 300k steps, rows of their own in docs/results/paper_table_investigation), then run by its name.

Rows: ``docs/results/paper_table/learning.csv`` (the columns of docs/results/learning.csv) and ``diagnostics.csv``
(resident memory, λ, C, σ, the advantage scale at each evaluation).
"""

from __future__ import annotations

import dataclasses
import json
import os

import yaml

import sb3_frpo
from benchmarks._common import ZOO_ONLY_KEYS
from benchmarks.runner import RunSpec

OUT = os.path.join("docs", "results", "paper_table")
#: The investigation's rows (single seeds, 300k steps, one choice where the paper is silent each).
INVESTIGATION_OUT = os.path.join("docs", "results", "paper_table_investigation")
#: the paper's C_target and β (Eq. 31), which this table's runs were declared with (the replay step's defaults; the
#: zoo's entries leave them out since its default step, the per-state one, reads neither)
PAPER_LAMBDA = {"target_clip_ratio": 0.15, "lambda_lr": 0.1}
#: The paper's τ online, which the zoo's entries named when this table's runs were declared (the steps' default now):
#: part of the runs' specs, whose ids hash them
PAPER_TEMPERATURE = {"temperature": 1.0}

#: the zoo entries the package ships (hyperparams/ in the repository links to them), as ``sb3_frpo.zoo`` reads them
ZOO_YAML = os.path.join(os.path.dirname(sb3_frpo.__file__), "hyperparams", "frpo.yml")
SPEED = {"compile_update": True}
PRECISIONS = ("float32", "bf16")
MODES = ("paper", "per-state", "sac", "awr")
#: The RL Zoo's SAC on MuJoCo (rl_zoo3/hyperparams/sac.yml, Hopper-v4 and the others): SB3's defaults but these.
ZOO_SAC = {"learning_starts": 10_000}


@dataclasses.dataclass(frozen=True)
class Experiment:
    """
    One line of the study's table: the runs of one setting (``mode`` and its arguments, as :func:`specs` takes them)
    on each env's seeds, with why it was run. The runs' ids (hence their checkpoints) follow from these
    fields alone: a line whose runs are unfinished or whose rows are committed is never changed, a new choice is a
    new line (``tests/test_runner.py`` holds the lanes' ids and the committed rows to the table).
    """

    mode: str
    #: (env, seeds) pairs: the runs, in the order the lanes want them.
    runs: tuple[tuple[str, tuple[int, ...]], ...]
    issue: str
    divergence: str = "pearson"
    advantage: str = "q"
    per_state_setting: str | None = None
    precision: str = "float32"
    steps: int = 1_000_000
    #: None: 50k where it divides ``steps`` (the earliest rows), else the evaluation frequency.
    checkpoint_freq: int | None = 10_000
    extra_kwargs: tuple[tuple[str, object], ...] = ()
    label: str = ""
    out: str = OUT
    #: ``gym.make``'s keyword arguments for every env of the line (the RL Zoo's ``env_kwargs``)
    env_kwargs: tuple[tuple[str, object], ...] = ()

    def run_specs(self, envs: list[str] | None = None, seeds: list[int] | None = None) -> list[RunSpec]:
        """The line's runs, or those on ``envs`` with ``seeds`` (each one of the line's: anything else is an error)."""
        table = dict(self.runs)
        for env_id in envs or ():
            if env_id not in table:
                raise SystemExit(f"--env {env_id!r} is not one of this experiment's envs {list(table)}")
        todo = []
        for env_id, env_seeds in self.runs:
            if envs and env_id not in envs:
                continue
            unknown = sorted(set(seeds or ()) - set(env_seeds))
            if unknown and (envs or len(table) == 1):
                raise SystemExit(f"--seeds {unknown} are not this experiment's seeds on {env_id}: {list(env_seeds)}")
            picked = [seed for seed in env_seeds if not seeds or seed in seeds]
            per_state_kwargs, label = {}, self.label
            if self.per_state_setting:
                per_state_kwargs, label = with_study_setting(self.per_state_setting, {}, self.label)
            todo += specs(
                self.mode,
                env_id,
                picked,
                self.steps,
                10_000,
                10,
                per_state_kwargs,
                json.loads(json.dumps(dict(self.extra_kwargs))),
                label,
                self.precision,
                self.checkpoint_freq,
                self.divergence,
                self.advantage,
            )
        if not todo:
            raise SystemExit(f"--seeds {seeds} pick none of this experiment's runs: {dict(self.runs)}")
        if self.env_kwargs:
            todo = [dataclasses.replace(spec, env_kwargs=dict(self.env_kwargs)) for spec in todo]
        return todo


def _investigation(label: str, issue: str, steps: int = 300_000, out: str = INVESTIGATION_OUT, **extra: object) -> Experiment:
    """An investigation's line: Algorithm 1 with one choice of AWR's where the paper is silent, seed 1, in bf16 (the
    precision of the earliest rows)."""
    return Experiment(
        "paper",
        (("Hopper-v5", (1,)),),
        issue,
        precision="bf16",
        steps=steps,
        checkpoint_freq=None,
        extra_kwargs=tuple(extra.items()),
        label=label,
        out=out,
    )


_AWR_LOOP = {"train_freq": 2048, "gradient_steps": 1000, "buffer_size": 50_000}

#: The study's runs by name (``python -m benchmarks run NAME``). The rows of the ``bf16`` lines were
#: written before the float32-output fix; run again, they reproduce those rows on a CPU with native bf16 only.
EXPERIMENTS: dict[str, Experiment] = {
    "paper": Experiment(
        "paper", (("Hopper-v5", (1, 2, 3)),), "Table 2's Hopper row, Algorithm 1", precision="bf16", checkpoint_freq=None
    ),
    "per-state-bf16": Experiment(
        "per-state",
        (("Hopper-v5", (1,)),),
        "the per-state step at 1M",
        per_state_setting="decided",
        precision="bf16",
        checkpoint_freq=None,
    ),
    "per-state": Experiment(
        "per-state",
        (("Hopper-v5", (2, 3)), ("Walker2d-v5", (1, 2, 3)), ("HalfCheetah-v5", (1, 2, 3))),
        "the per-state step at 1M, three seeds (HalfCheetah-v5: to go)",
        per_state_setting="decided",
    ),
    "sac": Experiment(
        "sac",
        (("Hopper-v5", (1, 2, 3)), ("Walker2d-v5", (1, 2, 3))),
        "the zoo's SAC at 1M (seed 1 each; seeds 2-3 to go)",
    ),
    "awr": Experiment(
        "awr",
        (("Hopper-v5", (1, 2, 3)),),
        "AWR itself (KL, AWR's advantage and recipe); seeds 2-3 pair it with the Pearson recipe's",
        "kl",
        "td_lambda",
    ),
    "awr-recipe": Experiment("awr", (("Hopper-v5", (1, 2, 3)),), "Algorithm 1 as written (Pearson, Eq. 32) on AWR's recipe"),
    "awr-recipe+fast-path": Experiment(
        "awr",
        (("Hopper-v5", (1,)),),
        "the Pearson recipe's seed 1 again, on the fast path of AWR's data loop (the same learning?)",
        label="fast-path",
    ),
    "awr-recipe+td-lambda": Experiment(
        "awr", (("Hopper-v5", (1,)),), "Pearson with AWR's advantage and recipe", advantage="td_lambda"
    ),
    **{
        f"awr-recipe+{label}": Experiment(
            "awr",
            (("Hopper-v5", (1, 2, 3)),),
            f"a control of the Pearson recipe, only its weights changed ({weighting})",
            extra_kwargs=(("policy_step", "replay"), ("policy_step_kwargs", {"weighting": weighting})),
            label=label,
        )
        for label, weighting in (
            ("uniform-weights", "uniform"),
            ("state-weights", "state"),
            ("within-state-weights", "within_state"),
            ("shuffled-weights", "shuffled"),
        )
    },
    **{
        f"awr-recipe-{name}": Experiment(
            "awr",
            (("Hopper-v5", (1, 2, 3)),),
            f"the recipe with {divergence} in Pearson's place (Table 2's other columns)",
            divergence,
        )
        for name, divergence in (("reverse-kl", "reverse_kl"), ("neyman", "neyman"), ("hellinger", "hellinger"))
    },
    "awr-recipe+per-state": Experiment(
        "awr",
        (("Hopper-v5", (1, 2, 3)), ("Walker2d-v5", (1, 2, 3))),
        "the per-state step (FRPO's default) on AWR's recipe, against Algorithm 1 on equal terms",
        extra_kwargs=(("policy_actions", "policy"),),
        label="per-state",
    ),
    **{  # the Pearson recipe and AWR itself on the other envs, AWR's own settings per env (sb3_frpo.awr_recipe)
        name: Experiment("awr", runs, f"{who} on {' and '.join(env for env, _ in runs)}{note}", *how)
        for suffix, runs, note in (
            ("envs", (("Walker2d-v5", (1, 2, 3)), ("HalfCheetah-v5", (1, 2, 3))), " (AWR's actor lr 2.5e-5, 5e-5)"),
            ("ant-humanoid", (("Ant-v5", (1, 2, 3)), ("Humanoid-v5", (1, 2, 3))), " (lr 5e-5, sigma 0.2; lr 1e-5)"),
        )
        for name, who, how in (
            (f"awr-recipe-{suffix}", "the Pearson recipe", ()),
            (f"awr-{suffix}", "AWR itself", ("kl", "td_lambda")),
        )
    },
    **{  # Humanoid-v5 without its contact forces in the observation, as the paper's Humanoid-v2 had them (always 0
        # on mujoco-py >= 2.0, Gymnasium's Humanoid docs; AWR's normalizer makes a constant 0 input an absent one)
        name: Experiment(
            "awr",
            (("Humanoid-v5", (1, 2, 3)),),
            f"{who} on Humanoid-v5 without the contact forces (cfrc_ext) in the observation",
            *how,
            label="no-contact-forces",
            env_kwargs=(("include_cfrc_ext_in_observation", False),),
        )
        for name, who, how in (
            ("awr-recipe-humanoid-no-contact-forces", "the Pearson recipe", ()),
            ("awr-humanoid-no-contact-forces", "AWR itself", ("kl", "td_lambda")),
        )
    },
    "buffer50k": _investigation("buffer50k", "AWR's 50k buffer", buffer_size=50_000),
    "fixed-std": _investigation("fixed-std", "AWR's fixed sigma 0.4", policy_kwargs={"fixed_std": 0.4}),
    "adv-none": _investigation("adv-none", "the raw advantage", advantage_normalization="none"),
    "awr-loop": _investigation("awr-loop", "AWR's data loop", **_AWR_LOOP),
    "awr-loop-1m": _investigation("awr-loop", "AWR's data loop to 1M", 1_000_000, OUT, **_AWR_LOOP),
    "awr-loop+fixed-std": _investigation(
        "awr-loop+fixed-std", "AWR's data loop and fixed sigma", **_AWR_LOOP, policy_kwargs={"fixed_std": 0.4}
    ),
}


def zoo_entry(env_id: str) -> dict:
    """
    The constructor arguments of ``env_id``'s entry in hyperparams/frpo.yml but those of the recommended online
    setting (``RECOMMENDED_ONLINE``, which the MuJoCo entries carry): the paper's settings, which each mode then
    completes with its own (so a change of the recommended setting changes no run of this table), with the paper's
    C_target and β (``PAPER_LAMBDA``).
    """
    from sb3_frpo import RECOMMENDED_ONLINE

    with open(ZOO_YAML) as f:
        entries = yaml.safe_load(f)
    if env_id not in entries:
        raise SystemExit(f"hyperparams/frpo.yml has no entry for {env_id!r}; it has {sorted(entries)}")
    entry = {k: v for k, v in entries[env_id].items() if k not in ZOO_ONLY_KEYS and k not in RECOMMENDED_ONLINE}
    entry.pop("policy_step", None)  # each mode names its own step
    return {**PAPER_LAMBDA, **PAPER_TEMPERATURE, **spec_spelling(entry)}


#: The flat names of earlier versions by the step's name for them (sb3_frpo.common.migration.MOVED_ARGUMENTS)
_FLAT_NAMES = {"n_samples": "n_policy_samples", "advantage": "advantage_estimator"}


def spec_spelling(kwargs: dict) -> dict:
    """
    FRPO's arguments in the spelling this table's specs have always had: the step by ``policy_actions`` and its
    arguments flat (``temperature``, ``max_weight``, ...), as earlier versions took them. A run's id hashes its spec,
    so the committed rows and checkpoints keep matching; the runner reads them back through
    ``sb3_frpo.common.migration`` (``upgrade_arguments``).
    """
    out = dict(kwargs)
    step = out.pop("policy_step", None)
    if step is not None:
        out["policy_actions"] = {"replay": "replay", "per_state": "policy"}[step]
    for name, value in out.pop("policy_step_kwargs", {}).items():
        out[_FLAT_NAMES.get(name, name)] = value
    return out


def specs(
    mode: str,
    env_id: str,
    seeds: list[int],
    steps: int,
    eval_freq: int,
    eval_episodes: int,
    per_state_kwargs: dict | None = None,
    extra_kwargs: dict | None = None,
    label: str = "",
    precision: str = "float32",
    checkpoint_freq: int | None = None,
    divergence: str = "pearson",
    advantage: str = "q",
) -> list[RunSpec]:
    """
    The runs of ``mode`` on ``env_id``: the zoo entry's arguments, the mode's, then ``extra_kwargs`` (an
    investigation's choice, e.g. AWR's fixed σ ``{"policy_kwargs": {"fixed_std": 0.4}}``), its ``label`` appended
    to the variant's name. ``checkpoint_freq`` defaults to 50k where it divides the budget (the earliest rows), else
    ``eval_freq``.
    """
    if mode not in MODES:
        raise SystemExit(f"--mode must be one of {list(MODES)}, got {mode!r}")
    if precision not in PRECISIONS:
        raise SystemExit(f"--precision must be one of {list(PRECISIONS)}, got {precision!r}")
    every = checkpoint_freq or (50_000 if steps % 50_000 == 0 else eval_freq)
    base = dict(env=env_id, steps=steps, eval_freq=eval_freq, eval_episodes=eval_episodes, checkpoint_freq=every)
    if mode == "sac":
        if per_state_kwargs or extra_kwargs or label:
            raise SystemExit("--mode sac runs the zoo's SAC as it is: no --per-state-*, --extra-kwargs or --label")
        return [RunSpec(algo="sac", seed=seed, kwargs=dict(ZOO_SAC), **base) for seed in seeds]
    if mode == "awr":  # Algorithm 1 on AWR's recipe (sb3_frpo.AWR_RECIPE), Eq. (32) or AWR's advantage
        if per_state_kwargs:
            raise SystemExit("--mode awr runs AWR's recipe: no --per-state-* (--extra-kwargs adds to it)")
        if advantage not in ("q", "td_lambda"):
            raise SystemExit(f"--advantage must be 'q' (Eq. 32) or 'td_lambda' (AWR's), got {advantage!r}")
        kwargs = {**awr_recipe(env_id), "precision": precision, **(extra_kwargs or {})}
        variant = "awr-recipe"
        if advantage == "td_lambda":
            kwargs["advantage_estimator"] = "td_lambda"
            variant += "+td-lambda"
        if label:
            variant += f"+{label}"
        return [
            RunSpec(algo="frpo", seed=seed, divergence=divergence, variant=variant, kwargs=kwargs, **base) for seed in seeds
        ]
    kwargs = zoo_entry(env_id)
    divergence = kwargs.pop("divergence", "pearson")
    if mode == "paper":
        kwargs.update(policy_actions="replay", **SPEED, precision=precision)
        variant = f"paper+compile+{precision}"
    else:
        kwargs.update(policy_actions="policy", **SPEED, precision=precision, **(per_state_kwargs or {}))
        variant = f"policy+compile+{precision}"
    kwargs.update(extra_kwargs or {})
    if label:
        variant = f"{variant}+{label}"
    return [RunSpec(algo="frpo", seed=seed, divergence=divergence, variant=variant, kwargs=kwargs, **base) for seed in seeds]


def awr_recipe(env_id: str) -> dict:
    """``sb3_frpo.awr_recipe(env_id)`` (AWR's recipe with its own settings for the env) as JSON in the specs' spelling
    (:func:`spec_spelling`): the optimizer by its name in ``torch.optim``, which the runner reads back."""
    from sb3_frpo import awr_recipe as recipe_for

    recipe = spec_spelling(recipe_for(env_id))
    recipe["policy_kwargs"]["optimizer_class"] = recipe["policy_kwargs"]["optimizer_class"].__name__
    return recipe


def with_study_setting(name: str, per_state_kwargs: dict, label: str) -> tuple[dict, str]:
    """The per-state step's arguments and the rows' label with the stability study's variant ``name`` (``"decided"``:
    the one its rule made the default) added; the base adds nothing."""
    from benchmarks.stability import VARIANTS, decided_setting, setting

    name = decided_setting() if name == "decided" else name
    setting(name)  # an unknown name is an error naming the study's variants
    return {**VARIANTS[name], **per_state_kwargs}, "+".join(p for p in (name if name != "base" else "", label) if p)
