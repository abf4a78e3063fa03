"""``auto``: the light sampler that measures best on this scene, chosen by pilot passes.

Which sampler wins depends on the scene (docs/auto.md: on the scene zoo stochastic light culling
has 0.16x to 0.98x the light BVH's error at equal time and up to 1.06x that of the BVH with six light
samples per vertex, and uniform sampling wins with one light),
and a model of the variance cannot see visibility, materials or the pass cost. So ``auto`` measures: before the
render, every candidate c renders a few pilot passes (``slc.render.choose``), and

    e_c = (mean over pixels of the variance of one pass) * (seconds per pass)

is its squared RMSE after one second (rmse@1s^2, the equal-time error of an unbiased sampler).
``auto`` then *is* the candidate of least e_c for every later pass of the image. The first pilot
passes are not part of the image: the choice depends on their spread, and with a skewed estimator
(a rare bright path) a low spread goes with a low mean, so keeping the chosen sampler's pilot
passes would bias the image low. With a time budget the pilot's later passes join the image with
weights fixed before each pass from the passes before it (``slc.render.choose``), and the passes of
the choice weigh the rest, 1 - W: every candidate is unbiased and no weight depends on the pass it
weighs, so neither does the image's expectation. The pilot costs the image a bounded share of the
time (its passes not in the image or less precise than the best's, ``slc.render.PILOT_SHARE``) or a fixed number of passes
(``PILOT_PASSES`` for ``--spp``).
"""
import argparse

from slc import metrics
from slc.samplers.base import LightSampler, Option
from slc.samplers.bvh import BVHSampler
from slc.samplers.power import PowerSampler
from slc.samplers.slc import DEFAULT_K, SLCSampler
from slc.samplers.uniform import UniformSampler

#: The samplers ``auto`` chooses among (``--candidates``): name -> (sampler class, the options that make
#: it this candidate), each with its defaults for the rest but the options given. ``bvh-k`` is the light
#: BVH with as many light samples per vertex as slc keeps lights (its k): the same number of shadow rays
#: per vertex, which on most zoo scenes beats the BVH's one (docs/auto.md). ``slc-cosine`` is slc
#: with the emission cosine in its ranges: it wins on façades of windows and loses where one-sided lights
#: face every way (string lights), and the two tie on the median scene (docs/slc.md), so auto measures both.
CANDIDATES = {"uniform": (UniformSampler, {}), "power": (PowerSampler, {}), "bvh": (BVHSampler, {}),
              "bvh-k": (BVHSampler, {"light_samples": DEFAULT_K}),
              "slc": (SLCSampler, {}), "slc-cosine": (SLCSampler, {"range_shape": "cosine"})}

#: Options of a candidate that take the value of another option where that one is given: bvh-k's
#: light samples follow slc's ``--k``.
FOLLOWS = {"bvh-k": {"light_samples": "k"}}


def resolve(name, given=None):
    """Candidate ``name`` as a sampler to build -> (registered sampler name, its options): the
    candidate's own (``FOLLOWS`` the given options they follow), overridden by the ``given`` ones that
    are set (not None). How auto builds its candidates and how the workers of a cluster render auto's
    choice."""
    cls, own = CANDIDATES[name]
    given = {k: v for k, v in (given or {}).items() if v is not None}
    own = {**own, **{o: given[f] for o, f in FOLLOWS.get(name, {}).items() if f in given}}
    return cls.name, {**own, **given}


DEFAULT_CANDIDATES = ",".join(CANDIDATES)


def parse_candidates(text):
    """Comma-separated names of ``CANDIDATES``, at least one, each once -> the list; else a ValueError."""
    names = [n.strip() for n in str(text).split(",") if n.strip()]
    if not names or any(n not in CANDIDATES for n in names) or len(set(names)) != len(names):
        raise ValueError(f"candidates must be distinct names among {', '.join(CANDIDATES)}, got {text!r}")
    return names


def candidate_names(text):
    """``--candidates``' type: ``parse_candidates``, its error as argparse's."""
    try:
        return ",".join(parse_candidates(text))
    except ValueError as e:
        raise argparse.ArgumentTypeError(str(e)) from None


