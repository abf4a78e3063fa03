"""``slc reproduce``: the talk's RESULTS slides, measured again on this machine, as a report.

Runs two experiments from ``slc.experiments`` (the same code as the benchmarks) and writes
DIR/report.md, the figures it links and DIR/results.json (every measured number). The talk's
figures are constants here; every other number in the report comes from this run. The report is
written last, so a report on disk is always a finished one.
"""
import argparse
import datetime
import os
import platform
import time
from types import SimpleNamespace

import numpy as np

from slc import values as A
from slc import experiments, fileio
from slc.backend import dr, mi
from slc.samplers import slc as slc_sampler
from slc.vpl.interleave import PERIOD

#: The talk's (Tokuyoshi & Harada, CEDEC 2016) figures: 65,536 VPLs, 1920x1152, eps_max 0.0005,
#: AMD Radeon R9 290X; path tracing on the GPU after 2 min.
TALK_VPL = {"vpls": 65536, "res": (1920, 1152), "tolerance": 0.0005,
            "shading_ms": {"none": 44.4, "slc": 2.87, "clamp": 2.87},
            "total_ms": {"none": 48.5, "slc": 7.0, "clamp": 7.0},
            "rmse": {"none": 0.0017, "slc": 0.0026, "clamp": 0.0377}}
TALK_PT = {"building-5k": {"lights": "5,000", "uniform": 0.0749, "slc": 0.0464},
           "building-59k": {"lights": "59,000", "uniform": 0.0355, "slc": 0.0203}}
TALK_PT_SECONDS = 120

VPL_SCENE = "vpl-room"
PT_SAMPLERS = ("uniform", "power", "bvh", "slc")
PT_MAX_DEPTH = 5
#: Committed figures stay small: images wider than this are box-downsampled for the PNG.
PNG_WIDTH = 640

#: Sizes of each configuration (on this 2-core machine: full 59-63 min on 2026-12-17, quick a few
#: minutes, tiny ~20 s for the test).
PRESETS = {
    "full": {"pt_res": (320, 180), "pt_seconds": 20.0, "reference_passes": 5000,
             "vpl_res": (1920, 1152), "vpls": (1024, 4096, 16384, 65536), "frames": 3},
    "quick": {"pt_res": (160, 90), "pt_seconds": 8.0, "reference_passes": 512,
              "vpl_res": (480, 288), "vpls": (1024, 4096, 16384), "frames": 3},
    "tiny": {"pt_res": (32, 18), "pt_seconds": 0.5, "reference_passes": 8,
             "vpl_res": (80, 48), "vpls": (1024, 4096), "frames": 1},
}

#: The report's section headings, in order (the test checks each is present).
SECTIONS = ("Setup", "VPL global illumination", "Indirect light before and after filtering",
            "Equal-time images: SLC and clamped ranges", "Path tracing with many triangle lights",
            "Convergence", "Ours vs the talk", "What differs from the talk")

_PATTERN = f"{PERIOD}×{PERIOD}"  # the interleave pattern, as the report writes it
METHOD_NAMES = {"none": "no culling", "slc": "stochastic light culling", "slc_dithered": "SLC, dithered ξ (ours)",
                "clamp": "clamped ranges"}


def add_arguments(p):
    def opt(name, key, type_, show, help_):
        p.add_argument(name, type=type_, default=argparse.SUPPRESS,  # absent: the preset's value
                       help=f"{help_} (default: {show(PRESETS['full'][key])}; --quick: {show(PRESETS['quick'][key])})")

    p.add_argument("--quick", action="store_true", help="the small configuration (under 10 minutes on 2 cores)")
    p.add_argument("--tiny", action="store_true", help=argparse.SUPPRESS)  # the test's configuration
    p.add_argument("--out", default="out/reproduce", help="output directory (report.md, figures, results.json)")
    opt("--pt-res", "pt_res", A.resolution, _res_text, "path tracing image size")
    opt("--pt-seconds", "pt_seconds", A.positive_float, str, "path tracing render time per sampler, seconds")
    opt("--reference-passes", "reference_passes", A.positive_int, str, "passes of each path tracing reference")
    opt("--vpl-res", "vpl_res", A.resolution, _res_text, "VPL image size")
    opt("--vpls", "vpls", _counts, _counts_text, "VPL counts (RSM texels), comma-separated")
    opt("--frames", "frames", A.positive_int, str, "timed VPL frames per method and count (after one warm-up)")


