"""Choose stochastic light culling's defaults (tolerance, k, reservoir) by measurement.

For each configuration, passes are rendered for a fixed wall-clock time in this process; the
error of the running mean is estimated without a reference from the per-pixel sample variance of
the passes: E[RMSE^2] = mean_pixels(Var_pass) / passes (every sampler here is unbiased, so the
error is all variance). Emitters are hidden from the camera: the pixel-coverage noise of small
visible lights is the same for every sampler. Equal time, same machine, one run: compare ratios.

    python benchmarks/slc_tuning.py --scene building-5k --seconds 8 --out benchmarks/results/slc_tuning.json
"""
import argparse
import time

import numpy as np
from tqdm import tqdm

from slc import integrators  # noqa: F401
from slc import io, samplers, scenes
from slc.backend import mi
from slc.lights import LightSet
from slc.render import pass_seed


def measure(scene, lights, name, opts, seconds, max_depth, seed=0):
    ls = samplers.make(name, lights, **opts)
    integ = mi.load_dict({"type": "slc_path", "max_depth": max_depth, "light_sampler": name, "hide_emitters": True})
    integ.prepare(scene, light_sampler=ls, lights=lights)
    s = s2 = None
    n, start, walls = 0, time.perf_counter(), []
    while time.perf_counter() - start < seconds or n < 8:
        t0 = time.perf_counter()
        integ.begin_pass(seed, n)
        img = np.array(mi.render(scene, integrator=integ, spp=1, seed=pass_seed(seed, n)), np.float64)
        walls.append(time.perf_counter() - t0)
        s = img if s is None else s + img
        s2 = img * img if s2 is None else s2 + img * img
        n += 1
    elapsed = sum(walls[1:]) * n / (n - 1)  # first pass compiles: charge the mean pass time instead
    var = (s2 - s * s / n) / (n - 1)
    return {"sampler": name, "options": opts, "passes": n, "seconds": elapsed,
            "pass_ms": 1000 * float(np.median(walls[1:])),
            "rmse": float(np.sqrt(np.mean(var) / n)),
            "rmse_1s": float(np.sqrt(np.mean(var) / n * elapsed))}  # error after one second


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scene", default="building-5k")
    ap.add_argument("--res", default="320x180")
    ap.add_argument("--seconds", type=float, default=8.0, help="render time per configuration")
    ap.add_argument("--max-depth", type=int, default=5)
    ap.add_argument("--tolerances", default="0.1,0.3,1,3")
    ap.add_argument("--ks", default="1,2,4")
    ap.add_argument("--out", default="benchmarks/results/slc_tuning.json")
    a = ap.parse_args()
    w, h = map(int, a.res.split("x"))
    scene = scenes.load(a.scene, (w, h))
    lights = LightSet(scene)
    configs = [("uniform", {}), ("power", {})]
    for eps in map(float, a.tolerances.split(",")):
        for k in map(int, a.ks.split(",")):
            configs.append(("slc", {"tolerance": eps, "k": k}))
        configs.append(("slc", {"tolerance": eps, "reservoir": "weighted"}))
    rows = []
    for name, opts in tqdm(configs, desc=a.scene):
        r = measure(scene, lights, name, opts, a.seconds, a.max_depth)
        rows.append(r)
        tqdm.write(f"{name:8s} {str(opts):45s} {r['pass_ms']:7.1f} ms/pass  rmse@1s {r['rmse_1s']:.4f}")
    base = next(r for r in rows if r["sampler"] == "uniform")["rmse_1s"]
    for r in rows:
        r["rmse_vs_uniform"] = r["rmse_1s"] / base
    io.write_json(a.out, {"scene": a.scene, "res": [w, h], "max_depth": a.max_depth, "lights": lights.num_lights,
                          "seconds_per_config": a.seconds, "variant": mi.variant(), "results": rows})


if __name__ == "__main__":
    main()
