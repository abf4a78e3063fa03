"""Path-tracing throughput of ``slc_path`` against the bare ``scene.ray_test`` rate, same run.

For each scene and light sampler: passes per second of the progressive driver (1 spp per pass,
the first pass, which compiles, excluded; from the median pass time, which other load on a shared
machine disturbs least, with the mean beside it), and rays per second. The integrator does not
count its rays, so the count per pass is *measured* by tracing the same paths' topology: camera rays,
then BSDF-sampled continuations with the integrator's stopping rule (miss, ``max_depth``, zero
pdf or throughput; Russian roulette never starts below ``rr_depth`` = ``max_depth``). Per path
vertex the integrator casts one closest-hit ray, and at every vertex that continues one shadow
ray per light-sampler slot (masked lanes included, so an upper bound where a connection is
rejected before its ray_test, e.g. a light behind the point). Then ``ray_test`` alone: 1M shadow
rays from camera-visible points to uniformly chosen points on uniformly chosen lights, timed with
``dr.eval`` + ``dr.sync_thread`` after a warm-up, one batch after every render pass so that both
see the same load; the ratio (renderer rays/s over bare ray_test rays/s, per round, median) says
how close the renderer gets to the ray-tracing core on the same scene and machine. For context,
preliminary closest hits of the 1M camera rays are timed once per scene.

    .venv/bin/python benchmarks/throughput.py [--out benchmarks/results/throughput.json]
"""
import argparse
import json
import os
import platform
import statistics
import sys
import time

import numpy as np

from slc import integrators  # noqa: F401 - registers slc_path
from slc import render, samplers, scenes
from slc.backend import dr, mi
from slc.lights import LightSet

MAX_DEPTH = 5


def count(mask):
    return int(np.count_nonzero(np.array(mask)))


def camera_rays(scene, n, seed):
    """n camera rays through uniformly random film positions."""
    sensor = scene.sensors()[0]
    s = mi.load_dict({"type": "independent"})
    s.seed(seed, n)
    ray, _ = sensor.sample_ray(0.0, 0.5, s.next_2d(), s.next_2d())
    return ray, s


def rays_per_sample(scene, slots, n=1 << 18, seed=1):
    """Mean closest-hit and shadow rays per camera sample, tracing paths like slc_path does."""
    ray, s = camera_rays(scene, n, seed)
    active = dr.full(mi.Bool, True, n)
    ctx = mi.BSDFContext()
    hits = shadows = 0
    for depth in range(MAX_DEPTH):
        hits += count(active)
        si = scene.ray_intersect(ray, active)
        nxt = active & si.is_valid() & (depth + 1 < MAX_DEPTH)
        bsdf = si.bsdf(ray)
        shadows += slots * count(nxt & mi.has_flag(bsdf.flags(), mi.BSDFFlags.Smooth))
        bs, w = bsdf.sample(ctx, si, s.next_1d(), s.next_2d(), nxt)
        ray = si.spawn_ray(si.to_world(bs.wo))
        active = nxt & (bs.pdf > 0) & (dr.max(w) > 0)
        dr.eval(ray, active)
    return hits / n, shadows / n


class BareRayTest:
    """n shadow rays between camera-visible points and random points on uniformly chosen lights."""

    def __init__(self, scene, lights, n=1_000_000, seed=2):
        self.scene = scene
        ray, s = camera_rays(scene, n, seed)
        si = scene.ray_intersect(ray)
        N = lights.num_lights
        j = dr.minimum(mi.UInt32(s.next_1d() * N), N - 1)
        u = s.next_2d()
        su = dr.sqrt(u.x)
        p0, p1, p2, *_ = lights.triangle(j, mi.Bool(True))
        y = p0 * (1 - su) + p1 * (su * (1 - u.y)) + p2 * (su * u.y)
        self.valid = si.is_valid()
        self.shadow = si.spawn_ray_to(y)
        self.camera, self.camera_size = ray, n
        dr.eval(self.shadow, self.valid, self.camera)
        self.rays = count(self.valid)
        self.occluded_fraction = count(scene.ray_test(self.shadow, self.valid) & self.valid) / self.rays  # warm-up
        dr.eval(scene.ray_intersect_preliminary(self.camera).t)

    def seconds(self):
        """One timed ray_test over all rays."""
        return timed(lambda: self.scene.ray_test(self.shadow, self.valid))

    def closest_hit_seconds(self):
        return timed(lambda: self.scene.ray_intersect_preliminary(self.camera).t)


