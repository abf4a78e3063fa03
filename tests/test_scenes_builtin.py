"""The built-in scenes made to be hard for culling: ``city`` (thousands of small lamps and windows over a street
grid), ``street`` (as many, spread out and widely visible: the hard case for culling) and
``dim-room`` (one 1 m^2 ceiling quad in a closed 4 x 4 m room): they load with the stated light
counts and extent, their emitters face the side they should light, and they are deterministic."""
from functools import lru_cache

import numpy as np
import pytest

from slc import scenes
from slc.backend import dr, mi
from slc.lights import LightSet
from slc.scenes import builtin, city, street


@lru_cache(maxsize=None)
def loaded(name):
    sc = scenes.load(name, (16, 16))
    return sc, LightSet(sc)


def geometry(scene_dict):
    """(name, vertices, faces) of every mesh of a scene dict: what determinism compares."""
    out = []
    for k in sorted(scene_dict):
        if isinstance(scene_dict[k], mi.Mesh):
            p = mi.traverse(scene_dict[k])
            out.append((k, np.array(p["vertex_positions"]), np.array(p["faces"])))
    return out


def cast(scene, origins, directions):
    """Closest-hit distances (inf on a miss) of rays from ``origins`` along ``directions``."""
    o, d = (mi.Point3f(*map(mi.Float, a.T.astype(np.float32))) for a in (origins, directions))
    si = scene.ray_intersect(mi.Ray3f(o, mi.Vector3f(d)))
    return np.array(dr.select(si.is_valid(), si.t, dr.inf))


def light_names(scene, lights):
    """Mesh id per light, in LightSet order (``np_emitter``: the scene emitter each light comes from;
    a LightSet orders its lights by content, not by the scene's emitter order)."""
    ids = []
    for em in scene.emitters():
        sh = next((s for s in scene.shapes() if s.emitter() is not None and s.emitter().ptr == em.ptr), None)
        ids.append(sh.id() if sh is not None else "")
    return np.array(ids)[lights.np_emitter]


def test_city_extent_and_light_count():
    sc, L = loaded("city")
    assert 5000 <= L.num_lights <= 10000
    assert L.num_dropped == 0 and not L.infinite
    lo, hi = L.np_center.min(axis=0), L.np_center.max(axis=0)
    assert hi[0] - lo[0] >= 100 and hi[2] - lo[2] >= 100, "lights spread over at least 100 x 100 units"
    names = light_names(sc, L)
    lamps, windows = np.char.startswith(names, "lamps"), np.char.startswith(names, "windows")
    assert lamps.sum() == 480 and 6000 < windows.sum() < 8000 and (lamps | windows).all()
    # varied colours and powers
    assert len(np.unique(np.round(L.np_radiance, 4), axis=0)) >= 10


def test_city_lamps_face_down_and_windows_face_out():
    """A lamp lights the street below it; a window sits 2 cm in front of a facade and faces away
    from it: a ray from its centre back along -n hits the wall at once, one along +n runs free."""
    sc, L = loaded("city")
    names = light_names(sc, L)
    lamps, windows = np.char.startswith(names, "lamps"), np.char.startswith(names, "windows")
    np.testing.assert_allclose(L.np_normal[lamps], np.tile([0, -1, 0], (lamps.sum(), 1)), atol=1e-5)
    n, c = L.np_normal[windows], L.np_center[windows]
    assert np.abs(n[:, 1]).max() < 1e-5
    back = cast(sc, c - 1e-3 * n, -n)
    assert np.all(back < 0.03), "every window is on a wall, emitting away from it"
    # lamps: nothing between the lamp and the street below; windows: at least a 1-unit alley in front
    assert np.all(cast(sc, L.np_center[lamps] - [0, 1e-3, 0], np.tile([0, -1.0, 0], (lamps.sum(), 1))) > 4.9)
    assert np.all(cast(sc, c + 1e-3 * n, n) > 0.9)


