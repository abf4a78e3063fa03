"""Compose the PNGs written by vpl_table.py into the figures of docs/vpl.md (JPEG, half size): per
scene, the indirect light before and after filtering and the final image of every method.

    .venv/bin/python benchmarks/vpl_figures.py --images out/vpl-images --out docs/img/vpl
"""
import argparse
import os

from PIL import Image, ImageDraw


def row(paths, labels, scale=0.5):
    ims = [Image.open(p).convert("RGB") for p in paths]
    w, h = int(ims[0].width * scale), int(ims[0].height * scale)
    out = Image.new("RGB", (w * len(ims), h))
    for k, (im, label) in enumerate(zip(ims, labels)):
        out.paste(im.resize((w, h), Image.LANCZOS), (k * w, 0))
        ImageDraw.Draw(out).text((k * w + 8, 8), label, fill=(255, 255, 0))
    return out


def stack(rows):
    out = Image.new("RGB", (max(r.width for r in rows), sum(r.height for r in rows)))
    y = 0
    for r in rows:
        out.paste(r, (0, y))
        y += r.height
    return out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--images", default="out/vpl-images")
    ap.add_argument("--out", default="docs/img/vpl")
    ap.add_argument("--scenes", default="vpl-room,vpl-house")
    ap.add_argument("--vpls", default="65536")
    a = ap.parse_args()
    os.makedirs(a.out, exist_ok=True)
    methods = ("none", "slc", "slc_dithered", "clamp")
    names = {"none": "none", "slc": "slc, independent xi (paper)", "slc_dithered": "slc, dithered xi (default)",
             "clamp": "clamp"}
    n = a.vpls
    for scene in a.scenes.split(","):
        d = os.path.join(a.images, scene)
        stack([row([f"{d}/indirect_raw_{n}_{m}.png" for m in methods], [f"{names[m]}: indirect, before filtering"
                                                                       for m in methods]),
               row([f"{d}/indirect_filtered_{n}_{m}.png" for m in methods], [f"{names[m]}: after filtering" for m in methods]),
               row([f"{d}/final_{n}_{m}.png" for m in methods], [f"{names[m]}: final" for m in methods])]
              ).save(f"{a.out}/results_{scene}_{n}.jpg", quality=88)


if __name__ == "__main__":
    main()
