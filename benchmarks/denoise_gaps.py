"""Does denoising narrow or widen the gaps between light samplers at low spp? ``slc render
--denoise`` of building-5k and room-5k with each sampler at a few low sample counts.

Equal samples per pixel, not equal time: at a few seconds per sampler the first pass's JIT
compilation dominates an equal-time run, and the machine this ran on was shared, so wall-clock
time is noisy (each render's seconds are recorded beside). For each scene, spp and sampler: the
RMSE of the noisy and of the OIDN-denoised image against a power-sampler reference, and each
one's ratio to the best sampler's at that spp (the gap). The reference is the mean of two
independent halves A, B of ``--reference-spp`` samples; its own RMSE, about |A - B| / 2, is
reported: a denoised RMSE near it is limited by the reference (``experiments.reference``).
Emitters are hidden from the camera (their pixel-coverage noise is the same for every sampler).

    .venv/bin/python benchmarks/denoise_gaps.py [--out benchmarks/results/denoise_gaps.json]
"""
import argparse
import json
import os

import numpy as np

from slc import cli, experiments, fileio, metrics
from slc.session import Job, JobConfig
from slc.values import resolution

SAMPLERS = ("uniform", "power", "bvh", "slc")


def render(scene, res, sampler, spp, seed, out, denoise=False):
    argv = ["render", scene, "--res", res, "--hide-emitters", "--sampler", sampler, "--spp", str(spp),
            "--seed", str(seed), "--quiet", "--out", out] + (["--denoise"] if denoise else [])
    assert (cli.main(argv) or 0) == 0
    with open(os.path.splitext(out)[0] + ".json") as f:
        return json.load(f)


def figure(work, spp, ref, path):
    """Rows: samplers; columns: noisy, denoised, reference (tonemapped, exposure 1)."""
    rows = [np.concatenate([fileio.tonemap(fileio.read_exr(os.path.join(work, f"{name}-{spp}{tag}.exr")))
                            for tag in ("", "-denoised")] + [fileio.tonemap(ref)], axis=1) for name in SAMPLERS]
    from slc.backend import mi
    img = np.ascontiguousarray(np.concatenate(rows, axis=0))
    fileio.ensure_writable_dir(path)
    mi.Bitmap(img, pixel_format=mi.Bitmap.PixelFormat.RGB).write(path)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", default="building-5k,room-5k")
    ap.add_argument("--res", default="160x90")
    ap.add_argument("--spp", default="4,16", help="samples per pixel, comma-separated")
    ap.add_argument("--reference-spp", type=int, default=1024)
    ap.add_argument("--work", default="out/denoise_gaps")
    ap.add_argument("--out", default="benchmarks/results/denoise_gaps.json")
    ap.add_argument("--figures", default="docs/img")
    args = ap.parse_args()
    result = {"res": args.res, "samplers": list(SAMPLERS), "reference_spp": args.reference_spp,
              "hide_emitters": True, "max_depth": 5, "scenes": {},
              "note": "equal spp; seconds measured on a machine shared with other jobs"}
    for scene in args.scenes.split(","):
        work = os.path.join(args.work, scene)
        job = Job(JobConfig(scene, res=resolution(args.res), hide_emitters=True, max_depth=5))
        ref, ref_rmse = experiments.reference(job, "power", args.reference_spp, os.path.join(work, "reference"),
                                              progress=False)
        rows = {"reference_rmse_estimate": ref_rmse, "spp": {}}
        for spp in args.spp.split(","):
            row = {}
            for name in SAMPLERS:
                out = os.path.join(work, f"{name}-{spp}.exr")
                stats = render(scene, args.res, name, int(spp), 0, out, denoise=True)
                row[name] = {"seconds": stats["seconds"],
                             "rmse": metrics.rmse(fileio.read_exr(out), ref),
                             "rmse_denoised": metrics.rmse(fileio.read_exr(stats["denoised"]), ref)}
            for key in ("rmse", "rmse_denoised"):
                best = min(r[key] for r in row.values())
                for r in row.values():
                    r["gap" if key == "rmse" else "gap_denoised"] = r[key] / best
            for name, r in row.items():
                print(f"{scene} {spp:>3s} spp {name:8s} RMSE {r['rmse']:.5f} (x{r['gap']:.2f})  "
                      f"denoised {r['rmse_denoised']:.5f} (x{r['gap_denoised']:.2f})  {r['seconds']:.1f} s")
            rows["spp"][spp] = row
        result["scenes"][scene] = rows
        low = args.spp.split(",")[0]
        figure(work, low, ref, os.path.join(args.figures, f"denoise_{scene}_{low}spp.png"))
        print(f"{scene}: reference RMSE about {ref_rmse:.5f}")
    fileio.write_json(args.out, result)


if __name__ == "__main__":
    main()