def _counts(text):
    return tuple(A.positive_int(t) for t in text.split(","))


def _counts_text(counts):
    return ",".join(map(str, counts))


def _res_text(res):
    return f"{res[0]}x{res[1]}"


def config(args):
    """The preset named by --quick / --tiny, with any size given on the command line instead."""
    name = "tiny" if args.tiny else "quick" if args.quick else "full"
    cfg = {k: getattr(args, k, v) for k, v in PRESETS[name].items()}
    return SimpleNamespace(name=name, **cfg)


def machine():
    """What the numbers were measured on."""
    cpu = platform.processor() or "unknown"
    try:
        with open("/proc/cpuinfo") as f:
            cpu = next((ln.split(":", 1)[1].strip() for ln in f if ln.startswith("model name")), cpu)
    except OSError:
        pass
    return {"cpu": cpu, "cores": os.cpu_count(), "threads": dr.thread_count(), "variant": mi.variant(),
            "mitsuba": mi.__version__, "drjit": dr.__version__, "numpy": np.__version__,
            "python": platform.python_version(), "platform": platform.platform()}


def _halves(p):
    """How the report names a path tracing reference's samplers."""
    return " and ".join(f"`{x}`" for x in p["reference_samplers"])


def run(args):
    cfg = config(args)
    out = args.out
    fileio.check_writable(os.path.join(out, "report.md"))
    started = datetime.datetime.now(datetime.timezone.utc)
    load = {"start": os.getloadavg()[0]}
    t0 = time.perf_counter()
    vpl = experiments.vpl_table(VPL_SCENE, cfg.vpl_res, cfg.vpls, cfg.frames, TALK_VPL["tolerance"], out,
                                png_width=PNG_WIDTH)
    t1 = time.perf_counter()
    pt = [experiments.pt_equal_time(scene, PT_SAMPLERS, cfg.pt_res, cfg.pt_seconds, PT_MAX_DEPTH,
                                    cfg.reference_passes, out, exr=False, slc_options=slc_sampler.PAPER)
          for scene in TALK_PT]
    t2 = time.perf_counter()
    load["end"] = os.getloadavg()[0]
    results = {"config": vars(cfg), "machine": machine(), "date": started.isoformat(timespec="seconds"),
               "load_average_1min": load, "seconds": {"vpl": t1 - t0, "pt": t2 - t1, "total": t2 - t0},
               "slc_defaults": dict(slc_sampler.PAPER),  # the talk's rows: the paper's method
               "pt_max_depth": PT_MAX_DEPTH, "vpl": vpl, "pt": pt}
    fileio.write_json(os.path.join(out, "results.json"), results)
    fileio.write_bytes(os.path.join(out, "report.md"), report(results).encode(), ".md")
    print(f"{os.path.join(out, 'report.md')}: {cfg.name} configuration in {(t2 - t0) / 60:.1f} min")
    return 0


# --- the report ---------------------------------------------------------------------------------

def _f(x, digits=3):
    """A measured number with ``digits`` significant digits (never scientific for ms or RMSE)."""
    if not np.isfinite(x):
        return str(x)  # shown as nan / inf, so that a bad measurement is seen (and fails the test)
    if abs(x) >= 10 ** digits:
        return f"{x:,.0f}"
    return f"{x:.{max(digits - 1 - int(np.floor(np.log10(abs(x)))), 0) if x else digits}f}"


def _table(header, rows):
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return "\n".join(lines) + "\n"


def _size(res):
    return f"{res[0]}×{res[1]}"


def _img(path, alt):
    return f"![{alt}]({path})"


def _ours(big):
    """Our VPL figures at the largest count, keyed like ``TALK_VPL``."""
    M = big["methods"]
    return {k: {"shading_ms": M[k]["timings_ms"]["shading"], "total_ms": M[k]["timings_ms"]["total"],
                "rmse": M[k]["rmse"]} for k in experiments.VPL_METHODS}


