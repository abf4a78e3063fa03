"""Measurements shared by the benchmarks and ``slc reproduce``.

One implementation of each experiment, so that a benchmark's JSON and the committed report are
produced by the same code: the path-tracing equal-time comparison of light samplers on one scene
(``pt_equal_time``) and the VPL table of no culling / SLC / clamped ranges (``vpl_table``).
Each experiment shows one progress bar and returns plain dicts (JSON-ready).
"""
import os
import time
from dataclasses import dataclass, replace

import numpy as np
from tqdm import tqdm

from slc import fileio, metrics, plots, samplers, scenes, session
from slc.errors import InputError
from slc.backend import dr, mi
from slc.session import Job, equal_time
from slc.vpl import pictures, pipeline
from slc.vpl import reference as vpl_reference

#: The VPL table's rows, label -> (method, xi): the talk's three methods in its order (every VPL of
#: the pixel's subset; stochastic light culling with the paper's independent xi; clamped ranges,
#: calibrated to shade as many lights per pixel as SLC: equal time), and SLC with xi on the dither
#: lattice (``ranges.draw_xi_dithered``, our addition).
VPL_METHODS = {"none": ("none", "independent"), "slc": ("slc", "independent"),
               "slc_dithered": ("slc", "dithered"), "clamp": ("clamp", "independent")}
#: Final images kept at every VPL count (the equal-time comparison); the largest count keeps all.
EQUAL_TIME_IMAGES = ("final_slc", "final_slc_dithered", "final_clamp")


@dataclass(frozen=True)
class Spec:
    """A sampler spec: ``text`` as given, the sampler ``name`` and its keyword ``options``."""
    text: str
    name: str
    options: dict


def parse_value(text: str):
    """'1' -> 1, '0.1' -> 0.1, anything else stays a string ('rqmc', 'auto')."""
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    return text


def parse_spec(text: str) -> Spec:
    """``name[:opt=val,...]`` -> Spec; an unknown sampler or option is an InputError."""
    name, _, rest = text.partition(":")
    if name not in samplers.SAMPLERS:
        raise InputError(f"unknown sampler {name!r} in {text!r}; choose from {', '.join(sorted(samplers.SAMPLERS))}")
    options = {}
    for item in filter(None, rest.split(",")):
        key, eq, value = item.partition("=")
        names = [o.name for o in samplers.SAMPLERS[name].OPTIONS]
        if not eq or key not in names:
            raise InputError(f"bad option {item!r} in {text!r}: {name} takes "
                             f"{', '.join(f'{o}=VALUE' for o in names) or 'no options'}")
        options[key] = parse_value(value)
    return Spec(text, name, options)


def job_config(scene, res, max_depth, seed=0, **slc_options) -> session.JobConfig:
    """The job of an equal-time run; emitters are hidden from the camera because the pixel-coverage
    noise of small visible lights is the same for every light sampler. ``slc_options`` (k,
    tolerance, xi, sets, range_scale, ...) override the sampler's defaults; None keeps a default."""
    return session.JobConfig(scene=scene, res=res, max_depth=max_depth, rr_depth=5, hide_emitters=True,
                             options={"exposure": 1.0, **slc_options}, seed=seed, spp_per_pass=1)


def _save(stem, img, exr, exposure=1.0):
    """PNG (tonemapped with ``exposure``) and, when asked, the linear EXR beside it."""
    if exr:
        fileio.write_exr(stem + ".exr", img)
    fileio.write_png(stem + ".png", img, exposure)


