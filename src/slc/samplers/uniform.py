"""Uniform light selection: every light with probability 1/N (the talk's "uniform sampling")."""
from slc.backend import dr, mi
from slc.draws import uniform_index
from slc.samplers.base import LIGHT_SAMPLES, LightChoice, LightSampler


class UniformSampler(LightSampler):
    name = "uniform"
    OPTIONS = (LIGHT_SAMPLES,)

    def sample(self, x, n, sampler, active):
        N = self.lights.num_lights
        idx = uniform_index(sampler.next_1d(active), sampler.next_1d(active), N)
        return [LightChoice(idx, dr.select(active, mi.Float(N), 0.0), mi.Float(self.light_samples / N), active)]

    def mass(self, x, n, index, active, drawn=()):
        return mi.Float(self.light_samples / self.lights.num_lights)
