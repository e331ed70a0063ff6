"""Wall shock (Hunt-Crossley, ENOC 2014 Eq. 2)."""

from __future__ import annotations

import numpy as np


def hunt_crossley(v, w, vd, wd, gap: float, k1: float, k2: float, c: float):
    """Radial wall force on a section at lateral position (v, w) moving at (vd, wd).

    Returns (f_v, f_w, magnitude, indentation). Magnitude
    k1 d + k2 d^3 + c |d|^3 d_dot for d = r - gap > 0 (never adhesive), along -(v, w)/r.
    """
    v, w, vd, wd = (np.asarray(a, dtype=float) for a in (v, w, vd, wd))
    r = np.hypot(v, w)
    d = r - gap
    on = d > 0
    rs = np.where(r > 0, r, 1.0)
    dd = (v * vd + w * wd) / rs
    dpos = np.where(on, d, 0.0)
    fm = np.where(on, np.maximum(k1 * dpos + k2 * dpos**3 + c * dpos**3 * dd, 0.0), 0.0)
    return -fm * v / rs, -fm * w / rs, fm, d
