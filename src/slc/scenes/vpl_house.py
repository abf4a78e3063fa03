"""``vpl-house``: two furnished rooms joined by a doorway, lit by one spot light through it.

The second VPL scene, of another kind than ``vpl-room``: a 10 m x 3 m x 6 m space split by a wall
with a doorway. The spot light hangs in the left room (the camera's) and shines through the
doorway onto the floor and furniture of the right room, so the camera's room, with its sofa, rug,
coffee table and bookshelf, gets no direct light at all: what lights it is the indirect light that
comes back through the doorway and from the lit jambs. Most VPLs are therefore far from, or behind
walls from, most shading points, and the on-screen indirect light is dim relative to the directly
lit patch that the camera sees through the doorway.

``vpl-house-glossy`` (``glossy=True``): the same house with a varnished floor (GGX rough plastic,
alpha 0.1), a lacquered dining table (alpha 0.15), a copper vase and a chrome cabinet (rough conductors):
the spot light lands on the glossy floor of the right room.
"""
import numpy as np

from slc.backend import mi
from slc.scenes.geometry import boxes, camera, diffuse, mesh
from slc.scenes.vpl_room import ggx

SIZE = np.array([10.0, 3.0, 6.0])
WALL_X, WALL, DOOR_Z, DOOR_H = 5.0, 0.2, (2.3, 3.7), 2.2   # dividing wall and its doorway
SPOT_POSITION = (1.0, 2.6, 1.8)
SPOT_TARGET = (7.9, 0.0, 3.9)
SPOT_INTENSITY = 900.0  # W/sr: the room the camera is in, lit only indirectly, reads at exposure 1


def _structure():
    X, Y, Z = SIZE
    t = 0.1
    lo, hi = [], []
    for a, b in (([-t, -t, -t], [X + t, 0, Z + t]), ([-t, Y, -t], [X + t, Y + t, Z + t]),   # floor, ceiling
                 ([-t, 0, -t], [0, Y, Z + t]), ([X, 0, -t], [X + t, Y, Z + t]),            # end walls
                 ([0, 0, -t], [X, Y, 0]), ([0, 0, Z], [X, Y, Z + t]),                      # long walls
                 ([WALL_X - WALL / 2, 0, 0], [WALL_X + WALL / 2, Y, DOOR_Z[0]]),           # dividing wall
                 ([WALL_X - WALL / 2, 0, DOOR_Z[1]], [WALL_X + WALL / 2, Y, Z]),
                 ([WALL_X - WALL / 2, DOOR_H, DOOR_Z[0]], [WALL_X + WALL / 2, Y, DOOR_Z[1]])):
        lo.append(a)
        hi.append(b)
    return boxes(np.array(lo), np.array(hi))


def _furniture():
    """name -> (boxes lo, boxes hi, rgb): sofa, rug, coffee table, bookshelf (left room); dining table,
    benches and a cabinet (right room)."""
    legs = lambda x0, z0, x1, z1, h, s=0.06: [([x, 0, z], [x + s, h, z + s]) for x in (x0, x1 - s) for z in (z0, z1 - s)]
    parts = {
        "sofa": ([([0.5, 0.0, 3.2], [1.4, 0.45, 5.4]), ([0.2, 0.0, 3.2], [0.5, 0.95, 5.4]),
                  ([0.5, 0.0, 3.0], [1.4, 0.65, 3.2]), ([0.5, 0.0, 5.4], [1.4, 0.65, 5.6])], [0.2, 0.3, 0.6]),
        "rug": ([([1.7, 0.0, 3.0], [3.9, 0.02, 5.4])], [0.6, 0.15, 0.12]),
        "coffee table": ([([2.2, 0.38, 3.7], [3.2, 0.44, 4.7])] + legs(2.25, 3.75, 3.15, 4.65, 0.38), [0.45, 0.3, 0.18]),
        "bookshelf": ([([1.5, 0.0, 0.0], [3.5, 2.0, 0.4])] + [([1.55, y, 0.0], [3.45, y + 0.03, 0.42])
                                                            for y in (0.5, 1.0, 1.5)], [0.55, 0.45, 0.35]),
        "dining table": ([([6.6, 0.72, 2.6], [8.4, 0.78, 3.8])] + legs(6.65, 2.65, 8.35, 3.75, 0.72), [0.7, 0.6, 0.45]),
        "benches": ([([6.8, 0.42, 2.0], [8.2, 0.47, 2.35]), ([6.8, 0.42, 4.05], [8.2, 0.47, 4.4])]
                    + legs(6.85, 2.05, 8.15, 2.3, 0.42, 0.05) + legs(6.85, 4.1, 8.15, 4.35, 0.42, 0.05), [0.3, 0.25, 0.2]),
        "cabinet": ([([9.4, 0.0, 0.6], [10.0, 1.1, 2.4])], [0.25, 0.5, 0.3]),
    }
    return {name: (np.array([a for a, _ in b]), np.array([c for _, c in b]), rgb) for name, (b, rgb) in parts.items()}


GLOSSY = {"floor_wood": ggx("roughplastic", 0.1, diffuse_reflectance={"type": "rgb", "value": [0.5, 0.36, 0.24]}),
          "dining_table": ggx("roughplastic", 0.15, diffuse_reflectance={"type": "rgb", "value": [0.7, 0.6, 0.45]}),
          "vase": ggx("roughconductor", 0.15, material="Cu"),
          "cabinet": ggx("roughconductor", 0.2, material="Cr")}


def scene(res=(640, 384), glossy=False):
    material = (lambda key, bsdf: GLOSSY.get(key, bsdf)) if glossy else (lambda key, bsdf: bsdf)  # noqa: E731
    out = {
        "type": "scene",
        "sensor": camera(origin=[0.9, 1.65, 0.5], target=[6.0, 0.9, 3.6], fov=78, res=res),
        "structure": mesh("structure", *_structure(), diffuse([0.78, 0.76, 0.72])),
        "floor_wood": mesh("floor_wood", *boxes([0.0, 0.0, 0.0], [SIZE[0], 0.005, SIZE[2]]),
                           material("floor_wood", diffuse([0.5, 0.36, 0.24]))),
        "vase": {"type": "sphere", "center": [7.5, 0.93, 3.2], "radius": 0.15, "bsdf": material("vase", diffuse([0.8, 0.75, 0.2]))},
        "ball": {"type": "sphere", "center": [3.9, 0.3, 1.3], "radius": 0.3, "bsdf": diffuse([0.75, 0.2, 0.2])},
        "spot": {"type": "spot", "cutoff_angle": 11.0, "beam_width": 7.0,
                 "intensity": {"type": "rgb", "value": [SPOT_INTENSITY, 0.92 * SPOT_INTENSITY, 0.78 * SPOT_INTENSITY]},
                 "to_world": mi.ScalarTransform4f().look_at(origin=list(SPOT_POSITION), target=list(SPOT_TARGET),
                                                            up=[0, 1, 0])},
    }
    for name, (lo, hi, rgb) in _furniture().items():
        key = name.replace(" ", "_")
        out[key] = mesh(key, *boxes(lo, hi), material(key, diffuse(rgb)))
    return out
