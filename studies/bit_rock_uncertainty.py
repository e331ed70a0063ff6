"""Uncertain bit-rock interaction: alpha_BR gamma-distributed (maximum-entropy model).

    uqdrill run studies/bit_rock_uncertainty.py
    uqdrill run studies/bit_rock_uncertainty.py --target-rel-error 0.005 --qoi rop --max-samples 2048

Probabilistic model (Cunha Jr, Soize & Sampaio, after Soize's maximum-entropy
construction). The bit-rock parameter alpha_BR of F_BR = Gamma_BR (exp(-alpha_BR u_dot) - 1)
is a random variable A with only this information available:

* its support is (0, +inf) (alpha_BR > 0);
* its mean is known: E[A] = 180 s/m (ENOC 2014 Table 1);
* E[log A] is finite (|E[log A]| < +inf), which keeps A away from 0 in the sense that
  its inverse has finite moments of low order.

The probability density of maximum entropy under these constraints is the gamma
density with mean 180 s/m; its second parameter is the coefficient of variation
delta = sigma / mean, the level of uncertainty, which the information does not fix.

Choice documented here: delta = 0.10 (10 %). It is a moderate dispersion, enough to
move the rate of penetration and the stick-slip visibly while keeping alpha_BR in a
physically plausible range (5 % and 95 % quantiles about 152 and 211 s/m); rerun with
another DELTA for a sensitivity study (the store records it). Gamma(k, theta) has mean
k theta and coefficient of variation 1 / sqrt(k): k = 1 / delta^2 = 100,
theta = mean delta^2 = 1.8 s/m.

Sampling: scrambled Sobol' points in 8 independent replicates of 32 (the error bars of
the mean come from the spread of the replicate means). Simulation: 100 elements, 5 s
window with a 1 s transient cut, series every 10 ms (a few seconds per realisation).
"""

import chaospy

from uqdrill.study import Study

MEAN = 180.0  # s/m
DELTA = 0.10  # coefficient of variation of alpha_BR (documented choice, see above)

study = Study(
    name="bit_rock_uncertainty",
    description=f"alpha_BR ~ Gamma (maximum entropy: support (0, inf), mean {MEAN} s/m, E[log] finite), "
                f"coefficient of variation {DELTA}",
    preset="enoc2014",
    base={},
    random={"alpha_br": chaospy.Gamma(1 / DELTA**2, scale=MEAN * DELTA**2)},
    rule="sobol",
    n_replicates=8,
    n_samples=256,
    seed=180,
    qois=None,
    series=["bit_velocity", "bit_rotation_speed", "weight_on_bit"],
    simulation={"n_elements": 100, "t_end": 5.0, "transient": 1.0, "series_interval": 0.01},
)
