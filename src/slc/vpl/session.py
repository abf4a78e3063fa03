"""One ``slc vpl`` run from a frozen ``VplRun``: frames of a ``pipeline.Renderer``, their images and JSON.

Writes to ``out``: ``indirect_raw`` (indirect light before filtering, the interleave pattern
visible), ``indirect_filtered`` and ``final`` (direct + albedo x indirect), each as EXR and PNG, and
``vpl.json`` (its keys: docs/vpl.md, "Outputs"). The exact VPL sum (``reference``, and the RMSE
against it) costs pixels x VPLs, so it is made only when asked for, through the on-disk cache of
``vpl.reference``. ``compare`` renders none / slc / clamp alike instead and writes ``compare.png``
(their final images side by side with the exact sum) and ``compare.json``. With ``frames`` > 1 the
spot light sweeps; ``animation`` writes the frames as a GIF or MP4. Bad input is one
``InputError`` before anything is rendered or written.
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass
from typing import Any, Optional

import numpy as np

from slc import memory
from slc import fileio, metrics, ranges, scenes
from slc.errors import InputError
from slc.vpl import pictures, pipeline, reference, rsm

#: Rough bytes per pixel of all frame buffers (G-buffer, reordered copies, images, reference).
BYTES_PER_PIXEL = 600


@dataclass(frozen=True)
class VplRun:
    scene: str                            # built-in name or scene file with a spot light
    settings: pipeline.Settings
    out: str                              # output directory
    res: Optional[tuple[int, int]] = None  # None: the scene's own film size
    frames: int = 1                       # new xi each; > 1: the spot light sweeps by ``sweep``
    sweep: float = 25.0                   # degrees (0: a static scene)
    warmup: int = 1                       # untimed frames first (JIT compilation)
    reference: bool = False               # the exact VPL sum and the RMSE (its cost is pixels x VPLs)
    compare: bool = False                 # none, slc and clamp side by side (with the reference)
    animation: Optional[str] = None       # "gif" or "mp4": the frames as an animation
    cache: Optional[str] = None           # the reference cache's directory (None: reference.cache_dir)
    progress: bool = True


#: The methods of ``--compare``, in the talk's order.
COMPARED = ("none", "slc", "clamp")


def _write(out, name, img, exposure):
    fileio.write_exr(f"{out}/{name}.exr", img)
    fileio.write_png(f"{out}/{name}.png", img, exposure)
    return f"{name}.exr"


def _check_memory(renderer, vpls):
    """Refuse a VPL count that cannot fit in memory at this resolution, before rendering anything."""
    w, h = renderer.width, renderer.height
    need = w * h * BYTES_PER_PIXEL + pipeline.memory_bytes(w, h, renderer.s)
    have = int(os.environ.get("SLC_MEMORY_LIMIT", 0)) or memory.available_memory()  # env: for tests
    if need > have:
        raise InputError(f"--vpls {vpls} at {w}x{h} needs about {need / 2**30:.1f} GiB for this VPL render "
                         f"but only {have / 2**30:.1f} GiB is available")


def renderer_for(run: VplRun) -> pipeline.Renderer:
    """The checked renderer of ``run``: an InputError for bad settings or too little memory."""
    s = run.settings
    rsm.rsm_resolution(s.vpls)  # validates the VPL count before any work
    if not math.isfinite(run.sweep):
        raise InputError(f"--sweep must be a finite angle in degrees, got {run.sweep}")
    if run.animation:
        if run.frames < 2:
            raise InputError(f"--{'gif' if run.animation == 'gif' else 'video'} animates the frames: it needs "
                             f"--frames 2 or more, got {run.frames}")
        pictures.check_writer(run.animation)
    try:
        ranges.alpha_from_tolerance(1.0, s.tolerance, s.exposure)
    except ValueError as e:
        raise InputError(str(e)) from None
    if run.res is not None:
        memory.check_resolution(*run.res, BYTES_PER_PIXEL, "VPL render")
    renderer = pipeline.Renderer(scenes.load(run.scene, run.res), s)
    memory.check_resolution(renderer.width, renderer.height, BYTES_PER_PIXEL, "VPL render")
    _check_memory(renderer, s.vpls)
    return renderer


def _summary(fs, refs, sweep):
    """One method's numbers (vpl.json's keys) from its per-frame records ``fs`` and the frames'
    references' (cached, seconds)."""
    def mean(key):
        vals = [r[key] for r in fs]
        return None if any(v is None for v in vals) else float(np.mean(vals))

    return {
        "timings_ms": {k: float(np.mean([r["timings_ms"][k] for r in fs])) for k in fs[0]["timings_ms"]},
        "rmse": mean("rmse"), "rmse_computed": bool(refs),
        "rmse_of": "final image x exposure vs the exact VPL sum" if refs else None,
        "reference_cached": all(cached for cached, _ in refs) if refs else None,
        "reference_seconds": float(np.mean([seconds for _, seconds in refs])) if refs else None,
        "lights_per_pixel": mean("lights_per_pixel"), "list_entries_per_pixel": mean("list_entries_per_pixel"),
        "flicker": float(np.mean([r["flicker"] for r in fs[1:]])) if len(fs) > 1 else None,
        "flicker_of": "mean |final_k - final_(k-1)| x exposure" + (
            "" if sweep == 0 else ", includes the spot light's motion (--sweep)"),
        "clamp_scale": fs[0]["clamp_scale"], "vpls": fs[0]["vpls"]}


