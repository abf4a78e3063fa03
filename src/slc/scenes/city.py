"""``city``: a street grid at night, lit by thousands of small street lamps and lit windows.

A 5 x 5 grid of blocks, 24 units apart, with 6-unit streets between them (about 123 x 123 units in
all). Each block holds 2 x 2 buildings of random height (6-36 units) separated by 1-unit alleys,
so the streets are canyons: a point on a facade or the street sees the lights of its own street
and few others, the many-light case that culling is for. Lights are one-sided area emitters:

* street lamps on both sides of every street, every 5 units, on posts with an arm: a horizontal
  triangle 5 units up that faces down (sodium orange, warm white, cool LED);
* lit windows: a vertical triangle just in front of a random subset of each building's window
  slots (3-unit floors, 1.6-unit columns, on all four facades), facing outward, of varied colour
  and power (warm, neutral, cool, a bluish TV, a pink sign).

The camera stands at the end of a street and looks down it. No environment light: the night sky
is black. Same seed -> same scene.
"""
import numpy as np

from slc.scenes.builtin import light_groups
from slc.scenes.geometry import boxes, camera, diffuse, merge, mesh

BLOCKS, PERIOD, STREET = 5, 26.0, 8.0        # blocks per side, street-centre spacing, street width
LAMP_HEIGHT, LAMP_SPACING, LAMP_ARM = 5.0, 5.0, 1.0
FLOOR, COLUMN = 3.0, 1.4                     # window slot grid on a facade
LAMP_PALETTE = np.array([[1.00, 0.55, 0.20], [1.00, 0.85, 0.65], [0.75, 0.85, 1.00]])
LAMP_LEVELS = np.array([0.7, 1.0, 1.4])
WINDOW_PALETTE = np.array([[1.00, 0.75, 0.45], [1.00, 0.92, 0.80], [0.70, 0.80, 1.00],
                           [0.35, 0.45, 1.00], [1.00, 0.35, 0.55]])
WINDOW_LEVELS = np.array([0.3, 1.0, 3.0])
LAMP_RADIANCE, WINDOW_RADIANCE = 150.0, 10.0
#: Outward facade normals (x-, x+, z-, z+) and the facade plane's in-plane axes (u, v).
FACADES = [([-1.0, 0, 0], [0, 1.0, 0], [0, 0, 1.0]), ([1.0, 0, 0], [0, 1.0, 0], [0, 0, 1.0]),
           ([0, 0, -1.0], [1.0, 0, 0], [0, 1.0, 0]), ([0, 0, 1.0], [1.0, 0, 0], [0, 1.0, 0])]


def _buildings(rng):
    """Footprints (lo, hi) of 2 x 2 buildings per block with random heights."""
    lo, hi = [], []
    lot = (PERIOD - STREET) / 2
    for bx in range(BLOCKS):
        for bz in range(BLOCKS):
            for i in range(2):
                for j in range(2):
                    x0, z0 = bx * PERIOD + STREET / 2 + i * lot, bz * PERIOD + STREET / 2 + j * lot
                    lo.append([x0 + 0.5, 0.0, z0 + 0.5])
                    hi.append([x0 + lot - 0.5, rng.uniform(6.0, 36.0), z0 + lot - 0.5])
    return np.array(lo), np.array(hi)


