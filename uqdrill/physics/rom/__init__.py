"""Reduced-order model: linear modes, classification, band selection, projection."""

from .basis import Bands, ReducedBasis, cached_reduced_basis, reduced_basis, structural_key
from .modes import KINDS, ModalAnalysis, Mode, classify, compute_modes

__all__ = [
    "Bands",
    "ReducedBasis",
    "cached_reduced_basis",
    "reduced_basis",
    "structural_key",
    "KINDS",
    "ModalAnalysis",
    "Mode",
    "classify",
    "compute_modes",
]
