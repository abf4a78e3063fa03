"""``auto``: stochastic light culling where it pays, the light BVH (or power sampling) where not.

SLC wins where a few near lights dominate each point (buildings, a city at night) and loses where
every light matters about as much everywhere (a room under 5,000 similar ceiling lights) or
where there are only a handful of lights (measured: docs/slc.md). The pilot of SLC's automatic
tolerance (camera first hits) tells the two apart. At pilot point x, with unshadowed
contributions a_i(x) = I_i / d_i(x)^2 and A = sum_i a_i, the relative variance of one
next-event estimate is, for power sampling (q_i = Phi_i / sum Phi; the BVH does no worse),

    V_pow(x) = sum_i a_i^2 / q_i / A^2 - 1,

and for SLC with independent survival p_i(x) (every survivor shaded)

    V_slc(x) = sum_i a_i^2 (1 - p_i) / p_i / A^2.

Counting the rest of the path as a relative variance of 1 and SLC's pass as ``SLC_COST`` times a
BVH pass (measured), ``auto`` takes SLC iff median_x (1 + V_slc) SLC_COST < median_x (1 + V_pow);
else power sampling when median V_pow < ``POWER_ENOUGH`` (a few lights, such as one quad: nothing
left for a BVH to gain, and its pass costs more), else the light BVH. All are unbiased, so the
choice only moves the error. Visibility is ignored.
"""
import numpy as np

from slc.samplers.base import LightSampler
from slc.samplers.bvh import BVHSampler
from slc.samplers.power import PowerSampler
from slc.samplers.slc import AUTO_TARGET, DEFAULT_TOLERANCE, SLCSampler, pilot_points, calibrated_ranges

#: SLC's pass time over a BVH pass: the median of the seven equal-time scenes, 1.33-2.31x, for the
#: default slc (rqmc, 16 sets) with packed tree records (docs/slc.md, fourth round).
SLC_COST = 1.5
#: Below this median V_pow power sampling is as good as it gets (dim-room: 0.009; room-5k: 0.24).
POWER_ENOUGH = 0.05
#: Every PROXY_STRIDE-th pilot point enters the variance proxies (numpy, n lights x points).
PROXY_STRIDE = 2


def variance_proxies(points, centers, radii, intensity, power, r_t, chunk=64):
    """-> (V_slc(x), V_pow(x)) per point (the module docstring), numpy."""
    live = intensity > 0
    c, R, I, q, rt2 = centers[live], radii[live], intensity[live], power[live], np.square(r_t[live])
    q = q / q.sum()
    v_slc, v_pow = [], []
    for s in range(0, len(points), chunk):
        d = np.maximum(np.linalg.norm(points[s:s + chunk, None] - c[None], axis=2) - R, 0.0)
        d2 = np.maximum(d * d, 1e-12)
        a = I / d2
        A2 = np.square(a.sum(axis=1))
        p = np.minimum(1.0, rt2 / d2)
        v_slc.append((np.square(a) * (1 - p) / p).sum(axis=1) / A2)
        v_pow.append((np.square(a) / np.maximum(q, 1e-300)).sum(axis=1) / A2 - 1)
    return np.concatenate(v_slc), np.concatenate(v_pow)


class AutoSampler(LightSampler):
    name = "auto"
    OPTIONS = SLCSampler.OPTIONS + BVHSampler.OPTIONS  # each forwarded to the sampler it belongs to
    TAKES_SCENE = True

    def __init__(self, lights, scene=None, **options):
        super().__init__(lights)
        bvh_names = {o.name for o in BVHSampler.OPTIONS}
        bvh_options = {k: v for k, v in options.items() if k in bvh_names}
        slc_options = {k: v for k, v in options.items() if k not in bvh_names}
        # One pilot for both the tolerance and the proxies, and only the chosen sampler is built.
        pts = pilot_points(scene) if scene is not None else np.zeros((0, 3))
        self.v_slc = self.v_pow = None
        use_slc, calibrated = True, None
        if len(pts) and np.any(lights.np_intensity > 0):  # else SLCSampler says what is missing
            calibrated = calibrated_ranges(lights, slc_options.get("tolerance", DEFAULT_TOLERANCE),
                                       slc_options.get("exposure", 1.0), pts,
                                       slc_options.get("target_survivors", AUTO_TARGET))
            v_slc, v_pow = variance_proxies(pts[::PROXY_STRIDE], lights.np_center, lights.np_radius,
                                            lights.np_intensity, lights.np_power, calibrated[1])
            self.v_slc, self.v_pow = float(np.median(v_slc)), float(np.median(v_pow))
            use_slc = (1 + self.v_slc) * SLC_COST < 1 + self.v_pow
        if use_slc:
            self.inner = SLCSampler(lights, scene=scene, pilot=pts if len(pts) else None, calibrated=calibrated,
                                    **slc_options)
        else:
            self.inner = PowerSampler(lights) if self.v_pow < POWER_ENOUGH else BVHSampler(lights, **bvh_options)
        self.slots = self.inner.slots

    def begin_pass(self, seed, pass_index):
        self.inner.begin_pass(seed, pass_index)

    def sample(self, x, n, sampler, active):
        return self.inner.sample(x, n, sampler, active)

    def estimate(self, x, n, sampler, active, connect):
        return self.inner.estimate(x, n, sampler, active, connect)

    def mass(self, x, n, index, active):
        return self.inner.mass(x, n, index, active)

    def stats(self):
        return dict(self.inner.stats(), chosen=self.inner.name, median_relative_variance_slc=self.v_slc,
                    median_relative_variance_power=self.v_pow, slc_cost=SLC_COST, power_enough=POWER_ENOUGH)
