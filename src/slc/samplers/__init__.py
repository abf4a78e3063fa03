"""Light samplers, by name. Each lives in its own module and implements ``base.LightSampler``."""
import numpy as np

from slc.samplers.base import LightChoice, LightSampler  # noqa: F401
from slc.samplers.bvh import BVHSampler
from slc.samplers.exhaustive import ExhaustiveSampler
from slc.samplers.power import PowerSampler
from slc.samplers.slc import SLCSampler
from slc.samplers.uniform import UniformSampler

SAMPLERS = {
    "uniform": UniformSampler,
    "power": PowerSampler,
    "slc": SLCSampler,
    "exhaustive": ExhaustiveSampler,
    "bvh": BVHSampler,
}


def make(name, lights, **options):
    """Build sampler ``name`` for a LightSet, passing it the options it declares in ``OPTIONS``.

    None when the LightSet has no finite light of positive power (a scene lit by environment or
    directional emitters only): there is nothing to choose, whichever sampler was asked for.
    """
    cls = SAMPLERS[name]
    if not np.any(np.asarray(lights.np_power) > 0):
        return None
    return cls(lights, **{k: v for k, v in options.items() if k in cls.OPTIONS})
