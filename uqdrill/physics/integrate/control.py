"""The step control of the Newmark kernel, written once (pvlib `spa.py` pattern, like `forces.laws`).

Every function here is plain Python (``math`` only, no NumPy calls, no numba, no call of another
function of this module), acting on the scalar state arrays ``State.sf`` / ``State.si`` of
`uqdrill.physics.integrate.contract`. The compiled kernel compiles these very functions
(`phases.jit`); the NumPy twin (`reference.run`) calls them uncompiled. So the step size, the
Newton stop and its damping, the rejection of a step (not converged, or a contact event inside a long step), the
onset look-ahead (a contact event predicted before the step is solved), the growth of the step back
to nominal and the closing of the energy balance are one code, and the twin checks the kernel's force
evaluation and linear algebra, not a second copy of its control.
"""

from __future__ import annotations

import math

from .contract import (
    DAMP_CONTRACTION, DAMP_FACTOR, DAMP_FROM_ITERATION, E_INJECTED_X0, E_MECHANICAL, E_RESIDUAL, I_DAMPED, I_GEOAGE,
    I_LAFALSE, I_LAFIRE, I_LAMISS, I_QUIET, I_REJ, I_REJCONT, I_REJREL, I_STATUS, LOOKAHEAD_COUNT, LOOKAHEAD_OFF, LOOKAHEAD_ON, MAX_REJECTIONS_IN_A_ROW, S_DT, S_DTMINUSED,
    S_E0, S_ERRT, S_ETA, S_LAUNTIL, S_MAXR, S_MAXRES, S_PIN, STATUS_NONFINITE, STATUS_NOT_CONVERGED, STATUS_OK, STATUS_STUCK, W_BIT, W_DAMPING, W_FRICTION, W_IMPOSED, W_WALL,
)


def step_size(t, dt_state, t_end, cfg):
    """(dt, dt_cap): the next step from t and the cap of the phase (start-up or nominal).

    At most dt_startup (not below dt_min) while t < t_startup; never past t_end, and stretched
    to t_end rather than leaving a sliver of less than 1e-3 dt before it."""
    dt_nom = cfg.dt
    dt_cap = min(max(cfg.dt_startup, cfg.dt_min), dt_nom) if t < cfg.t_startup else dt_nom
    dt = min(dt_state, dt_cap, t_end - t)
    if t_end - t - dt < 1e-3 * dt:  # do not leave a sliver before t_end
        dt = t_end - t
    return dt, dt_cap


def newton_stop(it, dn, dn_prev, an, tol, fnorm, sf):
    """(converged, refresh) after iteration `it` with squared increment dn (dn_prev: the last one).

    Error of the iterate (Hairer & Wanner II, IV.8): rho / (1 - rho) |da| with the contraction rho
    of the last two increments (so at least two iterations; the estimate goes to sf[S_ETA]); with
    rho <= 1/2 this is the plain test |da| <= tol (|a| + fnorm). refresh: new local tangents at the
    next iteration, unless the factorised ones still contract fast (modified Newton)."""
    if it == 1:
        eta_c = math.inf
    else:
        rho = math.sqrt(dn / dn_prev) if dn_prev > 0.0 else 0.0
        eta_c = max(rho / (1.0 - rho), 1.0) if rho < 1.0 else math.inf
        sf[S_ETA] = eta_c
    if eta_c * math.sqrt(dn) <= tol * (math.sqrt(an) + fnorm):
        return True, False
    return False, dn > 1e-2 * dn_prev


def newton_damping(it, dn, dn_prev, si, cfg):
    """The fraction of the increment of iteration `it` (squared dn; dn_prev: the last one) to take, after
    `newton_stop` found it not converged. On a long step the iteration can cycle between two iterates (a
    node's contact switching on and off), never contracting, until the step is halved after max_iter
    iterations; from DAMP_FROM_ITERATION on, an increment at least DAMP_CONTRACTION of the last one is
    taken at DAMP_FACTOR of its length instead (si[I_DAMPED] counts them), which breaks the cycle. 1.0
    when the iteration contracts, with Settings.newton_damping off, or for the fixed-point method (its
    linear contraction is not a cycle)."""
    if cfg.newton_damping and cfg.method == 0 and it >= DAMP_FROM_ITERATION and dn >= DAMP_CONTRACTION**2 * dn_prev:
        si[I_DAMPED] += 1
        return DAMP_FACTOR
    return 1.0


