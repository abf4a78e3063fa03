"""Importance resampling of VPLs: draw the N VPLs from a finer RSM where the camera needs them.

The paper resamples its VPLs from the RSM by a bidirectional importance [Ritschel11] (the talk: a
low-resolution RSM is the fast alternative, ``rsm.py`` without this module). Here the candidates
are the texels of an RSM with CANDIDATES times as many texels, and the importance of candidate j
is what the camera sees of it: its unshadowed contribution to a grid of G-buffer points q,

    w_j = lum(Phi_j) * sum_q lum(albedo_q) G(j, q),   G = the shading kernel's cos cos / l^2,

computed by ``shade.shade`` with the roles swapped (the candidates are the receivers, the camera
points the lights: the kernel is symmetric). The resampling pmf mixes w with each candidate's share
of the flux, q_j = (1 - m) w_j / sum w + m lum(Phi_j) / sum lum(Phi), so every candidate that
carries light can be drawn. N VPLs are drawn by systematic resampling with one uniform per frame
and each carries Phi_j / (N q_j): at every pixel the VPL sum is an unbiased estimate of the sum
over all candidates, which is therefore the reference (``Renderer.exact``).

The candidates are visited in Morton order of their texels, so consecutive draws are neighbours
on the RSM; draw k gets the virtual texel demorton(k). Its phase (texel mod 8) assigns it to an
interleaved subset, so each run of 64 neighbouring draws feeds all 64 subsets, as the RSM's
8 x 8 blocks do without resampling.
"""
from dataclasses import replace

import numpy as np

from slc.backend import dr, mi, upload
from slc.vpl import shade
from slc.metrics import LUMINANCE

#: Candidate RSM texels per VPL (the candidate RSM is twice the resolution in each axis).
CANDIDATES = 4
#: Camera points on which the importance is measured: a grid of about this many pixels.
CAMERA_POINTS = 256
#: Share of the resampling pmf that follows the candidates' flux (the defensive part).
FLUX_SHARE = 0.25


def _morton2(x, y):
    code = np.zeros(len(x), np.int64)
    for b in range(16):
        code |= ((x >> b) & 1) << (2 * b) | ((y >> b) & 1) << (2 * b + 1)
    return code


def _demorton2(code):
    x, y = np.zeros_like(code), np.zeros_like(code)
    for b in range(16):
        x |= ((code >> (2 * b)) & 1) << b
        y |= ((code >> (2 * b + 1)) & 1) << b
    return np.stack([x, y], 1)


def camera_importance(candidates, gb, min_distance):
    """sum_q lum(albedo_q) G(j, q) per candidate over a grid of covered G-buffer pixels."""
    stride = max(1, int(round(np.sqrt(gb.width * gb.height / CAMERA_POINTS))))
    ys, xs = np.meshgrid(np.arange(stride // 2, gb.height, stride), np.arange(stride // 2, gb.width, stride),
                         indexing="ij")
    pix = (ys * gb.width + xs).ravel()
    pix = pix[np.asarray(gb.mask)[pix]]
    if not len(pix):
        return np.zeros(len(candidates))
    idx = upload(mi.UInt32, pix.astype(np.uint32))
    albedo = np.asarray(dr.gather(mi.Color3f, gb.albedo, idx), np.float32).T @ LUMINANCE
    inf = np.full(len(pix), np.inf, np.float32)
    points = shade.LightArrays.from_numpy(np.asarray(dr.gather(mi.Point3f, gb.position, idx)).T,
                                          np.asarray(dr.gather(mi.Vector3f, gb.normal, idx)).T,
                                          np.repeat(albedo[:, None], 3, 1), inf, inf)
    acc = shade.shade_every_light(mi.Point3f(*candidates.position.T), mi.Vector3f(*candidates.normal.T),
                                  dr.full(mi.Bool, True, len(candidates)), points, min_distance)
    return np.asarray(acc, np.float64)[0]


def pmf(candidates, gb, min_distance):
    """q_j = (1 - m) w_j / sum w + m lum(Phi_j) / sum lum(Phi): positive wherever Phi_j is."""
    power = candidates.flux.astype(np.float64) @ LUMINANCE
    w = power * camera_importance(candidates, gb, min_distance)
    q = power / power.sum()
    if w.sum() > 0:  # else nothing lit is seen: draw by flux alone
        q = FLUX_SHARE * q + (1.0 - FLUX_SHARE) * w / w.sum()
    return q


def resample(candidates, gb, count, seed, frame, min_distance):
    """``count`` VPLs drawn from ``candidates`` (an RSM's VPLs) by camera importance; see above."""
    if count == 0 or not len(candidates):
        return candidates.subset(np.zeros(0, np.int64))
    order = np.argsort(_morton2(candidates.texel[:, 0].astype(np.int64), candidates.texel[:, 1].astype(np.int64)),
                       kind="stable")
    c = candidates.subset(order)
    q = pmf(c, gb, min_distance)
    u = np.random.default_rng([int(seed) & 0xFFFFFFFF, int(frame), 3]).random()
    cdf = np.cumsum(q)
    pick = np.minimum(np.searchsorted(cdf, (np.arange(count) + u) / count * cdf[-1], side="right"), len(q) - 1)
    v = c.subset(pick)
    flux = (v.flux / (count * q[pick])[:, None]).astype(np.float32)
    return replace(v, flux=flux, texel=_demorton2(np.arange(count, dtype=np.int64)))
