"""The scene zoo: procedural many-light scenes named ``zoo-<kind>-<seed>``, to choose defaults on.

Each kind is a function ``(rng, res) -> Mitsuba scene dict``; the seed (``np.random.default_rng``)
changes the layout, the light counts, the intensities and the materials, and the same seed gives
the same dict. Scales are in metres; no environment light unless stated. ``docs/zoo.md`` describes
every kind and its cost; ``KINDS`` lists them, ``names`` enumerates kinds x seeds.
"""
import difflib
import re

import numpy as np

from slc.backend import mi
from slc.errors import InputError
from slc.scenes.builtin import PALETTE, light_groups
from slc.scenes.city import LAMP_PALETTE, WINDOW_PALETTE
from slc.scenes.geometry import (area_emitter, boxes, camera, diffuse, emissive_meshes, facade_windows, merge,
                                 mesh, point, quads, shell, wall)

DEFAULT_RES = (160, 90)
X, Y, Z = np.eye(3)
WHITES = np.array([[1.00, 0.90, 0.78], [1.00, 1.00, 1.00], [0.82, 0.90, 1.00]])
NEON = np.array([[1.0, 0.15, 0.3], [0.2, 0.5, 1.0], [0.2, 1.0, 0.4], [1.0, 0.6, 0.1], [0.8, 0.3, 1.0]])
TWO = np.array([0.5, 2.0])   # power levels of a kind's lights (x4 apart; their sizes vary too)


# -- shared pieces ----------------------------------------------------------------------------------
def _surface(rng, albedo=(0.25, 0.65), glossy=0.0, conductor=0.0):
    """A random material: diffuse, or with probability ``glossy`` GGX plastic, ``conductor`` GGX metal."""
    rgb = np.clip(rng.uniform(*albedo) * rng.uniform(0.75, 1.25, 3), 0.02, 0.95)
    r = rng.uniform()
    if r < conductor:
        return {"type": "roughconductor", "distribution": "ggx", "alpha": float(rng.uniform(0.05, 0.4)),
                "material": str(rng.choice(["Al", "Cu", "Au", "Cr"]))}
    if r < conductor + glossy:
        return {"type": "roughplastic", "distribution": "ggx", "alpha": float(rng.uniform(0.05, 0.4)),
                "diffuse_reflectance": {"type": "rgb", "value": rgb.tolist()}}
    return diffuse(rgb)


def _colours(rng, palette, k):
    """``k`` of the ``palette``'s colours, per seed. Few (colour, level) groups, because each is one
    mesh with its own emitter and BSDF, and Dr.Jit's virtual calls cost per instance: merging the
    33 light meshes of a glossy scene into one made its uniform pass 1.7-1.9x faster."""
    return palette[np.sort(rng.choice(len(palette), k, replace=False))]


def _lit(prefix, V, F, faces_per_light, radiance, rng, palette, levels=TWO):
    """Lights of ``faces_per_light`` consecutive faces each (quads: 2, discs: 8), of random colour
    and level as ``builtin.light_groups`` draws them for triangles: palette[c] * levels[l] * radiance."""
    n = len(F) // faces_per_light
    group = np.repeat(rng.integers(0, len(palette), n) * len(levels) + rng.integers(0, len(levels), n),
                      faces_per_light)
    table = (palette[:, None, :] * np.asarray(levels)[None, :, None] * radiance).reshape(-1, 3)
    return emissive_meshes(prefix, V, F, group, table)


def _frames(normals):
    """Per row of unit ``normals`` (n, 3): the frame (u, v, normal) that ``facing_triangles`` and ``quads`` take."""
    a = np.where(np.abs(normals[:, 1:2]) < 0.9, Y, X)
    u = np.cross(a, normals)
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    return u, np.cross(normals, u), normals


def _scene(sensor, **shapes):
    return {"type": "scene", "sensor": sensor, **shapes}


def _grid(lo, hi, step):
    """Cell centres of a regular grid over the rectangle lo..hi (x, z) with spacing ``step``."""
    axes = [a + (b - a - s * np.floor((b - a) / s)) / 2 + s * (np.arange(int((b - a) / s)) + 0.5)
            for a, b, s in zip(lo, hi, step)]
    gx, gz = np.meshgrid(*axes, indexing="ij")
    return np.c_[gx.ravel(), gz.ravel()]


def _street_row(rng, length, z0, side, depth=(8, 14), height=(8, 30), gap=(0.5, 3.0)):
    """Buildings (lo, hi) along x in [0, length], their fronts on the plane z = z0, behind it on ``side``."""
    lo, hi, x = [], [], 0.0
    while x < length:
        w, d = rng.uniform(6, 16), rng.uniform(*depth)
        lo.append([x, 0.0, min(z0, z0 + side * d)])
        hi.append([min(x + w, length), rng.uniform(*height), max(z0, z0 + side * d)])
        x += w + rng.uniform(*gap)
    return lo, hi


def _ground(size, y=0.0):
    return boxes([[-size, y - 0.2, -size]], [[size, y, size]])


