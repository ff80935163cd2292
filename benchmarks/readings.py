"""
What a run measures beside its returns at each evaluation: the process's memory, FRPO's λ, C, σ and advantage scale,
the replay step's readings, the f-divergence between successive policies (the learning study's sanity rows).
"""

from __future__ import annotations

from typing import Any

from benchmarks.rows import DIAG_FIELDS, OFFLINE_DIAG_FIELDS

# --- one run ------------------------------------------------------------------------------------------------------


def resident_memory_mb() -> float:
    """The process's resident set size (VmRSS) in MiB."""
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return round(int(line.split()[1]) / 1024, 1)
    return float("nan")


def step_readings(model: Any, n: int = 1024) -> tuple[Any, dict[str, Any]] | None:
    """
    A fresh replay batch of up to ``n`` rows and what the policy step's ``diagnostics`` read on it (with AWR's
    advantage where the buffer holds it, ``ReplayStep(advantage="td_lambda")``), without moving λ, τ or the advantage
    scale; None while the buffer holds no more than a batch.
    """
    if model.replay_buffer.size() <= model.batch_size:
        return None
    data = model.replay_buffer.sample(min(n, model.replay_buffer.size()))
    td = getattr(data, "td_advantages", None)
    extra = {} if td is None else {"advantages": td}
    return data, model.policy_step.diagnostics(model, data.observations, data.actions, **extra)


def policy_std(model: Any) -> float | None:
    """The policy's mean σ (None for a policy without one: a categorical actor)."""
    return round(float(model.actor.get_std().detach().mean()), 4) if hasattr(model.actor, "get_std") else None


def frpo_diagnostics(model: Any, n: int = 1024) -> dict[str, Any]:
    """
    λ, C, the capped share, the mean weight, τ (:func:`step_readings`), σ and the advantage scale that FRPO's current
    state gives on a fresh replay batch, read without moving any state.
    """
    import torch as th

    readings = step_readings(model, n)
    if readings is None:
        return {}
    _, read = readings
    out: dict[str, Any] = {k: round(float(read[k]), 4) for k in DIAG_FIELDS if k in read}
    if policy_std(model) is not None:
        out["policy_std"] = policy_std(model)
    if model.advantage_normalization == "running_std":
        out["advantage_scale"] = round(float(th.sqrt(model.adv_running_var)), 4)
    return out


def replay_step_diagnostics(model: Any, n: int = 1024, n_actions: int = 8) -> dict[str, Any]:
    """
    The replay step's readings (:data:`STEP_DIAG_FIELDS`) on a fresh replay batch, read without moving any
    state: the correlation of the step's weights with ``G − V`` (rows whose episode has ended; a truncated one
    bootstraps from V, as the buffer's Eq. (33) does), the between-state share of its advantage (Eq. (32)'s
    ``min Q̂ − V``, or AWR's ``R^λ − V``; ``b(s) = E_{a~π}[min Q̂(s, a)] − V(s)`` over ``n_actions`` actions of the
    policy, as it acts), the share of the policy's mean actions and of the replay actions at the bounds. Empty for a
    step without V (the per-state step) or a buffer without returns.
    """
    import torch as th

    from sb3_frpo.common.diagnostics import between_state_share, correlation, share_at_bounds

    if getattr(model, "value_net", None) is None or model.replay_buffer.size() <= model.batch_size:
        return {}
    data = model.replay_buffer.sample(min(n, model.replay_buffer.size()))
    if getattr(data, "returns", None) is None:
        return {}
    obs, actions = data.observations, data.actions
    with th.no_grad():
        values = model.value_net(obs)
        q_targets = model.critic_target.q_values(obs, actions)
        td = getattr(data, "td_advantages", None)
        state = model.policy_step.get_state(model)
        baseline_for = getattr(model.policy_step, "baseline_for", None)  # the controls' b(s), where the step has them
        baseline = None if baseline_for is None else baseline_for(model, obs, values)
        _, weights, _ = model.policy_step.weights(model, q_targets, values, state, update=False, given=td, baseline=baseline)
        returns = data.returns.clone()
        if len(data.bootstrap_rows):
            rows = data.bootstrap_rows.long()
            returns[rows] += data.bootstrap_discounts * model.value_net(data.bootstrap_observations)
        known = data.returns_mask.flatten() > 0
        raw = (q_targets.min(dim=1, keepdim=True).values if td is None else data.td_returns) - values
        policy_q = th.stack(
            [model.critic_target.q_values(obs, model.actor(obs)).min(dim=1, keepdim=True).values for _ in range(n_actions)]
        ).mean(dim=0)
        mean_actions, _ = model.actor.mean_log_std(obs)
    out = {
        "weight_return_corr": correlation(weights.weights.flatten()[known], (returns - values).flatten()[known]),
        "between_state_share": between_state_share(raw, policy_q - values),
        "mean_action_at_bounds": share_at_bounds(mean_actions),
        "replay_action_at_bounds": share_at_bounds(actions),
        "within_state_return_corr": correlation(
            (raw - (policy_q - values)).flatten()[known], (returns - values).flatten()[known]
        ),
    }
    return {k: round(v, 4) for k, v in out.items()}


