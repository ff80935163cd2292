"""
Offline dataset tools: load and convert D4RL-style HDF5/NPZ files, Minari datasets and SB3 replay buffers; collect
datasets with D4RL's recipes; normalized scores. Command line: ``python -m sb3_frpo.datasets --help``.
"""

from sb3_frpo.datasets.collect import collect, load_policy, medium_expert, medium_replay
from sb3_frpo.datasets.core import REQUIRED_KEYS, Dataset, DatasetError
from sb3_frpo.datasets.formats import (
    from_minari,
    from_replay_buffer,
    load_dataset,
    save_dataset,
    save_hdf5,
    save_minari,
    save_npz,
    to_replay_buffer,
)
from sb3_frpo.datasets.scores import (
    D4RL_REFERENCE_SCORES,
    evaluate_normalized,
    get_reference_scores,
    normalized_score,
    reference_scores,
    register_reference_scores,
)

__all__ = [
    "D4RL_REFERENCE_SCORES",
    "REQUIRED_KEYS",
    "Dataset",
    "DatasetError",
    "collect",
    "evaluate_normalized",
    "from_minari",
    "from_replay_buffer",
    "get_reference_scores",
    "load_dataset",
    "load_policy",
    "medium_expert",
    "medium_replay",
    "normalized_score",
    "reference_scores",
    "register_reference_scores",
    "save_dataset",
    "save_hdf5",
    "save_minari",
    "save_npz",
    "to_replay_buffer",
]
