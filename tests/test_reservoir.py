"""Reservoirs keep each survivor with exactly the probability their weights assume, to 2^-46.

Mitsuba's float32 uniforms have 23 random bits (a / 2^23), and each offer draws two of them. The
probabilities below are exact: every value a of the first uniform is tried in one wide Dr.Jit
array, at the smallest and the largest b of the second; the decision is monotone in b, so where
the two agree it holds for every b, and for the (one or two) a where they differ every b is tried.
"""
import numpy as np
import pytest

from slc.backend import mi
from slc.reservoir import Uniform, Weighted

GRID = 1 << 23
ALL = mi.Float(np.arange(GRID, dtype=np.float32) / GRID)  # every float32 uniform a / 2^23


class Draws:
    """A stand-in ``draws.Counter`` whose pair is the given uniforms, whatever the offer's number."""

    def __init__(self, u1, u2):
        self.u = (u1, u2)

    def pair(self, n):
        return self.u


def probability(event):
    """P(event(u1, u2)) over both uniforms, exact; ``event`` is monotone in u2 for a fixed u1."""
    lo = np.array(event(ALL, mi.Float(0.0)))
    hi = np.array(event(ALL, mi.Float((GRID - 1) / GRID)))
    count = float(np.count_nonzero(lo & hi)) * GRID
    for a in np.nonzero(lo != hi)[0]:
        count += float(np.count_nonzero(np.array(event(mi.Float(a / GRID) + 0 * ALL, ALL))))
    return count / float(GRID) ** 2


@pytest.mark.parametrize("n", [65_537, 99_991, 100_003, 1_000_003])
def test_uniform_reservoir_keeps_the_new_offer_with_probability_k_over_n(n):
    """The n-th offer replaces a slot with probability k / n (one float32 uniform: off by 6e-3)."""
    res = Uniform(4)
    state = (mi.UInt32(n - 1),) + tuple(mi.UInt32(s) for s in range(4))

    def kept(u1, u2):
        slots = res.offer(state, mi.UInt32(99), mi.Bool(True), None, Draws(u1, u2))[1:]
        return (slots[0] == 99) | (slots[1] == 99) | (slots[2] == 99) | (slots[3] == 99)

    p = probability(kept)
    assert abs(p * n / 4 - 1) < 1e-6, f"kept with probability {p:.9g}, k/n = {4 / n:.9g}"


@pytest.mark.slow
@pytest.mark.parametrize("weights", [(1.0, 1e9), (1e9, 1.0), (1.0, 3.0)], ids=["small-first", "large-first", "1-3"])
def test_weighted_reservoir_expected_weight_is_one(weights):
    """E[weight of light j] = P(j kept) * its weight = 1 for each of two offers, whatever their
    ratio (a float32 total and a 23-bit coin gave 0 and 119 at a ratio of 10^9)."""
    res = Weighted()

    def final(u1, u2):
        """Offer 0 (always taken: the reservoir is empty), then offer 1 with the uniforms (u1, u2)."""
        s = res.offer(res.initial(), mi.UInt32(0), mi.Bool(True), mi.Float(weights[0]),
                      Draws(mi.Float(0.5), mi.Float(0.5)))
        s = res.offer(s, mi.UInt32(1), mi.Bool(True), mi.Float(weights[1]), Draws(u1 + 0 * ALL, u2 + 0 * ALL))
        return res.kept(s)[0]

    W = sum(weights)
    for j in range(2):
        picks = [final(ALL, mi.Float(u2)) for u2 in (0.0, (GRID - 1) / GRID)]
        light, weight = (np.concatenate([np.array(p[k]) for p in picks]) for k in (0, 1))
        assert np.any(light == j)
        assert np.all(weight[light == j] == np.float32(W / weights[j]))  # the reported weight W / w_j
        expected = probability(lambda u1, u2: final(u1, u2)[0] == j) * W / weights[j]
        # The coin's threshold is rounded to 2^-46 of the total: that is the only error.
        assert abs(expected - 1) <= W / weights[j] / 2.0 ** 46 + 1e-6, \
            f"light {j} of weights {weights}: expected weight {expected:.9g}"
