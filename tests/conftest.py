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