class AutoSampler(LightSampler):
    name = "auto"
    OPTIONS = SLCSampler.OPTIONS + BVHSampler.OPTIONS + (
        Option("candidates", candidate_names, DEFAULT_CANDIDATES,
               "the samplers whose pilot passes auto measures (comma-separated; bvh-k: bvh with --light-samples "
               "equal to slc's --k, measured by default unless --light-samples is given; slc-cosine: slc with "
               "--range-shape cosine, measured by default only where that renders otherwise than slc)"),)
    TAKES_SCENE = True
    chooses = True

    def __init__(self, lights, scene=None, candidates=DEFAULT_CANDIDATES, **options):
        super().__init__(lights)
        self.candidates = {}
        for name in parse_candidates(candidates):
            if candidates == DEFAULT_CANDIDATES and not self._measures(name, options):
                continue
            cls = CANDIDATES[name][0]
            own = {o.name for o in cls.OPTIONS}
            kw = {k: v for k, v in resolve(name, options)[1].items() if k in own}
            self.candidates[name] = cls(lights, scene=scene, **kw) if cls.TAKES_SCENE else cls(lights, **kw)
        self.inner, self.chosen, self.measured, self.pilot_seconds = None, None, {}, 0.0
        if len(self.candidates) == 1:  # nothing to measure
            self.decide(next(iter(self.candidates)))
        elif lights.num_lights == 1 and "uniform" in self.candidates:
            # One light: every candidate connects to it at every vertex (slc with a probability of at
            # most 1), so they differ only in what a draw costs, and uniform's costs least.
            self.decide("uniform")

    def _measures(self, name, options):
        """Whether the default candidates measure ``name`` here: bvh-k only where no
        ``--light-samples`` was given (it would hold for both BVHs) and it draws more than one; slc-cosine
        only where it renders otherwise than slc, i.e. where no ``--range-shape`` was given (it would hold
        for both) and the shapes differ (``SLCSampler.one_sided``: a live one-sided light, ranges in use)."""
        if name == "bvh-k":
            return options.get("light_samples") is None and resolve(name, options)[1]["light_samples"] > 1
        if name == "slc-cosine":
            return options.get("range_shape") is None and self.candidates["slc"].one_sided
        return True

    def use(self, name):
        """Render the next passes with candidate ``name`` (the pilot's turn, or the choice)."""
        self.inner = self.candidates[name]
        self.slots = self.inner.slots

    def choose(self, measured):
        """``measured``: name -> {"pixel_variance", "pass_seconds", ...} of the pilot; -> the name of
        least rmse@1s, which every later pass uses."""
        self.measured = {n: dict(m, rmse_at_1s=metrics.rmse_at_1s(m["pixel_variance"], m["pass_seconds"]))
                         for n, m in measured.items()}
        measured = self.measured
        self.decide(min(measured, key=lambda n: measured[n]["rmse_at_1s"]))
        return self.chosen

    def decide(self, name):
        """Take ``name`` for good (``choose``'s result, or a resumed render's recorded choice); the
        other candidates are let go (at 10^6 lights their trees and tables hold hundreds of MB)."""
        if name not in self.candidates:
            raise ValueError(f"auto has no candidate {name!r}; it has {', '.join(self.candidates)}")
        self.chosen = name
        self.use(name)
        self.candidates = {n: s if n == name else None for n, s in self.candidates.items()}

    def _current(self):
        if self.inner is None:
            raise RuntimeError("auto chooses its sampler by pilot passes: render with slc_path (mi.render or "
                               "slc.render.render), or call decide first")
        return self.inner

    def begin_pass(self, seed, pass_index):
        self._current().begin_pass(seed, pass_index)

    def sample(self, x, n, sampler, active):
        return self._current().sample(x, n, sampler, active)

    def draw(self, x, n, sampler, active, throughput=None, vertex=None):
        return self._current().draw(x, n, sampler, active, throughput, vertex)

    def undrawn(self):
        return self._current().undrawn()

    def estimate(self, x, n, sampler, active, connect, throughput=None, vertex=None):
        return self._current().estimate(x, n, sampler, active, connect, throughput, vertex)

    def mass(self, x, n, index, active, drawn=()):
        return self._current().mass(x, n, index, active, drawn)

    def stats(self):
        inner = self.candidates[self.chosen].stats() if self.chosen else {}
        return dict(inner, chosen=self.chosen, candidates=list(self.candidates), pilot=self.measured,
                    pilot_seconds=self.pilot_seconds)