def policy_f_divergence(model: Any, old_actor: Any, obs: Any, n_samples: int = 16, seed: int = 0) -> float:
    """
    ``E_s E_{a~π_old}[f(π_new(a|s)/π_old(a|s))]``, the paper's D_f(π_new || π_old) (Eq. 9), by sampling ``n_samples``
    actions of the old policy per state (from a generator of its own, ``seed``: the run's generators do not move);
    for a categorical policy the exact sum over actions.
    """
    import torch as th

    with th.no_grad():
        if not hasattr(old_actor, "mean_log_std"):  # categorical: the exact sum over actions
            p_old = th.softmax(old_actor.logits(obs), dim=-1)
            ratio = th.softmax(model.actor.logits(obs), dim=-1) / p_old.clamp(min=1e-12)
            return float((p_old * model.divergence.f(ratio.clamp(1e-6, 1e6))).sum(-1).mean())  # Eq. (9)
        mean_old, log_std_old = old_actor.mean_log_std(obs)
        noise = th.randn((n_samples, *mean_old.shape), generator=th.Generator().manual_seed(seed)).to(mean_old)
        actions = mean_old.unsqueeze(0) + th.exp(log_std_old) * noise
        flat_obs = obs.repeat(n_samples, 1)
        flat_actions = actions.reshape(-1, actions.shape[-1])
        ratio = th.exp(model.actor.log_prob(flat_obs, flat_actions) - old_actor.log_prob(flat_obs, flat_actions))
        return float(model.divergence.f(ratio.clamp(1e-6, 1e6)).mean())  # Eq. (9)


class SanityReadings:
    """
    The learning curves' diagnostics (:data:`SANITY_FIELDS`) of an FRPO run at each evaluation: FRPO's state on a
    fresh replay batch (the policy step's ``diagnostics``: neither λ, τ nor the advantage scale moves) and the
    policy's f-divergence from its copy at the previous evaluation of this process.
    """

    def __init__(self) -> None:
        self.old_actor: Any = None

    def __call__(self, model: Any, step: int) -> dict[str, Any]:
        import copy

        readings = step_readings(model)
        if readings is None:
            return {}
        data, read = readings
        per_state = "weight_ess" in read  # the per-state step's effective sample size and τ (its dual variable)
        out: dict[str, Any] = {k: round(float(read[k]), 4) if per_state else "" for k in ("weight_ess", "temperature")}
        for k in ("lambda", "clip_ratio", "weight_capped_ratio", "weight_mean"):
            out[k] = round(float(read[k]), 4)
        old = self.old_actor
        out["policy_divergence"] = (
            round(policy_f_divergence(model, old, data.observations, seed=step), 6) if old is not None else float("nan")
        )
        self.old_actor = copy.deepcopy(model.actor)
        std = policy_std(model)
        out["policy_std"] = "" if std is None else std
        return out


class _Greedy:
    """A d3rlpy learner with SB3's ``predict``, for the evaluations."""

    def __init__(self, algo: Any):
        self.algo = algo

    def predict(self, obs: Any, deterministic: bool = True) -> tuple[Any, None]:
        import numpy as np

        return self.algo.predict(np.asarray(obs, dtype=np.float32)[None])[0], None


def offline_frpo_diagnostics(model: Any, n: int = 1024) -> dict[str, Any]:
    """λ, C, the capped share, the mean weight and τ on a fresh batch of the dataset, read without moving any state."""
    data = model.replay_buffer.sample(min(n, model.replay_buffer.size))
    td = getattr(data, "td_advantages", None)  # AWR's advantage (ReplayStep(advantage="td_lambda")): its weights
    extra = {} if td is None else {"advantages": td}
    read = model.policy_step.diagnostics(model, data.observations, data.actions, **extra)
    return {k: round(float(read[k]), 4) for k in OFFLINE_DIAG_FIELDS if k in read}
