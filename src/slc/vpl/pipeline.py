"""One frame of real-time VPL global illumination with stochastic light culling.

G-buffer -> RSM -> VPLs (optionally resampled by camera importance) -> direct light -> ranges
(new xi every frame) -> reorder into 8 x 8 sub-images -> per-bin light lists (tiled / clustered /
brute force) -> shading with the survival test and the 1/p weight -> reorder back ->
geometry-aware denoise -> direct + albedo x indirect.
Every stage ends with ``dr.eval`` + ``dr.sync_thread`` so its time in ``timings_ms`` is its own.
"""
import math
import time
from dataclasses import dataclass, replace

import numpy as np

from slc import ranges
from slc.backend import columns, dr, mi, shifted, upload
from slc.metrics import LUMINANCE
from slc.vpl import denoise, ellipsoid, gbuffer, interleave, materials, resample, rsm, shade, tiles

METHODS = ("slc", "none", "clamp")
#: What bounds a glossy VPL's lobe: the ellipsoid about it, or the sphere of its peak threshold range.
BOUNDS = ("ellipsoid", "sphere")
CULLING = ("tiled", "clustered", "brute")
XI = ("dithered", "independent")
#: Pixel x light pairs used to choose the clamped range (enough for a stable mean count).
CALIBRATION_PAIRS = 1 << 22
#: Pixels per kernel of the exact sum: 8 of Dr.Jit's 16,384-lane work blocks, so both cores stay busy.
EXACT_CHUNK = 1 << 17


@dataclass
class Settings:
    vpls: int = 16384
    method: str = "slc"
    culling: str = "tiled"
    interleave: bool = True
    tile: int = None              # None: TILE, or GLOSSY_TILE in a scene with glossy materials
    cluster_tile: int = 32
    slices: int = 16
    tolerance: float = ranges.VPL_TOLERANCE
    exposure: float = 1.0
    seed: int = 0
    vpl_shadows: bool = False
    min_distance: float = None    # None: MIN_DISTANCE_FRACTION of the scene's bounding-box diagonal
    clamp_scale: float = None     # None: matched to slc's expected lights per pixel
    denoise: bool = True
    denoiser: str = "separable"   # or "full": the 81-tap filter (denoise.MODES)
    xi: str = "dithered"          # a rotated dither lattice over the RSM; "independent": the paper's
    resample: bool = False        # draw the VPLs from a 4x finer RSM by camera importance
    bound: str = "ellipsoid"      # or "sphere": what bounds a glossy VPL's lobe (BOUNDS)


MIN_DISTANCE_FRACTION = 0.01
#: Tile size (sub-image pixels) of tiled culling. Glossy receivers reach far along their lobes and a
#: glossy pair costs several diffuse ones, so smaller bins (narrower cones, ``tiles.Bins.reach_to``)
#: pay for their longer culling there: 1920 x 1152, 65,536 VPLs, culling + shading 0.80x the time of
#: tile 8 in vpl-room-glossy and 0.59x in vpl-house-glossy; in the diffuse rooms 4 was 1.2x and 0.7x.
TILE, GLOSSY_TILE = 8, 4
#: Peak bytes per RSM texel: the rays' surface interactions and the VPL arrays (124 measured).
BYTES_PER_TEXEL = 256
#: Bytes per light-list slot (a uint32 light index; a bin has a slot per candidate).
BYTES_PER_SLOT = 4


@dataclass
class Frame:
    raw: np.ndarray             # indirect light before filtering (H, W, 3), no albedo (with receivers' BSDFs: applied)
    filtered: np.ndarray        # indirect light after filtering
    final: np.ndarray           # direct + albedo x filtered indirect (with receivers' BSDFs: direct + filtered)
    timings_ms: dict
    lights_per_pixel: float     # survivors shaded per covered pixel
    list_per_pixel: float       # list entries visited per covered pixel
    vpls: int
    clamp_scale: float = None


class _Clock:
    def __init__(self):
        self.ms, self._t = {}, time.perf_counter()

    def lap(self, name):
        dr.sync_thread()
        t = time.perf_counter()
        self.ms[name] = self.ms.get(name, 0.0) + 1e3 * (t - self._t)
        self._t = t


def _image(value, w, h):
    return np.asarray(value, np.float32).T.reshape(h, w, -1)


