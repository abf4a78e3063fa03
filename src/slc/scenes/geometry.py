"""Numpy mesh builders for the built-in scenes, and the bridge to in-memory ``mi.Mesh`` shapes."""
import numpy as np

from slc.backend import mi

# Unit cube [0,1]^3: 8 corners and 12 outward-facing triangles.
_CUBE_V = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], np.float64)
_CUBE_F = np.array([
    [0, 1, 3], [0, 3, 2],  # x = 0
    [4, 6, 7], [4, 7, 5],  # x = 1
    [0, 4, 5], [0, 5, 1],  # y = 0
    [2, 3, 7], [2, 7, 6],  # y = 1
    [0, 2, 6], [0, 6, 4],  # z = 0
    [1, 5, 7], [1, 7, 3],  # z = 1
], np.int64)


def boxes(lo, hi):
    """Axis-aligned boxes from corner arrays (n,3) -> one triangle soup (V, F)."""
    lo, hi = np.atleast_2d(lo).astype(np.float64), np.atleast_2d(hi).astype(np.float64)
    V = lo[:, None, :] + _CUBE_V[None] * (hi - lo)[:, None, :]
    F = _CUBE_F[None] + 8 * np.arange(len(lo))[:, None, None]
    return V.reshape(-1, 3), F.reshape(-1, 3)


def merge(*meshes):
    """Concatenate (V, F) pairs."""
    Vs, Fs, off = [], [], 0
    for V, F in meshes:
        Vs.append(V)
        Fs.append(F + off)
        off += len(V)
    return np.concatenate(Vs), np.concatenate(Fs)


def facing_triangles(centers, sizes, rng, u, v, normal):
    """Small equilateral triangles of side ``sizes`` around ``centers`` in the planes spanned by
    ``u`` and ``v``, randomly rotated, wound so that their geometric normal points along ``normal``
    (a one-sided area emitter emits only to that side). ``u``, ``v``, ``normal``: (3,) or (n, 3)."""
    n = len(centers)
    ang = rng.uniform(0, 2 * np.pi, n)[:, None] + np.array([0.0, 2.0, 4.0]) * np.pi / 3
    r = sizes[:, None] / np.sqrt(3.0)  # circumradius of an equilateral triangle of side `size`
    u, v = np.broadcast_to(u, (n, 3))[:, None, :], np.broadcast_to(v, (n, 3))[:, None, :]
    V = (centers[:, None, :] + (r * np.cos(ang))[..., None] * u + (r * np.sin(ang))[..., None] * v).reshape(-1, 3)
    F = np.arange(3 * n).reshape(n, 3)
    P = V[F]
    flip = np.einsum("ij,ij->i", np.cross(P[:, 1] - P[:, 0], P[:, 2] - P[:, 0]), np.broadcast_to(normal, (n, 3))) < 0
    F[flip] = F[flip][:, ::-1]
    return V, F


def ceiling_triangles(centers, sizes, rng, y_down=True):
    """Small equilateral triangles in horizontal planes, facing -y (down) so they light the floor."""
    return facing_triangles(centers, sizes, rng, [1.0, 0, 0], [0, 0, 1.0], [0, -1.0 if y_down else 1.0, 0])


def mesh(name, V, F, bsdf, emitter=None, flip_normals=False):
    """An in-memory Mitsuba mesh (no file on disk) with the given BSDF and optional emitter dict;
    with ``flip_normals`` its normals (and so its emission) point against the winding."""
    props = mi.Properties()
    if flip_normals:
        props["flip_normals"] = True
    props["bsdf"] = mi.load_dict(bsdf)
    if emitter is not None:
        props["emitter"] = mi.load_dict(emitter)
    m = mi.Mesh(name, len(V), len(F), props=props)
    p = mi.traverse(m)
    p["vertex_positions"] = mi.Float(np.ascontiguousarray(V, np.float32).ravel())
    p["faces"] = mi.UInt32(np.ascontiguousarray(F, np.uint32).ravel())
    p.update()
    return m


def diffuse(rgb):
    return {"type": "diffuse", "reflectance": {"type": "rgb", "value": list(map(float, rgb))}}


def area_emitter(rgb):
    return {"type": "area", "radiance": {"type": "rgb", "value": list(map(float, rgb))}}


def camera(origin, target, fov, res, up=(0, 1, 0)):
    w, h = res
    return {
        "type": "perspective", "fov": float(fov), "fov_axis": "x",
        "to_world": mi.ScalarTransform4f().look_at(origin=list(origin), target=list(target), up=list(up)),
        "film": {"type": "hdrfilm", "width": int(w), "height": int(h),
                 "rfilter": {"type": "box"}, "pixel_format": "rgb"},
        "sampler": {"type": "independent", "sample_count": 1},
    }


#: Outward facade normals (x-, x+, z-, z+) of a box and the facade plane's in-plane axes (u, v).
FACADES = [([-1.0, 0, 0], [0, 1.0, 0], [0, 0, 1.0]), ([1.0, 0, 0], [0, 1.0, 0], [0, 0, 1.0]),
           ([0, 0, -1.0], [1.0, 0, 0], [0, 1.0, 0]), ([0, 0, 1.0], [1.0, 0, 0], [0, 1.0, 0])]


