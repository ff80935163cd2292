"""
Where the per-state step's time goes: timers around each stage of one env step and one gradient step of
``FRPO(policy_step="per_state")`` (the same calls ``train()`` makes, one at a time), beside a plain-torch floor of the
same gradient step (the same products in one straight function, no SB3 or FRPO code) and the paper mode's step.

Stages (median ms over ``--repeats``, after ``--warmup``): the env step and SB3's action selection, the replay
sample, the critics' bootstrap value (P4), the actor's N candidate actions, the target critics on the B·N candidates,
the advantages and their scale (P1), the λ(s) solve (P2; KL's and Pearson's closed forms, else ``PER_STATE_ITERATIONS``
bisection halvings on (B, N)), the
actor loss (P3), the critic forward and loss (Eq. 34), backward, the optimizer step, the Polyak update.

Run it alone on the machine, one thread:

    python -m benchmarks.profile_per_state --env Hopper-v5 --samples 8 --repeats 200 --threads 1
    python -m benchmarks.profile_per_state --env Hopper-v5 --samples 8 --repeats 200 --threads 1 --precision bf16
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections import defaultdict
from collections.abc import Callable
from typing import Any

import torch as th

from sb3_frpo import FRPO
from sb3_frpo.common.objectives import (
    PER_STATE_ITERATIONS,
    candidate_advantages,
    critic_loss,
    per_state_actor_loss,
    per_state_weights,
    q_target,
    scale_advantages,
)


class Timer:
    """Wall-clock milliseconds of named stages, collected over repetitions."""

    def __init__(self) -> None:
        self.ms: dict[str, list[float]] = defaultdict(list)

    def __call__(self, name: str, fn: Callable[[], Any]) -> Any:
        start = time.perf_counter()
        out = fn()
        self.ms[name].append((time.perf_counter() - start) * 1e3)
        return out


def solver_name(model: FRPO) -> str:
    """How :func:`per_state_weights` solves λ(s) for the model's divergence (N samples, the cap not binding)."""
    alpha = getattr(model.divergence, "alpha", None)
    cap_can_bind = model.max_weight is not None and model.n_policy_samples > model.max_weight
    if alpha in (1.0, 2.0) and not cap_can_bind:
        return "closed form"
    return f"{PER_STATE_ITERATIONS} halvings"


def profile_frpo_step(model: FRPO, timer: Timer, batch_size: int) -> None:
    """One gradient step of the per-state step, stage by stage (the arithmetic of ``FRPOBase.train``)."""
    step = model.policy_step
    dtype = model._autocast_dtype
    mixed = th.autocast(model.device.type, dtype=dtype or th.float32, enabled=dtype is not None)
    data = timer("replay sample", lambda: model.replay_buffer.sample(batch_size))
    state = model._get_step_state()
    with mixed:
        targets = timer("bootstrap value (P4)", lambda: step.targets(model, data))
        obs = data.observations
        cands = timer("candidates (N samples)", lambda: model.actor.candidates(obs, model.n_policy_samples))
        with th.no_grad():
            q = timer("target critics on B·N", lambda: model.critic_target.candidate_q_values(obs, cands).min(dim=-1).values)
            scaled = timer(
                "advantages + scale (P1)",
                lambda: scale_advantages(
                    candidate_advantages(q, cands.probs),
                    model.advantage_normalization,
                    state["adv_running_var"],
                    state["adv_update_count"],
                )[0],
            )

            def solve(closed_form: bool = True) -> Any:
                return per_state_weights(
                    scaled,
                    model.divergence,
                    th.exp(state["log_temperature"]),
                    model.clip_margin,
                    probs=cands.probs,
                    max_weight=model.max_weight,
                    closed_form=closed_form,
                )

            weights = timer(f"λ(s) solve (P2, {solver_name(model)})", solve)
            if solver_name(model) == "closed form":  # beside it, what the bisection costs on the same advantages
                timer(f"  λ(s) by bisection instead ({PER_STATE_ITERATIONS} halvings)", lambda: solve(closed_form=False))
        actor_loss = timer("actor loss (P3)", lambda: per_state_actor_loss(cands.log_prob, weights.weights, cands.probs))
        critic = timer(
            "critic forward + loss (Eq. 34)",
            lambda: critic_loss(
                model.critic.q_values(obs, data.actions), q_target(data.rewards, data.dones, targets.next_values, model.gamma)
            ),
        )
    model.policy.optimizer.zero_grad(set_to_none=True)
    timer("backward", lambda: (actor_loss + critic).backward())
    timer("optimizer step", model.policy.optimizer.step)
    with th.no_grad():
        timer("Polyak", lambda: th._foreach_lerp_(model._target_params, model._online_params, model.tau))


