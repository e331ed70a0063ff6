"""Operators the nonlinear solver needs, in reduced (modal) coordinates.

The nonlinear forces are local: wall shocks and friction act at nodes, the bit at
x = L, the geometric force at the Gauss points of the elements. Instead of
reconstructing the full 6(n+1) DOF vector at every evaluation, we keep only the rows
of the basis each force needs (e.g. v and w at the nodes, v', w', u' at Gauss points),
and of those rows only the columns (modes) that are not identically zero there:
bending modes in x-y have no w component, and so on. Forces are evaluated at those
points and projected back with the transposes of the same matrices.

Everything is a contiguous float64 / int64 array so that the numba kernel and its
NumPy twin take exactly the same inputs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..fe.assembly import dof
from ..fe.element import U, V, W, gauss_points, interpolation
from ..determinism import single_blas_thread
from ..params import Parameters
from .basis import ReducedBasis


@dataclass
class RowBlock:
    """Rows of the basis at some points, restricted to the modes that are non-zero there."""

    mat: np.ndarray  # (n_points, n_cols)
    cols: np.ndarray  # (n_cols,) indices of the modes

    @classmethod
    def from_rows(cls, rows: np.ndarray, tol: float = 0.0) -> "RowBlock":
        rows = np.atleast_2d(rows)
        scale = np.abs(rows).max() if rows.size else 0.0
        cols = np.flatnonzero(np.abs(rows).max(axis=0) > tol * scale) if rows.size else np.zeros(0, int)
        return cls(np.ascontiguousarray(rows[:, cols], dtype=np.float64), cols.astype(np.int64))

    def full(self, m: int) -> np.ndarray:
        out = np.zeros((self.mat.shape[0], m))
        out[:, self.cols] = self.mat
        return out


@dataclass
class ReducedOperators:
    m: int
    Kr: np.ndarray  # (m, m)
    Gr: np.ndarray  # (m, m) gyroscopic per unit spin (LHS: Omega Gr eta_dot)
    # Gauss points of the geometric force
    gp_u: RowBlock  # u' at Gauss points
    gp_v: RowBlock  # v'
    gp_w: RowBlock  # w'
    gp_EAw: np.ndarray  # EA * weight * h at each Gauss point
    gp_first: np.ndarray  # Gauss-point indices in element 0 (reaction at x = 0)
    gp_first_dNu0: float  # d N_u(node 0) / dx in element 0 (= -1/h)
    # nodes
    node_x: np.ndarray
    nd_v: RowBlock
    nd_w: RowBlock
    nd_tx: RowBlock
    nd_ty: RowBlock
    nd_tz: RowBlock
    node_J: np.ndarray  # lumped rho I_p * tributary length
    contact_nodes: np.ndarray  # nodes where wall contact is evaluated
    # bit (x = L)
    bit_u: np.ndarray  # (m,) u at the last node
    bit_tx: np.ndarray  # (m,) theta_x at the last node
    # reaction rows at x = 0 (constrained DOFs u and theta_x of node 0)
    re_Mu: np.ndarray
    re_Ku: np.ndarray
    re_Mt: np.ndarray
    re_Kt: np.ndarray
    re_lift_u: float  # row-sum of M for u at node 0 (mass in front of the lifted V0)
    re_lift_t: float
    # mid-span node
    mid_node: int
    # gravity load Phi^T f_g, Phi^T M e_u and Phi^T M e_theta_x (e: the lifted unit rigid motions)
    # and the rigid masses e^T M e (None: zero, for hand-built test operators). The constant load of
    # the equation of motion is formed from them by the kernel, with the parameters c, V0, Omega
    # (`lifted_load`): no operator holds a parameter of the motion
    f_gravity: np.ndarray | None = None
    m_lu: np.ndarray | None = None
    m_lt: np.ndarray | None = None
    mass_u: float = 0.0
    mass_t: float = 0.0
    # static axial correction: 1 / lambda of each column of gp_u (empty: off); docs/model.md
    ax_lam_inv: np.ndarray | None = None
    # modal tensors of the polynomial forces (see `modal_tensors`): geometric energy with the static
    # axial correction, and the non-linear gyroscopic force (empty: evaluate at the points)
    geo_Tv: np.ndarray | None = None
    geo_Tw: np.ndarray | None = None
    gyro_G: np.ndarray | None = None

    def __post_init__(self):
        z = np.zeros(self.m)
        for name in ("f_gravity", "m_lu", "m_lt"):
            if getattr(self, name) is None:
                setattr(self, name, z.copy())
        if self.ax_lam_inv is None:
            self.ax_lam_inv = np.zeros(0)
        for name in ("geo_Tv", "geo_Tw", "gyro_G"):
            if getattr(self, name) is None:
                setattr(self, name, np.zeros((0, 0, 0)))

    @property
    def n_gp(self) -> int:
        return self.gp_EAw.size

    @property
    def n_nodes(self) -> int:
        return self.node_x.size


#: How each field of `ReducedOperators` transforms under the random reduced matrices (the change of
#: coordinates eta = C xi of a random mass, a random stiffness K): the one table, read by
#: `uqdrill.physics.rom.transform.apply`. A field without a kind fails a test
#: (tests/uncertainty/test_random_rom.py). Kinds:
#:   invariant: point data (positions, weights, node sets), unchanged;
#:   stiffness: the random K in the new coordinates, C^T K C; gyroscopic: C^T Gr C (antisymmetric);
#:   rows: point rows of the basis, rows C; axial_rows: the u' rows, C restricted to the axial family;
#:   covector: C^T v; mass_covector: C^T M v (rows of the mass); stiffness_covector: C^T K Kr^+ v
#:   (a functional of the elastic force Kr eta); gravity: C^T f_g (C^T M f_g with gravity="random_mass");
#:   (the constant load f_g - c (V0 m_lu + Omega m_lt) that the kernel forms, `lifted_load`, then
#:   transforms as gravity minus the damping of the lifted motion, which follows the mass);
#:   rigid_mass: s + row^T (M - I) lift for the pair of `RIGID_MASS_PAIRS`;
#:   axial_slaving: 1 / lambda of the axial columns in the new coordinates (static correction);
#:   geometric_tensor, gyroscopic_tensor: recomputed from the transformed rows (`modal_tensors`).
OPERATOR_KINDS = {
    "m": "invariant", "Kr": "stiffness", "Gr": "gyroscopic",
    "gp_u": "axial_rows", "gp_v": "rows", "gp_w": "rows",
    "gp_EAw": "invariant", "gp_first": "invariant", "gp_first_dNu0": "invariant",
    "node_x": "invariant", "nd_v": "rows", "nd_w": "rows", "nd_tx": "rows", "nd_ty": "rows", "nd_tz": "rows",
    "node_J": "invariant", "contact_nodes": "invariant",
    "bit_u": "covector", "bit_tx": "covector",
    "re_Mu": "mass_covector", "re_Ku": "stiffness_covector", "re_Mt": "mass_covector", "re_Kt": "stiffness_covector",
    "re_lift_u": "rigid_mass", "re_lift_t": "rigid_mass", "mid_node": "invariant",
    "f_gravity": "gravity", "m_lu": "mass_covector", "m_lt": "mass_covector", "mass_u": "rigid_mass",
    "mass_t": "rigid_mass", "ax_lam_inv": "axial_slaving",
    "geo_Tv": "geometric_tensor", "geo_Tw": "geometric_tensor", "gyro_G": "gyroscopic_tensor",
}
#: the rigid-mass scalars of kind rigid_mass: name -> (mass row, lifted unit motion) of s + row^T (M - I) lift
RIGID_MASS_PAIRS = {"mass_u": ("m_lu", "m_lu"), "mass_t": ("m_lt", "m_lt"), "re_lift_u": ("re_Mu", "m_lu"),
                    "re_lift_t": ("re_Mt", "m_lt")}


def lifted_load(f_gravity, m_lu, m_lt, c, v0, omega, out):
    """The constant load of the equation of motion into `out` (returned): gravity minus the mass-
    proportional damping of the lifted rigid motion, f_g - c (V0 m_lu + Omega m_lt).

    Plain Python on arrays, element by element: the compiled kernel compiles this very function
    (`integrate.phases.jit`) and forms the load once per call from its parameters c, V0, Omega; the
    NumPy twin calls it uncompiled."""
    for k in range(out.size):
        out[k] = f_gravity[k] - c * (v0 * m_lu[k] + omega * m_lt[k])
    return out


def reaction_at_origin(eta, etad, etadd, c, v0, omega, lift_u, lift_t, re_Mu, re_Ku, re_Mt, re_Kt, strain_nl0, EAw0, dNu0):
    """Axial reaction force and torque at x = 0 (drive on string); arrays may carry a leading time axis.

    Rows of M and K at the constrained u and theta_x of node 0 (with the damping of the lifted
    rigid motion), plus the non-linear axial force of element 0 from the non-linear part of its
    axial strain at its Gauss points, `strain_nl0` (s = (v'^2 + w'^2)/2, or the quasi-static
    response c of the static axial correction).
    """
    acc = etadd + c * etad
    nl = dNu0 * strain_nl0 @ EAw0
    ru = c * lift_u * v0 + acc @ re_Mu + eta @ re_Ku + nl
    rt = c * lift_t * omega + acc @ re_Mt + eta @ re_Kt
    return ru, rt


def modal_tensors(gp_u: RowBlock, gp_v: RowBlock, gp_w: RowBlock, EAw: np.ndarray,
                  nd_tx: RowBlock, nd_ty: RowBlock, nd_tz: RowBlock, node_J: np.ndarray):
    """The polynomial forces as tensors on the modes (summed once over the points).

    Geometric energy with the static axial correction (docs/model.md): with s_g = (v'^2 + w'^2)/2,
    p_a = sum_g EA w_g B_u[g, a] s_g = (eta_v^T Tv_a eta_v + eta_w^T Tw_a eta_w) / 2, where
    Tv[a, i, j] = sum_g EA w_g B_u[g, a] B_v[g, i] B_v[g, j] (a over the axial columns of gp_u, i, j
    over the columns of gp_v; Tw alike): the energy eta_a p_a + p^T Lambda^-1 p / 2, its gradient
    and its Hessian are then contractions of Tv, Tw, exact (the same one-point quadrature).
    Gyroscopic force beyond the nominal spin: G[k, a, b] = sum_i J_i P_ty[i, k] P_tx[i, a] P_tz[i, b]
    (k over the theta_y columns, a over theta_x, b over theta_z), so that
    F_ty[k] = -G[k, a, b] txd_a tzd_b and F_tz[b] = G[k, a, b] txd_a tyd_k.
    """
    Tv = np.einsum("g,ga,gi,gj->aij", EAw, gp_u.mat, gp_v.mat, gp_v.mat, optimize=True)
    Tw = np.einsum("g,ga,gi,gj->aij", EAw, gp_u.mat, gp_w.mat, gp_w.mat, optimize=True)
    G = np.einsum("i,ik,ia,ib->kab", node_J, nd_ty.mat, nd_tx.mat, nd_tz.mat, optimize=True)
    return np.ascontiguousarray(Tv), np.ascontiguousarray(Tw), np.ascontiguousarray(G)


@single_blas_thread
def build_operators(rb: ReducedBasis, params: Parameters, n_gauss_nl: int = 1) -> ReducedOperators:
    """Reduced operators of `rb`; of `params` only the strain model and the length (mid-span node) enter.

    The parameters of the motion and of the forces (c, V0, Omega, wall, friction, bit) enter the
    kernel once, as the parameter fields of `integrate.contract.Operators`.

    n_gauss_nl: Gauss points per element for the geometric force (2 integrates the
    von Karman energy of cubic slopes to O(h^4), like the element itself).
    """
    fe = rb.fe
    # The solver enforces the imposed motion at x = 0 by lifting (bc "lifting"); other
    # boundary conditions are accepted for verification (the reaction rows then refer
    # to whatever is held at node 0).
    Phi = rb.Phi
    m = Phi.shape[1]
    ne = fe.n_elements
    h = float(fe.meta["element_length"])
    phi = float(fe.meta["shear_parameter"])
    xi, wq = gauss_points(n_gauss_nl)
    _, dN = interpolation(xi, h, phi)  # (nq, 6, 12)
    nq = xi.size
    # element DOF blocks of the basis: (ne, 12, m)
    edofs = 6 * np.arange(ne)[:, None] + np.arange(12)[None, :]
    Pe = Phi[edofs]  # (ne, 12, m)
    rows_u = np.einsum("qi,eim->eqm", dN[:, U, :], Pe).reshape(ne * nq, m)
    rows_v = np.einsum("qi,eim->eqm", dN[:, V, :], Pe).reshape(ne * nq, m)
    rows_w = np.einsum("qi,eim->eqm", dN[:, W, :], Pe).reshape(ne * nq, m)
    sec = fe.section
    EAw = np.tile(sec.E * sec.A * wq * h, ne)
    if params.strain_model == "linear":
        EAw = np.zeros_like(EAw)

    nodes = np.arange(fe.n_nodes)
    nd = lambda name: Phi[dof(nodes, name)]  # noqa: E731
    J = sec.rho * sec.I_p * np.full(fe.n_nodes, h)
    J[0] = J[-1] = 0.5 * sec.rho * sec.I_p * h

    # the lifted unit rigid motions and their mass couplings (the kernel forms the constant load
    # f_g - c (V0 m_lu + Omega m_lt) from them, `lifted_load`)
    M = fe.M
    e_u = np.zeros(fe.n_dof)
    e_u[dof(nodes, "u")] = 1.0
    e_t = np.zeros(fe.n_dof)
    e_t[dof(nodes, "theta_x")] = 1.0
    m_lu, m_lt = Phi.T @ (M @ e_u), Phi.T @ (M @ e_t)
    gp_u = RowBlock.from_rows(rows_u, 1e-12)
    ax_lam_inv = np.zeros(0)
    if rb.bands.static_correction and rb.static_corrected and gp_u.cols.size:
        if n_gauss_nl != 1:
            raise ValueError(
                f"the static axial correction (Bands.static_correction) needs n_gauss_nl = 1 (one Gauss point "
                f"per element, where the axial strain is exact); got n_gauss_nl = {n_gauss_nl}"
            )
        lam = np.diag(rb.Kr)[gp_u.cols]
        if np.any(lam <= 0):
            raise ValueError("the static axial correction needs every axial vector of the basis to have stiffness (no rigid axial mode)")
        ax_lam_inv = 1.0 / lam

    u0, t0 = int(dof(0, "u")), int(dof(0, "theta_x"))
    Mrow_u = M[u0].toarray().ravel()
    Mrow_t = M[t0].toarray().ravel()
    Krow_u = fe.K[u0].toarray().ravel()
    Krow_t = fe.K[t0].toarray().ravel()

    last = fe.n_nodes - 1
    nd_tx, nd_ty, nd_tz = (RowBlock.from_rows(nd(n), 1e-12) for n in ("theta_x", "theta_y", "theta_z"))
    gp_v, gp_w = RowBlock.from_rows(rows_v, 1e-12), RowBlock.from_rows(rows_w, 1e-12)
    Tv, Tw, G = modal_tensors(gp_u, gp_v, gp_w, EAw, nd_tx, nd_ty, nd_tz, J)
    if not ax_lam_inv.size:  # without the static correction the geometric energy is quartic: points
        Tv = Tw = np.zeros((0, 0, 0))
    return ReducedOperators(
        m=m,
        Kr=np.ascontiguousarray(rb.Kr),
        Gr=np.ascontiguousarray(rb.Gr),
        gp_u=gp_u,
        gp_v=gp_v,
        gp_w=gp_w,
        gp_EAw=np.ascontiguousarray(EAw),
        gp_first=np.arange(nq, dtype=np.int64),
        gp_first_dNu0=-1.0 / h,
        node_x=fe.x.copy(),
        nd_v=RowBlock.from_rows(nd("v"), 1e-12),
        nd_w=RowBlock.from_rows(nd("w"), 1e-12),
        nd_tx=nd_tx,
        nd_ty=nd_ty,
        nd_tz=nd_tz,
        node_J=J,
        contact_nodes=np.arange(1, last, dtype=np.int64),
        bit_u=np.ascontiguousarray(Phi[int(dof(last, "u"))]),
        bit_tx=np.ascontiguousarray(Phi[int(dof(last, "theta_x"))]),
        re_Mu=Mrow_u @ Phi,
        re_Ku=Krow_u @ Phi,
        re_Mt=Mrow_t @ Phi,
        re_Kt=Krow_t @ Phi,
        re_lift_u=float(Mrow_u[dof(nodes, "u")].sum()),
        re_lift_t=float(Mrow_t[dof(nodes, "theta_x")].sum()),
        mid_node=int(np.argmin(np.abs(fe.x - 0.5 * params.L))),
        f_gravity=np.ascontiguousarray(rb.f_gravity),  # g and its direction: structural parameters
        m_lu=m_lu,
        m_lt=m_lt,
        mass_u=float(e_u @ (M @ e_u)),
        mass_t=float(e_t @ (M @ e_t)),
        ax_lam_inv=ax_lam_inv,
        geo_Tv=Tv,
        geo_Tw=Tw,
        gyro_G=G,
    )
