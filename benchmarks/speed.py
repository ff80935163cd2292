"""
The paper mode's speed on AWR's recipe: env steps per second of ``FRPO("MlpPolicy", env, divergence="pearson",
**AWR_RECIPE)`` on its fast path and on its plain path (``model.fast_data_loop = False``: the joint losses with the
other networks' gradients dropped, SB3's sampling), beside SB3's SAC and SBX's SAC with their defaults, FRPO's
per-state step with its defaults, and the floor: a plain loop of the recipe's iteration (2048 env steps of the raw
MuJoCo env with the actor's forward, 200 critic and 1000 actor steps of the same matrix products and SGD updates,
gradients by hand) with no framework around it. One process, one thread, the learners in alternating rounds (each
built and warmed up once: its first iteration is not timed), the median over rounds:

    python -m benchmarks.speed --env Hopper-v5 --rounds 3
    python -m benchmarks.speed --env Hopper-v5 --profile     # where the fast path's time goes

Gradient steps per second are the env steps' rate times the learner's gradient steps per env step (the recipe:
1200 per 2048). docs/performance.md keeps the figures with the command and commit that produced them.
"""

from __future__ import annotations

import argparse
import itertools
import statistics
import time
from collections.abc import Callable

import gymnasium as gym
import numpy as np
import torch as th

from sb3_frpo import AWR_RECIPE, FRPO
from sb3_frpo.common.fused import relu_mlp_backward, relu_mlp_forward, sgd_momentum_

#: gradient steps per env step of each learner
GRADIENT_STEPS_PER_ENV_STEP = {"recipe (fast path)": 1200 / 2048, "recipe (plain path)": 1200 / 2048}


def _learner(name: str, env_id: str, seed: int) -> tuple[object, int]:
    """A learner warmed up past its first gradient steps, and the env steps of one timed round."""
    if name.startswith("recipe"):
        model = FRPO("MlpPolicy", env_id, divergence="pearson", seed=seed, **AWR_RECIPE)
        model.fast_data_loop = name == "recipe (fast path)"
        model.learn(2048)
        return model, 4096
    if name == "per-state step (FRPO's defaults)":
        model = FRPO("MlpPolicy", env_id, seed=seed)
        model.learn(200)
        return model, 300
    if name == "SAC (SB3)":
        from stable_baselines3 import SAC

        model = SAC("MlpPolicy", env_id, seed=seed)
        model.learn(200)
        return model, 300
    from sbx import SAC as SBXSAC

    model = SBXSAC("MlpPolicy", env_id, seed=seed)
    model.learn(200)
    return model, 300


def _rate(model: object, steps: int) -> float:
    start = time.perf_counter()
    model.learn(steps, reset_num_timesteps=False)  # type: ignore[attr-defined]
    return steps / (time.perf_counter() - start)


