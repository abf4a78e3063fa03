"""Checkpoint and resume: a resumed render is bit-identical to an uninterrupted one with the same
seeds and equal in expectation to uninterrupted runs; a checkpoint of another render is refused."""
import json

import numpy as np
import pytest

from stattest import assert_unbiased, block_means

from slc import cli, fileio

BASE = ["--res", "8x8", "--max-depth", "2", "--quiet"]


def slc(*argv):
    """``slc render ...`` in this process -> exit code (0 on success)."""
    try:
        return cli.main(["render", *map(str, argv)]) or 0
    except SystemExit as e:
        return e.code


def render(out, *argv):
    assert slc("tiny", *BASE, "--out", out, *argv) == 0
    return fileio.read_exr(str(out))


@pytest.mark.parametrize("sampler", ["power", "slc"])
def test_resume_is_bit_identical(tmp_path, sampler):
    """5 passes, then a resume to 12, equals 12 passes in one go: image, sum and counts."""
    whole = render(tmp_path / "whole.exr", "--sampler", sampler, "--spp", 12, "--seed", 3)
    part = render(tmp_path / "part.exr", "--sampler", sampler, "--spp", 5, "--seed", 3, "--checkpoint-every", 2)
    with np.load(tmp_path / "part.ckpt.npz") as z:
        assert int(z["passes"]) == 5 and int(z["spp"]) == 5
    resumed = render(tmp_path / "part.exr", "--sampler", sampler, "--spp", 12, "--seed", 3, "--resume")
    assert not np.array_equal(part, whole)  # the resume did add passes
    assert np.array_equal(resumed, whole)
    with np.load(tmp_path / "whole.ckpt.npz") as a, np.load(tmp_path / "part.ckpt.npz") as b:
        for key in ("total", "good", "passes", "spp", "pass_seeds", "pass_means", "fingerprint"):
            assert np.array_equal(a[key], b[key]), key
    stats = json.loads((tmp_path / "part.json").read_text())
    assert stats["spp"] == 12 and stats["passes"] == 12 and stats["interrupted_by"] is None


def test_resume_past_the_target_keeps_every_pass(tmp_path):
    """Resuming with a smaller --spp renders nothing more and throws nothing away."""
    first = render(tmp_path / "a.exr", "--spp", 6)
    again = render(tmp_path / "a.exr", "--spp", 2, "--resume")
    assert np.array_equal(first, again)
    assert json.loads((tmp_path / "a.json").read_text())["spp"] == 6


def test_pass_means_and_their_swing(tmp_path):
    """Each pass's image mean is recorded (their mean is the image's mean: every pixel is kept) and
    the JSON's pass_mean_rel_std is their relative standard deviation."""
    img = render(tmp_path / "m.exr", "--sampler", "slc", "--spp", 7)
    with np.load(tmp_path / "m.ckpt.npz") as z:
        means = z["pass_means"]
    assert len(means) == 7 and len(set(means)) == 7
    assert np.isclose(means.mean(), img.astype(np.float64).mean(), rtol=1e-6)
    stats = json.loads((tmp_path / "m.json").read_text())
    assert np.isclose(stats["pass_mean_rel_std"], means.std(ddof=1) / means.mean(), rtol=1e-12)


def test_resume_equals_uninterrupted_in_expectation(tmp_path):
    """Runs of 2 + 2 resumed passes against runs of 4 passes with other seeds, 4x4 pixel blocks."""
    runs, resumed, whole = 40, [], []  # 20 runs: the normal quantile under-covers the t of an estimated SE
    for s in range(runs):
        out = tmp_path / f"r{s}.exr"
        render(out, "--sampler", "slc", "--spp", 2, "--seed", s)
        resumed.append(render(out, "--sampler", "slc", "--spp", 4, "--seed", s, "--resume"))
        whole.append(render(tmp_path / f"w{s}.exr", "--sampler", "slc", "--spp", 4, "--seed", 1000 + s))
    w = block_means(whole, 4)
    assert_unbiased(block_means(resumed, 4), w.mean(0), exact_se=w.std(0, ddof=1) / np.sqrt(runs),
                    what="resumed render")


