"""Vectorised NumPy forms of the local force laws (post-processing, tests, the NumPy twin).

The compiled kernel has its own loop versions in `uqdrill.integrate.newmark`; the tests
check that kernel and twin agree.
"""

from .bitrock import bit_force, bit_regularisation, bit_torque
from .wall import hunt_crossley

__all__ = ["bit_force", "bit_regularisation", "bit_torque", "hunt_crossley"]
