"""Built-in scenes as deterministic Mitsuba dicts (same seed -> same scene, no files on disk).

* ``building-5k`` / ``building-59k``: a large interior of 6 x 4 rooms joined by doorways, with
  pillars, lit by ~5,000 or ~59,000 small ceiling triangles of different colour and power spread
  over all rooms, so that most lights are far from (and hidden from) most shading points, as in
  the talk's 59,000-light scene. The camera looks down a line of doorways.
* ``room-5k``: one compact room with ~5,000 lights on its ceiling: every light is near every
  point, the case where culling helps least.
* ``tiny``: a small box with 48 lights, for tests.
"""
import numpy as np

from slc.scenes.geometry import area_emitter, boxes, camera, diffuse, facing_triangles, merge, mesh

PALETTE = np.array([
    [1.00, 0.86, 0.70],  # warm white
    [0.80, 0.90, 1.00],  # cool white
    [1.00, 0.55, 0.20],  # orange
    [0.35, 0.55, 1.00],  # blue
    [0.50, 1.00, 0.45],  # green
    [1.00, 0.45, 0.70],  # pink
])
LEVELS = np.array([0.5, 1.0, 2.0])  # radiance multipliers: lights of different power


#: (u, v, normal) of a light facing down: horizontal triangles under a ceiling.
FACING_DOWN = ([1.0, 0, 0], [0, 0, 1.0], [0, -1.0, 0])


def light_groups(centers, sizes, radiance, rng, facing=FACING_DOWN, palette=PALETTE, levels=LEVELS,
                 prefix="lights"):
    """Small one-sided triangle lights (``geometry.facing_triangles``; ``facing`` = (u, v, normal),
    each (3,) or per light (n, 3)) of random colour and power level, split into meshes by (colour,
    level) because one mesh has one emitter radiance: ``palette[c] * levels[l] * radiance``."""
    col = rng.integers(0, len(palette), len(centers))
    lev = rng.integers(0, len(levels), len(centers))
    V, F = facing_triangles(centers, sizes, rng, *facing)
    shapes = {}
    for c in range(len(palette)):
        for lv in range(len(levels)):
            sel = np.nonzero((col == c) & (lev == lv))[0]
            if len(sel) == 0:
                continue
            Vs = V.reshape(-1, 3, 3)[sel].reshape(-1, 3)
            Fs = (F[sel] - 3 * sel[:, None]) + 3 * np.arange(len(sel))[:, None]
            name = f"{prefix}_{c}_{lv}"
            shapes[name] = mesh(name, Vs, Fs, diffuse([0, 0, 0]),
                                area_emitter(np.asarray(palette[c]) * levels[lv] * radiance))
    return shapes