def threshold_ranges(intensity, settings):
    """r_t,i from the tolerance and the exposure (docs/vpl.md, "ranges"): float32, numpy (from
    ``VPLs.max_intensity``) or on the device."""
    r_t = ranges.threshold_range(ranges.alpha_from_tolerance(intensity, settings.tolerance, settings.exposure))
    return r_t.astype(np.float32) if isinstance(r_t, np.ndarray) else r_t


def frame_xi(vpls, settings, index):
    """This frame's xi per VPL, on the device. ``dithered`` lays them on a rotated dither lattice
    over the RSM texels with the interleave period: the 64 VPLs of an 8 x 8 RSM block (one per
    subset, neighbours that the denoiser averages together) take the 64 strata of width 1/64, and
    the VPLs of one subset spread over [0, 1) by their blocks' dither ranks
    (``ranges.draw_xi_dithered``)."""
    if settings.xi == "dithered":
        top = int(vpls.texel.max(initial=0)) // interleave.PERIOD  # from the host copy: no read-back
        return ranges.draw_xi_dithered(columns(mi.UInt32, vpls.texel.astype(np.uint32)), interleave.PERIOD,
                                       settings.seed, index, top)
    return upload(mi.Float, ranges.draw_xi(len(vpls), settings.seed, index))


def light_ranges(method, r_t, xi=None, clamp_scale=None):
    """(test radius, threshold range of the 1/p weight) per VPL for ``method`` (device arrays)."""
    inf = dr.full(mi.Float, np.inf, dr.width(r_t))
    if method == "none":
        return inf, inf
    if method == "clamp":
        return clamp_scale * r_t, inf
    return ranges.random_range(r_t, xi), r_t


def frame_lights(vpls, il, settings, method, index, clamp_scale=None):
    """One frame's light set-up, on the device: (start, count) of the VPL subsets and the
    LightArrays of the VPLs in subset order with this frame's ranges for ``method`` (the part of
    culling timed as set-up)."""
    v, start, count = interleave.by_subset(vpls, il)
    return start, count, light_arrays(v, settings, method, frame_xi(v, settings, index), clamp_scale)


def light_arrays(v, settings, method, xi=None, clamp_scale=None):
    """The ``shade.LightArrays`` of VPLs ``v`` with ranges for ``method`` from ``xi`` (device)."""
    position, normal, flux = (mi.Vector3f(*columns(mi.Float, a)) for a in (v.position, v.normal, v.flux))
    lum = mi.Vector3f(*LUMINANCE.tolist())
    if v.lobe is None:
        intensity = dr.dot(flux, lum) / math.pi  # VPLs.max_intensity
        rng, r_t = light_ranges(method, threshold_ranges(intensity, settings), xi, clamp_scale)
        return shade.LightArrays.make(position, normal, flux, rng, r_t)
    lobe = v.lobe
    diffuse, mirror = (mi.Vector3f(*columns(mi.Float, a)) for a in (lobe.diffuse, lobe.mirror))
    rng, r_t = light_ranges(method, threshold_ranges(dr.dot(flux * diffuse, lum) / math.pi, settings), xi, clamp_scale)
    scale, _ = light_ranges(method, dr.ones(mi.Float, len(v)), xi, clamp_scale)
    return shade.LightArrays.make(position, normal, flux, rng, r_t,
                                  lobe_records(lobe, dr.dot(flux * mirror, lum), scale, settings))


def lobe_bound(alpha, cos_s, stretch, peak, settings):
    """(cx, cz, ax, az, a1, a2, a3) of each glossy VPL's bound in its frame (``shade.GlossyLight``):
    the lobe's ellipsoid (with ``bound`` "sphere" the ball) about the peak's threshold range, times
    the lobe's stretch; a diffuse VPL (alpha 0) gets a zero one. numpy or device arrays."""
    m, where = (np, np.where) if isinstance(alpha, np.ndarray) else (dr, dr.select)
    length = where(alpha > 0, threshold_ranges(peak, settings) * stretch, 0.0)
    if settings.bound == "sphere":
        shape = (0.0, 0.0, 1.0, 0.0, 1.0, 1.0, 1.0)
    else:
        shape = ellipsoid.lobe_ellipsoid(m.maximum(alpha, 1e-3), cos_s)
    zero = 0.0 * alpha  # every value an array of the VPLs' width
    return tuple(x + zero for x in ellipsoid.scaled(shape, length))


