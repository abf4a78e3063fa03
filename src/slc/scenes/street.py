"""``street``: a night street whose many small lights are spread out AND widely visible.

The hard case for light culling, modelled on a user's night street (there the light BVH
was only 1.35x better than uniform sampling at equal time): unlike ``city``'s tall canyons, which
hide all but the lights of one's own street, the buildings here are low (2-4 floors) along a wide
avenue, and most of the light comes from the hundreds of lit windows on the avenue's facades, seen
from most points at similar distances and importances. No light hangs close to a facade (the lamps
stand on the median, the string lights end 3 units short of the facades), and tree canopies hide
the lights overhead from the street below them, which no importance bound knows. 8,829 one-sided
light triangles over 137 x 119 units (seed 13):

* a main avenue (along x, ``AVENUE`` wide) crossed by side streets every 30 units, and one
  parallel back street on each side; blocks of low buildings of random frontage between them;
* 174 street lamps (870 triangles), every 3 units on the avenue's median, every 10 units on both
  curbs of the other streets: a small dark head on a post and arm, with a triangle on its
  underside facing down and one on each of its four sides facing out;
* 1,180 string-light bulbs (3,540 triangles) across the avenue every 2 units, on a sagging line;
  each bulb is one triangle facing down and two facing along the avenue (+x, -x);
* shop signs (285 triangles) over the ground floor of the buildings facing the avenue, facing it;
  4,134 lit windows on every facade (``geometry.facade_windows``), the brightest lights.

Every light is a triangle of ``builtin.light_groups``: random colour and power level (mean powers
per kind within a factor of ~6). The camera stands at eye height on the avenue and looks along it.
No environment light. Same seed -> same scene.
"""
import numpy as np

from slc.scenes.builtin import light_groups
from slc.scenes.city import LAMP_PALETTE, WINDOW_PALETTE
from slc.scenes.geometry import boxes, camera, diffuse, facade_windows, mesh

LENGTH, AVENUE, STREET = 120.0, 20.0, 8.0      # avenue length (x), avenue and street widths
CROSS = np.arange(0.0, LENGTH + 1, 30.0)       # side-street centres along x
BACKS, BACK_STREET = (34.0,), 8.0              # back streets at z = +-BACKS, and their width
HALF = 60.0                                    # the blocks end at z = +-HALF
FRONTAGE, ALLEY, FLOOR, COLUMN = (5.0, 9.0), 1.2, 3.0, 1.4
LAMP_HEIGHT, LAMP_ARM, HEAD = 5.0, 0.8, np.array([0.2, 0.08, 0.2])
STRING_SPACING, BULBS, STRING_HEIGHT, SAG, STRING_INSET = 2.0, 20, 7.5, 1.5, 3.0
TREE_ROWS, TREE_SPACING, CANOPY = (-6.0, 6.0), 5.0, np.array([1.6, 0.8, 1.6])  # canopy half sizes
X, Y, Z = np.eye(3)
LEVELS = np.array([0.5, 1.0, 2.0])
LAMP_RADIANCE, BULB_RADIANCE, SIGN_RADIANCE, WINDOW_RADIANCE = 20.0, 80.0, 20.0, 20.0
#: Streets as (axis they run along: 0 = x, 2 = z; centre on the other axis; width; from; to; lamp
#: spacing; lamp post and head offsets from the centre): the avenue's lamps are dense, on its median
#: with the heads over the lanes, far from the facades; the other streets' are sparse, at the curbs.
STREETS = ([(0, 0.0, AVENUE, -10.0, LENGTH + 10, 3.0, 0.3, 0.3 + LAMP_ARM)]
           + [(0, s * b, BACK_STREET, 0.0, LENGTH, 10.0, BACK_STREET / 2 - 0.3, BACK_STREET / 2 - 0.3 - LAMP_ARM)
              for b in BACKS for s in (-1, 1)]
           + [(2, c, STREET, -HALF, HALF, 10.0, STREET / 2 - 0.3, STREET / 2 - 0.3 - LAMP_ARM) for c in CROSS])


