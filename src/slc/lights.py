"""LightSet: every light of a Mitsuba scene as one structure of arrays.

Each emissive mesh triangle is one light (the paper's "area light"; a rectangle is a mesh of two); every other finite emitter
(area emitters on disk / sphere shapes, point and spot lights) is one light too. Point and spot
lights are data (``np_punctual``): position, intensity and the spot's frame and falloff constants
in arrays, evaluated for all of them by the same kernel as the triangles, because Mitsuba's emitter
methods are virtual calls that cost per emitter instance (a thousand spots made a pass 5-9x slower
than as many triangles). The rest (disk / sphere area emitters, a spot with a projection texture)
are sampled through Mitsuba's own emitter methods. Infinite emitters (environment,
constant and directional) are kept apart as ``infinite`` lights, outside any light tree as in
pbrt-v4, each sampled once per vertex: directional lights as data too (``sample_directional``:
direction and irradiance in arrays, one loop over all of them), the others through their own
``sample_direction`` (``infinite_emitters``).

Per light: centre c and bounding radius R (the conservative sphere: docs/slc.md, "One light sample"), normal,
area, radiance, maximum intensity I = lum(L) * A (a diffuse emitter's intensity peaks along its
normal) and power. Numpy copies (``np_*``) serve one-time CPU work such as building trees;
Dr.Jit copies serve kernels. What a light sample reads of a triangle (vertices, normal, area,
radiance) is one 16-float record, a cache line read by two packet gathers (``triangle``): 16
scalar gathers cost several times as much on a CPU.

Point sampling and its density live here side by side (pbrt-v4 keeps ``Sample`` and ``PMF`` of a
light together): ``sample_point`` draws y on light j for a shading point x with density q(y) per
unit solid angle at x, and ``pdf_point`` returns that same q for a point a ray happened to hit,
which MIS needs. On a triangle of area A, y is uniform in area, so

    q(y) = |y - x|^2 / (|cos_y| A),   cos_y = n_j . (y - x) / |y - x|,

n_j the face normal, and y emits toward x where Mitsuba's area emitter says so (``area.cpp``:
cos_theta(si.wi) > 0 in the shading frame): where n_s(y) . (x - y) > 0, n_s the normalised
interpolation of the vertex normals at y (mesh.cpp's shading normal; negated with flip_normals),
or the face normal for a mesh without vertex normals; q is 0 where y does not emit toward x.
Mitsuba's own ``sample_direction`` divides by the shading cosine instead of cos_y; that is not the
density of a point uniform in area, and NEE and BSDF hits then estimate different integrals unless
n_s = +-n_j, so the face normal's cosine is kept;

a point or spot light at y gives Mitsuba's ``sample_direction`` of its emitter,
Le / q = I * falloff(-d) / |y - x|^2 with q a delta, where a spot's falloff is
``spot.cpp``'s ``falloff_curve``: with cos = normalize(M^-1 (x - y)).z (M the linear part of
``to_world``), 1 for cos >= cos(beam_width), (cutoff - acos(cos)) / (cutoff - beam_width) between,
0 for cos <= cos(cutoff_angle); a point light's falloff is 1. Other emitters use Mitsuba's own
``sample_direction`` / ``pdf_direction``.
"""
from __future__ import annotations

import hashlib
import logging
import math
from dataclasses import dataclass

import numpy as np

from slc.backend import dr, mi, upload
from slc.errors import InputError
from slc.metrics import LUMINANCE

log = logging.getLogger("slc")

TRIANGLE, EMITTER = 0, 1   # light kinds (an EMITTER light is any finite non-mesh emitter)
#: A punctual light's record (``LightSet.punctual``, two 8-float packets): M^-1 row major (9 floats),
#: cos(cutoff), cos(beam width), cutoff (radians), 1 / (cutoff - beam width), 3 unused.
RECORD = 16
_NO_CONE = -2.0  # a point light's cosines: every direction is inside its "beam"


