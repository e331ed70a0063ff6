"""Monte Carlo statistics and convergence diagnostics over uqdrill study stores.

Typical use::

    from uqdrill import stats
    ds = stats.open_store("results/quick.zarr")        # lazy (dask), nothing loaded
    stats.accounting(ds)                               # ok / failed / pending, failure rate
    stats.mean_ci(ds, "rop")                           # interval valid for the sampling rule
    stats.quantile_ci(ds, "rop", p=0.95)               # order-statistic interval
    stats.exceedance(ds, "n_shocks", threshold=0)      # P(n_shocks > 0), missing values bounded
    stats.describe(ds, "rop")                          # everything, as in summary.json

Every estimator takes ``(ds, name)`` (ok realisations only, index order) or
an array (NaN = missing), and most take ``axis=`` to evaluate many repeated
studies at once. See docs/report.md for the meaning of each statistic.

Within one trajectory (the error of a time average, the spin-up, the window) and
across replicate trajectories (intrinsic against parametric variance):
``stats.timeaverage`` and ``stats.intrinsic``, arrays in and out (docs/time-averages.md).
Several models of one quantity (a pilot, then an allocation per model): ``stats.multifidelity``
(docs/multifidelity.md).
"""

from uqdrill.store.reader import (
    accounting,
    check_quantities,
    input_names,
    load_columns,
    ok_mask,
    ok_values,
    open_store,
    quantity_names,
    sampling_info,
    series_names,
    study_definition,
)

from .convergence import (
    batch_means,
    conv,
    log_indices,
    replicate_convergence,
    running_mean,
    split_half_ks,
    standard_error_curve,
)
from .density import dispersion_index, histogram, is_count, kde, pmf
from .describe import DEFAULT_TARGET_REL_ERROR, default_thresholds, describe, describe_series, verdict
from .estimators import (
    Interval,
    binomial_ci,
    bootstrap_ci,
    cv,
    exceedance,
    failure_bounds_mean,
    mean,
    mean_ci,
    normal_ci,
    quantile_ci,
    quantile_failure_bounds,
    rank_correlations,
    replicate_ci,
    required_n,
    spearman,
    standard_error,
    std,
    usable_values,
)
from .series import series_envelope, series_norm2
from . import catalogue  # noqa: E402  (the reported statistics, declared once)
from . import intrinsic, timeaverage  # noqa: E402  (array-in estimators of issue 18: docs/time-averages.md)
from . import multifidelity  # noqa: E402  (MFMC and ACV estimators from a pilot: docs/multifidelity.md)

__all__ = [
    "open_store", "load_columns", "accounting", "ok_mask", "ok_values", "quantity_names", "input_names",
    "series_names", "study_definition", "sampling_info", "check_quantities",
    "Interval", "usable_values", "mean", "std", "cv", "standard_error", "normal_ci", "bootstrap_ci",
    "quantile_ci", "binomial_ci", "exceedance", "replicate_ci", "mean_ci", "required_n",
    "failure_bounds_mean", "quantile_failure_bounds", "spearman", "rank_correlations",
    "log_indices", "running_mean", "standard_error_curve", "conv", "batch_means",
    "split_half_ks", "replicate_convergence",
    "is_count", "kde", "histogram", "pmf", "dispersion_index",
    "series_norm2", "series_envelope",
    "describe", "describe_series", "verdict", "default_thresholds", "DEFAULT_TARGET_REL_ERROR",
]
