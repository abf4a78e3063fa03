"""``draws.Counter``: the hashed uniforms a walk's offers draw from behave as independent uniforms.

Frequencies are checked against their binomial standard error, Bonferroni over the cells
(``stattest.z_for``), like the samplers' pmf tests.
"""
import numpy as np
import pytest

from slc.backend import dr, mi
from slc.draws import Counter, uniform_index
from slc.reservoir import Uniform
from stattest import z_for

LANES = 1 << 20


def counter(seed=0):
    smp = mi.load_dict({"type": "independent"})
    smp.seed(seed, LANES)
    return Counter(smp)


def assert_frequencies(count, p, what, N=None):
    """|count - N p| <= z sqrt(N p (1 - p)) for every cell (N: the trials, by default count.sum())."""
    N = count.sum() if N is None else N
    dev = np.abs(count - N * p) / np.sqrt(N * p * (1 - p))
    z = z_for(dev.size)
    assert dev.max() <= z, f"{what}: cell {np.unravel_index(dev.argmax(), dev.shape)} {dev.max():.2f} SE > {z:.2f}"


def test_pair_is_two_uniforms_with_23_bits():
    u1, u2 = (np.array(u) for u in counter().pair(mi.UInt32(7)))
    for u in (u1, u2):
        assert u.min() >= 0 and u.max() < 1
        assert np.all(u * 2 ** 23 == np.floor(u * 2 ** 23))  # a / 2^23, as a sampler's next_1d
    bins = 64
    joint = np.bincount((u1 * bins).astype(int) * bins + (u2 * bins).astype(int), minlength=bins * bins)
    assert_frequencies(joint.astype(float), np.full(bins * bins, 1 / bins ** 2), "(u1, u2) in 64 x 64 cells")


@pytest.mark.parametrize("n", [(7, 8), (1, 2), (100, 1000)])
def test_slots_at_two_counts_are_independent_and_uniform(n):
    """The slots drawn at the n-th and m-th offers of a lane: uniform on [0, 7)^2 jointly."""
    c, k = counter(3), 7
    a, b = (np.array(uniform_index(*c.pair(mi.UInt32(i)), k)) for i in n)
    joint = np.bincount(a * k + b, minlength=k * k).astype(float)
    assert_frequencies(joint, np.full(k * k, 1 / k ** 2), f"slots at offers {n}")


@pytest.mark.parametrize("offers", [5, 9, 33])
def test_uniform_reservoir_keeps_each_offer_with_probability_k_over_n(offers):
    """Every one of n offers is kept in one of the k = 4 slots with probability min(1, k / n)."""
    res, rand = Uniform(4), counter(5)
    state = res.initial()
    for j in range(offers):
        state = res.offer(state, mi.UInt32(j), mi.Bool(True), None, rand)
    dr.eval(state)
    assert np.all(np.array(state[0]) == offers)
    kept = np.stack([np.array(s) for s in state[1:]])
    count = np.bincount(kept.ravel(), minlength=offers).astype(float)
    p = min(1.0, 4 / offers)
    if p == 1:
        assert np.all(count == LANES)
        return
    assert_frequencies(count, np.full(offers, p), f"offers kept (k/n = {p:.5f})", N=LANES)