# -- the kinds --------------------------------------------------------------------------------------
def windows(rng, res):
    length, street = rng.uniform(80, 180), rng.uniform(10, 20)
    lo, hi = [], []
    for side in (-1.0, 1.0):
        a, b = _street_row(rng, length, side * street / 2, side)
        lo += a
        hi += b
    lo, hi = np.array(lo), np.array(hi)
    share = np.sort(rng.uniform(0.2, 0.9, 2))
    c, facing, sizes = facade_windows(lo, hi, rng, rng.uniform(2.8, 3.6), rng.uniform(1.2, 2.0), lit=tuple(share))
    s = _scene(camera([-6.0, 1.7, rng.uniform(-0.25, 0.25) * street], [length, 6.0, 0.0], 65, res),
               ground=mesh("ground", *_ground(length + 40), _surface(rng, (0.15, 0.3))),
               buildings=mesh("buildings", *boxes(lo, hi), _surface(rng, (0.3, 0.6))))
    s.update(light_groups(c, sizes, rng.uniform(5, 20), rng, facing=facing,
                          palette=_colours(rng, WINDOW_PALETTE, 3), levels=TWO, prefix="windows"))
    return s


def lamps(rng, res):
    """Street lamps along parallel streets; a share of the heads face away from the street or up to the sky."""
    n_streets, length, spacing = rng.integers(3, 7), rng.uniform(100, 200), rng.uniform(6, 12)
    period, width, height = rng.uniform(30, 45), rng.uniform(8, 14), rng.uniform(5, 8)
    lo, hi, heads, normals, poles = [], [], [], [], []
    for s in range(n_streets):
        zc = s * period
        for side in (-1.0, 1.0):
            a, b = _street_row(rng, length, zc + side * (width / 2 + 3), side, (6, 10), (4, 9), (2, 6))
            lo += a
            hi += b
            x = np.arange(spacing / 2 + (side > 0) * spacing / 2, length, spacing)
            heads.append(np.c_[x, np.full(len(x), height), np.full(len(x), zc + side * (width / 2 - 1))])
            curb, arm = zc + side * width / 2, zc + side * (width / 2 - 0.75)      # post, and an arm to the head
            poles.append(boxes(np.c_[x - 0.08, np.zeros(len(x)), np.full(len(x), curb - 0.08)],
                               np.c_[x + 0.08, np.full(len(x), height + 0.2), np.full(len(x), curb + 0.08)]))
            poles.append(boxes(np.c_[x - 0.05, np.full(len(x), height + 0.1), np.full(len(x), min(curb, arm))],
                               np.c_[x + 0.05, np.full(len(x), height + 0.18), np.full(len(x), max(curb, arm))]))
            away, up = rng.uniform(size=len(x)) < rng.uniform(0.05, 0.3), rng.uniform(size=len(x)) < 0.15
            nrm = np.tile(-Y, (len(x), 1))
            nrm[away], nrm[up & ~away] = side * Z, Y
            normals.append(nrm)
    heads, normals = np.concatenate(heads), np.concatenate(normals)
    u, v, _ = _frames(normals)
    V, F = quads(heads, [0.3, 0.2], u, v, normals)
    z = rng.integers(0, n_streets) * period
    s = _scene(camera([-5.0, 1.7, z + rng.uniform(-2, 2)], [length, 2.0, z], 65, res),
               ground=mesh("ground", *_ground(length + n_streets * period), _surface(rng, (0.15, 0.3))),
               houses=mesh("houses", *boxes(np.array(lo), np.array(hi)), _surface(rng)),
               posts=mesh("posts", *merge(*poles), diffuse([0.3, 0.3, 0.3])))
    s.update(_lit("lamps", V, F, 2, rng.uniform(100, 300), rng, _colours(rng, LAMP_PALETTE, 2)))
    return s


def office(rng, res):
    """An office floor: rows of rectangular ceiling panels (some off) over rows of desks and partitions."""
    W, D, H = rng.uniform(20, 40), rng.uniform(15, 30), rng.uniform(2.7, 3.3)
    panel = _grid([0, 0], [W, D], [rng.uniform(2.0, 3.0), rng.uniform(1.6, 2.4)])
    panel = panel[rng.uniform(size=len(panel)) > rng.uniform(0, 0.3)]
    half = [0.3, 0.6] if rng.uniform() < 0.5 else [0.6, 0.6]
    V, F = quads(np.c_[panel[:, 0], np.full(len(panel), H - 0.01), panel[:, 1]], half, X, Z, -Y)
    desk = _grid([1, 1], [W - 1, D - 1], [3.2, rng.uniform(2.0, 2.8)])
    desk = desk[rng.uniform(size=len(desk)) < 0.8]
    desks = boxes(np.c_[desk[:, 0] - 0.8, np.full(len(desk), 0.7), desk[:, 1] - 0.4],
                  np.c_[desk[:, 0] + 0.8, np.full(len(desk), 0.75), desk[:, 1] + 0.4])
    screens = boxes(np.c_[desk[:, 0] - 0.8, np.zeros(len(desk)), desk[:, 1] + 0.4],
                    np.c_[desk[:, 0] + 0.8, np.full(len(desk), rng.uniform(1.1, 1.5)), desk[:, 1] + 0.45])
    pil = _grid([0, 0], [W, D], [8.0, 8.0])
    pillars = boxes(np.c_[pil[:, 0] - 0.3, np.zeros(len(pil)), pil[:, 1] - 0.3],
                    np.c_[pil[:, 0] + 0.3, np.full(len(pil), H), pil[:, 1] + 0.3])
    s = _scene(camera([0.6, 1.6, 0.6], [W, 0.9, D * rng.uniform(0.4, 1.0)], 70, res),
               shell=mesh("shell", *boxes(*shell([0, 0, 0], [W, H, D])), _surface(rng, (0.4, 0.7), glossy=0.3)),
               desks=mesh("desks", *merge(desks, pillars), _surface(rng, glossy=0.5)),
               screens=mesh("screens", *screens, _surface(rng, (0.2, 0.5))))
    s.update(_lit("panels", V, F, 2, rng.uniform(8, 20), rng, _colours(rng, WHITES, 2), [0.7, 1.3]))
    return s


