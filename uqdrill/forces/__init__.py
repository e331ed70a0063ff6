"""Vectorised NumPy forms of the local forces (post-processing, tests, NumPy twin).

The compiled kernel has its own loop versions in `uqdrill.integrate.newmark`; tests
check that both agree.
"""

from .bitrock import bit_force, bit_regularisation, bit_torque
from .wall import hunt_crossley, friction_torque

__all__ = ["bit_force", "bit_regularisation", "bit_torque", "hunt_crossley", "friction_torque"]
