"""Stochastic light culling (Tokuyoshi & Harada 2016) as a light sampler for path tracing.

Light i *survives* at x with probability p_i(x) = min(1, r_t,i^2 c_i(x) / d_i^2), d_i = max(|x - c_i| -
R_i, 0), c_i(x) = 1, or with ``range_shape='cosine'`` min(1, max(n_i . (x - c_i) + R_i, 0) / d_i), the
bound on a one-sided light's emission cosine towards x (1 for any other light and in the per-point modes;
``sphere_tree.in_cone``); a one-sided light that faces away from x never survives (an exact zero);
survivors S are offered to a reservoir, and the next-event estimate is

    sum_{j kept}  c_j / p_j(x) * w_L f(x, y_j) L G / q(y_j),

with c_j = max(1, |S|/k) for the uniform reservoir of k lights, or c_j = W / w_j for the weighted
one; its expectation is the sum over all lights. The weighted reservoir's target w_j (``target``):
``distance`` I_j / d_j^2 / p_j, or ``cone`` I_j(x, n) / p_j with I_j(x, n) the light BVH's
importance of the light alone (``light_bounds``: emitter and receiver cosines at their most
favourable angle over the light's bounding sphere, so it is 0 only where light j cannot reach x).
With ``cone`` the uniform reservoir is offered only the survivors whose bound is > 0 (S is then
the set of those), so no slot goes to a light facing away from x. For MIS the light strategy's
mass is p_i(x) min(1, k / (n + 1)) with n the survivors of the other half of the lights, scaled to
every other light (uniform reservoir, shared xi; ``_keep``, ``samplers.base``), else p_i(x).
``shadow_rays='one'`` traces one shadow ray per draw, to a kept light picked by its unshadowed
contribution (``slc_path._connect``). How survival is decided (``xi``):

* ``independent`` (the paper's): one xi per light per pass, shared by every shading point, gives a
  random range r_i = r_t,i / sqrt(1 - xi_i); survive iff |x - c_i| - R_i < r_i. Found by a walk of
  the bounding-sphere tree refit every pass (``culling='tree'``) or by testing every light
  (``culling='naive'``, the talk's unoptimised version and the tree's reference).
* ``rqmc``: the same with xi_i,pass = frac(phi_i + pass g), the phases stratified across the lights
  of each half, in the Morton order of their centres (``ranges.phases``): of m nearby lights of
  similar p about m p survive, not a binomial number of them.
* ``sets`` > 1 (either of the two above): the pass's draw is rotated into that many xi sets,
  xi_i,m = frac(xi_i + m / sets) (``ranges.rotate_sets``), one tree copy refit per set, and each
  shading point walks a set chosen independently of every set's xi (``pick_copy``): every set is an
  unbiased pass, points share a decision only within a set, and a light's survivals over the sets
  are stratified.
* ``hierarchical``: per-point roulette down a static tree (``hierarchical_rr``, TOG 2019): no
  decision is shared between points, but lights of one subtree survive together;
* ``poisson``: per-point roulette down the same tree in which every light survives independently
  (Poisson splitting, ``hierarchical_rr``). ``naive`` with either plays each light's roulette
  with the point's own uniform.

Ranges at later bounces (``range_scale='throughput'``, shared-xi modes): at a vertex of path throughput
beta every range is times s = sqrt(min(1, max channel of beta)), so p_i(x) = min(1, s^2 r_t,i^2 / d_i^2):
a light culled there would add beta times what it adds at a first hit, and the tolerance keeps its
meaning in the pixel. The tree serves every s (``SphereTree.enters``); the draw keeps s for the mass.

Tolerance eps (display units; r_t,i^2 = E I_i / (2 pi eps)): a number, or ``'auto'``: the pilot
(``ranges.calibrate_tolerance`` at camera first hits, when the sampler is given the scene) picks
the eps at which the median point expects ``target_survivors`` (default ``AUTO_TARGET``) survivors.
"""
import math

import numpy as np

from slc import values as A
from slc import ranges
from slc import reservoir as reservoirs
from slc.backend import dr, mi, records, upload
from slc.draws import Counter
from slc.hierarchical_rr import HierarchicalRR
from slc.light_bounds import BoundsTable, light_bounds
from slc.samplers.base import LIGHT_SAMPLES, LightChoice, LightSampler, Option
from slc.sphere_tree import SphereTree, copy_entry, copy_lanes, facing, in_range, light_records, lights_x, morton_ranks, sphere

