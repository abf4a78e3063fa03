"""Deferred VPL shading: each pixel loops over its bin's light list (the paper's shading stage).

One kernel serves all three methods through two per-light arrays, so they differ only in data:

* ``slc``:   range = random range r_i, r_t = threshold range: test l < r_i, weight 1 / p_i(l)
* ``clamp``: range = fixed range,      r_t = inf:             test l < range, weight 1 (biased)
* ``none``:  range = inf,              r_t = inf:             every light of the subset, weight 1

A VPL at y with normal n_y and flux Phi lights a diffuse point x (normal n_x) with irradiance/pi
    Phi/pi * max(cos_y, 0) * max(cos_x, 0) / max(l^2, l_min^2) / pi,
the indirect term; the pixel's final colour multiplies it by its albedo. l_min (the usual VPL
clamp of the 1/l^2 singularity near corners) is the same for every method and for the exact sum.
With a ``gbuffer.Receiver`` (scenes with BSDFs other than diffuse) the pixel's own BSDF, Mitsuba's
eval, replaces cos_x / pi, so the term includes the BSDF (no albedo is applied after), and the
pixel's test and weight use its ranges times ``Receiver.reach``.

A glossy VPL (``rsm.Lobe``) emits Phi f_y(w_s, w) cos_y, Mitsuba's eval of its own BSDF, in place of
Phi cos_y / pi. Its range is the union of its diffuse part's sphere (radius r_t s) and the ellipsoid
that bounds its glossy lobe scaled by the same s = 1/sqrt(1 - xi) about the VPL (``ellipsoid.py``): it
survives at x when either holds, i.e. when s > rho(x) = min(l / r_t, g(x)) with g the ellipsoid's
gauge, so with probability p = min(1, 1/rho^2) = max(p_sphere, min(1, 1/g^2)), the weight's inverse.
"""
import math
from dataclasses import dataclass

import numpy as np

from slc.backend import columns, dr, mi, records, upload
from slc.ranges import survival_probability
from slc.vpl import ellipsoid, tiles
from slc.vpl.gbuffer import RAY_EPSILON, SHADOW_RAY_END
from slc.vpl.rsm import MIN_EMISSION_COS


@dataclass
class GlossyLight:
    """A glossy VPL's frame, BSDF and range ellipsoid (world space, ellipsoid.lobe_ellipsoid's
    parameters times its peak threshold range), read from its two lobe records."""
    bsdf: mi.BSDFPtr
    uv: mi.Point2f
    scale: mi.Float        # s = 1 / sqrt(1 - xi) (inf: no culling; the clamp: its fixed scale)
    frame: mi.Frame3f      # tangent in the plane of incidence, the VPL's normal as n
    wi: mi.Vector3f        # direction to the spot, in ``frame``
    shape: tuple           # (cx, cz, ax, az, a1, a2, a3) in ``frame``

    def gauge(self, q):
        """The ellipsoid's gauge of ``q`` (world, relative to the VPL): s > it is the lobe's test."""
        local = self.frame.to_local(q)
        return ellipsoid.gauge(local.x, local.y, local.z, *self.shape)

    def emission(self, w, active):
        """f cos of the VPL's BSDF from the spot towards ``w`` (world, unit)."""
        si = dr.zeros(mi.SurfaceInteraction3f, dr.width(w))
        si.sh_frame, si.uv, si.wi = self.frame, self.uv, self.wi
        return self.bsdf.eval(mi.BSDFContext(), si, self.frame.to_local(w), active)


