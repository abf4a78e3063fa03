"""Mitsuba integrators written in Python; importing this package registers them."""
from slc.integrators.slc_path import SlcPathIntegrator  # noqa: F401
from slc.integrators.first_hit import SlcPathAovIntegrator  # noqa: F401
