"""Phases "episodes" and "outputs" of an accepted step, and the near-wall screening's reference.

`write_outputs`: the state, reaction and energy row on the uniform output grid and the snapshots
inside the step (cubic Hermite); `episodes`: the impact episodes and node entries of the step;
`refresh_screen`: the reference radii of `phases.local._screened_candidates`.
"""

from __future__ import annotations

import math

from ..contract import I_ENTRIES, I_KOUT, I_KSNAP, I_NEP, N_E, S_RT, S_RU
from .jit import free_flight_crossing, jcall, jcompile, jinline
from .rows import _col_distance, _copy, _val2, _values

SCREEN_SLACK = 5e-4  # [m] looseness of the near-wall bound before its reference is refreshed


@jcall
def write_outputs(t, dt, eps_t, st, out, w, ru, rt):
    """Outputs on the uniform grid and snapshots in (t, t + dt] (eps_t: the time tolerance):
    cubic Hermite between the state st and the end state (w.x, w.xd); reaction and energy row
    linear between st and (ru, rt, w.erow)."""
    sf, si = st.sf, st.si
    t_new = t + dt
    while si[I_KOUT] < out.t_out.size and out.t_out[si[I_KOUT]] <= t_new + eps_t:
        ko = si[I_KOUT]
        s = (out.t_out[ko] - t) / dt
        hermite(s, dt, st.eta, st.etad, w.x, w.xd, out.eta[ko], out.etad[ko])
        out.reaction[ko, 0] = (1.0 - s) * sf[S_RU] + s * ru
        out.reaction[ko, 1] = (1.0 - s) * sf[S_RT] + s * rt
        for e in range(N_E):
            out.energy[ko, e] = (1.0 - s) * st.erow[e] + s * w.erow[e]
        si[I_KOUT] += 1
    while si[I_KSNAP] < out.t_snap.size and out.t_snap[si[I_KSNAP]] <= t_new + eps_t:
        ks = si[I_KSNAP]
        s = (out.t_snap[ks] - t) / dt
        hermite(s, dt, st.eta, st.etad, w.x, w.xd, out.snap_eta[ks], out.etad[0, :0])
        si[I_KSNAP] += 1


@jcall
def episodes(t, dt, st, ops, cfg, out, dnew, onset):
    """Impact episodes of an accepted step (t -> t + dt); node entries per node and bin.

    A node is engaged from its entry into the wall until its indentation falls below
    -shock_release; an entry starts an episode when no node within shock_separation (itself
    included) is engaged. Each episode records its entry time and radial entry speed, from the
    free flight of the node between the start of the step and the wall
    (`forces.laws.free_flight_crossing`).
    """
    dold = st.delta
    eng = st.engaged
    cn = ops.contact_nodes
    for j in range(cn.size):
        i = cn[j]
        if eng[i] and dnew[i] < -cfg.shock_release:
            eng[i] = 0
    if onset == 0:
        return
    kb = min(max(st.si[I_KOUT] - 1, 0), out.entries.size - 1)
    nx = ops.node_x
    for j in range(cn.size):
        i = cn[j]
        if not (dold[i] <= 0.0 and dnew[i] > 0.0):
            continue
        st.si[I_ENTRIES] += 1
        out.node_entries[i] += 1
        out.entries[kb] += 1
        new = True
        k = i
        while k >= 0 and nx[i] - nx[k] <= cfg.shock_separation:
            if eng[k]:
                new = False
                break
            k -= 1
        k = i + 1
        while new and k < nx.size and nx[k] - nx[i] <= cfg.shock_separation:
            if eng[k]:
                new = False
                break
            k += 1
        eng[i] = 1
        if new:
            # entry time and radial speed from the free side (state at the start of the step)
            rows = (ops.nd_v_mat, ops.nd_v_cols, ops.nd_w_mat, ops.nd_w_cols)
            v, w = _val2(rows[0], rows[1], rows[2], rows[3], st.eta, i)
            vd, wd = _val2(rows[0], rows[1], rows[2], rows[3], st.etad, i)
            r = math.sqrt(v * v + w * w)
            rd = rdd = 0.0
            if r > 0.0:
                rd = (v * vd + w * wd) / r
                vdd, wdd = _val2(rows[0], rows[1], rows[2], rows[3], st.accel, i)
                rdd = (v * vdd + w * wdd) / r + (vd * vd + wd * wd - rd * rd) / r
            # (from the state: dold may be a screening bound)
            tau, speed = free_flight_crossing(r - ops.gap, rd, rdd, dt, dnew[i])
            ne = st.si[I_NEP]
            out.ep_time[ne] = t + tau
            out.ep_node[ne] = i
            out.ep_speed[ne] = speed
            st.si[I_NEP] = ne + 1



@jinline
def refresh_screen(st, ops, nvmax, nwmax):
    """Reference of the near-wall screening: exact radii at the current state when the bound of
    `phases.local._screened_candidates` has loosened by more than SCREEN_SLACK (negative maxima: always)."""
    dv = _col_distance(st.eta, st.eta_ref, ops.nd_v_cols)
    dw = _col_distance(st.eta, st.eta_ref, ops.nd_w_cols)
    if nvmax >= 0.0 and nvmax * dv + nwmax * dw <= SCREEN_SLACK:
        return
    _refresh_radii(ops.nd_v_matT, ops.nd_v_cols, ops.nd_w_matT, ops.nd_w_cols, ops.contact_nodes, st.eta, st.r_ref,
                   st.eta_ref)


@jcompile
def _refresh_radii(PvT, cv, PwT, cw, contact_nodes, eta, r_ref, eta_ref):
    """r_ref = the radii of the contact nodes at eta; eta_ref = eta."""
    v_all = _values(PvT, cv, eta)
    w_all = _values(PwT, cw, eta)
    for j in range(contact_nodes.size):
        i = contact_nodes[j]
        r_ref[i] = math.sqrt(v_all[i] * v_all[i] + w_all[i] * w_all[i])
    _copy(eta, eta_ref)


@jcompile
def hermite(s, dt, x0, v0, x1, v1, xo, vo):
    """Cubic Hermite interpolation of position (and, if vo is not empty, velocity) at fraction s of the step."""
    s2, s3 = s * s, s * s * s
    h00 = 2 * s3 - 3 * s2 + 1
    h10 = s3 - 2 * s2 + s
    h01 = -2 * s3 + 3 * s2
    h11 = s3 - s2
    for k in range(x0.size):
        xo[k] = h00 * x0[k] + h10 * dt * v0[k] + h01 * x1[k] + h11 * dt * v1[k]
    if vo.size:
        d00 = (6 * s2 - 6 * s) / dt
        d10 = 3 * s2 - 4 * s + 1
        d01 = (-6 * s2 + 6 * s) / dt
        d11 = 3 * s2 - 2 * s
        for k in range(x0.size):
            vo[k] = d00 * x0[k] + d10 * v0[k] + d01 * x1[k] + d11 * v1[k]