def luminance(rgb: np.typing.ArrayLike) -> np.ndarray:
    """Rec. 709 luminance of RGB values (last axis)."""
    return np.asarray(rgb, np.float64) @ LUMINANCE


def _rgb(params, key, what):
    if key not in params:
        raise InputError(f"{what}: only constant (rgb) emission is supported, not a texture")
    v = np.array(params[key], np.float64).reshape(-1)
    v = np.broadcast_to(v, (3,)) if v.size == 1 else v[:3]
    if not np.all(np.isfinite(v)) or np.any(v < 0):
        raise InputError(f"{what}: emission must be finite and non-negative, got {v.tolist()}")
    return v


@dataclass
class _Part:
    """Lights contributed by one emitter, before concatenation."""
    p0: np.ndarray
    p1: np.ndarray
    p2: np.ndarray
    radiance: np.ndarray   # (n, 3): radiance (area) or intensity (point, spot)
    intensity: np.ndarray  # (n,) max intensity I
    power: np.ndarray      # (n,) luminance power
    kind: int
    emitter: int           # index in scene.emitters()
    center: np.ndarray     # (n, 3) centre of the conservative bounding sphere
    radius: np.ndarray     # (n,) its radius R
    side: float = 1.0      # -1 for a mesh with flip_normals: it emits against its winding
    record: np.ndarray = None  # (n, 13) for point and spot lights evaluated as data (``RECORD``)
    shading: np.ndarray = None  # (n, 3, 3) a mesh's vertex normals per face (negated with flip_normals)


def _cross(a, b):
    """np.cross of (..., 3) arrays, the same products and differences without its axis shuffling
    (3x faster at 10^6 rows)."""
    a0, a1, a2, b0, b1, b2 = a[..., 0], a[..., 1], a[..., 2], b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=-1)


def _dot(a, b):
    """Sum over the last axis (3) of a * b in numpy's order, (x + y) + z, without a reduction over
    a 3-long axis (several times faster at 10^6 rows): np.sum(a * b, axis=-1), bit for bit."""
    return (a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1]) + a[..., 2] * b[..., 2]


def _norm(v):
    """np.linalg.norm(v, axis=-1) of (..., 3), bit for bit (``_dot``)."""
    return np.sqrt(_dot(v, v))


def _triangles(emitter, shape, index, name):
    V = np.array(shape.vertex_positions_buffer(), np.float64).reshape(-1, 3)
    F = np.array(shape.faces_buffer(), np.int64).reshape(-1, 3)
    if not np.all(np.isfinite(V)):
        raise InputError(f"NaN or Inf vertex coordinates in emissive mesh {name!r}")
    L = _rgb(mi.traverse(emitter), "radiance.value", f"emitter of {name!r}")
    P = np.take(V, F, axis=0)
    p0, p1, p2 = P[:, 0], P[:, 1], P[:, 2]
    area = 0.5 * _norm(_cross(p1 - p0, p2 - p0))
    # Degenerate relative to the triangle's own size: a bound relative to the coordinates' magnitude
    # dropped every 0.1 m lamp of a scene placed 10^5 from the origin.
    edge2 = np.maximum(np.maximum(_dot(p0 - p2, p0 - p2), _dot(p1 - p0, p1 - p0)), _dot(p2 - p1, p2 - p1))
    keep = area > 1e-12 * edge2
    if not np.all(keep):
        log.info("dropped %d zero-area emissive triangles of %r", int(np.sum(~keep)), name)
    c = (p0 + p1 + p2) / 3  # P.mean(axis=1): the same sum
    R = np.maximum(np.maximum(_norm(p0 - c), _norm(p1 - c)), _norm(p2 - c)) * (1 + 1e-6)
    side = -1.0 if shape.has_flipped_normals() else 1.0
    N = _vertex_normals(shape)
    shading = None if N is None else side * N[F]
    part = _Part(p0, p1, p2, np.tile(L, (len(F), 1)), luminance(L) * area,
                 math.pi * luminance(L) * area, TRIANGLE, index, c, R, side, shading=shading)
    return part, keep


