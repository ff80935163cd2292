"""A scripted swing-up controller for Pendulum-v1 (about -150 per episode; a random policy gets about -1200).

A real policy for making test datasets of known quality: pump energy until the pendulum is near the top, then hold it
there with a PD law. Observations are (cos θ, sin θ, θ̇), torque limits ±2.
"""

import numpy as np


def swing_up(obs: np.ndarray) -> np.ndarray:
    cos_t, sin_t, vel = obs
    angle = np.arctan2(sin_t, cos_t)
    if cos_t > 0.85:
        torque = -10.0 * angle - 2.0 * vel
    else:
        energy = 0.5 * vel**2 + 10.0 * (cos_t - 1.0)  # 0 when upright and at rest
        torque = 2.0 * np.sign(vel) if energy < 0 else -0.5 * vel
    return np.array([np.clip(torque, -2.0, 2.0)], dtype=np.float32)
