"""One-light samplers (uniform, power): chosen with the probability they claim (pbrt-v4's
lightsamplers_test.cpp pattern), weight = 1 / mass, masses sum to 1, and the alias table is exact.
"""
from types import SimpleNamespace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from slc import samplers
from slc.backend import dr, mi
from slc.samplers.power import alias_table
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
    """The float32 table the kernel reads implies the pmf the kernel divides by."""
    s = samplers.make("power", lights)
    got = implied_pmf(np.array(s.prob), np.array(s.alias))
    np.testing.assert_allclose(got, lights.np_power / lights.np_power.sum(), rtol=1e-6, atol=1e-9)


class GridU:
    """A 'sampler' whose next_1d returns every float32 that Mitsuba's PCG32 can produce, once."""

    BITS = 23

    def next_1d(self, active=True):
        return mi.Float(np.arange(1 << self.BITS, dtype=np.float64) / (1 << self.BITS))


@pytest.mark.parametrize("name", ["uniform", "power"])
def test_exact_selection_probability_on_the_float32_grid(name):
    """Feed every possible u (multiples of 2^-23): the realised selection probability may differ
    from the pmf only by the grid's resolution, a couple of grid points per table slot the light
    owns; anything more is a logic error (off-by-one, wrong alias branch)."""
    N = 1000
    p = np.random.default_rng(11).lognormal(0.0, 1.0, N)
    p[::97] = 0.0
    L = fake_lights(p)
    s = samplers.make(name, L)
    (c,) = s.sample(mi.Point3f(0.0), mi.Normal3f(0, 0, 1), GridU(), mi.Bool(True))
    real = np.bincount(np.array(c.index), minlength=N) / (1 << GridU.BITS)
    pmf = pmf_of(name, L)
    slots = 1 + (np.bincount(np.array(s.alias), minlength=N) if name == "power" else 0)
    assert np.all(real[pmf == 0] == 0)
    err = np.abs(real - pmf) * (1 << GridU.BITS)
    assert np.all(err <= 2 * slots), f"light {err.argmax()}: off by {err.max():.1f} grid points"


@pytest.mark.parametrize("name", ["uniform", "power"])
def test_relative_selection_error_at_59k_lights(name):
    """At building-59k's light count a bin of floor(u N) holds only 2^23 / N ~ 142 grid values, so
    the index alone is off by up to ~N / 2^23 (0.7 %) relative; a light's realised probability
    must not be further off than twice that, or dim lights are (almost) never chosen while
    weighted by 1 / pmf: a bias the unbiasedness tests would miss at test sizes."""
    N = 59000
    p = np.random.default_rng(13).lognormal(0.0, 1.0, N)
    L = fake_lights(p)
    s = samplers.make(name, L)
    (c,) = s.sample(mi.Point3f(0.0), mi.Normal3f(0, 0, 1), GridU(), mi.Bool(True))
    real = np.bincount(np.array(c.index), minlength=N) / (1 << GridU.BITS)
    rel = np.abs(real / pmf_of(name, L) - 1)
    bound = 2 * N / (1 << GridU.BITS)
    assert rel.max() <= bound, (f"light {rel.argmax()} (pmf {pmf_of(name, L)[rel.argmax()]:.3g}): realised "
                                f"probability off by {rel.max():.1%} > {bound:.1%}; {np.mean(rel > bound):.1%} of lights")
