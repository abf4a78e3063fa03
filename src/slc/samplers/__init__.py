"""Light samplers, by name. Each lives in its own module and implements ``base.LightSampler``."""
import numpy as np

from slc.samplers.auto import AutoSampler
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
    "auto": AutoSampler,
}


def make(name, lights, scene=None, **options):
    """Build sampler ``name`` for a LightSet, passing it the options it declares in ``OPTIONS``.

    ``scene`` (the Mitsuba scene) goes to samplers that declare it: slc's automatic tolerance
    runs its pilot at the camera's first hits. None when the LightSet has no finite light of
    positive power (a scene lit by environment or directional emitters only): there is nothing
    to choose, whichever sampler was asked for.
    """
    cls = SAMPLERS[name]
    if not np.any(np.asarray(lights.np_power) > 0):
        return None
    if scene is not None:
        options = dict(options, scene=scene)
    return cls(lights, **{k: v for k, v in options.items() if k in cls.OPTIONS})
