"""Divergences: Table 1 values, the conjugate identities, the α-family and the registry."""

import math
import pickle

import pytest
import torch as th

from sb3_frpo.divergences import (
    KL,
    AlphaDivergence,
    Divergence,
    Hellinger,
    Neyman,
    Pearson,
    ReverseKL,
    available_divergences,
    domain_clip_side,
    get_divergence,
    lambda_sign,
)

NAMED = [KL(), ReverseKL(), Pearson(), Neyman(), Hellinger()]
ALPHAS = {"kl": 1.0, "reverse_kl": 0.0, "pearson": 2.0, "neyman": -1.0, "hellinger": 0.5}
DOMAINS = {
    "kl": (-math.inf, math.inf),
    "reverse_kl": (-math.inf, 1.0),
    "pearson": (-1.0, math.inf),
    "neyman": (-math.inf, 0.5),
    "hellinger": (-math.inf, 2.0),
}

X = th.tensor([0.25, 0.5, 1.0, 2.0, 3.0], dtype=th.float64)


def ys_in_domain(div: Divergence) -> th.Tensor:
    low, high = div.domain
    low = max(low, -3.0)
    high = min(high, 3.0)
    return th.linspace(low + 0.05, high - 0.05, 25, dtype=th.float64)


# Table 1, evaluated by hand at x = 2 and y = 0.25.
TABLE1_AT_X2 = {
    # f(2), f'(2)
    "kl": (2 * math.log(2) - 1, math.log(2)),
    "reverse_kl": (-math.log(2) + 1, -0.5 + 1),
    "pearson": (0.5, 1.0),
    "neyman": (1 / 4, -1 / 8 + 0.5),
    "hellinger": (2 * (math.sqrt(2) - 1) ** 2, 2 - 2 / math.sqrt(2)),
}
TABLE1_AT_Y025 = {
    # (f*)'(0.25), f*(0.25)
    "kl": (math.exp(0.25), math.exp(0.25) - 1),
    "reverse_kl": (1 / 0.75, -math.log(0.75)),
    "pearson": (1.25, 0.5 * 1.25**2 - 0.5),
    "neyman": (1 / math.sqrt(0.5), -math.sqrt(0.5) + 1),
    "hellinger": (4 / 1.75**2, 0.5 / 1.75),
}


@pytest.mark.parametrize("div", NAMED, ids=lambda d: d.name)
def test_table1_values(div):
    x, y = th.tensor(2.0, dtype=th.float64), th.tensor(0.25, dtype=th.float64)
    f2, fp2 = TABLE1_AT_X2[div.name]
    cp, c = TABLE1_AT_Y025[div.name]
    assert float(div.f(x)) == pytest.approx(f2, rel=1e-12)
    assert float(div.f_prime(x)) == pytest.approx(fp2, rel=1e-12)
    assert float(div.conjugate_prime(y)) == pytest.approx(cp, rel=1e-12)
    assert float(div.conjugate(y)) == pytest.approx(c, rel=1e-12)
    assert div.domain == DOMAINS[div.name]


DIVS_WITH_ALPHA = NAMED + [AlphaDivergence(a) for a in (-2.0, -0.5, 0.3, 1.5, 3.0)]


@pytest.mark.parametrize("div", DIVS_WITH_ALPHA, ids=repr)
def test_f_of_one_is_zero(div):
    assert float(div.f(th.tensor(1.0, dtype=th.float64))) == pytest.approx(0.0, abs=1e-12)
    assert float(div.f_prime(th.tensor(1.0, dtype=th.float64))) == pytest.approx(0.0, abs=1e-12)


