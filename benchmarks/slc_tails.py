"""Are a sampler's per-pass pixel values heavy-tailed? (building-5k's equal-time error
was once above what slc's per-pass variance predicts.)

Per sampler spec, ``--passes`` independent passes of one scene; per pixel and channel the
deviation e of each pass from that pixel's mean over the passes. Reported, pooled over pixels:
the standardised fourth moment mean(e^4) / mean(e^2)^2 (3 for a Gaussian), the share of sum e^2
carried by the largest 0.1 % and 1 % of e^2, the largest e^2 over the mean, and the spread of the
per-pixel variance estimate between the two halves of the passes (sqrt of mean relative squared
difference; large with heavy tails, about sqrt(2 (kurtosis - 1) / (n / 2)) per pixel).

    python benchmarks/slc_tails.py --scene building-5k --samplers slc bvh --passes 120
"""
import argparse

import numpy as np

from slc import integrators  # noqa: F401
from slc import fileio, samplers, scenes
from slc.backend import mi
from slc.lights import LightSet
from slc.render import pass_seed
from slc_equal_time import parse_spec


def tail_stats(imgs):
    """imgs: (passes, H, W, C) -> the statistics of the module docstring."""
    e = imgs - imgs.mean(axis=0)
    e2 = np.sort((e * e).ravel())[::-1]
    total = e2.sum()
    n = len(imgs)
    va, vb = imgs[: n // 2].var(axis=0, ddof=1), imgs[n // 2:].var(axis=0, ddof=1)
    m = (va + vb) / 2
    ok = m > 0
    return {"kurtosis": float(np.mean(e2 * e2) / np.mean(e2) ** 2),
            "share_top_0.1pct": float(e2[: max(1, len(e2) // 1000)].sum() / total),
            "share_top_1pct": float(e2[: max(1, len(e2) // 100)].sum() / total),
            "max_over_mean": float(e2[0] / np.mean(e2)),
            "half_variance_rel_spread": float(np.sqrt(np.mean(np.square((va - vb)[ok] / m[ok])))),
            "pixel_variance": float(np.mean(imgs.var(axis=0, ddof=1)))}


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scene", default="building-5k", help="built-in scene")
    ap.add_argument("--samplers", nargs="+", default=["slc", "bvh"],
                    help="sampler specs name[:opt=val,...], as benchmarks/slc_equal_time.py takes them")
    ap.add_argument("--passes", type=int, default=120, help="passes per sampler")
    ap.add_argument("--res", default="80x48", help="film size WxH")
    ap.add_argument("--max-depth", type=int, default=5, help="path vertices")
    ap.add_argument("--out", default="benchmarks/results/slc_tails.json")
    a = ap.parse_args()
    res = tuple(map(int, a.res.split("x")))
    scene = scenes.load(a.scene, res)
    lights = LightSet(scene)
    rows = []
    for spec in map(parse_spec, a.samplers):
        name = spec.name
        ls = samplers.make(name, lights, scene=scene, **spec.options)
        integ = mi.load_dict({"type": "slc_path", "max_depth": a.max_depth, "light_sampler": name,
                              "hide_emitters": True})
        integ.prepare(scene, light_sampler=ls, lights=lights)
        imgs = []
        for r in range(a.passes):
            integ.begin_pass(0, r)
            imgs.append(np.array(mi.render(scene, integrator=integ, spp=1, seed=pass_seed(0, r)), np.float64)[..., :3])
        row = {"sampler": spec.text, **tail_stats(np.stack(imgs))}
        print(" ".join(f"{k} {v:.4g}" if isinstance(v, float) else f"{k} {v}" for k, v in row.items()), flush=True)
        rows.append(row)
    fileio.write_json(a.out, {"scene": a.scene, "res": list(res), "max_depth": a.max_depth, "passes": a.passes,
                              "rows": rows})


if __name__ == "__main__":
    main()
