"""Finite elements of the drillstring: Timoshenko element, assembly, boundary conditions."""

from .assembly import DOF_NAMES, DOF_PER_NODE, FEModel, assemble, dof, element_dofs
from .boundary import BOUNDARY_CONDITIONS, constrained_dofs, free_dofs
from .element import SectionProperties, element_matrices, interpolation

__all__ = [
    "DOF_NAMES",
    "DOF_PER_NODE",
    "FEModel",
    "assemble",
    "dof",
    "element_dofs",
    "BOUNDARY_CONDITIONS",
    "constrained_dofs",
    "free_dofs",
    "SectionProperties",
    "element_matrices",
    "interpolation",
]
