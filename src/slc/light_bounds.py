"""Light bounds and their importance at a shading point (Conty Estevez & Kulla 2018; pbrt-v4).

A ``Bounds`` row bounds one light or a group of lights by
  * an axis-aligned box (lo, hi),
  * phi, the total power,
  * a normal cone (axis w, half angle theta_o) containing every emitter normal, and
  * theta_e, how far beyond its normal an emitter still emits (pi/2 for a diffuse one-sided
    emitter), plus a two-sided flag (emission along -w too).

Importance of bounds B at a point p with unit normal n (pbrt-v4's ``LightBounds::Importance``):

    I(p, n) = phi * cos(theta') * cos(theta_i') / max(d^2, r^2),       0 where theta' >= theta_e,

with c, r the centre and radius of the box's bounding sphere, d = |p - c|, theta_w the angle
between w and p - c, theta_b the half angle the sphere subtends at p (pi inside it), and
theta' = max(theta_w - theta_o - theta_b, 0), the smallest angle any emitter in B can make
between its normal and a direction toward p, theta_i' = max(theta_i - theta_b, 0) with
theta_i the angle between n and p - c. Why: power falls off with d^2 and with the emitter's and
the receiver's cosines; taking each cosine at its most favourable angle over the box makes I
an optimistic bound, so I = 0 only where no light in B can reach p (which keeps the sampler
unbiased). One deliberate change from pbrt-v4: the distance is clamped to r^2 (the sphere's
squared radius) instead of pbrt's ``|diagonal| / 2``, a length, so the importance does not depend
on the scene's unit of length.

Rounding. ``BoundsTable`` evaluates I in float32 (u = 2^-24), and a bound that rounds to 0 where a
light reaches p loses that light for good. Two inputs did: (a) the float32 centre of a box far
from the origin is up to half an ulp off per coordinate (2.4e-4 m at 10^4), as much as a
sub-millimetre light's radius, so the sphere around it missed part of the light (of the grazing
points that a 0.5 mm triangle at 10^4 reaches, 2-5 % got importance 0); (b) sin theta_w taken as
sqrt(1 - cos^2 theta_w) is off by up to sqrt(2u) = 3.5e-4 where theta_w is near 0 or pi (a node cone
of half angle pi/2 - 1e-4 seen from behind: importance 0 where the exact bound's cosine is 2e-4).
So: the stored radius is r' = (r + |c32 - c|) (1 + 2^-20), a sphere around the float32 centre
c32 that holds the exact one (and 2^-20 = 16 u covers the relative rounding of d^2 and r'^2 / d^2,
so the float32 sin^2 theta_b is never below the exact one's; cos theta_b = sqrt(1 - sin^2 theta_b)
is then no larger where sin^2 theta_b >= 1/2, the subtraction being exact there, and within 2u
elsewhere); sin theta_w and sin theta_i are |a x b| of the unit vectors, within a few u at every
angle. What remains are absolute errors of a few u per cosine and sine (unit vectors rounded to
float32: <= 6u in each dot or cross product; the stored cos / sin theta_o: u; each rotation
cos a cos b + sin a sin b: its inputs' errors times <= sqrt 2, plus 3u), which add up to
|float32 cos theta' - exact| <= ``COS_ERROR`` = 64u. I is therefore 0 only where
cos theta' <= cos theta_e - ``COS_MARGIN`` (2^-16 = 256u, four times that), and the two cosine
factors are floored at ``COS_MARGIN``: a bound that is positive in exact arithmetic stays
positive. Importance changes only below that cosine (and by the relative 2^-20 of the radius);
tests/test_light_bounds.py checks the error bound on adversarial inputs.
"""
import math
from dataclasses import dataclass

import numpy as np

from slc.backend import dr, mi, upload
from slc.lights import EMITTER

#: Bound on |float32 cos theta' - exact cos theta'| (module docstring, "Rounding"), and the margin
#: below cos theta_e within which a bound is still positive.
COS_ERROR = 64 * 2.0 ** -24
COS_MARGIN = 2.0 ** -16
#: Relative widening of the stored bounding-sphere radius (16 u, module docstring).
_R_REL = 2.0 ** -20
#: The widest spread of a triangle's shading normals that keeps a cone (of that angle) rather than
#: the whole sphere: the sphere tree's leaf test takes one normal per light, and its margin
#: (1e-5 of |x - c|) holds a normal off by 1e-6 rad.
FLAT_SPREAD = 1e-6


