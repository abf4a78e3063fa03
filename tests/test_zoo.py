"""The scene zoo (``slc.scenes.zoo``): every kind builds for two seeds, deterministically, with
lights of positive finite emission; ``zoo-<kind>-<seed>`` resolves wherever a built-in name does;
a couple of zoo scenes render to a finite, non-black image."""
import gc

import numpy as np
import pytest

from slc import cli, scenes, session
from slc.backend import mi
from slc.errors import InputError
from slc.lights import LightSet
from slc.scenes import zoo

REQUIRED = ["windows", "lamps", "office", "strings", "garage", "warehouse", "stadium", "signs", "mixed",
            "glossy", "dark", "scale"]
SEEDS = {kind: (0, 1) for kind in REQUIRED} | {"scale": (0, 4)}   # scale: both 10^3 lights (10^(3 + seed % 4))


def fingerprint(d):
    """Everything of a scene dict that makes the scene: mesh vertices, faces and emitter radiance,
    and the other entries (camera, spot and point lights) with transforms as matrices."""
    def plain(v):
        if isinstance(v, mi.Mesh):
            p = mi.traverse(v)
            em = v.emitter()
            return ("mesh", np.array(p["vertex_positions"]).tobytes(), np.array(p["faces"]).tobytes(),
                    None if em is None else np.array(mi.traverse(em)["radiance.value"]).tobytes())
        if isinstance(v, mi.ScalarTransform4f):
            return np.array(v.matrix).tobytes()
        if isinstance(v, dict):
            return {k: plain(x) for k, x in v.items()}
        return v
    return plain(d)


def loaded(name):
    """Not cached: Dr.Jit's virtual calls span every live emitter, shape and BSDF, so scenes kept
    alive would slow the renders below (conftest.py)."""
    sc = mi.load_dict(zoo.scene(name, (16, 9)))
    return sc, LightSet(sc)


def test_kinds_and_names():
    assert set(REQUIRED) <= set(zoo.KINDS) and len(zoo.KINDS) >= 12
    names = zoo.names()
    assert len(names) == 2 * len(zoo.KINDS) and len(set(names)) == len(names)
    assert all(scenes.is_builtin(n) and zoo.parse(n)[0] in zoo.KINDS for n in names)
    assert zoo.names((5,)) == [f"zoo-{k}-5" for k in zoo.KINDS]


@pytest.mark.parametrize("kind", REQUIRED)
def test_kind_is_deterministic_and_seeded(kind):
    a, b = SEEDS[kind]
    first = fingerprint(zoo.scene(f"zoo-{kind}-{a}", (16, 9)))
    assert first == fingerprint(zoo.scene(f"zoo-{kind}-{a}", (16, 9))), "same seed, same scene"
    assert first != fingerprint(zoo.scene(f"zoo-{kind}-{b}", (16, 9))), "another seed, another scene"


@pytest.mark.parametrize("kind", REQUIRED)
def test_kind_loads_with_lights_of_positive_finite_emission(kind):
    for seed in SEEDS[kind]:
        sc, L = loaded(f"zoo-{kind}-{seed}")
        assert L.num_lights > 0 and not L.infinite and L.num_dropped == 0
        assert np.all(np.isfinite(L.np_radiance)) and np.all(L.np_radiance >= 0)
        assert np.all(np.isfinite(L.np_intensity)) and np.all(L.np_intensity > 0)
        film = sc.sensors()[0].film().crop_size()
        assert tuple(film) == (16, 9)


def test_scale_light_count_follows_the_seed():
    assert loaded("zoo-scale-4")[1].num_lights == 1000
    assert zoo.KINDS["scale"].options(3) == {"count": 10 ** 6}   # built in benchmarks/zoo_costs.py, not here
    sc, L = loaded("zoo-scale-0")
    assert L.num_lights == 1000
    extent = L.np_center.max(axis=0) - L.np_center.min(axis=0)
    assert extent[0] > 70 and extent[2] > 70, "lights spread over a large floor plan"


