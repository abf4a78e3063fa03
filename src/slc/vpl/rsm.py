"""Virtual point lights from a reflective shadow map (RSM) of the primary spot light [Dachsbacher05].

The RSM is an R x R perspective image seen from the spot light whose frustum just contains the
cone. Each texel whose ray hits a lit surface becomes one VPL at the hit point with the surface
normal and the flux the texel reflects: Phi = I(w) * dOmega * albedo, where I(w) is the spot's
intensity (with its cone fall-off) and dOmega the texel's solid angle. A diffuse reflector emits
that flux with a cosine lobe, I_vpl(w) = Phi / pi * cos where cos > MIN_EMISSION_COS (else 0), so
its maximum intensity, used for the random range, is lum(Phi) / pi. Texels that miss, or lie outside
the cone, carry no flux and are dropped (so N is R^2 minus those); each VPL keeps its texel
coordinates, which assign it to an interleaved-sampling subset (a regular sub-grid of the RSM:
every subset covers the whole cone).

A texel on a BSDF with a glossy microfacet lobe (``materials``) makes a *glossy VPL*: its flux is
the light arriving, Phi = I(w) * dOmega, and it emits I_vpl(w) = Phi f(w_s, w) cos, Mitsuba's eval
of the BSDF with w_s the direction to the spot (``Lobe``).
"""
import functools
import math
from dataclasses import dataclass, fields, replace

import numpy as np

from slc.backend import dr, mi
from slc.errors import InputError
from slc.metrics import LUMINANCE
from slc.vpl import ellipsoid
from slc.vpl.interleave import PERIOD

#: A VPL's cosine lobe is cut off at this grazing cosine (0.06 degrees above its surface): it adds
#: at most 1e-3 of a VPL's peak, and it lets culling drop a VPL from every bin of its own flat
#: surface, where exact 0 = cos would otherwise be decided by rounding, pixel by pixel.
MIN_EMISSION_COS = 1e-3


@dataclass(frozen=True)
class Spot:
    """A Mitsuba ``spot`` emitter: pose, cone and intensity (what the RSM and direct light need)."""
    position: np.ndarray    # (3,)
    frame: np.ndarray       # (3, 3): rows are the light's x, y and z (forward) axes in world space
    cutoff: float           # radians: no light beyond
    beam_width: float       # radians: full intensity inside, linear fall-off in angle to the cutoff
    intensity: np.ndarray   # (3,) RGB radiant intensity on the axis, W/sr

    @staticmethod
    def from_scene(scene):
        """The scene's spot emitter (the first one when several): an InputError when it has none."""
        spots = [e for e in scene.emitters() if e.class_name() == "SpotLight"]
        if not spots:
            kinds = sorted({e.class_name() for e in scene.emitters()}) or ["none"]
            raise InputError("the VPL renderer needs a spot light as its primary light, but the scene has "
                             f"no 'spot' emitter (emitters: {', '.join(kinds)})")
        p = mi.traverse(spots[0])
        if "texture.value" not in p:
            raise InputError("textured spot lights are not supported by the VPL renderer")
        m = np.array(p["to_world"].matrix, np.float64).reshape(4, 4)
        axes = m[:3, :3].T
        frame = axes / np.linalg.norm(axes, axis=1, keepdims=True)
        cutoff = math.radians(float(p["cutoff_angle"][0]))
        beam = min(math.radians(float(p["beam_width"][0])), cutoff)
        intensity = np.array(p["intensity.value"], np.float64).reshape(-1)[:3] * float(p["texture.value"][0])
        return Spot(m[:3, 3].copy(), frame, cutoff, beam, intensity)

    def swept(self, angle):
        """The light turned by ``angle`` radians about its own up axis (the animation's motion)."""
        c, s = math.cos(angle), math.sin(angle)
        x, y, z = self.frame
        return replace(self, frame=np.stack([c * x - s * z, y, s * x + c * z]))

    def falloff(self, cos_theta):
        """Mitsuba's spot profile: 1 inside the beam, linear in angle to 0 at the cutoff (Dr.Jit)."""
        ramp = (self.cutoff - dr.acos(dr.clip(cos_theta, -1.0, 1.0))) / max(self.cutoff - self.beam_width, 1e-9)
        inner = dr.select(cos_theta >= math.cos(self.beam_width), 1.0, ramp)
        return dr.select(cos_theta > math.cos(self.cutoff), inner, 0.0)

    def radiance_to(self, p):
        """Intensity toward points ``p`` (mi.Point3f) divided by distance^2, and the unit direction."""
        o = mi.Point3f(*map(float, self.position))
        d = p - o
        dist2 = dr.squared_norm(d)
        w = d * dr.rsqrt(dist2)
        fwd = mi.Vector3f(*map(float, self.frame[2]))
        return mi.Color3f(*map(float, self.intensity)) * self.falloff(dr.dot(w, fwd)) / dist2, w, dr.sqrt(dist2)


