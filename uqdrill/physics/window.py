"""The quantities of interest computed over the window: the window-independent counterparts of the
extremes and the within-window standard errors of the time averages (docs/time-averages.md).

:func:`window_quantities` takes the series of one run on its output grid (NumPy arrays, no
simulation object) and returns shock_rate, bit_speed_cov, stick_fraction, stored_energy_share,
impact_speed_p90, mean_impact_speed_se and ``<name>_se``, ``<name>_tau`` of every time average of
the output catalogue (`uqdrill.physics.outputs.TIME_AVERAGE_QOIS`). The estimators are those of
`uqdrill.physics.window_stats`; ``collect.py`` calls this with a simulation's series.
"""

from __future__ import annotations

import math

import numpy as np

from .outputs import TIME_AVERAGE_QOIS
from .window_stats import batch_se, window_error

__all__ = ["window_quantities", "BIT_REGULARISATION_SPEED", "ratio_influence", "cov_influence"]

#: [rad/s] the velocity scale of the bit-torque regularisation xi(w) (w in rad/s, an implicit unit
#: scale in ENOC 2014 Eq. 5 for both "ritto2009" and "tanh"): the default stick threshold
BIT_REGULARISATION_SPEED = 1.0


def ratio_influence(num: np.ndarray, den: np.ndarray, den_noise: np.ndarray | None = None) -> np.ndarray:
    """The linearised series of r = mean(num) / mean(den): (num - r d) / mean(den), d = den or
    ``den_noise`` (a series of the same noise without an exact-derivative part); its batch means
    give the delta-method standard error of r."""
    md = float(np.mean(den))
    d = den if den_noise is None else den_noise
    return (num - (float(np.mean(num)) / md) * d) / md


def cov_influence(x: np.ndarray) -> np.ndarray:
    """The linearised series of g = s / m (s the ddof-0 sd of x, m its mean):
    -(s / m^2)(x - m) + ((x - m)^2 - s^2) / (2 s m); zeros for a constant series."""
    m = float(np.mean(x))
    d = x - m
    s = float(np.sqrt(np.mean(d * d)))
    if s == 0.0:
        return np.zeros_like(x)
    return -(s / m**2) * d + (d * d - s * s) / (2.0 * s * m)