#: Chosen by measurement on the scene zoo (benchmarks/slc_equal_time.py, docs/slc.md "Options and defaults").
DEFAULT_K = 6
DEFAULT_TOLERANCE = "auto"
DEFAULT_XI = "rqmc"
#: xi sets per pass of the shared-xi modes when ``sets='auto'`` (docs/slc.md: pass swing 0.08-0.13 measured),
#: fewer where sets x lights would exceed ``SET_BUDGET``: every pass refits every set's radii (O(sets x
#: lights)), which at 10^6 lights and 16 sets took longer than the rest of the pass.
DEFAULT_SETS, SET_BUDGET = 16, 1 << 20
#: The paper's method as this project first measured it: ``slc reproduce``'s talk rows use it.
PAPER = {"xi": "independent", "tolerance": 1.0, "k": 2, "sets": 1, "range_scale": "none", "range_shape": "sphere"}
#: Per-point modes -> their ``HierarchicalRR`` walk.
PER_POINT = {"hierarchical": "tog", "poisson": "poisson"}
XI_MODES = ranges.XI_MODES + tuple(PER_POINT)
#: Expected survivors at the median pilot point for ``tolerance='auto'`` (docs/slc.md).
AUTO_TARGET = 6.0
#: Camera first hits of the pilot, and the tolerance used when the pilot sees nothing.
PILOT_POINTS, FALLBACK_TOLERANCE = 512, 1.0
#: Targets of the choice among survivors (module docstring).
TARGETS = ("distance", "cone")
#: A one-sided light's survival region (``range_shape``): the sphere of its range, only the lights behind
#: the point culled (``sphere``, the paper's), or its range times the square root of its emission cosine
#: bound (``cosine``, ``sphere_tree.in_cone``). On the scene zoo the two tie on the median scene and the
#: sphere's worst scene is never more than 1 % worse than the cosine's (1.00-1.08x the best baseline's
#: rmse@1s against 1.01-2.19x, string lights), docs/slc.md "The emission cosine in the ranges"; ``auto``
#: measures both.
RANGE_SHAPES = ("sphere", "cosine")
DEFAULT_RANGE_SHAPE = "sphere"
#: How a path vertex scales the ranges (``range_scale``: ``throughput`` or ``none``; docs/slc.md).
RANGE_SCALES = ("throughput", "none")
DEFAULT_RANGE_SCALE = "throughput"
#: Lights per xi set tested apart from the sphere tree in a pass, on average (``SphereTree.refit``):
#: those whose range is above q r_t, q = sqrt(live lights / APART_LIGHTS), at least APART_MIN_Q; at
#: most APART_SLOTS per set (docs/slc.md).
APART_LIGHTS, APART_MIN_Q, APART_SLOTS = 8, 2.0, 32
#: The tree's nodes of one normal test it (``sphere_tree``) where a walk at the first hits of up to
#: FACING_POINTS pilot points visits at most FACING_KEEP of the nodes it visits without the test: a
#: node's test costs more, so fewer nodes must pay for it (with the cosine's ranges, on the zoo's alleys of
#: blade signs a walk visited 0.53x the nodes and a pass took 0.8x the time, on façades 0.87x and 1.02-1.05x).
FACING_KEEP, FACING_POINTS = 0.75, 1024
#: Consecutive lanes that use one xi set at a draw (``set_lanes``, ``pick_copy``): 1, a set per pixel
#: sample. 8, a packet of Dr.Jit's LLVM backend on AVX2, walks the same nodes in every lane of a packet
#: (a pass 0.88-0.96x the time on the zoo) but correlates neighbouring pixels' noise along rows, which
#: OIDN then leaves in the image (denoised RMSE 1.07-1.33x; docs/slc.md).
SET_LANES = 1


