"""benchmarks/gpu/bundle.py keeps what one Mitsuba variant needs and drops the rest, checked on the
file list of the Mitsuba and Dr.Jit installed here (the dry run in run.sh's header renders with such
a bundle; the device itself cannot be reached from CI)."""
import importlib.util
import os

import drjit
import mitsuba

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
_spec = importlib.util.spec_from_file_location("bundle", os.path.join(ROOT, "benchmarks", "gpu", "bundle.py"))
bundle = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(bundle)


def _files(package):
    base = os.path.dirname(os.path.dirname(package.__file__))
    top = os.path.dirname(package.__file__)
    return [os.path.relpath(os.path.join(r, f), base).replace(os.sep, "/") for r, _, fs in os.walk(top) for f in fs]


def test_bundle_keeps_one_variant_the_libraries_and_the_plugins():
    files = _files(mitsuba) + _files(drjit)
    kept = {f for f in files if bundle.keep(f, "cuda_ad_rgb")}
    modules = {f.split("/")[1].split(".")[0] for f in kept if f.startswith("mitsuba/") and f.count("/") == 1
               and ".cpython-" in f}
    assert modules == {"cuda_ad_rgb", "scalar_rgb", "mitsuba_ext", "mitsuba_alias"}
    assert {f for f in files if "/plugins/" in f} <= kept  # a scene may name any plugin
    assert {"mitsuba/libmitsuba.so", "mitsuba/libembree3.so", "drjit/libdrjit-core.so"} <= kept
    assert not any(f.endswith(".pyi") or "/include/" in f or f.endswith("srgb.coeff") for f in kept)
    assert any(f.startswith("mitsuba/python/") for f in kept) and any(f.startswith("drjit/cuda/") for f in kept)
