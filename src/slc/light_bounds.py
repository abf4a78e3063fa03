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
"""
import math
from dataclasses import dataclass

import numpy as np

from slc.backend import dr, mi
from slc.lights import EMITTER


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
    """Bounds of every light of a LightSet. Triangles emit one-sided along their face normal
    (cone of angle 0, theta_e = pi/2); other emitters get their bounding sphere's box and the
    whole sphere of directions (theta_o = pi), as pbrt-v4 does for point lights."""
    other = lights.np_kind == EMITTER
    P = np.stack([lights.np_p0, lights.np_p1, lights.np_p2])
    R = lights.np_radius[:, None]
    lo = np.where(other[:, None], lights.np_center - R, P.min(axis=0))
    hi = np.where(other[:, None], lights.np_center + R, P.max(axis=0))
    axis = np.where(other[:, None], np.array([0.0, 0.0, 1.0]), lights.np_normal)
    n = lights.num_lights
    return Bounds(lo, hi, axis, np.where(other, math.pi, 0.0), np.full(n, math.pi / 2),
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
    """Dr.Jit copy of a ``Bounds`` for kernels: bounding-sphere centre and squared radius,
    cone axis, cos/sin theta_o, cos theta_e, phi and the two-sided flag."""

    def __init__(self, b):
        f = lambda a: mi.Float(np.ascontiguousarray(a, np.float32))
        v = lambda a, T: T(f(a[:, 0]), f(a[:, 1]), f(a[:, 2]))
        center = 0.5 * (b.lo + b.hi)
        self.center = v(center, mi.Point3f)
        self.r2 = f(np.sum(np.square(0.5 * (b.hi - b.lo)), axis=1))
        self.axis = v(b.axis, mi.Vector3f)
        self.cos_o, self.sin_o = f(np.cos(b.theta_o)), f(np.sin(b.theta_o))
        self.cos_e = f(np.cos(b.theta_e))
        self.phi = f(b.phi)
        self.two_sided = mi.Bool(np.asarray(b.two_sided, bool))
        dr.eval(self.center, self.r2, self.axis, self.cos_o, self.sin_o, self.cos_e, self.phi,
                self.two_sided)

    def importance(self, i, p, n, active):
        """I(p, n) of row ``i`` (module docstring), in float32 with clamped cosines."""
        g = lambda T, a: dr.gather(T, a, i, active)
        d = p - g(mi.Point3f, self.center)
        d2, r2 = dr.squared_norm(d), g(mi.Float, self.r2)
        wi = d * dr.select(d2 > 0, dr.rsqrt(d2), 0.0)
        cos_w = dr.dot(g(mi.Vector3f, self.axis), wi)
        cos_w = dr.select(g(mi.Bool, self.two_sided), dr.abs(cos_w), cos_w)
        sin_w = dr.safe_sqrt(1.0 - dr.square(cos_w))
        inside = d2 <= r2
        sin2_b = r2 / d2
        cos_b = dr.select(inside, -1.0, dr.safe_sqrt(1.0 - sin2_b))
        sin_b = dr.select(inside, 0.0, dr.safe_sqrt(sin2_b))
        cos_o, sin_o = g(mi.Float, self.cos_o), g(mi.Float, self.sin_o)
        # theta_x = max(theta_w - theta_o, 0), then theta' = max(theta_x - theta_b, 0).
        beyond = cos_w < cos_o
        cos_x = dr.select(beyond, cos_w * cos_o + sin_w * sin_o, 1.0)
        sin_x = dr.select(beyond, sin_w * cos_o - cos_w * sin_o, 0.0)
        cos_p = dr.select(cos_x < cos_b, cos_x * cos_b + sin_x * sin_b, 1.0)
        # theta_i' = max(theta_i - theta_b, 0) for the receiver's cosine.
        cos_i = dr.abs(dr.dot(wi, n))
        sin_i = dr.safe_sqrt(1.0 - dr.square(cos_i))
        cos_pi = dr.select(cos_i < cos_b, cos_i * cos_b + sin_i * sin_b, 1.0)
        imp = g(mi.Float, self.phi) * cos_p * dr.maximum(cos_pi, 0.0) / dr.maximum(dr.maximum(d2, r2), 1e-30)
        return dr.select(active & (cos_p > g(mi.Float, self.cos_e)), imp, 0.0)
