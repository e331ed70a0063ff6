"""The sampling plan of a study: its rule, replicates, pick-freeze tuples and the round sizes.

:class:`SamplingPlan` answers what the sampling, the runner and the store ask of a study's
sizes: the realisations per base point of a ``saltelli`` design (``tuple_size``), the multiple
every size is made of (``sample_round``: the QMC replicates, the design points, the trajectories
per input sample, the tuples) and its description in errors. The functions normalise and check
the declared rule, sensitivity option and sizes (:func:`normalise_sizes`); their errors are
ValueErrors that the `Study` prefixes with its name.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np

from uqdrill.store.schema import QMC_RULES, RULES, DesignLayout, Rule, SaltelliLayout

from .inputs import RandomInputs, suggest

__all__ = ["SamplingPlan", "DEFAULT_N_REPLICATES", "MAX_N_SAMPLES", "SENSITIVITY_DEFAULTS", "SENSITIVITY_BASES",
           "check_sample_count", "normalise_sizes", "check_saltelli_inputs"]

DEFAULT_N_REPLICATES = 8
#: keys of ``Study(sensitivity={...})`` and their defaults
SENSITIVITY_DEFAULTS = {"base": Rule.SOBOL.value, "second_order": False}
SENSITIVITY_BASES = (Rule.SOBOL.value, Rule.RANDOM.value)

#: the most realisations a store may hold (a documented bound, docs/store-format.md); a run also
#: needs the memory to generate the inputs of the rows it adds (:func:`check_sample_count`)
MAX_N_SAMPLES = 2**40


def check_sample_count(n: int, what: str = "n_samples", width: int = 1) -> None:
    """Refuse a number of realisations beyond :data:`MAX_N_SAMPLES`, or whose inputs (``width``
    columns of float64, and the uniforms they come from) cannot be generated in the memory this
    machine has available, before any work (issue 24: a raw ArrayMemoryError)."""
    if n > MAX_N_SAMPLES:
        raise ValueError(f"{what} = {n} is too large: at most 2**40 = {MAX_N_SAMPLES} realisations")
    need = int(n) * 8 * (2 * max(1, int(width)) + 4)  # uniforms + values + replicate/block/index rows
    try:
        import psutil

        avail = int(psutil.virtual_memory().available)
    except Exception:  # pragma: no cover
        return
    if need > avail:
        most = max(1, avail // (8 * (2 * max(1, int(width)) + 4)))
        raise ValueError(f"{what} = {n} is too large for this machine: generating its inputs needs about "
                         f"{need / 2**30:.3g} GiB, {avail / 2**30:.3g} GiB of memory are available; at most about "
                         f"{most} realisations here (and at most 2**40 anywhere)")


@dataclass(frozen=True)
class SamplingPlan:
    """How a study's realisations are laid out: ``rule`` (normal form), ``n_replicates`` (QMC and
    Sobol'-based saltelli replicates, 0 otherwise), ``sensitivity`` (``{"base", "second_order"}``
    or None), the random ``input_names``, the design grid's layout (or None) and ``replicates``
    (trajectories per input sample)."""

    rule: str
    n_replicates: Any
    sensitivity: Mapping[str, Any] | None
    input_names: tuple[str, ...]
    design: DesignLayout | None = None
    replicates: Any = 1

    @property
    def is_qmc(self) -> bool:
        return self.rule in QMC_RULES

    @property
    def is_saltelli(self) -> bool:
        return self.rule == Rule.SALTELLI

    @property
    def trajectories(self) -> int:
        R = self.replicates
        return R if isinstance(R, int) and R > 1 else 1

    def saltelli_layout(self) -> SaltelliLayout | None:
        """The pick-freeze structure of a saltelli design (None for other rules)."""
        if not self.is_saltelli:
            return None
        return SaltelliLayout(base=self.sensitivity["base"], second_order=self.sensitivity["second_order"],
                              input_names=tuple(self.input_names))

    @property
    def tuple_size(self) -> int:
        """Realisations per base point of a saltelli design (d + 2, or 2 d + 2 with second order); 1 otherwise."""
        if not self.is_saltelli:
            return 1
        return self.saltelli_layout().tuple_size

    @property
    def sample_round(self) -> int:
        """Sizes (n_samples, extensions) are multiples of this: R for QMC rules, tuple size x R for saltelli."""
        D = self.design.n_points if self.design is not None else 1
        R = self.trajectories
        if self.is_qmc:
            return self.n_replicates * D * R
        if self.is_saltelli:
            return self.tuple_size * max(1, self.n_replicates)
        return D * R

    def round_description(self) -> str:
        lay = self.design
        if lay is not None:
            return (f"{lay.n_points} design points ({' x '.join(map(str, lay.shape))} grid over "
                    f"{', '.join(lay.names)}) per sample" + (f" x n_replicates = {self.n_replicates}"
                                                             if self.is_qmc else ""))
        if self.trajectories > 1:
            return (f"{self.replicates} trajectories per input sample"
                    + (f" x n_replicates = {self.n_replicates}" if self.is_qmc else ""))
        if self.is_saltelli:
            d = len(self.input_names)
            per = f"2 + {'2 x ' if self.sensitivity['second_order'] else ''}{d} inputs = {self.tuple_size}"
            return (f"{per} realisations per base point"
                    + (f" x {self.n_replicates} replicates" if self.n_replicates > 1 else ""))
        return f"n_replicates = {self.n_replicates}" if self.is_qmc else "any size"

    def check_multiple(self, target: int, what: str) -> None:
        """Refuse a size ``target`` that is not a multiple of :attr:`sample_round` (a new store's or an
        extension's); ``what`` names the size as the caller spells it (``n_samples = 12``, ``--n-samples 12``)."""
        if target % self.sample_round:
            raise ValueError(f"{what} must be a multiple of {self.sample_round} for "
                             + (f"replicates = {self.replicates}" if self.trajectories > 1
                                else f"the {self.rule!r} rule") + f" ({self.round_description()})")

    def check_round(self, n_samples: int) -> None:
        """Refuse an ``n_samples`` that is not a whole number of rounds of a design study, of
        replicate trajectories or of a saltelli design, with an example of a size that is."""
        rnd = self.sample_round
        if not n_samples % rnd:
            return
        lo = max(1, n_samples // rnd) * rnd
        if self.design is not None:
            D = self.design.n_points
            raise ValueError(f"n_samples = {n_samples} must be a multiple of {rnd} for a design "
                             f"study ({self.round_description()}): n_samples counts rows, one per sample and design "
                             f"point; e.g. {lo} = {lo // D} samples at each of the {D} design points")
        if self.trajectories > 1:
            R = self.replicates
            raise ValueError(f"n_samples = {n_samples} must be a multiple of {rnd} for "
                             f"replicates = {R} ({self.round_description()}): n_samples counts rows, one per "
                             f"trajectory; e.g. {lo} = {lo // R} input samples x {R} trajectories")
        if self.is_saltelli:
            k = self.tuple_size
            raise ValueError(f"n_samples = {n_samples} must be a multiple of {rnd} for the "
                             f"'saltelli' design ({self.round_description()}); e.g. {lo} = {lo // k} base points, "
                             f"or {lo + rnd}")


def _normalise_sensitivity(sens: Any, rule: Any) -> tuple[dict[str, Any] | None, Any]:
    """``sensitivity`` -> None or {"base", "second_order"}; a sensitivity study's rule -> saltelli."""
    if sens is None or sens is False:
        if rule != Rule.SALTELLI:
            return None, rule
        sens = {}
    elif sens is True:
        sens = {}
    elif not isinstance(sens, Mapping):
        raise ValueError(f"sensitivity = {sens!r} must be True, False or a dict with keys "
                         f"{', '.join(map(repr, SENSITIVITY_DEFAULTS))}")
    unknown = sorted(set(map(str, sens)) - set(SENSITIVITY_DEFAULTS))
    if unknown:
        raise ValueError(f"sensitivity: unknown key(s) {unknown}; allowed: {', '.join(SENSITIVITY_DEFAULTS)}")
    sens = {**SENSITIVITY_DEFAULTS, **({"base": rule} if rule in SENSITIVITY_BASES else {}), **dict(sens)}
    if rule not in (Rule.SALTELLI, *SENSITIVITY_BASES) or sens["base"] not in SENSITIVITY_BASES:
        bad = rule if rule not in (Rule.SALTELLI, *SENSITIVITY_BASES) else sens["base"]
        raise ValueError(f"sensitivity: the pick-freeze design draws its base points with the 'sobol' "
                         f"(scrambled Sobol') or 'random' rule, not {bad!r}; use rule='saltelli' with "
                         "sensitivity={'base': 'sobol' | 'random'}, or rule='sobol' / 'random' with sensitivity=True")
    if rule in SENSITIVITY_BASES and sens["base"] != rule:
        raise ValueError(f"sensitivity: base {sens['base']!r} contradicts rule {rule!r}")
    if not isinstance(sens["second_order"], bool):
        raise ValueError(f"sensitivity: second_order = {sens['second_order']!r} must be True or False")
    return {"base": str(sens["base"]), "second_order": sens["second_order"]}, Rule.SALTELLI.value


def normalise_sizes(rule: Any, sensitivity: Any, n_samples: Any, seed: Any, n_replicates: Any) -> dict[str, Any]:
    """The declared ``rule``, ``sensitivity``, ``n_samples``, ``seed`` and ``n_replicates`` in normal
    form (the Study's fields of those names), checked against each other."""
    if rule not in RULES:
        raise ValueError(f"unknown sampling rule {rule!r}{suggest(str(rule), RULES)}; "
                         f"choose one of {', '.join(map(repr, RULES))}")
    sensitivity, rule = _normalise_sensitivity(sensitivity, rule)
    rule = str(Rule(rule))
    n = n_samples
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n <= 0:
        raise ValueError(f"n_samples = {n!r} must be a positive integer")
    if n > MAX_N_SAMPLES:
        raise ValueError(f"n_samples = {n} is too large: at most 2**40 = {MAX_N_SAMPLES} realisations")
    n = int(n)
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed = {seed!r} must be a non-negative integer")
    seed = int(seed)
    if rule in QMC_RULES:
        r = DEFAULT_N_REPLICATES if n_replicates is None else n_replicates
        if isinstance(r, bool) or not isinstance(r, (int, np.integer)) or r < 2:
            raise ValueError(f"n_replicates = {r!r} must be an integer >= 2 for the {rule!r} rule "
                             "(independent scrambled replicates give the error estimate)")
        n_replicates = int(r)
        if n % n_replicates:
            raise ValueError(f"n_samples = {n} must be a multiple of n_replicates = "
                             f"{n_replicates} for the {rule!r} rule (each replicate gets "
                             "n_samples / n_replicates points)")
    elif rule == Rule.SALTELLI and sensitivity["base"] == Rule.SOBOL:
        r = 1 if n_replicates is None else n_replicates
        if isinstance(r, bool) or not isinstance(r, (int, np.integer)) or r < 1:
            raise ValueError(f"n_replicates = {r!r} must be an integer >= 1 for the 'saltelli' design with "
                             "Sobol' base points (independent scrambled replicates of the base points)")
        n_replicates = int(r)
    else:
        if n_replicates not in (None, 0, 1):
            what = "'saltelli' with random base points" if rule == Rule.SALTELLI else repr(rule)
            raise ValueError(f"n_replicates applies to the QMC rules {QMC_RULES} and to the 'saltelli' "
                             f"design with Sobol' base points only, not {what}")
        n_replicates = 0
    return {"rule": rule, "sensitivity": sensitivity, "n_samples": n, "seed": seed, "n_replicates": n_replicates}


def check_saltelli_inputs(inputs: RandomInputs) -> None:
    """A pick-freeze design needs at least one random input, and independent ones."""
    if not inputs.names:
        raise ValueError("the 'saltelli' design needs at least one random variable")
    for idx, dist in inputs.groups:
        dep = len(idx) > 1 and bool(getattr(dist, "stochastic_dependent", True))
        if dep:
            which = [inputs.names[i] for i in idx]
            raise ValueError(f"the 'saltelli' design (Sobol' indices by pick-freeze) needs independent random "
                             f"inputs, but {', '.join(map(repr, which))} are dependent in {dist!r}: swapping one "
                             "input between the matrices A and B is valid only for independent inputs. Declare "
                             "independent distributions, or study the dependent ones through their independent "
                             "parameters")
