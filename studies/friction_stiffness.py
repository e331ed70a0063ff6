"""Uncertain wall contact: torsional friction mu_FS and wall stiffness k_FS1.

    uqdrill run studies/friction_stiffness.py
    uqdrill run studies/friction_stiffness.py --n-samples 256 --resume   # one more LHS block

Both are positive and only roughly known, so both get distributions on (0, +inf) or a
positive interval (a normal on a stiffness could be negative and is refused):

* mu_FS (ENOC 2014: 5e-4): uniform on [2.5e-4, 7.5e-4] (+-50 %), nothing more is known
  than a range;
* k_FS1 (ENOC 2014: 1e10 N/m): lognormal with median 1e10 N/m and log-standard
  deviation 0.3 (a factor exp(0.3) = 1.35 per standard deviation); k_FS2 = 1e16 N/m^3
  stays fixed.

Latin hypercube sampling, 128 realisations; 100 elements over 5 s with a 1 s transient.
"""

import math

import chaospy

from uqdrill.study import Study

study = Study(
    name="friction_stiffness",
    description="mu_FS ~ U(2.5e-4, 7.5e-4), k_FS1 ~ LogNormal(median 1e10 N/m, sigma_log 0.3)",
    preset="enoc2014",
    base={},
    random={
        "mu_fs": chaospy.Uniform(2.5e-4, 7.5e-4),
        "k_fs1": chaospy.LogNormal(math.log(1e10), 0.3),
    },
    rule="latin_hypercube",
    n_samples=128,
    seed=2015,
    qois=None,
    series=["bit_velocity", "mid_v", "mid_w"],
    simulation={"n_elements": 100, "t_end": 5.0, "transient": 1.0, "series_interval": 0.01},
)
