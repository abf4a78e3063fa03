"""Which materials the VPL renderer reflects light from exactly, and the diffuse part of the others.

The VPL pipeline's albedo (a VPL's reflected flux, a receiver's diffuse colour) comes from Mitsuba's
``eval_diffuse_reflectance``, which is exact for a BSDF whose only lobe is diffuse reflection. For
other BSDFs Mitsuba returns a BSDF-specific value: the diffuse texture of a plastic, the base colour
of a principled BSDF (ignoring its metallic share), and for a BSDF without a diffuse lobe (rough
conductors) the BSDF's value at normal incidence, near its specular peak (a metal renders white).
Those BSDFs are given their *diffuse part* instead: the directional albedo of their diffuse lobe
alone (Mitsuba's own ``eval`` restricted to ``DiffuseReflection``, so 0 for a metal and
(1 - metallic)-weighted for a principled BSDF), integrated over fixed cosine-distributed directions.

A BSDF whose glossy lobe is one isotropic microfacet lobe (``roughconductor``, ``roughplastic``, a
principled BSDF without anisotropy, and those inside ``twosided``) makes *glossy VPLs*: a VPL on it
reflects the spot light by Mitsuba's own eval of the whole BSDF, and its range of influence is bounded
by an ellipsoid about that lobe (``ellipsoid.py``). Only smooth (delta) lobes, anisotropic and other
BSDFs are left at their diffuse part, and only those are named in the warning.
"""
import math
import sys

import numpy as np

from slc.backend import dr, mi

#: Every lobe but diffuse reflection: a BSDF with any of them is not shaded exactly by its albedo.
OTHER_LOBES = int(mi.BSDFFlags.All) & ~int(mi.BSDFFlags.DiffuseReflection)
#: A Beckmann lobe normalised to its peak is at most sqrt(4 / e) times the GGX lobe of the same alpha
#: in sqrt(D) (max over x of (1 + x)^2 e^-x, at x = tan^2 / alpha^2 = 1), so a GGX ellipsoid scaled by
#: it bounds a Beckmann lobe.
BECKMANN_STRETCH = math.sqrt(4.0 / math.e)
#: Directions (a SIDE x SIDE grid, cosine-warped) over which a diffuse lobe's albedo is integrated.
SIDE = 4


def _name(shape, bsdf):
    """The BSDF's own id, or its shape's when the BSDF is nested unnamed (Mitsuba calls it "bsdf")."""
    own = bsdf.id()
    return f"{own if own and own != 'bsdf' and not own.startswith('_unnamed') else shape.id()} ({bsdf.class_name()})"


def _mean(params, name, default):
    """A texture parameter's value (a constant's, or a bitmap's mean), or ``default`` when absent."""
    for key in (name, f"{name}.value", f"{name}.data"):
        if key in params:
            return float(np.mean(np.asarray(params[key])))
    return default


def _lobe(bsdf):
    """(alpha, stretch) of the BSDF's one isotropic microfacet reflection lobe (GGX alpha; stretch
    ``BECKMANN_STRETCH`` for a Beckmann lobe, else 1), or None when it has none (a smooth, anisotropic
    or transmitting BSDF). Mitsuba exposes no nested BSDF objects to Python: a twosided BSDF's lobe is
    read from its parameters under ``brdf_0.``, the microfacet distribution from its description."""
    if int(bsdf.flags()) & ~int(mi.BSDFFlags.DiffuseReflection | mi.BSDFFlags.GlossyReflection
                                | mi.BSDFFlags.FrontSide | mi.BSDFFlags.BackSide):
        return None
    p = mi.traverse(bsdf)
    p = {k.removeprefix("brdf_0."): p[k] for k in p.keys()}
    if "roughness.value" in p:  # principled: GGX with alpha = roughness^2 (Mitsuba's)
        return (max(_mean(p, "roughness", 0.5) ** 2, 1e-3), 1.0) if _mean(p, "anisotropic", 0.0) == 0 else None
    alpha = _mean(p, "alpha", None)
    if alpha is None:
        return None
    return max(alpha, 1e-3), BECKMANN_STRETCH if "distribution = beckmann" in str(bsdf) else 1.0


def _eval_one(bsdf, mask):
    """The BSDF's eval (f cos) restricted to the lobes ``mask`` at one fixed pair of directions."""
    si = dr.zeros(mi.SurfaceInteraction3f)
    si.sh_frame, si.uv = mi.Frame3f(mi.Vector3f(0, 0, 1)), mi.Point2f(0.5, 0.5)
    si.wi = dr.normalize(mi.Vector3f(0.3, 0.1, 1.0))
    ctx = mi.BSDFContext(mi.TransportMode.Radiance, mask)
    return np.asarray(bsdf.eval(ctx, si, dr.normalize(mi.Vector3f(-0.2, 0.1, 1.0)))).ravel()


