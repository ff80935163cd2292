"""
Env steps per second of FRPO against SB3's SAC and TD3 with the same shapes, measured in one run.

Same environment, network sizes, batch size, train_freq, gradient_steps and learning_starts for all learners
(FRPO as constructed by default, FRPO with ``compile_update=True``, SAC, TD3); each first fills
``--learning-starts`` steps and does its first gradient step (not timed: that is where ``compile_update`` compiles),
then ``--steps`` steps are timed, each with one gradient step. Learners alternate over ``--repeats`` rounds so that
machine noise hits all of them alike; the median is reported.

    python -m benchmarks.throughput --env Hopper-v5 --steps 2000 --repeats 3

``--scaling`` adds FRPO's time per gradient step against the plain-torch floor at batch 256, 1024 and 4096 and with
``gradient_steps`` 1 and 8; ``--offline`` adds OfflineFRPO's gradient steps per second (with and without
``compile_update``) against d3rlpy's IQL on the same dataset and shapes; ``--memory`` runs ``benchmarks/memory.py``
(the 1M-transition Humanoid-v5 buffer). Every figure of docs/performance.md's main table comes from one run of

    python -m benchmarks.throughput --env Hopper-v5 --steps 500 --repeats 7 --offline-steps 500 --scaling --offline --memory
"""

from __future__ import annotations

import argparse
import itertools
import os
import platform
import statistics
import time

import torch as th
from stable_baselines3 import SAC, TD3
from stable_baselines3.common.callbacks import BaseCallback

from sb3_frpo import FRPO


class _Timer(BaseCallback):
    """Starts the clock when learning starts (after the warm-up steps)."""

    def __init__(self, learning_starts: int):
        super().__init__()
        self.learning_starts = learning_starts
        self.t0: float | None = None
        self.steps_at_t0 = 0

    def _on_step(self) -> bool:
        if self.t0 is None and self.num_timesteps >= self.learning_starts:
            self.t0 = time.perf_counter()
            self.steps_at_t0 = self.num_timesteps
        return True


