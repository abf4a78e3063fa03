import gc
import os
import sys

import pytest

sys.path.insert(0, os.path.dirname(__file__))  # tests import stattest


@pytest.fixture(scope="session", autouse=True)
def _reference_cache(tmp_path_factory):
    """The exact VPL sums that tests compute go to a temporary cache, never the user's ~/.cache."""
    old = os.environ.get("SLC_CACHE")
    os.environ["SLC_CACHE"] = str(tmp_path_factory.mktemp("slc-cache"))
    yield
    if old is None:
        os.environ.pop("SLC_CACHE", None)
    else:
        os.environ["SLC_CACHE"] = old


@pytest.fixture(scope="module", autouse=True)
def _release_scenes(request):
    """At the end of each test module, drop the scenes it cached (its ``lru_cache`` functions) and
    collect: Dr.Jit traces a virtual call for every live instance of the class (emitters, shapes,
    BSDFs), so scenes that a finished module keeps alive slow every later render in the process
    (measured: a test_slc case 4 s alone, 13 s after test_scenes_builtin; the suite 1,225 -> 598 s)."""
    yield
    for value in vars(request.module).values():
        if callable(getattr(value, "cache_clear", None)):
            value.cache_clear()
    gc.collect()


#: The modules of ``make test-fast`` (unit tests, bad input, small renders: about a minute on 2
#: cores). Every other module's tests are statistical, end-to-end or multi-process and count as
#: ``slow``, so a new module joins the quick target only by being listed here.
FAST_MODULES = {
    "test_auto_sampler", "test_bad_inputs", "test_bvh", "test_compare", "test_export_blender", "test_gpu_bundle",
    "test_layers", "test_light_bounds", "test_lights", "test_reservoir", "test_results_cited", "test_sampler_options",
    "test_samplers", "test_sphere_tree", "test_vpl_culling", "test_vpl_interleave", "test_vpl_rsm", "test_zoo",
}


def pytest_collection_modifyitems(items):
    for item in items:
        if item.module.__name__ not in FAST_MODULES:
            item.add_marker(pytest.mark.slow)