@pytest.mark.parametrize("name", ["zoo-scale-4", "zoo-strings-0"])  # tilted bulbs: every component counts
def test_light_arrays_are_numpys_own_expressions(name):
    """LightSet spells its cross products, dots and norms out per component (several times faster
    at 10^6 lights): on a zoo scene its per-light arrays are np.cross's, np.linalg.norm's and
    mean's bit for bit."""
    _, L = loaded(name)
    P = np.stack([L.np_p0, L.np_p1, L.np_p2], axis=1)
    cross = np.cross(P[:, 1] - P[:, 0], P[:, 2] - P[:, 0])
    length = np.linalg.norm(cross, axis=1)
    c = P.mean(axis=1)
    assert np.array_equal(L.np_area, 0.5 * length) and np.array_equal(L.np_center, c)
    assert np.array_equal(L.np_radius, np.linalg.norm(P - c[:, None], axis=2).max(axis=1) * (1 + 1e-6))
    assert np.array_equal(L.np_normal, cross * (1 / length)[:, None])
    assert np.array_equal(L.np_shading_axis, L.np_normal / np.linalg.norm(L.np_normal, axis=1, keepdims=True))
    assert not L.has_shading_normals and np.all(L.np_shading_spread == 0)


def test_garage_has_hundreds_of_spots_as_data():
    """The garage's spot and point lights are all evaluated as data (none on Mitsuba's methods)."""
    for seed in (0, 1):
        _, L = loaded(f"zoo-garage-{seed}")
        s = L.summary()
        assert 200 <= s["spot_lights"] <= 600 and 3 <= s["point_lights"] <= 8
        assert s["lights"] == s["spot_lights"] + s["point_lights"] and not L.has_emitter_lights


def test_default_resolution():
    sc = scenes.load("zoo-dark-2")
    assert tuple(sc.sensors()[0].film().crop_size()) == zoo.DEFAULT_RES == (160, 90)


@pytest.mark.parametrize("name, message", [
    ("zoo-nokind-1", "no zoo scene kind 'nokind'"),
    ("zoo-office-x", "bad seed 'x'"),
    ("zoo-office--1", "bad seed '-1'"),
    ("zoo-office-03", "bad seed '03'"),
    ("zoo-office", "expected zoo-<kind>-<seed>"),
    ("zoo-ofice-2", "did you mean zoo-office-2?"),
])
def test_bad_names(name, message):
    assert not scenes.is_builtin(name)
    with pytest.raises(InputError, match=message.replace("?", r"\?")):
        zoo.parse(name)
    with pytest.raises(InputError, match=message.replace("?", r"\?")):
        scenes.load(name)


def test_good_name_parses():
    assert zoo.parse("zoo-office-3") == ("office", 3) and scenes.is_builtin("zoo-office-3")


def test_cli_rejects_a_bad_zoo_name(tmp_path, capfd):
    out = tmp_path / "x.exr"
    with pytest.raises(SystemExit) as e:
        cli.main(["render", "zoo-office-x", "--spp", "1", "--out", str(out)])
    assert e.value.code == 2
    err = capfd.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "bad seed 'x'" in err[0] and not out.exists()


def test_unknown_name_message_lists_the_zoo():
    with pytest.raises(InputError, match=r"zoo-<kind>-<seed> \(kinds: windows"):
        scenes.load("no-such-scene")


@pytest.mark.parametrize("name", ["zoo-office-1", "zoo-garage-3"])   # triangle panels; spot and point lights
def test_small_render_is_finite_and_lit(name):
    gc.collect()
    job = session.Job(session.JobConfig(name, res=(32, 18), max_depth=3))
    acc, _ = job.render("uniform", spp=4, progress=False)
    img = acc.mean()
    assert np.all(np.isfinite(img)) and img[..., :3].mean() > 1e-3 and acc.nonfinite == 0


def test_slc_scenes_lists_the_kinds_not_the_seeds(monkeypatch, capsys):
    monkeypatch.setattr(scenes, "BUILTINS", {})   # the built-ins' light counts take a while to load
    cli.cmd_scenes(None)
    lines = [ln for ln in capsys.readouterr().out.splitlines() if ln.startswith("zoo-")]
    assert [ln.split()[0] for ln in lines] == [f"zoo-{k}-<seed>" for k in zoo.KINDS]
    assert all(len(ln.split()) > 3 for ln in lines), "each kind with a description"