def timed(fn):
    """Seconds of ``fn()`` evaluated (lazy Dr.Jit work included)."""
    dr.sync_thread()
    t0 = time.perf_counter()
    dr.eval(fn())
    dr.sync_thread()
    return time.perf_counter() - t0


def interleaved(scene, integ, bare, seconds):
    """Alternate one render pass and one bare ray_test batch until ``seconds`` have passed, so
    that both see the same machine load; -> per-round pass and ray_test seconds."""
    acc = render.render(scene, integ, spp=1, seed=0, progress=False)  # warm-up: compiles
    first, passes, tests = acc.passes, [], []
    start = time.perf_counter()
    while time.perf_counter() - start < seconds or len(passes) < 5:
        render.render(scene, integ, spp=acc.passes + 1, seed=0, progress=False, acc=acc)
        passes.append(acc.pass_seconds[-1])
        tests.append(bare.seconds())
    return np.array(passes), np.array(tests), int(sum(acc.kernels_compiled[first:]))


def cpu_name():
    try:
        with open("/proc/cpuinfo") as f:
            return next(line.split(":", 1)[1].strip() for line in f if line.startswith("model name"))
    except (OSError, StopIteration):
        return platform.processor()


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", default=os.path.join(os.path.dirname(__file__), "results", "throughput.json"))
    ap.add_argument("--scenes", default="building-5k,building-59k")
    ap.add_argument("--samplers", default="uniform,power")
    ap.add_argument("--res", default="320x180")
    ap.add_argument("--seconds", type=float, default=6.0, help="timed rendering per scene and sampler")
    args = ap.parse_args(argv)
    w, h = map(int, args.res.split("x"))
    results, load_start = [], os.getloadavg()[0]
    for name in args.scenes.split(","):
        t0 = time.perf_counter()
        scene = scenes.load(name, (w, h))
        lights = LightSet(scene)
        load_s = time.perf_counter() - t0
        bare = BareRayTest(scene, lights)
        hit_s = statistics.median(bare.closest_hit_seconds() for _ in range(5))
        print(f"{name}: {lights.num_lights} lights, loaded in {load_s:.1f} s", flush=True)
        for sname in args.samplers.split(","):
            ls = samplers.make(sname, lights)
            integ = mi.load_dict({"type": "slc_path", "max_depth": MAX_DEPTH, "rr_depth": MAX_DEPTH,
                                  "light_sampler": sname})
            integ.prepare(scene, light_sampler=ls, lights=lights)
            pass_s, test_s, compiled = interleaved(scene, integ, bare, args.seconds)
            hits, shadows = rays_per_sample(scene, ls.slots)
            per_pass = w * h * (hits + shadows)
            pps = 1.0 / float(np.median(pass_s))  # medians: robust to other load on a shared machine
            bare_rate = bare.rays / float(np.median(test_s))
            ratio = float(np.median(per_pass / pass_s / (bare.rays / test_s)))  # per round, then median
            r = {"scene": name, "sampler": sname, "lights": lights.num_lights, "width": w, "height": h,
                 "spp_per_pass": 1, "max_depth": MAX_DEPTH, "passes": len(pass_s), "seconds": float(pass_s.sum()),
                 "passes_per_s": pps, "passes_per_s_mean": len(pass_s) / float(pass_s.sum()),
                 "closest_hit_rays_per_sample": hits, "shadow_rays_per_sample": shadows,
                 "rays_per_pass": per_pass, "rays_per_s": per_pass * pps,
                 "kernels_compiled_timed_passes": compiled,
                 "bare_ray_test": {"rays": bare.rays, "batches": len(test_s), "rays_per_s": bare_rate,
                                   "occluded_fraction": bare.occluded_fraction,
                                   "closest_hit_preliminary_rays_per_s": bare.camera_size / hit_s},
                 "ratio_to_bare_ray_test": ratio,
                 "scene_load_and_light_extraction_s": load_s}
            results.append(r)
            print(f"  {sname:8s} {r['passes_per_s']:6.2f} passes/s  {r['rays_per_s'] / 1e6:6.2f} M rays/s "
                  f"({hits:.2f} hit + {shadows:.2f} shadow rays/sample)  bare ray_test {bare_rate / 1e6:.2f} M/s  "
                  f"ratio {ratio:.3f}",
                  flush=True)
    doc = {"load_average_1min": {"start": load_start, "end": os.getloadavg()[0]},
           "machine": {"cpu": cpu_name(), "threads": os.cpu_count(), "variant": mi.variant(),
                       "mitsuba": mi.__version__, "drjit": dr.__version__, "python": sys.version.split()[0]},
           "results": results}
    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    with open(args.out, "w") as f:
        json.dump(doc, f, indent=2)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
