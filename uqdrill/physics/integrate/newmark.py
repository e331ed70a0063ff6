"""Compiled Newmark time integration of the reduced drillstring model (numba).

Contract (the groups are NamedTuples of `uqdrill.physics.integrate.contract`)::

    status = run(t_stop, t_end, state, ops, cfg, out)
    initialise(state, ops, cfg)

Unknowns: reduced coordinates eta(t) of the elastic motion; the imposed motion is lifted
(u = V0 t + u~, theta_x = Omega t + theta_x~), the basis is mass-normalised:

    eta_dd + (c I + Omega Gr) eta_d + Kr eta = F(eta, eta_d) + fconst

F collects the nonlinear forces, evaluated at points and projected with the rows of the
basis there (`uqdrill.physics.rom.operators`):

* geometric (von Karman) force at the Gauss points, N = EA (u' + s), s = (v'^2 + w'^2)/2,
  optionally with the static correction of the truncated axial family (N = EA (u' + c),
  c = the quasi-static response of the dropped axial modes to s; docs/model.md);
* Hunt-Crossley wall shock and Coulomb torsional friction at the nodes in contact;
* bit-rock force and torque at x = L;
* the non-linear part of the gyroscopic force (spin beyond Omega).

The force laws themselves are `uqdrill.physics.forces.laws`, compiled here.

Each step solves the Newmark (gamma = 1/2, beta = 1/4) equations for the new acceleration
by Newton iterations (contact, friction and bit tangents as a low-rank Woodbury update of the
dense iteration matrix; geometric tangent refreshed every few steps) or by the published
fixed-point iteration. The step adapts: halved when the iteration does not converge; taken at
the contact step when its predictor puts a node into the wall (`onset_lookahead`), and redone
with the contact step when a node enters the wall during it all the same (and when a node leaves it, by
default: a release inside a long step injects energy); capped during the start-up; doubled
back to the nominal step after quiet steps. Every accepted step updates the energy balance
(mechanical energy, cumulative works of the imposed motion, damping, wall, friction and bit,
their residual) and the impact episodes. Outputs are written on a uniform time grid by cubic
Hermite interpolation inside each step.

The NumPy twin `uqdrill.physics.integrate.reference` implements the same algorithm with array
operations and is the oracle of the tests.

The kernel is written as named phases, each a module of `uqdrill.physics.integrate.phases`, in
the order `run` calls them for one step (`run` and `initialise` are the two modes of one compiled
entry, `kernel`; the large phases are compiled once and called, `phases.jit.jcall`, the small ones
inlined):

=====================  ==========================================================================
phase                  functions
=====================  ==========================================================================
step size              `control.step_size` (plain, shared with the twin)
predictor              `predictor` (here)
onset look-ahead       `control.lookahead_applies`, `phases.local.lookahead_indentations`,
                       `control.onset_ahead` (a long step whose predicted end enters the wall
                       taken at dt_contact at once: step size and predictor again)
iteration matrix       `phases.solve.iteration_matrix` (geometric tangent, cached inverses)
residual and solve     `phases.solve.newton_solve`: `residual` (`phases.geometric`,
                       `phases.local`: one function per force family), the low-rank
                       update `phases.woodbury`, the stop `control.newton_stop`
step acceptance        `control.reject_unconverged`; `end_state` (here); the contact step
                       control `control.contact_events`, `control.tally_lookahead`,
                       `control.reject_for_contact`;
                       `accept_acceleration` (here)
energy balance         `phases.balance.energy_balance`, `control.close_balance`,
                       `control.record_extremes`
outputs and episodes   `phases.outputs.write_outputs`, `phases.outputs.episodes`
advance                `advance` (here, with `phases.outputs.refresh_screen`),
                       `control.grow_step`
=====================  ==========================================================================

The work arrays of a call are one `contract.Work` (`_new_work`; `new_work` from Python).
"""

from __future__ import annotations

import math

import numpy as np