def _title(r):
    """The heading and what this run was."""
    cfg = SimpleNamespace(**r["config"])
    return ["# Stochastic light culling: the talk's results, measured again\n",
            f"`slc reproduce{' --quick' if cfg.name == 'quick' else ''}` ({cfg.name} configuration), {r['date']}, "
            f"{r['seconds']['total'] / 60:.1f} min. Tokuyoshi & Harada, *Stochastic Light Culling*, CEDEC 2016 / "
            "JCGT 5(1) 2016: the RESULTS slides of the talk, each beside our measurement. Every number not marked "
            "*talk* was measured by this run (all of them are in `results.json`).\n"]


def _setup(r):
    """The machine, versions, load and every size of this run."""
    cfg, m, vpl, pt = SimpleNamespace(**r["config"]), r["machine"], r["vpl"], r["pt"]
    pt_scenes = ", ".join(f"`{p['scene']}`" for p in pt)
    s = []
    s.append(_table(["", ""], [
        ["CPU", m["cpu"]], ["cores / Dr.Jit threads", f"{m['cores']} / {m['threads']}"],
        ["Mitsuba variant", f"`{m['variant']}`"],
        ["versions", f"mitsuba {m['mitsuba']}, drjit {m['drjit']}, numpy {m['numpy']}, python {m['python']}"],
        ["date (UTC)", r["date"]],
        ["1-min load average, start / end", "{start:.2f} / {end:.2f}".format(**r["load_average_1min"])],
        ["VPL: scene, resolution", f"`{vpl['scene']}`, {_size((vpl['width'], vpl['height']))}"],
        ["VPL: counts (RSM texels) / VPLs in the spot cone",
         ", ".join(f"{c['vpls_requested']:,} / {c['vpls']:,}" for c in vpl["counts"])],
        ["VPL: ε_max, exposure, timed frames", f"{vpl['tolerance']}, {vpl['exposure']}, {vpl['frames']} per method "
                                               "and count (after one untimed warm-up)"],
        ["VPL: wall time", f"{r['seconds']['vpl']:.0f} s"],
        ["PT: scenes, resolution, max depth", f"{pt_scenes}, "
                                              f"{_size(cfg.pt_res)}, {r['pt_max_depth']}"],
        ["PT: time per sampler, reference", f"{cfg.pt_seconds:g} s; {pt[0]['reference_passes']} passes of "
                                            f"{_halves(pt[0])} (two independent halves)"],
        ["PT: SLC settings", f"k = {r['slc_defaults']['k']}, tolerance = {r['slc_defaults']['tolerance']}"],
        ["PT: wall time", f"{r['seconds']['pt']:.0f} s"],
    ]))
    return s


