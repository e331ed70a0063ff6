"""Quick study: a small mesh and a short window, a few minutes on a laptop.

    uqdrill run studies/quick.py            # -> results/quick.zarr
    uqdrill status results/quick.zarr
    uqdrill report results/quick.zarr

Two uncertain inputs of the ENOC 2014 drillstring (Cunha Jr, Soize & Sampaio):
the bit-rock rate constant alpha_BR (gamma, mean 180 s/m, coefficient of variation
10 %; see bit_rock_uncertainty.py for the maximum-entropy argument) and the
torsional friction coefficient mu_FS (uniform +-50 % around 5e-4). 32 realisations of
40 elements over 2 s (the first 0.5 s, the start-up transient, is cut from the scalar
quantities); the bit velocity and rotation speed are kept every 10 ms.
"""

import chaospy

from uqdrill.study import Study

MEAN_ALPHA_BR = 180.0  # s/m, ENOC 2014 Table 1
DELTA_ALPHA_BR = 0.10  # coefficient of variation

study = Study(
    name="quick",
    description="ENOC 2014 drillstring, alpha_BR ~ Gamma (mean 180 s/m, CoV 10 %), mu_FS ~ U(2.5e-4, 7.5e-4); "
                "small mesh, 2 s window",
    preset="enoc2014",
    base={},
    random={
        # Gamma(k, theta): mean k theta, CoV 1/sqrt(k)
        "alpha_br": chaospy.Gamma(1 / DELTA_ALPHA_BR**2, scale=MEAN_ALPHA_BR * DELTA_ALPHA_BR**2),
        "mu_fs": chaospy.Uniform(2.5e-4, 7.5e-4),
    },
    rule="random",
    n_samples=32,
    seed=2014,
    qois=None,  # every quantity the drillstring model provides
    series=["bit_velocity", "bit_rotation_speed"],
    simulation={"n_elements": 40, "t_end": 2.0, "transient": 0.5, "series_interval": 0.01},
)
