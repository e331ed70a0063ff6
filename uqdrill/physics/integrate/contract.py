"""The kernel contract: what the Newmark kernel takes, grouped by lifetime.

The compiled kernel (`newmark.run`) and its NumPy twin (`reference.run`) take the same four
groups, as NamedTuples (numba compiles attribute access on them like struct fields):

=============  ====================================================  ===========================
group          holds                                                 lifetime
=============  ====================================================  ===========================
``Operators``  reduced operators and point rows of the basis          one built model + parameters
``Settings``   solver and shock-counting settings                    one simulation
``State``      the integrator state (eta, rates, tangents, counters)  advanced by every call
``Outputs``    output buffers the kernel fills                        one simulation (grown by
                                                                      the driver when full)
``Work``       the kernel's work arrays (`newmark.new_work`)            one call of ``run``
=============  ====================================================  ===========================

Scalar state lives in two arrays, ``State.sf`` (float) and ``State.si`` (int), indexed by the
``S_*`` and ``I_*`` constants below; the energy columns of ``Outputs.energy`` by ``E_*``.
Everything is float64 / int64 (int8 for flags) and C-contiguous.

To add a force: write its law in `uqdrill.physics.forces.laws`, its point rows in
`uqdrill.physics.rom.operators` (with their kind in ``OPERATOR_KINDS`` there, for the random
reduced matrices), add the rows to ``Operators`` here under the same names, evaluate it in its
family's function of `phases.local` and in `reference.local_forces`, and give its work a force part
``F_*`` and a column in ``E_*`` (docs/architecture.md, "Every place a new force touches").
"""

from __future__ import annotations

from collections import namedtuple

# --------------------------------------------------------------------------- groups
#: ``Operators`` speaks the vocabulary of the reduced model: every field is a field of
#: `uqdrill.physics.rom.operators.ReducedOperators` by the same name (a RowBlock ``X`` enters as
#: ``X_mat`` and ``X_cols``), a quantity derived from one (`DERIVED_OPERATORS`), or a force-side
#: parameter (`PARAMETER_OPERATORS`); `integrate.solver.kernel_operators` fills it by these rules.
Operators = namedtuple(
    "Operators",
    [
        # linear reduced operators: eta_dd + (c I + Omega Gr) eta_d + Kr eta = F(eta, eta_d) + fconst
        "Kr", "Gr",
        # gravity load, mass couplings of the lifted rigid motion (m_lu = Phi^T M e_u,
        # m_lt = Phi^T M e_theta_x) and the rigid masses e^T M e: the constant load
        # fconst = f_gravity - c (v0 m_lu + omega m_lt) (`rom.operators.lifted_load`, formed by the
        # kernel into Work.fconst) and the energy bookkeeping
        "f_gravity", "m_lu", "m_lt", "mass_u", "mass_t",
        # Gauss points of the geometric force: u', v', w' rows (matrix, mode columns), EA * weight
        "gp_u_mat", "gp_u_cols", "gp_v_mat", "gp_v_cols", "gp_w_mat", "gp_w_cols", "gp_EAw",
        # static correction of the truncated axial family: 1 / lambda of each column of gpu (empty: off)
        "ax_lam_inv",
        # modal tensors (rom.operators.modal_tensors): geometric energy with the static correction
        # (Tv, Tw: axial x v x v, axial x w x w; empty: Gauss-point evaluation) and the gyroscopic
        # force (G: theta_y x theta_x x theta_z columns)
        "geo_Tv", "geo_Tw", "gyro_G",
        # nodes: v, w, theta_x, theta_y, theta_z rows; lumped spin inertia; positions; contact candidates
        "nd_v_mat", "nd_v_cols", "nd_w_mat", "nd_w_cols", "nd_tx_mat", "nd_tx_cols", "nd_ty_mat", "nd_ty_cols", "nd_tz_mat", "nd_tz_cols",
        # the v and w rows transposed (columns x nodes), for the evaluation at every node, and the
        # Euclidean norm of each node's v and w rows (the near-wall screening bound)
        "nd_v_matT", "nd_w_matT", "nd_v_norm", "nd_w_norm",
        "node_J", "node_x", "contact_nodes",
        # bit (x = L): rows of u and theta_x
        "bit_u", "bit_tx",
        # reaction at x = 0: rows of M and K at the constrained u, theta_x of node 0; Gauss points
        # of element 0; row sums of M in front of the lifted motion; d N_u0 / dx in element 0
        "re_Mu", "re_Ku", "re_Mt", "re_Kt", "gp_first", "re_lift_u", "re_lift_t", "gp_first_dNu0",
        # the parameters (SI), the only door by which they enter the kernel: damping, imposed
        # motion, wall, friction, bit
        "c", "omega", "v0", "k1", "k2", "cfs", "mufs", "rbh", "gap", "epsf", "fsign",
        "gbr", "abr", "mubr", "bitreg", "biteps",
    ],
)

