"""The sampling rules, each declared once: how a store of it grows and what its intervals mean.

A rule's name (attribute ``sampling_rule`` of a store) is a :class:`Rule`; everything else the
package knows about the rule is its :class:`RuleInfo` in :data:`RULE_INFO`:

* ``continues``: an extension continues the same sequence (the last stored rows can be regenerated);
* ``in_rounds``: sizes are multiples of the study's round (QMC replicates, pick-freeze tuples);
* ``intervals``: the :class:`IntervalFamily` of its intervals, which the estimators
  (:func:`uqdrill.stats.estimators.mean_ci`, ``required_n``), the stopping rule and the report follow;
* ``mean_method``: the method string of the interval of the mean;
* ``note``: the report's paragraph on what the intervals mean for the rule.

The uniforms of a rule are made by :data:`uqdrill.study.sampling.DESIGNS`, keyed by the same
:class:`Rule`; both tables are checked complete when their modules are imported, so a rule added
to :class:`Rule` without its declaration is an import error, never an iid fall-back. A rule name
that is not a :class:`Rule` (a store written by a newer version, a typo) is a :class:`UnknownRule`
error naming the known rules.

This module imports only the standard library.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

__all__ = ["Rule", "RULES", "QMC_RULES", "IntervalFamily", "RuleInfo", "RULE_INFO", "UnknownRule", "rule_info",
           "is_qmc", "check_complete"]


class Rule(enum.StrEnum):
    """Sampling rules (attribute ``sampling_rule``)."""

    RANDOM = "random"
    LATIN_HYPERCUBE = "latin_hypercube"
    SOBOL = "sobol"
    HALTON = "halton"
    #: the pick-freeze design of variance-based sensitivity (matrices A, B, AB_i; Saltelli 2010)
    SALTELLI = "saltelli"


RULES: tuple[str, ...] = tuple(r.value for r in Rule)


class IntervalFamily(enum.StrEnum):
    """Which intervals are valid for a rule's points."""

    #: independent points: Student t, bootstrap, order statistics, Clopper-Pearson
    IID = "iid"
    #: the iid formulas, conservative for the mean (Latin hypercube: Stein 1987)
    IID_CONSERVATIVE = "iid_conservative"
    #: dependent points in independent scrambled replicates: Student t over the replicate means
    REPLICATES = "replicates"
    #: the moments from the A and B rows with the iid formulas; Sobol' indices by pick-freeze
    PICK_FREEZE = "pick_freeze"


class UnknownRule(ValueError):
    """A sampling rule this version does not declare."""


_BOOTSTRAP = ("bootstrap intervals (scipy.stats.bootstrap: BCa up to n = 5000, percentile above, "
              "{n_resamples} resamples)")


@dataclass(frozen=True)
class RuleInfo:
    """Everything about a sampling rule except how its uniforms are made."""

    rule: Rule
    continues: bool
    in_rounds: bool
    intervals: IntervalFamily
    mean_method: str
    note: str  # format fields: {rule}, {n_replicates}, {n_resamples}

    @property
    def qmc(self) -> bool:
        """Intervals from the independent replicates (the quasi-Monte Carlo rules)."""
        return self.intervals is IntervalFamily.REPLICATES

    def report_note(self, n_replicates: int = 0, n_resamples: int = 999) -> str:
        """The report's paragraph on what the intervals of a store of this rule mean."""
        text = self.note.format(rule=self.rule.value, n_replicates=n_replicates, n_resamples=n_resamples)
        if self.qmc and n_replicates < 2:
            text += " This store has fewer than 2 replicates, so no valid interval can be given."
        return text


_QMC_NOTE = (
    "Quasi-Monte Carlo ({rule}). Central-limit (CLT) intervals computed from the pooled points are "
    "NOT valid: the points are not independent. Every interval reported here (mean, standard "
    "deviation, quantiles, exceedance probabilities) is a Student t interval over the "
    "R = {n_replicates} independent scrambled replicates (R − 1 degrees of freedom); the pooled "
    "CLT interval is listed for comparison only. Bootstrap and index batch means are not used "
    "(they assume independent points); the replicate means play the role of batches and the "
    "split-half KS check compares the first half of the replicates with the second. The number "
    "of realisations needed for a target is obtained by adding replicates of the same size "
    "(conservative: it ignores the faster QMC rate within a replicate)."
)


