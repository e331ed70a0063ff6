"""Which uncertain parameter drives ROP, shocks and stick-slip? Sobol' indices of the drillstring.

    uqdrill run studies/sensitivity.py                     # -> results/sensitivity.zarr
    uqdrill run studies/sensitivity.py --n-samples 2304    # 256 base points (extends the store)
    uqdrill report results/sensitivity.zarr                # sensitivity section, bar charts, verdicts
    uqdrill surrogate results/sensitivity.zarr --qoi rop --degree 2

Seven uncertain parameters of the ENOC 2014 drillstring (Cunha Jr, Soize & Sampaio), all
independent, each around its Table 1 value:

* wall contact: friction mu_FS ~ U(2.5e-4, 7.5e-4) (+-50 %), stiffness k_FS1 ~ LogNormal
  (median 1e10 N/m, log-sd 0.3), damping c_FS ~ U(0.5e-3, 1.5e-3) (+-50 %);
* bit-rock: alpha_BR ~ Gamma (mean 180 s/m, CoV 10 %, the maximum-entropy model of
  bit_rock_uncertainty.py), Gamma_BR ~ Gamma (mean 250 kN, CoV 10 %), mu_BR ~ U(0.02, 0.06)
  (+-50 %);
* structural damping c ~ U(0.005, 0.015) 1/s (+-50 %).

The indices are relative to these ranges: a parameter known to +-50 % can only look more
important than one known to 10 %. A pick-freeze design (rule "saltelli", Saltelli 2010)
with scrambled Sobol' base points: each base point costs d + 2 = 9 realisations; 128 base
points = 1152 realisations at creation, extended to 256 base points (2304) by the command
above. Mesh and window: 40 elements over 3 s, quantities over [1.5, 3] s (the start-up
transient cut), about 1 s per realisation on today's kernel, so the 256 base points take
about 20 minutes on 2 cores. docs/sensitivity.md gives the results and why this window.
"""

import math

import chaospy

from uqdrill.study import Study

N_BASE = 128  # base points at creation (tuples of 9 realisations)
D = 7

study = Study(
    name="sensitivity",
    description="Sobol' indices of ROP, impact episodes, stick-slip and efficiency against mu_FS, k_FS1, c_FS, "
                "alpha_BR, Gamma_BR, mu_BR and c (independent, around ENOC 2014 Table 1); 40 elements, "
                "window [1.5, 3] s",
    preset="enoc2014",
    random={
        "mu_fs": chaospy.Uniform(2.5e-4, 7.5e-4),
        "k_fs1": chaospy.LogNormal(math.log(1e10), 0.3),
        "c_fs": chaospy.Uniform(0.5e-3, 1.5e-3),
        # Gamma(k, theta): mean k theta, CoV 1/sqrt(k) = 10 %
        "alpha_br": chaospy.Gamma(100.0, scale=1.8),
        "gamma_br": chaospy.Gamma(100.0, scale=2500.0),
        "mu_br": chaospy.Uniform(0.02, 0.06),
        "c": chaospy.Uniform(0.005, 0.015),
    },
    rule="saltelli",
    sensitivity={"base": "sobol", "second_order": False},
    n_samples=N_BASE * (D + 2),
    seed=2012,
    qois=["rop", "n_shocks", "stick_slip_severity", "efficiency", "mean_torque_on_bit",
          "max_lateral_displacement"],
    simulation={"n_elements": 40, "t_end": 3.0, "transient": 1.5},
)
