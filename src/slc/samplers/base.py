"""The light-sampler interface: which lights a shading point connects to, and with what weight.

A sampler returns ``slots`` choices per shading point. Choice j carries the light index, a Monte
Carlo weight and the light strategy's *deterministic* selection mass m_i(x) used for MIS. The
next-event estimate at x is

    sum_j  weight_j * w_L(y_j) * f(x, y_j) / q(y_j),       y_j ~ q on light index_j,

and is unbiased when E[sum_j weight_j * [index_j = i]] = 1 for every light i that can contribute.
For one-light samplers (uniform, power, light BVH) weight = 1 / pmf(i) and m_i = pmf(i). For
stochastic light culling, weight = (|S|/k) / p_i(x) and m_i = p_i(x), the survival probability:
the expected number of times light i is connected at x. MIS then uses the density m_i(x) * q(y)
against the BSDF density, as DESIGN section 3 requires (never the realised survivor count).
"""
from dataclasses import dataclass

from slc.backend import mi


def uniform_index(u1, u2, n):
    """A uniform integer in [0, n) from two uniforms, exact to n / 2^46.

    One float32 uniform has only 2^23 values, so floor(u * n) favours some of 59k lights by
    ~0.6 %: a bias once the weight is 1/pmf. Two of them make a 46-bit fixed-point number.
    """
    # floor((a 2^23 + b) n / 2^46) = floor((a n + floor(b n / 2^23)) / 2^23): no overflow for n < 2^32.
    a, b = mi.UInt64(mi.UInt32(u1 * 8388608.0)), mi.UInt64(mi.UInt32(u2 * 8388608.0))
    return mi.UInt32((a * n + ((b * n) >> 23)) >> 23)


@dataclass
class LightChoice:
    index: mi.UInt32   # light index into the LightSet
    weight: mi.Float   # Monte Carlo weight (0 where not active)
    mass: mi.Float     # deterministic selection mass m_i(x) for MIS
    active: mi.Bool


class LightSampler:
    """Base class. Subclasses set ``name`` and implement ``sample`` and ``mass``."""

    name = "base"
    slots = 1          # choices returned per shading point
    OPTIONS = ()       # keyword options of __init__ that the CLI may pass (e.g. "k", "tolerance")

    def __init__(self, lights):
        self.lights = lights

    def begin_pass(self, seed, pass_index):
        """Per-pass state (stochastic light culling draws new ranges here). Default: none."""

    def sample(self, x, n, sampler, active):
        """-> list of ``slots`` LightChoice for shading points x with normals n."""
        raise NotImplementedError

    def estimate(self, x, n, sampler, active, connect):
        """Next-event estimate: the sum of ``connect(choice, u2)`` over the sampled choices.

        Samplers that connect to a number of lights not known in advance override this.
        """
        total = mi.Spectrum(0.0)
        for choice in self.sample(x, n, sampler, active):
            total += connect(choice, sampler.next_2d(active))
        return total

    def mass(self, x, n, index, active):
        """Deterministic m_i(x) of light ``index`` at x, for the MIS weight of BSDF-sampled hits."""
        raise NotImplementedError

    def stats(self):
        """Sampler-specific numbers for the JSON report (e.g. nodes visited)."""
        return {}
