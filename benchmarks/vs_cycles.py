"""Side by side with Blender Cycles' light tree: equal-time RMSE on the same scene, machine and threads.

Per scene (a built-in name or a file): the scene is converted for Blender (``slc.export``); Cycles
renders it with its light tree on and off, and our ``slc_path`` with each light sampler, each for
``--seconds`` with ``--threads`` threads, one renderer after the other. Each image's RMSE is taken
against its own renderer's long reference (our ``--reference-sampler``; Cycles with the light tree),
``--reference-factor`` times the samples of an equal-time run (ours: of the reference sampler's run;
Cycles: of the light-tree run), rendered as two halves A, B with other seeds: ``rmse_estimate`` = RMS(A - B) / 2 estimates its own error,
which the measured RMSEs include in quadrature. How exact the conversion is shows in
``references_rmse`` (our reference against Cycles') and in the two references' mean RGB.

    python benchmarks/vs_cycles.py --blender-python /path/to/bpy-venv/bin/python

Our timed runs follow one untimed warm-up pass (JIT compilation). Cycles' own time limit does not
say how many samples it finished, so its equal-time run is a measured sample count that fits the
time (``slc.export.blender.equal_time``; scene sync excluded). Reported per run: spp, seconds, CPU
seconds, ``rmse`` as measured, ``rmse_corrected`` (reference error removed in quadrature),
``rmse_equal_time`` (scaled by sqrt(seconds / --seconds)) and ``rmse_1spp`` (scaled to one sample
per pixel: the light sampling's quality, speed aside); ratios to Cycles' light tree for both.
bpy (Blender 5.0.1) cannot share slc's environment (it pins numpy < 2): it runs in a subprocess
of the interpreter given by ``--blender-python`` or $SLC_BLENDER_PYTHON; without one the benchmark
says so in one line and exits 2. Emitters are hidden from the camera, as in slc_equal_time.py.
"""
import argparse
import os
import sys
import tempfile
import time

import numpy as np
from tqdm import tqdm

from slc import experiments, fileio, metrics
from slc import scenes as slc_scenes
from slc.backend import dr, mi
from slc.session import Job
from slc.errors import InputError
from slc.export import cycles, description
from slc.samplers import SAMPLERS, slc as slc_sampler

SCENES = "building-5k,building-59k,room-5k,city"


def _mean(img):
    return [float(v) for v in np.asarray(img, np.float64)[..., :3].reshape(-1, 3).mean(axis=0)]


def _row(renderer, img, ref, ref_err, spp, seconds, cpu_seconds, target_seconds, **extra):
    """Errors of one equal-time image. ``rmse``: against the reference as measured; ``rmse_corrected``:
    the reference's own error taken out in quadrature; ``rmse_equal_time``: that, scaled by
    sqrt(seconds / target) to exactly the target time (variance ~ 1 / time); ``rmse_1spp``: that,
    scaled by sqrt(spp) to one sample per pixel (the light sampling's quality, speed aside)."""
    rmse = metrics.rmse(img, ref)
    corrected = float(np.sqrt(max(rmse ** 2 - ref_err ** 2, 0.0)))
    return {"renderer": renderer, **extra, "spp": spp, "seconds": seconds, "cpu_seconds": cpu_seconds,
            "rmse": rmse, "rmse_corrected": corrected,
            "rmse_equal_time": corrected * float(np.sqrt(seconds / target_seconds)),
            "rmse_1spp": corrected * float(np.sqrt(spp))}


