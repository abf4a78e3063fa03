"""Choose stochastic light culling's defaults (xi mode, tolerance, k, reservoir) by measurement.

For each scene and sampler spec, passes are rendered for a fixed wall-clock time in this process;
the error of the running mean is estimated without a reference from the per-pixel sample
variance of the passes, scaled to one second: rmse@1s = sqrt(mean_pixels(Var_pass) * t_pass)
(``metrics.pass_variance``, ``metrics.rmse_at_1s``; t_pass the median pass time after the first)
(every sampler here is unbiased, so its error is all variance; for ``xi=rqmc`` the passes are
not independent and this is the per-pass variance, an upper bound on its equal-time error).
Also measured: the pass swing (relative standard deviation of the per-pass image means) and, for
slc, a walk profile at the camera's first hits: nodes visited, survivors, points with none, the
per-pass refit and the walk's time. Emitters are hidden from the camera. Round-robin over the
specs in slices, so a change of machine load hits every spec alike. Compare ratios.

Specs: ``NAME`` or ``NAME:key=value,key=value`` (``slc:xi=hierarchical,tolerance=auto,k=2``).

    python benchmarks/slc_tuning.py --scenes building-5k,room-5k --seconds 6 --out benchmarks/results/slc_tuning.json
"""
import argparse
import time

import numpy as np
from tqdm import tqdm

from slc import integrators# noqa: F401
from slc import fileio, metrics, samplers, scenes
from slc.experiments import parse_spec
from slc.backend import dr, mi
from slc.lights import LightSet
from slc.render import pass_seed
from slc.samplers.slc import pilot_points

DEFAULT_SPECS = ("uniform;power;bvh;slc:xi=independent,tolerance=1;slc:xi=rqmc,tolerance=1;"
                 "slc:xi=hierarchical,tolerance=1;slc:xi=independent,tolerance=auto;"
                 "slc:xi=rqmc,tolerance=auto;slc:xi=hierarchical,tolerance=auto")


def walk_profile(scene, ls, passes=4):
    """Nodes visited, survivors and timings of the walk alone at camera first hits (4096 points)."""
    pts = pilot_points(scene, 4096)
    x = mi.Point3f(*(mi.Float(pts[:, i].astype(np.float32)) for i in range(3)))
    smp = mi.load_dict({"type": "independent"})
    refit, walk, nodes, surv = [], [], [], []
    for p in range(passes + 1):
        t0 = time.perf_counter()
        ls.begin_pass(0, 100 + p)
        if ls.tree is not None:
            dr.eval(ls.tree.node_radius)
        dr.sync_thread()
        t1 = time.perf_counter()
        smp.seed(dr.opaque(mi.UInt32, p), len(pts))  # opaque: a literal seed would recompile the walk
        state, visited = ls.survivors(x, smp, mi.Bool(True))
        dr.eval(state[0], visited)
        dr.sync_thread()
        t2 = time.perf_counter()
        if p:  # the first compiles
            refit.append(t1 - t0), walk.append(t2 - t1)
            nodes.append(np.array(visited)), surv.append(np.array(state[0]))
    n, s = np.concatenate(nodes), np.concatenate(surv)
    return {"refit_ms": 1000 * float(np.median(refit)), "walk_ms_4096_points": 1000 * float(np.median(walk)),
            "nodes_visited_mean": float(n.mean()), "nodes_visited_p95": float(np.percentile(n, 95)),
            "survivors_mean": float(s.mean()), "survivors_zero_fraction": float(np.mean(s == 0))}


