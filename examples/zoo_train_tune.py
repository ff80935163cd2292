"""RL Zoo: train with the packaged hyperparameters, replay, and tune with two Optuna workers on one storage.

The same as the shell commands
    python -m sb3_frpo.zoo train --algo frpo --env Pendulum-v1 -f logs/
    python -m sb3_frpo.zoo enjoy --algo frpo --env Pendulum-v1 -f logs/ --no-render
    python -m sb3_frpo.zoo train --algo frpo --env Pendulum-v1 -optimize --n-trials 10 \\
        --storage logs/frpo_pendulum.log --study-name frpo-pendulum      # run it in several terminals
"""

import subprocess
import sys

steps = str(20_000)
run = [sys.executable, "-m", "sb3_frpo.zoo"]
subprocess.run(
    [
        *run,
        "train",
        "--algo",
        "frpo",
        "--env",
        "Pendulum-v1",
        "-f",
        "logs",
        "-n",
        steps,
        "--eval-freq",
        steps,
        "--eval-episodes",
        "1",
        "-params",
        "learning_starts:100",
    ],
    check=True,
)
subprocess.run([*run, "enjoy", "--algo", "frpo", "--env", "Pendulum-v1", "-f", "logs", "-n", "200", "--no-render"], check=True)
tune = [
    *run,
    "train",
    "--algo",
    "frpo",
    "--env",
    "Pendulum-v1",
    "-optimize",
    "--n-trials",
    "2",  # per worker, to show the shared study; a real search takes tens
    "--storage",
    "logs/frpo_pendulum.log",
    "--study-name",
    "frpo-pendulum",
    "-n",
    steps,
    "--n-evaluations",
    "1",
    "--eval-episodes",
    "1",
    "-f",
    "logs",
    "-params",
    "learning_starts:50",
]
workers = [subprocess.Popen([*tune, "--seed", str(seed)]) for seed in (1, 2)]
assert all(w.wait() == 0 for w in workers)