def reference(job, samplers, passes, stem, exr=True, progress=True, on_pass=None):
    """Two independent half-length renders A, B -> ((A + B) / 2, its RMSE estimate |A - B| / 2).

    ``samplers``: one name, or two (A by the first, B by the second): then a bias of either one
    shows as a disagreement between the halves, so the reference cannot share and hide the bias of
    a sampler it is compared with. The estimate is what lets a reader judge a measured RMSE: it
    includes the reference's own error in quadrature."""
    pair = (samplers, samplers) if isinstance(samplers, str) else tuple(samplers)
    halves = []
    for sampler, seed in zip(pair, (1000, 2000)):
        acc, _ = job.render(sampler, spp=max(passes // 2, 1), progress=progress, on_pass=on_pass, seed=seed)
        halves.append(acc.mean())
    ref = 0.5 * (halves[0] + halves[1])
    _save(stem, ref, exr)
    return ref, float(np.sqrt(np.mean((halves[0] - halves[1]) ** 2)) / 2)


def walk_stats(job, sampler):
    """Survivors and nodes visited per walk at camera-visible points; refit time per pass."""
    scene = job.scene
    w, h = job.size
    idx = dr.arange(mi.UInt32, w * h)
    pos = mi.Point2f((mi.Float(idx % w) + 0.5) / w, (mi.Float(idx // w) + 0.5) / h)
    ray, _ = scene.sensors()[0].sample_ray(0.0, 0.5, pos, mi.Point2f(0.5))
    si = scene.ray_intersect(ray)
    smp = mi.load_dict({"type": "independent"})
    smp.seed(0, w * h)
    valid = np.array(si.is_valid())
    counts, visited, refit = [], [], []
    for p in range(8):
        t0 = time.perf_counter()
        sampler.begin_pass(0, p)
        dr.eval(sampler.tree.node_radius)
        dr.sync_thread()
        refit.append(time.perf_counter() - t0)
        state, nodes = sampler.survivors(si.p, smp, si.is_valid(), si.sh_frame.n)
        dr.eval(state[0], nodes)
        counts.append(np.array(state[0])[valid])
        visited.append(np.array(nodes)[valid])
    c, v = np.concatenate(counts), np.concatenate(visited)
    return {"survivors_mean": float(c.mean()), "survivors_zero_fraction": float(np.mean(c == 0)),
            "nodes_visited_mean": float(v.mean()), "nodes_visited_p95": float(np.percentile(v, 95)),
            "tree_nodes": sampler.tree.num_nodes, "tree_depth": sampler.tree.depth,
            "tree_levels_refit": sampler.tree.levels, "tree_build_seconds": sampler.tree.build_seconds,
            "refit_ms": 1000 * float(np.median(refit[1:]))}


def pt_equal_time(scene, samplers, res, seconds, max_depth, reference_passes, images,
                  reference_samplers=("bvh", "slc"), exr=True, progress=True, slc_options=None):
    """Every sampler renders ``scene`` for ``seconds`` in this process; RMSE against a long reference.
    ``slc_options`` (k, tolerance, xi, sets, range_scale) override slc's defaults (reproduce: the paper's method).

    The reference's halves come from two different ``reference_samplers`` (``reference``).
    Writes ``images/SCENE-{reference,SAMPLER}.png`` (and .exr with ``exr``) and
    ``images/SCENE-convergence.png``; returns the scene's row, with SLC's tree-walk statistics."""
    job = Job(job_config(scene, res, max_depth, **(slc_options or {})))
    ref_steps = 2 * max(reference_passes // 2, 1)
    bar = tqdm(total=ref_steps + len(samplers), desc=f"PT {scene}", unit="step", disable=not progress)
    bar.set_postfix_str(f"reference ({' + '.join(reference_samplers)}, {ref_steps} passes)")
    ref, ref_rmse = reference(job, reference_samplers, reference_passes, os.path.join(images, f"{scene}-reference"),
                              exr=exr, progress=False, on_pass=lambda acc: bar.update(1))
    curves, results = {}, []
    for name in samplers:
        bar.set_postfix_str(f"{name}, {seconds:g} s")
        acc, integ, curve = equal_time(job, name, seconds, ref, progress=False)
        _save(os.path.join(images, f"{scene}-{name}"), acc.mean(), exr)
        curves[name] = curve
        results.append({"sampler": name, "passes": acc.passes, "seconds": acc.seconds,
                        "pass_ms": 1000 * float(np.median(acc.pass_seconds[1:] or acc.pass_seconds)),
                        "rmse": curve[-1][1], "curve": curve, "sampler_stats": integ.light_sampler.stats()})
        bar.update(1)
        tqdm.write(f"{scene:13s} {name:8s} {acc.passes:5d} passes  RMSE {curve[-1][1]:.4f}")
    bar.close()
    by = {r["sampler"]: r for r in results}
    if "slc" in by and "uniform" in by:
        by["slc"]["rmse_vs_uniform"] = by["slc"]["rmse"] / by["uniform"]["rmse"]
        ls = job.integrator("slc").light_sampler
        if ls.tree is not None:
            by["slc"].update(walk_stats(job, ls))
            by["slc"]["refit_share_of_pass"] = by["slc"]["refit_ms"] / by["slc"]["pass_ms"]
    plots.convergence(curves, os.path.join(images, f"{scene}-convergence.png"),
                      title=f"{scene}: RMSE vs time, {res[0]}x{res[1]}, max depth {max_depth}")
    return {"scene": scene, "lights": job.lights.num_lights, "reference_samplers": list(reference_samplers),
            "reference_passes": ref_steps, "reference_rmse": ref_rmse, "results": results}


def vpl_frames(runs_by_label, frames, reference, exposure, on_frame=None, stride=1):
    """Frames of every labelled (renderer, method): one untimed warm-up each (JIT compilation),
    then ``frames`` frames with new xi, round-robin, so that a change of machine load hits every
    method alike. -> {label: (first timed Frame, stats)}: median stage timings, mean RMSE of the
    final image x exposure against ``reference`` (a reference of every ``stride``-th pixel:
    over those pixels), flicker (``pipeline.flicker``: the scene is static), lights and list
    entries per pixel."""
    runs = {label: [] for label in runs_by_label}
    for k in [None] + list(range(frames)):  # None: the warm-up frame
        for label, (r, method) in runs_by_label.items():
            f = r.frame(index=10_000 if k is None else k, method=method)
            if k is not None:
                runs[label].append(f)
            if on_frame:
                on_frame(label)
    out = {}
    for label, fs in runs.items():
        errs = [metrics.rmse(f.final[stride // 2::stride, stride // 2::stride], reference, exposure) for f in fs]
        out[label] = (fs[0], {
            "timings_ms": {s: float(np.median([f.timings_ms[s] for f in fs])) for s in fs[0].timings_ms},
            "rmse": float(np.mean(errs)), "rmse_per_frame": errs,
            "flicker": pipeline.flicker([f.final for f in fs], exposure),
            "lights_per_pixel": float(np.mean([f.lights_per_pixel for f in fs])),
            "list_entries_per_pixel": float(np.mean([f.list_per_pixel for f in fs])),
            "vpls": fs[0].vpls, "clamp_scale": fs[0].clamp_scale})
    return out


def vpl_table(scene, res, counts, frames, tolerance, images, png_width=None, progress=True):
    """The talk's VPL table: the rows of ``VPL_METHODS`` at each VPL count against the exact VPL sum.

    Per count: the exact sum (every VPL, no culling, no interleaving, no filtering; read through the
    cache of ``vpl.reference``, so ``reference_seconds`` is what computing it took, in this run or in
    the one that cached it) is the reference; each method renders one untimed warm-up frame (JIT
    compilation), then ``frames`` frames with new xi, round-robin over the methods so that a change
    of machine load hits all alike. Timings are medians over the frames, RMSE (final image x exposure) the mean.
    PNGs go to ``images`` (box-downsampled to at most ``png_width`` pixels wide): the final
    images of ``EQUAL_TIME_IMAGES`` at every count, and at the largest count the reference and every
    method's indirect light before and after filtering and its final image."""
    scn = scenes.load(scene, res)
    bar = tqdm(total=len(counts) * (1 + len(VPL_METHODS) * (frames + 1)),
               desc=f"VPL {scene}", unit="frame", disable=not progress)
    exposure = pipeline.Settings().exposure

    def png(name, img):
        path = os.path.join(images, f"{name}.png")
        fileio.write_png(path, pictures.downsample(img, png_width or img.shape[1]), exposure)
        return os.path.basename(path)

    rows = []
    for n in counts:
        base = pipeline.Settings(vpls=n, tolerance=tolerance)
        bar.set_postfix_str(f"{n} VPLs: exact sum")
        exact = vpl_reference.exact(pipeline.Renderer(scn, base), scene, progress=progress)
        ref = exact.final
        bar.update(1)
        renderers = {label: (pipeline.Renderer(scn, replace(base, method=m, xi=xi)), m)
                     for label, (m, xi) in VPL_METHODS.items()}
        measured = vpl_frames(renderers, frames, ref, exposure,
                              on_frame=lambda label: (bar.set_postfix_str(f"{n} VPLs: {label}"), bar.update(1)))
        methods, imgs = {}, {}
        for m, (first, stats) in measured.items():
            methods[m] = stats
            imgs[f"final_{m}"] = first.final
            if n == counts[-1]:
                imgs[f"raw_{m}"], imgs[f"filtered_{m}"] = first.raw, first.filtered
        if n == counts[-1]:
            imgs["reference"] = ref
        keep = {k: v for k, v in imgs.items() if n == counts[-1] or k in EQUAL_TIME_IMAGES}
        rows.append({"vpls_requested": n, "vpls": methods["slc"]["vpls"], "rsm_resolution": renderers["slc"][0].rsm_res,
                     "reference_seconds": exact.seconds, "reference_cached": exact.cached,
                     "clamp_scale": methods["clamp"]["clamp_scale"],
                     "methods": methods, "images": {k: png(f"vpl-{n}-{k}", v) for k, v in keep.items()}})
    bar.close()
    return {"scene": scene, "width": res[0], "height": res[1], "tolerance": tolerance, "exposure": exposure,
            "frames": frames, "counts": rows}