def strings(rng, res):
    """A courtyard with string lights sagging between poles (each pole to its three nearest)."""
    W, D = rng.uniform(30, 60), rng.uniform(30, 60)
    k = rng.integers(10, 25)
    poles = np.c_[rng.uniform(2, W - 2, k), rng.uniform(2, D - 2, k)]
    top = rng.uniform(3.5, 5.0)
    d = np.linalg.norm(poles[:, None] - poles[None], axis=2) + np.eye(len(poles)) * 1e9
    edges = {tuple(sorted((i, int(j)))) for i in range(len(poles)) for j in np.argsort(d[i])[:3]}
    step, sag, bulbs = rng.uniform(0.1, 0.25), rng.uniform(0.3, 1.0), []
    for i, j in sorted(edges):
        t = np.linspace(0, 1, max(int(d[i, j] / step), 2))[1:-1, None]
        xz = poles[i] + t * (poles[j] - poles[i])
        bulbs.append(np.c_[xz[:, 0], top - 4 * sag * t[:, 0] * (1 - t[:, 0]), xz[:, 1]])
    bulbs = np.concatenate(bulbs)
    n = rng.normal(size=(len(bulbs), 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    walls = boxes([[-1, 0, -1], [-1, 0, -1], [W, 0, -1], [-1, 0, D]],
                  [[W + 1, rng.uniform(6, 15), 0], [0, rng.uniform(6, 15), D + 1],
                   [W + 1, rng.uniform(6, 15), D + 1], [W + 1, rng.uniform(6, 15), D + 1]])
    tree = np.c_[rng.uniform(3, W - 3, 6), rng.uniform(3, D - 3, 6)]
    trees = boxes(np.c_[tree[:, 0] - 1.5, np.full(6, 2.2), tree[:, 1] - 1.5],
                  np.c_[tree[:, 0] + 1.5, np.full(6, 3.2), tree[:, 1] + 1.5])
    s = _scene(camera([1.0, 1.7, 1.0], [W / 2, 1.5, D / 2], 70, res),
               ground=mesh("ground", *_ground(max(W, D) + 5), _surface(rng, (0.2, 0.4))),
               walls=mesh("walls", *walls, _surface(rng)),
               poles=mesh("poles", *merge(boxes(np.c_[poles[:, 0] - 0.05, np.zeros(len(poles)), poles[:, 1] - 0.05],
                                                np.c_[poles[:, 0] + 0.05, np.full(len(poles), top),
                                                      poles[:, 1] + 0.05]), trees), _surface(rng, (0.1, 0.3))))
    s.update(light_groups(bulbs, rng.uniform(0.04, 0.08, len(bulbs)), rng.uniform(150, 400), rng,
                          facing=_frames(n), palette=LAMP_PALETTE, levels=[1.0], prefix="bulbs"))
    return s


def _spot(x, z, height, rgb, cutoff):
    """A Mitsuba spot light at (x, height, z) pointing straight down, full intensity inside 3/4 of
    ``cutoff`` (degrees)."""
    to_world = mi.ScalarTransform4f().look_at(origin=[x, height, z], target=[x, 0.0, z], up=[1.0, 0, 0])
    return {"type": "spot", "to_world": to_world, "cutoff_angle": float(cutoff), "beam_width": 0.75 * float(cutoff),
            "intensity": {"type": "rgb", "value": list(map(float, rgb))}}


def garage(rng, res):
    """A parking garage under a grid of hundreds of Mitsuba spot lights (and a few green point
    lights: exit signs); spots and points are data in ``LightSet``, as cheap as triangles."""
    W, D, H = rng.uniform(40, 70), rng.uniform(30, 50), 2.6
    lo, hi = shell([0, 0, 0], [W, H, D])
    step = np.sqrt(W * D / rng.uniform(230, 600))  # 200-600 spots
    grid = _grid([0, 0], [W, D], [step, step])
    pil = _grid([0, 0], [W, D], [8.0, rng.uniform(6.0, 9.0)])
    bay = _grid([1, 2], [W - 1, D - 2], [2.6, 6.5])
    bay = bay[rng.uniform(size=len(bay)) < rng.uniform(0.4, 0.9)]
    colour = rng.integers(0, 3, len(bay))
    s = _scene(camera([1.0, 1.5, D / 2 + rng.uniform(-3, 3)], [W, 0.6, D / 2], 70, res),
               floor=mesh("floor", *boxes(lo[2:3], hi[2:3]), _surface(rng, (0.2, 0.45), glossy=1.0)),
               structure=mesh("structure", *merge(boxes(np.delete(lo, 2, 0), np.delete(hi, 2, 0)),
                                                  boxes(np.c_[pil[:, 0] - 0.3, np.zeros(len(pil)), pil[:, 1] - 0.3],
                                                        np.c_[pil[:, 0] + 0.3, np.full(len(pil), H),
                                                              pil[:, 1] + 0.3])), _surface(rng, (0.35, 0.6))))
    for c in range(3):
        b = bay[colour == c]
        s[f"cars_{c}"] = mesh(f"cars_{c}", *boxes(np.c_[b[:, 0] - 0.9, np.full(len(b), 0.2), b[:, 1] - 2.1],
                                                  np.c_[b[:, 0] + 0.9, np.full(len(b), 1.45), b[:, 1] + 2.1]),
                              _surface(rng, (0.1, 0.8), glossy=0.8))
    cutoff, level = rng.uniform(40, 60), rng.uniform(15, 40) * step ** 2 / 64  # as bright as 8 m apart
    for i, (x, z) in enumerate(grid):
        s[f"spot_{i}"] = _spot(float(x), float(z), H - 0.05, WHITES[rng.integers(0, 3)] * level * rng.uniform(0.7, 1.3),
                               cutoff)
    for i in range(rng.integers(3, 9)):
        s[f"exit_{i}"] = point([rng.uniform(1, W - 1), 2.3, rng.choice([0.15, D - 0.15])],
                               np.array([0.2, 1.0, 0.3]) * rng.uniform(0.5, 2))
    return s


def _discs(centers, radius, k=8):
    """Horizontal k-gons facing down: fans of k triangles around each centre."""
    a = 2 * np.pi * np.arange(k) / k
    rim = centers[:, None, :] + radius * np.stack([np.cos(a), np.zeros(k), np.sin(a)], axis=1)[None]
    V = np.concatenate([centers[:, None, :], rim], axis=1)
    fan = np.c_[np.zeros(k, int), 1 + np.arange(k), 1 + (np.arange(k) + 1) % k]
    return V.reshape(-1, 3), (fan[None] + (k + 1) * np.arange(len(centers))[:, None, None]).reshape(-1, 3)


def warehouse(rng, res):
    """A tall hall: rows of shelving (shelves on uprights) under high-bay lights (octagonal discs)."""
    W, D, H = rng.uniform(40, 80), rng.uniform(30, 60), rng.uniform(9, 14)
    aisle, depth, rack_h = rng.uniform(3, 4), 1.2, rng.uniform(5, H - 3)
    rows = np.arange(2.0, D - 2 * depth - 1, 2 * depth + aisle)
    levels = np.arange(0.1, rack_h, rng.uniform(1.5, 2.2))
    ux = np.arange(3.0, W - 3, 2.7)
    lo, hi = [], []
    for z in rows:
        for y in levels:
            lo.append([3.0, y, z])
            hi.append([W - 3, y + 0.08, z + 2 * depth])
        for x in ux:
            for zz in (z, z + 2 * depth - 0.1):
                lo.append([x, 0.0, zz])
                hi.append([x + 0.1, rack_h, zz + 0.1])
    aisles = rows[:-1] + 2 * depth + aisle / 2 if len(rows) > 1 else rows + 2 * depth + aisle / 2
    lx = np.arange(rng.uniform(2, 5), W - 2, rng.uniform(5, 9))
    gx, gz = np.meshgrid(lx, aisles, indexing="ij")
    V, F = _discs(np.c_[gx.ravel(), np.full(gx.size, H - 0.3), gz.ravel()], rng.uniform(0.3, 0.5))
    s = _scene(camera([1.0, 1.7, aisles[len(aisles) // 2] + 0.3], [W, 2.5, aisles[len(aisles) // 2]], 70, res),
               shell=mesh("shell", *boxes(*shell([0, 0, 0], [W, H, D])), _surface(rng, (0.3, 0.6))),
               racks=mesh("racks", *boxes(np.array(lo), np.array(hi)), _surface(rng, (0.2, 0.7), glossy=0.3)))
    s.update(_lit("highbay", V, F, 8, rng.uniform(100, 400), rng, _colours(rng, WHITES, 2), [0.7, 1.3]))
    return s


def stadium(rng, res):
    """A stadium at night: 4-8 flood-light towers over the field, thousands of dim lights (phone
    screens and seat lights) on the stands and two scoreboards; light intensities span ~10^5."""
    L, Wf, steps, depth, rise = rng.uniform(95, 115), rng.uniform(60, 75), rng.integers(12, 25), 0.8, 0.45
    r0 = np.array([L / 2 + 8, Wf / 2 + 8])
    lo, hi = [], []
    for i in range(steps):
        a, b = r0 + i * depth, r0 + (i + 1) * depth
        for s_lo, s_hi in (([-b[0], -b[1]], [b[0], -a[1]]), ([-b[0], a[1]], [b[0], b[1]]),
                           ([-b[0], -a[1]], [-a[0], a[1]]), ([a[0], -a[1]], [b[0], a[1]])):
            lo.append([s_lo[0], 0.0, s_lo[1]])
            hi.append([s_hi[0], (i + 1) * rise, s_hi[1]])
    # dim lights on the step tops, facing the field (and a little up)
    n = rng.integers(2000, 6000)
    i, side, t = rng.integers(0, steps, n), rng.integers(0, 4, n), rng.uniform(-1, 1, n)
    r = r0[None] + (i[:, None] + 0.5) * depth
    sx, sz = np.array([0, 0, -1, 1])[side], np.array([-1, 1, 0, 0])[side]
    px = np.where(sx != 0, sx * r[:, 0], t * r[:, 0])
    pz = np.where(sz != 0, sz * r[:, 1], t * r[:, 1])
    seats = np.c_[px, (i + 1) * rise + 0.4, pz]
    nrm = np.c_[-sx, np.full(n, 0.3), -sz]
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    # flood lights: towers outside the stands' corners and sides, panels aimed at the field
    towers = rng.choice([4, 6, 8])
    ang = 2 * np.pi * (np.arange(towers) + 0.5) / towers
    top = rng.uniform(35, 50)
    rr = r0 + steps * depth + 5
    flood_c, flood_n = [], []
    for a in ang:
        base = np.array([rr[0] * np.cos(a) * 1.1, top, rr[1] * np.sin(a) * 1.1])
        for k in range(rng.integers(3, 7)):
            c = base + [0, 1.2 * (k // 3), 1.5 * (k % 3) - 1.5]
            aim = np.array([rng.uniform(-L / 3, L / 3), 0.0, rng.uniform(-Wf / 3, Wf / 3)]) - c
            flood_c.append(c)
            flood_n.append(aim / np.linalg.norm(aim))
    flood_c, flood_n = np.array(flood_c), np.array(flood_n)
    FV, FF = quads(flood_c, [0.6, 0.4], *_frames(flood_n))
    pix = np.array([[u, v] for u in np.arange(-3.75, 4, 0.5) for v in np.arange(-1.75, 2, 0.5)])
    board = []
    for end in (-1.0, 1.0):
        board.append(np.c_[np.full(len(pix), end * (r0[0] + steps * depth + 1)), top * 0.5 + pix[:, 1], pix[:, 0]])
    board = np.concatenate(board)
    bn = np.c_[-np.sign(board[:, 0]), np.zeros(len(board)), np.zeros(len(board))]
    BV, BF = quads(board, [0.24, 0.24], *_frames(bn))
    s = _scene(camera([0.0, steps * rise * 0.7 + 1.7, -(r0[1] + steps * depth * 0.6)], [rng.uniform(-20, 20), 0, 0],
                      75, res),
               field=mesh("field", *boxes([[-L / 2 - 4, -0.2, -Wf / 2 - 4]], [[L / 2 + 4, 0.0, Wf / 2 + 4]]),
                          diffuse(np.array([0.15, 0.4, 0.12]) * rng.uniform(0.7, 1.3))),
               stands=mesh("stands", *boxes(np.array(lo), np.array(hi)), _surface(rng, (0.3, 0.6))))
    s.update(_lit("flood", FV, FF, 2, rng.uniform(1500, 4000), rng, _colours(rng, WHITES, 1), [1.0]))
    s.update(_lit("board", BV, BF, 2, rng.uniform(5, 20), rng, _colours(rng, NEON, 3), [1.0]))
    s.update(light_groups(seats, np.full(n, 0.3), rng.uniform(0.5, 2), rng, facing=_frames(nrm),
                          palette=_colours(rng, NEON, 3), levels=TWO, prefix="seats"))
    return s


#: 3 x 5 glyphs, rows from the top: enough letters for the signs' words.
GLYPHS = {"A": "010101111101101", "B": "110101110101110", "E": "111100110100111", "H": "101101111101101",
          "L": "100100100100111", "N": "101111111111101", "O": "111101101101111", "P": "110101110100100",
          "R": "110101110101101", "S": "011100010001110", "T": "111010010010010", "U": "101101101101111"}
WORDS = ["BAR", "HOTEL", "OPEN", "PUB", "SOUP", "NOTES", "BURN", "SALE", "HOSTEL", "TOP", "RAN"]


def _word(word, origin, cell, u, v):
    """Centres of the lit cells of ``word`` written along u (up along v) from ``origin``."""
    out = []
    for i, ch in enumerate(word):
        bits = np.array(list(GLYPHS[ch])).reshape(5, 3) == "1"
        r, c = np.nonzero(bits)
        out.append(origin + ((4 * i + c)[:, None] * u + (4 - r)[:, None] * v) * cell)
    return np.concatenate(out)


def signs(rng, res):
    """A dark alley whose only lights are neon signs: letters of small emissive quads on the walls,
    and blade signs sticking out of them (lit on both faces)."""
    length, width = rng.uniform(30, 60), rng.uniform(3, 6)
    lo, hi = [], []
    for side in (-1.0, 1.0):
        a, b = _street_row(rng, length, side * width / 2, side, (6, 10), (8, 15), (0.0, 0.5))
        lo += a
        hi += b
    cells, normals, half, group = [], [], [], []
    for _ in range(rng.integers(15, 40)):
        side, word, cell = rng.choice([-1.0, 1.0]), str(rng.choice(WORDS)), rng.uniform(0.05, 0.12)
        x, y, g = rng.uniform(1, length - 3), rng.uniform(2.5, 7), rng.integers(0, 6)
        if rng.uniform() < 0.6:   # flat on the wall, facing into the alley
            c = _word(word, np.array([x, y, side * (width / 2 - 0.02)]), cell, X, Y)
            faces = [-side * Z]
        else:                     # a blade sign: out from the wall, readable from both ends of the alley
            c = _word(word, np.array([x, y, side * (width / 2 - 0.3)]), cell, -side * Z, Y)
            faces = [X, -X]
        for f in faces:           # back to back 1 cm apart: each face is the first hit from its side
            cells.append(c + 0.005 * f)
            normals.append(np.tile(f, (len(c), 1)))
            half.append(np.full((len(c), 2), 0.42 * cell))
            group.append(np.full(2 * len(c), g))
    cells, normals = np.concatenate(cells), np.concatenate(normals)
    V, F = quads(cells, np.concatenate(half), *_frames(normals))
    colours = _colours(rng, NEON, 3)
    table = np.concatenate([colours * rng.uniform(10, 40), colours * rng.uniform(40, 80)])
    s = _scene(camera([-3.0, 1.7, rng.uniform(-0.3, 0.3) * width], [length, 4.0, 0.0], 60, res),
               ground=mesh("ground", *_ground(length + 20), _surface(rng, (0.1, 0.3), glossy=0.5)),
               walls=mesh("walls", *boxes(np.array(lo), np.array(hi)), _surface(rng, (0.2, 0.5))))
    s.update(emissive_meshes("signs", V, F, np.concatenate(group), table))
    return s


def mixed(rng, res):
    """A room whose front wall has windows and a doorway onto a lit yard: ceiling panels inside,
    street lamps and a facade of lit windows outside; the camera inside sees both."""
    W, D, H = rng.uniform(6, 9), rng.uniform(5, 7), 3.0
    door = rng.uniform(0.5, W - 1.5)
    openings = [(door, door + 1.0, 0.0, 2.2)]
    for a in np.arange(0.4, W - 1.2, 1.8):
        if (a + 1.2 < door - 0.2 or a > door + 1.2) and rng.uniform() < 0.8:
            openings.append((a, a + 1.2, 0.9, 2.2))
    lo, hi = shell([0, 0, 0], [W, H, D])
    keep = [0, 1, 3, 4]                                  # x-, x+, ceiling, z- (the floor is the ground)
    flo, fhi = wall(2, D + 0.1, (-0.2, W + 0.2), H + 0.2, openings)
    far = D + rng.uniform(12, 25)
    blo, bhi = np.array([[-20.0, 0, far]]), np.array([[rng.uniform(10, 40), rng.uniform(10, 25), far + 12]])
    win, facing, wsize = facade_windows(blo, bhi, rng, 3.0, 1.5)
    k = rng.integers(2, 7)
    panel = np.c_[rng.uniform(1, W - 1, k), np.full(k, H - 0.01), rng.uniform(1, D - 1, k)]
    PV, PF = quads(panel, [0.3, 0.3], X, Z, -Y)
    x = np.arange(-15.0, 25, rng.uniform(5, 9))
    lamp = np.c_[x, np.full(len(x), 4.5), np.full(len(x), D + 6)]
    s = _scene(camera([W / 2 + rng.uniform(-1, 1), 1.6, 0.4], [W / 2, 1.5, D + 10], 75, res),
               ground=mesh("ground", *_ground(60), _surface(rng, (0.2, 0.4))),
               room=mesh("room", *merge(boxes(lo[keep], hi[keep]), boxes(flo, fhi)), _surface(rng, (0.4, 0.7))),
               building=mesh("building", *boxes(blo, bhi), _surface(rng)))
    s.update(_lit("panels", PV, PF, 2, rng.uniform(5, 15), rng, _colours(rng, WHITES, 1)))
    s.update(light_groups(lamp, np.full(len(lamp), 0.5), rng.uniform(100, 250), rng,
                          palette=_colours(rng, LAMP_PALETTE, 2), levels=[1.0], prefix="lamps"))
    s.update(light_groups(win, wsize, rng.uniform(5, 15), rng, facing=facing,
                          palette=_colours(rng, WINDOW_PALETTE, 3), levels=[1.0], prefix="windows"))
    return s


def glossy(rng, res):
    """A showroom where every surface is GGX (rough plastic or metal), lit by ceiling triangles and wall strips."""
    W, D, H = rng.uniform(15, 30), rng.uniform(10, 20), rng.uniform(4, 6)
    ggx = {"glossy": 0.5, "conductor": 0.5}
    lo, hi = shell([0, 0, 0], [W, H, D])
    n = rng.integers(10, 30)
    c = np.c_[rng.uniform(1, W - 1, n), rng.uniform(1, D - 1, n)]
    size = rng.uniform(0.3, 1.2, (n, 3)) * [1, 2, 1]   # half width, height, half depth
    obj_lo = np.c_[c[:, 0] - size[:, 0], np.zeros(n), c[:, 1] - size[:, 2]]
    obj_hi = np.c_[c[:, 0] + size[:, 0], size[:, 1], c[:, 1] + size[:, 2]]
    group = rng.integers(0, 2, n)
    m = rng.integers(500, 3000)
    lights = np.c_[rng.uniform(0.3, W - 0.3, m), np.full(m, H - 0.01), rng.uniform(0.3, D - 0.3, m)]
    k = rng.integers(10, 40)
    strip = np.c_[rng.uniform(1, W - 1, k), np.full(k, rng.uniform(2, H - 0.5)), np.full(k, D - 0.02)]
    SV, SF = quads(strip, [0.5, 0.04], X, Y, -Z)
    s = _scene(camera([W * rng.uniform(0.1, 0.3), 1.7, 0.5], [W * 0.6, 0.8, D], 70, res),
               floor=mesh("floor", *boxes(lo[2:3], hi[2:3]), _surface(rng, (0.1, 0.4), **ggx)),
               room=mesh("room", *boxes(np.delete(lo, 2, 0), np.delete(hi, 2, 0)), _surface(rng, (0.3, 0.6), **ggx)))
    for g in range(2):
        if np.any(group == g):
            s[f"objects_{g}"] = mesh(f"objects_{g}", *boxes(obj_lo[group == g], obj_hi[group == g]),
                                     _surface(rng, (0.2, 0.8), **ggx))
    s.update(light_groups(lights, rng.uniform(0.06, 0.14, m), rng.uniform(20, 60), rng,
                          palette=_colours(rng, PALETTE, 2), levels=TWO, prefix="ceiling"))
    s.update(_lit("strips", SV, SF, 2, rng.uniform(10, 30), rng, _colours(rng, NEON, 1), [1.0]))
    return s


def dark(rng, res):
    """A dark closed room with one light: a ceiling quad, a quad on a wall behind a box (indirect
    light only), or a point light."""
    W, D, H = rng.uniform(3, 6), rng.uniform(3, 6), rng.uniform(2.5, 3.2)
    n = rng.integers(1, 4)
    c = np.c_[rng.uniform(0.8, W - 0.8, n), rng.uniform(0.8, D - 0.8, n)]
    h = rng.uniform(0.4, 1.2, n)
    s = _scene(camera([0.3, H - 0.5, 0.3], [W * 0.7, 0.4, D * 0.7], 75, res),
               room=mesh("room", *boxes(*shell([0, 0, 0], [W, H, D])), _surface(rng, (0.08, 0.25))),
               boxes=mesh("boxes", *boxes(np.c_[c[:, 0] - 0.4, np.zeros(n), c[:, 1] - 0.4],
                                          np.c_[c[:, 0] + 0.4, h, c[:, 1] + 0.4]), _surface(rng, (0.1, 0.4))))
    option, side = rng.integers(0, 3), rng.uniform(0.3, 1.0)
    if option == 0:
        V, F = quads(np.array([[rng.uniform(1, W - 1), H - 0.01, rng.uniform(1, D - 1)]]), [side / 2] * 2, X, Z, -Y)
    elif option == 1:
        V, F = quads(np.array([[W - 0.01, 0.3, rng.uniform(1, D - 1)]]), [side / 2, 0.2], Z, Y, -X)
        s["screen"] = mesh("screen", *boxes([[W - 0.6, 0, 0.5]], [[W - 0.5, 0.8, D - 0.5]]), _surface(rng))
    else:
        s["light"] = point([rng.uniform(0.5, W - 0.5), rng.uniform(0.5, H - 0.3), rng.uniform(0.5, D - 0.5)],
                           WHITES[rng.integers(0, 3)] * rng.uniform(0.5, 3))
        return s
    s["light"] = mesh("light", V, F, diffuse([0, 0, 0]), area_emitter(WHITES[rng.integers(0, 3)] * rng.uniform(2, 10)))
    return s


def scale(rng, res, count=1000):
    """A floor plan of 8-12 x 8-12 rooms (80-170 m across) joined by doorways, lit by ``count`` small
    ceiling triangles spread over all rooms with a random density per room (most lights far away;
    the row of rooms the camera looks down has the mean density, so that it sees lit rooms)."""
    nx, nz, room, H = rng.integers(8, 13), rng.integers(8, 13), rng.uniform(10, 14), 3.0
    W, D = nx * room, nz * room
    lo = [np.array([[-0.2, -0.2, -0.2], [-0.2, H, -0.2]])]                  # floor and ceiling slabs
    hi = [np.array([[W + 0.2, 0, D + 0.2], [W + 0.2, H + 0.2, D + 0.2]])]
    for axis, n_walls, n_seg in ((0, nx, nz), (2, nz, nx)):
        for i in range(n_walls + 1):
            for j in range(n_seg):
                a, b = j * room, (j + 1) * room
                mid = (a + b) / 2 if axis == 0 else rng.uniform(a + 1.5, b - 2.5)   # doorways in line along x
                doors = [(mid - 0.7, mid + 0.7, 0.0, 2.3)] if 0 < i < n_walls else []
                wl, wh = wall(axis, i * room, (a, b), H, doors)
                lo.append(wl)
                hi.append(wh)
    jc = nz // 2                                    # the camera looks down this row of rooms
    weight = rng.lognormal(0, 1, nx * nz)
    weight[np.arange(nx * nz) % nz == jc] = weight.mean()  # ... of a typical light density
    cell = rng.choice(nx * nz, count, p=weight / weight.sum())
    pos = np.c_[(cell // nz + rng.uniform(0.03, 0.97, count)) * room, np.full(count, H - 0.01),
                (cell % nz + rng.uniform(0.03, 0.97, count)) * room]
    area = 0.003 * W * D / count * rng.lognormal(0, 0.5, count) / np.exp(0.125)
    s = _scene(camera([0.8, 1.6, (jc + 0.5) * room], [W, 1.2, (jc + 0.5) * room + 0.6], 75, res),
               structure=mesh("structure", *boxes(np.concatenate(lo), np.concatenate(hi)), _surface(rng, (0.4, 0.6))))
    s.update(light_groups(pos, np.sqrt(4 * area / np.sqrt(3)), rng.uniform(150, 350), rng,
                          palette=_colours(rng, PALETTE, 3), levels=TWO))
    return s


# -- names ------------------------------------------------------------------------------------------
class Kind:
    def __init__(self, build, description, options=lambda seed: {}):
        self.build, self.description, self.options = build, description, options


KINDS = {
    "windows": Kind(windows, "night street lit only by lit windows on the facades (0.8-2.5k triangles)"),
    "lamps": Kind(lamps, "street lamps along parallel streets, some facing away or up to the sky"),
    "office": Kind(office, "office floor: rows of ceiling panels (2 triangles each), desks, pillars"),
    "strings": Kind(strings, "courtyard with string lights between poles: 1-4k tiny bulbs"),
    "garage": Kind(garage, "parking garage under 200-600 spot lights and 3-8 point lights, glossy floor"),
    "warehouse": Kind(warehouse, "tall hall with shelving under high-bay lights (octagonal discs)"),
    "stadium": Kind(stadium, "4-8 towers of very bright flood panels, 2-6k dim lights: intensities over 10^5"),
    "signs": Kind(signs, "dark alley lit by neon letters (small quads) on and out from the walls"),
    "mixed": Kind(mixed, "room with windows and a doorway onto a lit yard: lights inside and outside"),
    "glossy": Kind(glossy, "showroom with GGX (rough plastic and metal) surfaces everywhere"),
    "dark": Kind(dark, "dark closed room with one light (a quad of 2 triangles or a point light)"),
    "scale": Kind(scale, "floor plan of ~100 rooms with 10^(3 + seed % 4) ceiling triangles (10^3..10^6)",
                  lambda seed: {"count": 10 ** (3 + seed % 4)}),
}
PREFIX = "zoo-"
_NAME = re.compile(r"zoo-([^-]*)-(.*)", re.S)


def parse(name):
    """``zoo-<kind>-<seed>`` -> (kind, seed); a malformed name -> InputError saying what is wrong."""
    m = _NAME.fullmatch(name)
    if m is None:
        raise InputError(f"bad zoo scene name {name!r}: expected zoo-<kind>-<seed>, kinds: {', '.join(KINDS)}")
    kind, seed = m.groups()
    if kind not in KINDS:
        close = difflib.get_close_matches(kind, list(KINDS), n=1, cutoff=0.5)
        hint = f"did you mean zoo-{close[0]}-{seed}?" if close else f"kinds: {', '.join(KINDS)}"
        raise InputError(f"no zoo scene kind {kind!r} in {name!r}; {hint}")
    if not re.fullmatch(r"0|[1-9][0-9]*", seed):   # one name per scene: no leading zeros
        raise InputError(f"bad seed {seed!r} in zoo scene {name!r}: expected a non-negative integer "
                         "without leading zeros")
    return kind, int(seed)


def is_name(name):
    try:
        parse(name)
    except InputError:
        return False
    return True


def scene(name, res=None):
    """The Mitsuba scene dict of ``zoo-<kind>-<seed>`` at ``res`` (default 160 x 90)."""
    kind, seed = parse(name)
    k = KINDS[kind]
    return k.build(np.random.default_rng(seed), tuple(res or DEFAULT_RES), **k.options(seed))


def names(seeds=(0, 1)):
    """Every kind x ``seeds``. ``scale``'s seed s has 10^(3 + s % 4) lights: seeds (0, 1) give its
    10^3 and 10^4 scenes; ask for zoo-scale-2 (10^5) and zoo-scale-3 (10^6) by name."""
    return [f"{PREFIX}{kind}-{s}" for kind in KINDS for s in seeds]
