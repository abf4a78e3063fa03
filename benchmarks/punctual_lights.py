"""Punctual lights against triangle lights: uniform, bvh and slc passes over N spot lights and over N
triangle lights at the same positions, same resolution and depth.

The scene is a low hall (a floor and a ceiling 3 m above it, the camera inside): the N lights hang
on a grid under the ceiling and face down, either as Mitsuba ``spot`` emitters (cut-off 50°, beam
37.5°) or as one emissive mesh of N small down-facing triangles. Both are written as Mitsuba XML
and loaded as users load files (``session.Job``). Each (code, scene) pair lives in a worker process
of its own (Dr.Jit's virtual calls span every live emitter of a process, so two scenes in one
process would slow each other), and the driver asks the workers for one pass at a time, round
robin over every (code, scene, sampler): load on this shared machine then moves all of them alike.
The first two passes of each compile and are left out; the figure is the median ms per pass, and
the ratio spot / triangle per code and sampler.

``--old-src DIR`` adds workers running the code at ``DIR`` (a ``src`` folder of a git worktree of an
earlier commit) beside the current code (``--new-src``, default this checkout's), so "before" and
"after" come from the same run. The "before" of ``results/punctual_lights.json`` is the "after"
commit with ``src/slc/lights.py`` of 1c0c27b, the same file without point and spot lights as data
(every non-mesh emitter through Mitsuba's ``sample_direction``):

    git worktree add --detach /tmp/new HEAD && git worktree add --detach /tmp/old HEAD
    git -C /tmp/old checkout 1c0c27b -- src/slc/lights.py
    .venv/bin/python benchmarks/punctual_lights.py --old-src /tmp/old/src --new-src /tmp/new/src \\
        --out benchmarks/results/punctual_lights.json
"""
import argparse
import json
import os
import platform
import statistics
import sys
import tempfile
import time

import numpy as np

from pass_ab import round_robin, start

SAMPLERS = ("uniform", "bvh", "slc")
HALL = (60.0, 3.0, 40.0)   # x, height, z (metres)


def grid(n):
    """n light positions on a regular grid under the ceiling of the hall (x, z spacing ~equal)."""
    W, H, D = HALL
    nx = int(np.ceil(np.sqrt(n * W / D)))
    nz = int(np.ceil(n / nx))
    x, z = np.meshgrid((np.arange(nx) + 0.5) * W / nx, (np.arange(nz) + 0.5) * D / nz, indexing="ij")
    p = np.c_[x.ravel(), np.full(nx * nz, H - 0.05), z.ravel()][:n]
    return p


def write_scenes(folder, n, res, depth):
    """-> {"spot": xml path, "triangle": xml path}: the same hall, lights and camera."""
    W, H, D = HALL
    p = grid(n)
    w, h = res
    head = f"""<scene version="3.0.0">
  <integrator type="path"><integer name="max_depth" value="{depth}"/></integrator>
  <sensor type="perspective"><float name="fov" value="70"/>
    <transform name="to_world"><lookat origin="1, 1.6, {D / 2}" target="{W}, 0.8, {D / 2}" up="0, 1, 0"/></transform>
    <film type="hdrfilm"><integer name="width" value="{w}"/><integer name="height" value="{h}"/></film>
  </sensor>
  <shape type="rectangle"><transform name="to_world"><scale x="{W / 2}" y="{D / 2}"/>
    <rotate x="1" angle="-90"/><translate x="{W / 2}" z="{D / 2}"/></transform>
    <bsdf type="diffuse"><rgb name="reflectance" value="0.4"/></bsdf></shape>
  <shape type="rectangle"><transform name="to_world"><scale x="{W / 2}" y="{D / 2}"/>
    <rotate x="1" angle="90"/><translate x="{W / 2}" y="{H}" z="{D / 2}"/></transform>
    <bsdf type="diffuse"><rgb name="reflectance" value="0.5"/></bsdf></shape>
"""
    spots = "".join(
        f'  <emitter type="spot"><float name="cutoff_angle" value="50"/><float name="beam_width" value="37.5"/>'
        f'<rgb name="intensity" value="5"/><transform name="to_world">'
        f'<lookat origin="{x:.4f}, {y:.4f}, {z:.4f}" target="{x:.4f}, 0, {z:.4f}" up="1, 0, 0"/></transform></emitter>\n'
        for x, y, z in p)
    # Triangles of side s facing down (-y), centred on the same points; radiance for the same peak intensity.
    s = 0.1
    corners = np.array([[-s / 2, 0, -s / 3], [s / 2, 0, -s / 3], [0, 0, 2 * s / 3]])
    V = (p[:, None, :] + corners[None]).reshape(-1, 3)
    F = np.arange(3 * n).reshape(n, 3)[:, [0, 2, 1]] + 1  # wound so the normal points down
    obj = os.path.join(folder, "lights.obj")
    with open(obj, "w") as f:
        f.writelines(f"v {a:.5f} {b:.5f} {c:.5f}\n" for a, b, c in V)
        f.writelines(f"f {a} {b} {c}\n" for a, b, c in F)
    area = 0.5 * s * s
    tris = (f'  <shape type="obj"><string name="filename" value="{obj}"/><boolean name="face_normals" value="true"/>'
            f'<emitter type="area"><rgb name="radiance" value="{5 / area:.4f}"/></emitter></shape>\n')
    out = {}
    for kind, lights in (("spot", spots), ("triangle", tris)):
        out[kind] = os.path.join(folder, f"{kind}.xml")
        with open(out[kind], "w") as f:
            f.write(head + lights + "</scene>\n")
    return out


