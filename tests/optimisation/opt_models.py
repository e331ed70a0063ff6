"""An analytic design model with closed-form statistics over the design space (tests/optimisation).

x1, x2 in [0, 1] are design variables, a ~ N(0, 1) is the random input, e ~ N(0, 1) comes from the
realisation's own stream (``rng``):

    y = -(x1 - 0.8)^2 - (x2 - 0.4)^2 + 0.3 a (1 + x1) + 0.05 e    E[y] = -(x1 - 0.8)^2 - (x2 - 0.4)^2
    z = x1 + 0.2 a                                                P(z > 1) = 1 - Phi((1 - x1) / 0.2)
    w = x2 + 0.1 a                                                E[w] = x2

max E[y] subject to P(z > 1) <= 0.1 and E[w] <= 0.9: the probabilistic constraint binds, the optimum
is x1* = 1 - 0.2 z_0.9, x2* = 0.4, E[y]* = -(x1* - 0.8)^2.
"""

from __future__ import annotations

from scipy.stats import norm

SIGMA_Z = 0.2
P_MAX = 0.1
X1_STAR = 1.0 - SIGMA_Z * float(norm.ppf(1.0 - P_MAX))
X2_STAR = 0.4
Y_STAR = -((X1_STAR - 0.8) ** 2)


def analytic(v, rng):
    x1, x2, a = v["x1"], v["x2"], v["a"]
    e = rng.standard_normal()
    return {"y": -(x1 - 0.8) ** 2 - (x2 - 0.4) ** 2 + 0.3 * a * (1.0 + x1) + 0.05 * e,
            "z": x1 + SIGMA_Z * a, "w": x2 + 0.1 * a}


def mean_y(x1, x2):
    return -(x1 - 0.8) ** 2 - (x2 - 0.4) ** 2


def p_z(x1):
    return 1.0 - norm.cdf((1.0 - x1) / SIGMA_Z)


def stop_after(v, rng):
    """analytic, slowed down (for the kill tests: UQDRILL_TEST_SLEEP seconds per row)."""
    import os
    import time

    time.sleep(float(os.environ.get("UQDRILL_TEST_SLEEP", "0")))
    return analytic(v, rng)

