"""
The paper's mode (``policy_step="replay"``) stays bit for bit what a reference commit computes: the same short
trainings (Pendulum-v1, three divergences, both buffer layouts) run in a git worktree of ``--against`` and in this
tree, and every parameter, λ and the advantage scale must be identical (``torch.equal``), not just close.

    python -m benchmarks.replay_identity --against 2892970

(2892970 is the last commit before the step's redesign into objects: this script proves the redesign and the modes added
after it left Algorithm 1's arithmetic alone.) ``--policy-actions policy`` runs the same check on the per-state step
(Pendulum-v1 and CartPole-v1, its τ dual and σ trust region on), against a commit that has that step:

    python -m benchmarks.replay_identity --policy-actions policy --against c1c91c3
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile

RUN = r"""
import inspect, sys, torch as th
th.set_num_threads(1)
from sb3_frpo import FRPO
# the replay step, named where FRPO has a choice of steps (its default is the per-state one; the reference commits
# before the per-state step have no such argument and train only Algorithm 1), as that commit names it
parameters = inspect.signature(FRPO.__init__).parameters
name = "policy_step" if "policy_step" in parameters else "policy_actions" if "policy_actions" in parameters else None
step = {name: "replay"} if name else {}
states = {}
for divergence in ("pearson", "neyman", "kl"):
    for memory in (False, True):
        model = FRPO("MlpPolicy", "Pendulum-v1", divergence=divergence, learning_starts=100, buffer_size=3000, seed=0,
                     optimize_memory_usage=memory, policy_kwargs=dict(net_arch=[64, 64]), **step)
        model.learn(600)
        state = {k: v.clone() for k, v in model.policy.state_dict().items()}
        state["lambda"] = model.lambda_controller.lambda_.clone()
        state["adv_running_var"] = model.adv_running_var.clone()
        states[f"{divergence}, optimize_memory_usage={memory}"] = state
th.save(states, sys.argv[1])
"""

RUN_POLICY = r"""
import inspect, sys, torch as th
th.set_num_threads(1)
from sb3_frpo import FRPO
# the per-state step with its τ dual and σ trust region, as the commit names them (flat in earlier versions)
flat = "n_policy_samples" in inspect.signature(FRPO.__init__).parameters
def step(**kwargs):
    return dict(policy_actions="policy", **kwargs) if flat else dict(policy_step="per_state", policy_step_kwargs=kwargs)
states = {}
for env_id, extra in (("Pendulum-v1", dict(target_divergence=0.05, std_trust_region=0.01)), ("CartPole-v1", {})):
    for divergence in ("pearson", "kl"):
        model = FRPO("MlpPolicy", env_id, divergence=divergence, learning_starts=100, buffer_size=3000, seed=0,
                     policy_kwargs=dict(net_arch=[64, 64]), **step(**extra))
        model.learn(600)
        state = {k: v.clone() for k, v in model.policy.state_dict().items()}
        for name in ("adv_running_var", "log_temperature", "log_std_reference", "log_std_multiplier"):
            state[name] = getattr(model, name).clone()
        states[f"{env_id}, {divergence}, per-state"] = state
th.save(states, sys.argv[1])
"""


def train(tree: str, out: str, script: str = RUN) -> None:
    env = dict(os.environ, PYTHONPATH=tree, OMP_NUM_THREADS="1")
    subprocess.run([sys.executable, "-c", script, out], cwd=tree, env=env, check=True, capture_output=True, text=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--against", default="2892970", help="the reference commit")
    parser.add_argument("--policy-actions", default="replay", choices=["replay", "policy"], help="the step to check")
    args = parser.parse_args()
    import torch as th

    root = subprocess.run(["git", "rev-parse", "--show-toplevel"], capture_output=True, text=True, check=True).stdout.strip()
    with tempfile.TemporaryDirectory() as tmp:
        reference = os.path.join(tmp, "reference")
        subprocess.run(
            ["git", "worktree", "add", "--detach", reference, args.against], cwd=root, check=True, capture_output=True
        )
        try:
            script = RUN if args.policy_actions == "replay" else RUN_POLICY
            train(reference, os.path.join(tmp, "reference.pt"), script)
            train(root, os.path.join(tmp, "here.pt"), script)
        finally:
            subprocess.run(["git", "worktree", "remove", "--force", reference], cwd=root, check=False, capture_output=True)
        before, after = th.load(os.path.join(tmp, "reference.pt")), th.load(os.path.join(tmp, "here.pt"))
    different = []
    for run, state in before.items():
        names = sorted(set(state) | set(after[run]))
        bad = [n for n in names if n not in state or n not in after[run] or not th.equal(state[n], after[run][n])]
        print(f"{run}: {len(names)} tensors, {'identical' if not bad else 'DIFFERENT: ' + ', '.join(bad)}")
        different += bad
    if different:
        sys.exit(1)


if __name__ == "__main__":
    main()
