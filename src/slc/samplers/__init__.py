"""Light samplers, by name. Each lives in its own module and implements ``base.LightSampler``."""
import numpy as np

from slc.samplers.auto import AutoSampler
from slc.samplers.base import LightChoice, LightSampler, Option  # noqa: F401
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


def options_of(name: str) -> tuple[Option, ...]:
    """The options sampler ``name`` declares; an unknown name is a ValueError."""
    if name not in SAMPLERS:
        raise ValueError(f"unknown light sampler {name!r}; choose from {', '.join(sorted(SAMPLERS))}")
    return SAMPLERS[name].OPTIONS


def all_options() -> dict[str, tuple[Option, list[str]]]:
    """Every declared option once, in declaration order: name -> (Option, samplers that take it).
    Samplers that share a name share its declaration (auto forwards slc's and bvh's)."""
    out = {}
    for sampler, cls in SAMPLERS.items():
        for opt in cls.OPTIONS:
            if opt.name in out and out[opt.name][0] != opt:
                raise TypeError(f"option {opt.name!r} is declared twice, differently ({sampler})")
            owners = out.setdefault(opt.name, (opt, []))[1]
            if sampler not in owners:  # auto forwards slc's and bvh's, which share light_samples
                owners.append(sampler)
    return out


def check_options(name: str, given) -> None:
    """A ValueError naming the first of ``given`` (option names) that sampler ``name`` does not take."""
    names = [o.name for o in options_of(name)]
    for key in given:
        if key not in names:
            raise ValueError(f"light sampler {name!r} has no option {key!r}; it takes "
                             f"{', '.join(names) or 'none'}")


def make(name: str, lights, scene=None, **options):
    """Build sampler ``name`` for a LightSet with ``options`` (each one it declares in ``OPTIONS``;
    any other is a ValueError, so a misspelt option cannot silently fall back to the default).

    ``scene`` (the Mitsuba scene, not a user option) goes to samplers with ``TAKES_SCENE``: slc's
    automatic tolerance runs its pilot at the camera's first hits. None when the LightSet has no
    finite light of positive power (a scene lit by environment or directional emitters only):
    there is nothing to choose, whichever sampler was asked for.
    """
    check_options(name, options)
    cls = SAMPLERS[name]
    if not np.any(np.asarray(lights.np_power) > 0):
        return None
    if scene is not None and cls.TAKES_SCENE:
        options = dict(options, scene=scene)
    return cls(lights, **options)
