"""The quantities that judge the computation, not the drilling (the report's solver diagnostics).

:data:`DIAGNOSTICS` names each with its meaning and bound; the report shows them in their own
section (Diagnostics of the solver), each against its own bound, not as verdicts on the
precision target, and leaves them out of the answer table.
"""

from __future__ import annotations

__all__ = ["DIAGNOSTICS"]


#: solver diagnostics: reported in their own section, with their own bound, not as verdicts
class _Diagnostics(dict):
    """Diagnostics by name, and by rule: ``<q>_se`` and ``<q>_tau`` (the within-window standard error
    and autocorrelation time of a time average: they judge the window of each realisation)."""

    _SUFFIXES = {"_se": "within-window standard error of {q} (batch means over its window): the trajectory "
                        "noise of one realisation; compare it with the spread of {q} across realisations",
                 "_tau": "integrated autocorrelation time of {q} in its window (s): a window much longer than "
                         "it averages well"}

    def _rule(self, k):
        for suffix, text in self._SUFFIXES.items():
            if isinstance(k, str) and k.endswith(suffix) and len(k) > len(suffix):
                return text.format(q=k[: -len(suffix)])
        return None

    def __contains__(self, k):
        return dict.__contains__(self, k) or self._rule(k) is not None

    def __getitem__(self, k):
        return dict.__getitem__(self, k) if dict.__contains__(self, k) else (self._rule(k) or dict.__getitem__(self, k))


DIAGNOSTICS = _Diagnostics({
    "energy_error": "largest |residual| of the energy balance (J), a numerical-accuracy certificate: realisations "
                    "above the study's energy bound carry the warning energy_residual_exceeds_bound (Run accounting)",
    "n_node_entries": "node entries into the wall, a mesh-dependent count (the physical count is n_shocks)",
    "stored_energy_share": "share of the energy balance stored in the string at the window's ends (it is "
                           "released into, or taken from, the window's efficiency)",
})