def facade_windows(lo, hi, rng, floor: float, column: float, lit=(0.35, 0.75), size=(0.5, 0.8)):
    """Lit windows on all four facades of the buildings (boxes ``lo``, ``hi``): a slot grid of
    ``floor`` x ``column`` per facade (rows from 1.5 up), of which a random share (``lit``, drawn per
    building) is lit. Returns window centres 2 cm in front of the facade, their (u, v, normal)
    frames for ``facing_triangles`` and their sizes (uniform in ``size``)."""
    centers, facing = [], []
    for a, b in zip(lo, hi):
        share = rng.uniform(*lit)
        floors = np.arange(1.5, b[1] - 1.0, floor)
        for normal, u, v in FACADES:
            k = int(np.nonzero(normal)[0][0])
            along = 2 if k == 0 else 0
            w = b[along] - a[along]
            cols = a[along] + (w - column * np.floor(w / column)) / 2 + column * (np.arange(int(w / column)) + 0.5)
            fy, fc = np.meshgrid(floors, cols, indexing="ij")
            keep = rng.uniform(size=fy.shape) < share
            c = np.zeros((int(keep.sum()), 3))
            c[:, 1], c[:, along] = fy[keep], fc[keep]
            c[:, k] = (b[k] if normal[k] > 0 else a[k]) + 0.02 * normal[k]
            centers.append(c)
            facing.append(np.repeat([[u, v, normal]], len(c), axis=0))
    facing = np.concatenate(facing)
    centers = np.concatenate(centers)
    return centers, (facing[:, 0], facing[:, 1], facing[:, 2]), rng.uniform(*size, len(centers))


def quads(centers, half, u, v, normal):
    """Rectangles of half sizes ``half`` (n, 2) along (``u``, ``v``) around ``centers``, two triangles
    each, wound so that their geometric normal points along ``normal`` (one-sided emission).
    ``u``, ``v``, ``normal``: (3,) or (n, 3)."""
    n = len(centers)
    half = np.broadcast_to(np.asarray(half, np.float64), (n, 2))
    u, v, normal = (np.broadcast_to(np.asarray(a, np.float64), (n, 3)) for a in (u, v, normal))
    corner = np.array([[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]])
    V = (centers[:, None, :] + (corner[None, :, :1] * half[:, None, :1]) * u[:, None, :]
         + (corner[None, :, 1:] * half[:, None, 1:]) * v[:, None, :])
    F = np.array([[0, 1, 2], [0, 2, 3]])[None] + 4 * np.arange(n)[:, None, None]
    flip = np.einsum("ij,ij->i", np.cross(u, v), normal) < 0
    F[flip] = F[flip][:, :, ::-1]
    return V.reshape(-1, 3), F.reshape(-1, 3)


def shell(lo, hi, t=0.2):
    """Boxes (lo, hi) of the six slabs (thickness ``t``) that close the box [lo, hi] from outside, in
    the order x-, x+, floor, ceiling, z-, z+: a room (``boxes(*shell(...))``)."""
    lo, hi = np.asarray(lo, np.float64), np.asarray(hi, np.float64)
    a, b = [], []
    for k in range(3):
        for outer in (lo[k] - t, hi[k]):
            sa, sb = lo - t, hi + t
            sa[k], sb[k] = outer, outer + t
            a.append(sa)
            b.append(sb)
    return np.array(a), np.array(b)


def wall(axis, at, span, height, openings=(), t=0.2):
    """Boxes (lo, hi) of a wall of thickness ``t`` centred on the plane ``axis`` (0: x, 2: z) =
    ``at``, from ``span[0]`` to ``span[1]`` along the other horizontal axis, with rectangular
    ``openings`` (a, b, y0, y1): doors (y0 = 0) and windows, non-overlapping."""
    along = 2 - axis
    lo, hi = [], []

    def piece(a, b, y0, y1):
        if b - a > 1e-6 and y1 - y0 > 1e-6:
            p, q = np.zeros(3), np.zeros(3)
            p[axis], q[axis], p[along], q[along], p[1], q[1] = at - t / 2, at + t / 2, a, b, y0, y1
            lo.append(p)
            hi.append(q)

    x = span[0]
    for a, b, y0, y1 in sorted(openings):
        piece(x, a, 0.0, height)
        piece(a, b, 0.0, y0)
        piece(a, b, y1, height)
        x = b
    piece(x, span[1], 0.0, height)
    return np.array(lo), np.array(hi)


def emissive_meshes(prefix, V, F, group, radiance):
    """One emissive mesh per group label of ``group`` (one per face of F), because one mesh has one
    emitter radiance: ``radiance[g]`` (rgb). Returns {name: mi.Mesh} for a scene dict."""
    shapes = {}
    for g in np.unique(group):
        used, inv = np.unique(F[group == g], return_inverse=True)
        name = f"{prefix}_{g}"
        shapes[name] = mesh(name, V[used], inv.reshape(-1, 3), diffuse([0, 0, 0]), area_emitter(radiance[g]))
    return shapes


def point(position, rgb):
    return {"type": "point", "position": list(map(float, position)),
            "intensity": {"type": "rgb", "value": list(map(float, rgb))}}
