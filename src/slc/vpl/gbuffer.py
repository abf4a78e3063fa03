"""Camera G-buffer by ray casting (one ray through each pixel centre) and direct spot light.

Deferred shading needs, per pixel: world position, a normal facing the camera, the diffuse albedo
(applied after denoising, so texture detail is not blurred), view-space depth (for clusters and
the denoiser) and a coverage mask. In a scene with BSDFs other than diffuse, also what evaluating
the pixel's own BSDF needs (``Receiver``): light is then reflected by Mitsuba's ``eval`` of it, the
albedo is not factored out. Arrays are flat Dr.Jit arrays in row-major pixel order.
"""
import math
from dataclasses import dataclass, fields

from slc.backend import dr, mi, shifted, with_slack
from slc.vpl import ellipsoid

#: Shadow rays start this far (relative to the scene size) off the surface.
RAY_EPSILON = 1e-4
#: ... and end this fraction of the distance short of the light (a VPL sits on a surface).
SHADOW_RAY_END = 1e-3


#: Outgoing directions in the plane of incidence at which a receiver's BSDF peak is looked for:
#: polar angle a * theta_mirror + b * (pi/2 - theta_mirror) for each (a, b) (the normal, halfway, the
#: mirror direction, and a quarter and half of the way on from it to the horizon).
PEAK_DIRECTIONS = ((0.0, 0.0), (0.5, 0.0), (1.0, 0.0), (1.0, 0.25), (1.0, 0.5))


@dataclass
class Receiver:
    """A pixel's BSDF for VPL shading: Mitsuba's instance id of it, the texture coordinates, the
    shading tangent, the direction to the camera (world, unit) and ``reach`` = sqrt(k), where k =
    max(1, pi x the BSDF's peak f cos over outgoing directions): the factor by which this pixel's
    threshold and random ranges grow, so that a light beyond its range adds at most epsilon_max, as
    k = 1 does for a diffuse receiver (docs/vpl.md), and ``lobe``, the ellipsoid of the BSDF's glossy
    lobe about its mirror direction of ``wi`` (``ellipsoid.lobe_ellipsoid``, in the frame whose
    tangent is ``wi``'s in the surface; infinite where the BSDF has no such lobe): ``reach_towards``.
    All floats (the id is exact below 2^24), so they travel with the G-buffer's reorder and views."""
    bsdf: mi.Float
    u: mi.Float
    v: mi.Float
    tangent: mi.Vector3f
    wi: mi.Vector3f
    reach: mi.Float
    lobe: tuple = (mi.Float(0.0),) * 4 + (mi.Float(dr.inf),) * 3

    def map(self, fn):
        """The Receiver of ``fn`` applied to every field (a view, a reorder)."""
        flat = fn(tuple(getattr(self, f.name) for f in fields(self)[:-1]) + tuple(self.lobe))
        return Receiver(*flat[:-7], tuple(flat[-7:]))

    def interaction(self, position, normal):
        """The surface interaction that Mitsuba's BSDF eval reads, in the frame of ``normal`` (the
        side facing the camera: surfaces are two-sided, as in the diffuse path)."""
        si = dr.zeros(mi.SurfaceInteraction3f, dr.width(position))
        si.p, si.n, si.uv = position, normal, mi.Point2f(self.u, self.v)
        t = dr.normalize(self.tangent - normal * dr.dot(normal, self.tangent))
        si.sh_frame = mi.Frame3f(t, dr.cross(normal, t), normal)
        si.wi = si.sh_frame.to_local(self.wi)
        return si, dr.reinterpret_array(mi.BSDFPtr, mi.UInt32(self.bsdf))

    def eval(self, si, bsdf, wo, active):
        """f(wi, wo) cos(wo) of the pixel's BSDF towards ``wo`` (world, unit)."""
        return bsdf.eval(mi.BSDFContext(), si, si.to_local(wo), active)

    def lobe_frame(self, normal):
        """The frame of ``lobe``: the tangent of ``wi`` in the surface, the bitangent and ``normal``."""
        return ellipsoid.frame(normal, self.wi, self.tangent)

    def reach_towards(self, frame, w):
        """sqrt(k) towards the unit direction ``w``: k = 1 + k_peak / g^2, g the lobe ellipsoid's
        gauge of w (``frame``: ``lobe_frame``), clamped to [1, k_peak]: pi f cos is at most the
        diffuse part's 1 plus the glossy peak's k_peak times the lobe's fall-off T(w)^2 <= 1 / g^2
        (``ellipsoid``), so a light outside the lobe keeps (nearly) its diffuse range; at most
        ``reach``, so a bin culled with its pixels' largest reach keeps every light."""
        local = frame.to_local(w)
        peak = dr.square(self.reach)
        return dr.sqrt(dr.clip(1.0 + peak / dr.square(ellipsoid.gauge(local.x, local.y, local.z, *self.lobe)), 1.0, peak))

    def lobe_axis(self, normal):
        """(axis, side, back) of ``lobe`` (``ellipsoid.axis_bound``, the axis in world space): towards
        a unit w at angle psi from the axis, k(w) <= min(k_peak, 1 + k_peak ext^2) with ext = side /
        sin psi (psi <= 90 deg) or back (beyond), what a bin's culling bounds its pixels' reach by
        (``tiles.Bins.reach_to``); side = back = inf where the BSDF has no such lobe."""
        ux, uz, side, back = ellipsoid.axis_bound(*self.lobe)
        return self.lobe_frame(normal).to_world(mi.Vector3f(ux, 0.0, uz)), side, back