def camera_hits(scene, w=32, h=18):
    """Fraction of the camera's pixel-centre rays that hit geometry."""
    idx = np.arange(w * h)
    pos = mi.Point2f(mi.Float(((idx % w) + 0.5) / w), mi.Float(((idx // w) + 0.5) / h))
    ray, _ = scene.sensors()[0].sample_ray(0.0, 0.5, pos, mi.Point2f(0.5))
    return float(np.mean(np.array(scene.ray_intersect(ray).is_valid())))


@pytest.mark.parametrize("name", ["city", "street"])
def test_camera_looks_down_a_lit_street(name):
    """Most of the view is street and facades (not night sky), and the street is lit."""
    sc = scenes.load(name, (32, 18))
    assert camera_hits(sc) > 0.6
    img = np.array(mi.render(sc, integrator=mi.load_dict({"type": "path", "max_depth": 2, "hide_emitters": True}),
                             spp=16, seed=0))
    assert img[9:].mean() > 0.01, "the lower half (the street) is lit"


def test_city_deterministic():
    a, b, c = geometry(city.scene((8, 8))), geometry(city.scene((8, 8))), geometry(city.scene((8, 8), seed=12))
    assert [x[0] for x in a] == [x[0] for x in b]
    assert all(np.array_equal(x[1], y[1]) and np.array_equal(x[2], y[2]) for x, y in zip(a, b))
    assert not all(len(x[1]) == len(y[1]) and np.array_equal(x[1], y[1]) for x, y in zip(a, c))


def test_dim_room_one_quad_facing_down():
    sc, L = loaded("dim-room")
    assert L.num_lights == 2 and L.np_area.sum() == pytest.approx(1.0, rel=1e-6)
    np.testing.assert_allclose(L.np_normal, [[0, -1, 0], [0, -1, 0]], atol=1e-6)
    np.testing.assert_allclose(L.np_radiance, 5.0)
    assert L.np_center[:, 1].min() > 2.9, "on the ceiling"


def test_dim_room_closed_and_dim():
    """Rays from inside in every direction hit a wall within the room's diagonal (closed), and
    the image is as dark as the dim room it models (mean 0.01-0.03 at max depth 5, emitters hidden)."""
    sc, _ = loaded("dim-room")
    d = np.random.default_rng(0).normal(size=(2000, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    assert np.all(cast(sc, np.tile([1.0, 1.5, 1.0], (len(d), 1)), d) < np.sqrt(4 ** 2 + 4 ** 2 + 3 ** 2))
    sc = scenes.load("dim-room", (32, 24))
    assert camera_hits(sc, 32, 24) == 1.0
    img = np.array(mi.render(sc, integrator=mi.load_dict({"type": "path", "max_depth": 5, "hide_emitters": True}),
                             spp=64, seed=0))
    assert 0.01 < img.mean() < 0.03


def test_dim_room_deterministic():
    a, b = geometry(builtin.dim_room((8, 8))), geometry(builtin.dim_room((8, 8)))
    assert all(x[0] == y[0] and np.array_equal(x[1], y[1]) and np.array_equal(x[2], y[2]) for x, y in zip(a, b))


def kinds(scene, lights):
    """Per light, the kind of light (the mesh name's prefix: lamps, bulbs, signs, windows)."""
    return np.array([n.split("_")[0] for n in light_names(scene, lights)])


def visible(scene, lights, p):
    """Per light, whether point ``p`` is on its emitting side and sees its centre unoccluded."""
    d = lights.np_center - p
    dist = np.linalg.norm(d, axis=1)
    d /= dist[:, None]
    facing = np.einsum("ij,ij->i", lights.np_normal, -d) > 0
    return facing & (cast(scene, np.tile(p, (len(d), 1)), d) > dist - 1e-2)


def test_street_extent_and_light_count():
    sc, L = loaded("street")
    assert 8000 <= L.num_lights <= 9500
    assert L.num_dropped == 0 and not L.infinite
    lo, hi = L.np_center.min(axis=0), L.np_center.max(axis=0)
    assert hi[0] - lo[0] >= 100 and hi[2] - lo[2] >= 100, "lights spread over at least 100 x 100 units"
    k = kinds(sc, L)
    count = {name: int((k == name).sum()) for name in ("lamps", "bulbs", "signs", "windows")}
    assert sum(count.values()) == L.num_lights
    assert count["lamps"] % 5 == 0 and count["lamps"] >= 500, "five triangles per lamp head"
    assert count["bulbs"] % 3 == 0 and count["bulbs"] >= 2000, "three triangles per bulb"
    assert count["signs"] > 100 and 3000 < count["windows"] < 6000
    assert len(np.unique(np.round(L.np_radiance, 4), axis=0)) >= 10
    power = L.np_area * L.np_radiance.mean(axis=1)
    means = [power[k == name].mean() for name in count]
    assert max(means) / min(means) < 10, "powers of similar magnitude"


def test_street_lights_face_as_intended():
    """Lamp heads: one triangle facing down per head, four facing sideways; bulbs face down or
    along the avenue (+-x); signs face the avenue (z = 0); windows are vertical. Lamp, sign and
    window lights sit 2 cm in front of a surface (a ray back along -n hits it at once) and emit
    into free space (one along +n runs at least 0.4 units); nothing is under a down-facing lamp."""
    sc, L = loaded("street")
    k, n, c = kinds(sc, L), L.np_normal, L.np_center
    lamp_down = (k == "lamps") & (n[:, 1] < -0.999)
    assert 5 * lamp_down.sum() == (k == "lamps").sum()
    np.testing.assert_allclose(np.abs(n[(k == "lamps") & ~lamp_down][:, 1]), 0, atol=1e-5)
    bulbs = n[k == "bulbs"]
    assert np.all((bulbs[:, 1] < -0.999) | (np.abs(bulbs[:, 0]) > 0.999))
    assert np.all(n[k == "signs"][:, 2] * c[k == "signs"][:, 2] < 0), "signs face the avenue"
    assert np.abs(n[k == "windows"][:, 1]).max() < 1e-5
    on_surface = np.isin(k, ["lamps", "signs", "windows"])
    assert np.all(cast(sc, c[on_surface] - 1e-3 * n[on_surface], -n[on_surface]) < 0.03)
    assert np.all(cast(sc, c[on_surface] + 1e-3 * n[on_surface], n[on_surface]) > 0.4)
    down = np.tile([0, -1.0, 0], (lamp_down.sum(), 1))
    assert np.all(cast(sc, c[lamp_down] - [0, 1e-3, 0], down) > street.LAMP_HEIGHT - 0.2)


def test_street_sees_many_more_lights_than_city():
    """What makes ``street`` hard for culling: from a point on its avenue a fifth of all lights is
    in view, more than twice the share seen from a point in the middle of one of ``city``'s streets."""
    sc, L = loaded("street")
    share = visible(sc, L, np.array([street.LENGTH / 2, 1.7, -3.0])).mean()
    csc, CL = loaded("city")
    city_share = visible(csc, CL, np.array([2.5 * city.PERIOD, 1.7, 2 * city.PERIOD])).mean()
    assert share > 0.2 and share > 2 * city_share


def test_street_deterministic():
    a, b, c = (geometry(street.scene((8, 8), seed=s)) for s in (13, 13, 14))
    assert [x[0] for x in a] == [x[0] for x in b]
    assert all(np.array_equal(x[1], y[1]) and np.array_equal(x[2], y[2]) for x, y in zip(a, b))
    assert not all(len(x[1]) == len(y[1]) and np.array_equal(x[1], y[1]) for x, y in zip(a, c))


@pytest.mark.parametrize("name", ["city", "street", "dim-room"])
def test_listed(name):
    assert name in scenes.BUILTINS