def worker(path, res, depth):
    """Serve passes of one scene: reads 'SAMPLER INDEX' lines, answers each with its ms."""
    from slc import session
    from slc.backend import dr
    from slc.render import render_pass

    job = session.Job(session.JobConfig(path, res=res, max_depth=depth, hide_emitters=True))
    integ = {s: job.integrator(s) for s in SAMPLERS}
    print("READY " + json.dumps(job.lights.summary()), flush=True)
    for line in sys.stdin:
        name, index = line.split()
        t0 = time.perf_counter()
        img = render_pass(job.scene, integ[name], 1, int(index), 1)
        dr.sync_thread()
        print(json.dumps({"ms": 1000 * (time.perf_counter() - t0), "mean": float(np.mean(img))}), flush=True)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--lights", type=int, default=1200)
    ap.add_argument("--res", default="192x128")
    ap.add_argument("--max-depth", type=int, default=3)
    ap.add_argument("--rounds", type=int, default=12, help="timed passes per (code, scene, sampler), after 2")
    ap.add_argument("--old-src", help="src folder of the earlier code to measure beside the current")
    ap.add_argument("--new-src", help="src folder of the current code (default: this checkout's)")
    ap.add_argument("--out", default="benchmarks/results/punctual_lights.json")
    ap.add_argument("--worker", help=argparse.SUPPRESS)
    a = ap.parse_args()
    res = tuple(map(int, a.res.split("x")))
    if a.worker:
        return worker(a.worker, res, a.max_depth)
    folder = tempfile.mkdtemp(prefix="punctual_")
    paths = write_scenes(folder, a.lights, res, a.max_depth)
    codes = {"current": a.new_src or os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "src")}
    if a.old_src:
        codes = {"before": os.path.abspath(a.old_src), **codes}
    procs, summaries = {}, {}
    for code, src in codes.items():
        for kind, path in paths.items():
            procs[code, kind], payload = start([__file__, "--worker", path, "--res", a.res,
                                                "--max-depth", str(a.max_depth)], src)
            summaries[f"{code}/{kind}"] = json.loads(payload)
    replies = round_robin(procs, SAMPLERS, a.rounds)
    ms = {key: [x["ms"] for x in v] for key, v in replies.items()}
    means = {key: [x["mean"] for x in v] for key, v in replies.items()}
    rows = []
    for c in codes:
        for s in SAMPLERS:
            spot, tri = statistics.median(ms[c, "spot", s]), statistics.median(ms[c, "triangle", s])
            rows.append({"code": c, "sampler": s, "spot_ms": round(spot, 1), "triangle_ms": round(tri, 1),
                         "spot_over_triangle": round(spot / tri, 2),
                         "spot_pass_ms": [round(v, 1) for v in ms[c, "spot", s]],
                         "triangle_pass_ms": [round(v, 1) for v in ms[c, "triangle", s]],
                         "spot_image_mean": statistics.fmean(means[c, "spot", s]),
                         "triangle_image_mean": statistics.fmean(means[c, "triangle", s])})
            print(f"{c:8s} {s:8s} spot {spot:7.1f} ms  triangle {tri:7.1f} ms  ratio {spot / tri:5.2f}")
    if "before" in codes:
        for s in SAMPLERS:
            b = next(r for r in rows if r["code"] == "before" and r["sampler"] == s)
            n = next(r for r in rows if r["code"] == "current" and r["sampler"] == s)
            print(f"speed-up of the spot pass, {s}: {b['spot_ms'] / n['spot_ms']:.1f}x")
    out = {"lights": a.lights, "res": list(res), "max_depth": a.max_depth, "rounds": a.rounds,
           "machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores",
           "date": time.strftime("%Y-%m-%d %H:%M"), "load_average": os.getloadavg()[0],
           "light_sets": summaries, "results": rows}
    os.makedirs(os.path.dirname(a.out) or ".", exist_ok=True)
    with open(a.out, "w") as f:
        json.dump(out, f, indent=1)


if __name__ == "__main__":
    main()
