"""Passes on a Dask LocalCluster: the same passes as one process (to float64 rounding), nothing lost
or counted twice when a worker dies mid-run, checkpoints shared with the single process, and an
unreachable scheduler reported in one line."""
import json
import os
import signal
import subprocess
import sys
import time

import dask
import distributed  # imported before dask.config.set below, which needs its defaults
import numpy as np
import pytest

from slc import cli, cluster, fileio
from slc import session
from ckpt_helpers import passes_in

BASE = ["tiny", "--res", "8x8", "--max-depth", "2", "--sampler", "slc", "--quiet"]  # auto may choose differently per run


def slc(*argv):
    try:
        return cli.main(["render", *map(str, argv)]) or 0
    except SystemExit as e:
        return e.code


def job(seed=3):
    return session.Job(session.JobConfig("tiny", res=(8, 8), max_depth=2, seed=seed))


@pytest.mark.parametrize("allowed_failures", [3, 0], ids=["dask-reschedules", "driver-resubmits"])
def test_lost_worker_loses_no_pass_and_counts_none_twice(allowed_failures):
    """Kill a worker that has blocks in flight: the result holds exactly the requested passes and
    equals a single-process render of the same seeds. With Dask's default the scheduler runs the
    lost blocks again; with no failure allowed they come back as KilledWorker and the driver
    submits them anew."""
    passes, killed = 24, {}
    with dask.config.set({"distributed.scheduler.allowed-failures": allowed_failures}), \
            cluster.Cluster(workers=2) as c:
        pids = c.client.run(os.getpid)

        def kill_one(acc):
            if killed:
                return
            busy = {w: keys for w, keys in c.client.processing().items() if keys}
            victim = next(iter(busy))
            os.kill(pids[victim], signal.SIGKILL)
            killed.update(worker=victim, blocks=len(busy[victim]), at=acc.passes)

        j = job()
        j.cluster = c
        acc, _ = j.render("slc", spp=passes, progress=False, block=2, on_pass=kill_one)
    assert killed["blocks"] >= 1 and killed["at"] < passes, killed  # it died with work in flight
    single, _ = job().render("slc", spp=passes, progress=False)
    assert acc.passes == acc.spp == passes and sum(acc.workers.values()) == passes
    assert len(acc.pass_means) == passes
    np.testing.assert_allclose(acc.total, single.total, rtol=1e-12, atol=0)
    assert np.array_equal(acc.good, single.good)
    np.testing.assert_allclose(acc.pass_means, single.pass_means, rtol=1e-12)


def test_cluster_checkpoint_resumes_in_one_process(tmp_path):
    """``--workers 1 --time``: the image equals a single-process render of as many passes, and a
    single-process resume of its checkpoint equals an uninterrupted single-process render."""
    out = tmp_path / "c.exr"
    assert slc(*BASE, "--workers", 1, "--time", 1, "--out", out, "--checkpoint-every", 3) == 0
    stats = json.loads((tmp_path / "c.json").read_text())
    n = stats["passes"]
    assert stats["workers"] == 1 and sum(stats["passes_per_worker"].values()) == n
    assert slc(*BASE, "--spp", n, "--out", tmp_path / "s.exr") == 0
    assert np.array_equal(fileio.read_exr(str(out)), fileio.read_exr(str(tmp_path / "s.exr")))
    assert slc(*BASE, "--spp", n + 3, "--out", out, "--resume") == 0
    assert slc(*BASE, "--spp", n + 3, "--out", tmp_path / "w.exr") == 0
    assert np.array_equal(fileio.read_exr(str(out)), fileio.read_exr(str(tmp_path / "w.exr")))
    with np.load(tmp_path / "c.ckpt.npz") as a, np.load(tmp_path / "w.ckpt.npz") as b:
        assert np.array_equal(a["pass_means"], b["pass_means"]) and len(a["pass_means"]) == n + 3


def test_unreachable_scheduler_is_one_line(tmp_path, capsys):
    capsys.readouterr()
    assert slc(*BASE, "--scheduler", "tcp://127.0.0.1:1", "--out", tmp_path / "x.exr") == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("slc: cannot reach the Dask scheduler at tcp://127.0.0.1:1"), err
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("flags", [["--workers", "0"], ["--workers", "2", "--scheduler", "tcp://x:1"]])
def test_bad_cluster_options(tmp_path, capsys, flags):
    capsys.readouterr()
    assert slc(*BASE, *flags, "--out", tmp_path / "x.exr") == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 1