def _honours_lobe_mask(bsdf):
    """Whether Mitsuba's eval of the BSDF evaluates only the lobes its context asks for (the
    principled BSDF, for one, evaluates all of them whatever the mask)."""
    d, rest = _eval_one(bsdf, mi.BSDFFlags.DiffuseReflection), _eval_one(bsdf, OTHER_LOBES)
    return bool(np.allclose(d + rest, _eval_one(bsdf, mi.BSDFFlags.All), rtol=1e-4, atol=1e-7))


class Materials:
    """The scene's BSDFs with lobes other than diffuse reflection, and per BSDF (indexed by Mitsuba's
    instance id): how its diffuse part is found, integrated from Mitsuba's eval of the diffuse lobe
    (``integrate``), or ``eval_diffuse_reflectance`` x ``scale`` (1 for a diffuse BSDF; (1 - metallic)
    (1 - spec_trans) for a principled one, whose eval ignores lobe masks; 0 for any other BSDF whose
    eval does); and its glossy lobe's GGX ``alpha`` and ``stretch`` (``_lobe``; alpha 0: none, the
    BSDF's VPLs emit its diffuse part only)."""

    def __init__(self, scene):
        entries, names = {}, {}
        for shape in scene.shapes():
            bsdf = shape.bsdf()
            if bsdf is None or not int(bsdf.flags()) & OTHER_LOBES:
                continue
            key = int(dr.reinterpret_array(mi.UInt32, mi.BSDFPtr(bsdf))[0])
            names.setdefault(key, _name(shape, bsdf))
            if key not in entries:
                if _honours_lobe_mask(bsdf):
                    entry = (True, 1.0)
                elif bsdf.class_name() == "Principled":
                    p = mi.traverse(bsdf)
                    entry = (False, (1 - _mean(p, "metallic", 0.0)) * (1 - _mean(p, "spec_trans", 0.0)))
                else:
                    entry = (False, 0.0)
                entries[key] = entry + (_lobe(bsdf) or (0.0, 1.0))
        self.names = sorted(names.values())
        self.approximated = sorted(names[k] for k, e in entries.items() if e[2] == 0)
        size = max(entries, default=0) + 1
        integrate, table = np.zeros(size, bool), np.ones((3, size), np.float32)
        table[1] = 0
        for key, (i, f, alpha, stretch) in entries.items():
            integrate[key], table[:, key] = i, (f, alpha, stretch)
        self.integrate = mi.Bool(integrate)
        self.scale, self.alpha, self.stretch = (mi.Float(t) for t in table)

    def __bool__(self):
        return bool(self.names)

    @property
    def glossy(self):
        """Whether some BSDF makes glossy VPLs."""
        return len(self.approximated) < len(self.names)

    def warn(self):
        """The one stderr line that says which materials are approximated by their diffuse part."""
        if self.approximated:
            sys.stderr.write(f"slc vpl: warning: specular (smooth), anisotropic and transmitting lobes are not rendered; "
                             f"approximated by their diffuse part only: {', '.join(self.approximated)}\n")

    def lobe(self, si, active):
        """(alpha, stretch) per lane of the BSDF's glossy lobe (alpha 0: none)."""
        key = dr.reinterpret_array(mi.UInt32, si.bsdf())
        listed = active & (key < dr.width(self.alpha))
        return dr.gather(mi.Float, self.alpha, key, listed), dr.gather(mi.Float, self.stretch, key, listed)

    def albedo(self, si, normal, wi, active):
        """Per lane: ``eval_diffuse_reflectance`` where diffuse reflection is the BSDF's only lobe,
        else its diffuse part (module docstring), with ``wi`` (world, unit) the incident direction
        and ``normal`` the side of the surface it is on."""
        bsdf = si.bsdf()
        key = dr.reinterpret_array(mi.UInt32, bsdf)
        listed = key < dr.width(self.scale)  # BSDFs with a diffuse lobe only may lie beyond the table
        exact = bsdf.eval_diffuse_reflectance(si, active) * dr.select(
            listed, dr.gather(mi.Float, self.scale, key, listed), 1.0)
        other = active & dr.gather(mi.Bool, self.integrate, key, listed)
        s = mi.SurfaceInteraction3f(si)
        s.sh_frame = mi.Frame3f(normal)
        s.wi = s.sh_frame.to_local(wi)
        ctx = mi.BSDFContext(mi.TransportMode.Radiance, mi.BSDFFlags.DiffuseReflection)
        part = mi.Color3f(0.0)
        for x, y, z in _directions():  # eval is f cos, the directions' pdf cos / pi
            part += bsdf.eval(ctx, s, mi.Vector3f(x, y, z), other) / z
        return dr.select(other, part * (math.pi / (SIDE * SIDE)), exact)


def _directions():
    """SIDE^2 cosine-distributed local directions (one per cell of a grid over the unit square)."""
    u, v = (np.mgrid[0:SIDE, 0:SIDE].reshape(2, -1) + 0.5) / SIDE
    r, phi = np.sqrt(u), 2 * np.pi * v
    return np.stack([r * np.cos(phi), r * np.sin(phi), np.sqrt(1 - u)], 1).tolist()
