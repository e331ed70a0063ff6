"""Small builders shared by the dynamics tests."""

from __future__ import annotations

import numpy as np

from uqdrill import Parameters
from uqdrill.fe import assemble
from uqdrill.rom import Bands, reduced_basis
from uqdrill.rom.operators import RowBlock, ReducedOperators, build_operators

# no wall within reach, no gravity, no bit, no spin, no damping: a linear conservative system
QUIET = dict(R_bh=2.0, g=0.0, gamma_br=0.0, omega=0.0, v0=0.0, c=0.0, strain_model="linear")


def model(params: Parameters, n_elements: int = 20, bands: Bands | None = None, bc="lifting"):
    rb = reduced_basis(assemble(params, n_elements), bands or Bands(), bc=bc)
    return rb, build_operators(rb, params)


def point_mass_operators(k_linear: float = 0.0) -> ReducedOperators:
    """A unit point mass moving in the y-z plane (2 DOF: v, w), wall at `gap` from the axis.

    Node 1 is the mass; nodes 0 and 2 exist only so the arrays have the usual layout.
    """
    m = 2
    z = lambda *s: np.zeros(s)  # noqa: E731
    I3 = np.zeros((3, 2))
    I3[1, 0] = 1.0
    J3 = np.zeros((3, 2))
    J3[1, 1] = 1.0
    empty = RowBlock(np.zeros((3, 0)), np.zeros(0, dtype=np.int64))
    gp_empty = RowBlock(np.zeros((1, 0)), np.zeros(0, dtype=np.int64))
    return ReducedOperators(
        m=m,
        Kr=k_linear * np.eye(m),
        Gr=z(m, m),
        gp_u=gp_empty, gp_v=gp_empty, gp_w=gp_empty,
        gp_EAw=np.zeros(1), gp_first=np.zeros(1, dtype=np.int64), gp_first_dNu0=0.0,
        node_x=np.array([0.0, 1.0, 2.0]),
        nd_v=RowBlock.from_rows(I3), nd_w=RowBlock.from_rows(J3),
        nd_tx=empty, nd_ty=empty, nd_tz=empty,
        node_J=np.zeros(3),
        contact_nodes=np.array([1], dtype=np.int64),
        bit_u=z(m), bit_tx=z(m),
        re_Mu=z(m), re_Ku=z(m), re_Mt=z(m), re_Kt=z(m),
        re_lift_u=0.0, re_lift_t=0.0,
        mid_node=1,
    )
