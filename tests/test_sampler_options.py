"""Sampler options are declared once (``samplers.base.Option``): ``slc render --help`` shows each
with its default, the declared defaults are the samplers' own, and an option no sampler declares
is an error in ``samplers.make`` and in ``slc_path``, not silently the default."""
import inspect
import re

import pytest

from slc import integrators  # noqa: F401 - registers slc_path
from slc import samplers, scenes
from slc.backend import mi
from slc.cli import _build_parser
from slc.lights import LightSet


@pytest.fixture(scope="module")
def tiny():
    scene = scenes.load("tiny", (8, 8))
    return scene, LightSet(scene)


def test_unknown_option_raises_in_make(tiny):
    _, lights = tiny
    with pytest.raises(ValueError, match="'slc' has no option 'tolerence'"):
        samplers.make("slc", lights, tolerence=1)
    with pytest.raises(ValueError, match="'bvh' has no option 'k'"):  # slc's option, not bvh's
        samplers.make("bvh", lights, k=3)


def test_unknown_option_raises_in_slc_path():
    with pytest.raises(Exception, match="has no option 'tolerence'"):
        mi.load_dict({"type": "slc_path", "light_sampler": "slc", "tolerence": 1})
    with pytest.raises(Exception, match="unknown light sampler 'slcc'"):
        mi.load_dict({"type": "slc_path", "light_sampler": "slcc"})
    # Mitsuba's own integrator properties stay Mitsuba's; the sampler's go to the sampler.
    integ = mi.load_dict({"type": "slc_path", "light_sampler": "slc", "timeout": 5.0, "k": 3})
    assert integ.sampler_options == {"k": 3}


def test_declared_options_reach_the_sampler(tiny):
    """Through both doors: samplers.make and slc_path's properties (auto forwards bvh's leaf_size)."""
    scene, lights = tiny
    assert samplers.make("slc", lights, k=3, culling="naive", reservoir="weighted", tolerance=0.5).slots == 1
    assert samplers.make("slc", lights, k=3, tolerance=0.5).slots == 3
    integ = mi.load_dict({"type": "slc_path", "light_sampler": "bvh", "leaf_size": 3})
    integ.prepare(scene)
    assert integ.light_sampler.tree.leaf_size == 3
    integ = mi.load_dict({"type": "slc_path", "light_sampler": "slc", "culling": "naive", "tolerance": 0.5})
    integ.prepare(scene)
    assert integ.light_sampler.culling == "naive" and integ.light_sampler.tolerance == 0.5


@pytest.mark.parametrize("name", sorted(samplers.SAMPLERS))
def test_declared_defaults_are_the_samplers_own(name):
    cls = samplers.SAMPLERS[name]
    params = inspect.signature(cls.__init__).parameters
    takes_any = any(p.kind is p.VAR_KEYWORD for p in params.values())
    for opt in cls.OPTIONS:
        assert opt.name in params or takes_any, (name, opt.name)
        if opt.name in params:
            assert params[opt.name].default == opt.default, (name, opt.name)
    if cls.TAKES_SCENE:
        assert "scene" in params, name


def test_every_option_in_help_with_its_default():
    ap = _build_parser()
    render = ap._subparsers._group_actions[0].choices["render"]
    text = " ".join(render.format_help().split())
    declared = samplers.all_options()
    assert {"k", "tolerance", "xi", "exposure", "culling", "reservoir", "leaf_size"} <= set(declared)
    for name, (opt, owners) in declared.items():
        metavar = "{" + ",".join(opt.choices) + "}" if opt.choices else name.upper()
        m = re.search(re.escape(f" {opt.flag} {metavar} "), text)
        assert m, opt.flag
        rest = text[m.end():]
        assert rest[rest.index("(default: "):].startswith(f"(default: {opt.default})"), opt.flag
        assert f"[{', '.join(owners)}]" in rest[:rest.index("(default: ")], opt.flag