from .contract import (
    D_FBR, D_MAXR, D_TBR, D_TFRIC, D_UWALL, E_MECHANICAL, F_WALL_DG, F_WALL_EL, I_GEOAGE, I_ITER, I_NEP, I_STATUS, I_STEPS,
    LOOKAHEAD_ON, N_DG, N_E, N_PARTS, S_DT, S_E0, S_ERRT, S_FBIT, S_MAXR, S_PIN, S_RT, S_RU, S_T, S_TBIT, S_TFRIC, STATUS_BUFFER_FULL,
    STATUS_NONFINITE, STATUS_OK, L_NVMAX, L_NWMAX, N_SB, SCREEN_BLOCK, SCREEN_NODES, SCREEN_OFF, WALL_DISCRETE_GRADIENT,
    WOODBURY_NODES,
    Outputs, Work,
)
from .phases.balance import energy_balance, energy_row, reaction_power, update_works  # noqa: F401
from .phases import geometric as _geometric
from .phases.jit import (  # noqa: F401
    bit_force, bit_regularisation, bit_torque, contact_events, free_flight_crossing, friction_torque, grow_step,
    hunt_crossley, jcall, jcompile, jcompile_entry, jinline, lifted_load, lookahead_applies, onset_ahead, record_extremes,
    reject_for_contact, reject_unconverged, step_size, tally_lookahead, wall_divided_difference, wall_potential,
)
from .phases.local import gyroscopic_planes, local_forces, lookahead_indentations, screen_block_norms, screen_blocks
from .phases.rows import _copy, _copy2, planes
from .phases.outputs import SCREEN_SLACK, episodes, hermite, refresh_screen, write_outputs  # noqa: F401
from .phases.solve import N_INV_CACHE, iteration_matrix, newton_solve
from .phases.woodbury import columns


