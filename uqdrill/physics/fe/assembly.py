"""Sparse assembly of the drillstring finite-element model."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from ..params import Parameters
from .element import SectionProperties, element_gravity, element_matrices

DOF_PER_NODE = 6
DOF_NAMES = ("u", "v", "w", "theta_x", "theta_y", "theta_z")


def dof(node: int | np.ndarray, name: str) -> int | np.ndarray:
    """Global index of DOF `name` at `node` (negative node counts from the right end)."""
    return DOF_PER_NODE * np.asarray(node) + DOF_NAMES.index(name)


@dataclass
class FEModel:
    """Assembled full-order model (all 6 (n_elements + 1) DOFs, no BCs applied).

    M, K, G are scipy.sparse CSR matrices; `f_gravity` the consistent gravity load.
    `G` is the gyroscopic matrix per unit spin speed (force Omega G q_dot on the
    left-hand side). Damping is C = c M.
    """

    params: Parameters
    n_elements: int
    x: np.ndarray
    M: sp.csr_matrix
    K: sp.csr_matrix
    G: sp.csr_matrix
    f_gravity: np.ndarray
    section: SectionProperties
    meta: dict = field(default_factory=dict)

    @property
    def n_nodes(self) -> int:
        return self.n_elements + 1

    @property
    def n_dof(self) -> int:
        return DOF_PER_NODE * self.n_nodes

    @property
    def element_length(self) -> np.ndarray:
        return np.diff(self.x)

    @property
    def C(self) -> sp.csr_matrix:
        return (self.params.c * self.M).tocsr()

    def family_dofs(self) -> dict[str, np.ndarray]:
        """Global DOF indices of each uncoupled family of the linear model."""
        nodes = np.arange(self.n_nodes)
        return {
            "axial": dof(nodes, "u"),
            "torsional": dof(nodes, "theta_x"),
            "bending_xy": np.sort(np.concatenate([dof(nodes, "v"), dof(nodes, "theta_z")])),
            "bending_xz": np.sort(np.concatenate([dof(nodes, "w"), dof(nodes, "theta_y")])),
        }


def element_dofs(n_elements: int) -> np.ndarray:
    """(n_elements, 12) global DOF indices of each element."""
    e = np.arange(n_elements)[:, None]
    return (DOF_PER_NODE * e + np.arange(12)[None, :]).astype(np.int64)


def assemble(params: Parameters, n_elements: int = 500) -> FEModel:
    """Assemble M, K, G and the gravity load on a uniform mesh of `n_elements`."""
    if not isinstance(n_elements, (int, np.integer)) or isinstance(n_elements, bool):
        raise ValueError(f"n_elements = {n_elements!r} must be an integer >= 2")
    if n_elements < 2:
        raise ValueError(f"n_elements = {n_elements!r} is too small; allowed: integer >= 2")
    n_elements = int(n_elements)
    sec = SectionProperties.from_parameters(params)
    x = np.linspace(0.0, params.L, n_elements + 1)
    h = params.L / n_elements
    Me, Ke, Ge = element_matrices(h, sec)
    fe = element_gravity(h, sec, params.gravity_vector)
    edofs = element_dofs(n_elements)
    rows = np.repeat(edofs, 12, axis=1).ravel()
    cols = np.tile(edofs, (1, 12)).ravel()
    ndof = DOF_PER_NODE * (n_elements + 1)

    def build(Ae: np.ndarray) -> sp.csr_matrix:
        data = np.tile(Ae.ravel(), n_elements)
        return sp.coo_matrix((data, (rows, cols)), shape=(ndof, ndof)).tocsr()

    f = np.zeros(ndof)
    np.add.at(f, edofs.ravel(), np.tile(fe, n_elements))
    return FEModel(
        params=params,
        n_elements=n_elements,
        x=x,
        M=build(Me),
        K=build(Ke),
        G=build(Ge),
        f_gravity=f,
        section=sec,
        meta={"element_length": h, "shear_parameter": sec.shear_parameter(h)},
    )
