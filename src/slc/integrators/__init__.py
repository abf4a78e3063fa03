"""Mitsuba integrators written in Python; importing this package registers them."""
from slc.integrators.slc_path import SlcPathIntegrator  # noqa: F401
