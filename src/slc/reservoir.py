"""Reservoirs: keep a bounded number of the survivors met during a walk (the talk's GPU section).

Shading inside the tree walk diverges and storing every survivor costs [#lights x #threads]
memory, so the walk only offers survivors to a reservoir and shading happens afterwards.
Where an offer draws, its uniforms are the lane's ``draws.Counter`` pair for the offer's number,
so no generator state rides in the walk.

* ``Uniform(k)``: reservoir sampling (algorithm R). After |S| offers each survivor is kept with
  probability min(1, k/|S|); weighting every kept light by max(1, |S|/k) keeps the estimate
  unbiased.
* ``Weighted()``: one light, chosen with probability w_j / W (W = sum of the survivors' target
  weights w_j, streamed); the kept light is weighted by W / w_j. Unbiased whenever w_j > 0 for
  every survivor that can contribute; it trades k shadow rays for one (resampled importance
  sampling over the survivors).

Both work on lanes of Dr.Jit arrays; a reservoir's state is a tuple so it can ride in a
``dr.while_loop``. An offer is a symbolic ``if`` on ``hit``: inside a walk its uniforms and arithmetic
run only for packets where a lane meets a survivor, and most nodes visited are not survivors (a pass
took 0.71-1.04x the time of one with the offer evaluated at every node, median 0.83x over five scenes:
``benchmarks/pass_ab.py``, docs/slc.md). A random draw takes two float32 uniforms and makes them one 46-bit
number (``draws.fixed_point``): with one (23 bits) the uniform reservoir's slot favoured
some survivors by up to 6e-3 at 10^5 offers, and the weighted one could not take a light of 1e-9
of the total but with the chance 2^-23 of u = 0 (expected weight 119 instead of 1). The weighted
total is float64: in float32, 1e9 + 1 is 1e9.
"""
from slc.backend import dr, mi
from slc.draws import FIXED_BITS, fixed_point, uniform_index


class Uniform:
    """``groups`` (mi.UInt32, 0 or 1 per light; None: none): the state also counts the survivors of
    group 1 (its last entry), for the sampler's MIS mass (``samplers.slc``)."""

    def __init__(self, k, groups=None):
        self.k = int(k)
        self.slots = self.k
        self.groups = groups

    def initial(self):
        return (mi.UInt32(0),) + tuple(mi.UInt32(0) for _ in range(self.k + (self.groups is not None)))

    def offer(self, state, light, hit, weight, rand):
        """Offer ``light`` where ``hit`` (weight unused): the n-th survivor takes slot n - 1 while
        n <= k, and after that a slot uniform in [0, n) (kept if it is one of the k), from the
        uniforms ``rand.pair(n)`` (exact to n / 2^46)."""
        k, groups = self.k, self.groups

        def met(count, kept, light):
            count = count + 1
            slot = dr.if_stmt(args=(count,), cond=count > k,
                              true_fn=lambda count: uniform_index(*rand.pair(count), mi.UInt64(count)),
                              false_fn=lambda count: count - 1)
            new = tuple(dr.select(slot == s, light, old) for s, old in enumerate(kept[:k]))
            if groups is not None:  # the survivors of group 1
                new += (kept[k] + dr.gather(mi.UInt32, groups, light),)
            return count, new

        count, kept = dr.if_stmt(args=(state[0], tuple(state[1:]), light), cond=hit, true_fn=met,
                                 false_fn=lambda count, kept, light: (count, kept))
        return (count,) + kept

    def kept(self, state):
        """-> [(light, weight, active)] for each slot; weight = max(1, |S|/k)."""
        count = state[0]
        w = dr.select(count > self.k, mi.Float(count) / self.k, 1.0)
        return [(light, w, count > s) for s, light in enumerate(state[1:1 + self.k])]


class Weighted:
    slots = 1

    def initial(self):
        return (mi.UInt32(0), mi.Float64(0.0), mi.UInt32(0), mi.Float(0.0))

    def offer(self, state, light, hit, weight, rand):
        """Keep ``light`` (where ``hit``) with probability weight / total, a 46-bit coin from
        ``rand.pair(n)`` at the n-th offer."""
        def met(state, light, weight):
            count, total, kept, kept_w = state
            total = total + mi.Float64(weight)
            coin = mi.Float64(fixed_point(*rand.pair(count + 1)))  # exact below 2^53
            take = coin < mi.Float64(weight) / total * float(1 << FIXED_BITS)
            return count + 1, total, dr.select(take, light, kept), dr.select(take, weight, kept_w)

        return dr.if_stmt(args=(tuple(state), light, weight), cond=hit & (weight > 0), true_fn=met,
                          false_fn=lambda state, light, weight: state)

    def kept(self, state):
        count, total, light, w = state
        return [(light, mi.Float(dr.select(count > 0, total / mi.Float64(w), 0.0)), count > 0)]