def floor_step(obs_dim: int, act_dim: int, batch: int, n: int, net: list[int], bf16: bool = False) -> Callable[[], None]:
    """
    The same products in plain torch: twin critics on the batch and on B·N sampled actions, the actor, an Adam step
    (``bf16``: the forward passes under bfloat16 autocast, as ``precision="bf16"``).
    """
    from torch import nn

    def mlp(i: int, o: int) -> nn.Sequential:
        layers: list[nn.Module] = []
        for size in net:
            layers += [nn.Linear(i, size), nn.ReLU()]
            i = size
        return nn.Sequential(*layers, nn.Linear(i, o))

    critics, targets, actor = (
        [mlp(obs_dim + act_dim, 1) for _ in range(2)],
        [mlp(obs_dim + act_dim, 1) for _ in range(2)],
        mlp(obs_dim, act_dim),
    )
    log_std = nn.Parameter(th.zeros(act_dim))
    params = [p for m in (*critics, actor) for p in m.parameters()] + [log_std]
    opt = th.optim.Adam(params, lr=3e-4)
    obs, act, rew = th.randn(batch, obs_dim), th.rand(batch, act_dim) * 2 - 1, th.randn(batch, 1)

    def step() -> None:
        with th.autocast("cpu", dtype=th.bfloat16, enabled=bf16):
            forward_and_step()

    def forward_and_step() -> None:
        mean = th.tanh(actor(obs))
        with th.no_grad():
            sampled = mean.unsqueeze(1) + th.exp(log_std) * th.randn(batch, n, act_dim)
            x = th.cat([obs.repeat_interleave(n, 0), sampled.reshape(batch * n, -1).clamp(-1, 1)], 1)
            q = th.minimum(*(t(x) for t in targets)).reshape(batch, n)
            w = th.softmax(q - q.mean(1, keepdim=True), dim=1) * n  # a closed-form weight of the same shape
            nxt = th.minimum(*(t(th.cat([obs, mean], 1)) for t in targets))
        log_prob = (-0.5 * ((sampled - mean.unsqueeze(1)) / th.exp(log_std)) ** 2 - log_std).sum(-1)
        actor_loss = -(w * log_prob).mean()
        qs = [c(th.cat([obs, act], 1)) for c in critics]
        y = rew + 0.99 * nxt
        loss = actor_loss + sum(((qi - y) ** 2).mean() for qi in qs)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        with th.no_grad():
            for c, t in zip(critics, targets, strict=True):
                th._foreach_lerp_(list(t.parameters()), list(c.parameters()), 0.005)

    return step


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", default="Hopper-v5")
    parser.add_argument("--samples", type=int, default=8)
    parser.add_argument("--batch-size", type=int, default=256)
    parser.add_argument("--net", type=int, nargs="+", default=[256, 256])
    parser.add_argument("--repeats", type=int, default=200)
    parser.add_argument("--warmup", type=int, default=20)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--precision", default="float32")
    args = parser.parse_args()
    th.set_num_threads(args.threads)
    model = FRPO(
        "MlpPolicy",
        args.env,
        policy_step="per_state",
        policy_step_kwargs=dict(n_samples=args.samples),
        learning_starts=2000,
        batch_size=args.batch_size,
        precision=args.precision,
        policy_kwargs=dict(net_arch=args.net),
        seed=0,
    )
    model.learn(2000 + args.warmup)  # a buffer to sample from; the first gradient steps
    env, timer = model.get_env(), Timer()
    obs = env.reset()
    for i in range(args.warmup + args.repeats):
        if i == args.warmup:
            timer.ms.clear()
        action, _ = timer("SB3 action selection", lambda o=obs: model.predict(o, deterministic=False))
        obs = timer("env step", lambda a=action: env.step(a))[0]
        timer("gradient step, whole (train())", lambda: model.train(gradient_steps=1, batch_size=args.batch_size))
        profile_frpo_step(model, timer, args.batch_size)
    paper = FRPO(
        "MlpPolicy",
        args.env,
        policy_step="replay",  # Algorithm 1
        learning_starts=2000,
        batch_size=args.batch_size,
        precision=args.precision,
        policy_kwargs=dict(net_arch=args.net),
        seed=0,
    )
    paper.learn(2000 + args.warmup)
    space = model.observation_space.shape[0], model.action_space.shape[0]
    floor = floor_step(space[0], space[1], args.batch_size, args.samples, args.net, model._autocast_dtype is not None)
    for i in range(args.warmup + args.repeats):
        (timer if i >= args.warmup else Timer())(
            "paper mode, gradient step (train())", lambda: paper.train(gradient_steps=1, batch_size=args.batch_size)
        )
        (timer if i >= args.warmup else Timer())("plain-torch floor, gradient step", floor)
    print(
        f"{args.env}, N = {args.samples}, batch {args.batch_size}, net {args.net}, {args.precision}, "
        f"{th.get_num_threads()} thread(s), torch {th.__version__}, {args.repeats} repeats after {args.warmup}\n"
    )
    print("| stage | ms (median) | ms (mean) |\n|---|---|---|")
    for name, values in timer.ms.items():
        print(f"| {name} | {statistics.median(values):.3f} | {statistics.fmean(values):.3f} |")


if __name__ == "__main__":
    main()