def ours(job, samplers, seconds, factor, reference_sampler, work, bar):
    """Our samplers for ``seconds`` each, then our reference. -> (reference, its info, rows)."""
    runs = {}
    for name in samplers:
        bar.set_postfix_str(f"slc_path {name}")
        job.render(name, spp=1, progress=False)  # warm-up: compile the kernels outside the timing
        cpu = time.process_time()
        acc, _ = job.render(name, seconds=seconds, progress=False)
        runs[name] = (acc, time.process_time() - cpu)
        bar.update(1)
    passes = factor * runs[reference_sampler][0].passes
    bar.set_postfix_str(f"our reference ({reference_sampler}, {passes} passes)")
    ref, ref_err = experiments.reference(job, reference_sampler, passes, os.path.join(work, "ours-reference"),
                                         progress=False)
    bar.update(1)
    rows = [_row(f"slc_path {n}", a.mean(), ref, ref_err, a.spp, a.seconds, cpu, seconds, sampler=n,
                 **({"chosen": a.chosen} if a.chosen else {}))  # auto's choice
            for n, (a, cpu) in runs.items()]
    return ref, {"sampler": reference_sampler, "spp": 2 * max(passes // 2, 1), "rmse_estimate": ref_err}, rows


def cycles_runs(python, npz, seconds, factor, threads, work, bar):
    """Cycles with the light tree on and off for ``seconds``, then its reference (light tree on)."""
    log = os.path.join(work, "cycles.log")
    bar.set_postfix_str("Cycles, light tree on / off")
    configs = (("on", True), ("off", False))
    timed = cycles.run(python, npz, [{"exr": os.path.join(work, f"cycles-{tag}.exr"), "light_tree": tree, "seed": 0,
                                      "seconds": seconds, "threads": threads} for tag, tree in configs], log=log)
    bar.update(2)
    half = max(factor * timed[0]["samples"] // 2, 1)
    bar.set_postfix_str(f"Cycles reference ({2 * half} spp)")
    cycles.run(python, npz, [{"exr": os.path.join(work, f"cycles-ref{s}.exr"), "light_tree": True, "seed": s,
                              "samples": half, "threads": threads} for s in (1000, 2000)], log=log)
    bar.update(1)
    a, b = (fileio.read_exr(os.path.join(work, f"cycles-ref{s}.exr"))[..., :3] for s in (1000, 2000))
    ref, ref_err = 0.5 * (a + b), float(np.sqrt(np.mean((a - b) ** 2)) / 2)
    rows = [_row(f"Cycles, light tree {tag}", fileio.read_exr(os.path.join(work, f"cycles-{tag}.exr")), ref, ref_err,
                 r["samples"], r["seconds"], r["cpu_seconds"], seconds, light_tree=tree)
            for (tag, tree), r in zip(configs, timed)]
    settings = {k: timed[0][k] for k in ("blender", "sampling_pattern", "light_sampling_threshold")}
    return ref, {"spp": 2 * half, "rmse_estimate": ref_err, **settings}, rows


def compare(scene, a, python, work, bar):
    """One scene's row: every renderer's equal-time RMSE, both references and the ratios."""
    job = Job(experiments.job_config(scene, a.res, a.max_depth))
    npz = os.path.join(work, "scene.npz")
    description.write(npz, job.scene, a.max_depth, hide_emitters=True)
    ref_o, ref_o_info, rows_o = ours(job, a.samplers, a.seconds, a.reference_factor, a.reference_sampler, work, bar)
    ref_c, ref_c_info, rows_c = cycles_runs(python, npz, a.seconds, a.reference_factor, a.threads, work, bar)
    stem = os.path.join(a.images, os.path.splitext(os.path.basename(scene))[0])
    fileio.write_png(stem + "-cycles-reference.png", ref_c)
    fileio.write_png(stem + "-ours-reference.png", ref_o)
    mo, mc = _mean(ref_o), _mean(ref_c)
    rows = rows_c + rows_o
    tree = rows[0]
    row = {"scene": scene, "lights": job.lights.num_lights, "width": job.size[0], "height": job.size[1],
           "our_reference": ref_o_info, "cycles_reference": ref_c_info,
           "references_rmse": metrics.rmse(ref_o, ref_c),
           "references_rmse_expected": float(np.hypot(ref_o_info["rmse_estimate"], ref_c_info["rmse_estimate"])),
           "mean_rgb": {"ours": mo, "cycles": mc},
           "mean_relative_difference": float(np.mean(mc) / np.mean(mo) - 1.0),
           "results": rows,
           "equal_time_ratio_to_cycles_light_tree": {r["renderer"]: r["rmse_equal_time"] / tree["rmse_equal_time"]
                                                     for r in rows},
           "per_sample_ratio_to_cycles_light_tree": {r["renderer"]: r["rmse_1spp"] / tree["rmse_1spp"] for r in rows}}
    for r in rows:
        tqdm.write(f"{scene:13s} {r['renderer']:24s} {r['spp']:6d} spp {r['seconds']:6.1f} s ({r['cpu_seconds']:5.1f} "
                   f"CPU s)  RMSE {r['rmse']:.5f}, at {a.seconds:g} s {r['rmse_equal_time']:.5f} "
                   f"({row['equal_time_ratio_to_cycles_light_tree'][r['renderer']]:.2f}x Cycles tree), "
                   f"per sample {row['per_sample_ratio_to_cycles_light_tree'][r['renderer']]:.2f}x")
    tqdm.write(f"{scene:13s} references: RMSE between them {row['references_rmse']:.5f} (their own errors: "
               f"{row['references_rmse_expected']:.5f}), mean RGB ours {np.round(mo, 5).tolist()} "
               f"Cycles {np.round(mc, 5).tolist()} ({100 * row['mean_relative_difference']:+.2f} %)")
    return row


def markdown(rows, seconds):
    """The docs/cycles.md tables: equal-time RMSE per renderer, ratios to Cycles' light tree."""
    names = [r["renderer"] for r in rows[0]["results"]]
    head = "| scene | lights | " + " | ".join(names)
    out = [f"Equal-time RMSE at {seconds:g} s (reference error removed):", "",
           head + " | slc / Cycles tree | bvh / Cycles tree | per sample: slc / tree | bvh / tree | mean Cycles / ours |",
           "|---|---:|" + "---:|" * (len(names) + 5)]
    for row in rows:
        rm = {r["renderer"]: r["rmse_equal_time"] for r in row["results"]}
        et, ps = row["equal_time_ratio_to_cycles_light_tree"], row["per_sample_ratio_to_cycles_light_tree"]
        out.append(f"| {row['scene']} | {row['lights']} | " + " | ".join(f"{rm[n]:.4f}" for n in names)
                   + "".join(f" | {d.get(k, float('nan')):.2f}" for d in (et, ps) for k in ("slc_path slc", "slc_path bvh"))
                   + f" | {100 * row['mean_relative_difference']:+.2f} % |")
    return "\n".join(out) + "\n"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenes", default=SCENES, help="comma-separated built-in names or files (default: %(default)s)")
    ap.add_argument("--samplers", default="uniform,power,bvh,slc", help="our light samplers (default: %(default)s)")
    ap.add_argument("--res", default="160x90", help="image size WxH (default: %(default)s)")
    ap.add_argument("--seconds", type=float, default=12.0, help="render time per renderer (default: %(default)s)")
    ap.add_argument("--threads", type=int, default=2, help="CPU threads of every renderer (default: %(default)s)")
    ap.add_argument("--max-depth", type=int, default=5,
                    help="Mitsuba path depth; Cycles gets max_bounces = depth - 2 (default: %(default)s)")
    ap.add_argument("--reference-factor", type=int, default=16,
                    help="a reference renders this many times as long as an equal-time run (default: %(default)s)")
    ap.add_argument("--reference-sampler", default="bvh", help="our reference's light sampler (default: %(default)s)")
    ap.add_argument("--blender-python", default=None,
                    help="a Python with bpy 5.0.1 (default: $SLC_BLENDER_PYTHON, else this interpreter)")
    ap.add_argument("--out", default="benchmarks/results/vs_cycles.json", help="JSON output (default: %(default)s)")
    ap.add_argument("--markdown", default=None, help="also write the Markdown table here (default: none)")
    ap.add_argument("--images", default="docs/img/cycles", help="reference PNGs go here (default: %(default)s)")
    a = ap.parse_args(argv)
    try:
        a.res = tuple(int(v) for v in a.res.lower().split("x"))
        a.samplers = [s for s in a.samplers.split(",") if s]
        unknown = [s for s in a.samplers + [a.reference_sampler] if s not in SAMPLERS]
        if unknown or len(a.res) != 2 or min(a.res) <= 0 or a.seconds <= 0 or a.threads <= 0 or a.reference_factor < 2:
            raise InputError(f"bad arguments: unknown sampler {unknown}" if unknown else
                             "bad arguments: need --res WxH > 0, --seconds > 0, --threads > 0, --reference-factor >= 2")
        if a.reference_sampler not in a.samplers:
            raise InputError(f"--reference-sampler {a.reference_sampler} must be one of --samplers")
        fileio.check_writable(a.out)
        python = cycles.find_python(a.blender_python)
        dr.set_thread_count(a.threads)
        scenes = a.scenes.split(",")
        for scene in scenes:  # fail now, not after the first scene's hour
            if not (slc_scenes.is_builtin(scene) or os.path.exists(scene)):
                raise InputError(slc_scenes.unknown_scene_message(scene))
        bar = tqdm(total=len(scenes) * (len(a.samplers) + 4), desc="vs Cycles", unit="run")
        rows = []
        for scene in scenes:
            with tempfile.TemporaryDirectory() as work:
                rows.append(compare(scene, a, python, work, bar))
            fileio.write_json(a.out, {
                "res": list(a.res), "seconds_per_renderer": a.seconds, "threads": a.threads,
                "max_depth": a.max_depth, "cycles_max_bounces": a.max_depth - 2, "hide_emitters": True,
                "reference_factor": a.reference_factor, "variant": mi.variant(),
                "slc_defaults": {"k": slc_sampler.DEFAULT_K, "tolerance": slc_sampler.DEFAULT_TOLERANCE},
                "blender_python": python, "note": "one renderer after the other on one shared machine",
                "scenes": rows})
        bar.close()
    except InputError as e:
        sys.stderr.write(f"vs_cycles: {e}\n")
        return 2
    table = markdown(rows, a.seconds)
    print(table)
    if a.markdown:
        fileio.write_bytes(a.markdown, table.encode(), suffix=".md")
    return 0


if __name__ == "__main__":
    sys.exit(main())
