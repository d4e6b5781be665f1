"""ieap-rt: closed-loop experiments on ionic electroactive polymer (IEAP) sensor-actuators.

The package is the core; it knows no particular device. Drivers are plugins found through the
entry-point group ``ieap_rt.drivers`` (see :mod:`ieap_rt.rt.backend`).
"""

__version__ = "0.1.0"

__all__ = ["__version__"]