def _reach(si, bsdf, active):
    """sqrt(max(1, pi x the largest channel of f cos over ``PEAK_DIRECTIONS``)): ``Receiver.reach``."""
    mirror = dr.acos(dr.clip(si.wi.z, -1.0, 1.0))
    phi = dr.atan2(-si.wi.y, -si.wi.x)
    peak = mi.Float(0.0)
    for a, b in PEAK_DIRECTIONS:
        t = a * mirror + b * (0.5 * math.pi - mirror)
        wo = mi.Vector3f(dr.sin(t) * dr.cos(phi), dr.sin(t) * dr.sin(phi), dr.cos(t))
        peak = dr.maximum(peak, dr.max(bsdf.eval(mi.BSDFContext(), si, wo, active)))
    return dr.sqrt(dr.maximum(1.0, math.pi * peak))


@dataclass
class GBuffer:
    width: int
    height: int
    position: mi.Point3f
    normal: mi.Vector3f
    albedo: mi.Color3f
    depth: mi.Float       # view-space z (distance along the camera axis); 0 where mask is False
    mask: mi.Bool
    scale: float          # scene bounding-box diagonal, for scale-aware epsilons
    pad: int = 0          # lanes of slack (masked pixels) around the arrays below
    padded: tuple = None  # (position, normal, depth, mask) with the slack; the fields are views of them
    receiver: Receiver = None  # scenes with BSDFs other than diffuse: each pixel's BSDF

    def around(self, pad):
        """(position, normal, depth, mask) with ``pad`` lanes of masked pixels before and after, what
        a filter reads around every pixel as views: the rendered slack, or a padded copy."""
        base = self.padded or (self.position, self.normal, self.depth, self.mask)
        return tuple(with_slack(x, pad, self.pad) for x in base)


