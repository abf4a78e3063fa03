"""Parsers of option values (command-line flags, sampler ``Option`` types, benchmark arguments): each
returns the value or rejects it with one clear message (an ``argparse.ArgumentTypeError``)."""
import argparse
import math


def positive_float(text):
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not (math.isfinite(v) and v > 0):
        raise argparse.ArgumentTypeError(f"must be a positive finite number, got {text!r}")
    return v


def tolerance(text):
    """slc's epsilon_max: 'auto' (chosen by a pilot) or a positive number."""
    return "auto" if text.strip().lower() == "auto" else positive_float(text)


def _integer(text, lo, hi, rule):
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
    if not lo <= v <= hi:
        raise argparse.ArgumentTypeError(f"must be {rule}, got {text!r}")
    return v


def positive_int(text):
    return _integer(text, 1, math.inf, "a positive integer")


def positive_int_or_auto(text):
    """'auto' (the option's rule picks the number) or a positive integer."""
    return "auto" if text.strip().lower() == "auto" else positive_int(text)


def nonnegative_int(text):
    return _integer(text, 0, math.inf, ">= 0")


def seed(text):
    """Seeds feed 32-bit generators (pass seeds, per-pass xi): larger ones would collide."""
    return _integer(text, 0, 2**31 - 1, "in [0, 2^31)")


def resolution(text):
    """'WxH' -> (W, H), both positive."""
    parts = text.lower().split("x")
    if len(parts) != 2 or not all(p.strip().isdigit() for p in parts):
        raise argparse.ArgumentTypeError(f"expected WIDTHxHEIGHT such as 640x360, got {text!r}")
    w, h = int(parts[0]), int(parts[1])
    if w <= 0 or h <= 0:
        raise argparse.ArgumentTypeError(f"width and height must be positive, got {text!r}")
    return w, h
