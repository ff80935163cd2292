"""Write your own f-divergence: subclass Divergence and give f, f', f*, (f*)' and the domain of y."""

import math

import torch as th

from sb3_frpo import FRPO, AlphaDivergence, FixedLambda
from sb3_frpo.divergences import Divergence


class ScaledPearson(Divergence):
    """A scaled Pearson χ², f(x) = c·(x - 1)².

    f'(x) = 2c(x - 1), (f*)'(y) = 1 + y/(2c), f*(y) = y + y²/(4c), valid for y > -2c (the weight is 0 at the bound).
    """

    def __init__(self, c: float = 2.0):
        self.c = c

    def f(self, x: th.Tensor) -> th.Tensor:
        return self.c * (x - 1) ** 2

    def f_prime(self, x: th.Tensor) -> th.Tensor:
        return 2 * self.c * (x - 1)

    def conjugate(self, y: th.Tensor) -> th.Tensor:
        return y + y**2 / (4 * self.c)

    def conjugate_prime(self, y: th.Tensor) -> th.Tensor:
        return 1 + y / (2 * self.c)

    @property
    def domain(self) -> tuple[float, float]:
        return (-2 * self.c, math.inf)


# A user divergence in the paper's Algorithm 1, whose one λ (Eq. 31) flips its sign for a lower-bounded domain
# (Sec. 3.5) ...
model = FRPO("MlpPolicy", "Pendulum-v1", policy_step="replay", divergence=ScaledPearson(c=2.0), seed=0)
model.learn(5_000)
print(f"custom divergence: lambda {model.lambda_:.3f}, clip side {model.divergence.clip_side}")

# ... any member of the alpha family, and a fixed lambda instead of Eq. (31)
model = FRPO(
    "MlpPolicy",
    "Pendulum-v1",
    policy_step="replay",
    divergence=AlphaDivergence(1.5),
    policy_step_kwargs=dict(lambda_controller=FixedLambda(0.0)),
    seed=0,
)
model.learn(5_000)
print(f"alpha=1.5 with a fixed lambda: {model.lambda_:.3f}")