def render_gbuffer(scene, pad=0, materials=None):
    """Primary hits of the scene's first sensor at its film resolution, rendered with ``pad`` lanes
    of masked pixels before and after (``GBuffer.around``: the denoiser's neighbours as views).
    ``materials`` (a ``materials.Materials`` when the scene has BSDFs with other lobes than diffuse
    reflection): their albedo is their diffuse part."""
    sensor = scene.sensors()[0]
    w, h = (int(x) for x in sensor.film().crop_size())
    i = dr.arange(mi.Int32, w * h + 2 * pad) - pad
    inside = (i >= 0) & (i < w * h)
    idx = mi.UInt32(dr.clip(i, 0, w * h - 1))
    pos = mi.Point2f((mi.Float(idx % w) + 0.5) / w, (mi.Float(idx // w) + 0.5) / h)
    ray, _ = sensor.sample_ray(0.0, 0.5, pos, mi.Point2f(0.5))
    si = scene.ray_intersect(ray, ray_flags=mi.RayFlags.All, coherent=True, active=inside)
    mask = si.is_valid() & inside
    n = si.sh_frame.n
    n = dr.select(dr.dot(n, ray.d) > 0, -n, n)
    receiver = None
    if materials:
        albedo = mi.Color3f(dr.select(mask, materials.albedo(si, n, -ray.d, mask), 0.0))
        key = dr.select(mask, mi.Float(dr.reinterpret_array(mi.UInt32, si.bsdf())), 0.0)
        receiver = Receiver(key, si.uv.x, si.uv.y, si.sh_frame.s, -ray.d, mi.Float(1.0))
        receiver.reach = dr.select(mask, _reach(*receiver.interaction(si.p, n), mask), 1.0)
        alpha, stretch = materials.lobe(si, mask)
        glossy = mask & (alpha > 0)
        bound = ellipsoid.scaled(ellipsoid.lobe_ellipsoid(dr.maximum(alpha, 1e-3), dr.clip(dr.dot(n, -ray.d), 0.0, 1.0)),
                                 stretch)  # Beckmann: the whole ellipsoid times its stretch
        receiver.lobe = tuple(dr.select(glossy, x, none) for x, none in zip(bound, Receiver.lobe))
        dr.eval(receiver)
    else:
        albedo = mi.Color3f(dr.select(mask, si.bsdf().eval_diffuse_reflectance(si, mask), 0.0))
    m = sensor.world_transform().matrix
    origin = mi.Point3f(m[0, 3], m[1, 3], m[2, 3])
    forward = dr.normalize(mi.Vector3f(m[0, 2], m[1, 2], m[2, 2]))
    depth = dr.select(mask, dr.dot(si.p - origin, forward), 0.0)
    p = mi.Point3f(dr.select(mask, si.p, 0.0))
    n = mi.Vector3f(dr.select(mask, n, 0.0))
    dr.eval(p, n, albedo, depth, mask)
    bb = scene.bbox()
    scale = float(dr.norm(bb.max - bb.min)) if bb.valid() else 1.0
    view = (lambda x: shifted(x, pad, w * h)) if pad else (lambda x: x)  # noqa: E731
    return GBuffer(w, h, view(p), view(n), view(albedo), view(depth), view(mask),
                   scale if math.isfinite(scale) else 1.0, pad, (p, n, depth, mask) if pad else None,
                   receiver and receiver.map(lambda xs: [view(x) for x in xs]))


def direct_light(scene, gb, spot):
    """Direct light from the spot with one shadow ray per pixel: albedo/pi * I(w) cos / d^2, or with
    a ``Receiver`` the pixel's BSDF f cos * I(w) / d^2."""
    spec, w, dist = spot.radiance_to(gb.position)
    cos = dr.maximum(dr.dot(gb.normal, -w), 0.0)
    eps = RAY_EPSILON * gb.scale
    active = gb.mask & (cos > 0) & (dr.max(spec) > 0)
    ray = mi.Ray3f(gb.position + gb.normal * eps, -w)
    ray.maxt = dist * (1.0 - SHADOW_RAY_END) - eps
    visible = active & ~scene.ray_test(ray, active)
    if gb.receiver is None:
        out = dr.select(visible, gb.albedo * spec * cos / math.pi, 0.0)
    else:
        si, bsdf = gb.receiver.interaction(gb.position, gb.normal)
        out = dr.select(visible, gb.receiver.eval(si, bsdf, -w, visible) * spec, 0.0)
    dr.eval(out)
    return out
