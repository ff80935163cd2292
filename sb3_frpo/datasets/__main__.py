"""
Command line for offline datasets.

    python -m sb3_frpo.datasets info SOURCE
    python -m sb3_frpo.datasets convert SOURCE DESTINATION
    python -m sb3_frpo.datasets collect --env Hopper-v5 --policy random --steps 100000 --out hopper-random.hdf5
    python -m sb3_frpo.datasets collect --env Hopper-v5 --policy model.zip --algo sac --steps 100000 \\
        --out frpo/hopper-medium-v0
    python -m sb3_frpo.datasets mix medium.hdf5 expert.hdf5 --out medium-expert.hdf5
    python -m sb3_frpo.datasets score --env Hopper-v5 1500

SOURCE is a .hdf5/.npz/.pkl file or a local Minari id; DESTINATION is a .hdf5/.npz/.pkl file or a Minari id
(written under MINARI_DATASETS_PATH). A .pkl is an SB3 replay buffer (``save_replay_buffer``): converting one gives
D4RL's medium-replay dataset of that training run.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

import numpy as np

from sb3_frpo.datasets.collect import ALGOS, collect, load_policy, medium_expert
from sb3_frpo.datasets.core import DatasetError
from sb3_frpo.datasets.formats import load_dataset, save_dataset
from sb3_frpo.datasets.scores import normalized_score


def _info(args: argparse.Namespace) -> None:
    ds = load_dataset(args.source)
    returns = ds.episode_returns()
    print(f"source: {args.source}")
    print(f"env: {ds.env_id}")
    print(
        f"transitions: {len(ds)}  episodes: {len(returns)}  terminals: {int(ds.terminals.sum())}  "
        f"timeouts: {int(ds.timeouts.sum())}"
    )
    print(f"observation shape: {ds.observations.shape[1:]}  action shape: {ds.actions.shape[1:]}")
    print(f"episode return: mean {returns.mean():.2f}  min {returns.min():.2f}  max {returns.max():.2f}")
    if ds.env_id:
        try:
            print(f"normalized return (mean): {float(normalized_score(ds.env_id, returns.mean())):.1f}")
        except KeyError:
            pass
    if ds.metadata:
        print(f"metadata: {ds.metadata}")


def _convert(args: argparse.Namespace) -> None:
    ds = load_dataset(args.source)
    if args.env:
        ds.env_id = args.env
    out = save_dataset(ds, args.destination)
    print(f"wrote {len(ds)} transitions to {out if isinstance(out, str) else args.destination}")


def _collect(args: argparse.Namespace) -> None:
    policy = "random" if args.policy == "random" else load_policy(args.policy, args.algo)
    ds = collect(
        args.env, policy, args.steps, deterministic=args.deterministic, noise_std=args.noise, seed=args.seed, kind=args.kind
    )
    save_dataset(ds, args.out)
    print(
        f"collected {len(ds)} transitions ({ds.metadata['episodes']} episodes, "
        f"mean return {ds.metadata['episode_return_mean']}) into {args.out}"
    )


def _mix(args: argparse.Namespace) -> None:
    first, *rest = (load_dataset(s) for s in args.sources)
    mixed = medium_expert(first, *rest) if len(rest) == 1 else first.concatenate(*rest)
    save_dataset(mixed, args.out)
    print(f"wrote {len(mixed)} transitions to {args.out}")


def _score(args: argparse.Namespace) -> None:
    for value in args.returns:
        print(f"{args.env} return {value}: normalized {float(normalized_score(args.env, value)):.2f}")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m sb3_frpo.datasets", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("info", help="summarize a dataset")
    p.add_argument("source")
    p.set_defaults(func=_info)
    p = sub.add_parser("convert", help="convert between formats")
    p.add_argument("source")
    p.add_argument("destination")
    p.add_argument("--env", default=None, help="record this gymnasium env id with the data")
    p.set_defaults(func=_convert)
    p = sub.add_parser("collect", help="roll a policy out (D4RL recipes: random, medium, expert)")
    p.add_argument("--env", required=True)
    p.add_argument("--policy", default="random", help="'random' or a saved model .zip")
    p.add_argument("--algo", default="frpo", choices=ALGOS, help="class of the saved model")
    p.add_argument("--steps", type=lambda s: int(float(s)), default=100_000)
    p.add_argument("--deterministic", action="store_true")
    p.add_argument("--noise", type=float, default=0.0, help="Gaussian action noise, fraction of the action range")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--kind", default=None, help="label stored with the data (medium, expert, ...)")
    p.add_argument("--out", required=True)
    p.set_defaults(func=_collect)
    p = sub.add_parser("mix", help="concatenate datasets (medium + expert = medium-expert)")
    p.add_argument("sources", nargs="+")
    p.add_argument("--out", required=True)
    p.set_defaults(func=_mix)
    p = sub.add_parser("score", help="D4RL-normalized score of raw returns")
    p.add_argument("--env", required=True)
    p.add_argument("returns", type=float, nargs="+")
    p.set_defaults(func=_score)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        args.func(args)
    except (DatasetError, KeyError, ValueError, FileNotFoundError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    np.set_printoptions(precision=3)
    sys.exit(main())