@dataclass
class Lobe:
    """What a glossy VPL's emission and range need, one row per VPL (numpy, float32); rows with
    alpha 0 are diffuse VPLs (flux already times their albedo, ``diffuse`` 1)."""
    bsdf: np.ndarray       # (N,) Mitsuba's instance id of the BSDF, as a float (exact below 2^24)
    uv: np.ndarray         # (N, 2) texture coordinates
    tangent: np.ndarray    # (N, 3) unit, in the plane of incidence: w_s = sin * tangent + cos_s * normal
    cos_s: np.ndarray      # (N,) cosine of the direction to the spot
    alpha: np.ndarray      # (N,) GGX alpha of the glossy lobe (0: a diffuse VPL)
    stretch: np.ndarray    # (N,) the lobe bound's scale (``materials.BECKMANN_STRETCH`` or 1)
    diffuse: np.ndarray    # (N, 3) the diffuse part's albedo: flux x it is the VPL's diffuse flux
    mirror: np.ndarray     # (N, 3) f cos towards the mirror direction, the lobe's peak

    def subset(self, rows):
        return Lobe(*(getattr(self, f.name)[rows] for f in fields(self)))


@dataclass
class VPLs:
    """Structure of arrays (numpy), one row per VPL."""
    position: np.ndarray   # (N, 3) float32
    normal: np.ndarray     # (N, 3) float32, facing the spot light
    flux: np.ndarray       # (N, 3) float32, W (a glossy VPL: the flux arriving)
    texel: np.ndarray      # (N, 2) int: RSM texel (tx, ty)
    lobe: Lobe = None      # scenes with glossy VPLs

    def __len__(self):
        return len(self.flux)

    @property
    def max_intensity(self):
        """max_w I(w) = lum(Phi) / pi for the cosine lobe (a glossy VPL's diffuse part): the I_i of the
        tolerance (docs/vpl.md, "ranges")."""
        flux = self.flux if self.lobe is None else self.flux * self.lobe.diffuse
        return (flux @ LUMINANCE) / math.pi

    @property
    def peak_intensity(self):
        """A glossy VPL's largest intensity, lum(Phi f cos) towards the mirror direction."""
        return (self.flux * self.lobe.mirror) @ LUMINANCE

    def subset(self, rows):
        return VPLs(self.position[rows], self.normal[rows], self.flux[rows], self.texel[rows],
                    self.lobe and self.lobe.subset(rows))


def rsm_resolution(num_vpls):
    """N VPLs -> the square RSM side R with R^2 = N (1,024 -> 32, ..., 65,536 -> 256)."""
    r = int(round(math.sqrt(num_vpls)))
    if r * r != num_vpls or r < PERIOD:  # at least one VPL per interleaved subset
        raise InputError(f"--vpls must be a square number of at least {PERIOD * PERIOD} (the RSM is R x R), "
                         f"got {num_vpls}")
    return r


@functools.lru_cache(maxsize=8)
def _texel_order(res):
    """RSM texels (row-major index) in interleave-subset order: by phase (ty mod P, tx mod P), then
    row-major, so the VPLs come out grouped by subset and need no sorting every frame."""
    ty, tx = np.divmod(np.arange(res * res), res)
    return np.lexsort((tx, ty, (ty % PERIOD) * PERIOD + tx % PERIOD)).astype(np.uint32)


