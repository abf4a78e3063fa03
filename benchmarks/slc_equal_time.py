"""The equal-time instrument: light samplers compared on one scene in one process.

Per (scene, max depth) and per sampler spec ``name[:opt=val,...]`` (``slc:k=1,tolerance=0.1``; the
options are the sampler's keyword arguments, numbers converted), after ``WARMUP`` untimed passes
(JIT compilation) the samplers render one pass each in turn (round robin, so that a change of the
shared machine's load hits all alike) until every one has rendered ``--seconds`` and ``--passes``:

* ``pass_ms``: median time of a pass; ``pixel_variance``: the variance of one pass's pixel value,
  estimated per pixel and channel from all passes and averaged over the image;
* ``rmse_at_1s`` = sqrt(pixel_variance * pass_ms / 1000): the RMSE after one second of passes. Every
  sampler is unbiased, so this is its whole error and needs no reference;
* ``pass_mean_rel_std`` ("pass swing"): relative std of the passes' image means;
* ``rmse``: the equal-time RMSE against the reference after ``--seconds`` (``seconds``, ``passes``:
  that run), with ``rmse_predicted`` = sqrt(rmse_at_1s^2 / seconds + reference_rmse^2) beside it;
* ``walk``: survivors and nodes visited per walk at camera-visible points (tree SLC samplers,
  ``experiments.walk_stats``); ``sampler_stats``: what the sampler reports itself.

The reference is Mitsuba's own ``path`` integrator (independent code, none of the samplers under
comparison), at least ``--reference-spp`` samples per pixel in whole chunks (``reference.spp`` is
the count rendered); ``reference_rmse`` is its standard error, from the chunks' spread. It is
cached under ``benchmarks/results/refs/`` (EXR + JSON, not committed) by scene, resolution, depth
and spp. Emitters are hidden from the camera: the pixel-coverage noise of small visible lights is
the same for every light sampler.

    python benchmarks/slc_equal_time.py                          # the built-ins (writes JSON + .md)
    python benchmarks/slc_equal_time.py --samplers uniform bvh slc slc:k=1 --scenes city@2 dim-room
    python benchmarks/slc_equal_time.py --quick                  # smoke run, to out/

Scenes are built-in names or files, ``SCENE@DEPTH`` overrides ``--max-depth``. Changed from the
earlier version of this script: ``rmse`` / ``seconds`` / ``passes`` are measured after the warm-up
(the first pass's compilation no longer counts), the reference is Mitsuba's ``path`` (it was the
``slc`` sampler on the buildings, ``power`` elsewhere), ``rmse_vs_uniform`` is given for every
sampler, SLC's walk statistics moved under ``walk``, and no images or convergence plots are written.
"""
import argparse
import hashlib
import json
import os
import sys
import time

import numpy as np
from tqdm import tqdm

from slc import experiments, fileio, metrics, render, scenes
from slc.experiments import Spec, parse_spec
from slc.backend import dr, mi
from slc.session import Job
from slc.errors import InputError

SCENES = ["building-5k", "building-59k", "room-5k", "city", "city@2", "dim-room"]
SAMPLER_SPECS = ["uniform", "power", "bvh", "slc"]
REFS = os.path.join("benchmarks", "results", "refs")
WARMUP, WARMUP_SEED, REF_SEED = 2, 7, 1 << 30  # seeds keep warm-up and reference streams apart
LANES = 1 << 21                                # samples per reference mi.render call (memory)
FULL = {"res": "160x90", "seconds": 10.0, "passes": 64, "reference_spp": 4096,
        "out": os.path.join("benchmarks", "results", "slc_equal_time.json")}
QUICK = {"res": "48x27", "seconds": 0.3, "passes": 4, "reference_spp": 64,
         "out": os.path.join("out", "slc_equal_time_quick.json")}


def parse_scene(text: str, max_depth: int):
    """``SCENE`` or ``SCENE@DEPTH`` -> (scene, depth)."""
    scene, at, depth = text.rpartition("@")
    if not at:
        return text, max_depth
    if not depth.isdigit() or int(depth) < 1:
        raise InputError(f"bad max depth in {text!r}: give SCENE@DEPTH with DEPTH >= 1")
    return scene, int(depth)