# Each changes one parameter of the checkpointed render (tiny, default sampler, BASE, seed 0, defaults);
# later options win, so "--res 16x8" overrides BASE's.
MISMATCH = [
    ("scene", "room-5k", []),
    ("sampler", "tiny", ["--sampler", "uniform"]),
    ("width", "tiny", ["--res", "16x8"]),
    ("height", "tiny", ["--res", "8x16"]),
    ("max_depth", "tiny", ["--max-depth", "3"]),
    ("rr_depth", "tiny", ["--rr-depth", "2"]),
    ("hide_emitters", "tiny", ["--hide-emitters"]),
    ("spp_per_pass", "tiny", ["--spp-per-pass", "2"]),
    ("k", "tiny", ["--k", "3"]),
    ("tolerance", "tiny", ["--tolerance", "0.01"]),
    ("xi", "tiny", ["--xi", "independent"]),
    ("sets", "tiny", ["--sets", "4"]),
    ("target_survivors", "tiny", ["--target-survivors", "2"]),
    ("culling", "tiny", ["--culling", "naive"]),
    ("reservoir", "tiny", ["--reservoir", "weighted"]),
    ("leaf_size", "tiny", ["--leaf-size", "2"]),
    ("exposure", "tiny", ["--exposure", "2"]),
    ("seed", "tiny", ["--seed", "1"]),
    ("denoise", "tiny", ["--denoise"]),
]


@pytest.fixture(scope="module")
def checkpointed(tmp_path_factory):
    d = tmp_path_factory.mktemp("ckpt")
    render(d / "img.exr", "--spp", 3)
    return d


def snapshot(d):
    return {p.name: p.read_bytes() for p in d.iterdir()}


@pytest.mark.parametrize("param, scene, extra", MISMATCH, ids=[m[0] for m in MISMATCH])
def test_other_parameters_refused(checkpointed, capsys, param, scene, extra):
    before = snapshot(checkpointed)
    capsys.readouterr()
    code = slc(scene, *BASE, *extra, "--out", checkpointed / "img.exr", "--resume")
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1, err
    assert err[0].startswith("slc: checkpoint ") and f"{param} is " in err[0], err[0]
    assert err[0].count(" there but ") == 1  # names only the parameter that differs
    assert snapshot(checkpointed) == before


def test_changed_scene_file_refused(tmp_path, capsys):
    """A scene file is known by its content: editing it invalidates the checkpoint."""
    src = "mtllib l.mtl\nv -1 0 -1\nv -1 0 1\nv 1 0 1\nv 0 1 0\nv 0.2 1 0\nv 0 1 0.2\nusemtl f\nf 1 2 3\nusemtl l\nf 4 6 5\n"
    (tmp_path / "l.mtl").write_text("newmtl f\nKd 0.5 0.5 0.5\nnewmtl l\nKd 0 0 0\nKe 4 4 4\n")
    scene = tmp_path / "s.obj"
    scene.write_text(src)
    args = [scene, *BASE, "--spp", 2, "--out", tmp_path / "s.exr"]
    assert slc(*args) == 0
    assert slc(*args, "--resume", "--spp", 3) == 0  # unchanged file: resumes
    scene.write_text(src.replace("v 1 0 1", "v 1 0 2"))
    capsys.readouterr()
    assert slc(*args, "--resume", "--spp", 4) == 2
    assert "scene is 'file s.obj (sha256" in capsys.readouterr().err


@pytest.mark.parametrize("tamper, words", [
    (lambda d: d.update(version=np.array(99)), "format version 99"),
    (lambda d: d.update(total=d["total"][:4]), "corrupt"),
    (lambda d: d.update(total=d["total"] * np.nan), "corrupt"),
    (lambda d: d.update(pass_seeds=d["pass_seeds"] + 1), "other pass seeds"),
    (lambda d: d.pop("good"), "cannot read checkpoint"),
], ids=["version", "shape", "nan-sum", "seeds", "missing-array"])
def test_damaged_checkpoint_refused(checkpointed, tmp_path, capsys, tamper, words):
    with np.load(checkpointed / "img.ckpt.npz") as z:
        d = {k: z[k] for k in z.files}
    tamper(d)
    np.savez(tmp_path / "bad.npz", **d)
    capsys.readouterr()
    assert slc("tiny", *BASE, "--out", tmp_path / "x.exr", "--checkpoint", tmp_path / "bad.npz", "--resume") == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and words in err[0], err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.npz"]
