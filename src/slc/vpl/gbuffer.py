"""Camera G-buffer by ray casting (one ray through each pixel centre) and direct spot light.

Deferred shading needs, per pixel: world position, a normal facing the camera, the diffuse albedo
(applied after denoising, so texture detail is not blurred), view-space depth (for clusters and
the denoiser) and a coverage mask. Arrays are flat Dr.Jit arrays in row-major pixel order.
"""
import math
from dataclasses import dataclass

from slc.backend import dr, mi, shifted, with_slack

#: Shadow rays start this far (relative to the scene size) off the surface.
RAY_EPSILON = 1e-4
#: ... and end this fraction of the distance short of the light (a VPL sits on a surface).
SHADOW_RAY_END = 1e-3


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
    if materials:
        albedo = mi.Color3f(dr.select(mask, materials.albedo(si, n, -ray.d, mask), 0.0))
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
                   scale if math.isfinite(scale) else 1.0, pad, (p, n, depth, mask) if pad else None)


def direct_light(scene, gb, spot):
    """Diffuse direct light from the spot with one shadow ray per pixel: albedo/pi * I(w) cos / d^2."""
    spec, w, dist = spot.radiance_to(gb.position)
    cos = dr.maximum(dr.dot(gb.normal, -w), 0.0)
    eps = RAY_EPSILON * gb.scale
    active = gb.mask & (cos > 0) & (dr.max(spec) > 0)
    ray = mi.Ray3f(gb.position + gb.normal * eps, -w)
    ray.maxt = dist * (1.0 - SHADOW_RAY_END) - eps
    visible = active & ~scene.ray_test(ray, active)
    out = dr.select(visible, gb.albedo * spec * cos / math.pi, 0.0)
    dr.eval(out)
    return out