def _buildings(rng):
    """Low buildings (2-4 floors) of random frontage along x in every block; a block spans the
    space between two side streets and between the avenue and a back street (or the back edge)."""
    lo, hi = [], []
    edges = [AVENUE / 2] + [e for b in BACKS for e in (b - BACK_STREET / 2, b + BACK_STREET / 2)] + [HALF]
    bands = list(zip(edges[::2], edges[1::2]))
    for z0, z1 in bands + [(-b, -a) for a, b in bands]:
        for c0, c1 in zip(CROSS[:-1], CROSS[1:]):
            x, end = c0 + STREET / 2, c1 - STREET / 2
            while end - x >= FRONTAGE[0]:
                w = rng.uniform(*FRONTAGE)
                w = end - x if end - x - w < FRONTAGE[0] else w
                floors = rng.integers(2, 5)
                lo.append([x + ALLEY / 2, 0.0, z0 + 0.5])
                hi.append([x + w - ALLEY / 2, FLOOR * floors + 0.6, z1 - 0.5])
                x += w
    return np.array(lo), np.array(hi)


def _crossing(axis, t):
    """Whether position ``t`` along a street running along ``axis`` is inside a crossing street."""
    return any(abs(t - c) < w / 2 + 0.5 for a, c, w, *_ in STREETS if a != axis)


def _lamps():
    """Lamp heads on both sides of every street at its lamp spacing (staggered), outside the
    crossings: (head centres, boxes of heads, posts and arms; an arm runs above its head, clear of
    the head's lights)."""
    heads, lo, hi = [], [], []
    for axis, c, _, t0, t1, spacing, post_off, head_off in STREETS:
        across = 2 - axis
        for side in (-1.0, 1.0):
            for t in np.arange(t0 + 2.0 + (side > 0) * spacing / 2, t1, spacing):
                if _crossing(axis, t):
                    continue
                q = np.zeros(3)
                q[axis], q[across] = t, c + side * post_off
                p = q + [0, LAMP_HEIGHT, 0]
                p[across] = c + side * head_off
                heads.append(p)
                post = (q - [0.08, 0, 0.08], q + [0.08, LAMP_HEIGHT + 0.23, 0.08])
                arm = (np.minimum(p, q) + [-0.04, LAMP_HEIGHT + 0.17, -0.04], np.maximum(p, q) + [0.04, 0.23, 0.04])
                for a, b in (post, arm, (p - HEAD, p + HEAD)):
                    lo.append(a)
                    hi.append(b)
    return np.array(heads), np.array(lo), np.array(hi)


def _trees():
    """Boxes of trunks and canopies (3.2 x 1.6 x 3.2 units, 3.4-5 up) in two rows along the avenue:
    they hide the lights overhead from the street below them, which a light's importance cannot know."""
    x = np.arange(1.0, LENGTH, TREE_SPACING)
    x = x[[not _crossing(0, t) for t in x]]
    c = np.stack(np.meshgrid(x, [4.2], TREE_ROWS, indexing="ij"), axis=-1).reshape(-1, 3)
    trunk = np.array([0.15, 0.0, 0.15])
    lo = np.concatenate([c * [1, 0, 1] - trunk, c - CANOPY])
    hi = np.concatenate([c * [1, 0, 1] + trunk + [0, 3.5, 0], c + CANOPY])
    return lo, hi


def _lamp_lights(heads):
    """Five triangles per lamp head, 2 cm off its faces: one facing down, four facing out."""
    faces = [(-Y, X, Z, 0.45)] + [(s * n, u, Y, 0.25) for n, u in ((X, Z), (Z, X)) for s in (-1.0, 1.0)]
    centers = np.concatenate([heads + n * (HEAD @ np.abs(n) + 0.02) for n, _, _, _ in faces])
    frames = [np.repeat([f[:3]], len(heads), axis=0) for f in faces]
    u, v, n = (np.concatenate([f[:, i] for f in frames]) for i in (1, 2, 0))
    sizes = np.repeat([f[3] for f in faces], len(heads))
    return centers, (u, v, n), sizes