@dataclass
class LightArrays:
    """VPLs in subset order on the device, with this frame's ranges, packed as records: a light's
    culling test reads one 8-float packet and its shading two, not ten separate floats (and one
    8-float packet costs less than two 4-float ones: list building 5-13 %, shading 2-11 % faster)."""
    geometry: mi.Float     # x, y, z, survival test radius, normal x, y, z, threshold range of the
    #                        1/p weight (inf: no reweighting) per light
    flux: mi.Float         # r, g, b, 1 for a glossy VPL (else 0)
    lobes: tuple = None    # glossy VPLs in the scene: two 8-float records per light (``GlossyLight``):
    #                        bsdf, u, v, s, tangent x, y, z, cos_s; cx, cz, ax, az, a1, a2, a3, 0

    @staticmethod
    def make(position, normal, flux, rng, r_t, lobes=None):
        """From device arrays (mi.Vector3f / mi.Float per light; ``lobes`` the two records' floats)."""
        glossy = 0.0 if lobes is None else dr.select(lobes[1][4] > 0, 1.0, 0.0)
        lights = LightArrays(records([*position, rng, *normal, r_t]), records([*flux, glossy]),
                             lobes and tuple(records(list(x)) for x in lobes))
        dr.eval(lights.geometry, lights.flux, lights.lobes)
        return lights

    @staticmethod
    def from_numpy(position, normal, flux, rng, r_t):
        """From (N, 3) numpy arrays and numpy ``rng``, ``r_t``."""
        return LightArrays.make(*(mi.Vector3f(*columns(mi.Float, a)) for a in (position, normal, flux)),
                                upload(mi.Float, rng), upload(mi.Float, r_t))

    def __len__(self):
        return dr.width(self.flux) // 4

    def at(self, i, active=True):
        """(position, normal, survival radius, r_t) of lights ``i``."""
        g = dr.gather(mi.ArrayXf, self.geometry, i, active, shape=(8, dr.width(i)))
        return mi.Point3f(g[0], g[1], g[2]), mi.Vector3f(g[4], g[5], g[6]), g[3], g[7]

    def glossy(self, i, active=True):
        """Whether lights ``i`` are glossy VPLs."""
        return active & (dr.gather(mi.Float, self.flux, i * 4 + 3, active) > 0)

    def lobe(self, i, normal, active):
        """The ``GlossyLight`` of glossy lights ``i`` (``normal`` their normal)."""
        a, b = (dr.gather(mi.ArrayXf, r, i, active, shape=(8, dr.width(i))) for r in self.lobes)
        t = mi.Vector3f(a[4], a[5], a[6])
        sin_s = dr.safe_sqrt(1.0 - a[7] * a[7])
        return GlossyLight(dr.reinterpret_array(mi.BSDFPtr, mi.UInt32(a[0])), mi.Point2f(a[1], a[2]), a[3],
                    mi.Frame3f(t, dr.cross(normal, t), normal), mi.Vector3f(sin_s, 0.0, a[7]), tuple(b[:7]))


def reaches(x, nx, light_pos, light_normal, light_range, lobe=None, glossy=False, reach=1.0):
    """The per-pixel survival test: inside the light's range, the pixel inside the VPL's emission
    lobe (cos > rsm.MIN_EMISSION_COS) and facing the VPL. With a ``GlossyLight`` (lanes ``glossy``), inside
    the range sphere or the lobe's ellipsoid scaled by s x ``reach``.

    Shared by shading and the culling tests, so that "same survivors" is the same arithmetic.
    Returns (reaches, unit direction x -> light, distance, distance^2, the ellipsoid's gauge or None).
    """
    d = light_pos - x
    d2 = dr.squared_norm(d)
    dist = dr.sqrt(d2)
    w = d / dist
    inside = d2 < light_range * light_range
    gauge = None
    if lobe is not None:
        gauge = lobe.gauge(-d)
        inside |= glossy & (gauge < lobe.scale * reach)
    hit = inside & (dr.dot(light_normal, d) < -MIN_EMISSION_COS * dist) & (dr.dot(nx, d) > 0.0)
    return hit, w, dist, d2, gauge