def pilot_points(scene, count=PILOT_POINTS):
    """Camera first hits through a grid of about ``count`` pixel centres (numpy (n, 3))."""
    sensor = scene.sensors()[0]
    w, h = (int(v) for v in sensor.film().crop_size())
    gw = max(1, int(round(np.sqrt(count * w / h))))
    gh = max(1, int(round(count / gw)))
    idx = dr.arange(mi.UInt32, gw * gh)
    pos = mi.Point2f((mi.Float(idx % gw) + 0.5) / gw, (mi.Float(idx // gw) + 0.5) / gh)
    ray, _ = sensor.sample_ray(0.0, 0.5, pos, mi.Point2f(0.5))
    si = scene.ray_intersect(ray)
    ok = np.array(si.is_valid())
    return np.stack([np.array(v) for v in (si.p.x, si.p.y, si.p.z)], 1)[ok].astype(np.float64)


def calibrated_ranges(lights, tolerance, exposure=1.0, pilot=None, target_survivors=AUTO_TARGET, bounds=None):
    """-> (eps, r_t per light, numpy): eps given, or for ``'auto'`` from the pilot's points
    (``FALLBACK_TOLERANCE`` without any), counting survivors with the emission cosine of the
    one-sided lights of ``bounds`` (``light_bounds``; None: ranges without it, the per-point modes');
    r_t = 0 for lights without intensity."""
    I = lights.np_intensity
    if tolerance == "auto":
        pts = np.zeros((0, 3)) if pilot is None else pilot
        eps = ranges.calibrate_tolerance(pts, lights.np_center, lights.np_radius, I, exposure, target_survivors,
                                         normals=None if bounds is None else bounds.axis,
                                         one_sided=None if bounds is None else bounds.theta_o < np.pi)
        tolerance = FALLBACK_TOLERANCE if eps is None else eps
    alpha = ranges.alpha_from_tolerance(I, float(tolerance), exposure)
    with np.errstate(divide="ignore"):
        return float(tolerance), np.where(I > 0, ranges.threshold_range(alpha), 0.0)


OPTIONS = (
    Option("k", A.positive_int, DEFAULT_K, "most lights kept per shading point by the reservoir"),
    Option("tolerance", A.tolerance, DEFAULT_TOLERANCE,
           "largest error one light may add, epsilon_max, in display units after --exposure; 'auto': chosen by "
           "a pilot at the camera's first hits so that a typical point keeps about --target-survivors lights "
           "(the value used is in the JSON)"),
    Option("target_survivors", A.positive_float, AUTO_TARGET,
           "expected survivors at the median pilot point when --tolerance is auto"),
    Option("xi", str, DEFAULT_XI,
           "how survival is drawn: independent (the paper's: one xi per light per pass, shared by every pixel), "
           "rqmc (the same, xi on a golden-ratio sequence over passes), hierarchical (per-point Russian roulette "
           "down a static tree, TOG 2019: no shared decision, but lights of one subtree survive together), "
           "poisson (the same walk, every light survives independently); hierarchical and poisson lost to rqmc "
           "at equal time (docs/slc.md) and are kept to compare", XI_MODES),
    Option("sets", A.positive_int_or_auto, "auto",
           f"xi sets per pass for independent and rqmc: each shading point uses one of them, chosen at random, "
           f"so that points share fewer decisions (one tree copy is refit per set, so memory and refit time grow "
           f"with sets x lights); auto: {DEFAULT_SETS} for those two (fewer above {SET_BUDGET // DEFAULT_SETS} lights: "
           f"sets x lights <= {SET_BUDGET}), 1 for the per-point modes"),
    Option("set_lanes", A.positive_int, SET_LANES,
           "consecutive lanes (pixels along a row at one sample per pixel) that use one xi set at a draw, independent "
           "and rqmc with more than one set: 1, a set per pixel sample; 8 (a CPU packet) walks the same tree nodes "
           "in neighbouring lanes, so a pass is cheaper, but their noise is correlated along rows (streaks, which "
           "a denoiser leaves in the image); the per-pixel variance is the same", experimental=True),
    Option("culling", str, "tree",
           "how survivors are found: tree (a walk of the bounding-sphere tree) or naive (every light tested; "
           "the tree's reference)", ("tree", "naive"), experimental=True),
    Option("reservoir", str, "uniform",
           "how the reservoir keeps survivors: uniform (k of them, each weighted max(1, |S|/k)) or "
           "weighted (one, chosen in proportion to its target weight w_j, weighted W / w_j)", ("uniform", "weighted"),
           experimental=True),
    Option("target", str, "distance",
           "the target weight that chooses among survivors: distance (unshadowed I / d^2) or cone (the light "
           "BVH's one-light importance, with the emission and receiver cosines bounded over the light's sphere)",
           TARGETS, experimental=True),
    Option("range_scale", str, DEFAULT_RANGE_SCALE,
           "how a path vertex scales the light ranges (independent and rqmc): throughput: by the square root of "
           "the path throughput's largest channel, at most 1, so that a culled light adds at most the tolerance to "
           "the pixel at every bounce (camera first hits keep their ranges; later vertices keep fewer lights and "
           "walk fewer nodes; not with no more lights than --target-survivors); none: every vertex uses the ranges "
           "of a first hit", RANGE_SCALES),
    Option("range_shape", str, DEFAULT_RANGE_SHAPE,
           "where a one-sided (triangle) light survives, independent and rqmc: sphere: within the sphere of its "
           "range, only lights behind the point culled (the paper's); cosine: within its random range times the "
           "square root of the bound on its emission cosine towards the point, so that lights seen edge-on survive "
           "less often (the auto tolerance counts survivors the same way; better on facades of windows, worse on "
           "string lights: docs/slc.md)", RANGE_SHAPES),
    Option("shadow_rays", str, "all",
           "shadow rays per draw: all (one per kept light) or one (to one kept light, picked in proportion to its "
           "unshadowed contribution and weighted by their sum over its own: resampled importance sampling)",
           ("all", "one"), experimental=True),
    Option("exposure", A.positive_float, 1.0, "camera exposure E: scales the PNG and, for slc, the light ranges"),
    LIGHT_SAMPLES,
)


class SLCSampler(LightSampler):
    name = "slc"
    OPTIONS = OPTIONS
    TAKES_SCENE = True

    def __init__(self, lights, k=DEFAULT_K, tolerance=DEFAULT_TOLERANCE, exposure=1.0,
                 culling="tree", reservoir="uniform", xi=DEFAULT_XI, scene=None, target_survivors=AUTO_TARGET,
                 target="distance", pilot=None, calibrated=None, sets="auto", light_samples=1, shadow_rays="all",
                 range_scale=DEFAULT_RANGE_SCALE, range_shape=DEFAULT_RANGE_SHAPE, set_lanes=SET_LANES):
        super().__init__(lights, light_samples)
        if k <= 0:
            raise ValueError(f"k must be a positive integer, got {k}")
        if culling not in ("tree", "naive"):
            raise ValueError(f"culling must be 'tree' or 'naive', got {culling!r}")
        if xi not in XI_MODES:
            raise ValueError(f"xi must be one of {', '.join(XI_MODES)}, got {xi!r}")
        if reservoir not in ("uniform", "weighted"):
            raise ValueError(f"reservoir must be 'uniform' or 'weighted', got {reservoir!r}")
        if target not in TARGETS:
            raise ValueError(f"target must be one of {', '.join(TARGETS)}, got {target!r}")
        if shadow_rays not in ("all", "one"):
            raise ValueError(f"shadow_rays must be 'all' or 'one', got {shadow_rays!r}")
        if range_shape not in RANGE_SHAPES:
            raise ValueError(f"range_shape must be one of {', '.join(RANGE_SHAPES)}, got {range_shape!r}")
        if range_scale not in RANGE_SCALES:
            raise ValueError(f"range_scale must be one of {', '.join(RANGE_SCALES)}, got {range_scale!r}")
        self.one_ray = shadow_rays == "one"
        I = lights.np_intensity
        if sets == "auto":
            sets = 1 if xi in PER_POINT else int(np.clip(SET_BUDGET // max(1, int(np.sum(I > 0))), 1, DEFAULT_SETS))
        if sets <= 0 or (sets > 1 and xi in PER_POINT):
            raise ValueError(f"sets must be a positive integer, and 1 for xi={xi} (its draws are per point), "
                             f"got {sets}")
        self.np_live = np.nonzero(I > 0)[0].astype(np.uint32)
        if len(self.np_live) == 0:
            raise ValueError("stochastic light culling needs at least one light with positive intensity")
        #: No more live lights than k with the auto tolerance: nothing to cull (the pilot's eps keeps every
        #: light at every pilot point), so every light is connected at every vertex with p = 1, without
        #: ranges, tree or walk: the exhaustive estimate (zoo-dark-1, one light, paid 1.6x uniform's pass).
        self.every = tolerance == "auto" and len(self.np_live) <= k
        #: Ranges times sqrt(min(1, max beta)) at each vertex (``scale``), where culling can save work: not in
        #: the per-point modes, nor with no more lights than the target survivors (a dark room of one light
        #: would only trade its p = 1 for variance).
        self.scaled = (range_scale == "throughput" and xi not in PER_POINT and not self.every
                       and len(self.np_live) > float(target_survivors))
        self.tolerance_rule, self.pilot_size = ("auto", 0) if tolerance == "auto" else ("given", None)
        self.target_survivors = float(target_survivors)
        if tolerance == "auto":
            pilot = pilot_points(scene) if pilot is None and scene is not None else pilot
            self.pilot_size = 0 if pilot is None else len(pilot)
        # Shared-xi modes skip lights that face away from x (an exact zero: sphere_tree) and, with the
        # cosine shape, scale each one-sided light's range by its emission cosine (``sphere_tree.in_cone``).
        bounds = None if xi in PER_POINT else light_bounds(lights)
        #: Whether the two range shapes render differently here: a live one-sided light, and ranges in
        #: use (shared xi, not every light connected); and whether the ranges hold the emission cosine.
        self.one_sided = bounds is not None and not self.every and bool(np.any(bounds.theta_o[self.np_live] < np.pi))
        self.cosine = self.one_sided and range_shape == "cosine"
        # ``calibrated``: calibrated_ranges' result for these options and pilot, when the caller has it.
        self.tolerance, self.np_rt = calibrated or calibrated_ranges(lights, tolerance, exposure, pilot,
                                                                     target_survivors,
                                                                     bounds if self.cosine else None)
        self.r_t = mi.Float(self.np_rt.astype(np.float32))
        self.live = mi.UInt32(self.np_live)
        self.target = target
        self.cones = BoundsTable(light_bounds(lights) if bounds is None else bounds) if target == "cone" else None
        self.culling, self.xi, self.sets, self.set_lanes = culling, xi, int(sets), int(set_lanes)
        self.spheres = light_records(lights.center, lights.radius)  # (centre, R) per light: one packet gather
        self.tree = self.hrr = self.facing = None
        if culling == "tree" and not self.every:
            self.tree = SphereTree(lights.np_center, self.np_live, copies=self.sets, radii=lights.np_radius,
                                   normals=None if bounds is None else bounds.axis,
                                   cone_angles=None if bounds is None else bounds.theta_o, ranges=self.np_rt,
                                   apart_slots=0 if xi in PER_POINT else APART_SLOTS, cosine=self.cosine)
            if xi in PER_POINT:
                self.hrr = HierarchicalRR(self.tree, lights.np_center, lights.np_radius, self.np_rt, PER_POINT[xi])
        #: Each live light's rank in the Morton order of their centres (the tree's, which sorted them
        #: already): rqmc's strata and the halves (``ranges.phases``, ``ranges.half``).
        self.rank = None
        if xi not in PER_POINT and not self.every:
            self.rank = np.zeros(len(I), np.uint32)
            self.rank[self.np_live] = (morton_ranks(lights.np_center[self.np_live]) if self.tree is None
                                       else self.tree.morton_rank)
        #: The mass given the other half's survivors (``_keep``): shared xi, the halves independent, and
        #: each survivor kept with probability min(1, k / |S|) (the uniform reservoir).
        self.conditional = reservoir == "uniform" and self.rank is not None
        self.group = mi.UInt32(ranges.half(self.rank).astype(np.uint32)) if self.conditional else None
        live = len(self.np_live)  # a half's survivors, scaled to every other light (``_keep``)
        self.spread = ((live - 1) / (live // 2), (live - 1) / (live - live // 2)) if live > 1 else (0.0, 0.0)
        # No more slots than live lights: |S| never exceeds them, so the estimate is the same and a
        # connection slot no lane can fill costs nothing (a room of one light paid 1.2x for six).
        self.res = (reservoirs.Uniform(min(k, live), self.group) if reservoir == "uniform"
                    else reservoirs.Weighted())
        self.slots = len(self.np_live) if self.every else self.res.slots
        if bounds is not None:  # each light's normal and one-sided flag, as leaves hold them
            self.facing = records(tuple(mi.Float(np.ascontiguousarray(a, np.float32))
                                        for a in (*bounds.axis.T, bounds.theta_o < np.pi)))
        self.range = None
        # The tree takes its ranges in leaf order (``ranges.XiDraws``); brute force by light index.
        self.order = None if self.tree is None else self.tree.leaf_lights
        rt = self.np_rt if self.order is None else self.np_rt[self.order]
        self.rt_ordered = upload(mi.Float64, rt)
        q = max(APART_MIN_Q, math.sqrt(len(self.np_live) / APART_LIGHTS))
        self.apart_above = upload(mi.Float, (q * rt).astype(np.float32))
        self.draws = None
        self.begin_pass(0, 0)
        #: Whether the tree's nodes of one normal test it (``_choose_facing``), and the nodes per walk
        #: at the pilot points with and without.
        self.node_facing, self.facing_visits = None, None
        if self.tree is not None and self.tree.facing_nodes and self.hrr is None:
            if pilot is None and scene is not None:
                pilot = pilot_points(scene)
            self._choose_facing(pilot)

    def _choose_facing(self, points):
        """Keep the node test of orientation only where it pays (FACING_KEEP): the nodes visited
        per walk at ``points`` (camera first hits; None: keep it), with the test and without."""
        if points is None or not len(points):
            self.node_facing = True
            return
        pts = np.asarray(points)[::max(1, len(points) // FACING_POINTS)]
        x = mi.Point3f(*(mi.Float(pts[:, i].astype(np.float32)) for i in range(3)))
        visits = []
        for on in (True, False):
            self.tree.set_facing(on)
            smp = mi.load_dict({"type": "independent"})
            smp.seed(0, len(pts))
            _, visited = self.survivors(x, smp, mi.Bool(True))
            visits.append(float(np.mean(np.array(visited))))
        self.node_facing, self.facing_visits = visits[0] <= FACING_KEEP * visits[1], visits
        self.tree.set_facing(self.node_facing)

    def begin_pass(self, seed, pass_index):
        """Shared-xi modes: new xi for every light, new random ranges, refit the tree.
        Per-point roulette has no per-pass state (its uniforms are the points' own), nor has
        connecting every light."""
        if self.xi in PER_POINT or self.every:
            return
        # The sets' choice (``pick_copy``): a stream of its own, independent of every xi.
        key = np.random.default_rng([int(seed) & 0xFFFFFFFF, int(pass_index), 0x5E75]).integers(1 << 32)
        self.set_key = dr.opaque(mi.UInt32, int(key))
        if self.draws is None or self.draws.seed != int(seed):
            self.draws = ranges.XiDraws(len(self.np_rt), seed, self.xi, self.order, self.rank)
        rng = ranges.set_ranges(self.rt_ordered, self.draws(pass_index), self.sets)  # light-major, as the tree's copies
        if self.tree is not None:  # the tree keeps the ranges in its leaves
            light, m = copy_lanes(dr.width(self.apart_above), self.sets)
            above = self.apart_above if m is None else dr.gather(mi.Float, self.apart_above, light)
            self.tree.refit(rng, leaf_order=True, apart=rng > above)
        else:
            self.range = rng

    # -- the estimator pieces -------------------------------------------------------------------
    def scale(self, throughput):
        """The vertex's range scale s = sqrt(min(1, max channel of the path throughput)) (None: 1).

        A light culled at a vertex of throughput beta would have added beta times what it adds at a
        first hit, so ranges r_t sqrt(beta) keep the paper's tolerance: at most eps per culled light
        in the pixel. Ranges only shrink (Russian roulette can lift beta above 1)."""
        if not self.scaled or throughput is None:
            return None
        return dr.sqrt(dr.clip(dr.max(throughput), 0.0, 1.0))

    def survival(self, x, index, active, dist=None, scale=None):
        """p_i(x) for the conservative sphere of light ``index`` (``dist`` = |x - c_i| if known),
        the ranges times ``scale`` (None: 1): min(1, s^2 r_t^2 c / d^2), c the emission cosine bound
        of a one-sided light in the shared-xi modes (``sphere_tree.in_cone``), else 1."""
        center, radius = sphere(self.spheres, index, active)
        if dist is None:
            dist = dr.norm(x - center)
        d = ranges.sphere_distance(dist, radius)
        r_t = dr.gather(mi.Float, self.r_t, index, active)
        s = None
        if self.cosine:  # ranges times the emission cosine bound (sphere_tree.in_cone)
            f = dr.gather(mi.Vector4f, self.facing, index, active)
            s = facing(x, center, radius, mi.Vector3f(f.x, f.y, f.z), f.w > 0)
        return ranges.survival_probability(d, r_t if scale is None else scale * r_t, s)

    def _target(self, x, n, index, dist, active, scale=None):
        """Weighted reservoir's w_j over p_j: unshadowed I_j / dist^2 (``distance``), or the light's
        cone-bounded importance at (x, n) (``cone``); either is > 0 wherever light j can contribute."""
        p = self.survival(x, index, active, dist, scale)
        if self.cones is not None:
            w = self.cones.importance(index, x, n, active) / p
        else:
            lights = self.lights
            d2 = dr.maximum(dr.square(dist), dr.square(dr.gather(mi.Float, lights.radius, index, active)) + 1e-12)
            w = dr.gather(mi.Float, lights.intensity, index, active) / d2 / p
        return dr.select(p > 0, w, 0.0)

    def pick_copy(self, sampler, width, vertex=None):
        """Each of ``width`` lanes' xi set (None with one set): one set, uniform, per ``set_lanes``
        consecutive lanes and draw, hashed from the pass's key and ``vertex`` (``draw``'s); in a block
        of several lanes, the ``sampler.sample_count()`` consecutive lanes of one pixel (Mitsuba's
        wavefront of a pass) take consecutive sets from the block's. A set is chosen independently of
        every set's xi, so each lane's estimate stays unbiased; the lanes of a packet that share a set
        walk its radii and so mostly the same nodes (docs/slc.md)."""
        if self.sets == 1:
            return None
        lane = dr.arange(mi.UInt32, width)
        u = mi.sample_tea_float32(lane // self.set_lanes, self.set_key + (0 if vertex is None else vertex))
        first = dr.minimum(mi.UInt32(u * self.sets), self.sets - 1)
        samples = max(1, int(sampler.sample_count()))
        return first if samples == 1 or self.set_lanes == 1 else (first + lane % samples) % self.sets

    def survivors(self, x, sampler, active, n=None, copy=None, scale=None):
        """Walk (tree or every light) and fill the reservoir -> (reservoir state, nodes visited);
        ``n``, the shading normal, is needed by the ``cone`` target only; ``copy``: the xi set
        (``pick_copy``; drawn here if not given); ``scale``: the vertex's range scale (``scale``)."""
        res = self.res
        weighted = isinstance(res, reservoirs.Weighted)

        targeted = weighted or self.cones is not None  # the target needs |x - c| at every survivor

        rand = Counter(sampler, active)  # the offers' uniforms, drawn before the walk
        per_point = self.xi in PER_POINT  # their walk takes its roulette's uniforms from the sampler in the state

        def visit(state, light, hit, dist):
            w = self._target(x, n, light, dist, hit, scale) if targeted else None
            if not weighted and w is not None:
                hit = hit & (w > 0)  # the uniform reservoir offers only lights that can reach x
            if per_point:
                return res.offer(state[:-1], light, hit, w, rand) + state[-1:]
            return res.offer(state, light, hit, w, rand)

        state = res.initial() + ((sampler,) if per_point else ())
        if copy is None:
            copy = self.pick_copy(sampler, max(dr.width(x), dr.width(active)))
        if self.hrr is not None:
            state, visited = self.hrr.walk(x, visit, state, active)
        elif self.tree is not None:
            state, visited = self.tree.walk(x, visit, state, active, copy, distance=targeted, scale=scale)
        else:
            state, visited = self._naive(x, visit, state, active, copy, scale)
        return (state[:-1] if per_point else state), visited

    def _naive(self, x, visit, state, active, copy=None, scale=None):
        live, n = self.live, len(self.np_live)

        def body(i, state):
            lid = dr.gather(mi.UInt32, live, i)
            if self.xi in PER_POINT:  # this point's own roulette per light, 46-bit uniform
                smp = state[-1]
                dist = dr.norm(x - sphere(self.spheres, lid)[0])
                hit = HierarchicalRR.below(HierarchicalRR.uniform(smp), self.survival(x, lid, mi.Bool(True), dist))
                state = state[:-1] + (smp,)
            else:
                hit, dist = self._naive_hit(x, lid, copy, scale=scale)
            return i + 1, visit(state, lid, hit, dist)

        i, state = dr.while_loop(state=(dr.select(active, mi.UInt32(0), mi.UInt32(n)), state),
                                 cond=lambda i, state: i < n, body=body, labels=("i", "state"),
                                 label="slc_naive")
        return state, mi.UInt32(n)

    def _naive_hit(self, x, lid, copy, active=True, scale=None):
        """-> (light ``lid``'s random sphere holds x and it does not face away, |x - c|): the shared-xi
        test of every light, as the tree's leaves test it (ranges times ``scale``)."""
        center, radius = sphere(self.spheres, lid, active)
        d2 = dr.squared_norm(x - center)
        dist = dr.sqrt(d2)
        r = dr.gather(mi.Float, self.range, copy_entry(lid, self.sets, copy), active)
        r = r if scale is None else scale * r
        f = dr.gather(mi.Vector4f, self.facing, lid, active)
        s = facing(x, center, radius, mi.Vector3f(f.x, f.y, f.z), f.w > 0)
        return active & in_range(d2, radius, r) & lights_x(dist, radius, r, s, self.cosine), dist

    def _keep(self, count, odd, light, active):
        """min(1, k / (n + 1)): light i's (``light``'s) chance to be kept were n the other survivors,
        with n the survivors of the other half (``count`` all of them, ``odd`` those of half 1) times
        (live lights - 1) / that half's lights. Those survivals are independent of i's
        (``ranges.phases``), so a mass built on them keeps MIS unbiased while rqmc stratifies the
        lights of one half (``samplers.base``)."""
        one = dr.gather(mi.UInt32, self.group, light, active) == 1
        other = mi.Float(dr.select(one, count - odd, odd)) * dr.select(one, self.spread[1], self.spread[0])
        return dr.minimum(1.0, self.res.k / (other + 1.0))

    # -- the sampler interface ------------------------------------------------------------------
    def draw(self, x, n, sampler, active, throughput=None, vertex=None):
        """With the uniform reservoir and shared xi, a kept light's mass is N p_i ``_keep`` and ``drawn``
        is (|S|, half 1's survivors) for the BSDF side; otherwise the mass is N p_i. p_i uses the
        ranges scaled by the path ``throughput`` at x (``scale``), and ``drawn`` keeps that scale."""
        if self.every:  # every live light, p = 1: weight 1, mass N
            one, m = dr.select(active, 1.0, 0.0), mi.Float(self.light_samples)
            return [LightChoice(dr.full(mi.UInt32, int(i), dr.width(active)), one, m, active)
                    for i in self.np_live], ()
        copy, scale = self.pick_copy(sampler, max(dr.width(x), dr.width(active)), vertex), self.scale(throughput)
        state, _ = self.survivors(x, sampler, active, n, copy, scale)
        out = []
        for light, c, ok in self.res.kept(state):
            ok = active & ok
            p = self.survival(x, light, ok, scale=scale)
            m = self.light_samples * p
            if self.conditional:
                m *= self._keep(state[0], state[-1], light, ok)
            out.append(LightChoice(light, dr.select(ok & (p > 0), c / p, 0.0), m, ok))
        return out, self._drawn(state[0], state[-1], scale)

    def undrawn(self):
        return self._drawn(mi.UInt32(0), mi.UInt32(0), mi.Float(1.0))

    def _drawn(self, count, odd, scale):
        """What ``mass`` needs of a draw: (|S|, half 1's survivors) with the conditional mass, then
        the range scale if ranges are scaled."""
        out = (count, odd) if self.conditional else ()
        return out + ((mi.Float(1.0) if scale is None else scale,) if self.scaled else ())

    def sample(self, x, n, sampler, active):
        return self.draw(x, n, sampler, active)[0]

    def mass(self, x, n, index, active, drawn=()):
        """N p_i(x), times ``_keep`` given the draw's counts with the uniform reservoir and shared xi;
        0 for zero-intensity lights (r_t = 0)."""
        if len(drawn) != 2 * self.conditional + self.scaled:
            raise ValueError("slc's mass needs the draw at x (draw's second result)")
        scale = drawn[-1] if self.scaled else None
        if self.every:
            return self.light_samples * dr.select(dr.gather(mi.Float, self.r_t, index, active) > 0, 1.0, 0.0)
        p = self.survival(x, index, active, scale=scale)
        if not self.conditional:
            return self.light_samples * p
        return self.light_samples * p * self._keep(drawn[0], drawn[1], index, active)

    def stats(self):
        s = {"culling": "every light" if self.every else self.culling, "reservoir": type(self.res).__name__.lower(),
             "slots": self.slots, "target": self.target, "shadow_rays": "one" if self.one_ray else "all",
             "range_scale": "throughput" if self.scaled else "none",
             "range_shape": "cosine" if self.cosine else "sphere",
             "xi": self.xi, "sets": self.sets, "set_lanes": self.set_lanes, "tolerance": self.tolerance, "tolerance_rule": self.tolerance_rule,
             "mean_threshold_range": float(self.np_rt[self.np_live].mean())}
        if self.tolerance_rule == "auto":
            s.update(pilot_points=self.pilot_size, target_survivors=self.target_survivors)
        if self.tree is not None:
            s.update(tree_nodes=self.tree.num_nodes, tree_depth=self.tree.depth,
                     tree_build_seconds=self.tree.build_seconds, facing_nodes=self.tree.facing_nodes,
                     facing_test=bool(self.node_facing))
            if self.facing_visits is not None:
                s.update(facing_visits_with=self.facing_visits[0], facing_visits_without=self.facing_visits[1])
        return s