@jcompile
def _new_work(st, ops):
    """The work arrays of one call (`contract.Work`)."""
    m = st.eta.size
    nn = st.delta.size
    nax = ops.gp_u_cols.size
    nvmax = np.max(ops.nd_v_norm) if ops.nd_v_norm.size else 0.0
    nwmax = np.max(ops.nd_w_norm) if ops.nd_w_norm.size else 0.0
    fconst = lifted_load(ops.f_gravity, ops.m_lu, ops.m_lt, ops.c, ops.v0, ops.omega, np.empty(m))
    fnorm = math.sqrt(np.sum(fconst * fconst)) + 1.0
    rmax = 2 + 3 * WOODBURY_NODES
    width = max(ops.nd_v_cols.size, ops.nd_w_cols.size, ops.nd_tx_cols.size, np.count_nonzero(ops.bit_u),
                np.count_nonzero(ops.bit_tx))
    wb_vals, wb_idx = np.zeros((rmax, width)), np.zeros((rmax, width), dtype=np.int64)
    columns(ops, wb_vals, wb_idx)
    blk = np.zeros((N_SB, (ops.contact_nodes.size + SCREEN_BLOCK - 1) // SCREEN_BLOCK))
    screen_block_norms(ops.contact_nodes, (ops.nd_v_norm, ops.nd_w_norm), blk)
    return Work(
        np.empty(nn), np.zeros(nn), np.zeros(nn), np.zeros(nn, dtype=np.int64), np.zeros((N_PARTS, m)),
        np.zeros(N_DG), np.zeros(nn, dtype=np.int64), np.zeros((nn, 10)), np.zeros(3),
        np.empty(m), np.empty(m), np.empty(m), np.empty(m), np.empty(m), np.empty(m), np.empty(m), np.empty(m),
        np.empty(m), np.empty(m), np.empty(m), np.zeros(m), np.empty(nax * ops.gp_v_cols.size),
        np.empty(nax * ops.gp_w_cols.size), np.empty(nax), np.empty(ops.gyro_G.shape[0] * ops.gyro_G.shape[2]),
        np.empty(m), np.zeros(N_E), fconst,
        ops.c * np.eye(m) + ops.omega * ops.Gr, gyroscopic_planes(ops.gyro_G, ops.nd_tx_cols, ops.nd_ty_cols, ops.nd_tz_cols), planes(ops.geo_Tv),
        planes(ops.geo_Tw), np.empty((m, m)), np.full(N_INV_CACHE, -1.0),
        np.zeros((N_INV_CACHE, m, m)), np.zeros(2, dtype=np.int64), np.full(1, -1.0), np.zeros(1, dtype=np.int64),
        np.array([nvmax, nwmax, fnorm]), blk,
        np.zeros((N_INV_CACHE, m, m)), np.zeros((N_INV_CACHE, 2, m)), wb_vals, wb_idx, np.zeros((rmax, m)), np.zeros((m, rmax)), np.zeros((rmax, 3)), np.zeros((rmax, rmax)), np.zeros(rmax, dtype=np.int64),
        np.zeros((3, rmax)), np.zeros((m, m)), _diagonal_of(ops.Kr),
    )


@jinline
def _diagonal_of(K):
    """The diagonal of K when every other entry is zero, else an empty array (`contract.Work.kr_diag`)."""
    m = K.shape[0]
    for k in range(m):
        for l in range(m):
            if k != l and K[k, l] != 0.0:
                return np.zeros(0)
    d = np.empty(m)
    for k in range(m):
        d[k] = K[k, k]
    return d


# Python entry points of compiled-only kernel functions, for the tests and benchmarks: a second
# dispatcher each, compiled (with the CPython wrapper that unpacks the groups) at its first call from
# Python only; the kernel calls the compiled-only function, so a simulation never compiles these.
@jcompile_entry
def new_work(st, ops):
    """The work arrays of one call (`contract.Work`): `_new_work` from Python."""
    return _new_work(st, ops)


@jcompile_entry
def geometric_force(eta, ops, F, axq):
    """`phases.geometric.geometric_force` from Python (with work arrays of its own)."""
    nax = ops.gp_u_cols.size
    Yv, Yw = np.empty(nax * ops.gp_v_cols.size), np.empty(nax * ops.gp_w_cols.size)
    Pv, Pw = planes(ops.geo_Tv), planes(ops.geo_Tw)
    return _geometric.geometric_force(eta, ops, F, axq, Yv, Yw, np.empty(nax), Pv, Pw)


@jcompile_entry
def geometric_tangent(eta, ops, KG):
    """`phases.geometric.geometric_tangent` from Python."""
    _geometric.geometric_tangent(eta, ops, KG, planes(ops.geo_Tv), planes(ops.geo_Tw))


@jinline
def predictor(dt, st, cfg, w):
    """Newmark predictors w.xp, w.xdp of the step and the first iterate w.a = etadd."""
    beta, gam = cfg.beta, cfg.gamma
    eta, etad, etadd = st.eta, st.etad, st.etadd
    for k in range(eta.size):
        w.xp[k] = eta[k] + dt * etad[k] + dt * dt * (0.5 - beta) * etadd[k]
        w.xdp[k] = etad[k] + dt * (1.0 - gam) * etadd[k]
        w.a[k] = etadd[k]


@jcall
def end_state(dt, ugeo, st, ops, cfg, w):
    """The state at the end of the step with the converged acceleration, and its local forces
    with their parts. Returns the geometric energy there, to first order from the last
    evaluation (the change is within tol)."""
    beta, gam = cfg.beta, cfg.gamma
    x, xd, a = w.x, w.xd, w.a
    for k in range(x.size):
        dxk = beta * dt * dt * a[k] + w.xp[k] - x[k]
        ugeo -= w.Fgeo[k] * dxk
        x[k] += dxk
        xd[k] = w.xdp[k] + gam * dt * a[k]
    w.F[:] = 0.0
    local_forces(x, xd, ops, st, w, w.F, cfg.wall_scheme, False, True, SCREEN_NODES)
    return ugeo


@jinline
def _screen_blocks(st, ops, w):
    """The screening blocks of the state (`phases.local.screen_blocks`), into w.screen_blk."""
    screen_blocks(ops.contact_nodes, st.r_ref, st.engaged, st.delta, w.screen_blk)


@jinline
def accept_acceleration(cfg, w):
    """The accelerations of an accepted step. With the discrete-gradient wall the unknown `a` is
    the scheme's end acceleration b = g + 2 G (G: discrete gradient of the wall force over the
    step, g: the acceleration from every other force at the end); the step average is then
    (g_n + b) / 2 = (g_n + g) / 2 + G. The state keeps g as etadd and the physical acceleration
    g + (elastic wall force at the end) as accel (w.aphys)."""
    a = w.a
    for k in range(a.size):
        if cfg.wall_scheme == WALL_DISCRETE_GRADIENT:
            a[k] -= 2.0 * w.pnew[F_WALL_DG, k]
            w.aphys[k] = a[k] + w.pnew[F_WALL_EL, k]
        else:
            w.aphys[k] = a[k]


@jcall
def advance(t_new, ru, rt, st, ops, w):
    """The state becomes the end of the accepted step."""
    sf, si = st.sf, st.si
    for k in range(st.eta.size):
        st.eta[k] = w.x[k]
        st.etad[k] = w.xd[k]
        st.etadd[k] = w.a[k]
        st.accel[k] = w.aphys[k]
    _copy(w.dnew, st.delta)
    _copy(w.vnew, st.xv)
    _copy(w.wnew, st.xw)
    refresh_screen(st, ops, w.lim[L_NVMAX], w.lim[L_NWMAX])
    _screen_blocks(st, ops, w)
    _copy2(w.pnew, st.fparts)
    _copy(w.erow, st.erow)
    sf[S_FBIT] = w.dg[D_FBR]
    sf[S_TBIT] = w.dg[D_TBR]
    sf[S_TFRIC] = w.dg[D_TFRIC]
    sf[S_RU] = ru
    sf[S_RT] = rt
    sf[S_T] = t_new
    si[I_STEPS] += 1
    si[I_GEOAGE] += 1


def run(t_stop, t_end, st, ops, cfg, out):
    """Advance the state from st.sf[S_T] to t_stop (`kernel`).

    Steps are not cut at t_stop (only at t_end), so the sequence of steps does not depend on
    how the window is split into calls. Returns a STATUS_* code; STATUS_BUFFER_FULL means the
    episode buffers of `out` need room (the state is left at a step boundary: grow them and
    call again).
    """
    return kernel(MODE_RUN, t_stop, t_end, st, ops, cfg, out)


@jinline
def _run(t_stop, t_end, st, ops, cfg, out):
    """The body of `run`."""
    sf, si = st.sf, st.si
    w = _new_work(st, ops)
    _screen_blocks(st, ops, w)
    eps_t = 1e-12 * max(1.0, t_stop)
    while sf[S_T] < t_stop - eps_t:
        if si[I_NEP] + ops.contact_nodes.size > out.ep_time.size:
            return STATUS_BUFFER_FULL
        t = sf[S_T]
        dt, dt_cap = step_size(t, sf[S_DT], t_end, cfg)
        predictor(dt, st, cfg, w)
        looked = lookahead_applies(dt, cfg)
        ahead = 0
        if looked:
            ncand = lookahead_indentations(dt, st, ops, cfg, w)
            ahead = onset_ahead(t, dt, ncand, w.cand, w.dnew, st.delta, sf, si, cfg)
            if ahead and cfg.onset_lookahead == LOOKAHEAD_ON:  # the step reject_for_contact would redo
                dt, dt_cap = step_size(t, sf[S_DT], t_end, cfg)
                predictor(dt, st, cfg, w)
        iteration_matrix(dt, st, ops, cfg, w)
        converged, it, an, ugeo = newton_solve(dt, st, ops, cfg, w)
        si[I_ITER] += it
        if not converged:
            status = reject_unconverged(dt, t, an, sf, si, cfg)
            if status != STATUS_OK:
                return status
            continue
        ugeo = end_state(dt, ugeo, st, ops, cfg, w)
        onset, release = contact_events(st.delta, w.dnew, ops.contact_nodes)
        tally_lookahead(looked, ahead, onset, t + dt, sf, si, cfg)
        rejected, status = reject_for_contact(onset, release, dt, t, sf, si, cfg, w.in_a_row)
        if status != STATUS_OK:
            return status
        if rejected:
            continue
        accept_acceleration(cfg, w)
        t_new = t + dt
        ru, rt = energy_balance(dt, ugeo, st, ops, w)
        record_extremes(dt, t_new, t_end - eps_t, w.dg[D_MAXR], sf)
        write_outputs(t, dt, eps_t, st, out, w, ru, rt)
        episodes(t, dt, st, ops, cfg, out, w.dnew, onset)
        advance(t_new, ru, rt, st, ops, w)
        grow_step(onset, release, it, dt_cap, sf, si, cfg)
        if not math.isfinite(an):
            sf[S_ERRT] = t_new
            si[I_STATUS] = STATUS_NONFINITE
            return STATUS_NONFINITE
    return STATUS_OK


def initialise(st, ops, cfg):
    """Initial acceleration from the equation of motion; indentations, forces, energies, tangent (`kernel`)."""
    kernel(MODE_INITIALISE, 0.0, 0.0, st, ops, cfg, NO_OUTPUTS)


@jinline
def _initialise(st, ops, cfg):
    """The body of `initialise`."""
    m = st.eta.size
    F = np.zeros(m)
    w = _new_work(st, ops)
    ugeo = _geometric.geometric_force(st.eta, ops, F, st.axq, w.geo_Yv, w.geo_Yw, w.geo_p, w.geo_Pv, w.geo_Pw)
    local_forces(st.eta, st.etad, ops, st, w, F, 0, False, True, SCREEN_OFF)
    _copy(w.dnew, st.delta)
    _copy(w.vnew, st.xv)
    _copy(w.wnew, st.xw)
    _copy2(w.pnew, st.fparts)
    dg = w.dg
    refresh_screen(st, ops, -1.0, -1.0)
    for k in range(m):
        s = F[k] + w.fconst[k]
        for l in range(m):
            s -= (ops.c * (k == l) + ops.omega * ops.Gr[k, l]) * st.etad[l] + ops.Kr[k, l] * st.eta[l]
        st.accel[k] = s
        # the scheme's acceleration leaves out the elastic wall force with the discrete gradient
        st.etadd[k] = s - st.fparts[F_WALL_EL, k] if cfg.wall_scheme == WALL_DISCRETE_GRADIENT else s
    ru, rt, pin = reaction_power(st.eta, st.etad, st.accel, ops, st.axq)
    st.erow[:] = 0.0
    energy_row(st.eta, st.etad, ops, w.kr_diag, ugeo, dg[D_UWALL], st.erow)
    st.sf[S_E0] = st.erow[E_MECHANICAL]
    st.sf[S_PIN] = pin
    st.sf[S_RU] = ru
    st.sf[S_RT] = rt
    st.sf[S_FBIT] = dg[D_FBR]
    st.sf[S_TBIT] = dg[D_TBR]
    st.sf[S_TFRIC] = dg[D_TFRIC]
    st.sf[S_MAXR] = dg[D_MAXR]
    for j in range(ops.contact_nodes.size):
        i = ops.contact_nodes[j]
        st.engaged[i] = 1 if st.delta[i] > 0.0 else 0
    _geometric.geometric_tangent(st.eta, ops, st.KG, w.geo_Pv, w.geo_Pw)
    st.si[I_GEOAGE] = 0


#: the modes of `kernel`
MODE_RUN, MODE_INITIALISE = 0, 1
#: the outputs of a call that writes none (`initialise`): empty arrays of the contract's types
NO_OUTPUTS = Outputs(
    t_out=np.zeros(0), eta=np.zeros((0, 0)), etad=np.zeros((0, 0)), reaction=np.zeros((0, 2)), energy=np.zeros((0, N_E)),
    entries=np.zeros(0, dtype=np.int64), node_entries=np.zeros(0, dtype=np.int64), t_snap=np.zeros(0),
    snap_eta=np.zeros((0, 0)), ep_time=np.zeros(0), ep_node=np.zeros(0, dtype=np.int64), ep_speed=np.zeros(0),
)


@jcompile_entry
def kernel(mode, t_stop, t_end, st, ops, cfg, out):
    """The compiled entry point of `run` (MODE_RUN) and `initialise` (MODE_INITIALISE; t_stop, t_end and
    out unused). One entry compiles the kernel once: `run` and `initialise` call the same phases, and a
    second entry would compile (and optimise) every one of them again into its own machine code."""
    if mode == MODE_INITIALISE:
        _initialise(st, ops, cfg)
        return STATUS_OK
    return _run(t_stop, t_end, st, ops, cfg, out)