def shade(position, normal, mask, pixel_bin, lists, lights, weight, min_distance, scene=None, scale=1.0,
          receiver=None):
    """Indirect light (without the receiver's albedo, or with ``receiver`` its BSDF applied) and
    the number of lights each pixel shaded.

    ``weight`` scales the sum (64 for 8 x 8 interleaving). ``scene`` given: trace a shadow ray
    per survivor (VPL visibility); otherwise VPLs are unoccluded, as in the talk's real-time demo.
    """
    offset = dr.gather(mi.UInt32, lists.offset, pixel_bin)
    count = dr.select(mask, dr.gather(mi.UInt32, lists.count, pixel_bin), 0)
    lmin2 = min_distance * min_distance
    eps = RAY_EPSILON * scale

    if receiver is not None:
        si, bsdf = receiver.interaction(position, normal)
        lobe_frame = receiver.lobe_frame(normal)

    def body(k, acc, n):
        for i, valid in lists.entries(k, end):
            lp, ln, radius, r_t = lights.at(i, valid)
            lobe, glossy, reach = None, False, 1.0 if receiver is None else receiver.reach
            if lights.lobes is not None:
                flux4 = dr.gather(mi.Vector4f, lights.flux, i, valid)
                glossy = valid & (flux4.w > 0)
                lobe = lights.lobe(i, ln, glossy)
            hit, w, dist, d2, gauge = reaches(position, normal, lp, ln, radius * reach, lobe, glossy, reach)
            hit &= valid
            if receiver is not None:  # the pixel's reach towards this light, where its peak's let it pass
                # (the receiver and frame go in as arguments: read as closure variables inside this loop,
                # the symbolic if gave some lanes wrong values, and tiled culling then differed from brute force)
                reach = dr.if_stmt(args=(w, receiver, lobe_frame), cond=hit & (receiver.reach > 1.0),
                                   true_fn=lambda w, r, frame: r.reach_towards(frame, w),
                                   false_fn=lambda w, r, frame: r.reach)
                inside = d2 < dr.square(radius * reach)
                if lobe is not None:
                    inside |= glossy & (gauge < lobe.scale * reach)
                hit &= inside
            r_t = r_t * reach
            if scene is not None:
                ray = mi.Ray3f(position + normal * eps, w)
                ray.maxt = dist * (1.0 - SHADOW_RAY_END) - eps
                hit &= ~scene.ray_test(ray, hit)
            p = survival_probability(dist, r_t)
            if lights.lobes is None:
                flux = dr.gather(mi.Vector4f, lights.flux, i, hit)
                flux = mi.Color3f(flux.x, flux.y, flux.z)
                if receiver is None:
                    g = dr.dot(normal, w) * -dr.dot(ln, w) / (dr.maximum(d2, lmin2) * p * (math.pi * math.pi))
                else:
                    g = receiver.eval(si, bsdf, w, hit) * (-dr.dot(ln, w) / (dr.maximum(d2, lmin2) * p * math.pi))
            else:
                p = dr.select(glossy & dr.isfinite(r_t), dr.maximum(p, dr.minimum(1.0, dr.square(reach / gauge))), p)
                flux = mi.Color3f(flux4.x, flux4.y, flux4.z)
                emitted = dr.select(glossy, lobe.emission(-w, hit & glossy), -dr.dot(ln, w) / math.pi)
                g = emitted * receiver.eval(si, bsdf, w, hit) / (dr.maximum(d2, lmin2) * p)  # glossy VPLs: receivers too
            acc, n = acc + dr.select(hit, flux * g, 0.0), n + dr.select(hit, 1, 0)
        return k + tiles.STEP, acc, n

    end = offset + count
    _, acc, n = dr.while_loop((mi.UInt32(offset), mi.Color3f(0.0), mi.UInt32(0)), lambda k, acc, n: k < end, body)
    acc = acc * weight
    dr.eval(acc, n)
    return acc, n, count


def shade_every_light(position, normal, mask, lights, min_distance, scene=None, scale=1.0, receiver=None):
    """Every light at every point, no ranges, weight 1: the exact VPL sum (``Renderer.exact``) and,
    with the roles swapped, the resampling importance (``resample.camera_importance``)."""
    one = tiles.Bins(dr.zeros(mi.UInt32, dr.width(mask)), mi.UInt32([0]), 1)
    lists = tiles.every_light(one, np.array([0], np.uint32), np.array([len(lights)], np.uint32))
    acc, _, _ = shade(position, normal, mask, one.pixel_bin, lists, lights, 1.0, min_distance, scene, scale,
                      receiver)
    return acc