def building(num_lights, res=(640, 360), seed=7):
    rng = np.random.default_rng(seed)
    nx, nz, room, height, wall = 6, 4, 6.0, 3.0, 0.2
    door_w, door_h = 1.4, 2.3
    W, D = nx * room, nz * room
    lo, hi = [], []

    def add(a, b):
        lo.append(a)
        hi.append(b)

    add([-wall, -wall, -wall], [W + wall, 0.0, D + wall])            # floor slab
    add([-wall, height, -wall], [W + wall, height + wall, D + wall])  # ceiling slab
    for i in range(nx + 1):                                           # walls across x (planes x = i*room)
        x = i * room
        for j in range(nz):
            z0, z1 = j * room, (j + 1) * room
            if 0 < i < nx:   # interior: a doorway in the middle
                zc = 0.5 * (z0 + z1)
                add([x - wall / 2, 0, z0], [x + wall / 2, height, zc - door_w / 2])
                add([x - wall / 2, 0, zc + door_w / 2], [x + wall / 2, height, z1])
                add([x - wall / 2, door_h, zc - door_w / 2], [x + wall / 2, height, zc + door_w / 2])
            else:
                add([x - wall / 2, 0, z0], [x + wall / 2, height, z1])
    for j in range(nz + 1):                                           # walls across z
        z = j * room
        for i in range(nx):
            x0, x1 = i * room, (i + 1) * room
            if 0 < j < nz and (i + j) % 2 == 0:  # every other interior wall has a door
                xc = 0.5 * (x0 + x1)
                add([x0, 0, z - wall / 2], [xc - door_w / 2, height, z + wall / 2])
                add([xc + door_w / 2, 0, z - wall / 2], [x1, height, z + wall / 2])
                add([xc - door_w / 2, door_h, z - wall / 2], [xc + door_w / 2, height, z + wall / 2])
            else:
                add([x0, 0, z - wall / 2], [x1, height, z + wall / 2])
    structure = boxes(np.array(lo), np.array(hi))
    # Pillars: two per room, off the doorway line.
    pc = []
    for i in range(nx):
        for j in range(nz):
            for dx, dz in ((1.6, 1.5), (4.4, 4.5)):
                pc.append([i * room + dx, j * room + dz])
    pc = np.array(pc)
    pillars = boxes(np.c_[pc[:, 0] - 0.25, np.zeros(len(pc)), pc[:, 1] - 0.25],
                    np.c_[pc[:, 0] + 0.25, np.full(len(pc), height), pc[:, 1] + 0.25])
    # Crates on the floor: smaller occluders of varied height.
    cc = rng.uniform([0.5, 0.5], [W - 0.5, D - 0.5], (3 * nx * nz, 2))
    ch = rng.uniform(0.3, 1.2, len(cc))
    crates = boxes(np.c_[cc[:, 0] - 0.3, np.zeros(len(cc)), cc[:, 1] - 0.3],
                   np.c_[cc[:, 0] + 0.3, ch, cc[:, 1] + 0.3])
    # Lights: spread over every room just below the ceiling; sizes vary (lognormal power).
    centers = np.c_[rng.uniform(0.3, W - 0.3, num_lights), np.full(num_lights, height - 0.02),
                    rng.uniform(0.3, D - 0.3, num_lights)]
    mean_area = 0.004 * W * D / num_lights           # 0.4 % of the ceiling emits, for any count
    area = mean_area * rng.lognormal(0.0, 0.6, num_lights) / np.exp(0.18)
    sizes = np.sqrt(4 * area / np.sqrt(3))
    scene = {
        "type": "scene",
        "sensor": camera(origin=[0.8, 1.6, 0.5 * room], target=[W, 1.2, 0.5 * room + 0.6], fov=75, res=res),
        "structure": mesh("structure", *merge(structure), diffuse([0.55, 0.55, 0.52])),
        "pillars": mesh("pillars", *pillars, diffuse([0.6, 0.35, 0.25])),
        "crates": mesh("crates", *crates, diffuse([0.35, 0.5, 0.6])),
    }
    scene.update(light_groups(centers, sizes, 250.0, rng))
    return scene


def room(num_lights=5000, res=(320, 320), seed=3):
    """A 2 m Cornell-like room; the whole ceiling is covered with small lights."""
    rng = np.random.default_rng(seed)
    s, t = 2.0, 0.05
    shell = boxes(np.array([[-t, -t, -t], [-t, s, -t], [-t, 0, s]]),        # floor, ceiling, back
                  np.array([[s + t, 0, s + t], [s + t, s + t, s + t], [s + t, s, s + t]]))
    left = boxes([[-t, 0, 0]], [[0, s, s]])
    right = boxes([[s, 0, 0]], [[s + t, s, s]])
    objs = boxes(np.array([[0.3, 0, 0.9], [1.1, 0, 0.3]]), np.array([[0.9, 1.2, 1.5], [1.7, 0.6, 0.9]]))
    centers = np.c_[rng.uniform(0.05, s - 0.05, num_lights), np.full(num_lights, s - 0.01),
                    rng.uniform(0.05, s - 0.05, num_lights)]
    area = 0.25 * s * s / num_lights * rng.lognormal(0.0, 0.4, num_lights) / np.exp(0.08)
    sizes = np.sqrt(4 * area / np.sqrt(3))
    scene = {
        "type": "scene",
        "sensor": camera(origin=[1.0, 1.0, -3.2], target=[1.0, 1.0, 0.0], fov=42, res=res),
        "shell": mesh("shell", *shell, diffuse([0.7, 0.7, 0.7])),
        "left": mesh("left", *left, diffuse([0.65, 0.1, 0.1])),
        "right": mesh("right", *right, diffuse([0.15, 0.55, 0.15])),
        "objects": mesh("objects", *objs, diffuse([0.7, 0.7, 0.65])),
    }
    scene.update(light_groups(centers, sizes, 6.0, rng))
    return scene


