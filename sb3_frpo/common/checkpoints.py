"""
Crash-safe checkpoints: the model, its replay buffer and VecNormalize statistics, each written to a temporary file
and moved into place only once complete, so a crash while saving leaves the previous checkpoint readable.
"""

from __future__ import annotations

import json
import os
import pickle
from typing import Any

from stable_baselines3.common.callbacks import BaseCallback

__all__ = ["ResumableCheckpointCallback", "atomic_write", "latest_checkpoint"]

MODEL_FILE = "model.zip"
BUFFER_FILE = "replay_buffer.pkl"
VECNORMALIZE_FILE = "vecnormalize.pkl"
STATE_FILE = "checkpoint.json"


def atomic_write(path: str, write: Any) -> None:
    """Call ``write(file_object)`` on ``path + '.tmp'``, flush it to disk, then rename it over ``path``."""
    tmp = path + ".tmp"
    with open(tmp, "wb") as f:
        write(f)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


class ResumableCheckpointCallback(BaseCallback):
    """
    Every ``save_freq`` calls, write the model (``model.zip``), its replay buffer and VecNormalize statistics to
    ``save_path`` atomically, then ``checkpoint.json`` naming the step; :func:`latest_checkpoint` reads it back.

    :param save_freq: save every this many calls (env steps per env for FRPO, gradient steps for OfflineFRPO)
    :param save_path: directory of the checkpoint (one checkpoint, replaced each time)
    :param save_replay_buffer: also save the replay buffer (needed to resume online training where it stopped)
    :param verbose: 1 to print each save
    """

    def __init__(self, save_freq: int, save_path: str, save_replay_buffer: bool = True, verbose: int = 0):
        super().__init__(verbose)
        if save_freq < 1:
            raise ValueError(f"save_freq must be a positive integer, got {save_freq!r}")
        self.save_freq = save_freq
        self.save_path = save_path
        self.save_replay_buffer = save_replay_buffer

    def _init_callback(self) -> None:
        os.makedirs(self.save_path, exist_ok=True)

    def save_now(self) -> None:
        """Write a checkpoint of the current state."""
        model = self.model
        atomic_write(os.path.join(self.save_path, MODEL_FILE), model.save)
        buffer = getattr(model, "replay_buffer", None)
        if self.save_replay_buffer and buffer is not None:
            atomic_write(
                os.path.join(self.save_path, BUFFER_FILE),
                lambda f: pickle.dump(buffer, f, protocol=pickle.HIGHEST_PROTOCOL),
            )
        vec_normalize = model.get_vec_normalize_env()
        if vec_normalize is not None:
            atomic_write(os.path.join(self.save_path, VECNORMALIZE_FILE), lambda f: pickle.dump(vec_normalize, f))
        state = {"num_timesteps": int(model.num_timesteps), "n_updates": int(getattr(model, "_n_updates", 0))}
        atomic_write(os.path.join(self.save_path, STATE_FILE), lambda f: f.write(json.dumps(state).encode()))
        if self.verbose:
            print(f"checkpoint at {model.num_timesteps} steps in {self.save_path}")

    def _on_step(self) -> bool:
        if self.n_calls % self.save_freq == 0:
            self.save_now()
        return True


def latest_checkpoint(save_path: str) -> dict[str, Any] | None:
    """
    The checkpoint in ``save_path``: ``{"model": path, "replay_buffer": path or None, "vecnormalize": path or None,
    "num_timesteps": int, "n_updates": int}``, or ``None`` when there is none.
    """
    state_path = os.path.join(save_path, STATE_FILE)
    if not os.path.exists(state_path):
        return None
    with open(state_path) as f:
        state = json.load(f)
    files = {
        "model": os.path.join(save_path, MODEL_FILE),
        "replay_buffer": os.path.join(save_path, BUFFER_FILE),
        "vecnormalize": os.path.join(save_path, VECNORMALIZE_FILE),
    }
    if not os.path.exists(files["model"]):
        return None
    return {**state, **{k: (v if os.path.exists(v) else None) for k, v in files.items()}, "model": files["model"]}