def floor_rate(env_id: str, seed: int = 0, iterations: int = 2) -> float:
    """
    The floor, in env steps per second: the recipe's iteration as plain tensor arithmetic — 2048 steps of the raw
    MuJoCo env (no wrappers) acting with the actor's forward, then 200 critic steps (twin Q and V forward and
    backward, SGD with momentum, the Polyak update) and 1000 actor steps (the target critics' and V's forward, the
    weights, the actor's forward and backward, SGD) on batches drawn from tensors, gradients by hand.
    """
    th.manual_seed(seed)
    env = gym.make(env_id).unwrapped
    obs_dim, act_dim = env.observation_space.shape[0], env.action_space.shape[0]

    def mlp(n_in: int, n_out: int) -> list[tuple[th.Tensor, th.Tensor]]:
        sizes = [n_in, 128, 64, n_out]
        return [(th.randn(b, a) / a**0.5, th.zeros(b)) for a, b in itertools.pairwise(sizes)]

    actor, value, value_target = mlp(obs_dim, act_dim), mlp(obs_dim, 1), mlp(obs_dim, 1)
    critics = [mlp(obs_dim + act_dim, 1) for _ in range(2)]
    targets = [mlp(obs_dim + act_dim, 1) for _ in range(2)]

    def flat(nets: list[list[tuple[th.Tensor, th.Tensor]]]) -> list[th.Tensor]:
        return [p for net in nets for layer in net for p in layer]

    online, target = flat([value, *critics]), flat([value_target, *targets])
    actor_buffers: list[th.Tensor | None] = [None] * len(flat([actor]))
    critic_buffers: list[th.Tensor | None] = [None] * len(online)
    rows = 50_000
    observations, actions = th.randn(rows, obs_dim), th.rand(rows, act_dim) * 2 - 1
    next_observations, rewards, returns = th.randn(rows, obs_dim), th.randn(rows, 1), th.randn(rows, 1)
    generator = th.Generator().manual_seed(seed)

    def critic_step() -> None:
        nonlocal critic_buffers
        i = th.randint(0, rows, (256,), generator=generator)
        obs, act = observations[i], actions[i]
        x = th.cat([obs, act], 1)
        y = rewards[i] + 0.99 * relu_mlp_forward(next_observations[i], value_target)[0]
        grads = []
        for net, target_value in ((value, returns[i]), *((q, y) for q in critics)):
            out, inputs = relu_mlp_forward(obs if net is value else x, net)
            grads += [g for layer in relu_mlp_backward((out - target_value) / 256, inputs, net) for g in layer]
        critic_buffers = sgd_momentum_(online, grads, critic_buffers, 1e-2, 0.9)  # type: ignore[assignment]
        th._foreach_lerp_(target, online, 0.005)

    def actor_step() -> None:
        nonlocal actor_buffers
        i = th.randint(0, rows, (256,), generator=generator)
        obs, act = observations[i], actions[i]
        x = th.cat([obs, act], 1)
        q = th.minimum(relu_mlp_forward(x, targets[0])[0], relu_mlp_forward(x, targets[1])[0])
        weights = (q - relu_mlp_forward(obs, value)[0] + 1.0).clamp(0.0, 20.0)
        mean, inputs = relu_mlp_forward(obs, actor)
        grad_mean = weights * (mean - act) / (0.16 * 256)
        grads = [g for layer in relu_mlp_backward(grad_mean, inputs, actor) for g in layer]
        actor_buffers = sgd_momentum_(flat([actor]), grads, actor_buffers, 1e-4, 0.9)  # type: ignore[assignment]
        th._foreach_lerp_(target, online, 0.005)

    def iteration() -> None:
        obs, _ = env.reset(seed=seed)
        for _ in range(2048):
            mean = relu_mlp_forward(th.as_tensor(obs, dtype=th.float32).unsqueeze(0), actor)[0]
            obs, _, terminated, truncated, _ = env.step(np.clip(mean[0].numpy() + 0.4 * np.random.randn(act_dim), -1, 1))
            if terminated or truncated:
                obs, _ = env.reset()
        for _ in range(200):
            critic_step()
        for _ in range(1000):
            actor_step()

    with th.no_grad():
        iteration()  # warm-up
        start = time.perf_counter()
        for _ in range(iterations):
            iteration()
    return 2048 * iterations / (time.perf_counter() - start)


