"""Shared statistical checks: tolerances come from the measured standard error, never tuned.

``assert_unbiased`` takes independent estimates (one per pass / frame / run) of a set of
quantities (pixel blocks, light frequencies, ...) and the exact values. For each quantity the
mean's standard error is measured from the estimates themselves; the check fails when any
|mean - exact| exceeds t * SE, with t chosen from the number of quantities so that a correct
estimator fails with probability about ``alpha`` overall (Bonferroni). An SE measured from n runs
is itself uncertain, so t is Student's quantile with n - 1 degrees of freedom, not the normal
one: at 30 runs and 48 quantities it is 5.1, not 4.3 (the normal quantile made correct estimators
fail far more often than ``alpha``).
"""
import math

import numpy as np


def z_for(count, alpha=1e-3):
    """Two-sided normal quantile for a family of ``count`` tests at overall level ``alpha``."""
    from statistics import NormalDist
    return NormalDist().inv_cdf(1 - alpha / (2 * max(count, 1)))


def t_for(count, dof, alpha=1e-3):
    """Student's t quantile for the same family: the Cornish-Fisher expansion of ``z_for`` in
    1/dof (Abramowitz & Stegun 26.7.5; at dof 19, 29 and 149 and 48 entries, the exact t tail beyond
    it is within 0.1 % of the nominal alpha / (2 count), checked by quadrature)."""
    z, v = z_for(count, alpha), float(dof)
    g = ((z ** 3 + z) / 4, (5 * z ** 5 + 16 * z ** 3 + 3 * z) / 96,
         (3 * z ** 7 + 19 * z ** 5 + 17 * z ** 3 - 15 * z) / 384,
         (79 * z ** 9 + 776 * z ** 7 + 1482 * z ** 5 - 1920 * z ** 3 - 945 * z) / 92160)
    return z + sum(gi / v ** (i + 1) for i, gi in enumerate(g))


def block_means(images, block):
    """(passes, H, W, C) -> (passes, nblocks*C): mean over block x block pixel tiles."""
    a = np.asarray(images, np.float64)
    P, H, W = a.shape[:3]
    a = a[:, : H // block * block, : W // block * block]
    a = a.reshape(P, H // block, block, W // block, block, -1).mean(axis=(2, 4))
    return a.reshape(P, -1)


def assert_unbiased(estimates, exact, alpha=1e-3, exact_se=None, min_se=0.0, what="estimate"):
    """estimates: (runs, n) independent samples; exact: (n,) values (or estimates with exact_se,
    whose SE is taken to be as well measured as the estimates' own)."""
    est = np.asarray(estimates, np.float64)
    runs = est.shape[0]
    assert runs >= 20, "need at least 20 independent runs to measure a standard error"
    mean = est.mean(axis=0)
    se = est.std(axis=0, ddof=1) / math.sqrt(runs)
    if exact_se is not None:
        se = np.sqrt(se ** 2 + np.asarray(exact_se, np.float64) ** 2)
    se = np.maximum(se, min_se)
    z = t_for(mean.size, runs - 1, alpha)
    dev = np.abs(mean - np.asarray(exact, np.float64))
    worst = int(np.argmax(dev / np.maximum(se, 1e-300)))
    assert np.all(dev <= z * se + 1e-12), (
        f"{what} biased: entry {worst} mean {mean.flat[worst]:.6g} vs exact "
        f"{np.asarray(exact).flat[worst]:.6g}, |diff| {dev.flat[worst]:.3g} > {z:.2f} SE ({se.flat[worst]:.3g})")
    return mean, se