def render_files(run: VplRun) -> dict[str, Any]:
    """Render ``run``'s frames and write its images and vpl.json (compare.json); -> the JSON's dict."""
    from tqdm import tqdm
    s = run.settings
    renderer = renderer_for(run)
    out = run.out.rstrip("/") or "."
    fileio.check_writable(f"{out}/{'compare' if run.compare else 'vpl'}.json")
    methods = COMPARED if run.compare else (s.method,)
    with_reference = run.reference or run.compare
    if with_reference:
        reference.check_cache(run.cache)
    exposure = s.exposure

    def spot_at(k):
        a = math.radians(run.sweep) * math.sin(2 * math.pi * k / run.frames) if run.frames > 1 else 0.0
        return renderer.spot.swept(a)

    bar = tqdm(total=(run.warmup + run.frames) * len(methods), desc=f"vpl {'/'.join(methods)}", unit="frame",
               disable=not run.progress)
    for k in range(run.warmup):
        for m in methods:
            renderer.frame(spot_at(0), index=run.frames + k, method=m)
            bar.update()
    records = {m: [] for m in methods}   # per frame: its numbers (the frames' images are not kept)
    first, last, refs, animation = {}, {}, [], []   # refs: (cached, seconds) of each frame's reference
    ref = None                                         # frame 0's reference (the frames' are not kept)
    for k in range(run.frames):
        frames = {}
        for m in methods:  # round-robin, so that a change of machine load hits every method alike
            frames[m] = renderer.frame(spot_at(k), index=k, method=m)
            bar.update()
        if with_reference:
            bar.set_postfix_str("exact VPL sum")
            r = reference.exact(renderer, run.scene, spot_at(k), run.cache, run.progress)
            bar.set_postfix_str("")
            refs.append((r.cached, r.seconds))
            ref = ref or r
        for m, f in frames.items():
            records[m].append({
                "frame": k, "timings_ms": f.timings_ms, "vpls": f.vpls, "clamp_scale": f.clamp_scale,
                "rmse": metrics.rmse(f.final, r.final, exposure) if with_reference else None,
                "reference_cached": r.cached if with_reference else None,
                "lights_per_pixel": f.lights_per_pixel, "list_entries_per_pixel": f.list_per_pixel,
                "flicker": pipeline.flicker([last[m], f.final], exposure) if m in last else None})
            first.setdefault(m, f)
            last[m] = f.final
        if run.animation:
            animation.append(pictures.grid([
                pictures.panel(f.final, f"{m}  {f.timings_ms['total']:.0f} ms",
                               exposure, pictures.GIF_WIDTH // len(methods) if run.animation == "gif" else None)
                for m, f in frames.items()]))
    bar.close()

    images = {}
    if run.compare:
        stats = {m: _summary(records[m], refs, run.sweep) for m in methods}
        panels = [pictures.panel(first[m].final, f"{m}  {stats[m]['timings_ms']['total']:.0f} ms/frame  "
                                 f"RMSE {stats[m]['rmse']:.3g}", exposure) for m in methods]
        panels.append(pictures.panel(ref.final, f"exact VPL sum  {ref.seconds:.1f} s", exposure))
        pictures.write_png(f"{out}/compare.png", pictures.grid(panels, columns=2))
        images["compare"] = "compare.png"
    else:
        f = first[s.method]
        images.update({name: _write(out, name, img, exposure)
                       for name, img in (("indirect_raw", f.raw), ("indirect_filtered", f.filtered),
                                         ("final", f.final))})
        stats = _summary(records[s.method], refs, run.sweep)
    if with_reference:
        images["reference"] = _write(out, "reference", ref.final, exposure)
    if run.animation:
        images["animation"] = pictures.write_animation(out, run.animation, animation)

    info = {
        "scene": run.scene, "rsm_resolution": renderer.rsm_res,
        "candidate_rsm_resolution": renderer.candidate_rsm_res if s.resample else None,
        "culling": s.culling, "interleave": s.interleave,
        "denoise": s.denoise, "denoiser": s.denoiser, "vpl_shadows": s.vpl_shadows, "xi": s.xi,
        "resample": s.resample,
        "width": renderer.width, "height": renderer.height, "tolerance": s.tolerance, "exposure": exposure,
        "seed": s.seed, "min_distance": renderer.min_distance_value,
        "reference_cache": reference.cache_dir(run.cache) if with_reference else None,
    }
    if run.compare:
        info.update({"vpls": stats["slc"]["vpls"], "methods": stats, "images": images,
                     "frames": records if run.frames > 1 else None})
        fileio.write_json(f"{out}/compare.json", info)
    else:
        info.update({"method": s.method, **stats, "images": images,
                     "frames": records[s.method] if run.frames > 1 else None})
        fileio.write_json(f"{out}/vpl.json", info)
    return info
