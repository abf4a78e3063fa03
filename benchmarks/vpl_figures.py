"""Compose the PNGs written by vpl_table.py into the three figures of docs/vpl.md (JPEG, half size).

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
    ap.add_argument("--counts", default="1024,4096,16384,65536")
    a = ap.parse_args()
    counts = a.counts.split(",")
    n, d = counts[-1], a.images
    os.makedirs(a.out, exist_ok=True)
    methods = ("none", "slc", "slc_dithered", "clamp")
    stack([row([f"{d}/indirect_raw_{n}_{m}.png" for m in methods], [f"{m}: indirect, before filtering" for m in methods]),
           row([f"{d}/indirect_filtered_{n}_{m}.png" for m in methods], [f"{m}: after filtering" for m in methods]),
           row([f"{d}/final_{n}_{m}.png" for m in methods], [f"{m}: final" for m in methods])]
          ).save(f"{a.out}/results_{n}.jpg", quality=88)
    stack([row([f"{d}/final_{c}_{m}.png" for m in ("slc", "slc_dithered", "clamp", "reference")],
               [f"{c} VPLs: slc", f"{c} VPLs: slc, dithered xi", f"{c} VPLs: clamp (equal lights/pixel)",
                f"{c} VPLs: exact sum"], 0.25)
           for c in counts]).save(f"{a.out}/equal_time.jpg", quality=88)


if __name__ == "__main__":
    main()