def window_quantities(t: np.ndarray, i0: int, bit_displacement: np.ndarray, bit_rotation_speed: np.ndarray,
                      weight_on_bit: np.ndarray, torque_on_bit: np.ndarray, axial_bit_power: np.ndarray,
                      energy_injected: np.ndarray, energy_bit: np.ndarray, energy_mechanical: np.ndarray,
                      episode_time: np.ndarray, episode_speed: np.ndarray,
                      stick_speed: float = BIT_REGULARISATION_SPEED, bit_lag: np.ndarray | None = None) -> dict[str, float]:
    """The window-independent quantities and the standard errors of the time averages.

    Series on the uniform output grid ``t`` (step dt), the window from sample ``i0`` to the
    end; ``energy_injected`` / ``energy_bit`` cumulative [J], ``energy_mechanical`` [J]; the episodes (entry time, entry
    speed) that start in the window. Returns shock_rate, bit_speed_cov, stick_fraction,
    impact_speed_p90, mean_impact_speed_se and ``<name>_se``, ``<name>_tau`` [s] of every
    `TIME_AVERAGE_QOIS` entry (`uqdrill.physics.window_stats.window_error` of the series named
    there). The interval series (one value per output interval of the window) have means equal
    to the quantity exactly: rop is (u(t_end) - u(t_0)) / span, the energies are differences.

    With ``bit_lag`` (V0 t - u_bit on the grid; the simulation passes it) rop_se is the end difference
    sqrt(2) sd(lag over the window, its linear trend removed) / span (rop = V0 - (lag(t_end) - lag(t_0))
    / span telescopes; a drift of the lag is a change of the window's mean ROP, a bias, not noise; and
    batch means would count each batch's lag change as noise: sqrt(B) too large for a bounded lag), and
    mean_weight_on_bit_se = hypot(batch se of wob - beta v, beta rop_se), beta the least-squares slope
    of the weight on bit on the interval velocity v (its telescoping part); benchmarks/
    rop_se_end_difference.py calibrates both against twins (docs/time-averages.md). NaN stays NaN
    (fewer than 20 samples).

    The ratios' influence series take the injected power net of the change of mechanical energy,
    p_in - dE_mech/dt: the energy the string stores and gives back (the torsional spring of
    stick-slip) is an exact derivative, whose contribution to the window's ratio is one end
    difference, stored_energy_share, of order 1 / window, not noise that averages out as
    1 / sqrt(window); left in, batches shorter than the exchange count it as noise and the se
    is too large (efficiency_se 0.140 against 0.0012, stored share 0.017, on a 12-element run
    over [0.5, 2] s). That end difference is added in quadrature instead, with the sd of
    E(t_end) - E(t_0) taken as sqrt(2) sd(E_mech over the window) (two ends far apart against
    the exchange; a drift of E_mech in the window makes it larger, i.e. conservative).
    """
    tw = t[i0:]
    n = tw.size
    dt = float(tw[1] - tw[0]) if n >= 2 else float("nan")
    span = float(tw[-1] - tw[0])
    x = bit_rotation_speed[i0:]
    mean_tx = float(np.mean(x))
    out = _episode_quantities(episode_time, episode_speed, span)
    # the series whose mean is each time-average quantity (or its linearised influence series)
    v = np.diff(bit_displacement[i0:]) / dt
    k = np.clip(np.floor((episode_time - tw[0]) / dt + 1e-9).astype(np.int64), 0, max(n - 2, 0))
    counts = np.bincount(k, minlength=max(n - 1, 0)).astype(float)[: max(n - 1, 0)] / dt
    stick = (np.abs(x) < stick_speed).astype(float)
    p_in = np.diff(energy_injected[i0:]) / dt
    p_net = p_in - np.diff(energy_mechanical[i0:]) / dt  # net of the energy stored: dissipated at bit, wall, damping
    p_bit = np.diff(energy_bit[i0:]) / dt
    pa = axial_bit_power[i0:]
    p_ax = 0.5 * (pa[1:] + pa[:-1])  # the trapezoidal rule of axial_efficiency, per interval
    out["bit_speed_cov"] = float(np.std(x) / mean_tx) if mean_tx != 0 else float("nan")
    out["stick_fraction"] = float(np.mean(stick))
    e_in = float(energy_injected[-1] - energy_injected[i0])
    e_stored = float(energy_mechanical[-1] - energy_mechanical[i0])
    out["stored_energy_share"] = e_stored / e_in if e_in > 0 else float("nan")
    series = {
        "rop": v,
        "mean_weight_on_bit": weight_on_bit[i0:],
        "mean_torque_on_bit": torque_on_bit[i0:],
        "shock_rate": counts,
        "stick_fraction": stick,
        "axial_efficiency": ratio_influence(p_ax, p_in, p_net) if p_in.size and np.mean(p_in) > 0 else None,
        "efficiency": ratio_influence(p_bit, p_in, p_net) if p_in.size and np.mean(p_in) > 0 else None,
        "bit_speed_cov": cov_influence(x) if mean_tx != 0 else None,
    }
    assert tuple(series) == tuple(TIME_AVERAGE_QOIS)
    for name, z in series.items():
        se, tau = (float("nan"), float("nan")) if z is None or z.size < 2 else window_error(z, dt)
        out[f"{name}_se"], out[f"{name}_tau"] = se, tau
    if bit_lag is not None and math.isfinite(out["rop_se"]):  # rop telescopes: its noise is one end difference
        _rop_end_difference(out, tw, bit_lag[i0:], weight_on_bit[i0:-1], v, span)
    if e_in > 0:  # the end effect of the stored energy in the two ratios (docstring)
        end = math.sqrt(2.0) * float(np.std(energy_mechanical[i0:])) / e_in
        for name, num in (("axial_efficiency", p_ax), ("efficiency", p_bit)):
            r = float(np.mean(num) / np.mean(p_in))
            out[f"{name}_se"] = math.hypot(out[f"{name}_se"], r * end)
    return out


def _episode_quantities(episode_time: np.ndarray, episode_speed: np.ndarray, span: float) -> dict[str, float]:
    """shock_rate, impact_speed_p90 and mean_impact_speed_se of the episodes that start in the window."""
    m = episode_speed.size
    return {"shock_rate": float(episode_time.size / span) if span > 0 else float("nan"),
            "impact_speed_p90": float(np.percentile(episode_speed, 90.0)) if m else 0.0,
            "mean_impact_speed_se": float(np.std(episode_speed, ddof=1) / np.sqrt(m)) if m >= 2 else 0.0}


def _rop_end_difference(out: dict, tw: np.ndarray, lag: np.ndarray, w: np.ndarray, v: np.ndarray, span: float) -> None:
    """rop_se as the end difference of the bit lag, and mean_weight_on_bit_se without its telescoping
    part beta v (`window_quantities`): ``lag`` and ``w`` (the weight on bit of each interval's start)
    over the window, ``v`` the interval velocity."""
    lag = lag - np.polyval(np.polyfit(tw, lag, 1), tw)  # a drift is the window's bias
    end = math.sqrt(2.0) * float(np.std(lag)) / span
    out["rop_se"] = end
    beta = float(np.polyfit(v, w, 1)[0]) if np.ptp(v) > 0 else 0.0
    r = batch_se(w - beta * v)
    out["mean_weight_on_bit_se"] = math.hypot(r, beta * end) if math.isfinite(r) else float("nan")
