"""Random light ranges: the mathematics of stochastic light culling (paper section 3).

Fall-off f(l) = 1/l^2. A light with maximum intensity I is evaluated at distance l with the
survival probability p(l) = min(f(l)/alpha, 1); inside the threshold range r_t = f^-1(alpha) =
1/sqrt(alpha) it is always evaluated. Drawing one xi ~ U[0,1) per light per pass gives the random
range r = r_t / sqrt(1 - xi): the light survives at x iff l < r, which happens with probability
exactly p(l). Dividing the survivor's contribution by p(l) keeps the estimate unbiased.

The functions work on numpy arrays and on Dr.Jit arrays alike (they use only arithmetic and
``minimum``/``maximum`` from the module of their argument).
"""
import functools
import math

import numpy as np

from slc.backend import dr, mi, upload

#: Largest error one VPL may add, in display units (the paper's epsilon_max): the default of
#: ``slc vpl``. The talk used 0.0005; 0.00025 keeps SLC's error within 1.5x no culling's in both
#: built-in VPL scenes at 65,536 VPLs with shading still > 25x faster (benchmarks/vpl_tolerance.py).
VPL_TOLERANCE = 0.00025


def _lib(x):
    return np if isinstance(x, (np.ndarray, float, int, np.floating)) else dr


def alpha_from_tolerance(intensity, tolerance=VPL_TOLERANCE, exposure=1.0):
    """alpha_i = 2*pi*eps / (E * I_i), so that r_t^2 = E * I_i / (2*pi*eps).

    Beyond its threshold range a light's fall-off 1/l^2 is, in expectation, replaced by alpha:
    a survivor adds I*alpha after the 1/p weight. Tying alpha to the exposed intensity E*I keeps
    that extra (noisy) contribution near eps in display units for a diffuse receiver, whatever
    the light's power. The talk's code uses one global alpha with r_t^2 = lum(L)/(pi*alpha); the
    two agree up to the constant. Zero-intensity lights get alpha = inf (range 0: never used).
    """
    if not (tolerance > 0 and math.isfinite(tolerance)):
        raise ValueError(f"tolerance must be a positive finite number, got {tolerance}")
    if not (exposure > 0 and math.isfinite(exposure)):
        raise ValueError(f"exposure must be a positive finite number, got {exposure}")
    if _lib(intensity) is dr:  # a device array: its own precision
        return 2.0 * math.pi * tolerance / (exposure * intensity)
    intensity = np.asarray(intensity, dtype=np.float64)
    with np.errstate(divide="ignore"):
        return 2.0 * math.pi * tolerance / (exposure * intensity)


def threshold_range(alpha):
    """r_t = f^-1(alpha) = 1/sqrt(alpha): inside it the survival probability is 1."""
    return 1.0 / _lib(alpha).sqrt(alpha)


def random_range(r_t, xi):
    """r = r_t / sqrt(1 - xi), xi ~ U[0,1): the range drawn by Russian roulette (``radius2``)."""
    return r_t / _lib(xi).sqrt(1.0 - xi)


def draw_xi(num_lights, seed, pass_index):
    """One uniform xi per light for one pass, shared by every shading point of that pass.

    Seeded by (seed, pass) so that a pass can be replayed exactly, and new every pass so that
    passes average to the exact sum ("unbiased coherent sampling").
    """
    rng = np.random.default_rng([int(seed) & 0xFFFFFFFF, int(pass_index)])
    return rng.random(num_lights, dtype=np.float32)


#: Golden-ratio conjugate (sqrt(5) - 1) / 2: the pass step of the rank-1 lattice in ``one_minus_xi``.
GOLDEN = 0.6180339887498949
#: rqmc's step between the phases of consecutive lights of one half (``phases``): floor((sqrt(2) - 1) 2^64),
#: an irrational other than the pass step, in 64-bit fixed point.
STRATUM_STEP = math.isqrt(2 << 128) - (1 << 64)
#: How the per-light uniforms of the path tracer's SLC are drawn (``one_minus_xi``).
XI_MODES = ("independent", "rqmc")
_FLOAT32_MAX = float(np.finfo(np.float32).max)