def _string_lights():
    """Bulbs on lines across the avenue every ``STRING_SPACING``, sagging to the middle; three
    triangles per bulb: facing down (0.15) and along the avenue both ways (0.12)."""
    x = np.arange(2.0, LENGTH - 1.0, STRING_SPACING)
    z = np.linspace(-AVENUE / 2 + STRING_INSET, AVENUE / 2 - STRING_INSET, BULBS)
    gx, gz = np.meshgrid(x, z, indexing="ij")
    y = STRING_HEIGHT - SAG * (1 - (gz / z[-1]) ** 2)
    bulbs = np.stack([gx, y, gz], axis=-1).reshape(-1, 3)
    n = len(bulbs)
    centers = np.concatenate([bulbs, bulbs + [0.03, 0.05, 0], bulbs - [0.03, -0.05, 0]])
    rep = lambda w: np.repeat(np.array(w)[None], n, axis=0)  # noqa: E731
    u = np.concatenate([rep(X), rep(Z), rep(Z)])
    v = np.concatenate([rep(Z), rep(Y), rep(Y)])
    normal = np.concatenate([rep(-Y), rep(X), rep(-X)])
    return centers, (u, v, normal), np.repeat([0.15, 0.12, 0.12], n)


def _signs(lo, hi):
    """Rows of small triangles 2 cm in front of the avenue facades, between the ground and first
    floor windows (y = 3), facing the avenue."""
    centers, normals = [], []
    for a, b in zip(lo, hi):
        for edge, s in ((a[2], -1.0), (b[2], 1.0)):
            if abs(edge) - AVENUE / 2 < 1.0 and edge * s < 0:    # the facade faces the avenue
                xs = np.arange(a[0] + 0.6, b[0] - 0.5, 0.45)
                centers.append(np.stack([xs, np.full_like(xs, 3.0), np.full_like(xs, edge + 0.02 * s)], axis=1))
                normals.append(np.tile(s * Z, (len(xs), 1)))
    centers, normals = np.concatenate(centers), np.concatenate(normals)
    return centers, (np.tile(X, (len(centers), 1)), np.tile(Y, (len(centers), 1)), normals), np.full(len(centers), 0.4)


def scene(res=(192, 128), seed=13):
    rng = np.random.default_rng(seed)
    lo, hi = _buildings(rng)
    heads, fixture_lo, fixture_hi = _lamps()
    ground = boxes([[-20.0, -0.2, -HALF - 10]], [[LENGTH + 20, 0.0, HALF + 10]])
    tint = rng.integers(0, 3, len(lo))
    scene = {
        "type": "scene",
        "sensor": camera(origin=[-6.0, 1.7, -3.5], target=[LENGTH, 2.5, -1.0], fov=70, res=res),
        "ground": mesh("ground", *ground, diffuse([0.22, 0.22, 0.24])),
        "fixtures": mesh("fixtures", *boxes(fixture_lo, fixture_hi), diffuse([0.3, 0.32, 0.3])),
        "trees": mesh("trees", *boxes(*_trees()), diffuse([0.12, 0.2, 0.1])),
    }
    for t, rgb in enumerate(([0.50, 0.48, 0.45], [0.42, 0.40, 0.42], [0.55, 0.45, 0.38])):
        scene[f"buildings_{t}"] = mesh(f"buildings_{t}", *boxes(lo[tint == t], hi[tint == t]), diffuse(rgb))
    for prefix, (centers, facing, sizes), radiance, palette in (
            ("lamps", _lamp_lights(heads), LAMP_RADIANCE, LAMP_PALETTE),
            ("bulbs", _string_lights(), BULB_RADIANCE, WINDOW_PALETTE),
            ("signs", _signs(lo, hi), SIGN_RADIANCE, WINDOW_PALETTE),
            ("windows", facade_windows(lo, hi, rng, FLOOR, COLUMN, lit=(0.6, 0.95)), WINDOW_RADIANCE, WINDOW_PALETTE)):
        scene.update(light_groups(centers, sizes, radiance, rng, facing=facing, palette=palette,
                                  levels=LEVELS, prefix=prefix))
    return scene