@dataclass
class Bounds:
    """Numpy rows of light bounds (one per light or per node)."""
    lo: np.ndarray         # (n, 3)
    hi: np.ndarray         # (n, 3)
    axis: np.ndarray       # (n, 3) unit normal-cone axis w
    theta_o: np.ndarray    # (n,) normal-cone half angle, in [0, pi]
    theta_e: np.ndarray    # (n,) emission spread beyond the normals, in [0, pi/2]
    phi: np.ndarray        # (n,) power
    two_sided: np.ndarray  # (n,) bool

    def __len__(self):
        return len(self.phi)

    def take(self, idx):
        return Bounds(*(getattr(self, f)[idx] for f in self.__dataclass_fields__))


def light_bounds(lights):
    """Bounds of every light of a LightSet. Triangles emit one-sided (theta_e = pi/2) along their
    shading normals (``LightSet.np_shading_axis``: the face normal, or the vertex normals' cone
    where the mesh has them): a cone of angle 0 when they are one direction, of their spread up to
    ``FLAT_SPREAD``, and the whole sphere beyond (the sphere tree's leaves hold one normal each).
    Other emitters get their bounding sphere's box and the whole sphere of directions
    (theta_o = pi), as pbrt-v4 does for point lights."""
    other = lights.np_kind == EMITTER
    P = np.stack([lights.np_p0, lights.np_p1, lights.np_p2])
    R = lights.np_radius[:, None]
    lo = np.where(other[:, None], lights.np_center - R, P.min(axis=0))
    hi = np.where(other[:, None], lights.np_center + R, P.max(axis=0))
    axis = np.where(other[:, None], np.array([0.0, 0.0, 1.0]), lights.np_shading_axis)
    spread = lights.np_shading_spread
    theta_o = np.where(other | (spread > FLAT_SPREAD), math.pi, spread)
    n = lights.num_lights
    return Bounds(lo, hi, axis, theta_o, np.full(n, math.pi / 2),
                  np.asarray(lights.np_power, np.float64), np.zeros(n, bool))


def _normalize(v):
    """-> (unit v, |v|); zero vectors stay zero."""
    length = np.linalg.norm(v, axis=-1)
    return v / np.maximum(length, 1e-300)[..., None], length


def _angle(a, b):
    return np.arccos(np.clip(np.sum(a * b, axis=-1), -1.0, 1.0))


def union_segments(b, starts):
    """Bounds of each group of consecutive rows, groups starting at ``starts`` (sorted).

    The cone axis is the normalised sum of the member axes and its angle the largest
    angle(axis, w_i) + theta_o,i over the members: every member cone lies inside, so the union is
    conservative (it bounds every normal), which is all importance needs to stay unbiased. A sum
    near zero (normals in all directions) gives the whole sphere.
    """
    red = lambda f, a: f.reduceat(a, starts, axis=0)
    axis, length = _normalize(red(np.add, b.axis))
    seg = np.repeat(np.arange(len(starts)), np.diff(np.append(starts, len(b))))
    spread = _angle(axis[seg], b.axis) + b.theta_o
    theta_o = np.minimum(red(np.maximum, spread), math.pi)
    theta_o[length < 1e-6 * np.diff(np.append(starts, len(b)))] = math.pi
    return Bounds(red(np.minimum, b.lo), red(np.maximum, b.hi), axis, theta_o,
                  red(np.maximum, b.theta_e), red(np.add, b.phi), red(np.logical_or, b.two_sided))


def cone_union(wa, ta, wb, tb):
    """Smallest cone around two cones (vectorised): the cone through both outer edges, or the
    larger one when it already holds the other. An empty cone has angle < 0."""
    td = _angle(wa, wb)
    a_holds = (tb < 0) | (np.minimum(td + tb, math.pi) <= ta)
    b_holds = ~a_holds & ((ta < 0) | (np.minimum(td + ta, math.pi) <= tb))
    t = np.minimum(0.5 * (ta + td + tb), math.pi)
    # Rotate wa toward wb by t - ta, in the plane of the two axes.
    perp, length = _normalize(wb - np.sum(wa * wb, axis=-1, keepdims=True) * wa)
    rot = (t - ta)[..., None]
    w = np.cos(rot) * wa + np.sin(rot) * perp
    t = np.where(length < 1e-12, math.pi, t)  # opposite axes: the whole sphere
    w = np.where(a_holds[..., None], wa, np.where(b_holds[..., None], wb, w))
    return w, np.where(a_holds, ta, np.where(b_holds, tb, t))


def orientation_measure(theta_o, theta_e):
    """M_Omega of Conty & Kulla: the solid angle of directions the group emits into, weighted by
    cosine falloff beyond theta_o. It is the orientation term of the SAOH build cost."""
    theta_w = np.minimum(theta_o + theta_e, math.pi)
    sin_o, cos_o = np.sin(theta_o), np.cos(theta_o)
    return 2 * math.pi * (1 - cos_o) + math.pi / 2 * (
        2 * theta_w * sin_o - np.cos(theta_o - 2 * theta_w) - 2 * theta_o * sin_o + cos_o)


