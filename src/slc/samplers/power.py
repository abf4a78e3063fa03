"""Power-proportional light selection through an alias table (Walker / Vose): O(1) per sample."""
import numpy as np

from slc.backend import dr, mi
from slc.samplers.base import LightChoice, LightSampler, uniform_index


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


class PowerSampler(LightSampler):
    name = "power"

    def __init__(self, lights):
        super().__init__(lights)
        power = lights.np_power
        if not power.sum() > 0:
            raise ValueError("power sampling needs at least one light with positive power")
        prob, alias = alias_table(power)
        self.np_pmf = power / power.sum()
        self.prob, self.alias = mi.Float(prob.astype(np.float32)), mi.UInt32(alias.astype(np.uint32))
        self.pmf = mi.Float(self.np_pmf.astype(np.float32))
        dr.eval(self.prob, self.alias, self.pmf)

    def sample(self, x, n, sampler, active):
        i = uniform_index(sampler.next_1d(active), sampler.next_1d(active), self.lights.num_lights)
        stay = sampler.next_1d(active) < dr.gather(mi.Float, self.prob, i, active)  # its own coin
        idx = dr.select(stay, i, dr.gather(mi.UInt32, self.alias, i, active))
        m = dr.gather(mi.Float, self.pmf, idx, active)
        return [LightChoice(idx, dr.select(active & (m > 0), 1.0 / m, 0.0), m, active)]

    def mass(self, x, n, index, active):
        return dr.gather(mi.Float, self.pmf, index, active)