def _lamps():
    """Lamp centres beside every block edge on both sides of each street (staggered), and the
    boxes of their posts (at the curb) and arms (over the lamp, which hangs 1 unit into the street)."""
    centers, post, arm = [], [], []
    offsets = np.arange(STREET / 2 + 1.5, PERIOD - STREET / 2, LAMP_SPACING)
    top = np.array([0.0, LAMP_HEIGHT + 0.12, 0.0])
    for axis in (0, 2):                      # streets running along x, then along z
        for s in range(BLOCKS + 1):
            for b in range(BLOCKS):
                for side in (-1.0, 1.0):
                    for t in b * PERIOD + offsets + (side > 0) * LAMP_SPACING / 2:
                        curb = s * PERIOD + side * (STREET / 2 - 0.3)
                        q = np.array([t, 0.0, curb] if axis == 0 else [curb, 0.0, t])
                        p = np.array([t, LAMP_HEIGHT, curb - side * LAMP_ARM] if axis == 0
                                     else [curb - side * LAMP_ARM, LAMP_HEIGHT, t])
                        centers.append(p)
                        post.append((q - [0.08, 0, 0.08], q + [0.08, 0, 0.08] + top))
                        arm.append((np.minimum(p, q) - [0.05, 0, 0.05] + [0, LAMP_HEIGHT + 0.02, 0],
                                    np.maximum(p, q) + [0.05, 0, 0.05] + [0, 0.12, 0]))
    lo, hi = (np.array([b[i] for b in post + arm]) for i in (0, 1))
    return np.array(centers), lo, hi


def _windows(lo, hi, rng):
    """Lit window centres 2 cm in front of the facades, with their (u, v, normal) and sizes."""
    centers, facing = [], []
    for a, b in zip(lo, hi):
        lit = rng.uniform(0.35, 0.75)         # a building's share of lit windows
        floors = np.arange(1.5, b[1] - 1.0, FLOOR)
        for normal, u, v in FACADES:
            k = int(np.nonzero(normal)[0][0])
            along = 2 if k == 0 else 0
            w = b[along] - a[along]
            cols = a[along] + (w - COLUMN * np.floor(w / COLUMN)) / 2 + COLUMN * (np.arange(int(w / COLUMN)) + 0.5)
            fy, fc = np.meshgrid(floors, cols, indexing="ij")
            keep = rng.uniform(size=fy.shape) < lit
            c = np.zeros((int(keep.sum()), 3))
            c[:, 1], c[:, along] = fy[keep], fc[keep]
            c[:, k] = (b[k] if normal[k] > 0 else a[k]) + 0.02 * normal[k]
            centers.append(c)
            facing.append(np.repeat([[u, v, normal]], len(c), axis=0))
    facing = np.concatenate(facing)
    centers = np.concatenate(centers)
    return centers, (facing[:, 0], facing[:, 1], facing[:, 2]), rng.uniform(0.5, 0.8, len(centers))


def scene(res=(576, 384), seed=11):
    rng = np.random.default_rng(seed)
    lo, hi = _buildings(rng)
    lamps, post_lo, post_hi = _lamps()
    windows, window_facing, window_sizes = _windows(lo, hi, rng)
    extent = BLOCKS * PERIOD + STREET / 2
    ground = boxes([[-STREET / 2 - 20, -0.2, -STREET / 2 - 20]], [[extent + 20, 0.0, extent + 20]])
    tint = rng.integers(0, 3, len(lo))
    z = 2 * PERIOD                           # the street the camera looks down
    scene = {
        "type": "scene",
        "sensor": camera(origin=[-8.0, 3.5, z - 0.6], target=[extent, 5.0, z + 0.4], fov=70, res=res),
        "ground": mesh("ground", *ground, diffuse([0.22, 0.22, 0.24])),
        "posts": mesh("posts", *boxes(post_lo, post_hi), diffuse([0.3, 0.32, 0.3])),
    }
    for t, rgb in enumerate(([0.50, 0.48, 0.45], [0.42, 0.40, 0.42], [0.55, 0.45, 0.38])):
        scene[f"buildings_{t}"] = mesh(f"buildings_{t}", *boxes(lo[tint == t], hi[tint == t]), diffuse(rgb))
    scene.update(light_groups(lamps, np.full(len(lamps), 0.5), LAMP_RADIANCE, rng,
                              palette=LAMP_PALETTE, levels=LAMP_LEVELS, prefix="lamps"))
    scene.update(light_groups(windows, window_sizes, WINDOW_RADIANCE, rng, facing=window_facing,
                              palette=WINDOW_PALETTE, levels=WINDOW_LEVELS, prefix="windows"))
    return scene