def one_minus_xi(num_lights, seed, pass_index, mode="independent", strata=None):
    """v_i = 1 - xi_i in (0, 1], float64, one per light for one pass (the path tracer's ranges).

    float64 matters: a float32 xi moves in steps of 2^-24, which caps every range at 4096 r_t
    and quantises survival (E[1{survive}/p] = (ceil(p 2^24) - 1) / (p 2^24), -4 % at p = 1e-6).
    With numpy's 53-bit uniforms v has steps of 2^-53.

    * ``independent`` (the paper's): a new uniform per light per pass, seeded by (seed, pass).
    * ``rqmc``: xi_i,pass = frac(phi_i + pass g), g the golden-ratio conjugate, with phases
      stratified across lights (``phases``; ``strata``: each light's rank, by default its index).
      Each pass's xi_i is exactly uniform (a rotation of a uniform), so each pass stays unbiased;
      over N passes each light's xi fill [0, 1) like a rank-1 lattice, so its survival count at any
      x stays within a few of N p_i(x).
    """
    return np.array(XiDraws(num_lights, seed, mode, strata=strata)(pass_index))


def half(strata):
    """The half (0 or 1) of each light of rank ``strata`` (``phases``): the two halves' xi are
    independent, which is what lets a light's MIS mass count the survivors of the other half."""
    return np.asarray(strata, np.int64) & 1


def phases(seed, strata):
    """rqmc's phases: lights of even and of odd rank s_i (``strata``: neighbours in space get nearby
    ranks) form two halves, and phi_i = frac(U_h + floor(s_i / 2) a) with one uniform U_h per half
    (seeded by ``seed`` alone) and a = sqrt(2) - 1, exactly: in 64-bit fixed point (the multiple of a
    wrapping mod 2^64), then the top 53 bits as a float64 in [0, 1). Each phi_i is uniform (a
    rotation by U_h), the halves are independent, and within a half lights j ranks apart have phases
    a fixed j a mod 1 apart, spread over [0, 1) like a Kronecker sequence: of m nearby lights of
    similar p about m p survive, not a binomial number of them."""
    u = np.random.default_rng([int(seed) & 0xFFFFFFFF, 0x9E37]).integers(0, 1 << 64, size=2, dtype=np.uint64,
                                                                          endpoint=False)
    s = np.asarray(strata, np.uint64)
    with np.errstate(over="ignore"):
        fixed = (s >> np.uint64(1)) * np.uint64(STRATUM_STEP) + u[half(strata)]
    return (fixed >> np.uint64(11)).astype(np.float64) * 2.0 ** -53


class XiDraws:
    """``one_minus_xi`` of every pass of one render (``seed``), for the lights ``order`` in that
    order (None: all, by index), as Dr.Jit float64: the same values, ``one_minus_xi(...)[order]``;
    ``strata``: rqmc's rank of every light, by index (None: its index).

    A render's passes share rqmc's phases phi, so they are drawn (and put in ``order``) once; the
    sphere tree takes its ranges in leaf order, which makes its refit read and write memory in
    sequence (at 10^6 lights, gathering the ranges by light index took 20 ms of a 190 ms pass)."""

    def __init__(self, num_lights, seed, mode="independent", order=None, strata=None):
        if mode not in XI_MODES:
            raise ValueError(f"xi mode must be one of {XI_MODES}, got {mode!r}")
        self.num_lights, self.seed, self.mode, self.order = int(num_lights), int(seed), mode, order
        if mode == "rqmc":
            phi = phases(self.seed, np.arange(self.num_lights) if strata is None else strata)
            self.phase = upload(mi.Float64, phi if order is None else phi[order])

    def __call__(self, pass_index):
        if self.mode == "independent":
            u = np.random.default_rng([self.seed & 0xFFFFFFFF, int(pass_index), 64]).random(self.num_lights)
            return upload(mi.Float64, 1.0 - (u if self.order is None else u[self.order]))  # u in [0, 1) -> v in (0, 1]
        # Any fixed shift of phi keeps each xi uniform; pass * g mod 1 is that shift here (opaque: a new
        # literal would compile a new kernel every pass). u = phi + shift is below 2, so its fraction is
        # u or u - 1 (exact), and 1 - frac is 1 - u, or (1 - u) + 1 = 2 - u, both exact for u in [1, 2):
        # np.mod's value bit for bit.
        v = self.phase + dr.opaque(mi.Float64, math.fmod(int(pass_index) * GOLDEN, 1.0))
        w = 1.0 - v
        return dr.select(v >= 1.0, w + 1.0, w)


