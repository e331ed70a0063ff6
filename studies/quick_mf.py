"""Multifidelity version of quick.py: the same two uncertain inputs, a longer window, and two cheaper
models that share its random inputs (docs/multifidelity.md).

    uqdrill run studies/quick_mf.py         # -> results/quick_mf.mf/ (one store per model, report.md)

High fidelity: 40 elements over 8 s (window [1.5, 8] s). Cheaper model: the nested window [1.5, 2.5] s
of the same run, free where the long run exists (a 20-element mesh is hardly cheaper than 40 elements:
the step count, not the mesh, sets the cost at this size). A pilot of 16 samples gives the correlations
and costs; the allocation spends a budget of 300 CPU seconds (pilot included) on the mean of
mean_weight_on_bit; the other quantities are estimated with the same samples and their own weights.
"""

import chaospy

from uqdrill.study import MultifidelityStudy, Study

MEAN_ALPHA_BR = 180.0  # s/m, ENOC 2014 Table 1
DELTA_ALPHA_BR = 0.10  # coefficient of variation

high = Study(
    name="quick_mf",
    description="ENOC 2014 drillstring, alpha_BR ~ Gamma (mean 180 s/m, CoV 10 %), mu_FS ~ U(2.5e-4, 7.5e-4); "
                "40 elements, 8 s window; multifidelity",
    preset="enoc2014",
    random={
        "alpha_br": chaospy.Gamma(1 / DELTA_ALPHA_BR**2, scale=MEAN_ALPHA_BR * DELTA_ALPHA_BR**2),
        "mu_fs": chaospy.Uniform(2.5e-4, 7.5e-4),
    },
    rule="random",
    seed=2014,
    qois=["mean_weight_on_bit", "stick_slip_severity", "rop", "mean_torque_on_bit", "bit_speed_cov", "energy_error"],
    simulation={"n_elements": 40, "t_end": 8.0, "transient": 1.5},
)

study = MultifidelityStudy(
    high,
    fidelities={"short": {"stop": 2.5}},
    quantities=["mean_weight_on_bit", "stick_slip_severity", "mean_torque_on_bit", "bit_speed_cov", "rop"],
    pilot=16,
    budget=300.0,
    method="best",
)
