"""Boundary conditions of the drillstring (model.md section 1).

x = 0: v = w = theta_y = theta_z = 0; u and theta_x carry the imposed motion
(u = V0 t, theta_x = Omega t). x = L: v = w = 0; u, theta_x, theta_y, theta_z free.

Named sets of constrained DOFs:

* ``"lifting"`` (default): the imposed motion is removed by the rigid lifting
  u = V0 t + u~, theta_x = Omega t + theta_x~, so u~ and theta_x~ are also zero at
  x = 0. Axial and torsional modes are fixed-free, bending clamped-pinned; no rigid mode.
* ``"transverse"``: only the transverse conditions (what remains when the imposed
  motion is enforced by Lagrange multipliers, as the authors did). Axial and torsion are
  free-free: two rigid modes (translation along x, rotation about x).
* ``"free"``: nothing constrained (six rigid modes), for tests.
"""

from __future__ import annotations

import numpy as np

from .assembly import DOF_NAMES, FEModel, dof

BOUNDARY_CONDITIONS = ("lifting", "transverse", "free")


def constrained_dofs(model: FEModel, bc: str | list[tuple[int, str]] = "lifting") -> np.ndarray:
    """Sorted global indices of the DOFs held at zero."""
    last = model.n_nodes - 1
    if isinstance(bc, str):
        if bc == "lifting":
            pairs = [(0, n) for n in DOF_NAMES] + [(last, "v"), (last, "w")]
        elif bc == "transverse":
            pairs = [(0, "v"), (0, "w"), (0, "theta_y"), (0, "theta_z"), (last, "v"), (last, "w")]
        elif bc == "free":
            pairs = []
        else:
            raise ValueError(
                f"boundary condition {bc!r} is unknown; choose one of {', '.join(map(repr, BOUNDARY_CONDITIONS))} "
                "or give a list of (node, dof name) pairs"
            )
    else:
        pairs = list(bc)
    out = []
    for node, name in pairs:
        if name not in DOF_NAMES:
            raise ValueError(f"dof name {name!r} unknown; choose from {DOF_NAMES}")
        n = node if node >= 0 else model.n_nodes + node
        if not 0 <= n < model.n_nodes:
            raise ValueError(f"node {node} outside 0..{model.n_nodes - 1}")
        out.append(int(dof(n, name)))
    return np.unique(np.array(out, dtype=np.int64))


def free_dofs(model: FEModel, bc="lifting") -> np.ndarray:
    fixed = constrained_dofs(model, bc)
    mask = np.ones(model.n_dof, dtype=bool)
    mask[fixed] = False
    return np.flatnonzero(mask)
