"""The compiler of the kernel, and the plain functions it compiles (the pvlib `jcompile` pattern).

`jcompile` is the one decorator of every kernel function (``numba.njit(cache=True)``). The force
laws (`uqdrill.physics.forces.laws`) and the step control (`uqdrill.physics.integrate.control`)
are written as plain Python and compiled here, under the same names: the NumPy twin
(`uqdrill.physics.integrate.reference`) calls the same functions from their own modules,
uncompiled.
"""

from __future__ import annotations

from numba import njit

from .. import control
from ...forces import laws


def jcompile(fn):
    """The kernel's compiler: ``numba.njit(cache=True)``."""
    return njit(cache=True)(fn)


def jinline(fn):
    """`jcompile` for the small phases that take the contract's groups (``ops``, ``st``, ``w``):
    inlined into their caller at compile time (``inline="always"``), because a call passes each
    group by value (every array of it), which would cost more than the phase itself."""
    return njit(cache=True, inline="always")(fn)


# force laws
hunt_crossley = jcompile(laws.hunt_crossley)
wall_potential = jcompile(laws.wall_potential)
wall_divided_difference = jcompile(laws.wall_divided_difference)
friction_torque = jcompile(laws.friction_torque)
bit_force = jcompile(laws.bit_force)
bit_torque = jcompile(laws.bit_torque)
bit_regularisation = jcompile(laws.bit_regularisation)
free_flight_crossing = jcompile(laws.free_flight_crossing)

# step control
step_size = jcompile(control.step_size)
newton_stop = jcompile(control.newton_stop)
reject_unconverged = jcompile(control.reject_unconverged)
contact_events = jcompile(control.contact_events)
reject_for_contact = jcompile(control.reject_for_contact)
grow_step = jcompile(control.grow_step)
close_balance = jcompile(control.close_balance)
record_extremes = jcompile(control.record_extremes)
