"""Multifidelity version of quick.py: the same two uncertain inputs, the settled window, and two cheaper
models that share its random inputs (docs/multifidelity.md).

    uqdrill run studies/quick_mf.py         # -> results/quick_mf.mf/ (one store per model, report.md)
    uqdrill window studies/quick_mf.py      # the window check of the high-fidelity study and the nested one

High fidelity: 40 elements over 33.85 s, averaged over [13.45, 33.85] s, the window the window check
recommends for quick.py's mesh and inputs (docs/time-averages.md): past the spin-up and long enough for
+-1 % on rop and the weight on bit. Cheaper models: the nested window [13.45, 20] s of the same run (free
where the long run exists) and the lumped axial-torsional model over the same window (docs/model.md,
40-100 times cheaper; it correlates with the finite-element model to 1.000 in the weight and torque on
bit). A pilot of 16 samples gives the correlations and costs; the allocation spends a budget of 600 CPU
seconds (pilot included) on the mean of mean_weight_on_bit; the other quantities are estimated with the
same samples and their own weights. About 5-7 minutes on 2 cores.
"""

import chaospy

from uqdrill.study import MultifidelityStudy, Study

MEAN_ALPHA_BR = 180.0  # s/m, ENOC 2014 Table 1
DELTA_ALPHA_BR = 0.10  # coefficient of variation

high = Study(
    name="quick_mf",
    description="ENOC 2014 drillstring, alpha_BR ~ Gamma (mean 180 s/m, CoV 10 %), mu_FS ~ U(2.5e-4, 7.5e-4); "
                "40 elements, window [13.45, 33.85] s; multifidelity",
    preset="enoc2014",
    random={
        "alpha_br": chaospy.Gamma(1 / DELTA_ALPHA_BR**2, scale=MEAN_ALPHA_BR * DELTA_ALPHA_BR**2),
        "mu_fs": chaospy.Uniform(2.5e-4, 7.5e-4),
    },
    rule="random",
    seed=2014,
    qois=["mean_weight_on_bit", "stick_slip_severity", "rop", "mean_torque_on_bit", "bit_speed_cov", "energy_error"],
    simulation={"n_elements": 40, "t_end": 33.85, "transient": 13.45},
)

study = MultifidelityStudy(
    high,
    fidelities={"short": {"stop": 20.0}, "lumped": {"model": "lumped"}},
    quantities=["mean_weight_on_bit", "stick_slip_severity", "mean_torque_on_bit", "bit_speed_cov", "rop"],
    pilot=16,
    budget=600.0,
    method="best",
)
