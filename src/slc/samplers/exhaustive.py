"""Every light at every shading point, no culling: the exhaustive sum used as a reference.

The estimate is sum_i w_L f(x, y_i) L G / q(y_i) with one point y_i per light; each light is
connected exactly once, so its MIS mass is 1. One shadow ray per light per vertex: for small
scenes and references only.
"""
from slc.backend import dr, mi
from slc.samplers.base import LightChoice, LightSampler


class ExhaustiveSampler(LightSampler):
    name = "exhaustive"

    def estimate(self, x, n, sampler, active, connect, throughput=None, vertex=None):
        N = self.lights.num_lights
        power = self.lights.power

        def body(i, total, smp):
            ok = active & (dr.gather(mi.Float, power, i) > 0)
            total += connect([LightChoice(i, mi.Float(1.0), mi.Float(1.0), ok)], smp, False)
            return i + 1, total, smp

        _, total, _ = dr.while_loop(state=(dr.select(active, mi.UInt32(0), mi.UInt32(N)), mi.Spectrum(0.0), sampler),
                                    cond=lambda i, total, smp: i < N, body=body,
                                    labels=("i", "total", "sampler"), label="exhaustive")
        return total, ()

    def mass(self, x, n, index, active, drawn=()):
        return mi.Float(1.0)