@pytest.mark.parametrize("div", DIVS_WITH_ALPHA, ids=repr)
def test_conjugate_identities(div):
    y = ys_in_domain(div)
    x = div.conjugate_prime(y)
    assert th.all(x > 0)
    # f'((f*)'(y)) = y: (f*)' is the inverse of f'
    assert th.allclose(div.f_prime(x), y, atol=1e-9)
    # Fenchel equality at the maximizer: f*(y) = x·y - f(x) with x = (f*)'(y)
    assert th.allclose(div.conjugate(y), x * y - div.f(x), atol=1e-9)
    # f*'s derivative is conjugate_prime (finite difference)
    h = 1e-6
    fd = (div.conjugate(y + h) - div.conjugate(y - h)) / (2 * h)
    assert th.allclose(fd, x, rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("div", DIVS_WITH_ALPHA, ids=repr)
def test_f_is_convex(div):
    x = th.linspace(0.1, 5.0, 50, dtype=th.float64)
    fx = div.f(x)
    second_diff = fx[2:] - 2 * fx[1:-1] + fx[:-2]
    assert th.all(second_diff > -1e-12)


@pytest.mark.parametrize("name,alpha", ALPHAS.items())
def test_alpha_family_special_points(name, alpha):
    named = get_divergence(name)
    general = AlphaDivergence(alpha)
    assert general.domain == named.domain
    y = ys_in_domain(named)
    assert th.allclose(general.conjugate_prime(y), named.conjugate_prime(y), rtol=1e-10)
    assert th.allclose(general.conjugate(y), named.conjugate(y), rtol=1e-10, atol=1e-12)
    assert th.allclose(general.f(X), named.f(X), rtol=1e-10, atol=1e-12)
    assert th.allclose(general.f_prime(X), named.f_prime(X), rtol=1e-10, atol=1e-12)


@pytest.mark.parametrize("alpha,side", [(1.0, None), (2.0, "lower"), (3.0, "lower"), (0.5, "upper"), (-1.0, "upper")])
def test_alpha_clip_side_and_sign(alpha, side):
    div = AlphaDivergence(alpha)
    assert div.clip_side == side == domain_clip_side(div.domain)
    assert div.lambda_sign == {"upper": 1, "lower": -1, None: 0}[side] == lambda_sign(div.domain)


def test_alpha_near_one_approaches_kl():
    y = th.linspace(-2, 2, 11, dtype=th.float64)
    near = AlphaDivergence(1.0 + 1e-7)
    assert th.allclose(near.conjugate_prime(y), KL().conjugate_prime(y), rtol=1e-5)


def test_registry_names_and_aliases():
    assert available_divergences() == sorted(ALPHAS)
    for name in ALPHAS:
        assert get_divergence(name).name == name
    assert isinstance(get_divergence("Reverse-KL"), ReverseKL)
    assert isinstance(get_divergence("rkl"), ReverseKL)
    assert isinstance(get_divergence("chi2"), Pearson)
    assert get_divergence("alpha:1.5") == AlphaDivergence(1.5)
    assert get_divergence(-1) == AlphaDivergence(-1.0)
    inst = Neyman()
    assert get_divergence(inst) is inst


def test_unknown_divergence_lists_names():
    with pytest.raises(ValueError, match=r"unknown divergence 'bregman'.*hellinger.*kl.*neyman.*pearson.*reverse_kl"):
        get_divergence("bregman")
    with pytest.raises(ValueError, match="alpha"):
        get_divergence("alpha:abc")
    with pytest.raises(TypeError, match="instance"):
        get_divergence(Pearson)
    with pytest.raises(ValueError, match="finite"):
        AlphaDivergence(float("nan"))


def test_incomplete_divergences_are_rejected():
    class NoDomain:
        def f(self, x):
            return x

        def f_prime(self, x):
            return x

        def conjugate(self, y):
            return y

        def conjugate_prime(self, y):
            return y

    with pytest.raises(TypeError, match="lacks domain"):
        get_divergence(NoDomain())

    class Partial(Divergence):
        def f(self, x):
            return x

    with pytest.raises(TypeError, match="abstract"):
        Partial()


def test_pickle_carries_plain_names():
    for div in NAMED:
        data = pickle.dumps(div)
        assert b"get_divergence" in data
        back = pickle.loads(data)
        assert type(back) is type(div)
    assert pickle.loads(pickle.dumps(AlphaDivergence(1.5))) == AlphaDivergence(1.5)