#: the derived fields of ``Operators``: name -> (RowBlock of ReducedOperators, how): "transpose" (its
#: rows transposed, columns x points) or "row_norm" (the Euclidean norm of each point's row)
DERIVED_OPERATORS = {"nd_v_matT": ("nd_v", "transpose"), "nd_w_matT": ("nd_w", "transpose"),
                     "nd_v_norm": ("nd_v", "row_norm"), "nd_w_norm": ("nd_w", "row_norm")}
#: the integer fields of ``Operators`` (every ``*_cols`` too)
INTEGER_OPERATORS = ("gp_first", "contact_nodes")
#: the fields of ``Operators`` that are parameters (`integrate.solver.kernel_operators`)
PARAMETER_OPERATORS = ("c", "omega", "v0", "k1", "k2", "cfs", "mufs", "rbh", "gap", "epsf", "fsign",
                       "gbr", "abr", "mubr", "bitreg", "biteps")

Settings = namedtuple(
    "Settings",
    [
        "dt", "dt_contact", "dt_min", "tol", "max_iter", "method", "coarsen_after", "geo_every",
        "beta", "gamma",
        # start-up: steps no longer than dt_startup while t < t_startup
        "t_startup", "dt_startup",
        # 1: a step in which a node leaves the wall is redone at dt_contact, like an impact
        "refine_release",
        # the contact onset located from the step's predictor (`control.onset_ahead`): LOOKAHEAD_OFF,
        # LOOKAHEAD_ON (a long step whose predicted end enters the wall is taken at dt_contact directly) or
        # LOOKAHEAD_COUNT (the prediction counted against the solved step, not acted on); its margin [m]
        "onset_lookahead", "onset_margin",
        # 1: a Newton iteration that does not contract takes half its increment (`control.newton_damping`)
        "newton_damping",
        # elastic wall force over a step: 0 trapezoidal (endpoint average), 1 discrete gradient
        "wall_scheme",
        # impact episodes: separation length [m], release indentation [m] (a positive depth)
        "shock_separation", "shock_release",
    ],
)

State = namedtuple(
    "State",
    [
        "sf", "si",  # scalar state, see S_* and I_*
        "eta", "etad", "etadd",  # reduced coordinates of the elastic motion and their rates
        "KG",  # geometric tangent (refreshed every geo_every steps)
        "accel",  # physical acceleration at the last accepted step (etadd is the scheme's, see newmark)
        "delta",  # indentation r - gap of every node at the last accepted step (-gap at the ends)
        "xv", "xw",  # lateral displacements v, w of every node at the last accepted step
        "r_ref", "eta_ref",  # reference radii and coordinates of the near-wall screening
        "engaged",  # int8 per node: engaged in an impact episode
        "fparts",  # (N_PARTS, m) modal forces at the last accepted step, for the work integrals
        "axq",  # Lambda^-1 p of the static axial correction at the last evaluation
        "erow",  # energy columns at the last accepted step (N_E)
    ],
)

