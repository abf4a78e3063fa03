"""Stochastic light culling (Tokuyoshi & Harada 2016) as a light sampler for path tracing.

Each pass draws one xi per light (shared by all shading points) and so a random range
r_i = r_t,i / sqrt(1 - xi_i); light i *survives* at x iff |x - c_i| - R_i < r_i, which happens
with probability p_i(x) = min(1, r_t,i^2 / d_i^2), d_i = max(|x - c_i| - R_i, 0). Survivors S are
found by a walk of the bounding-sphere tree (``culling='tree'``) or by testing every light
(``culling='naive'``, the talk's unoptimised version and the tree's reference), and offered to a
reservoir. The next-event estimate is

    sum_{j kept}  c_j / p_j(x) * w_L f(x, y_j) L G / q(y_j),

with c_j = max(1, |S|/k) for the uniform reservoir of k lights, or c_j = W / w_j for the weighted
one; its expectation over xi and the reservoir is the sum over all lights. For MIS the light
strategy's mass is p_i(x): deterministic, independent of the realised survivors.
"""
import numpy as np

from slc import ranges
from slc import reservoir as reservoirs
from slc.backend import dr, mi
from slc.samplers.base import LightChoice, LightSampler
from slc.sphere_tree import SphereTree, survives

#: Chosen by measurement (benchmarks/slc_tuning.py, docs/slc.md).
DEFAULT_K = 2
DEFAULT_TOLERANCE = 1.0


class SLCSampler(LightSampler):
    name = "slc"
    OPTIONS = ("k", "tolerance", "exposure", "culling", "reservoir")

    def __init__(self, lights, k=DEFAULT_K, tolerance=DEFAULT_TOLERANCE, exposure=1.0,
                 culling="tree", reservoir="uniform"):
        super().__init__(lights)
        if k <= 0:
            raise ValueError(f"k must be a positive integer, got {k}")
        if culling not in ("tree", "naive"):
            raise ValueError(f"culling must be 'tree' or 'naive', got {culling!r}")
        I = lights.np_intensity
        self.np_live = np.nonzero(I > 0)[0].astype(np.uint32)
        if len(self.np_live) == 0:
            raise ValueError("stochastic light culling needs at least one light with positive intensity")
        alpha = ranges.alpha_from_tolerance(I, tolerance, exposure)
        with np.errstate(divide="ignore"):
            self.np_rt = np.where(I > 0, ranges.threshold_range(alpha), 0.0)
        self.r_t = mi.Float(self.np_rt.astype(np.float32))
        self.live = mi.UInt32(self.np_live)
        if reservoir not in ("uniform", "weighted"):
            raise ValueError(f"reservoir must be 'uniform' or 'weighted', got {reservoir!r}")
        self.res = reservoirs.Uniform(k) if reservoir == "uniform" else reservoirs.Weighted()
        self.slots = self.res.slots
        self.culling = culling
        self.tree = SphereTree(lights.np_center, self.np_live) if culling == "tree" else None
        self.begin_pass(0, 0)

    def begin_pass(self, seed, pass_index):
        """New xi for every light, new random ranges, refit the tree."""
        xi = ranges.draw_xi(len(self.np_rt), seed, pass_index)
        self.range = mi.Float(ranges.random_range(self.np_rt, xi.astype(np.float64)).astype(np.float32))
        if self.tree is not None:
            self.tree.refit(self.lights.center, self.lights.radius + self.range)

    # -- the estimator pieces -------------------------------------------------------------------
    def survival(self, x, index, active, dist=None):
        """p_i(x) for the conservative sphere of light ``index`` (``dist`` = |x - c_i| if known)."""
        L = self.lights
        if dist is None:
            dist = dr.norm(x - dr.gather(mi.Point3f, L.center, index, active))
        d = ranges.sphere_distance(dist, dr.gather(mi.Float, L.radius, index, active))
        return ranges.survival_probability(d, dr.gather(mi.Float, self.r_t, index, active))

    def _target(self, x, index, dist, active):
        """Weighted reservoir's w_j: unshadowed I_j / dist^2 over p_j (> 0 for every live light)."""
        L = self.lights
        d2 = dr.maximum(dr.square(dist), dr.square(dr.gather(mi.Float, L.radius, index, active)) + 1e-12)
        return dr.gather(mi.Float, L.intensity, index, active) / d2 / self.survival(x, index, active, dist)

    def survivors(self, x, sampler, active):
        """Walk (tree or every light) and fill the reservoir -> (reservoir state, nodes visited)."""
        L, res = self.lights, self.res
        weighted = isinstance(res, reservoirs.Weighted)

        def visit(state, light, hit, dist):
            smp = state[-1]
            w = self._target(x, light, dist, hit) if weighted else None
            return res.offer(state[:-1], light, hit, w, smp.next_1d()) + (smp,)

        state = res.initial() + (sampler,)
        if self.tree is not None:
            state, visited = self.tree.walk(x, L.center, L.radius, self.range, visit, state, active)
        else:
            state, visited = self._naive(x, visit, state, active)
        return state[:-1], visited

    def _naive(self, x, visit, state, active):
        L, live, n = self.lights, self.live, len(self.np_live)

        def body(i, state):
            lid = dr.gather(mi.UInt32, live, i)
            dist = dr.norm(x - dr.gather(mi.Point3f, L.center, lid))
            hit = survives(dist, dr.gather(mi.Float, L.radius, lid), dr.gather(mi.Float, self.range, lid))
            return i + 1, visit(state, lid, hit, dist)

        i, state = dr.while_loop(state=(dr.select(active, mi.UInt32(0), mi.UInt32(n)), state),
                                 cond=lambda i, state: i < n, body=body, labels=("i", "state"),
                                 label="slc_naive")
        return state, mi.UInt32(n)

    # -- the sampler interface ------------------------------------------------------------------
    def sample(self, x, n, sampler, active):
        state, _ = self.survivors(x, sampler, active)
        out = []
        for light, c, ok in self.res.kept(state):
            ok = active & ok
            p = self.survival(x, light, ok)
            out.append(LightChoice(light, dr.select(ok & (p > 0), c / p, 0.0), p, ok))
        return out

    def mass(self, x, n, index, active):
        return self.survival(x, index, active)  # 0 for zero-intensity lights (r_t = 0)

    def stats(self):
        s = {"culling": self.culling, "reservoir": type(self.res).__name__.lower(), "slots": self.slots,
             "mean_threshold_range": float(self.np_rt[self.np_live].mean())}
        if self.tree is not None:
            s.update(tree_nodes=self.tree.num_nodes, tree_depth=self.tree.depth,
                     tree_build_seconds=self.tree.build_seconds)
        return s