def _vertex_normals(shape):
    """A mesh's vertex normals as stored (Mitsuba interpolates them, then normalises), or None."""
    return np.array(shape.vertex_normals_buffer(), np.float64).reshape(-1, 3) if shape.has_vertex_normals() else None


def _shading_cone(N):
    """-> (axis, spread) of rows of three normals (n, 3, 3): the unit direction of their unit
    vectors' sum and the largest angle between it and any of them (exactly that normal and 0 when
    the three are equal; spread pi where a normal is zero). The angles are computed only where the
    normals differ; rows of one normal (n, 1, 3) stand for three equal ones (a mesh without vertex
    normals: its face normal)."""
    same = np.all(N == N[:, :1], axis=(1, 2))
    axis, spread = np.empty((len(N), 3)), np.zeros(len(N))
    with np.errstate(invalid="ignore", divide="ignore"):
        n0 = N[same, 0]
        axis[same] = n0 / _norm(n0)[:, None]
        unit = N[~same] / np.linalg.norm(N[~same], axis=2, keepdims=True)
        w = unit.sum(axis=1)
        w /= np.linalg.norm(w, axis=1, keepdims=True)
        axis[~same] = w
    angle = np.arctan2(np.linalg.norm(_cross(w[:, None], unit), axis=2), np.sum(w[:, None] * unit, axis=2))
    spread[~same] = angle.max(axis=1)
    bad = ~np.isfinite(spread) | ~np.all(np.isfinite(axis), axis=1)
    return np.where(bad[:, None], 0.0, axis), np.where(bad, math.pi, spread)


def _single(emitter, index, name):
    """A non-mesh emitter: one light with a bounding sphere."""
    params = mi.traverse(emitter)
    shape = emitter.get_shape()
    if shape is not None:  # area emitter on a rectangle / disk / sphere
        L = _rgb(params, "radiance.value", f"emitter of {name!r}")
        bb = shape.bbox()
        lo, hi = np.array(bb.min, np.float64).ravel(), np.array(bb.max, np.float64).ravel()
        area = float(np.array(shape.surface_area()).ravel()[0])
        if not (area > 0):
            raise InputError(f"emitter of {name!r} has zero area")
        c, R = 0.5 * (lo + hi), 0.5 * float(np.linalg.norm(hi - lo))
        I, power = luminance(L) * area, math.pi * luminance(L) * area
    else:                  # point or spot light
        L = _rgb(params, "intensity.value", f"light {name!r}")
        c = np.array(emitter.world_transform().translation(), np.float64).ravel() \
            if "position" not in params else np.array(params["position"], np.float64).ravel()
        R, I = 0.0, luminance(L)
        cutoff = float(np.array(params["cutoff_angle"]).ravel()[0]) if "cutoff_angle" in params else 180.0
        power = 2 * math.pi * (1 - math.cos(math.radians(cutoff))) * I
    if not np.all(np.isfinite(c)):
        raise InputError(f"NaN or Inf position for light {name!r}")
    one = c[None]
    record = _punctual(emitter, params) if shape is None else None
    return _Part(one, one, one, L[None], np.array([I]), np.array([power]), EMITTER, index, one, np.array([R]),
                 record=None if record is None else record[None])


def _punctual(emitter, params):
    """The ``RECORD`` floats (less the padding) of a Mitsuba point or spot light, computed in
    float32 as ``spot.cpp``'s constructor does; None for what the arrays cannot express (a spot
    with a projection texture, any other emitter class): it stays on Mitsuba's own methods."""
    f32 = np.float32
    if emitter.class_name() == "PointLight":
        return np.r_[np.eye(3).ravel(), _NO_CONE, _NO_CONE, 0.0, 0.0].astype(f32)
    if emitter.class_name() != "SpotLight" or "texture.value" not in params or "to_world" not in params:
        return None
    deg = f32(math.pi / 180)
    cutoff = f32(np.array(params["cutoff_angle"]).ravel()[0]) * deg
    beam = f32(np.array(params["beam_width"]).ravel()[0]) * deg
    with np.errstate(divide="ignore"):  # cutoff = beam: Mitsuba's 1 / 0 too (only its cone's rim sees it)
        inv_width = f32(1) / (cutoff - beam)
    inverse = np.array(params["to_world"].inverse().matrix, np.float32).reshape(4, 4)[:3, :3]
    return np.r_[inverse.ravel(), np.cos(cutoff), np.cos(beam), cutoff, inv_width].astype(f32)


