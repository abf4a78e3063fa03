"""Power-proportional light selection through an alias table (Walker / Vose): O(1) per sample.

A slot i is drawn uniformly (``uniform_index``, 46 bits), then a coin keeps it with probability
T_i / 2^46 or takes its alias: T_i is the slot's probability in 46-bit fixed point, tested against
two more uniforms (``fixed_point``), so that lights of probability 1e-9 and far below are neither
over- nor under-selected (a float32 coin has 2^23 steps: a light of pmf 1e-8 came out 12x too
often). The pmf the sampler claims is the one its quantised table realises,

    P(j) = (T_j + sum_{i: alias_i = j} (2^46 - T_i)) / (N 2^46),

(exact for the coin; the slot itself is uniform to a relative N / 2^46), which is within
~2^-46 / N of power_j / sum(power). A light of positive power keeps T >= 1, so it is never lost.
"""
import numpy as np

from slc.backend import dr, mi
from slc.draws import FIXED_BITS, fixed_point, uniform_index
from slc.samplers.base import LIGHT_SAMPLES, LightChoice, LightSampler


def alias_table(weights):
    """Vose's method: -> (prob, alias) with P(i) = (prob[i] + sum_{j: alias[j]=i} (1 - prob[j])) / N."""
    w = np.asarray(weights, np.float64)
    N = len(w)
    scaled = w * (N / w.sum())
    prob, alias = np.ones(N), np.arange(N)
    small = [i for i in range(N) if scaled[i] < 1.0]
    large = [i for i in range(N) if scaled[i] >= 1.0]
    while small and large:
        s, g = small.pop(), large.pop()
        prob[s], alias[s] = scaled[s], g
        scaled[g] -= 1.0 - scaled[s]
        (small if scaled[g] < 1.0 else large).append(g)
    return prob, alias  # leftovers (rounding) keep prob 1


def fixed_table(prob):
    """Coin thresholds T_i = round(prob_i 2^46), at least 1 where prob_i > 0 (uint64; prob 1 gives
    2^46: always kept)."""
    prob = np.asarray(prob, np.float64)
    t = np.round(prob * float(1 << FIXED_BITS))
    return np.where(prob > 0, np.maximum(t, 1.0), 0.0).astype(np.uint64)


def table_pmf(threshold, alias):
    """The pmf an alias table with fixed-point thresholds realises (module docstring)."""
    one = float(1 << FIXED_BITS)
    t = np.asarray(threshold, np.float64)
    return (t + np.bincount(alias, weights=one - t, minlength=len(t))) / (len(t) * one)


class PowerSampler(LightSampler):
    name = "power"
    OPTIONS = (LIGHT_SAMPLES,)

    def __init__(self, lights, light_samples=1):
        super().__init__(lights, light_samples)
        power = lights.np_power
        if not power.sum() > 0:
            raise ValueError("power sampling needs at least one light with positive power")
        prob, alias = alias_table(power)
        threshold = fixed_table(prob)
        self.np_pmf = table_pmf(threshold, alias)
        self.threshold, self.alias = mi.UInt64(threshold), mi.UInt32(alias.astype(np.uint32))
        self.pmf = mi.Float(self.np_pmf.astype(np.float32))
        dr.eval(self.threshold, self.alias, self.pmf)

    def sample(self, x, n, sampler, active):
        i = uniform_index(sampler.next_1d(active), sampler.next_1d(active), self.lights.num_lights)
        coin = fixed_point(sampler.next_1d(active), sampler.next_1d(active))  # its own two uniforms
        stay = coin < dr.gather(mi.UInt64, self.threshold, i, active)
        idx = dr.select(stay, i, dr.gather(mi.UInt32, self.alias, i, active))
        m = dr.gather(mi.Float, self.pmf, idx, active)
        return [LightChoice(idx, dr.select(active & (m > 0), 1.0 / m, 0.0), self.light_samples * m, active)]

    def mass(self, x, n, index, active, drawn=()):
        return self.light_samples * dr.gather(mi.Float, self.pmf, index, active)
