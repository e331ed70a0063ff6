"""Multifidelity estimators of the mean of a high-fidelity model: MFMC and approximate control variates.

Arrays in, arrays out, like :mod:`uqdrill.stats.timeaverage`: a study layer runs the models, this module
decides where to run them and combines what they returned (docs/multifidelity.md).

* :func:`allocate` takes a pilot (an ``(n_pilot, M)`` array of the M models' outputs at the same inputs,
  column 0 the high-fidelity model) or a known covariance, the cost of one sample of each model and a
  budget (the pilot's cost counted) or a target variance / interval half-width, and returns an
  :class:`Allocation`: the estimator, the models it uses, the number of samples per model, the
  control-variate weights, the predicted variance and the gain over plain Monte Carlo at the same cost,
  and the :class:`SampleStructure` (explicit input indices per model) the study layer has to run.
  When no model subset gains over plain Monte Carlo, the allocation is plain Monte Carlo and says so.
* :func:`evaluate` takes the outputs of those runs and returns the estimate, a bootstrap interval of
  the realised estimator (inputs resampled consistently across models, within the blocks of the sample
  structure) and the predicted and realised variances (:class:`MultifidelityEstimate`).

Estimators (sign convention of Peherstorfer et al.: the weights multiply ``larger set - smaller set``)::

    Q = mean_0(z_0) + sum_k alpha_k [mean_k(z_k) - mean_k(z_k*)]

* ``"mfmc"``: multifidelity Monte Carlo (Peherstorfer, Willcox, Gunzburger, SIAM J. Sci. Comput. 38(5)
  A3163, 2016): models ordered by decreasing |rho_0k|, nested prefixes, z_k* = z_{k-1}; closed-form
  ratios and weights (:func:`mfmc_closed_form`), only for admissible model orderings.
* ``"acvmf"``: ACV-MF (Gorodetsky, Geraci, Eldred, Jakeman, J. Comput. Phys. 408, 2020): z_k* = z_0,
  z_k the first N_k inputs of one shared sequence.
* ``"acvis"``: ACV-IS (same paper): z_k* = z_0, z_k = z_0 plus N_k - N inputs of model k alone.
* ``"best"``: all three, the lowest predicted variance kept.

The mean of any per-sample output is estimated; an exceedance probability P(Y_0 > t) is the mean of the
indicator (:func:`indicators`). The variance of Y_0 is not estimated here (it needs the fourth-moment
covariances of the sample variances; docs/multifidelity.md).

Modules: :mod:`.checks` (input checks, correlations, the MFMC closed forms), :mod:`.sets` (sample
structures and the estimator covariance), :mod:`.allocation` (:func:`allocate`), :mod:`.evaluation`
(:func:`evaluate`).
"""

from .allocation import Allocation, allocate
from .checks import METHODS, indicators, mfmc_admissible, mfmc_closed_form, pilot_covariance
from .evaluation import MultifidelityEstimate, evaluate
from .sets import SampleStructure, acv_variance, optimal_weights, structure, structure_variance

__all__ = [
    "METHODS",
    "SampleStructure",
    "Allocation",
    "MultifidelityEstimate",
    "pilot_covariance",
    "mfmc_closed_form",
    "mfmc_admissible",
    "acv_variance",
    "optimal_weights",
    "structure_variance",
    "structure",
    "allocate",
    "evaluate",
    "indicators",
]
