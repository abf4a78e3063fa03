"""Pictures to look at: labelled panels side by side (``slc vpl --compare``) and animations of the
frames (``--gif`` through Pillow, ``--video`` through an ``ffmpeg`` on PATH).

A panel is a tonemapped frame with a small label (method, ms per frame, RMSE) in its top-left corner,
drawn with Pillow's default font on a dark box so that it reads on any image.
"""
import io
import os
import shutil
import subprocess
import tempfile

import numpy as np
from PIL import Image, ImageDraw, ImageFont

from slc import fileio
from slc.errors import InputError

#: An animated GIF is box-filtered to at most this width (a 1920-pixel GIF of 48 frames is ~100 MB).
GIF_WIDTH = 960
FPS = 10
FORMATS = {"gif": "animation.gif", "mp4": "animation.mp4"}


def downsample(rgb, max_width):
    """Box-filter an (H, W, C) image by the smallest integer factor that makes it at most ``max_width`` wide."""
    f = -(-rgb.shape[1] // max_width)
    if f <= 1:
        return rgb
    h, w = rgb.shape[0] // f * f, rgb.shape[1] // f * f
    return rgb[:h, :w].reshape(h // f, f, w // f, f, -1).mean(axis=(1, 3))


def panel(img, label, exposure=1.0, max_width=None):
    """Linear ``img`` -> 8-bit sRGB (H, W, 3), box-filtered to ``max_width``, with ``label`` drawn in
    the top-left corner at about 1/40 of the panel's height (at least 8 px)."""
    rgb = fileio.tonemap(downsample(np.asarray(img, np.float64), max_width) if max_width else img, exposure)
    im = Image.fromarray(rgb)
    draw = ImageDraw.Draw(im)
    font = ImageFont.load_default(size=max(8, im.height // 40))
    pad = max(2, im.height // 200)
    x0, y0, x1, y1 = draw.textbbox((2 * pad, 2 * pad), label, font=font)
    draw.rectangle((x0 - pad, y0 - pad, x1 + pad, y1 + pad), fill=(0, 0, 0))
    draw.text((2 * pad, 2 * pad), label, fill=(255, 255, 255), font=font)
    return np.asarray(im)


def grid(panels, columns=None):
    """Equal-sized panels in rows of ``columns`` (default: all in one row); a short last row is
    filled with black."""
    columns = columns or len(panels)
    h, w, c = panels[0].shape
    rows = -(-len(panels) // columns)
    out = np.zeros((rows * h, columns * w, c), np.uint8)
    for i, p in enumerate(panels):
        r, q = divmod(i, columns)
        out[r * h:(r + 1) * h, q * w:(q + 1) * w] = p
    return out


def write_png(path, rgb):
    """An 8-bit sRGB picture as PNG, atomically."""
    buf = io.BytesIO()
    Image.fromarray(rgb).save(buf, format="PNG")
    fileio.write_bytes(path, buf.getvalue(), ".png")


def check_writer(fmt):
    """An InputError now, before rendering, when ``fmt``'s writer is missing (mp4 needs ffmpeg)."""
    if fmt == "mp4" and shutil.which("ffmpeg") is None:
        raise InputError("--video needs an ffmpeg executable on PATH to write MP4, and none was found "
                         "(install ffmpeg, or use --gif)")


def _gif(frames):
    ims = [Image.fromarray(f) for f in frames]
    buf = io.BytesIO()
    ims[0].save(buf, format="GIF", save_all=True, append_images=ims[1:], duration=int(1000 / FPS), loop=0)
    return buf.getvalue()


def _mp4(frames):
    """H.264 through ffmpeg: the 8-bit frames piped raw, padded to even sizes (yuv420p needs them)."""
    h, w, _ = frames[0].shape
    with tempfile.TemporaryDirectory() as d:
        path = os.path.join(d, "out.mp4")
        cmd = ["ffmpeg", "-loglevel", "error", "-y", "-f", "rawvideo", "-pix_fmt", "rgb24", "-s", f"{w}x{h}",
               "-r", str(FPS), "-i", "-", "-vf", "pad=ceil(iw/2)*2:ceil(ih/2)*2", "-pix_fmt", "yuv420p", path]
        proc = subprocess.run(cmd, input=b"".join(np.ascontiguousarray(f).tobytes() for f in frames),
                              capture_output=True)
        if proc.returncode != 0 or not os.path.isfile(path):
            msg = proc.stderr.decode(errors="replace").strip().splitlines()
            raise RuntimeError(f"ffmpeg failed ({proc.returncode}): {msg[-1] if msg else 'no output'}")
        with open(path, "rb") as f:
            return f.read()


def write_animation(out, fmt, frames):
    """The 8-bit frames as ``out/animation.gif`` or ``.mp4``; -> the file's name."""
    name = FORMATS[fmt]
    fileio.write_bytes(os.path.join(out, name), _gif(frames) if fmt == "gif" else _mp4(frames), "." + fmt)
    return name