def _qmc(rule: Rule) -> RuleInfo:
    return RuleInfo(rule, continues=True, in_rounds=True, intervals=IntervalFamily.REPLICATES,
                    mean_method="Student t over the independent randomised replicates", note=_QMC_NOTE)


RULE_INFO: dict[Rule, RuleInfo] = {
    Rule.RANDOM: RuleInfo(
        Rule.RANDOM, continues=True, in_rounds=False, intervals=IntervalFamily.IID,
        mean_method="Student t interval (iid)",
        note=("Independent Monte Carlo sampling (rule random): Student t (CLT) interval for the mean, "
              + _BOOTSTRAP + ", distribution-free order-statistic (binomial) intervals for quantiles, "
              "Clopper–Pearson intervals for exceedance probabilities.")),
    Rule.LATIN_HYPERCUBE: RuleInfo(
        Rule.LATIN_HYPERCUBE, continues=False, in_rounds=False, intervals=IntervalFamily.IID_CONSERVATIVE,
        mean_method="Student t interval with the iid variance (conservative for Latin hypercube)",
        note=("Latin hypercube sampling. The intervals use the iid formulas (Student t for the mean, "
              "bootstrap, order statistics for quantiles, Clopper–Pearson for probabilities). For the mean "
              "Latin hypercube sampling never increases the variance over independent sampling "
              "asymptotically (Stein 1987), so the reported interval of the mean is conservative; quantile "
              "and probability intervals are approximate. Curves against N use prefixes of the design, "
              "which are not themselves Latin hypercubes.")),
    Rule.SOBOL: _qmc(Rule.SOBOL),
    Rule.HALTON: _qmc(Rule.HALTON),
    Rule.SALTELLI: RuleInfo(
        Rule.SALTELLI, continues=True, in_rounds=True, intervals=IntervalFamily.PICK_FREEZE,
        mean_method="Student t interval (iid) over the A and B rows",
        note=("Pick-freeze design of variance-based sensitivity analysis (rule saltelli): per base point the "
              "matrices A, B and AB_i (A with input i from B). The moments, quantiles and probabilities of this "
              "report use the A and B rows only (2 N realisations, an ordinary sample of the inputs; the AB_i "
              "rows repeat their columns) with the iid formulas, which are conservative for Sobol' base points. "
              "The Sobol' indices and their intervals are in the section 'Sensitivity indices'.")),
}

#: Scrambled quasi-Monte Carlo rules: points in independent replicates (variable ``replicate``).
QMC_RULES: tuple[str, ...] = tuple(r.value for r, i in RULE_INFO.items() if i.qmc)


def check_complete(table: dict, what: str) -> None:
    """Raise at import when ``table`` does not declare every :class:`Rule` (or declares an unknown one)."""
    missing, extra = set(Rule) - set(table), set(table) - set(Rule)
    if missing or extra:
        raise RuntimeError(f"{what}: missing rules {sorted(map(str, missing))}, unknown {sorted(map(str, extra))}")


check_complete(RULE_INFO, "uqdrill.store.rules.RULE_INFO")


def rule_info(rule: str | Rule) -> RuleInfo:
    """The declaration of ``rule``; :class:`UnknownRule` for a name this version does not know."""
    try:
        return RULE_INFO[Rule(str(rule).lower())]
    except ValueError:
        raise UnknownRule(f"unknown sampling rule {rule!r}: this version of uqdrill knows "
                          f"{', '.join(map(repr, RULES))}") from None


def is_qmc(rule: str | Rule) -> bool:
    """True for the rules whose intervals come from the replicates (:class:`UnknownRule` if unknown)."""
    return rule_info(rule).qmc