def rotate_sets(v, sets):
    """(sets, n) survival draws from one draw v in (0, 1]: set m gets v - m/sets, wrapped into (0, 1].

    Each set's v is again uniform (a fixed rotation of a uniform), with the same dependence across
    lights as v's, so each set alone is an unbiased pass; a light's ``sets`` values are a lattice of
    spacing 1/sets, so over the sets of one pass it survives at x within one of sets * p_i(x) times. Shading points
    spread over the sets therefore share only 1/sets of their decisions, and the pass's image mean
    no longer follows one draw per light. v - m/sets is exact where it is small (Sterbenz), so
    huge ranges keep v's float64 resolution.
    """
    v = np.asarray(v, np.float64)
    return np.stack([rotate_set(v, m, sets) for m in range(int(sets))])


def rotate_set(v, m, sets):
    """Set m of ``rotate_sets``: v - m/sets wrapped into (0, 1] (one set at a time: no (sets, n) array;
    an array m of the shape of v gives each its own set, as ``set_ranges`` uses it). numpy or Dr.Jit
    float64 v; Dr.Jit divides by an opaque ``sets``, since it turns a division by a literal into a
    multiplication by its reciprocal (not m/sets bit for bit)."""
    if _lib(v) is np:
        w = np.asarray(v, np.float64) - np.asarray(m) / int(sets)
        return np.where(w > 0, w, w + 1.0)
    w = v - mi.Float64(m) / dr.opaque(mi.Float64, int(sets))
    return dr.select(w > 0, w, w + 1.0)