def _identity(emitter, *arrays) -> bytes:
    """A digest of an emitter's class, parameters and ``arrays``: equal only for lights that
    render alike, so sorting by it gives an order that does not depend on how the scene loaded.
    Positions enter only through ``arrays`` (the caller's, relative to the scene's corner) and
    transforms by their linear part, so a scene moved as a whole keeps its order too."""
    h = hashlib.sha1(emitter.class_name().encode())
    params = mi.traverse(emitter)
    for key in sorted(k for k in params.keys() if k != "position"):
        v = params[key]
        v = np.asarray(v.matrix)[:3, :3] if hasattr(v, "matrix") else v  # transforms
        h.update(key.encode() + np.ascontiguousarray(np.asarray(v, np.float64)).tobytes())
    for a in arrays:
        h.update(np.ascontiguousarray(a, np.float64).tobytes())
    return h.digest()


@dataclass
class PointSample:
    """A point y drawn on one light for a shading point x (``LightSet.sample_point``)."""
    d: mi.Vector3f       # unit direction x -> y
    p: mi.Point3f        # y, the end of the shadow ray
    n: mi.Normal3f       # the light's normal at y (0 for a point light): the shadow ray's end offset
    pdf: mi.Float        # q(y), per unit solid angle at x
    weight: mi.Color3f   # Le(y -> x) / q(y)
    delta: mi.Bool       # a point or spot light: q is a Dirac delta, so no MIS
    ok: mi.Bool          # a usable sample (the light faces x, q > 0)


