"""Exact random draws from Mitsuba's float32 uniforms, where a probability depends on more than
their 23 random bits (light selection, reservoir slots and coins), and ``Counter``: uniforms of the
same form hashed from a lane's seed and a counter, for draws inside a walk."""
from slc.backend import mi


#: Bits of the fixed-point uniform ``fixed_point`` builds from two float32 uniforms.
FIXED_BITS = 46


def fixed_point(u1: mi.Float, u2: mi.Float) -> mi.UInt64:
    """a 2^23 + b from two uniforms u1 = a / 2^23, u2 = b / 2^23 (a float32 uniform of Mitsuba's
    samplers has 23 random bits): uniform on the integers [0, 2^46), so ``fixed_point < T`` is a
    coin of probability exactly T / 2^46 (one float32 uniform could not tell 1e-9 from 0)."""
    a, b = mi.UInt64(mi.UInt32(u1 * 8388608.0)), mi.UInt64(mi.UInt32(u2 * 8388608.0))
    return (a << 23) | b


def uniform_index(u1: mi.Float, u2: mi.Float, n: int) -> mi.UInt32:
    """A uniform integer in [0, n) from two uniforms, exact to n / 2^46.

    One float32 uniform has only 2^23 values, so floor(u * n) favours some of 59k lights by
    ~0.6 %: a bias once the weight is 1/pmf. Two of them make a 46-bit fixed-point number.
    """
    # floor((a 2^23 + b) n / 2^46) = floor((a n + floor(b n / 2^23)) / 2^23): no overflow for n < 2^32.
    a, b = mi.UInt64(mi.UInt32(u1 * 8388608.0)), mi.UInt64(mi.UInt32(u2 * 8388608.0))
    return mi.UInt32((a * n + ((b * n) >> 23)) >> 23)


def _mix(x: mi.UInt32) -> mi.UInt32:
    """A 32-bit integer hash of low bias (Wellons' lowbias32: two multiply-xorshift rounds)."""
    x = (x ^ (x >> 16)) * 0x7FEB352D
    x = (x ^ (x >> 15)) * 0x846CA68B
    return x ^ (x >> 16)


class Counter:
    """Pairs of float32 uniforms with 23 random bits each, like two ``next_1d`` of a Mitsuba sampler,
    the n-th pair a hash of (seed, n). A walk that draws at its n-th survivor needs no generator
    state in its loop, where the sampler's 64-bit state rode through the offer's symbolic ``if`` (a
    select per node visited): a pass 0.975x the time on the median zoo scene (docs/slc.md)."""

    def __init__(self, sampler, active=True):
        """A 32-bit seed per lane from two uniforms of ``sampler`` (46 bits folded)."""
        a = mi.UInt32(sampler.next_1d(active) * 8388608.0)
        b = mi.UInt32(sampler.next_1d(active) * 8388608.0)
        self.seed = (a << 9) ^ b

    def pair(self, n: mi.UInt32):
        """The n-th pair (u1, u2) of this lane's stream: 23 bits each of two chained hashes of
        seed + n phi (phi = 2^32 / golden ratio: distinct counters, distinct inputs)."""
        h = _mix(self.seed + n * 0x9E3779B9)
        g = _mix(h ^ 0x5BD1E995)
        scale = 1.0 / 8388608.0
        return mi.Float(h >> 9) * scale, mi.Float(g >> 9) * scale
