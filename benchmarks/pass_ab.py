"""Pass time of two checkouts side by side: the same scenes and samplers, one pass at a time, round robin.

Each (code, scene) pair lives in a worker process of its own, running the code of ``--old-src`` or
``--new-src`` (``src`` folders of git worktrees), and the driver asks the workers for one pass at a
time (``--batch``: that many back to back), round robin over every (code, scene, sampler): load on a
shared machine then moves all of them alike, where two runs one after the other drift by tens of
percent. With dozens of workers, a single pass after each wait for all the others runs in a process
whose caches and threads went cold; a batch of passes runs as a render's do. The first two passes of each
compile and are left out; the figure is the median ms per pass and the ratio new / old per scene and
sampler. Each worker also keeps the variance of one pass's pixel value over all its passes (per pixel
and channel, averaged over the image; both codes render passes of the same seeds), so a row has
the ratio of rmse@1s, sqrt(variance x ms per pass), beside the ratio of time.

    git worktree add --detach /tmp/old OLD_COMMIT && git worktree add --detach /tmp/new HEAD
    .venv/bin/python benchmarks/pass_ab.py --old-src /tmp/old/src --new-src /tmp/new/src \\
        --scenes building-5k zoo-windows-0 --samplers slc --out benchmarks/results/NAME.json
"""
import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import time


def worker(scene, res, depth, specs, seed=1):
    """Serve passes of one scene: reads 'SPEC INDEX' lines, answers each with its ms; at the end of
    its input, one line: each spec's pixel variance over the passes it rendered."""
    import numpy as np

    from slc import experiments, metrics, session
    from slc.backend import dr
    from slc.render import render_pass

    job = session.Job(experiments.job_config(scene, res, depth))
    integ = {s.text: job.integrator(s.name, **s.options) for s in map(experiments.parse_spec, specs)}
    sums = {spec: [0.0, 0.0, 0] for spec in integ}
    print("READY", flush=True)
    for line in sys.stdin:
        spec, first, count = line.split()
        ms = []
        for index in range(int(first), int(first) + int(count)):  # back to back, as a render's passes
            t0 = time.perf_counter()
            img = render_pass(job.scene, integ[spec], seed, index, 1)
            dr.sync_thread()
            ms.append(1000 * (time.perf_counter() - t0))
            img = np.asarray(img, np.float64)[..., :3]
            acc = sums[spec]
            acc[0], acc[1], acc[2] = acc[0] + img, acc[1] + img * img, acc[2] + 1
        print(json.dumps({"ms": ms}), flush=True)
    print(json.dumps({spec: metrics.pass_variance(s1, s2, n) for spec, (s1, s2, n) in sums.items()}), flush=True)


def start(args, src):
    """A worker process of this script's ``args`` running the code of ``src``, once it said READY
    (its first line, optionally followed by a JSON payload) -> (process, the payload text)."""
    p = subprocess.Popen([sys.executable, *args], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
                         env={**os.environ, "PYTHONPATH": os.path.abspath(src)})
    line = p.stdout.readline()
    if not line.startswith("READY"):
        raise SystemExit(f"worker {' '.join(args)} failed to start")
    return p, line[5:].strip()