Outputs = namedtuple(
    "Outputs",
    [
        "t_out", "eta", "etad",  # uniform output grid and the state on it
        "reaction",  # (n_out, 2) reaction force and torque at x = 0 on the grid
        "energy",  # (n_out, N_E) energy balance on the grid
        "entries",  # (n_out,) node entries into the wall per output bin
        "node_entries",  # (n_nodes,) node entries per node
        "t_snap", "snap_eta",  # deformed-shape snapshots
        "ep_time", "ep_node", "ep_speed",  # impact episodes: entry time, node, radial entry speed
    ],
)

#: the kernel's work arrays (`newmark.new_work`), allocated once per call of `newmark.run` and
#: grouped by what they live for; nothing in them survives a call (the state is ``State``)
Work = namedtuple(
    "Work",
    [
        # one evaluation of the local forces (`phases.local.local_forces`): indentation and v, w of
        # every node, the nodes evaluated, modal force parts (N_PARTS, m), diagnostics (D_*), the
        # factored local tangents (tan_coef is scratch past the dg[D_NTAN] rows in use)
        "dnew", "vnew", "wnew", "cand", "pnew", "dg", "tan_nodes", "tan_coef", "bit_tan",
        # one Newton iteration: forces (all, geometric), residual, acceleration iterate, end state
        # of the step, its predictor; the products D xd, Kr x, A^-1 r and the Woodbury correction
        # of the solve; the geometric force's Tv eta_v, Tw eta_w (flat), p (`phases.geometric`) and the
        # gyroscopic force's G txd (nty * ntz, `phases.local.gyroscopic_force`)
        "F", "Fgeo", "r", "a", "x", "xd", "xp", "xdp", "dxv", "kxv", "yv", "zv", "geo_Yv", "geo_Yw", "geo_p",
        "gyro_h",
        # one accepted step: physical acceleration, energy row
        "aphys", "erow",
        # one call: the constant load fconst = f_gravity - c (v0 m_lu + omega m_lt) of the
        # parameters (`rom.operators.lifted_load`), D = c I + Omega Gr, the gyroscopic tensor as planes
        # (`phases.local.gyroscopic_planes`) and the geometric tensors geo_Tv, geo_Tw as planes
        # (`phases.rows.planes`), the iteration matrix A and the inverses of A cached by step
        # size (inv_dt[c]: the step of slot c, -1 empty; inv_at = [next slot, current slot];
        # dt_a[0]: the step of the current inverse, -1 none), the contact rejections in a row, and
        # the constants lim = [max |P_v[i]|, max |P_w[i]|, |fconst| + 1]
        "fconst", "D", "gyro_T", "geo_Pv", "geo_Pw", "A", "inv_dt", "inv_store", "inv_at", "dt_a", "in_a_row", "lim",
        # the near-wall screening by blocks of SCREEN_BLOCK contact nodes: (N_SB, number of blocks), rows
        # SB_*; the row norms made with the work arrays (`phases.local.screen_block_norms`), the radii and
        # the nodes always evaluated at the start of a call and after every accepted step (`screen_blocks`)
        "screen_blk",
        # the Woodbury update of the local tangents (`phases.woodbury`): for each cached inverse of A
        # (slot c) its transpose and the bit's rows of Z^T, (A^-1 U_bit)^T (U_bit: the rows of u and
        # theta_x at the bit); the update of the last refresh of the tangents,
        # of rank r <= 2 + 3 WOODBURY_NODES: the columns of U by their non-zero entries (values, modes;
        # the bit's two made with the work arrays, `phases.woodbury.columns`), Z^T = (A^-1 U)^T and Z, S by
        # columns within its blocks, the LU factors of M = I + U^T Z S and their pivots, three vectors of
        # the rank's size; and (A + U S U^T)^-1 when more nodes are in contact
        "invT_store", "bit_ZT", "wb_vals", "wb_idx", "wb_ZT", "wb_Z", "wb_S", "wb_M", "wb_piv", "wb_t",
        "inv_full",
        # one call: the diagonal of Kr when Kr is diagonal (the nominal basis: `rom.basis._diagonal_stiffness`),
        # else empty (random reduced matrices): Kr x is then its product with the diagonal (`phases.solve.residual`,
        # `phases.balance.energy_row`), the same numbers as the whole product, whose other terms are zeros
        "kr_diag",
    ],
)
#: the most nodes in contact whose tangents update the inverse of the iteration matrix by Woodbury
#: (`phases.woodbury`; a rank 2 + 3 n where the update costs about what an inverse does): with more,
#: the matrix A + U S U^T is inverted instead
WOODBURY_NODES = 16
L_NVMAX, L_NWMAX, L_FNORM = range(3)
# the screening blocks (Work.screen_blk rows): the largest reference radius, v-row norm and w-row norm of
# a block's nodes, and how many of them are always evaluated (engaged, or in contact at the step's start)
SB_R, SB_NV, SB_NW, SB_KEEP = range(4)
N_SB = 4
SCREEN_BLOCK = 16  # contact nodes per screening block
# what an evaluation of the local forces screens (`phases.local.local_forces`): nothing (every node
# evaluated), every node's indentation (exact or its bound: the end of a step), or only the nodes
# that can touch the wall (a Newton iteration: the other nodes' indentations are not written)
SCREEN_OFF, SCREEN_NODES, SCREEN_CANDIDATES = range(3)

