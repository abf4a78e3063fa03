"""Build the Python packages that a GPU machine lacks into one zip (``.gpu/site.zip``, git-ignored).

For a CUDA machine (docs/vpl.md, "The GPU run") with Python 3.12, numpy, tqdm, matplotlib and
pillow but no Mitsuba or Dr.Jit and no access to PyPI, where what can be copied over is limited to
64 MiB, working tree included. Mitsuba's wheel alone is 60 MiB with every variant, so this keeps
one variant (``cuda_ad_rgb``) and ``scalar_rgb``, drops headers, stubs and the spectral data, adds
Dr.Jit, tqdm and the pure-Python packages of file scenes (trimesh, pygltflib and theirs), all at the
versions installed here, and zips them (42 MiB). ``benchmarks/gpu/run.sh`` unpacks it there.

    make gpu-bundle   (= .venv/bin/python benchmarks/gpu/bundle.py)  # for the GPU machine (cp312, CUDA)
    .venv/bin/python benchmarks/gpu/bundle.py --python 3.11 --variant llvm_ad_rgb --out /tmp/local.zip
                                                                    # the same bundle for this machine (a dry run)
"""
import argparse
import importlib.metadata as md
import os
import shutil
import subprocess
import sys
import tempfile
import zipfile

BINARY = ("mitsuba", "drjit")
PURE = ("tqdm", "trimesh", "pygltflib", "dataclasses-json", "marshmallow", "deprecated")
#: What no render reads: headers, CMake and pkg-config files, stubs, the spectral variants' RGB table,
#: the sun-sky data.
DROP = ("mitsuba/include/", "mitsuba/cmake/", "mitsuba/pkgconfig/", "mitsuba/mitsuba_stubs/", "mitsuba/data/sunsky/",
        "mitsuba/data/srgb.coeff", "drjit/include/", "drjit/cmake/")
PLATFORMS = ("manylinux_2_28_x86_64", "manylinux_2_27_x86_64", "manylinux_2_17_x86_64", "manylinux2014_x86_64")
#: At most this much, so that the working tree (about 12 MiB) and the bundle fit in 64 MiB together.
LIMIT = 48 << 20


def download(names, into, python=None):
    cmd = [sys.executable, "-m", "pip", "download", "-q", "--no-deps", "--only-binary=:all:", "-d", into]
    if python:
        cmd += ["--python-version", python, "--implementation", "cp", *sum((["--platform", p] for p in PLATFORMS), [])]
    subprocess.run(cmd + [f"{n}=={md.version(n)}" for n in names], check=True)


def keep(path, variant):
    """Whether a file of the unpacked wheels goes into the bundle: not what no render reads, and of
    Mitsuba's variant modules only ``variant`` and ``scalar_rgb``."""
    if path.startswith(DROP) or path.endswith(".pyi"):
        return False
    folder, _, name = path.rpartition("/")
    module = name.split(".")[0]
    if folder == "mitsuba" and module.startswith(("scalar_", "llvm_", "cuda_")):
        return module in (variant, "scalar_rgb")
    return True


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--python", default="3.12", help="the GPU machine's Python (default: %(default)s)")
    ap.add_argument("--variant", default="cuda_ad_rgb", help="the Mitsuba variant kept (default: %(default)s)")
    ap.add_argument("--out", default=".gpu/site.zip", help="the zip (default: %(default)s)")
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        wheels, site = os.path.join(tmp, "wheels"), os.path.join(tmp, "site")
        download(BINARY, wheels, a.python)
        download(PURE, wheels)
        for w in sorted(os.listdir(wheels)):
            with zipfile.ZipFile(os.path.join(wheels, w)) as z:
                z.extractall(site)
        os.makedirs(os.path.dirname(os.path.abspath(a.out)), exist_ok=True)
        part = a.out + ".part"
        with zipfile.ZipFile(part, "w", zipfile.ZIP_DEFLATED, compresslevel=9) as z:
            for root, _, files in os.walk(site):
                for f in files:
                    full = os.path.join(root, f)
                    rel = os.path.relpath(full, site).replace(os.sep, "/")
                    if keep(rel, a.variant):
                        z.write(full, rel)
        size = os.path.getsize(part)
        if size > LIMIT:
            os.remove(part)
            sys.exit(f"bundle.py: the bundle is {size / 2**20:.1f} MiB, over the {LIMIT >> 20} MiB it may take")
        shutil.move(part, a.out)
    print(f"{a.out}: {size / 2**20:.1f} MiB ({a.variant}, Python {a.python})")


if __name__ == "__main__":
    main()