def set_ranges(r_t, v, sets):
    """Dr.Jit float32 (n * sets) random ranges of every light in every set of ``rotate_sets``
    (light-major: light i's sets side by side, as the sphere tree's copies), the same values as
    ``range_from_survival(r_t, rotate_set(v, m, sets))`` for each set m, in one kernel (numpy's took
    most of a pass's refit time at a few thousand lights, and 8-22 ms a pass at 10^5-10^6). ``r_t``
    and ``v`` (float64, numpy or Dr.Jit) per light."""
    sets = int(sets)
    r_t, v = (a if isinstance(a, mi.Float64) else upload(mi.Float64, np.asarray(a, np.float64)) for a in (r_t, v))
    lane = dr.arange(mi.UInt32, dr.width(v) * sets)
    i, m = (lane, 0) if sets == 1 else (lane // sets, lane % sets)
    return mi.Float(range_from_survival(dr.gather(mi.Float64, r_t, i), rotate_set(dr.gather(mi.Float64, v, i), m, sets)))


def range_from_survival(r_t, v):
    """r = r_t / sqrt(v), v = 1 - xi in (0, 1], in float64, clamped to float32's largest value
    (the walk compares in float32; a clamped range still contains every finite point); numpy or
    Dr.Jit."""
    if _lib(v) is np:
        r_t, v = np.asarray(r_t, np.float64), np.asarray(v, np.float64)
    lib = _lib(v)
    return lib.minimum(r_t / lib.sqrt(v), _FLOAT32_MAX)


#: Lights the tolerance pilot sums over at most (``calibrate_tolerance``): more than every built-in scene has.
PILOT_LIGHTS = 1 << 16


def calibrate_tolerance(points, centers, radii, intensity, exposure=1.0, target=2.0, chunk=64,
                        max_lights=PILOT_LIGHTS, normals=None, one_sided=None):
    """The eps at which the median of ``points`` expects ``target`` survivors (the pilot's rule).

    With r_t,i^2 = E I_i / (2 pi eps), the expected number of survivors at x is
    N_x(eps) = sum_i min(1, a_i(x) / eps), a_i = E I_i c_i / (2 pi d_i(x)^2), d_i the distance to
    light i's sphere and c_i the bound on its emission cosine towards x for a light that is
    ``one_sided`` (of unit ``normals``; ``survival_probability``), 1 for any other: continuous and
    decreasing in eps. Per point, eps_x solves N_x(eps_x) = T
    exactly (with the m largest a_i clamped, eps = (sum of the others) / (T - m)), and
    median_x N_x(eps) = T at eps = median_x eps_x. Points with at least T lights at distance 0
    are satisfied by any eps (eps_x = inf; when they are the majority, the largest finite eps_x
    is used). With n <= T lights culling has nothing to remove: eps = the smallest a_i(x), so
    every pilot point keeps every light (p = 1). None when no point gives an eps.

    With more than ``max_lights`` lights the sum runs over a fixed random subset of m of them
    (each standing for n/m lights: N_x = T becomes the subset's N_x = T m / n), and chunks of
    points shrink so that one chunk's (points, lights) arrays stay near 2^19 entries: the pilot's
    time and memory stop growing with n (10^6 lights: 512 x 10^6 distances, ~8 GB of temporaries).
    """
    pts, c = np.asarray(points, np.float64), np.asarray(centers, np.float64)
    R, I = np.asarray(radii, np.float64), np.asarray(intensity, np.float64)
    live = I > 0
    nrm = np.zeros_like(c) if normals is None else np.asarray(normals, np.float64)
    one = np.zeros(len(c), bool) if one_sided is None else np.asarray(one_sided, bool)
    c, R, I, nrm, one = c[live], R[live], I[live], nrm[live], one[live]
    T = float(target)
    if len(I) > max_lights:
        keep = np.random.default_rng(0x5EED).choice(len(I), max_lights, replace=False)
        T *= max_lights / len(I)
        c, R, I, nrm, one = c[keep], R[keep], I[keep], nrm[keep], one[keep]
    chunk = max(1, min(int(chunk), (1 << 19) // max(1, len(I))))
    K = min(int(math.ceil(T)) + 1, len(I))
    scale = exposure * I / (2.0 * math.pi)
    eps = []
    for s in range(0, len(pts), chunk):
        v = pts[s:s + chunk, None, :] - c[None]
        d = np.maximum(np.linalg.norm(v, axis=2) - R, 0.0)
        with np.errstate(divide="ignore", invalid="ignore"):
            a = scale / (d * d)
            if one.any():
                f = np.einsum("pld,ld->pl", v, nrm) + R
                cos = cosine_bound(d, f)
                a = np.where(one[None], np.where(cos > 0, a * cos, 0.0), a)  # 0, not inf * 0, behind a light
        if len(I) <= T:
            eps.append(np.where(a > 0, a, np.inf).min(axis=1))  # lights facing away stay culled
            continue
        top = -np.sort(-np.partition(a, len(I) - K, axis=1)[:, len(I) - K:], axis=1)  # K largest
        inf = np.isinf(top)
        total = np.where(np.isinf(a), 0.0, a).sum(axis=1)
        best = np.full(len(a), np.nan)
        clamped = np.zeros(len(a))  # sum of the finite a among the m largest
        for m in range(K):
            if m > 0:
                clamped += np.where(inf[:, m - 1], 0.0, top[:, m - 1])
            if m >= T:
                break
            e = (total - clamped) / (T - m)
            upper = top[:, m - 1] if m else np.inf  # the m clamped lights have a >= eps
            ok = np.isnan(best) & ~inf[:, m] & (top[:, m] <= e) & (e <= upper)
            best[ok] = e[ok]
        best[np.isnan(best) & (inf.sum(axis=1) >= T)] = np.inf  # satisfied by any eps
        eps.append(best)
    eps = np.concatenate(eps) if eps else np.zeros(0)
    eps = eps[~np.isnan(eps) & (eps > 0)]
    if len(I) <= T and len(eps):
        return float(eps.min()) if np.isfinite(eps).any() else None
    if not len(eps) or not np.isfinite(eps).any():
        return None
    return float(min(np.median(eps), eps[np.isfinite(eps)].max()))


def survival_probability(dist, r_t, facing=None):
    """p(d) = min(r_t^2 / d^2, 1) (``computeRrPdf``). d = 0 gives 1. With ``facing`` (s of a one-sided
    light, ``sphere_tree.facing``; +inf for any other) the range is times the bound on its emission
    cosine, min(1, max(s, 0) / d): p = min(1, r_t^2 min(1, s / d) / d^2), 0 where the light faces away."""
    lib = _lib(dist)
    reach = r_t * r_t
    if facing is not None:
        reach = reach * cosine_bound(dist, facing)
    return lib.minimum(1.0, reach / lib.maximum(dist * dist, 1e-30))


def cosine_bound(dist, facing):
    """min(1, max(s, 0) / d): the bound on a one-sided light's emission cosine towards a point at
    distance d from its sphere (s: ``sphere_tree.facing``; +inf for any other light gives 1)."""
    lib = _lib(dist)
    return lib.minimum(1.0, lib.maximum(facing, 0.0) / lib.maximum(dist, 1e-30))


def sphere_distance(x_to_center, bound_radius):
    """d = max(|x - c| - R, 0): distance from x to a light's conservative bounding sphere.

    An area light is a union of point lights; every one of them lies within R of the centre c,
    so using d for all of them is conservative (p is never smaller than any point's own p).
    """
    return _lib(x_to_center).maximum(x_to_center - bound_radius, 0.0)


@functools.lru_cache(maxsize=None)
def bayer(levels):
    """The 2^levels x 2^levels Bayer matrix of ranks 0 .. 4^levels - 1 (ordered dither): every
    aligned 2^j x 2^j window holds ranks spread evenly over the whole range. Cached (it is drawn
    every frame), so read-only."""
    m = np.zeros((1, 1), np.int64)
    for _ in range(levels):
        m = np.block([[4 * m, 4 * m + 2], [4 * m + 3, 4 * m + 1]])
    m.flags.writeable = False
    return m


def _xy(cell):
    """(x, y) of ``cell``: (N, 2) numpy integers, or already a pair of Dr.Jit UInt32 arrays."""
    if isinstance(cell, tuple):
        return cell
    cell = np.asarray(cell, np.int64).reshape(-1, 2)
    return cell[:, 0], cell[:, 1]


def _scalar(like, value):
    """``value`` for numpy; for Dr.Jit an opaque scalar, so that a new value each pass is a new
    input of the same kernel, not a new kernel (a literal would be compiled in)."""
    return value if isinstance(like, np.ndarray) else dr.opaque(type(like), value)


def _take(table, index):
    """table.ravel()[index], for numpy or Dr.Jit ``index`` (the table is a small numpy array)."""
    if isinstance(index, np.ndarray):
        return table.ravel()[index]
    return dr.gather(type(index), type(index)(table.ravel().astype(np.uint32)), index)


def dither_ranks(cell, period, rng, top=None):
    """Ranks on the rotated dither lattice: (rank per light, modulus P n); see ``draw_xi_dithered``.

    With phase = cell mod period and block = cell // period, b and B are the Bayer ranks of the
    phase (P = period^2 of them) and of the block (n, a power of four), both patterns shifted by a
    random toroidal offset from ``rng``, and rank = (n b + (P + 1) B) mod P n. The ranks are
    distinct (P + 1 is odd, n a power of two); the P lights of a block share rank mod n; the n
    ranks of one phase leave no circular gap wider than (P + 1) / (P n) of the modulus.
    ``cell`` is (N, 2) numpy integers or a pair of Dr.Jit UInt32 arrays (then so is the rank).
    ``top``: the largest block coordinate, max(cell) // period, where the caller has it (for
    Dr.Jit cells it is otherwise read back from the device, a sync).
    """
    fine = bayer(int(round(math.log2(period))))
    if fine.shape[0] != period:
        raise ValueError(f"period must be a power of two, got {period}")
    cx, cy = _xy(cell)
    shift = int(round(math.log2(period)))  # bit operations: numpy's int64 % and // are slow
    bx, by = cx >> shift, cy >> shift
    if top is None:
        top = int(max(bx.max(), by.max())) if isinstance(bx, np.ndarray) else int(dr.max(dr.maximum(bx, by))[0])
    coarse = bayer(int(np.ceil(np.log2(top + 1))))
    m = coarse.shape[0]
    o1, o2 = rng.integers(0, period, 2), rng.integers(0, m, 2)
    o1, o2 = (_scalar(cx, int(o)) for o in o1), (_scalar(cx, int(o)) for o in o2)
    (o1x, o1y), (o2x, o2y) = o1, o2
    b = _take(fine, (((cy + o1y) & (period - 1)) << shift) | ((cx + o1x) & (period - 1)))
    B = _take(coarse, ((by + o2y) & (m - 1)) * m + ((bx + o2x) & (m - 1)))
    P, n = fine.size, coarse.size
    return (n * b + (P + 1) * B) & (P * n - 1), P * n


def draw_xi_dithered(cell, period, seed, pass_index, top=None):
    """One xi per light on a rotated dither lattice: xi_i = frac(U + rank_i / (P n)).

    ``cell``: (N, 2) integer grid coordinates per light (RSM texels), ``period`` a power of two
    (the interleave's 8); the ranks are ``dither_ranks``. U ~ U[0,1) per pass makes every xi
    exactly uniform, so every estimate stays unbiased. The P lights of a block (one per phase)
    take the P strata of width 1/P, and the lights of one phase spread over [0, 1) by their
    blocks' dither ranks: which of a group of neighbouring lights survive is stratified (like
    ordered dithering), not independent. ``cell`` as a pair of Dr.Jit UInt32 arrays draws the
    same xi on the device (float32, like numpy's); ``top`` as in ``dither_ranks``.
    """
    cx, _ = _xy(cell)
    if not len(cx):
        return np.zeros(0, np.float32) if isinstance(cx, np.ndarray) else dr.zeros(dr.float32_array_t(type(cx)), 0)
    rng = np.random.default_rng([int(seed) & 0xFFFFFFFF, int(pass_index), 2])
    rank, modulus = dither_ranks(cell, period, rng, top)
    below_one = float(np.nextafter(np.float32(1), np.float32(0)))
    if isinstance(rank, np.ndarray):
        xi = rng.random() + rank / modulus  # in [0, 2): frac without np.mod's division (exact)
        xi = np.where(xi >= 1.0, xi - 1.0, xi)
        return np.minimum(xi, below_one).astype(np.float32)
    xi = dr.float64_array_t(type(rank))(rank) / modulus + dr.opaque(dr.float64_array_t(type(rank)), rng.random())
    xi = dr.select(xi >= 1.0, xi - 1.0, xi)
    return dr.float32_array_t(type(rank))(dr.minimum(xi, below_one))


