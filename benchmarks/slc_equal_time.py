"""Equal-time comparison of stochastic light culling with uniform, power and light-BVH sampling.

Like the talk's "5,000 / 59,000 triangle lights, after 2 min" slides, shorter: every sampler
renders each scene for ``--seconds`` in this one process, and its RMSE against a long reference
is recorded over time. Also measured: the tree refit's share of a pass and the nodes a walk
visits (at the camera-visible points). Writes JSON, PNGs and convergence plots.

    python benchmarks/slc_equal_time.py --seconds 20 --out benchmarks/results/slc_equal_time.json

The reference's own error is estimated from its per-pass variance and reported (``reference_rmse``):
measured RMSEs include it in quadrature. Emitters are hidden from the camera (``--hide-emitters``):
the pixel-coverage noise of small visible lights is the same for every light sampler.
The measurement is ``slc.experiments.pt_equal_time``, shared with ``slc reproduce``.
"""
import argparse

from slc import experiments, io
from slc.backend import dr, mi
from slc.samplers import SAMPLERS, slc as slc_sampler


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenes", default="building-5k,building-59k,room-5k")
    ap.add_argument("--samplers", default="uniform,power,bvh,slc")
    ap.add_argument("--res", default="320x180")
    ap.add_argument("--seconds", type=float, default=20.0, help="render time per sampler")
    ap.add_argument("--max-depth", type=int, default=5)
    ap.add_argument("--reference-sampler", default="slc")
    ap.add_argument("--reference-passes", type=int, default=2048)
    ap.add_argument("--out", default="benchmarks/results/slc_equal_time.json")
    ap.add_argument("--images", default="docs/img/slc")
    a = ap.parse_args()
    res = tuple(map(int, a.res.split("x")))
    names = [s for s in a.samplers.split(",") if s in SAMPLERS]
    rows = []
    for scene in a.scenes.split(","):
        rows.append(experiments.pt_equal_time(scene, names, res, a.seconds, a.max_depth, a.reference_passes,
                                              a.images, reference_sampler=a.reference_sampler))
        io.write_json(a.out, {"res": list(res), "seconds_per_sampler": a.seconds, "max_depth": a.max_depth,
                              "hide_emitters": True, "variant": mi.variant(), "threads": dr.thread_count(),
                              "slc_defaults": {"k": slc_sampler.DEFAULT_K,
                                               "tolerance": slc_sampler.DEFAULT_TOLERANCE},
                              "scenes": rows})


if __name__ == "__main__":
    main()
