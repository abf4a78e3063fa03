"""Glossy VPLs against Mitsuba's own path tracer: the figure and the numbers of docs/vpl.md.

Per glossy built-in scene: slc's default frame (glossy VPLs, VPL shadows on, so that it converges to
what ``path`` renders), the same frame with every VPL emitting its diffuse part only (the VPLs a
diffuse-only pipeline makes), and Mitsuba's ``path`` (max depth 3: direct light and one bounce)
through the pixel centres. JSON: each frame's mean error and RMSE relative to ``path``'s mean, and
path's own noise (two halves of its samples: RMSE of one half against the other / 2).

``--breakdown`` (no figure): where the default frame's error comes from, each against the same
``path``: the frame without interleaving (every pixel shades every VPL), without the filter, without
either (the VPL sum itself, exact up to culling), with ``--denoiser full``, and with ``--method none``.

    .venv/bin/python benchmarks/vpl_glossy_figure.py --out benchmarks/results/vpl_glossy_figure.json
    .venv/bin/python benchmarks/vpl_glossy_figure.py --breakdown --res 320x192 --spp 4096 \
        --out benchmarks/results/vpl_glossy_breakdown.json
"""
import dataclasses
import argparse
import sys

import numpy as np

from slc import fileio
from slc.backend import mi
from slc.scenes import load
from slc.values import resolution
from slc.vpl import materials, pictures, pipeline, reference


def errors(img, ref):
    """(mean error, RMSE), relative to the reference's mean."""
    m = ref.mean()
    return float(img.mean() / m - 1), float(np.sqrt(((img - ref) ** 2).mean()) / m)


#: ``--breakdown``'s frames: the default settings but these.
BREAKDOWN = {"no_interleave": {"interleave": False}, "no_filter": {"denoise": False},
             "vpl_sum": {"interleave": False, "denoise": False}, "full_denoiser": {"denoiser": "full"},
             "no_culling": {"method": "none"}}


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", default="vpl-room-glossy,vpl-house-glossy")
    ap.add_argument("--res", type=resolution, default=(640, 384))
    ap.add_argument("--vpls", type=int, default=65536)
    ap.add_argument("--spp", type=int, default=512, help="path's samples per pixel (two halves of it)")
    ap.add_argument("--out", default="benchmarks/results/vpl_glossy_figure.json")
    ap.add_argument("--figure", default="docs/img/vpl/glossy.jpg")
    ap.add_argument("--breakdown", action="store_true",
                    help="the default frame's error without interleaving, the filter or both (no figure)")
    a = ap.parse_args()
    result, rows = {"breakdown": a.breakdown, "width": a.res[0], "height": a.res[1], "vpls": a.vpls, "spp": a.spp,
                    "variant": mi.variant(), "scenes": {}}, []
    for name in a.scenes.split(","):
        scene = load(name, a.res)
        halves = [reference.path_at_centres(scene, a.spp // 2, seed) for seed in (1, 1000)]
        path = (halves[0] + halves[1]) / 2
        settings = pipeline.Settings(vpls=a.vpls, vpl_shadows=True)
        glossy = pipeline.Renderer(scene, settings).frame().final
        noise = errors(halves[0], halves[1])[1] / 2
        if a.breakdown:
            entry = {"default": errors(glossy, path), "path_noise_rmse": noise}
            for label, change in BREAKDOWN.items():
                img = pipeline.Renderer(scene, dataclasses.replace(settings, **change)).frame().final
                entry[label] = errors(img, path)
            result["scenes"][name] = entry
            print(name, entry, file=sys.stderr, flush=True)
            continue
        off = materials.Materials.glossy
        materials.Materials.glossy = property(lambda self: False)
        diffuse_part = pipeline.Renderer(scene, settings).frame().final
        materials.Materials.glossy = off
        entry = {"glossy_vpls": errors(glossy, path), "diffuse_part_vpls": errors(diffuse_part, path),
                 "path_noise_rmse": noise}
        result["scenes"][name] = entry
        print(name, entry, file=sys.stderr, flush=True)
        rows.append([pictures.panel(glossy, f"{name}: glossy VPLs (slc)"),
                     pictures.panel(diffuse_part, "VPLs of the diffuse part only"),
                     pictures.panel(path, f"Mitsuba path, depth 3, {a.spp} spp")])
    fileio.write_json(a.out, result)
    if a.breakdown:
        return
    from PIL import Image
    Image.fromarray(np.concatenate([pictures.grid(r) for r in rows])).save(a.figure, quality=88)
    print(f"wrote {a.out} and {a.figure}", file=sys.stderr)


if __name__ == "__main__":
    main()