def _vpl(r):
    """The talk's VPL table beside ours, every VPL count, and where the frame time goes."""
    vpl, big = r["vpl"], r["vpl"]["counts"][-1]
    M, ours, talk_n = big["methods"], _ours(big), TALK_VPL["vpls"]
    same_n = big["vpls_requested"] == talk_n
    s = []
    s.append("One-bounce indirect light from the VPLs of the spot light's reflective shadow map, "
             f"{_PATTERN} interleaved sampling, tiled culling, geometry-aware denoising. RMSE of the final image × exposure against the "
             "exact VPL sum (every VPL at every pixel, no culling, no interleaving, no filtering). Clamped ranges "
             "are calibrated to shade as many lights per pixel as SLC (the talk's \"same time\"). Times are "
             f"medians over {vpl['frames']} frame(s). Ours at {big['vpls_requested']:,} requested VPLs "
             f"({big['vpls']:,} in the cone), {_size((vpl['width'], vpl['height']))}; *talk* at {talk_n:,} VPLs, "
             f"{_size(TALK_VPL['res'])}, R9 290X."
             + ("" if same_n else f" **This configuration's largest count is not the talk's {talk_n:,}: compare "
                                  f"the ratios with care.**") + "\n")
    rows = [[METHOD_NAMES[k]] + [cell for q in ("shading_ms", "total_ms", "rmse")
                                 for cell in ((_f(ours[k][q]), TALK_VPL[q][k], _f(ours[k][q] / TALK_VPL[q][k]))
                                              if k in TALK_VPL[q] else (_f(ours[k][q]), "—", "—"))]
            for k in experiments.VPL_METHODS]
    s.append(_table(["method", "shading ms", "*talk*", "ours / talk", "total ms", "*talk*", "ours / talk",
                     "RMSE", "*talk*", "ours / talk"], rows))
    s.append("\nEvery VPL count (ours):\n\n")
    rows = [[f"{c['vpls_requested']:,}", f"{c['vpls']:,}", METHOD_NAMES[k], _f(x["timings_ms"]["shading"]),
             _f(x["timings_ms"]["total"]), _f(x["rmse"]), _f(x["lights_per_pixel"]), _f(x["list_entries_per_pixel"]),
             _f(c["reference_seconds"])]
            for c in vpl["counts"] for k, x in ((k, c["methods"][k]) for k in experiments.VPL_METHODS)]
    s.append(_table(["VPLs requested", "VPLs", "method", "shading ms", "total ms", "RMSE", "lights / pixel",
                     "list entries / pixel", "exact sum s"], rows))
    s.append("\n*lights / pixel*: VPLs shaded per covered pixel; *list entries / pixel*: entries of its tile's light "
             "list that a pixel loops over (the shading work); *exact sum s*: what computing the reference took "
             "(read from the cache when an earlier run computed it).\n")
    stages = [k for k in M["slc"]["timings_ms"] if k != "total"]
    s.append(f"\nWhere the frame time goes at {big['vpls_requested']:,} VPLs (ms, ours):\n\n")
    s.append(_table(["method"] + stages + ["total"],
                    [[METHOD_NAMES[k]] + [_f(M[k]["timings_ms"][st]) for st in stages + ["total"]]
                     for k in experiments.VPL_METHODS]))
    return s


def _filtering(r):
    """The largest count's indirect light before and after filtering, and its final images."""
    vpl, big = r["vpl"], r["vpl"]["counts"][-1]
    M, im = big["methods"], big["images"]
    s = []
    s.append(f"{big['vpls_requested']:,} VPLs, PNG × exposure {vpl['exposure']} (sRGB), shown at most "
             f"{PNG_WIDTH} pixels wide. Before filtering, the {_PATTERN} interleave pattern is visible; the filter "
             "removes it.\n\n")
    s.append(_table([METHOD_NAMES[k] for k in experiments.VPL_METHODS], [
        [_img(im[f"raw_{k}"], f"raw {k}") + f"<br>before filtering: shading {_f(M[k]['timings_ms']['shading'])} ms"
         for k in experiments.VPL_METHODS],
        [_img(im[f"filtered_{k}"], f"filtered {k}") + "<br>after filtering" for k in experiments.VPL_METHODS],
        [_img(im[f"final_{k}"], f"final {k}") + f"<br>final (direct + albedo × indirect): total "
         f"{_f(M[k]['timings_ms']['total'])} ms, RMSE {_f(M[k]['rmse'])}" for k in experiments.VPL_METHODS],
    ]))
    s.append(f"\nThe exact VPL sum (reference): {_img(im['reference'], 'reference')}\n")
    return s


def _equal_time_images(r):
    """SLC and clamped ranges at equal work, at every VPL count."""
    vpl = r["vpl"]
    s = []
    s.append("The clamped range is chosen to shade as many lights per pixel as SLC (equal work, the talk's equal "
             "time); the measured shading times are under the images. Where clamped ranges take longer, it is "
             "because their ranges are all mid-sized and the tiles list more of them, which favours the baseline. "
             "Clamped ranges lose the light beyond the range (darker, a bias that grows with the VPL count); "
             "SLC's error is noise that the filter and the next frames average out.\n\n")
    shown = [k.removeprefix("final_") for k in experiments.EQUAL_TIME_IMAGES]
    s.append(_table(["VPLs"] + [METHOD_NAMES[k] for k in shown], [
        [f"{c['vpls_requested']:,}"] + [_img(c["images"][f"final_{k}"], k) + "<br>shading {} ms, RMSE {}".format(
            _f(c["methods"][k]["timings_ms"]["shading"]), _f(c["methods"][k]["rmse"])) for k in shown]
        for c in vpl["counts"]]))
    return s


