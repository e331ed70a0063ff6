"""The phases of the compiled Newmark kernel (`uqdrill.physics.integrate.newmark`), one module each.

* `jit`: the compiler (`jcompile`) and the plain functions it compiles (force laws, step control);
* `rows`: values of the point rows of the basis and projections back on the modes;
* `geometric`: the large-displacement (von Karman) force and its tangent;
* `local`: the forces at points, one function per family (wall contact, friction, gyroscopic, bit-rock);
* `solve`: the iteration matrix, the residual, the low-rank (Woodbury) tangents, the Newton iteration;
* `balance`: reaction at x = 0, energies, works, the residual of the energy balance;
* `outputs`: outputs on the grid, snapshots, impact episodes, the near-wall screening's reference.
"""