def reject_unconverged(dt, t, an, sf, si, cfg):
    """A step whose iteration did not converge: halve it, refresh the geometric tangent. Returns
    STATUS_OK (retry) or the failure status when the step would fall below dt_min."""
    si[I_REJ] += 1
    si[I_GEOAGE] = cfg.geo_every  # refresh the geometric tangent (and the iteration matrix)
    sf[S_DT] = 0.5 * dt
    si[I_QUIET] = 0
    if sf[S_DT] < cfg.dt_min:
        sf[S_ERRT] = t
        si[I_STATUS] = STATUS_NONFINITE if not math.isfinite(an) else STATUS_NOT_CONVERGED
        return si[I_STATUS]
    return STATUS_OK


def contact_events(dold, dnew, contact_nodes):
    """(onset, release): contact nodes entering (dold <= 0 < dnew) and leaving the wall in a step."""
    onset = 0
    release = 0
    for j in range(contact_nodes.size):
        i = contact_nodes[j]
        if dold[i] <= 0.0 and dnew[i] > 0.0:
            onset += 1
        elif dold[i] > 0.0 and dnew[i] <= 0.0:
            release += 1
    return onset, release


def lookahead_applies(dt, cfg):
    """Whether the onset look-ahead (`onset_ahead`) is made for a step of size dt: when it is on (or
    counted) and the step is longer than the contact step, the steps `reject_for_contact` would redo."""
    return cfg.onset_lookahead != LOOKAHEAD_OFF and dt > cfg.dt_contact * (1.0 + 2e-3)


def onset_ahead(t, dt, ncand, cand, dpred, delta, sf, si, cfg):
    """The contact onset located from the predictor of the step (t, dt), before the step is solved.

    dpred[cand[j]], j < ncand: the indentation r - gap of the candidate nodes at the predicted end of
    the step x = eta + dt etad + dt^2 / 2 etadd (the Taylor step; the first Newton iterate); delta: the
    indentations at its start. A node out of the wall now (delta <= 0) whose predicted indentation
    exceeds -margin (margin = cfg.onset_margin) is predicted to enter it. The nodes left out of cand
    must have a predicted indentation of at most -margin (the near-wall screening's bound; nodes in
    contact may be left out).

    Returns 1 when a node is predicted to enter (counted in si[I_LAFIRE]), else 0. With LOOKAHEAD_ON
    a predicted onset sets the step to dt_contact (sf[S_DT]) and resets the quiet steps, as
    `reject_for_contact` does after the solved step: the caller takes the step at dt_contact at once;
    sf[S_LAUNTIL] = t + dt, the end of the step predicted, for `tally_lookahead`. With LOOKAHEAD_COUNT
    nothing changes but the count."""
    margin = cfg.onset_margin
    ahead = 0
    for j in range(ncand):
        i = cand[j]
        if delta[i] <= 0.0 and dpred[i] > -margin:
            ahead = 1
            break
    if ahead == 0:
        return 0
    si[I_LAFIRE] += 1
    if cfg.onset_lookahead == LOOKAHEAD_ON:
        sf[S_DT] = cfg.dt_contact
        si[I_QUIET] = 0
        sf[S_LAUNTIL] = t + dt
    return 1


