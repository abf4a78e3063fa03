"""One-light samplers (uniform, power): chosen with the probability they claim (pbrt-v4's
lightsamplers_test.cpp pattern), weight = 1 / mass, masses sum to 1, and the alias table is exact.
"""
from types import SimpleNamespace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from slc import samplers
from slc.draws import fixed_point, uniform_index
from slc.backend import dr, mi
from slc.samplers.power import alias_table, table_pmf
from stattest import z_for

N_SAMPLES = 1 << 22


def fake_lights(power):
    """The part of a LightSet the one-light samplers read."""
    power = np.asarray(power, np.float64)
    return SimpleNamespace(np_power=power, num_lights=len(power))


@pytest.fixture(scope="module")
def lights():
    """Powers spanning four decades, plus two zero-power (dropped) lights that must never be chosen."""
    p = np.random.default_rng(5).lognormal(0.0, 1.5, 200)
    p[[7, 150]] = 0.0
    return fake_lights(p)


def pmf_of(name, lights):
    return np.full(lights.num_lights, 1.0 / lights.num_lights) if name == "uniform" \
        else lights.np_power / lights.np_power.sum()


def draw(sampler, n, seed=3):
    """n choices in one Dr.Jit call from Mitsuba's independent sampler -> numpy arrays."""
    mis = mi.load_dict({"type": "independent"})
    mis.seed(seed, n)
    x, nrm = mi.Point3f(0.0), mi.Normal3f(0, 0, 1)
    (c,) = sampler.sample(x, nrm, mis, mi.Bool(True))
    idx, w, m = c.index, c.weight, c.mass
    dr.eval(idx, w, m)
    return np.array(idx), np.broadcast_to(np.array(w), (n,)), np.broadcast_to(np.array(m), (n,))


@pytest.mark.parametrize("name", ["uniform", "power"])
def test_frequency_matches_pmf(name, lights):
    """Histogram of 4M choices vs n*pmf: |count - n p| <= z sqrt(n p (1 - p)) for every light
    (binomial SE, Bonferroni over lights); zero-pmf lights exactly never."""
    s = samplers.make(name, lights)
    idx, _, _ = draw(s, N_SAMPLES)
    count = np.bincount(idx, minlength=lights.num_lights)
    assert len(count) == lights.num_lights, "index out of range"
    p = pmf_of(name, lights)
    zero = p == 0
    assert np.all(count[zero] == 0)
    se = np.sqrt(N_SAMPLES * p * (1 - p))
    z = z_for(int(np.sum(~zero)))
    dev = np.abs(count - N_SAMPLES * p)[~zero] / se[~zero]
    assert dev.max() <= z, f"light {np.flatnonzero(~zero)[dev.argmax()]}: {dev.max():.2f} SE > {z:.2f}"


@pytest.mark.parametrize("name", ["uniform", "power"])
def test_weight_is_inverse_mass_and_masses_sum_to_one(name, lights):
    """The NEE estimate is unbiased only if weight = 1/pmf(index); MIS needs mass = pmf(index)."""
    s = samplers.make(name, lights)
    idx, w, m = draw(s, 1 << 16)
    p = pmf_of(name, lights)
    np.testing.assert_allclose(m, p[idx], rtol=1e-6)
    np.testing.assert_allclose(w, 1.0 / p[idx], rtol=1e-6)
    N = lights.num_lights
    all_mass = np.broadcast_to(np.array(s.mass(mi.Point3f(0.0), mi.Normal3f(0, 0, 1), mi.UInt32(np.arange(N)),
                                                mi.Bool(True))), (N,))
    np.testing.assert_allclose(all_mass, p, rtol=1e-6)
    assert all_mass.astype(np.float64).sum() == pytest.approx(1.0, abs=1e-5)


def implied_pmf(prob, alias):
    """P(i) = (prob[i] + sum over j with alias[j] = i of (1 - prob[j])) / N."""
    N = len(prob)
    return (np.asarray(prob, np.float64) + np.bincount(alias, weights=1.0 - np.asarray(prob, np.float64),
                                                       minlength=N)) / N


@settings(max_examples=200, deadline=None)
@given(st.lists(st.one_of(st.just(0.0), st.floats(1e-6, 1e6)), min_size=1, max_size=300)
       .filter(lambda w: sum(w) > 0))
def test_alias_table_implies_the_pmf(weights):
    """Vose's table, read back, gives exactly w / sum(w) (float64 rounding only), zeros included."""
    w = np.array(weights)
    prob, alias = alias_table(w)
    assert np.all((prob >= 0) & (prob <= 1)) and np.all((alias >= 0) & (alias < len(w)))
    np.testing.assert_allclose(implied_pmf(prob, alias), w / w.sum(), rtol=1e-9, atol=1e-12)


def test_power_sampler_table_is_its_pmf(lights):
    """The fixed-point table the kernel reads implies the pmf the kernel divides by, and that pmf
    is the power's share (to the 2^-46 quantisation of the coin)."""
    s = samplers.make("power", lights)
    got = table_pmf(np.array(s.threshold), np.array(s.alias))
    np.testing.assert_allclose(np.array(s.pmf), got, rtol=1e-7, atol=0)
    np.testing.assert_allclose(got, lights.np_power / lights.np_power.sum(), rtol=1e-9, atol=2.0 ** -46)


