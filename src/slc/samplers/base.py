"""The light-sampler interface: which lights a shading point connects to, and with what weight.

A sampler returns ``slots`` choices per shading point. Choice j carries the light index, a Monte
Carlo weight and the light strategy's *deterministic* selection mass m_i(x) used for MIS. The
next-event estimate at x is

    sum_j  weight_j * w_L(y_j) * f(x, y_j) / q(y_j),       y_j ~ q on light index_j,

and is unbiased when E[sum_j weight_j * [index_j = i]] = 1 for every light i that can contribute.
For one-light samplers (uniform, power, light BVH) weight = 1 / pmf(i) and m_i = pmf(i). For
stochastic light culling, weight = c_j / p_i(x) (c_j the reservoir's weight, e.g. max(1, |S|/k)).
The MIS weights w_L = h(m_i q, p_f), w_B = h(p_f, m_i q) sum to one for any mass, so the light term
(unbiased with any weight w_L) and the BSDF term (unbiased with w_B) add up to the full integrand
as long as both sides use the same mass, in expectation: a mass may depend on the draw at x only
through what is independent of light i's own selection. Stochastic light culling's mass uses the
survivors of the half of the lights that i is not in (``ranges.phases``: the two halves draw their xi
independently, so that count does not depend on i's survival): m_i = p_i(x) min(1, k / (n + 1)),
n that count scaled to every other light, about the probability that i is connected. A BSDF-sampled
hit of light j reads the counts from the draw at x (``draw``'s second result, passed to ``mass`` as
``drawn``). A mass depending on the survivors of i's own half, or on |S| itself, would differ between
the two sides and bias the image (docs/architecture.md, "MIS with a light sampler's mass").
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Callable, Optional

from slc import values as A
from slc.backend import mi

if TYPE_CHECKING:
    from slc.lights import LightSet


@dataclass
class LightChoice:
    index: mi.UInt32   # light index into the LightSet
    weight: mi.Float   # Monte Carlo weight (0 where not active)
    mass: mi.Float     # selection mass m_i(x) for MIS (given the draw: ``mass``'s ``drawn``)
    active: mi.Bool


@dataclass(frozen=True)
class Option:
    """One keyword option of a sampler, declared once: ``slc render`` makes its flag and ``--help``
    from it, ``slc_path`` accepts it as a property, and the checkpoint fingerprints it."""
    name: str                      # keyword of the sampler's __init__, property of slc_path
    type: Callable[[str], Any]     # parses the flag's text (an ``slc.values`` parser); rejects bad values
    default: Any
    help: str
    choices: Optional[tuple] = None
    experimental: bool = False     # a mode measurement did not make a default: --help lists it apart

    @property
    def flag(self) -> str:
        return "--" + self.name.replace("_", "-")


#: Shared by every sampler that draws its choices at random (``LightSampler.estimate``).
LIGHT_SAMPLES = Option("light_samples", A.positive_int, 1,
                       "light samples per vertex: N independent draws of the sampler (N shadow rays for uniform, "
                       "power and bvh; N walks of k each for slc), each weighted 1/N")

#: ``connect(choices, sampler, one_ray)``: the integrator's contribution of one draw's choices, its
#: uniforms from ``sampler``; with ``one_ray`` one shadow ray among them (``LightSampler.one_ray``).
Connect = Callable[[list, mi.Sampler, bool], mi.Spectrum]


class LightSampler:
    """Base class. Subclasses set ``name`` and implement ``sample`` and ``mass``."""

    name = "base"      # the registered name (``samplers.SAMPLERS``): auto's stats report its choice by it
    slots = 1          # choices returned per shading point
    OPTIONS: tuple[Option, ...] = ()  # the keyword options of __init__ (see ``Option``)
    TAKES_SCENE = False               # __init__ takes ``scene`` (the Mitsuba scene; not a user option)
    chooses = False                   # picks among candidates by pilot passes first (auto: slc.render.choose)
    one_ray = False                   # a draw of several choices gets one shadow ray, chosen among them (slc)

    def __init__(self, lights: LightSet, light_samples: int = 1):
        self.lights = lights
        if int(light_samples) < 1:
            raise ValueError(f"light_samples must be a positive integer, got {light_samples}")
        #: N draws per vertex: ``estimate`` weighs each 1/N, and every mass (``sample``'s choices and
        #: ``mass``) is N times one draw's, the multi-sample MIS count (Veach's n_i p_i).
        self.light_samples = int(light_samples)

    def begin_pass(self, seed: int, pass_index: int) -> None:
        """Per-pass state (stochastic light culling draws new ranges here). Default: none."""

    def sample(self, x: mi.Point3f, n: mi.Normal3f, sampler: mi.Sampler, active: mi.Bool) -> list[LightChoice]:
        """-> list of ``slots`` LightChoice (one draw; masses already ``light_samples`` times one draw's)
        for shading points x with normals n."""
        raise NotImplementedError

    def draw(self, x: mi.Point3f, n: mi.Normal3f, sampler: mi.Sampler, active: mi.Bool,
             throughput: Optional[mi.Spectrum] = None, vertex: Optional[mi.UInt32] = None
             ) -> tuple[list[LightChoice], tuple]:
        """``sample``'s choices and what ``mass`` needs of this draw at a BSDF-sampled hit from x
        (its ``drawn``): nothing, for samplers whose mass depends on x and the light alone.
        ``throughput``: the path's throughput at x (slc scales its ranges by it); ``vertex``: this
        draw's index along the path, the same in every lane of one call (None: 0; slc lets
        neighbouring lanes share a random choice per draw). Others ignore both."""
        return self.sample(x, n, sampler, active), ()

    def undrawn(self) -> tuple:
        """``drawn`` before any draw (the camera vertex, whose value no weight uses)."""
        return ()

    def estimate(self, x: mi.Point3f, n: mi.Normal3f, sampler: mi.Sampler, active: mi.Bool,
                 connect: Connect, throughput: Optional[mi.Spectrum] = None,
                 vertex: Optional[mi.UInt32] = None) -> tuple[mi.Spectrum, tuple]:
        """Next-event estimate: the mean over ``light_samples`` independent draws of ``connect``'s
        contribution of each draw's choices, and the last draw's ``drawn`` (every draw has the same
        distribution, so any one serves the BSDF side's mass). ``vertex``: the path vertex's index
        (``draw``'s draws are numbered on from it, N per vertex).

        Samplers that connect to a number of lights not known in advance override this.
        """
        total, N, drawn = mi.Spectrum(0.0), self.light_samples, ()
        for j in range(N):
            index = (j if vertex is None else vertex * N + j) if N > 1 else vertex
            choices, drawn = self.draw(x, n, sampler, active, throughput, index)
            if N > 1:
                choices = [LightChoice(c.index, c.weight / N, c.mass, c.active) for c in choices]
            total += connect(choices, sampler, self.one_ray)
        return total, drawn

    def mass(self, x: mi.Point3f, n: mi.Normal3f, index: mi.UInt32, active: mi.Bool, drawn: tuple = ()) -> mi.Float:
        """m_i(x) of light ``index`` at x for the MIS weight of BSDF-sampled hits, given ``drawn``
        (``draw``'s second result at x); equal to a kept choice's mass."""
        raise NotImplementedError

    def stats(self) -> dict[str, Any]:
        """Sampler-specific numbers for the JSON report (e.g. nodes visited)."""
        return {}