class LightSet:
    """All finite lights of a scene, in a fixed order (mesh triangles keep their face order)."""

    def __init__(self, scene: mi.Scene):
        self._scene = scene  # Mitsuba's emitters sample and evaluate their own pdfs
        emitters = scene.emitters()
        ids = np.array(dr.reinterpret_array(mi.UInt32, scene.emitters_dr()), np.int64)
        # Registry id of an emitter -> (first light, is mesh): maps a ray hit to its light index.
        first = np.zeros(int(ids.max(initial=0)) + 1, np.uint32)
        is_mesh = np.zeros_like(first, dtype=bool)
        # emitter.get_shape() is a plain Shape; the scene's list has the Mesh with its buffers.
        meshes = {sh.emitter().ptr: sh for sh in scene.shapes() if sh.emitter() is not None and sh.is_mesh()}
        found, infinite = [], []
        corner = np.array(scene.bbox().min, np.float64).ravel()
        for i, em in enumerate(emitters):
            name = em.id() or f"emitter {i}"
            if mi.has_flag(em.flags(), mi.EmitterFlags.Infinite):
                infinite.append((_identity(em), i))
                continue
            shape = meshes.get(em.ptr)
            if shape is not None:
                part, keep = _triangles(em, shape, i, shape.id() or name)
                is_mesh[ids[i]] = True
            else:
                part, keep = _single(em, i, name), np.ones(1, bool)
            found.append((_identity(em, part.p0 - corner, part.p1 - corner, part.p2 - corner, part.radiance,
                                    part.side), i, part, keep))
        # Mitsuba lists a file's emitters in an order that changes from one load to the next (even
        # with parallel=False): order lights by content, so that light i is the same light in every
        # process (a Dask worker's SLC ranges and sampler choices are drawn per light index) and in
        # the same scene moved elsewhere.
        found.sort(key=lambda f: f[0])
        self.infinite = [i for _, i in sorted(infinite)]
        suns = [i for i in self.infinite if emitters[i].class_name() == "DirectionalEmitter"
                and "irradiance.value" in mi.traverse(emitters[i])]
        self.infinite_emitters = [i for i in self.infinite if i not in suns]
        self._directional(scene, [emitters[i] for i in suns])
        parts, keep_mask, count = [], [], 0
        for _, i, part, keep in found:
            first[ids[i]] = count
            count += len(keep)
            parts.append(part)
            keep_mask.append(keep)
        if not parts and not self.infinite:
            raise InputError("the scene has no emitters")
        self.num_dropped = int(sum(np.sum(~k) for k in keep_mask))
        if parts and count == self.num_dropped and not self.infinite:
            raise InputError("every emissive triangle has zero area: the scene has no usable light")
        self._build(parts, keep_mask, first, is_mesh)

    def _directional(self, scene, suns):
        """Directional lights as data: the direction light travels (``to_world``'s z column, as
        ``directional.cpp`` takes it), irradiance, and the scene's bounding sphere, which places the
        far end of a shadow ray as Mitsuba does."""
        self.num_directional = len(suns)
        if not suns:
            return
        d = np.array([np.array(mi.traverse(e)["to_world"].matrix, np.float64).reshape(4, 4)[:3, 2] for e in suns])
        E = np.array([_rgb(mi.traverse(e), "irradiance.value", f"light {e.id()!r}") for e in suns])
        eps = 8.940697e-5  # Mitsuba's math::RayEpsilon<float>
        box = scene.bbox()
        sphere = box.bounding_sphere() if box.valid() else None
        center = np.array(sphere.center, np.float64).ravel() if sphere else np.zeros(3)
        self._sun_center = mi.Point3f(*map(float, center))
        self._sun_radius = max(eps, float(sphere.radius) * (1 + eps)) if sphere else eps
        f = lambda a: mi.Float(np.ascontiguousarray(a, np.float32))
        self.sun_direction = mi.Vector3f(f(d[:, 0]), f(d[:, 1]), f(d[:, 2]))
        self.sun_irradiance = mi.Color3f(f(E[:, 0]), f(E[:, 1]), f(E[:, 2]))
        dr.eval(self.sun_direction, self.sun_irradiance)

    def _build(self, parts, keep_mask, first, is_mesh):
        def cat(field, width=3):
            return np.concatenate([getattr(p, field) for p in parts]) if parts else np.zeros((0, 3) if width == 3 else 0)
        keep = np.concatenate(keep_mask) if parts else np.zeros(0, bool)
        p0, p1, p2 = cat("p0"), cat("p1"), cat("p2")
        kind = np.concatenate([np.full(len(p.p0), p.kind) for p in parts]) if parts else np.zeros(0, int)
        center, radius = cat("center"), cat("radius", 1)
        nrm = _cross(p1 - p0, p2 - p0)
        area2 = _norm(nrm)
        # Mitsuba flips si.n (and so the emitting side) of a flip_normals mesh: the light's normal
        # must follow, or next-event estimation lights one side and BSDF hits the other.
        side = np.concatenate([np.full(len(p.p0), p.side) for p in parts]) if parts else np.zeros(0)
        nrm = nrm * (side / np.maximum(area2, 1e-30))[:, None]
        # The emitting side is Mitsuba's shading normal's (module docstring): a mesh's vertex normals
        # where it has them. Their cone (``np_shading_axis``, ``np_shading_spread``) bounds the light's
        # emitting normals; the face normal is turned to the side they point to.
        self.has_shading_normals = any(p.shading is not None for p in parts)
        shading = nrm[:, None]  # without vertex normals: one per light (the cone of three equal ones)
        if self.has_shading_normals:
            shading = np.repeat(shading, 3, axis=1)
            for p, at in zip(parts, np.cumsum([0] + [len(p.p0) for p in parts])):
                if p.shading is not None:
                    shading[at:at + len(p.p0)] = p.shading
        tri = kind == TRIANGLE
        axis, spread = _shading_cone(shading[tri])
        self.np_shading_axis, self.np_shading_spread = np.zeros_like(nrm), np.zeros(len(kind))
        self.np_shading_axis[tri], self.np_shading_spread[tri] = axis, spread
        nrm = np.where((_dot(nrm, self.np_shading_axis) < 0)[:, None], -nrm, nrm)
        self.np_kind = kind.astype(np.uint32)
        self.np_p0, self.np_p1, self.np_p2 = p0, p1, p2
        self.np_center, self.np_radius = center, radius
        self.np_normal = nrm
        self.np_area = np.where(kind == TRIANGLE, 0.5 * area2, 0.0)
        self.np_radiance = cat("radiance")
        self.np_intensity = np.where(keep, cat("intensity", 1), 0.0)
        self.np_power = np.where(keep, cat("power", 1), 0.0)
        self.np_emitter = np.concatenate([np.full(len(p.p0), p.emitter) for p in parts]).astype(np.uint32) \
            if parts else np.zeros(0, np.uint32)
        self.num_lights = len(kind)
        # Point and spot lights as data: their records by light index (zeros for the other lights).
        record = np.zeros((len(kind), RECORD), np.float32)
        self.np_punctual = np.zeros(len(kind), bool)
        for p, at in zip(parts, np.cumsum([0] + [len(p.p0) for p in parts])):
            if p.record is not None:
                record[at:at + len(p.p0), :p.record.shape[1]] = p.record
                self.np_punctual[at:at + len(p.p0)] = True
        self.np_record = record
        self.has_emitter_lights = bool(np.any((kind == EMITTER) & ~self.np_punctual))  # on Mitsuba's methods
        self.has_punctual_lights = bool(np.any(self.np_punctual))
        self.num_spot_lights = int(np.sum(self.np_punctual & (record[:, 9] != _NO_CONE)))
        f = lambda a: mi.Float(np.ascontiguousarray(a, np.float32))
        v = lambda a, T=mi.Point3f: T(f(a[:, 0]), f(a[:, 1]), f(a[:, 2]))
        # (p0, p1, p2.xy) and (p2.z, normal, area, radiance) per light: ``triangle``.
        self.triangles = upload(mi.Float, np.concatenate(
            [p0, p1, p2, nrm, self.np_area[:, None], self.np_radiance], 1).astype(np.float32))
        self.center, self.radius = v(center), f(radius)
        self.shading = tuple(v(shading[:, k], mi.Vector3f) for k in range(3)) if self.has_shading_normals else None
        self.intensity, self.power = f(self.np_intensity), f(self.np_power)
        self.kind, self.emitter = mi.UInt32(self.np_kind), mi.UInt32(self.np_emitter)
        self._first, self._is_mesh = mi.UInt32(first), mi.Bool(is_mesh)
        self.punctual = upload(mi.Float, record.ravel()) if self.has_punctual_lights else None
        self.is_punctual = mi.Bool(self.np_punctual)
        dr.eval(self.center, self.radius, self.intensity, self.power, self.kind, self.emitter, self._first,
                self._is_mesh)

    def __len__(self) -> int:
        return self.num_lights

    # -- point sampling and its density, in one place -------------------------------------------
    def triangle(self, j: mi.UInt32, active: mi.Bool, vertices: bool = True):
        """-> (p0, p1, p2, face normal, area, radiance) of light j from its record (the vertices
        None without ``vertices``: the second packet alone)."""
        w = dr.width(j)
        b = dr.gather(mi.ArrayXf, self.triangles, 2 * j + 1, active, shape=(8, w))
        n, area, radiance = mi.Normal3f(b[1], b[2], b[3]), b[4], mi.Color3f(b[5], b[6], b[7])
        if not vertices:
            return None, None, None, n, area, radiance
        a = dr.gather(mi.ArrayXf, self.triangles, 2 * j, active, shape=(8, w))
        return (mi.Point3f(a[0], a[1], a[2]), mi.Point3f(a[3], a[4], a[5]), mi.Point3f(a[6], a[7], b[0]),
                n, area, radiance)

    @staticmethod
    def _triangle_pdf(n: mi.Normal3f, area: mi.Float, dv: mi.Vector3f):
        """-> (direction, q, cos_y) for the point at the end of dv = y - x on a triangle of face
        normal n and area A (module docstring; cos_y > 0 on the emitting side of the face normal);
        q is not a density where y does not emit toward x."""
        dist2 = dr.squared_norm(dv)
        d = dv * dr.rsqrt(dist2)
        cos_l = -dr.dot(n, d)
        return d, dist2 / (dr.abs(cos_l) * area), cos_l

    def _emitter(self, j: mi.UInt32, active: mi.Bool):
        """-> (Mitsuba emitter of light j, mask of the lanes where light j is one)."""
        is_em = active & (dr.gather(mi.UInt32, self.kind, j, active) == EMITTER)
        if self.has_punctual_lights:
            is_em &= ~dr.gather(mi.Bool, self.is_punctual, j, is_em)
        return dr.gather(mi.EmitterPtr, self._scene.emitters_dr(),
                         dr.gather(mi.UInt32, self.emitter, j, is_em), is_em), is_em

    def _falloff(self, j: mi.UInt32, d: mi.Vector3f, active: mi.Bool) -> mi.Float:
        """``spot.cpp``'s ``falloff_curve`` of punctual light j towards the unit direction d (from
        the light; 1 for a point light), from its record: two packet gathers, no virtual call."""
        w = dr.width(j)
        a = dr.gather(mi.ArrayXf, self.punctual, 2 * j, active, shape=(8, w))
        b = dr.gather(mi.ArrayXf, self.punctual, 2 * j + 1, active, shape=(8, w))
        # Mitsuba's Transform * Vector: column 0 times x, then fused multiply-adds of columns 1 and 2.
        row = lambda m0, m1, m2: dr.fma(m2, d.z, dr.fma(m1, d.y, m0 * d.x))
        local = mi.Vector3f(row(a[0], a[1], a[2]), row(a[3], a[4], a[5]), row(a[6], a[7], b[0]))
        cos_theta = dr.normalize(local).z
        cos_cutoff, cos_beam, cutoff, inv_width = b[1], b[2], b[3], b[4]
        beam = dr.select(cos_theta >= cos_beam, 1.0, (cutoff - dr.acos(cos_theta)) * inv_width)
        return dr.select(cos_theta > cos_cutoff, beam, 0.0)

    def sample_point(self, j: mi.UInt32, si: mi.SurfaceInteraction3f, u: mi.Point2f,
                     active: mi.Bool) -> PointSample:
        """A point on light j for the shading point ``si`` from the uniforms u: uniform in area
        on a triangle (sqrt-warped barycentrics), the light's position for a point or spot light
        (the same values as Mitsuba's ``sample_direction``), Mitsuba's ``sample_direction`` otherwise."""
        su = dr.sqrt(u.x)
        p0, p1, p2, n, area, radiance = self.triangle(j, active)
        y = p0 * (1.0 - su) + p1 * (su * (1.0 - u.y)) + p2 * (su * u.y)
        d, q, cos_l = self._triangle_pdf(n, area, y - si.p)
        emits = cos_l > 0
        if self.has_shading_normals:  # Mitsuba's shading normal at y: the same interpolation
            n0, n1, n2 = (dr.gather(mi.Vector3f, a, j, active) for a in self.shading)
            emits = dr.dot(n0 * (1.0 - su) + n1 * (su * (1.0 - u.y)) + n2 * (su * u.y), d) < 0
        s = PointSample(d, y, n, q, radiance / q, mi.Bool(False), active & emits)
        if self.has_punctual_lights:
            pu = active & dr.gather(mi.Bool, self.is_punctual, j, active)
            dv = p0 - si.p
            inv_dist = dr.rcp(dr.norm(dv))
            dp = dv * inv_dist
            falloff = self._falloff(j, -dp, pu)
            s = PointSample(dr.select(pu, dp, s.d), dr.select(pu, p0, s.p), dr.select(pu, mi.Normal3f(0.0), s.n),
                            dr.select(pu, 1.0, s.pdf), dr.select(pu, radiance * (falloff * dr.square(inv_dist)), s.weight),
                            pu, dr.select(pu, falloff > 0, s.ok))
        if self.has_emitter_lights:
            em, is_em = self._emitter(j, active)
            ds, w = em.sample_direction(si, u, is_em)
            s = PointSample(dr.select(is_em, ds.d, s.d), dr.select(is_em, ds.p, s.p),
                            dr.select(is_em, ds.n, s.n), dr.select(is_em, ds.pdf, s.pdf),
                            dr.select(is_em, w, s.weight), dr.select(is_em, ds.delta, s.delta),
                            dr.select(is_em, ds.pdf > 0, s.ok))
        return s

    def sample_directional(self, k: mi.UInt32, si: mi.SurfaceInteraction3f, active: mi.Bool) -> PointSample:
        """Directional light k at ``si``: Mitsuba's ``sample_direction`` of that emitter (a delta
        of weight E, its point twice the scene's bounding radius away against the light)."""
        d = dr.gather(mi.Vector3f, self.sun_direction, k, active)
        dist = 2.0 * dr.maximum(self._sun_radius, dr.norm(si.p - self._sun_center))
        return PointSample(-d, si.p - d * dist, mi.Normal3f(0.0), mi.Float(1.0),
                           dr.gather(mi.Color3f, self.sun_irradiance, k, active), mi.Bool(True), active)

    def pdf_point(self, j: mi.UInt32, prev_si: mi.Interaction3f, si: mi.SurfaceInteraction3f,
                  active: mi.Bool) -> mi.Float:
        """q of the point ``si`` on light j (a ray hit) seen from ``prev_si``: the density with
        which ``sample_point`` at ``prev_si`` draws it (0 where the hit does not emit toward
        ``prev_si``: its shading normal faces away, as for Mitsuba's area emitter)."""
        _, _, _, n, area, _ = self.triangle(j, active, vertices=False)
        _, q, _ = self._triangle_pdf(n, area, si.p - prev_si.p)
        q = dr.select(active & (dr.dot(si.sh_frame.n, si.p - prev_si.p) < 0), q, 0.0)
        if self.has_emitter_lights:
            em, is_em = self._emitter(j, active)
            ds = mi.DirectionSample3f(self._scene, si, prev_si)
            q = dr.select(is_em, em.pdf_direction(prev_si, ds, is_em), q)
        return q

    def hit_index(self, si: mi.SurfaceInteraction3f, emitter: mi.EmitterPtr, active: mi.Bool) -> mi.UInt32:
        """Light index of a ray hit on ``emitter``: the mesh's first light + primitive index."""
        eid = dr.reinterpret_array(mi.UInt32, emitter)
        first = dr.gather(mi.UInt32, self._first, eid, active)
        mesh = dr.gather(mi.Bool, self._is_mesh, eid, active)
        return first + dr.select(mesh, si.prim_index, 0)

    def summary(self) -> dict[str, int]:
        """Light counts; ``emitter_lights`` are the finite non-mesh emitters, point and spot lights
        (evaluated as data) among them."""
        kinds = np.bincount(self.np_kind, minlength=2) if self.num_lights else np.zeros(2, int)
        punctual = int(np.sum(self.np_punctual))
        return {"lights": int(self.num_lights), "triangle_lights": int(kinds[TRIANGLE]),
                "emitter_lights": int(kinds[EMITTER]),
                "point_lights": punctual - self.num_spot_lights, "spot_lights": self.num_spot_lights,
                "infinite_lights": len(self.infinite), "dropped_zero_area": self.num_dropped}