def lobe_records(lobe, peak, scale, settings):
    """The two lobe records' floats of every VPL (``shade.LightArrays``)."""
    bsdf, u, v, alpha, stretch, cos_s = (upload(mi.Float, a) for a in (lobe.bsdf, *lobe.uv.T, lobe.alpha, lobe.stretch,
                                                                       lobe.cos_s))
    t = mi.Vector3f(*columns(mi.Float, lobe.tangent))
    return ((bsdf, u, v, scale, t.x, t.y, t.z, cos_s),
            lobe_bound(alpha, cos_s, stretch, peak, settings) + (mi.Float(0.0),))


def calibrate_clamp(vpls, r_t, gb, il, start, count, rng, settings):
    """Clamped range = c * r_t with c chosen so that its mean lights per pixel equals slc's
    expected count E[sum_i p_i(x)] (same shading work, so the same time), on sampled pixels.
    A pixel's ranges are times its receiver's reach towards the light, and a glossy VPL's range is the union of its
    sphere and its lobe's bound (``shade``): slc keeps light i at x with p = min(1, 1 / rho^2), rho =
    min(l / r_t, gauge) / reach, and the clamp with scale c where rho < c."""
    covered = np.nonzero(np.asarray(gb.mask))[0]
    pos = np.asarray(gb.position, np.float32).T
    nrm = np.asarray(gb.normal, np.float32).T
    per = int(np.max(count))
    m = max(16, min(len(covered), CALIBRATION_PAIRS // max(per, 1)))
    pix = rng.choice(covered, size=min(m, len(covered)), replace=False)
    y, x = np.divmod(pix, gb.width)
    sub = (y % il.size) * il.size + (x % il.size)
    j = np.arange(per)[None, :]
    valid = j < count[sub][:, None]
    li = np.minimum(start[sub][:, None] + j, len(vpls) - 1)  # the VPLs are in subset order
    d = vpls.position[li] - pos[pix][:, None, :]
    d2 = np.einsum("mlk,mlk->ml", d, d)
    facing = (np.einsum("mlk,mlk->ml", vpls.normal[li], d) < 0) & (np.einsum("mk,mlk->ml", nrm[pix], d) > 0)
    ratio2 = d2 / np.maximum(r_t[li] ** 2, 1e-30)
    if vpls.lobe is not None:
        lb = vpls.lobe
        bound = [b[li] for b in lobe_bound(lb.alpha.astype(np.float64), lb.cos_s.astype(np.float64),
                                           lb.stretch.astype(np.float64), vpls.peak_intensity, settings)]
        t, n = lb.tangent[li], vpls.normal[li]
        q = [-np.einsum("mlk,mlk->ml", e, d) for e in (t, np.cross(n, t), n)]
        with np.errstate(divide="ignore", invalid="ignore"):
            g = np.where(lb.alpha[li] > 0, ellipsoid.gauge(*q, *bound), np.inf)
        ratio2 = np.minimum(ratio2, g * g)
    if gb.receiver is not None:  # each pair's reach (``gbuffer.Receiver.reach_towards``), on the device
        idx = upload(mi.UInt32, np.repeat(pix, per).astype(np.uint32))
        receiver = gb.receiver.map(lambda xs: [dr.gather(type(x), x, idx) for x in xs])
        with np.errstate(divide="ignore", invalid="ignore"):
            w = (d / np.sqrt(d2)[..., None]).reshape(-1, 3)
        frame = receiver.lobe_frame(dr.gather(mi.Vector3f, gb.normal, idx))
        reach = receiver.reach_towards(frame, mi.Vector3f(*columns(mi.Float, w)))
        ratio2 = ratio2 / np.asarray(reach, np.float64).reshape(ratio2.shape) ** 2
    ratio2 = np.where(valid & facing, ratio2, np.inf)
    expected = np.minimum(1.0, 1.0 / np.maximum(ratio2, 1e-30)).sum()
    flat = np.sort(ratio2.ravel())
    k = min(max(int(round(expected)), 1), len(flat))  # expected <= number of finite ratios
    return float(np.sqrt(flat[k - 1]))


class Renderer:
    """Holds what does not change between frames (scene, interleave permutation, tiles)."""

    def __init__(self, scene, settings):
        self.materials = materials.Materials(scene)
        self.materials.warn()
        if settings.tile is None:
            settings = replace(settings, tile=GLOSSY_TILE if self.materials.glossy else TILE)
        self.scene, self.s = scene, settings
        self.spot = rsm.Spot.from_scene(scene)
        self.rsm_res = rsm.rsm_resolution(settings.vpls)
        film = scene.sensors()[0].film().crop_size()
        self.width, self.height = int(film[0]), int(film[1])
        pad = denoise.slack(self.width) if settings.denoise and settings.denoiser == "separable" else 0
        self.il = interleave.make(self.width, self.height, interleave.PERIOD if settings.interleave else 1,
                                  settings.tile, pad)
        self.tile_bins = tiles.tiles(self.il, settings.tile)
        self.rng = np.random.default_rng(settings.seed)
        self._clamp_scale = settings.clamp_scale
        bb = scene.bbox()
        diagonal = float(dr.norm(bb.max - bb.min)) if bb.valid() else 1.0
        self.min_distance_value = settings.min_distance or MIN_DISTANCE_FRACTION * diagonal

    @property
    def candidate_rsm_res(self):
        """Side of the RSM that is rendered: R, or with resampling the finer one of the candidates."""
        return (int(round(resample.CANDIDATES ** 0.5)) if self.s.resample else 1) * self.rsm_res

    def candidates(self, spot):
        """The RSM's VPLs; with resampling, the finer RSM's candidates (the exact sum's VPLs)."""
        return rsm.render_rsm(self.scene, spot, self.candidate_rsm_res, self.materials)

    def gbuffer(self, pad=0):
        """The camera's G-buffer (``gbuffer.render_gbuffer``) with this scene's materials."""
        return gbuffer.render_gbuffer(self.scene, pad, self.materials)

    def vpls(self, spot, gb, index):
        """This frame's VPLs: the RSM's, or drawn from the candidates by camera importance."""
        v = self.candidates(spot)
        if not self.s.resample:
            return v
        return resample.resample(v, gb, round(len(v) / resample.CANDIDATES), self.s.seed, index,
                                 self.min_distance_value)

    def frame(self, spot=None, index=0, method=None):
        s, il = self.s, self.il
        method = method or s.method
        spot = spot or self.spot
        clamp_scale = self.clamp_scale(spot) if method == "clamp" else None
        clock = _Clock()
        gb = self.gbuffer(il.pad)
        clock.lap("gbuffer")
        v = self.vpls(spot, gb, index)
        clock.lap("rsm")
        direct = gbuffer.direct_light(self.scene, gb, spot)
        clock.lap("direct")

        if s.culling == "clustered":  # only clusters use the depth
            pos, mask, nrm, depth = interleave.reorder_all((gb.position, gb.mask, gb.normal, gb.depth), il)
        else:
            (pos, mask, nrm), depth = interleave.reorder_all((gb.position, gb.mask, gb.normal), il), None
        receiver = gb.receiver and gb.receiver.map(lambda xs: interleave.reorder_all(xs, il))
        dr.eval(pos, nrm, mask, depth, receiver)
        clock.lap("reorder")
        start, count, lights = frame_lights(v, il, s, method, index, clamp_scale)
        if s.culling == "clustered":
            bins = tiles.clusters(il, depth, mask, s.cluster_tile, s.slices)
        else:
            bins = self.tile_bins
        if method == "none" or s.culling == "brute":
            lists = tiles.every_light(bins, start, count)
        else:
            lobes = receiver and (receiver.reach, *receiver.lobe_axis(nrm))
            lists = tiles.cull(tiles.bounds(bins, pos, mask, lobes), lights, start, count)
        clock.lap("culling")
        acc, n, visited = shade.shade(pos, nrm, mask, bins.pixel_bin, lists, lights, float(il.phases),
                                      self.min_distance_value, self.scene if s.vpl_shadows else None, gb.scale,
                                      receiver)
        clock.lap("shading")
        padded = interleave.reorder_back(acc, il)  # with the denoiser's slack around the image
        dr.eval(padded)
        raw = shifted(padded, il.pad, il.width * il.height)
        clock.lap("reorder")
        filtered = denoise.denoise(padded, gb, mode=s.denoiser) if s.denoise else raw
        clock.lap("denoise")
        final = direct + (filtered if receiver else gb.albedo * filtered)
        dr.eval(final)
        clock.lap("compose")
        clock.ms["total"] = sum(clock.ms.values())
        covered = max(int(dr.count(gb.mask)[0]), 1)
        w, h = self.width, self.height
        return Frame(_image(raw, w, h), _image(filtered, w, h), _image(final, w, h), clock.ms,
                     float(dr.sum(n)[0]) / covered, float(dr.sum(visited)[0]) / covered, len(v), clamp_scale)

    def clamp_scale(self, spot):
        """The clamped-range scale: given, or calibrated once (on the first frame's VPLs).

        A one-off choice of the baseline's parameter, so it is not part of the frame time."""
        if self._clamp_scale is None:
            gb = self.gbuffer()
            v = self.vpls(spot, gb, 0)
            v, start, count = interleave.by_subset(v, self.il)
            r_t = threshold_ranges(v.max_intensity, self.s)
            self._clamp_scale = calibrate_clamp(v, r_t, gb, self.il, start, count, self.rng, self.s)
        return self._clamp_scale

    def exact(self, spot=None, on_pixels=None, stride=1):
        """The exact VPL sum: every VPL at every pixel, no culling, no interleaving, no denoising.

        With resampling, every candidate VPL (the finer RSM): the sum the resampled VPLs estimate.
        Returns (indirect, final) images; the reference of every method's RMSE (callers read it
        through ``reference.exact``, which caches it). The pixels go in chunks of ``EXACT_CHUNK``
        (each pixel's sum is the same arithmetic whatever the chunk), and ``on_pixels(n)`` is called
        after each: the progress of a sum that takes minutes at full resolution. ``stride`` s > 1:
        only the pixels (x, y) with x, y = s/2 mod s (``image[s//2::s, s//2::s]``), an s^2 times
        cheaper reference for an RMSE over those pixels."""
        spot = spot or self.spot
        v = self.candidates(spot)
        gb = self.gbuffer()
        direct = np.asarray(gbuffer.direct_light(self.scene, gb, spot), np.float32).T
        albedo = np.asarray(gb.albedo, np.float32).T
        lights = light_arrays(v, self.s, "none")
        h, w = len(range(stride // 2, gb.height, stride)), len(range(stride // 2, gb.width, stride))
        pixels = (np.arange(stride // 2, gb.height, stride)[:, None] * gb.width
                  + np.arange(stride // 2, gb.width, stride)[None, :]).ravel()
        n = len(pixels)
        acc = np.empty((n, 3), np.float32)
        for a in range(0, n, EXACT_CHUNK):
            m = min(EXACT_CHUNK, n - a)
            if stride == 1:
                chunk = lambda xs: [shifted(x, a, m) for x in xs]  # noqa: E731
            else:
                idx = upload(mi.UInt32, pixels[a:a + m].astype(np.uint32))
                chunk = lambda xs: [dr.gather(type(x), x, idx) for x in xs]  # noqa: E731
            part = shade.shade_every_light(*chunk((gb.position, gb.normal, gb.mask)), lights,
                                           self.min_distance_value, self.scene if self.s.vpl_shadows else None,
                                           gb.scale, gb.receiver and gb.receiver.map(chunk))
            acc[a:a + m] = np.asarray(part, np.float32).T
            if on_pixels:
                on_pixels(m)
        final = direct[pixels] + (acc if gb.receiver else albedo[pixels] * acc)
        return acc.reshape(h, w, 3), final.reshape(h, w, 3)


def memory_bytes(width, height, settings):
    """Rough peak bytes of one frame's RSM and light lists: texels x BYTES_PER_TEXEL, plus
    BYTES_PER_SLOT x the most list slots (every bin and coarse bin with every light of its subset);
    with ``tile`` None the smaller of its defaults (an upper bound)."""
    texels = rsm.rsm_resolution(settings.vpls) ** 2 * (resample.CANDIDATES if settings.resample else 1)
    size = interleave.PERIOD if settings.interleave else 1
    tile = settings.cluster_tile if settings.culling == "clustered" else settings.tile or min(TILE, GLOSSY_TILE)
    n_tiles = size * size * -(-width // (size * tile)) * -(-height // (size * tile))
    # every level of bins has at most n_tiles bins with pixels (only those get slots)
    levels = settings.slices if settings.culling == "clustered" else len(tiles.pyramid(tile))
    bins = n_tiles * (1 + levels)
    return texels * BYTES_PER_TEXEL + bins * -(-texels // (size * size)) * BYTES_PER_SLOT


def flicker(finals, exposure=1.0):
    """Mean |final_k - final_(k-1)| x exposure over pixels, channels and consecutive frames: in a
    static scene the frame-to-frame change that new xi alone makes (0 for deterministic methods)."""
    if len(finals) < 2:
        return None
    return float(np.mean([np.mean(np.abs(np.asarray(b, np.float64) - a)) for a, b in zip(finals, finals[1:])]) * exposure)