def render_rsm(scene, spot, res, materials=None):
    """Cast one ray per RSM texel from the spot light and turn each lit hit into a VPL (in
    ``_texel_order``). ``materials`` (a ``materials.Materials`` when the scene has BSDFs with other
    lobes than diffuse reflection): those with a glossy lobe make glossy VPLs, the others reflect
    their diffuse part only."""
    t = math.tan(spot.cutoff)
    order = _texel_order(res)
    idx = mi.UInt32(order)
    tx, ty = idx % res, idx // res
    u = (2.0 * (mi.Float(tx) + 0.5) / res - 1.0) * t
    v = (2.0 * (mi.Float(ty) + 0.5) / res - 1.0) * t
    texel = 2.0 * t / res
    solid_angle = texel * texel / dr.power(1.0 + u * u + v * v, 1.5)
    F = spot.frame
    d = dr.normalize(mi.Vector3f(*map(float, F[0])) * u + mi.Vector3f(*map(float, F[1])) * v
                     + mi.Vector3f(*map(float, F[2])))
    ray = mi.Ray3f(mi.Point3f(*map(float, spot.position)), d)
    si = scene.ray_intersect(ray, ray_flags=mi.RayFlags.All, coherent=True)
    valid = si.is_valid()
    n = si.sh_frame.n
    n = dr.select(dr.dot(n, d) > 0, -n, n)
    intensity = mi.Color3f(*map(float, spot.intensity)) * spot.falloff(dr.dot(d, mi.Vector3f(*map(float, F[2]))))
    arriving = dr.select(valid, intensity * solid_angle, 0.0)
    lobe = None
    if materials:
        albedo = materials.albedo(si, n, -d, valid)
    else:
        albedo = si.bsdf().eval_diffuse_reflectance(si, valid)
    if materials and materials.glossy:
        lobe, flux = _lobe(si, n, -d, valid, materials, arriving, albedo)
    else:
        flux = arriving * albedo
    dr.eval(si.p, n, flux)
    flux_np = np.array(flux, np.float32).T
    power = flux_np if lobe is None else flux_np * (lobe.diffuse + lobe.mirror)
    keep = np.nonzero(power @ LUMINANCE > 0)[0]
    pos = np.array(si.p, np.float32).T[keep]
    nrm = np.array(n, np.float32).T[keep]
    texel = order[keep].astype(np.int32)  # int32: the per-frame subset split reads it (faster than int64)
    return VPLs(np.ascontiguousarray(pos), np.ascontiguousarray(nrm), np.ascontiguousarray(flux_np[keep]),
                np.stack([texel % res, texel // res], 1), lobe and lobe.subset(keep))


def _lobe(si, n, ws, valid, materials, arriving, albedo):
    """The texels' ``Lobe`` (the BSDF evaluated in a frame whose tangent lies in the plane of
    incidence) and their flux: the light arriving for a glossy VPL, times the albedo for a diffuse one."""
    alpha, stretch = materials.lobe(si, valid)
    glossy = valid & (alpha > 0)
    cos_s = dr.clip(dr.dot(n, ws), 0.0, 1.0)
    s = mi.SurfaceInteraction3f(si)
    s.sh_frame = ellipsoid.frame(n, ws, si.sh_frame.s)
    t = s.sh_frame.s
    sin_s = dr.safe_sqrt(1.0 - cos_s * cos_s)
    s.wi = mi.Vector3f(sin_s, 0.0, cos_s)
    mirror = si.bsdf().eval(mi.BSDFContext(), s, mi.Vector3f(-sin_s, 0.0, cos_s), glossy)
    diffuse = dr.select(glossy, albedo, 1.0)
    flux = dr.select(glossy, arriving, arriving * albedo)
    key = dr.select(glossy, mi.Float(dr.reinterpret_array(mi.UInt32, si.bsdf())), 0.0)
    dr.eval(t, cos_s, mirror, diffuse, flux, key, alpha, stretch)
    host = lambda x: np.ascontiguousarray(np.array(x, np.float32).T)  # noqa: E731
    lobe = Lobe(host(key), host(si.uv), host(t), host(cos_s), host(dr.select(glossy, alpha, 0.0)), host(stretch),
                host(diffuse), host(dr.select(glossy, mirror, 0.0)))
    return lobe, flux