def _path_tracing(r):
    """Per scene: every sampler's equal-time RMSE beside the talk's, its images and SLC's tree walk."""
    cfg, pt = SimpleNamespace(**r["config"]), r["pt"]
    s = []
    s.append(f"Progressive path tracing (max depth {r['pt_max_depth']}, next-event estimation with one light "
             f"sampler), every sampler for {cfg.pt_seconds:g} s in this process, RMSE in linear radiance against "
             f"the reference, whose two halves are rendered by {_halves(pt[0])} with other seeds (two samplers, "
             "so that a bias of either would show as a disagreement of the halves rather than hide in the "
             "reference). The reference's own RMSE is estimated from the halves "
             "(|A − B| / 2); a measured RMSE contains it in quadrature, so the column \"RMSE, reference error "
             "removed\" is √(RMSE² − ref²). Emitters are hidden from the camera: the pixel-coverage noise of "
             "small visible lights is the same for every light sampler and would only blur the comparison. "
             f"*Talk*: uniform vs SLC on its GPU after {TALK_PT_SECONDS // 60} min (no power or BVH figures).\n")
    for p in pt:
        by = {x["sampler"]: x for x in p["results"]}
        talk = TALK_PT[p["scene"]]
        s.append(f"\n### `{p['scene']}`: {p['lights']:,} triangle lights (*talk*: {talk['lights']})\n\n")
        s.append(f"Reference: {p['reference_passes']} passes, its RMSE estimate {_f(p['reference_rmse'])}.\n\n")
        rows = []
        for name in PT_SAMPLERS:
            x = by[name]
            rows.append([name, x["passes"], _f(x["pass_ms"]), _f(x["rmse"]),
                         _f(np.sqrt(x["rmse"] ** 2 - p["reference_rmse"] ** 2))
                         if x["rmse"] > p["reference_rmse"] else "below the reference's error",
                         _f(x["rmse"] / by["uniform"]["rmse"]), talk.get(name, "—"),
                         _f(talk[name] / talk["uniform"]) if name in talk else "—"])
        s.append(_table(["sampler", "passes", "ms / pass", "RMSE", "RMSE, reference error removed",
                         "RMSE / uniform", "*talk* RMSE", "*talk* / uniform"], rows))
        s.append("\n" + _table([f"{n}, RMSE {_f(by[n]['rmse'])}" for n in PT_SAMPLERS] + ["reference"],
                               [[_img(f"{p['scene']}-{n}.png", n) for n in PT_SAMPLERS]
                                + [_img(f"{p['scene']}-reference.png", "reference")]]))
        w = by["slc"]
        s.append(f"\nSLC's bounding-sphere tree ({w['tree_nodes']:,} nodes, depth {w['tree_depth']}, built once in "
                 f"{_f(w['tree_build_seconds'])} s): refit {_f(w['refit_ms'])} ms per pass "
                 f"({_f(100 * w['refit_share_of_pass'])} % of a pass); at the camera-visible points a walk visits "
                 f"{_f(w['nodes_visited_mean'])} nodes on average (95th percentile {_f(w['nodes_visited_p95'])}) "
                 f"and finds {_f(w['survivors_mean'])} surviving lights "
                 f"({_f(100 * w['survivors_zero_fraction'])} % of points find none).\n")
    return s


def _convergence(r):
    """The convergence plots."""
    pt = r["pt"]
    s = []
    s.append("RMSE of the running mean against the reference over render time (log-log); an unbiased "
             "sampler's curve falls as 1/√t until it meets the reference's own error.\n\n")
    s.append(_table([p["scene"] for p in pt], [[_img(f"{p['scene']}-convergence.png", p["scene"]) for p in pt]]))
    return s