def tally_lookahead(looked, ahead, onset, t_new, sf, si, cfg):
    """The look-ahead scored against a converged step (t_new: its end): looked, whether `onset_ahead`
    was made for this attempt; ahead, its answer; onset, the nodes that entered the wall in the step.

    si[I_LAMISS]: long steps with an onset the look-ahead did not predict (with LOOKAHEAD_ON redone by
    `reject_for_contact`). si[I_LAFALSE]: predicted onsets that did not come: with LOOKAHEAD_COUNT, a
    long step predicted to hold an onset and solved without one; with LOOKAHEAD_ON, a prediction for
    the interval (t, sf[S_LAUNTIL]] of the long step, taken in contact steps, none of which holds an
    onset (the onset of the long step predicted, had it been solved, is not known: the contact steps
    over its interval stand for it)."""
    if looked != 0 and ahead == 0 and onset > 0:
        si[I_LAMISS] += 1
    if cfg.onset_lookahead == LOOKAHEAD_COUNT:
        if ahead != 0 and onset == 0:
            si[I_LAFALSE] += 1
    elif sf[S_LAUNTIL] > 0.0:
        if onset > 0:
            sf[S_LAUNTIL] = 0.0
        elif t_new >= sf[S_LAUNTIL] * (1.0 - 1e-12):
            si[I_LAFALSE] += 1
            sf[S_LAUNTIL] = 0.0


def reject_for_contact(onset, release, dt, t, sf, si, cfg, in_a_row):
    """The contact step control: a converged step in which a node enters the wall (or leaves it,
    with refine_release) is redone at dt_contact. in_a_row[0] counts the rejections in a row.

    Returns (rejected, status): status STATUS_STUCK after MAX_REJECTIONS_IN_A_ROW, else STATUS_OK.
    (The tolerance admits the last step stretched by up to 1e-3 to land on t_end.)"""
    refine = onset > 0 or (cfg.refine_release != 0 and release > 0)
    if not (refine and dt > cfg.dt_contact * (1.0 + 2e-3)):
        in_a_row[0] = 0
        return False, STATUS_OK
    si[I_REJ] += 1
    if onset > 0:
        si[I_REJCONT] += 1
    else:
        si[I_REJREL] += 1
    sf[S_DT] = cfg.dt_contact
    si[I_QUIET] = 0
    in_a_row[0] += 1
    if in_a_row[0] > MAX_REJECTIONS_IN_A_ROW:
        sf[S_ERRT] = t
        si[I_STATUS] = STATUS_STUCK
        return True, STATUS_STUCK
    return True, STATUS_OK


def grow_step(onset, release, it, dt_cap, sf, si, cfg):
    """After an accepted step: double the step back towards dt_cap after coarsen_after quiet steps
    (no contact event, at most max_iter // 2 iterations)."""
    if onset > 0 or release > 0 or it > cfg.max_iter // 2:
        si[I_QUIET] = 0
    else:
        si[I_QUIET] += 1
    if si[I_QUIET] >= cfg.coarsen_after and sf[S_DT] < dt_cap:
        sf[S_DT] = min(2.0 * sf[S_DT], dt_cap)
        si[I_QUIET] = 0


def close_balance(erow, prev, dt, pin, sf):
    """The energy injected at x = 0 (trapezoidal in the drive power pin) and the residual of the
    balance, E_mech - E_0 - the works, into erow; the largest |residual| and pin into sf."""
    erow[E_INJECTED_X0] = prev[E_INJECTED_X0] + 0.5 * dt * (sf[S_PIN] + pin)
    erow[E_RESIDUAL] = erow[E_MECHANICAL] - sf[S_E0] - (
        erow[W_IMPOSED] + erow[W_DAMPING] + erow[W_WALL] + erow[W_FRICTION] + erow[W_BIT]
    )
    if abs(erow[E_RESIDUAL]) > sf[S_MAXRES]:
        sf[S_MAXRES] = abs(erow[E_RESIDUAL])
    sf[S_PIN] = pin


def record_extremes(dt, t_new, t_last, maxr, sf):
    """Largest radial displacement so far; smallest step used (the last step, landing on t_end,
    excluded: t_last is t_end less its tolerance)."""
    if maxr > sf[S_MAXR]:
        sf[S_MAXR] = maxr
    if dt < sf[S_DTMINUSED] and t_new < t_last:
        sf[S_DTMINUSED] = dt
