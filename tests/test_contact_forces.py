"""benchmarks/contact_forces.py's pure parts: the observation's parts by name, and their normalized extremes."""

from __future__ import annotations

import numpy as np

from benchmarks.contact_forces import normalized_extremes, observation_groups


def test_humanoid_observation_parts_are_gymnasiums_structure_with_or_without_the_contact_forces():
    groups = observation_groups("Humanoid-v5")
    assert list(groups) == ["qpos", "qvel", "cinert", "cvel", "qfrc_actuator", "cfrc_ext"]
    assert groups["cfrc_ext"] == slice(270, 348) and groups["qpos"] == slice(0, 22)
    without = observation_groups("Humanoid-v5", {"include_cfrc_ext_in_observation": False})
    assert "cfrc_ext" not in without and max(part.stop for part in without.values()) == 270


def test_normalized_extremes_read_each_part_as_the_normalizer_scales_it():
    rng = np.random.default_rng(0)
    observations = rng.normal(size=(10_000, 3))
    observations[0, 2] = 5.0  # one contact-like spike in a part whose std is at the floor
    mean, std = np.zeros(3), np.array([1.0, 1.0, 0.01])
    read = normalized_extremes(observations, mean, std, {"smooth": slice(0, 2), "spiky": slice(2, 3)})
    assert read["smooth"]["at_floor"] == 0.0 and read["spiky"]["at_floor"] == 1.0
    assert read["smooth"]["max"] < 6.0 and read["smooth"]["over_10"] == 0.0
    assert read["spiky"]["max"] == 500.0 and read["spiky"]["over_10"] > 0.9  # N(0, 1) / 0.01: nearly all above 10