class Run:
    """One spec on one scene: an integrator and running sums over its passes."""

    def __init__(self, scene, lights, spec, max_depth):
        self.spec = spec
        parsed = parse_spec(spec)
        self.name, self.opts = parsed.name, parsed.options
        t0 = time.perf_counter()
        self.ls = samplers.make(self.name, lights, scene=scene, **self.opts)
        self.setup_seconds = time.perf_counter() - t0
        self.integ = mi.load_dict({"type": "slc_path", "max_depth": max_depth, "light_sampler": self.name,
                                   "hide_emitters": True})
        self.integ.prepare(scene, light_sampler=self.ls, lights=lights)
        self.scene, self.n, self.s, self.s2, self.walls, self.means = scene, 0, None, None, [], []

    def step(self, seed=0):
        t0 = time.perf_counter()
        self.integ.begin_pass(seed, self.n)
        img = np.array(mi.render(self.scene, integrator=self.integ, spp=1, seed=pass_seed(seed, self.n)), np.float64)
        self.walls.append(time.perf_counter() - t0)
        self.s = img if self.s is None else self.s + img
        self.s2 = img * img if self.s2 is None else self.s2 + img * img
        self.means.append(float(img[..., :3].mean()))
        self.n += 1

    def result(self):
        n, walls = self.n, self.walls[1:]  # the first pass compiles
        pass_seconds = float(np.median(walls))
        means = np.array(self.means)
        out = {"spec": self.spec, "sampler": self.name, "options": self.opts, "passes": n,
               "pass_ms": 1000 * float(np.median(walls)), "setup_seconds": self.setup_seconds,
               "rmse_1s": metrics.rmse_at_1s(metrics.pass_variance(self.s, self.s2, n), pass_seconds),
               "pass_swing": float(means.std(ddof=1) / means.mean()), "image_mean": float(means.mean()),
               "sampler_stats": self.ls.stats()}
        if self.name == "slc":
            out.update(walk_profile(self.scene, self.ls))
        return out


def measure_scene(name, res, specs, seconds, max_depth, min_passes=12):
    scene = scenes.load(name, res)
    lights = LightSet(scene)
    runs = [Run(scene, lights, s, max_depth) for s in specs]
    for r in runs:
        r.step()  # compile
    slices = 4
    for _ in tqdm(range(slices), desc=name, leave=False):
        for r in runs:
            t0 = time.perf_counter()
            while time.perf_counter() - t0 < seconds / slices or r.n < min_passes * (_ + 1) // slices:
                r.step()
    rows = [r.result() for r in runs]
    base = next((r["rmse_1s"] for r in rows if r["sampler"] == "uniform"), None)
    for r in rows:
        if base:
            r["rmse_1s_vs_uniform"] = r["rmse_1s"] / base
        tqdm.write(f"{name:13s} {r['spec']:42s} {r['pass_ms']:7.1f} ms  rmse@1s {r['rmse_1s']:.4g}"
                   f"  /uni {r.get('rmse_1s_vs_uniform', float('nan')):.2f}  swing {r['pass_swing']:.2f}"
                   + (f"  nodes {r['nodes_visited_mean']:.0f} surv {r['survivors_mean']:.2f}"
                      f" eps {r['sampler_stats']['tolerance']:.3g}" if r["sampler"] == "slc" else ""))
    return {"scene": name, "lights": lights.num_lights, "results": rows}


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenes", default="building-5k,building-59k,room-5k")
    ap.add_argument("--specs", default=DEFAULT_SPECS, help="sampler specs separated by ';'")
    ap.add_argument("--res", default="320x180")
    ap.add_argument("--seconds", type=float, default=6.0, help="render time per spec and scene")
    ap.add_argument("--max-depth", type=int, default=5)
    ap.add_argument("--out", default="benchmarks/results/slc_tuning.json")
    a = ap.parse_args()
    res = tuple(map(int, a.res.split("x")))
    specs = [s for s in a.specs.split(";") if s]
    rows = []
    for name in a.scenes.split(","):
        rows.append(measure_scene(name, res, specs, a.seconds, a.max_depth))
        fileio.write_json(a.out, {"res": list(res), "max_depth": a.max_depth, "seconds_per_spec": a.seconds,
                              "variant": mi.variant(), "threads": dr.thread_count(), "scenes": rows})


if __name__ == "__main__":
    main()
