"""Glossy VPLs against Mitsuba's own path tracer: the figure and the numbers of docs/vpl.md.

Per glossy built-in scene: slc's default frame (glossy VPLs, VPL shadows on, so that it converges to
what ``path`` renders), the same frame with every VPL emitting its diffuse part only (the VPLs a
diffuse-only pipeline makes), and Mitsuba's ``path`` (max depth 3: direct light and one bounce)
through the pixel centres. JSON: each frame's mean error and RMSE relative to ``path``'s mean, and
path's own noise (two halves of its samples: RMSE of one half against the other / 2).

    .venv/bin/python benchmarks/vpl_glossy_figure.py --out benchmarks/results/vpl_glossy_figure.json
"""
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


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", default="vpl-room-glossy,vpl-house-glossy")
    ap.add_argument("--res", type=resolution, default=(640, 384))
    ap.add_argument("--vpls", type=int, default=65536)
    ap.add_argument("--spp", type=int, default=512, help="path's samples per pixel (two halves of it)")
    ap.add_argument("--out", default="benchmarks/results/vpl_glossy_figure.json")
    ap.add_argument("--figure", default="docs/img/vpl/glossy.jpg")
    a = ap.parse_args()
    result, rows = {"width": a.res[0], "height": a.res[1], "vpls": a.vpls, "spp": a.spp, "variant": mi.variant(),
                    "scenes": {}}, []
    for name in a.scenes.split(","):
        scene = load(name, a.res)
        halves = [reference.path_at_centres(scene, a.spp // 2, seed) for seed in (1, 1000)]
        path = (halves[0] + halves[1]) / 2
        settings = pipeline.Settings(vpls=a.vpls, vpl_shadows=True)
        glossy = pipeline.Renderer(scene, settings).frame().final
        off = materials.Materials.glossy
        materials.Materials.glossy = property(lambda self: False)
        diffuse_part = pipeline.Renderer(scene, settings).frame().final
        materials.Materials.glossy = off
        entry = {"glossy_vpls": errors(glossy, path), "diffuse_part_vpls": errors(diffuse_part, path),
                 "path_noise_rmse": errors(halves[0], halves[1])[1] / 2}
        result["scenes"][name] = entry
        print(name, entry, file=sys.stderr, flush=True)
        rows.append([pictures.panel(glossy, f"{name}: glossy VPLs (slc)"),
                     pictures.panel(diffuse_part, "VPLs of the diffuse part only"),
                     pictures.panel(path, f"Mitsuba path, depth 3, {a.spp} spp")])
    fileio.write_json(a.out, result)
    from PIL import Image
    Image.fromarray(np.concatenate([pictures.grid(r) for r in rows])).save(a.figure, quality=88)
    print(f"wrote {a.out} and {a.figure}", file=sys.stderr)


if __name__ == "__main__":
    main()
