"""``--denoise``: the guides come from the same samples as the image, the noisy image is unchanged,
OIDN's output is closer to a reference than the noisy input, and pyoidn is needed only then."""
import json
import subprocess
import sys

import numpy as np
import pytest

from slc import cli, fileio, integrators, metrics, oidn, render# noqa: F401 - integrators registers slc_path_aov
from slc.backend import mi
from slc import session

BASE = ["tiny", "--res", "16x16", "--max-depth", "3", "--quiet"]


def slc(command, *argv):
    try:
        return cli.main([command, *map(str, argv)]) or 0
    except SystemExit as e:
        return e.code


def test_aovs_are_first_hit_albedo_and_normal_of_the_same_samples():
    """One pass, box filter, one sample per pixel: each pixel's albedo is one of tiny's diffuse
    colours (lights are black) and its normal has unit length (both 0 on a miss); the radiance is
    slc_path's, bit for bit."""
    scene = session.Job(session.JobConfig("tiny", res=(16, 16), max_depth=3)).scene
    imgs = {}
    for kind in ("slc_path", "slc_path_aov"):
        integ = mi.load_dict({"type": kind, "max_depth": 3, "light_sampler": "power"})
        integ.prepare(scene)
        imgs[kind] = render.render_pass(scene, integ, 0, 5, 1)
    aov = imgs["slc_path_aov"]
    assert aov.shape[-1] == 9 and np.array_equal(aov[..., :3], imgs["slc_path"])
    albedo = aov[..., 3:6].reshape(-1, 3)
    colours = np.array([[0.6, 0.6, 0.6], [0.7, 0.4, 0.2], [0.0, 0.0, 0.0]])
    nearest = np.abs(albedo[:, None, :] - colours[None]).max(-1).min(-1)
    assert nearest.max() < 1e-6
    assert {0, 1} <= set(np.abs(albedo[:, None, :] - colours[None]).max(-1).argmin(-1))  # both seen
    norm = np.linalg.norm(aov[..., 6:9], axis=-1)  # 1 at a hit, 0 where the ray leaves the open box
    assert np.all((np.abs(norm - 1) < 1e-5) | (norm == 0)) and np.mean(norm > 0) > 0.5


def test_denoised_render_beside_the_unchanged_noisy_one(tmp_path):
    """The noisy EXR with --denoise is bit-identical to one without; the denoised one is closer to a
    256-spp reference than the 4-spp noisy image."""
    assert slc("render", *BASE, "--sampler", "power", "--spp", 4, "--out", tmp_path / "d.exr", "--denoise") == 0
    assert slc("render", *BASE, "--sampler", "power", "--spp", 4, "--out", tmp_path / "n.exr") == 0
    assert slc("render", *BASE, "--sampler", "power", "--spp", 256, "--seed", 9, "--out", tmp_path / "r.exr") == 0
    noisy = fileio.read_exr(str(tmp_path / "d.exr"))
    assert np.array_equal(noisy, fileio.read_exr(str(tmp_path / "n.exr")))
    assert (tmp_path / "d-denoised.png").is_file()
    stats = json.loads((tmp_path / "d.json").read_text())
    assert stats["denoised"] == str(tmp_path / "d-denoised.exr")
    ref, den = fileio.read_exr(str(tmp_path / "r.exr")), fileio.read_exr(stats["denoised"])
    assert metrics.rmse(den, ref) < metrics.rmse(noisy, ref)


def test_denoise_uses_the_guides():
    """OIDN reads channels 3-8 as albedo and normal: other guides give another image."""
    rng = np.random.default_rng(0)
    img = rng.uniform(0, 1, (16, 16, 9)).astype(np.float32)
    other = img.copy()
    other[..., 3:6] = 1.0 - other[..., 3:6]
    assert not np.allclose(oidn.denoise(img), oidn.denoise(other))


def test_compare_reports_denoised_rmse(tmp_path):
    out = tmp_path / "cmp"
    assert slc("compare", *BASE, "--samplers", "uniform,power", "--time", "0.3", "--reference-spp", 16,
               "--denoise", "--out", out) == 0
    results = json.loads((out / "compare.json").read_text())["results"]
    assert [r["sampler"] for r in results] == ["uniform", "power"]
    ref = fileio.read_exr(str(out / "reference.exr"))
    for r in results:
        den = fileio.read_exr(str(out / f"{r['sampler']}-denoised.exr"))
        assert r["rmse_denoised"] == pytest.approx(metrics.rmse(den, ref), rel=1e-5)


def test_without_pyoidn_denoise_is_one_line_and_plain_render_works(tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "pyoidn", None)  # import pyoidn now raises ImportError
    capsys.readouterr()
    assert slc("render", *BASE, "--spp", 2, "--out", tmp_path / "a.exr", "--denoise") == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("slc: --denoise needs Intel Open Image Denoise"), err
    assert list(tmp_path.iterdir()) == []
    assert slc("render", *BASE, "--spp", 2, "--out", tmp_path / "a.exr") == 0


def test_plain_render_never_imports_pyoidn(tmp_path):
    code = ("import sys; from slc import cli; cli.main(['render', 'tiny', '--res', '8x8', '--spp', '1', '--quiet', "
            f"'--out', {str(tmp_path / 'a.exr')!r}]); assert 'pyoidn' not in sys.modules, 'imported'")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