def test_ctrl_c_to_the_whole_terminal_keeps_exact_passes(tmp_path):
    """SIGINT to the process group (a terminal's Ctrl-C reaches the workers too, and Mitsuba flags
    their passes as cancelled): the driver stops handing out blocks, in-flight ones finish, and the
    image equals a single-process render of as many passes."""
    out, ckpt = tmp_path / "g.exr", tmp_path / "g.ckpt.npz"
    proc = subprocess.Popen([sys.executable, "-m", "slc.cli", "render", *BASE, "--workers", "2", "--time", "120",
                             "--checkpoint-every", "1", "--out", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    deadline = time.monotonic() + 90
    while passes_in(ckpt) < 5:
        assert proc.poll() is None and time.monotonic() < deadline, proc.communicate()
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    n = json.loads((tmp_path / "g.json").read_text())["passes"]
    assert slc(*BASE, "--spp", n, "--out", tmp_path / "s.exr") == 0
    assert np.array_equal(fileio.read_exr(str(out)), fileio.read_exr(str(tmp_path / "s.exr")))


def test_running_cluster_by_address(tmp_path):
    """``--scheduler``: the passes of a cluster started elsewhere, the same image as one process."""
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=True, dashboard_address=":0",
                                  env={"SLC_THREADS": "1"}) as lc:
        assert slc(*BASE, "--scheduler", lc.scheduler_address, "--spp", 6, "--out", tmp_path / "r.exr") == 0
    stats = json.loads((tmp_path / "r.json").read_text())
    assert stats["workers"] == 1 and sum(stats["passes_per_worker"].values()) == 6
    assert slc(*BASE, "--spp", 6, "--out", tmp_path / "s.exr") == 0
    assert np.array_equal(fileio.read_exr(str(tmp_path / "r.exr")), fileio.read_exr(str(tmp_path / "s.exr")))


# --- scene files: a worker loads the file in its own process ------------------------------------

LAMPS = [(-0.6, -0.4), (0.5, -0.5), (-0.2, 0.6), (0.6, 0.3), (0.0, 0.0), (-0.7, 0.2)]


def xml_file(tmp_path):
    """Six rectangle lamps of different radiance, a point light and the file's own <sampler>; a box
    pixel filter, since Mitsuba splats a wider filter's samples with atomic adds whose order (and so
    the last float32 bit) changes from one run to the next even in one process."""
    lamps = "".join(
        f'<shape type="rectangle"><transform name="to_world"><scale value="0.1"/><rotate x="1" angle="90"/>'
        f'<translate x="{x}" y="1.5" z="{z}"/></transform><emitter type="area"><rgb name="radiance" value="{i + 1}"/>'
        f'</emitter></shape>' for i, (x, z) in enumerate(LAMPS))
    path = tmp_path / "lamps.xml"
    path.write_text(f"""<scene version="3.0.0">
  <sensor type="perspective"><transform name="to_world"><lookat origin="0,1,3" target="0,0.5,0" up="0,1,0"/></transform>
    <film type="hdrfilm"><rfilter type="box"/><integer name="width" value="12"/><integer name="height" value="10"/></film>
    <sampler type="stratified"><integer name="sample_count" value="16"/></sampler></sensor>
  <shape type="rectangle"><transform name="to_world"><rotate x="1" angle="-90"/><scale value="3"/></transform>
    <bsdf type="diffuse"/></shape>{lamps}
  <emitter type="point"><point name="position" value="0.5,1,0.5"/><rgb name="intensity" value="1"/></emitter>
</scene>""")
    return str(path)


def obj_file(tmp_path):
    """A floor and six lamp triangles, each its own emissive material."""
    v = ["v -2 0 -2", "v 2 0 -2", "v 2 0 2", "v -2 0 2"]
    f, mtl = ["usemtl floor", "f 1 3 2", "f 1 4 3"], ["newmtl floor", "Kd 0.5 0.5 0.5"]
    for i, (x, z) in enumerate(LAMPS):
        v += [f"v {x} 1.5 {z}", f"v {x + 0.2} 1.5 {z}", f"v {x} 1.5 {z + 0.2}"]
        f += [f"usemtl lamp{i}", f"f {4 + 3 * i + 1} {4 + 3 * i + 2} {4 + 3 * i + 3}"]
        mtl += [f"newmtl lamp{i}", "Kd 0 0 0", f"Ke {i + 1} {i + 1} {i + 1}"]
    (tmp_path / "lamps.mtl").write_text("\n".join(mtl) + "\n")
    path = tmp_path / "lamps.obj"
    path.write_text("mtllib lamps.mtl\n" + "\n".join(v + f) + "\n")
    return str(path)


def gltf_file(tmp_path):
    """The OBJ's scene as glTF: one primitive and emissive material per lamp."""
    import pygltflib
    from test_scene_files import write_gltf
    floor = (np.array([[-2, 0, -2], [2, 0, -2], [2, 0, 2], [-2, 0, 2]], float), [[0, 2, 1], [0, 3, 2]], 0, {})
    lamps = [(np.array([[x, 1.5, z], [x + 0.2, 1.5, z], [x, 1.5, z + 0.2]]), [[0, 1, 2]], i + 1, {})
             for i, (x, z) in enumerate(LAMPS)]
    mats = [pygltflib.Material(name="floor")] + [
        pygltflib.Material(name=f"lamp{i}", emissiveFactor=[1.0, 1.0, 1.0],
                           extensions={"KHR_materials_emissive_strength": {"emissiveStrength": float(i + 1)}})
        for i in range(len(LAMPS))]
    return write_gltf(tmp_path / "lamps.gltf", [floor] + lamps, mats)


@pytest.fixture(scope="module")
def two_workers():
    with cluster.Cluster(workers=2) as c:
        yield c


@pytest.mark.slow
@pytest.mark.parametrize("make", [xml_file, obj_file, gltf_file], ids=["xml", "obj", "gltf"])
def test_scene_files_render_as_in_one_process(tmp_path, make, two_workers):
    """Mitsuba lists a file's emitters in an order that changes from one load to the next, and each
    worker loads the file itself: still, two workers sum the same passes as one process, bit for
    bit, with slc (its ranges are drawn per light index: lights out of order differ everywhere)."""
    config = session.JobConfig(make(tmp_path), res=(12, 10), max_depth=2)
    one, _ = session.Job(config).render("slc", spp=6, progress=False)
    two, _ = session.Job(config, two_workers).render("slc", spp=6, progress=False)
    assert len(two.workers) == 2 and one.total.max() > 0
    np.testing.assert_array_equal(one.total, two.total, err_msg="workers differ from one process")


def test_workers_render_autos_choice_with_its_options():
    """auto's choice may be a sampler with options (slc-cosine: slc with the emission cosine in its
    ranges; bvh-k: the BVH with slc's k light samples): the workers render exactly that sampler's
    passes, with the options given overriding (or, for bvh-k's light samples, setting) the candidate's,
    as auto's own candidate does."""
    def config(**options):
        return session.JobConfig("tiny", res=(8, 8), max_depth=2, seed=3, options=options)

    with cluster.Cluster(workers=1) as c:
        acc, _ = session.Job(config(candidates="slc-cosine"), cluster=c).render("auto", spp=4, progress=False)
        given, _ = session.Job(config(candidates="slc-cosine", range_shape="sphere"), cluster=c).render(
            "auto", spp=4, progress=False)
        bvh_k, _ = session.Job(config(candidates="bvh-k", k=3), cluster=c).render("auto", spp=4, progress=False)
    assert acc.chosen == given.chosen == "slc-cosine" and bvh_k.chosen == "bvh-k"
    three, _ = session.Job(config(light_samples=3)).render("bvh", spp=4, progress=False)
    np.testing.assert_allclose(bvh_k.total, three.total, rtol=1e-12, atol=0)
    cosine, _ = session.Job(config(range_shape="cosine")).render("slc", spp=4, progress=False)
    sphere, _ = session.Job(config()).render("slc", spp=4, progress=False)
    np.testing.assert_allclose(acc.total, cosine.total, rtol=1e-12, atol=0)
    np.testing.assert_allclose(given.total, sphere.total, rtol=1e-12, atol=0)
    assert not np.allclose(sphere.total, cosine.total)  # the two shapes render differently here