class BoundsTable:
    """Dr.Jit copy of a ``Bounds`` for kernels: bounding-sphere centre (float32) and squared radius
    (widened to hold the exact sphere around that centre: module docstring, "Rounding"), cone
    axis, the two-sided flag, cos/sin theta_o, cos theta_e and phi: one 16-float record per row, a
    cache line (64-byte aligned) read by two packet gathers where separate arrays took 12 scalar
    gathers."""

    def __init__(self, b):
        center = 0.5 * (b.lo + b.hi)
        c32 = center.astype(np.float32)
        shift = np.linalg.norm(c32.astype(np.float64) - center, axis=1)
        r = (np.linalg.norm(0.5 * (b.hi - b.lo), axis=1) + shift) * (1 + _R_REL)
        rec = np.zeros((len(b), 16), np.float32)
        rec[:, 0:3], rec[:, 3] = c32, np.square(r) * (1 + _R_REL)
        rec[:, 4:7], rec[:, 7] = b.axis, np.asarray(b.two_sided, bool)
        rec[:, 8], rec[:, 9] = np.cos(b.theta_o), np.sin(b.theta_o)
        rec[:, 10], rec[:, 11] = np.cos(b.theta_e), b.phi
        self.records = upload(mi.Float, rec)

    def _row(self, i, active):
        """-> (centre, r^2, axis, two-sided, cos theta_o, sin theta_o, cos theta_e, phi) of row ``i``."""
        w = dr.width(i)
        a = dr.gather(mi.ArrayXf, self.records, 2 * i, active, shape=(8, w))
        b = dr.gather(mi.ArrayXf, self.records, 2 * i + 1, active, shape=(8, w))
        return (mi.Point3f(a[0], a[1], a[2]), a[3], mi.Vector3f(a[4], a[5], a[6]), a[7] > 0, b[0], b[1], b[2], b[3])

    def cosines(self, i, p, n, active, row=None):
        """-> (cos theta', cos theta_i', d^2, r'^2) of row ``i`` at (p, n) in float32 (module
        docstring): the emitter's and the receiver's cosines at their most favourable angles."""
        center, r2, axis, two_sided, cos_o, sin_o, _, _ = row or self._row(i, active)
        d = p - center
        d2 = dr.squared_norm(d)
        wi = d * dr.select(d2 > 0, dr.rsqrt(d2), 0.0)
        cos_w = dr.dot(axis, wi)
        cos_w = dr.select(two_sided, dr.abs(cos_w), cos_w)
        sin_w = dr.minimum(dr.norm(dr.cross(axis, wi)), 1.0)  # not sqrt(1 - cos^2): exact near 0 and pi
        inside = d2 <= r2
        sin2_b = r2 / d2
        cos_b = dr.select(inside, -1.0, dr.safe_sqrt(1.0 - sin2_b))
        sin_b = dr.select(inside, 0.0, dr.safe_sqrt(sin2_b))
        # theta_x = max(theta_w - theta_o, 0), then theta' = max(theta_x - theta_b, 0).
        beyond = cos_w < cos_o
        cos_x = dr.select(beyond, cos_w * cos_o + sin_w * sin_o, 1.0)
        sin_x = dr.select(beyond, sin_w * cos_o - cos_w * sin_o, 0.0)
        cos_p = dr.select(cos_x < cos_b, cos_x * cos_b + sin_x * sin_b, 1.0)
        # theta_i' = max(theta_i - theta_b, 0) for the receiver's cosine.
        cos_i = dr.abs(dr.dot(wi, n))
        sin_i = dr.minimum(dr.norm(dr.cross(wi, n)), 1.0)
        cos_pi = dr.select(cos_i < cos_b, cos_i * cos_b + sin_i * sin_b, 1.0)
        return cos_p, cos_pi, d2, r2

    def importance(self, i, p, n, active):
        """I(p, n) of row ``i`` (module docstring), 0 only where cos theta' is below cos theta_e by
        more than float32 rounding can explain (``COS_MARGIN``)."""
        row = self._row(i, active)
        cos_p, cos_pi, d2, r2 = self.cosines(i, p, n, active, row)
        cos_e, phi = row[6], row[7]
        imp = phi * dr.maximum(cos_p, COS_MARGIN) * dr.maximum(cos_pi, COS_MARGIN) / dr.maximum(dr.maximum(d2, r2), 1e-30)
        return dr.select(active & (cos_p > cos_e - COS_MARGIN), imp, 0.0)