def round_robin(procs, samplers, rounds, batch=1):
    """Ask each worker (``procs``: (code, scene) -> process) for ``batch`` passes per sampler in turn,
    for rounds + 2 rounds; -> ({(code, scene, sampler): its pass times, the two compiling rounds left
    out}, {(code, scene, sampler): pixel variance over all its passes})."""
    replies = {(c, sc, s): [] for (c, sc) in procs for s in samplers}
    for r in range(rounds + 2):
        for (c, sc, s) in replies:
            p = procs[c, sc]
            p.stdin.write(f"{s} {r * batch} {batch}\n")
            p.stdin.flush()
            reply = json.loads(p.stdout.readline())
            if r >= 2:
                replies[c, sc, s].extend(reply["ms"])
        print(f"round {r + 1}/{rounds + 2}", file=sys.stderr, flush=True)
    variance = {}
    for (c, sc), p in procs.items():
        p.stdin.close()
        variance.update({(c, sc, s): v for s, v in json.loads(p.stdout.readline()).items()})
        p.wait()
    return replies, variance


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--old-src", help="src folder of the earlier code")
    ap.add_argument("--new-src", help="src folder of the later code")
    ap.add_argument("--scenes", nargs="+", help="scene names (built-ins, zoo-KIND-SEED)")
    ap.add_argument("--samplers", nargs="+", default=["slc"], help="sampler specs, NAME[:opt=val,...] (default: slc)")
    ap.add_argument("--res", default="160x90", help="WxH (default: 160x90)")
    ap.add_argument("--max-depth", type=int, default=3, help="path vertices (default: 3)")
    ap.add_argument("--rounds", type=int, default=12, help="timed rounds per (code, scene, sampler), after 2 (default: 12)")
    ap.add_argument("--batch", type=int, default=1,
                    help="passes per round, back to back in one worker as a render's are (default: 1; with many "
                         "workers, one pass after each wait for the others measures a process whose caches and "
                         "threads went cold)")
    ap.add_argument("--seed", type=int, default=1,
                    help="render seed of every pass (default: 1; both codes render the same seeds, so on a "
                         "heavy-tailed scene their variances move together from run to run: another seed is "
                         "another sample)")
    ap.add_argument("--out", help="JSON file")
    ap.add_argument("--worker", help=argparse.SUPPRESS)
    a = ap.parse_args()
    res = tuple(map(int, a.res.split("x")))
    if a.worker:
        return worker(a.worker, res, a.max_depth, a.samplers, a.seed)
    if not (a.old_src and a.new_src and a.scenes and a.out):
        ap.error("--old-src, --new-src, --scenes and --out are required")
    codes = {"old": os.path.abspath(a.old_src), "new": os.path.abspath(a.new_src)}
    procs = {(code, scene): start([__file__, "--worker", scene, "--res", a.res, "--max-depth", str(a.max_depth),
                                   "--seed", str(a.seed), "--samplers", *a.samplers], src)[0]
             for code, src in codes.items() for scene in a.scenes}
    ms, variance = round_robin(procs, a.samplers, a.rounds, a.batch)
    rows = []
    for sc in a.scenes:
        for s in a.samplers:
            old, new = statistics.median(ms["old", sc, s]), statistics.median(ms["new", sc, s])
            v_old, v_new = variance["old", sc, s], variance["new", sc, s]
            var_ratio = v_new / v_old if v_old > 0 else float("nan")
            rows.append({"scene": sc, "sampler": s, "old_ms": round(old, 1), "new_ms": round(new, 1),
                         "new_over_old": round(new / old, 3), "old_pixel_variance": v_old, "new_pixel_variance": v_new,
                         "variance_new_over_old": round(var_ratio, 3),
                         "rmse_at_1s_new_over_old": round((var_ratio * new / old) ** 0.5, 3),
                         "old_pass_ms": [round(v, 1) for v in ms["old", sc, s]],
                         "new_pass_ms": [round(v, 1) for v in ms["new", sc, s]]})
            print(f"{sc:16s} {s:10s} old {old:7.1f} ms  new {new:7.1f} ms  new/old {new / old:5.3f}  "
                  f"variance {var_ratio:5.3f}  rmse@1s {rows[-1]['rmse_at_1s_new_over_old']:5.3f}")
    out = {"old_src": a.old_src, "new_src": a.new_src, "res": list(res), "max_depth": a.max_depth,
           "rounds": a.rounds, "batch": a.batch, "seed": a.seed, "machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores",
           "date": time.strftime("%Y-%m-%d %H:%M"), "load_average": os.getloadavg()[0], "results": rows}
    os.makedirs(os.path.dirname(a.out) or ".", exist_ok=True)
    with open(a.out, "w") as f:
        json.dump(out, f, indent=1)


if __name__ == "__main__":
    main()
