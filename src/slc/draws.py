"""Exact random draws from Mitsuba's float32 uniforms, where a probability depends on more than
their 23 random bits (light selection, reservoir slots and coins)."""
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