# --------------------------------------------------------------------------- state indices
(S_T, S_DT, S_MAXR, S_DTMINUSED, S_ERRT, S_E0, S_PIN, S_FBIT, S_TBIT, S_TFRIC,
 S_MAXRES, S_ETA, S_RU, S_RT, S_LAUNTIL) = range(15)
N_SF = 15

(I_STEPS, I_REJ, I_ITER, I_QUIET, I_KOUT, I_ENTRIES, I_STATUS, I_GEOAGE, I_KSNAP, I_REJCONT,
 I_REFRESH, I_GEOTAN, I_NEP, I_REJREL, I_LAFIRE, I_LAFALSE, I_LAMISS, I_DAMPED) = range(18)
N_SI = 18
# the onset look-ahead (Settings.onset_lookahead; counters I_LA*: `control.onset_ahead`, `control.tally_lookahead`)
LOOKAHEAD_OFF, LOOKAHEAD_ON, LOOKAHEAD_COUNT = 0, 1, 2

# modal force parts of an evaluation (State.fparts rows): the dissipative wall force, the friction
# and the bit (for the work integrals), the elastic wall force at the end of the step and its
# discrete gradient over the step
F_WALL_DISS, F_FRIC, F_BIT, F_WALL_EL, F_WALL_DG = range(5)
N_PARTS = 5
WALL_TRAPEZOIDAL, WALL_DISCRETE_GRADIENT = 0, 1

# energy columns (Outputs.energy, State.erow); energies at the instant, works cumulative from t = 0
(E_KINETIC, E_STRAIN, E_WALL, E_GRAVITY, E_MECHANICAL,
 W_IMPOSED, W_DAMPING, W_WALL, W_FRICTION, W_BIT, E_RESIDUAL, E_INJECTED_X0) = range(12)
N_E = 12
ENERGY_COLUMNS = (
    "energy_kinetic", "energy_strain", "energy_wall", "energy_gravity", "energy_mechanical",
    "work_imposed", "work_damping", "work_wall", "work_friction", "work_bit", "energy_residual",
    "energy_injected",
)

# per-evaluation diagnostics of local_forces (a small float array)
D_FBR, D_TBR, D_UDBIT, D_TXDBIT, D_NCONT, D_MAXR, D_UWALL, D_TFRIC, D_NTAN = range(9)
N_DG = 9

# kernel status codes
STATUS_OK, STATUS_NOT_CONVERGED, STATUS_NONFINITE, STATUS_STUCK, STATUS_BUFFER_FULL = range(5)
MAX_REJECTIONS_IN_A_ROW = 200
# Newton damping (Settings.newton_damping, `control.newton_damping`): from this iteration on, an increment
# that is not below DAMP_CONTRACTION times the last one is taken at DAMP_FACTOR of its length
DAMP_FROM_ITERATION, DAMP_CONTRACTION, DAMP_FACTOR = 3, 0.5, 0.5