def floor_update_ms(obs_dim: int, act_dim: int, batch_size: int, net: list[int], device: str, n: int = 200) -> float:
    """
    The floor: a minimal plain-torch loop doing one FRPO update's arithmetic on a pre-made batch (V, twin Q and their
    targets, the Gaussian log-likelihood, one fused Adam, one backward, foreach Polyak), with no sampling, no
    logging, no λ bookkeeping beyond the clip and no SB3 plumbing.
    """
    from torch import nn

    def mlp(i, o):
        sizes = [i, *net]
        layers = [m for a, b in itertools.pairwise(sizes) for m in (nn.Linear(a, b), nn.ReLU())]
        return nn.Sequential(*layers, nn.Linear(sizes[-1], o)).to(device)

    actor, v, v_t = mlp(obs_dim, act_dim), mlp(obs_dim, 1), mlp(obs_dim, 1)
    q1, q2, q1_t, q2_t = (mlp(obs_dim + act_dim, 1) for _ in range(4))
    log_std = nn.Parameter(th.zeros(act_dim, device=device))
    params = [*actor.parameters(), log_std, *v.parameters(), *q1.parameters(), *q2.parameters()]
    opt = th.optim.Adam(params, lr=3e-4, fused=True)
    online = [*v.parameters(), *q1.parameters(), *q2.parameters()]
    target = [*v_t.parameters(), *q1_t.parameters(), *q2_t.parameters()]
    obs, nobs = th.randn(batch_size, obs_dim, device=device), th.randn(batch_size, obs_dim, device=device)
    act, rew = th.rand(batch_size, act_dim, device=device) * 2 - 1, th.randn(batch_size, 1, device=device)
    ret, done = th.randn(batch_size, 1, device=device), th.zeros(batch_size, 1, device=device)

    def step():
        sa = th.cat([obs, act], 1)
        values = v(obs)
        with th.no_grad():
            adv = th.min(q1_t(sa), q2_t(sa)) - values
            w = th.clamp(adv / (adv.std() + 1e-8), min=-1.0) + 1.0  # Pearson's clip and weight
            target_q = rew + 0.99 * (1 - done) * v_t(nobs)
        mean = th.tanh(actor(obs))
        logp = (-0.5 * ((act - mean) * th.exp(-log_std)) ** 2 - log_std).sum(1, keepdim=True)
        loss = ((values - ret) ** 2).mean() + ((q1(sa) - target_q) ** 2).mean() + ((q2(sa) - target_q) ** 2).mean()
        loss = loss - (logp * w).mean()
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        with th.no_grad():
            th._foreach_lerp_(target, online, 0.005)

    for _ in range(20):
        step()
    best = float("inf")
    for _ in range(3):
        start = time.perf_counter()
        for _ in range(n // 3):
            step()
        if device.startswith("cuda"):
            th.cuda.synchronize()
        best = min(best, (time.perf_counter() - start) / (n // 3) * 1000)
    return best


def frpo_update_ms(env_id: str, batch_size: int, net: list[int], device: str, n: int = 200, gradient_steps: int = 1) -> float:
    """FRPO's own ``train(gradient_steps)`` of the replay step (Algorithm 1, what the plain-torch floor computes;
    sampling included) per gradient step, best of 3."""
    model = FRPO(
        "MlpPolicy",
        env_id,
        policy_step="replay",
        learning_starts=1000,
        batch_size=batch_size,
        buffer_size=2000,
        policy_kwargs=dict(net_arch=net),
        device=device,
        seed=0,
    )
    model.learn(1001)
    calls = max(1, n // 3 // gradient_steps)
    best = float("inf")
    for _ in range(3):
        start = time.perf_counter()
        for _ in range(calls):
            model.train(gradient_steps, batch_size)
        if device.startswith("cuda"):
            th.cuda.synchronize()
        best = min(best, (time.perf_counter() - start) / (calls * gradient_steps) * 1000)
    return best


def offline_rates(env_id: str, steps: int, repeats: int, device: str, data_dir: str) -> dict[str, list[float]]:
    """
    Gradient steps per second of OfflineFRPO (its defaults, compiled, and with plain critics) and d3rlpy's IQL
    (256x256, batch 256, IQL's settings) on one dataset:
    benchmarks/offline.py's cached ``medium`` dataset when it exists, else 20k transitions of a random policy.
    """
    import glob

    import d3rlpy

    from benchmarks._common import d3rlpy_fit, d3rlpy_iql
    from sb3_frpo import OfflineFRPO
    from sb3_frpo.datasets import collect, load_dataset

    cached = sorted(glob.glob(f"{data_dir}/{env_id}-medium-[0-9]*.hdf5"))
    dataset = load_dataset(cached[0]) if cached else collect(env_id, "random", 20_000, seed=0)
    print(f"# offline dataset: {cached[0] if cached else 'random policy, 20000 transitions'} ({len(dataset)} transitions)")
    # the defaults (reverse KL: LayerNorm critics and V), compiled, and the plain critics the defaults had before
    configs = {
        "OfflineFRPO": {},
        "OfflineFRPO(compile_update=True)": {"compile_update": True},
        "OfflineFRPO(critic_layer_norm=False)": {"policy_kwargs": {"critic_layer_norm": False}},
    }
    rates: dict[str, list[float]] = {**{name: [] for name in configs}, "d3rlpy IQL": []}
    for round_ in range(repeats):
        for name, kwargs in configs.items():
            model = OfflineFRPO("MlpPolicy", None, dataset=dataset, seed=round_, device=device, **kwargs)
            model.learn(50)  # warm-up (and compilation), not timed
            start = time.perf_counter()
            model.learn(steps, reset_num_timesteps=False)
            if device.startswith("cuda"):
                th.cuda.synchronize()
            rates[name].append(steps / (time.perf_counter() - start))

        d3rlpy.seed(round_)
        iql, mdp = d3rlpy_iql(dataset, steps + 50, device)
        d3rlpy_fit(iql, mdp, 50)  # warm-up, not timed
        start = time.perf_counter()
        d3rlpy_fit(iql, mdp, steps)
        rates["d3rlpy IQL"].append(steps / (time.perf_counter() - start))
        print(
            f"round {round_}: " + ", ".join(f"{name} {rate[-1]:.1f}" for name, rate in rates.items()) + " gradient steps/s",
            flush=True,
        )
    return rates


def update_times(env_id: str, net: list[int], device: str, rounds: int = 5, n: int = 50) -> dict[str, list[float]]:
    """
    ms per gradient step of each algorithm's own ``train`` (sampling included, no env steps), batch 256, after 1000
    random steps; rounds alternate between the learners. ``frpo (separate critics)`` is FRPO with
    ``policy_kwargs=dict(fused_critic=False)``: two ``nn.Linear`` critics instead of the batched one;
    ``frpo (compile_update)`` is FRPO with ``compile_update=True``.
    """
    learners = {  # name: (class, extra policy_kwargs, extra constructor kwargs)
        "frpo": (FRPO, {}, {}),
        "frpo (separate critics)": (FRPO, {"fused_critic": False}, {}),
        "frpo (compile_update)": (FRPO, {}, {"compile_update": True}),
        "sac": (SAC, {}, {}),
        "td3": (TD3, {}, {}),
    }
    models = {}
    for name, (cls, extra_policy, extra) in learners.items():
        models[name] = cls(
            "MlpPolicy",
            env_id,
            learning_starts=1000,
            buffer_size=2000,
            seed=0,
            device=device,
            policy_kwargs={"net_arch": net, **extra_policy},
            **extra,
        )
        models[name].learn(1001)  # the first gradient step (and compile_update's compilation) is not timed
    times: dict[str, list[float]] = {name: [] for name in models}
    for _ in range(rounds):
        for name, model in models.items():
            start = time.perf_counter()
            model.train(n, 256)
            if device.startswith("cuda"):
                th.cuda.synchronize()
            times[name].append((time.perf_counter() - start) / n * 1000)
    return times


def profile_frpo(env_id: str, net: list[int], device: str, n: int = 100, compile_update: bool = False) -> str:
    """torch.profiler's table (self time, top 15 ops) of ``n`` FRPO gradient steps of the replay step."""
    from torch.profiler import ProfilerActivity, profile

    model = FRPO(
        "MlpPolicy",
        env_id,
        policy_step="replay",
        learning_starts=1000,
        buffer_size=2000,
        seed=0,
        device=device,
        policy_kwargs={"net_arch": net},
        compile_update=compile_update,
    )
    model.learn(1001)
    model.train(20, 256)
    activities = [ProfilerActivity.CPU] + ([ProfilerActivity.CUDA] if device.startswith("cuda") else [])
    with profile(activities=activities) as prof:
        model.train(n, 256)
    return prof.key_averages().table(sort_by="self_cpu_time_total", row_limit=15, max_name_column_width=45)


#: Learners of the env-steps benchmark: FRPO variants by their constructor arguments, SB3's and SBX's SAC and TD3.
#: FRPO's labels: ``frpo`` alone is Algorithm 1 (the replay step, FRPO's default when the committed figures were
#: measured, so they keep their meaning), ``+policy`` the per-state step (the default now).
FRPO_VARIANTS = {
    "frpo": {"policy_step": "replay"},
    "frpo+compile": {"policy_step": "replay", "compile_update": True},
    "frpo+bf16": {"policy_step": "replay", "precision": "bf16"},
    "frpo+compile+bf16": {"policy_step": "replay", "compile_update": True, "precision": "bf16"},
    "frpo+policy": {"policy_step": "per_state"},
    "frpo+policy+compile": {"policy_step": "per_state", "compile_update": True},
    "frpo+policy+bf16": {"policy_step": "per_state", "precision": "bf16"},
    "frpo+policy+compile+bf16": {"policy_step": "per_state", "compile_update": True, "precision": "bf16"},
}
BASELINES = ("sac", "td3", "sbx-sac", "sbx-td3")


def learner_class(algo: str):
    """The class behind ``algo``, or None (with a message) for an SBX learner when sbx-rl is not installed."""
    if algo in FRPO_VARIANTS:
        return FRPO
    if algo in ("sac", "td3"):
        return {"sac": SAC, "td3": TD3}[algo]
    try:
        import sbx
    except ImportError:
        print(f"# {algo}: skipped, sbx-rl is not installed (pip install -e '.[benchmarks]')")
        return None
    return {"sbx-sac": sbx.SAC, "sbx-td3": sbx.TD3}[algo]


def measure(
    algo: str,
    env_id: str,
    steps: int,
    learning_starts: int,
    batch_size: int,
    net: list[int],
    seed: int,
    device: str,
    gradient_steps: int = 1,
) -> float | None:
    cls = learner_class(algo)
    if cls is None:
        return None
    common = dict(
        learning_starts=learning_starts,
        batch_size=batch_size,
        train_freq=1,
        gradient_steps=gradient_steps,
        buffer_size=steps + learning_starts + 10,
        policy_kwargs=dict(net_arch=list(net)),  # a fresh dict per learner: SB3 writes use_sde into the one it gets
        seed=seed,
        verbose=0,
    )
    if not algo.startswith("sbx"):
        common["device"] = device
    model = cls("MlpPolicy", env_id, **common, **FRPO_VARIANTS.get(algo, {}))
    # Not timed: the random warm-up steps and the first gradient step (where compile_update compiles, JAX jits).
    model.learn(learning_starts + 1)
    timer = _Timer(0)
    model.learn(steps, callback=timer, reset_num_timesteps=False)
    if device.startswith("cuda"):
        th.cuda.synchronize()
    elapsed = time.perf_counter() - timer.t0
    return (model.num_timesteps - timer.steps_at_t0) / elapsed


def per_state_step_costs(
    env_id: str, net: list[int], device: str, samples: list[int], rounds: int = 3, n: int = 50
) -> dict[str, list[float]]:
    """ms per gradient step of FRPO's own ``train`` in the replay mode and with ``policy_step="per_state"`` at each
    ``n_samples``, float32 and bf16, rounds alternating."""
    learners = {"replay": {"policy_step": "replay"}, "replay bf16": {"policy_step": "replay", "precision": "bf16"}}
    for n_samples in samples:
        learners[f"policy N={n_samples}"] = {"policy_step": "per_state", "policy_step_kwargs": {"n_samples": n_samples}}
        learners[f"policy N={n_samples} bf16"] = {
            "policy_step": "per_state",
            "policy_step_kwargs": {"n_samples": n_samples},
            "precision": "bf16",
        }
    models = {}
    for name, extra in learners.items():
        models[name] = FRPO(
            "MlpPolicy",
            env_id,
            learning_starts=1000,
            buffer_size=2000,
            seed=0,
            device=device,
            policy_kwargs={"net_arch": list(net)},
            **extra,
        )
        models[name].learn(1001)
    times: dict[str, list[float]] = {name: [] for name in models}
    for _ in range(rounds):
        for name, model in models.items():
            start = time.perf_counter()
            model.train(n, 256)
            times[name].append((time.perf_counter() - start) / n * 1000)
    return times


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", default="Hopper-v5")
    parser.add_argument("--steps", type=int, default=2000, help="timed env steps per algorithm and round")
    parser.add_argument("--learning-starts", type=int, default=1000)
    parser.add_argument("--batch-size", type=int, default=256)
    parser.add_argument("--net", type=int, nargs="+", default=[256, 256])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument(
        "--algos",
        nargs="+",
        default=[
            "frpo",
            "frpo+compile",
            "frpo+policy",
            "frpo+policy+bf16",
            "frpo+policy+compile+bf16",
            "sac",
            "td3",
            "sbx-sac",
            "sbx-td3",
        ],
        choices=[*FRPO_VARIANTS, *BASELINES],
        help="frpo+compile is FRPO(compile_update=True), +bf16 precision='bf16', +policy "
        "policy_step='per_state'; sbx-* are SBX's JAX learners (skipped without sbx-rl). The default: both modes "
        "(the per-state step as recommended, bf16, and compiled), SB3's SAC and TD3, SBX's SAC and TD3, in one run",
    )
    parser.add_argument(
        "--policy-samples",
        type=int,
        nargs="*",
        default=[],
        help="also time the policy-actions mode per gradient step with these n_policy_samples",
    )
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--threads", type=int, default=None, help="torch threads (default: torch's choice)")
    parser.add_argument("--gradient-steps", type=int, default=1)
    parser.add_argument(
        "--scaling",
        action="store_true",
        help="also time FRPO's update and the floor at batch 256/1024/4096 and gradient_steps 1/8",
    )
    parser.add_argument("--offline", action="store_true", help="also OfflineFRPO against d3rlpy IQL (gradient steps/s)")
    parser.add_argument("--offline-only", action="store_true", help="only OfflineFRPO against d3rlpy IQL")
    parser.add_argument("--offline-steps", type=int, default=1000)
    parser.add_argument("--data-dir", default="benchmarks/data")
    parser.add_argument("--memory", action="store_true", help="also run benchmarks/memory.py")
    parser.add_argument(
        "--profile",
        action="store_true",
        help="only: ms per gradient step of FRPO (fused and separate critics, compile_update), SAC and "
        "TD3 side by side, and torch.profiler's tables of FRPO's step, eager and compiled",
    )
    return parser


def print_profile(args: argparse.Namespace) -> None:
    """``--profile``: ms per gradient step side by side, and torch.profiler's tables of FRPO's step."""
    print(
        f"# {args.env}, net {args.net}, batch 256, device {args.device}, torch {th.__version__} "
        f"({th.get_num_threads()} threads)"
    )
    times = update_times(args.env, args.net, args.device)
    print("\n| learner | ms per gradient step (median) | rounds |")
    print("|---|---|---|")
    for name, values in times.items():
        print(f"| {name} | {statistics.median(values):.2f} | {', '.join(f'{v:.2f}' for v in values)} |")
    for compile_update in (False, True):
        print(f"\ntorch.profiler, FRPO(compile_update={compile_update}), 100 gradient steps:")
        print(profile_frpo(args.env, args.net, args.device, compile_update=compile_update))


def print_env_steps(args: argparse.Namespace) -> None:
    """Env steps per second of each learner, ``--repeats`` alternating rounds, and FRPO's ratios to the others."""
    print(
        f"# {args.env}, net {args.net}, batch {args.batch_size}, train_freq 1, gradient_steps {args.gradient_steps}, "
        f"{args.steps} timed steps after {args.learning_starts}, {args.repeats} rounds, device {args.device}, "
        f"torch {th.__version__} ({th.get_num_threads()} threads), {platform.processor() or platform.machine()}"
    )
    algos = [algo for algo in args.algos if learner_class(algo) is not None]
    results: dict[str, list[float]] = {algo: [] for algo in algos}
    for round_ in range(args.repeats):
        for algo in algos:
            sps = measure(
                algo,
                args.env,
                args.steps,
                args.learning_starts,
                args.batch_size,
                args.net,
                round_,
                args.device,
                args.gradient_steps,
            )
            results[algo].append(sps)
            print(f"round {round_}: {algo:5s} {sps:7.1f} env steps/s", flush=True)

    med = {algo: statistics.median(v) for algo, v in results.items()}
    print("\n| algorithm | env steps/s (median) | rounds |")
    print("|---|---|---|")
    for algo, value in med.items():
        print(f"| {algo} | {value:.1f} | {', '.join(f'{v:.1f}' for v in results[algo])} |")
    print()
    labels = {"frpo": "FRPO", "frpo+compile": "FRPO(compile_update=True)"}
    for frpo in (a for a in med if a in FRPO_VARIANTS):
        label = labels.get(frpo, frpo)
        print(", ".join(f"{label}/{other.upper()} = {med[frpo] / med[other]:.2f}" for other in BASELINES if other in med))


def print_per_state_costs(args: argparse.Namespace) -> None:
    """``--policy-samples``: ms per gradient step of the per-state step at each N, against the replay step."""
    times = per_state_step_costs(args.env, args.net, args.device, args.policy_samples)
    print("\n| FRPO gradient step | ms (median) | / replay mode | rounds |")
    print("|---|---|---|---|")
    replay = statistics.median(times["replay"])
    for name, values in times.items():
        print(
            f"| {name} | {statistics.median(values):.2f} | {statistics.median(values) / replay:.2f} | "
            f"{', '.join(f'{v:.2f}' for v in values)} |",
            flush=True,
        )


def print_update_scaling(args: argparse.Namespace) -> None:
    """FRPO's update against the plain-torch floor (at three batch sizes and two gradient_steps with ``--scaling``)."""
    import gymnasium as gym

    probe = gym.make(args.env)
    obs_dim, act_dim = probe.observation_space.shape[0], probe.action_space.shape[0]
    batches = [256, 1024, 4096] if args.scaling else [args.batch_size]
    print("\n| batch | FRPO update (ms) | plain-torch floor (ms) | FRPO/floor |")
    print("|---|---|---|---|")
    for batch in batches:
        frpo_ms = frpo_update_ms(args.env, batch, args.net, args.device)
        floor_ms = floor_update_ms(obs_dim, act_dim, batch, args.net, args.device)
        print(f"| {batch} | {frpo_ms:.2f} | {floor_ms:.2f} | {frpo_ms / floor_ms:.2f} |", flush=True)
    if args.scaling:
        print("\n| gradient_steps per train call | FRPO ms per gradient step (batch 256) |")
        print("|---|---|")
        for gradient_steps in (1, 8):
            ms = frpo_update_ms(args.env, 256, args.net, args.device, n=240, gradient_steps=gradient_steps)
            print(f"| {gradient_steps} | {ms:.2f} |", flush=True)


def print_offline(args: argparse.Namespace) -> None:
    """``--offline``: OfflineFRPO's gradient steps per second against d3rlpy's IQL."""
    rates = offline_rates(args.env, args.offline_steps, args.repeats, args.device, args.data_dir)
    med = {name: statistics.median(v) for name, v in rates.items()}
    print("\n| learner | gradient steps/s (median) | rounds |")
    print("|---|---|---|")
    for name, value in med.items():
        print(f"| {name} | {value:.1f} | {', '.join(f'{v:.1f}' for v in rates[name])} |")
    for name in (n for n in med if n.startswith("OfflineFRPO")):
        print(f"{name}/d3rlpy IQL = {med[name] / med['d3rlpy IQL']:.2f}")


def main() -> None:
    args = build_parser().parse_args()
    if args.threads:
        th.set_num_threads(args.threads)
        if args.threads == 1:  # JAX (SBX): one XLA CPU thread as well
            os.environ.setdefault("XLA_FLAGS", "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1")
    if args.profile:
        print_profile(args)
        return
    if args.offline_only:
        print_offline(args)
        return
    print_env_steps(args)
    if args.policy_samples:
        print_per_state_costs(args)
    print_update_scaling(args)
    if args.offline:
        print_offline(args)
    if args.memory:
        import subprocess
        import sys

        from benchmarks._common import package_env

        print(flush=True)
        subprocess.run([sys.executable, "-m", "benchmarks.memory"], check=True, env=package_env())


if __name__ == "__main__":
    main()