def tiny(res=(32, 32), seed=1, num_lights=48):
    """A 1 m box with a block inside and 48 ceiling lights: small enough for statistical tests."""
    rng = np.random.default_rng(seed)
    s, t = 1.0, 0.02
    shell = boxes(np.array([[-t, -t, -t], [-t, s, -t], [-t, 0, s], [-t, 0, 0], [s, 0, 0]]),
                  np.array([[s + t, 0, s + t], [s + t, s + t, s + t], [s + t, s, s + t],
                            [0, s, s], [s + t, s, s]]))  # floor, ceiling, back, left, right
    block = boxes([[0.35, 0, 0.4]], [[0.65, 0.4, 0.7]])
    centers = np.c_[rng.uniform(0.1, 0.9, num_lights), np.full(num_lights, s - 0.01), rng.uniform(0.1, 0.9, num_lights)]
    sizes = rng.uniform(0.03, 0.08, num_lights)
    scene = {
        "type": "scene",
        "sensor": camera(origin=[0.5, 0.5, -1.3], target=[0.5, 0.45, 0.5], fov=50, res=res),
        "shell": mesh("shell", *shell, diffuse([0.6, 0.6, 0.6])),
        "block": mesh("block", *block, diffuse([0.7, 0.4, 0.2])),
    }
    scene.update(light_groups(centers, sizes, 15.0, rng))
    return scene


def dim_room(res=(320, 240), radiance=5.0):
    """A closed 4 x 4 x 3 m room with diffuse walls and one box, lit by ONE 1 m^2 quad (two
    triangles) in the middle of the ceiling, facing down: a dark scene with few, compact lights,
    where a tolerance in absolute display units culls almost every light in a pass."""
    X, Y, Z, t = 4.0, 3.0, 4.0, 0.1
    shell = boxes(np.array([[-t, -t, -t], [-t, Y, -t], [-t, 0, -t], [-t, 0, Z], [-t, 0, 0], [X, 0, 0]]),
                  np.array([[X + t, 0, Z + t], [X + t, Y + t, Z + t], [X + t, Y, 0], [X + t, Y, Z + t],
                            [0, Y, Z], [X + t, Y, Z]]))  # floor, ceiling, front, back, left, right
    block = boxes([[2.3, 0, 2.2]], [[3.1, 0.8, 3.0]])
    quad = np.array([[1.5, Y - 0.01, 1.5], [2.5, Y - 0.01, 1.5], [2.5, Y - 0.01, 2.5], [1.5, Y - 0.01, 2.5]])
    return {
        "type": "scene",
        "sensor": camera(origin=[2.0, 1.5, 0.3], target=[2.0, 1.1, 4.0], fov=75, res=res),
        "shell": mesh("shell", *shell, diffuse([0.25, 0.25, 0.25])),
        "block": mesh("block", *block, diffuse([0.4, 0.3, 0.2])),
        "light": mesh("light", quad, np.array([[0, 1, 2], [0, 2, 3]]), diffuse([0, 0, 0]),
                      area_emitter([radiance] * 3)),
    }
