"""What sharing a xi set among neighbouring lanes (``--set-lanes``) does to the image, beside its speed.

Lanes that share a set at a draw walk the same tree nodes (a cheaper pass: ``pass_ab.py``), and their
survivors are drawn from the same ranges, so neighbouring pixels' noise is correlated along rows.
Each pixel's estimate has the same distribution whatever the setting, so the per-pixel variance and
RMSE are the same; what changes is the noise's structure, which a denoiser sees. For each scene and
``--set-lanes`` value:

* the correlation of one pass's noise between horizontal neighbours, for pairs inside one block of
  lanes and pairs across two (``--passes`` passes; per pixel pair, then the median);
* the RMSE of ``--spp`` samples per pixel, noisy and OIDN-denoised (``--denoise``'s guides), over
  ``--seeds`` independent renders, against a reference made of a light-BVH half and a power half
  (``experiments.reference``: neither is the sampler measured);
* ``--figure``: the first scene's first render per value, noisy and denoised, side by side, rows by value.

    .venv/bin/python benchmarks/slc_set_lanes.py --out benchmarks/results/slc_set_lanes.json
"""
import argparse
import os
from dataclasses import replace

import numpy as np

from slc import experiments, fileio, metrics, oidn
from slc.render import render_pass
from slc.session import Job


def neighbour_correlation(job, lanes, passes, block):
    """Median correlation of one pass's noise between pixels (i, j) and (i, j + 1): pairs within one
    block of ``block`` lanes, and across two."""
    integ = job.integrator("slc", set_lanes=lanes)
    imgs = np.stack([np.asarray(render_pass(job.scene, integ, 5, p, 1), np.float64)[..., :3].sum(-1)
                     for p in range(passes)])
    d = imgs - imgs.mean(0)
    sd = d.std(0)
    ok = (sd[:, :-1] > 0) & (sd[:, 1:] > 0)
    corr = (d[:, :, :-1] * d[:, :, 1:]).mean(0) / np.where(ok, sd[:, :-1] * sd[:, 1:], 1.0)
    j = np.arange(imgs.shape[2] - 1)
    inside = np.broadcast_to(j // block == (j + 1) // block, ok.shape)
    return float(np.median(corr[ok & inside])), float(np.median(corr[ok & ~inside]))


def write_figure(path, rows, zoom=3):
    """Rows of (noisy | denoised) linear images, each pixel ``zoom`` x ``zoom``, as a PNG."""
    fileio.write_png(path, np.concatenate(rows, axis=0).repeat(zoom, 0).repeat(zoom, 1))


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenes", default="zoo-windows-0,zoo-office-0,zoo-lamps-1,zoo-stadium-0",
                    help="scenes, comma-separated (default: %(default)s)")
    ap.add_argument("--lanes", default="1,8", help="--set-lanes values, comma-separated (default: %(default)s)")
    ap.add_argument("--res", default="160x90", help="WxH (default: %(default)s)")
    ap.add_argument("--max-depth", type=int, default=3, help="path vertices (default: %(default)s)")
    ap.add_argument("--passes", type=int, default=96, help="passes for the correlation (default: %(default)s)")
    ap.add_argument("--spp", type=int, default=16, help="samples per pixel of a denoised render (default: %(default)s)")
    ap.add_argument("--seeds", type=int, default=4, help="renders per setting (default: %(default)s)")
    ap.add_argument("--reference-spp", type=int, default=4096, help="the reference's spp (default: %(default)s)")
    ap.add_argument("--figure", default="docs/img/slc_set_lanes.png", help="PNG (default: %(default)s)")
    ap.add_argument("--work", default="out/slc_set_lanes", help="the references' images (default: %(default)s)")
    ap.add_argument("--out", default="benchmarks/results/slc_set_lanes.json", help="JSON file (default: %(default)s)")
    a = ap.parse_args()
    res = tuple(map(int, a.res.split("x")))
    lanes = [int(v) for v in a.lanes.split(",")]
    block = max(lanes)
    rows, figure, names = [], [], a.scenes.split(",")
    for scene in names:
        config = experiments.job_config(scene, res, a.max_depth)
        job = Job(config)
        ref, ref_rmse = experiments.reference(job, ("bvh", "power"), a.reference_spp, os.path.join(a.work, scene),
                                              progress=False)
        for n in lanes:
            dn = Job(replace(config, denoise=True, options={**config.options, "set_lanes": n}))
            inside, across = neighbour_correlation(job, n, a.passes, block)
            noisy, denoised = [], []
            for seed in range(a.seeds):
                acc, _ = dn.render("slc", spp=a.spp, seed=100 + seed, progress=False)
                mean = acc.mean()
                clean = oidn.denoise(mean)
                noisy.append(metrics.rmse(mean[..., :3], ref))
                denoised.append(metrics.rmse(clean, ref))
                if seed == 0 and scene == names[0]:
                    figure.append(np.concatenate([mean[..., :3], clean], axis=1))
            row = {"scene": scene, "set_lanes": n, "correlation_within_block": inside,
                   "correlation_across_blocks": across, "rmse": float(np.mean(noisy)),
                   "rmse_denoised": float(np.mean(denoised)), "rmse_each": noisy, "rmse_denoised_each": denoised,
                   "reference_rmse_estimate": ref_rmse}
            print(f"{scene:15s} set_lanes {n:2d}  neighbour corr {inside:6.3f} in a block, {across:6.3f} across  "
                  f"RMSE {row['rmse']:.5f}  denoised {row['rmse_denoised']:.5f}  (reference ~{ref_rmse:.5f})",
                  flush=True)
            rows.append(row)
        if scene == names[0] and a.figure:
            write_figure(a.figure, figure)
        fileio.write_json(a.out, {"res": list(res), "max_depth": a.max_depth, "spp": a.spp, "seeds": a.seeds,
                                  "passes": a.passes, "block": block, "reference_spp": a.reference_spp,
                                  "reference": "bvh + power halves", "rows": rows})


if __name__ == "__main__":
    main()
