"""Reservoirs: keep a bounded number of the survivors met during a walk (the talk's GPU section).

Shading inside the tree walk diverges and storing every survivor costs [#lights x #threads]
memory, so the walk only offers survivors to a reservoir and shading happens afterwards.

* ``Uniform(k)``: reservoir sampling (algorithm R). After |S| offers each survivor is kept with
  probability min(1, k/|S|); weighting every kept light by max(1, |S|/k) keeps the estimate
  unbiased.
* ``Weighted()``: one light, chosen with probability w_j / W (W = sum of the survivors' target
  weights w_j, streamed); the kept light is weighted by W / w_j. Unbiased whenever w_j > 0 for
  every survivor that can contribute; it trades k shadow rays for one (resampled importance
  sampling over the survivors).

Both work on lanes of Dr.Jit arrays; a reservoir's state is a tuple so it can ride in a
``dr.while_loop``.
"""
from slc.backend import dr, mi


class Uniform:
    def __init__(self, k):
        self.k = int(k)
        self.slots = self.k

    def initial(self):
        return (mi.UInt32(0),) + tuple(mi.UInt32(0) for _ in range(self.k))

    def offer(self, state, light, hit, weight, u):
        """Offer ``light`` where ``hit``; ``u`` is a uniform number per lane (weight unused)."""
        count = dr.select(hit, state[0] + 1, state[0])
        slot = dr.select(count <= self.k, count - 1, mi.UInt32(u * mi.Float(count)))
        kept = tuple(dr.select(hit & (slot == s), light, old) for s, old in enumerate(state[1:]))
        return (count,) + kept

    def kept(self, state):
        """-> [(light, weight, active)] for each slot; weight = max(1, |S|/k)."""
        count = state[0]
        w = dr.select(count > self.k, mi.Float(count) / self.k, 1.0)
        return [(light, w, count > s) for s, light in enumerate(state[1:])]


class Weighted:
    slots = 1

    def initial(self):
        return (mi.UInt32(0), mi.Float(0.0), mi.UInt32(0), mi.Float(0.0))

    def offer(self, state, light, hit, weight, u):
        count, total, kept, kept_w = state
        hit = hit & (weight > 0)
        total = dr.select(hit, total + weight, total)
        take = hit & (u * total < weight)
        return (dr.select(hit, count + 1, count), total,
                dr.select(take, light, kept), dr.select(take, weight, kept_w))

    def kept(self, state):
        count, total, light, w = state
        return [(light, dr.select(count > 0, total / w, 0.0), count > 0)]
