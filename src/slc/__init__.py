"""slc: Stochastic Light Culling (Tokuyoshi & Harada, JCGT 2016) on Mitsuba 3."""
__version__ = "0.1.0"
