import os

import pytest
import torch as th

os.environ.setdefault("MUJOCO_GL", "egl")

# The CI machine has 2 cores: keep torch to one thread per process so tests do not fight over them.
th.set_num_threads(1)

DIVERGENCE_NAMES = ["kl", "reverse_kl", "pearson", "neyman", "hellinger"]


@pytest.fixture(params=DIVERGENCE_NAMES)
def divergence_name(request):
    return request.param