def _vs_talk(r):
    """The ratios that are comparable: ours beside the talk's."""
    pt, ours = r["pt"], _ours(r["vpl"]["counts"][-1])
    s = []
    s.append("Absolute times and RMSEs are not comparable (other scenes, machine, resolution, render time); "
             "these ratios are what the reproduction is about. *talk* ratios are computed from the talk's figures.\n\n")
    talk_method = {label: method for label, (method, _) in experiments.VPL_METHODS.items()}
    rows = [[label, ours[a][q] / ours[b][q], TALK_VPL[q][talk_method[a]] / TALK_VPL[q][b]]
            for label, q, a, b in (
                ("VPL shading speed-up, no culling / SLC", "shading_ms", "none", "slc"),
                ("VPL frame speed-up, no culling / SLC", "total_ms", "none", "slc"),
                ("VPL shading time, clamped / SLC", "shading_ms", "clamp", "slc"),
                ("VPL RMSE, SLC / no culling", "rmse", "slc", "none"),
                ("VPL RMSE, SLC with dithered ξ (ours) / no culling (*talk*: its SLC)", "rmse", "slc_dithered",
                 "none"),
                ("VPL RMSE, clamped / SLC", "rmse", "clamp", "slc"))]
    for p in pt:
        by = {x["sampler"]: x for x in p["results"]}
        talk = TALK_PT[p["scene"]]
        rows.append([f"PT RMSE at equal time, SLC / uniform, `{p['scene']}`", by["slc"]["rmse"] / by["uniform"]["rmse"],
                     talk["slc"] / talk["uniform"]])
    s.append(_table(["ratio", "ours", "*talk*", "ours / talk"],
                    [[name, _f(o), _f(t), _f(o / t)] for name, o, t in rows]))
    s.append("\nAt equal time the RMSE of two unbiased estimators falls as 1/√t alike, so their ratio does not "
             "depend on the render time (once both are well past their first passes).\n")
    return s


def _differences(r):
    """Where this run's set-up differs from the talk's."""
    cfg, m, vpl, pt = SimpleNamespace(**r["config"]), r["machine"], r["vpl"], r["pt"]
    big, ours = vpl["counts"][-1], _ours(vpl["counts"][-1])
    s = []
    s.append("\n".join(f"* {x}" for x in [
        f"Machine: a CPU ({m['cpu']}, {m['threads']} Dr.Jit threads, Mitsuba `{m['variant']}`) instead of an AMD "
        "Radeon R9 290X GPU. **Absolute times are not comparable; ratios are.**",
        f"VPL resolution {_size((vpl['width'], vpl['height']))} (talk: {_size(TALK_VPL['res'])}); the VPL count "
        f"is the RSM texel count, of which only those inside the spot cone become VPLs ({big['vpls']:,} of "
        f"{big['vpls_requested']:,}).",
        "Scenes: our procedural built-ins (`vpl-room`, `building-5k`, `building-59k`), not the talk's; RMSE "
        "values therefore differ in scale, RMSE ratios between methods are comparable.",
        f"Path tracing: {_size(cfg.pt_res)}, {cfg.pt_seconds:g} s per sampler (talk: GPU, "
        f"{TALK_PT_SECONDS // 60} min); RMSE in linear radiance against a {pt[0]['reference_passes']}-pass "
        "reference, emitters hidden from the camera; SLC with a k = "
        f"{r['slc_defaults']['k']} reservoir and tolerance {r['slc_defaults']['tolerance']} (chosen by "
        "`benchmarks/slc_tuning.py`). Power sampling and a light BVH (Conty & Kulla 2018, pbrt-v4) are added "
        "baselines the talk does not have.",
        "VPL shading has no VPL shadows (as the talk's real-time demo). Clamped ranges are calibrated to shade as "
        "many lights per pixel as SLC, the talk shows them at equal time: the measured ratio of their shading "
        f"times is {_f(ours['clamp']['shading_ms'] / ours['slc']['shading_ms'])} here (talk: equal).",
    ]) + "\n")
    return s


#: The writer of each section of ``SECTIONS``, in order: (r) -> its blocks of Markdown.
_WRITERS = (_setup, _vpl, _filtering, _equal_time_images, _path_tracing, _convergence, _vs_talk, _differences)


def report(r):
    """report.md from the results ``r`` of one run: the title, then each section of ``SECTIONS``."""
    s = _title(r)
    for heading, write in zip(SECTIONS, _WRITERS):
        s += [f"## {heading}\n"] + write(r)
    return "\n\n".join(block.strip("\n") for block in s) + "\n"