def _ms(fn: Callable[[], object], n: int) -> float:
    for _ in range(max(n // 10, 5)):
        fn()
    start = time.perf_counter()
    for _ in range(n):
        fn()
    return (time.perf_counter() - start) / n * 1e3


def profile(env_id: str, seed: int = 1) -> list[tuple[str, float, float]]:
    """
    Where the fast path's time goes: (stage, ms per call, calls per 2048 env steps), each stage timed alone on a
    model warmed up for two iterations — the rollout's action and env step, the critic phase's step, the actor
    phase's step and its parts (the target critics' forward, the weights and λ, the hand-written actor update, the
    statistics), and the mini-batch draw.
    """
    from sb3_frpo.common.buffers import buffer_tensors
    from sb3_frpo.common.fused import FusedActorUpdate

    model = FRPO("MlpPolicy", env_id, divergence="pearson", seed=seed, **AWR_RECIPE)
    model.learn(4096)
    model.policy.set_training_mode(True)
    rows: list[tuple[str, float, float]] = []
    rows.append(("critic phase: one gradient step", _ms(lambda: model._phase_steps("critic", 50, 256, None), 10) / 50, 200))
    rows.append(("actor phase: one gradient step", _ms(lambda: model._phase_steps("actor", 50, 256, None), 10) / 50, 1000))
    batches = buffer_tensors(model.replay_buffer)
    assert batches is not None
    generator = th.Generator().manual_seed(0)
    fused = FusedActorUpdate.for_model(model)
    assert fused is not None
    step = model.policy_step
    i = batches.draw(256, generator)
    obs, act = batches.fields["observations"][i], batches.fields["actions"][i]  # type: ignore[index]
    with th.no_grad():
        values = model.value_net(obs)  # type: ignore[misc]
        q = model.critic_target.q_values(obs, act)
    features, state = fused.features(obs), model._get_step_state()
    _, weights, _ = step.weights(model, q, values, state)  # type: ignore[attr-defined]
    stats, _ = step.fused_actor_step(model, fused, obs, features, act, values, None, state)  # type: ignore[attr-defined]

    def target_q() -> None:
        with th.no_grad():
            model.critic_target.q_values(obs, act)

    rows += [
        ("  of which the target critics' forward", _ms(target_q, 300), 1000),
        ("  of which the weights and λ (Eq. 22, 31)", _ms(lambda: step.weights(model, q, values, state), 300), 1000),  # type: ignore[attr-defined]
        ("  of which the actor's update by hand", _ms(lambda: fused.step(features, act, weights.weights, 10.0), 300), 1000),
        ("  of which the statistics", _ms(lambda: model._train_stats.add(**stats), 300), 1000),
        (
            "  of which the mini-batch draw and gather",
            _ms(lambda: batches.fields["observations"][batches.draw(256, generator)], 300),
            1000,
        ),  # type: ignore[index]
    ]
    env = model.env
    assert env is not None
    last = env.reset()
    action, _ = model.predict(last)
    rows.append(("rollout: predict (one state)", _ms(lambda: model.predict(last), 1000), 2048))
    rows.append(("rollout: the env's step (VecEnv, Monitor, MuJoCo)", _ms(lambda: env.step(action), 1000), 2048))
    return rows


LEARNERS = ("recipe (fast path)", "recipe (plain path)", "SAC (SB3)", "SAC (SBX)", "per-state step (FRPO's defaults)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", default="Hopper-v5")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--learners", nargs="+", default=list(LEARNERS), choices=LEARNERS)
    parser.add_argument("--profile", action="store_true", help="print where the fast path's time goes, and exit")
    args = parser.parse_args()
    th.set_num_threads(1)
    if args.profile:
        rows = profile(args.env, args.seed)
        print("| stage (one thread) | ms per call | calls per 2048 env steps | s per 2048 env steps |")
        print("|---|---|---|---|")
        for name, ms, calls in rows:
            print(f"| {name} | {ms:.3f} | {calls:.0f} | {ms * calls / 1e3:.2f} |")
        return
    built = {name: _learner(name, args.env, args.seed) for name in args.learners}
    rates: dict[str, list[float]] = {name: [] for name in args.learners}
    floors: list[float] = []
    measure: list[tuple[str, Callable[[], float]]] = [
        (name, lambda model=model, steps=steps: _rate(model, steps)) for name, (model, steps) in built.items()
    ]
    for _ in range(args.rounds):
        for name, run in measure:
            rates[name].append(run())
        floors.append(floor_rate(args.env, args.seed))
    sac = statistics.median(rates["SAC (SB3)"]) if "SAC (SB3)" in rates else float("nan")
    print(f"| learner ({args.env}, one thread, median of {args.rounds} rounds) | env steps/s | gradient steps/s | x SAC |")
    print("|---|---|---|---|")
    for name, values in [*rates.items(), ("floor (plain tensor loop, no framework)", floors)]:
        rate = statistics.median(values)
        per_step = GRADIENT_STEPS_PER_ENV_STEP.get(name, 1200 / 2048 if name.startswith("floor") else 1.0)
        print(f"| {name} | {rate:.1f} | {rate * per_step:.1f} | {rate / sac:.1f} |")


if __name__ == "__main__":
    main()