class Scripted:
    """A stand-in for a Mitsuba sampler: ``next_1d`` returns the given columns in turn."""

    def __init__(self, *columns):
        self.columns = [mi.Float(np.asarray(c, np.float64)) for c in columns]

    def next_1d(self, active=True):
        return self.columns.pop(0)


def as_uniforms(fixed):
    """46-bit integers r -> the two float32 uniforms (a / 2^23, b / 2^23) with r = a 2^23 + b."""
    fixed = np.asarray(fixed, np.uint64)
    return (fixed >> np.uint64(23)) / float(1 << 23), (fixed & np.uint64((1 << 23) - 1)) / float(1 << 23)


def test_fixed_point_is_the_46_bit_integer():
    """fixed_point(a / 2^23, b / 2^23) = a 2^23 + b for every a, b in [0, 2^23): a bijection onto
    [0, 2^46), so that ``fixed_point < T`` holds with probability exactly T / 2^46."""
    rng = np.random.default_rng(3)
    r = np.r_[0, 1, (1 << 23) - 1, 1 << 23, (1 << 46) - 1, rng.integers(0, 1 << 46, 20000)].astype(np.uint64)
    got = np.array(fixed_point(*(mi.Float(u) for u in as_uniforms(r))))
    assert np.array_equal(got, r)


def test_alias_coin_is_exact_at_probability_1e_9():
    """Exact, not statistical: a light of pmf 1e-9 beside one of pmf 1 - 1e-9. Slot 0 (half of the
    slot draws) keeps light 0 iff the coin's 46-bit integer r < T_0; every r in [0, 2^18), which
    holds the boundary, is tried, plus r up to 2^46 - 1, and light 0 is kept for exactly T_0 of
    them. With fixed_point a bijection, P(light 0) = T_0 / 2^47: it must equal the claimed mass.
    (The old float32 coin u < 2e-9 kept light 0 whenever u = 0: 2^-23 / 2, 60x the claim.)"""
    p = 1e-9
    s = samplers.make("power", fake_lights([p, 1 - p]))
    T0 = int(np.array(s.threshold)[0])
    rng = np.random.default_rng(8)
    r = np.r_[np.arange(1 << 18), T0 - 1, T0, T0 + 1, (1 << 46) - 1,
              rng.integers(1 << 18, 1 << 46, 4096)].astype(np.uint64)
    slot0 = np.zeros(len(r))  # uniform_index(0, 0, 2) = 0
    (c,) = s.sample(mi.Point3f(0.0), mi.Normal3f(0, 0, 1), Scripted(slot0, slot0, *as_uniforms(r)), mi.Bool(True))
    kept = np.array(c.index) == 0
    assert np.array_equal(kept, r < T0), "the coin is not r < T_0"
    assert int(kept[: 1 << 18].sum()) == T0 and not kept[1 << 18:][r[1 << 18:] >= T0].any()
    realised = T0 / 2.0 ** 47
    assert float(np.array(s.mass(mi.Point3f(0.0), mi.Normal3f(0, 0, 1), mi.UInt32(0), mi.Bool(True)))[0]) \
        == pytest.approx(realised, rel=1e-7)
    assert realised == pytest.approx(p, rel=1e-5)
    # Slot 1 (probability 1) always keeps light 1, whatever the coin.
    slot1 = np.full(len(r), 0.5)  # uniform_index(0.5, 0, 2) = 1
    (c,) = s.sample(mi.Point3f(0.0), mi.Normal3f(0, 0, 1), Scripted(slot1, slot0, *as_uniforms(r)), mi.Bool(True))
    assert np.all(np.array(c.index) == 1)


@pytest.mark.parametrize("n", [1, 7, 1000, 59000, (1 << 20) + 3])
def test_uniform_index_is_exact_fixed_point(n):
    """uniform_index(u1, u2, n) must equal floor(r n / 2^46) for the 46-bit r built from the two
    float32 uniforms (each a multiple of 2^-23): then every index owns floor or ceil of 2^46 / n
    values of r, a relative error <= n / 2^46. A single float32 u (2^23 values) would give up to
    n / 2^23, 0.7 % at 59k lights: a bias once the weight is 1 / pmf."""
    rng = np.random.default_rng(17)
    a = np.r_[0, (1 << 23) - 1, rng.integers(0, 1 << 23, 20000)].astype(np.uint64)
    b = np.r_[0, (1 << 23) - 1, rng.integers(0, 1 << 23, 20000)].astype(np.uint64)
    got = np.array(uniform_index(mi.Float(a / float(1 << 23)), mi.Float(b / float(1 << 23)), n))
    want = [((int(x) << 23 | int(y)) * n) >> 46 for x, y in zip(a, b)]
    assert np.array_equal(got, want)
    assert got.max() < n