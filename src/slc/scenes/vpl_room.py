"""``vpl-room``: an indoor room lit by one spot light, in the spirit of the talk's VPL demo.

A 6 m x 3 m x 6 m room with a red left wall, a green right wall, a checkerboard floor and a few
objects. The spot light hangs near the ceiling and aims across the room at the floor near the
tall box; one-bounce indirect light from the reflective shadow map fills the rest of the room
with the colours of the lit surfaces. Direct light dominates the picture: of the final image's
mean (exposure 1) about a fifth is indirect light.

``vpl-room-glossy`` (``glossy=True``) is the same room with glossy materials (GGX): a rough plastic
floor (alpha 0.06, the checkerboard as its diffuse part), rough aluminium boxes (alpha 0.12) and a
rough gold ball (alpha 0.2). The spot light lands on the glossy floor, whose VPLs reflect it up onto
the back and side walls and the tall box in their lobes.
"""
import numpy as np

from slc.backend import mi
from slc.scenes.geometry import boxes, camera, diffuse, mesh

SIZE = np.array([6.0, 3.0, 6.0])
SPOT_POSITION = (4.6, 2.85, 1.2)
SPOT_TARGET = (1.6, 0.6, 3.6)
SPOT_INTENSITY = 100.0  # W/sr, chosen so that the final image is well exposed at exposure 1


def _wall(center, normal, up, half, bsdf):
    """A one-sided rectangle facing ``normal`` (into the room), half-extents ``half``."""
    c = np.asarray(center, float)
    to_world = mi.ScalarTransform4f().look_at(origin=list(c), target=list(c + np.asarray(normal, float)),
                                              up=list(up)) @ mi.ScalarTransform4f().scale([half[0], half[1], 1.0])
    return {"type": "rectangle", "to_world": to_world, "bsdf": bsdf}


def ggx(kind, alpha, **params):
    """A GGX microfacet BSDF (Mitsuba's rough plastics and conductors default to Beckmann)."""
    return {"type": kind, "distribution": "ggx", "alpha": alpha, **params}


def scene(res=(640, 384), glossy=False):
    X, Y, Z = SIZE
    checker = {"type": "diffuse", "reflectance": {
        "type": "checkerboard", "color0": {"type": "rgb", "value": [0.75, 0.72, 0.65]},
        "color1": {"type": "rgb", "value": [0.25, 0.22, 0.2]},
        "to_uv": mi.ScalarTransform4f().scale([4.0, 4.0, 1.0])}}
    objects = boxes(np.array([[3.6, 0.0, 3.4], [4.4, 0.0, 1.9], [0.9, 0.0, 1.2]]),
                    np.array([[4.6, 1.6, 4.4], [5.2, 0.7, 2.7], [1.7, 0.5, 2.0]]))
    out = {
        "type": "scene",
        "sensor": camera(origin=[3.0, 1.7, 0.15], target=[2.6, 1.0, 6.0], fov=80, res=res),
        "floor": _wall([X / 2, 0, Z / 2], [0, 1, 0], [0, 0, 1], [X / 2, Z / 2], checker),
        "ceiling": _wall([X / 2, Y, Z / 2], [0, -1, 0], [0, 0, 1], [X / 2, Z / 2], diffuse([0.8, 0.8, 0.8])),
        "back": _wall([X / 2, Y / 2, Z], [0, 0, -1], [0, 1, 0], [X / 2, Y / 2], diffuse([0.75, 0.75, 0.75])),
        "front": _wall([X / 2, Y / 2, 0], [0, 0, 1], [0, 1, 0], [X / 2, Y / 2], diffuse([0.75, 0.75, 0.75])),
        "left": _wall([0, Y / 2, Z / 2], [1, 0, 0], [0, 1, 0], [Z / 2, Y / 2], diffuse([0.75, 0.12, 0.1])),
        "right": _wall([X, Y / 2, Z / 2], [-1, 0, 0], [0, 1, 0], [Z / 2, Y / 2], diffuse([0.12, 0.6, 0.15])),
        "boxes": mesh("boxes", *objects, diffuse([0.7, 0.68, 0.6])),
        "ball": {"type": "sphere", "center": [2.4, 0.55, 4.3], "radius": 0.55, "bsdf": diffuse([0.2, 0.35, 0.75])},
        "spot": {"type": "spot", "cutoff_angle": 32.0, "beam_width": 24.0,
                 "intensity": {"type": "rgb", "value": [SPOT_INTENSITY, 0.93 * SPOT_INTENSITY, 0.8 * SPOT_INTENSITY]},
                 "to_world": mi.ScalarTransform4f().look_at(origin=list(SPOT_POSITION), target=list(SPOT_TARGET),
                                                            up=[0, 1, 0])},
    }
    if glossy:  # the floor and ball are dicts; the boxes a loaded mesh, made anew
        out["floor"]["bsdf"] = ggx("roughplastic", 0.06, diffuse_reflectance=checker["reflectance"])
        out["boxes"] = mesh("boxes", *objects, ggx("roughconductor", 0.12, material="Al"))
        out["ball"]["bsdf"] = ggx("roughconductor", 0.2, material="Au")
    return out