def check_scene(scene: str):
    """Fail before any rendering when a scene is neither a built-in nor a file."""
    if not scenes.is_builtin(scene) and not os.path.exists(scene):
        raise InputError(scenes.unknown_scene_message(scene))


def scene_key(scene: str) -> str:
    """A cache name for a scene: a built-in's name, or a file's stem and a hash of its path and stat."""
    if not os.path.exists(scene):
        return scene
    st = os.stat(scene)
    tag = hashlib.sha1(f"{os.path.abspath(scene)}:{st.st_size}:{st.st_mtime_ns}".encode()).hexdigest()[:8]
    return f"{os.path.splitext(os.path.basename(scene))[0]}-{tag}"


def reference(job: Job, spp: int, refs_dir: str = REFS, progress: bool = True):
    """Mitsuba ``path`` at ``spp`` (cached) -> (image, info with its standard error ``rmse``).

    Rendered in n >= 2 chunks of independent seeds; the variance of the chunk images over n is the
    variance of their mean, per pixel: ``rmse`` = sqrt(mean over pixels and channels of it)."""
    a, (w, h) = job.config, job.size
    stem = os.path.join(refs_dir, f"{scene_key(a.scene)}-{w}x{h}-d{a.max_depth}-path-{spp}spp")
    if os.path.exists(stem + ".exr") and os.path.exists(stem + ".json"):
        with open(stem + ".json") as f:
            return fileio.read_exr(stem + ".exr"), {**json.load(f), "cached": True}
    integ = mi.load_dict({"type": "path", "max_depth": a.max_depth, "rr_depth": a.rr_depth,
                          "hide_emitters": a.hide_emitters})
    chunk = max(1, min(spp // 2, LANES // (w * h)))
    n = max(2, -(-spp // chunk))
    s1 = s2 = 0.0
    t0 = time.perf_counter()
    for i in tqdm(range(n), desc=f"reference {a.scene} (path, {n * chunk} spp)", unit="chunk",
                  leave=False, disable=not progress):
        img = np.array(mi.render(job.scene, integrator=integ, spp=chunk, seed=REF_SEED + i), np.float64)
        s1, s2 = s1 + img, s2 + img ** 2
    mean = s1 / n
    var_of_mean = np.maximum(s2 - s1 ** 2 / n, 0.0) / (n - 1) / n
    info = {"integrator": "path", "spp": n * chunk, "chunks": n, "seconds": time.perf_counter() - t0,
            "rmse": float(np.sqrt(var_of_mean[..., :3].mean())), "image": stem + ".exr"}
    fileio.write_exr(stem + ".exr", mean)
    fileio.write_json(stem + ".json", info)
    return mean, {**info, "cached": False}


class Run:
    """One sampler's measurement: its integrator, warmed up, and the running sums of its passes."""

    def __init__(self, job: Job, spec: Spec, ref: np.ndarray, seconds: float, passes: int):
        try:
            self.integ = job.integrator(spec.name, **spec.options)
        except TypeError as e:
            raise InputError(f"sampler {spec.text!r}: {e}") from None
        self.job, self.spec, self.ref, self.seconds, self.passes = job, spec, ref, seconds, passes
        render.render(job.scene, self.integ, spp=WARMUP, seed=WARMUP_SEED, progress=False)
        self.acc, self.sq, self.means, self.curve, self.equal_time = render.Accumulation(), 0.0, [], [], None

    def done(self) -> bool:
        return self.equal_time is not None and self.acc.passes >= self.passes

    def step(self):
        """One more pass; the pass image is the change of the accumulated sum."""
        acc = self.acc
        before = 0.0 if acc.total is None else acc.total.copy()
        render.render(self.job.scene, self.integ, spp=acc.spp + 1, seed=self.job.config.seed, progress=False, acc=acc)
        if acc.interrupted:
            raise KeyboardInterrupt
        img = acc.total - before
        self.sq = self.sq + img ** 2
        self.means.append(float(img[..., :3].mean()))
        if self.equal_time is None and (acc.seconds >= self.seconds or (acc.passes & (acc.passes - 1)) == 0):
            if self.ref is not None:  # powers of 2, and at the end
                self.curve.append((acc.seconds, metrics.rmse(acc.mean(), self.ref)))
            if acc.seconds >= self.seconds:
                self.equal_time = {"rmse": self.curve[-1][1] if self.curve else None, "seconds": acc.seconds,
                                   "passes": acc.passes}

    def result(self, reference_rmse) -> dict:
        acc, n = self.acc, self.acc.passes
        pixel_variance = metrics.pass_variance(acc.total, self.sq, n)
        pass_ms = 1000 * float(np.median(acc.pass_seconds))
        rmse_1s = metrics.rmse_at_1s(pixel_variance, pass_ms / 1000)
        et = self.equal_time
        out = {"sampler": self.spec.text, "name": self.spec.name, "options": self.spec.options,
               "pass_ms": pass_ms, "variance_passes": n, "pixel_variance": pixel_variance, "rmse_at_1s": rmse_1s,
               "pass_mean_rel_std": float(np.std(self.means, ddof=1) / abs(np.mean(self.means))),
               "image_mean": float(np.mean(self.means)), **et,
               "rmse_predicted": None if reference_rmse is None else
               float(np.sqrt(rmse_1s ** 2 / et["seconds"] + reference_rmse ** 2)),
               "curve": self.curve, "nonfinite_pixel_passes": acc.nonfinite,
               "sampler_stats": self.integ.light_sampler.stats()}
        ls = self.integ.light_sampler
        if getattr(ls, "tree", None) is not None and hasattr(ls, "survivors"):
            out["walk"] = experiments.walk_stats(self.job, ls)
        return out


def add_ratios(results: list):
    """rmse@1s, equal-time RMSE and pass cost of every sampler relative to plain uniform and bvh."""
    by = {r["sampler"]: r for r in results}
    for base in ("uniform", "bvh"):
        if base in by:
            b = by[base]
            for r in results:
                r[f"rmse_at_1s_vs_{base}"] = r["rmse_at_1s"] / b["rmse_at_1s"]
                r[f"rmse_vs_{base}"] = None if r["rmse"] is None else r["rmse"] / b["rmse"]
                r[f"pass_cost_vs_{base}"] = r["pass_ms"] / b["pass_ms"]


def measure_scene(scene: str, depth: int, specs: list, res: tuple, seconds: float, passes: int,
                  reference_spp: int, refs_dir: str = REFS, progress: bool = True) -> dict:
    """One row of the table: the reference (none when ``reference_spp`` is 0: rmse@1s needs none), then
    every spec measured round robin (see the module doc)."""
    job = Job(experiments.job_config(scene, res, depth))
    ref, ref_info = reference(job, reference_spp, refs_dir, progress) if reference_spp else (None, {"rmse": None})
    runs = [Run(job, s, ref, seconds, passes) for s in specs]
    bar = tqdm(desc=f"{scene} depth {depth}", unit="pass", disable=not progress, leave=False)
    while not all(r.done() for r in runs):
        for r in runs:
            if not r.done():
                r.step()
                bar.update(1)
    bar.close()
    results = [r.result(ref_info["rmse"]) for r in runs]
    add_ratios(results)
    w, h = job.size
    return {"scene": scene, "max_depth": depth, "width": w, "height": h, "lights": job.lights.num_lights,
            "reference": ref_info, "reference_rmse": ref_info["rmse"], "results": results}


def _fmt(v, digits=3):
    return "–" if v is None else f"{v:.{digits}g}"


def table(rows: list) -> str:
    """The Markdown table, one line per (scene, sampler)."""
    lines = ["| scene | res, depth | sampler | ms/pass | rmse@1s | ÷ uniform | ÷ bvh | pass cost ÷ uniform "
             "| pass swing | RMSE at T | T s | ref SE | nodes/walk | survivors |",
             "|---|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for row in rows:
        for r in row["results"]:
            walk = {**r.get("walk", {}), **r["sampler_stats"]}
            lines.append(" | ".join([
                f"| {row['scene']}", f"{row['width']}×{row['height']}, {row['max_depth']}", r["sampler"],
                f"{r['pass_ms']:.1f}", _fmt(r["rmse_at_1s"]), _fmt(r.get("rmse_at_1s_vs_uniform"), 2),
                _fmt(r.get("rmse_at_1s_vs_bvh"), 2), _fmt(r.get("pass_cost_vs_uniform"), 2),
                _fmt(r["pass_mean_rel_std"], 2), _fmt(r["rmse"]), f"{r['seconds']:.1f}", _fmt(row["reference_rmse"], 2),
                _fmt(walk.get("nodes_visited_mean")), _fmt(walk.get("survivors_mean"))]) + " |")
    return "\n".join(lines)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenes", nargs="+", default=SCENES, help="built-in names or files, SCENE@DEPTH "
                    "overrides --max-depth (default: %(default)s)")
    ap.add_argument("--samplers", nargs="+", default=SAMPLER_SPECS,
                    help="sampler specs name[:opt=val,...] (default: %(default)s)")
    ap.add_argument("--res", help="WxH (default: %s; --quick: %s)" % (FULL["res"], QUICK["res"]))
    ap.add_argument("--max-depth", type=int, default=5, help="path vertices (default: %(default)s)")
    ap.add_argument("--seconds", type=float, help="equal-time budget per sampler (default: %s; --quick: %s)"
                    % (FULL["seconds"], QUICK["seconds"]))
    ap.add_argument("--passes", type=int, help="at least this many passes per sampler for the variance "
                    "(default: %s; --quick: %s)" % (FULL["passes"], QUICK["passes"]))
    ap.add_argument("--reference-spp", type=int, help="Mitsuba path samples per pixel of the reference, 0: "
                    "no reference and no equal-time RMSE (default: %s; --quick: %s)"
                    % (FULL["reference_spp"], QUICK["reference_spp"]))
    ap.add_argument("--refs", default=REFS, help="reference cache directory (default: %(default)s)")
    ap.add_argument("--quick", action="store_true", help="smoke run: small, short, writes to out/")
    ap.add_argument("--out", help="JSON path (default: %s; --quick: %s); the Markdown table goes beside it "
                    "as .md" % (FULL["out"], QUICK["out"]))
    a = ap.parse_args(argv)
    preset = QUICK if a.quick else FULL
    res_text, seconds, passes, ref_spp, out = (preset[k] if getattr(a, k) is None else getattr(a, k)
                                               for k in ("res", "seconds", "passes", "reference_spp", "out"))
    try:
        res = tuple(int(v) for v in res_text.lower().split("x"))
        if len(res) != 2 or min(res) < 1:
            raise ValueError
    except ValueError:
        raise InputError(f"--res must be WxH, got {res_text!r}") from None
    if passes < 2 or seconds < 0 or ref_spp == 1 or ref_spp < 0:
        raise InputError("--passes must be >= 2, --reference-spp 0 (no reference) or >= 2, and --seconds >= 0")
    specs = [parse_spec(s) for s in a.samplers]
    rows_todo = [parse_scene(s, a.max_depth) for s in a.scenes]
    for scene, _ in rows_todo:
        check_scene(scene)
    fileio.check_writable(out)
    head = {"res": list(res), "seconds_per_sampler": seconds, "min_passes": passes, "warmup_passes": WARMUP,
            "reference_spp": ref_spp, "hide_emitters": True, "variant": mi.variant(),
            "threads": dr.thread_count(), "samplers": [s.text for s in specs]}
    rows = []
    for scene, depth in tqdm(rows_todo, desc="scenes", unit="scene"):
        rows.append(measure_scene(scene, depth, specs, res, seconds, passes, ref_spp, a.refs))
        fileio.write_json(out, {**head, "scenes": rows})
        tqdm.write(table(rows[-1:]))
    md = table(rows)
    fileio.write_bytes(os.path.splitext(out)[0] + ".md", (md + "\n").encode())
    print(md)


if __name__ == "__main__":
    try:
        main()
    except InputError as e:
        sys.stderr.write(f"slc_equal_time: {e}\n")
        sys.exit(2)
