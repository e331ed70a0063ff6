"""Linear modes of the drillstring and their classification.

The conservative eigenproblem K phi = omega^2 M phi is solved on the free DOFs
(boundary conditions of `uqdrill.physics.fe.boundary`) with scipy's sparse shift-invert
Lanczos (`eigsh`, sigma slightly negative so that rigid modes are found too).

When the linear model is uncoupled between the DOF families (axial u, torsion
theta_x, bending in x-y (v, theta_z), bending in x-z (w, theta_y)) -- the case for
the straight tube of the paper -- each family is solved on its own: this separates the
degenerate bending pairs of the two planes exactly instead of returning arbitrary
mixtures. Otherwise the full problem is solved at once. Either way every mode is then
classified by its kinetic-energy share per family (computed on the global M).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.linalg
import scipy.sparse as sp
import scipy.sparse.linalg as sla

from ..fe.assembly import DOF_NAMES, FEModel
from ..fe.boundary import free_dofs

KINDS = ("rigid", "axial", "torsional", "bending")
FAMILY_KIND = {"axial": ("axial", None), "torsional": ("torsional", None), "bending_xy": ("bending", "xy"), "bending_xz": ("bending", "xz")}


@dataclass
class Mode:
    index: int
    frequency_hz: float
    kind: str  # rigid | axial | torsional | bending
    plane: str | None  # "xy" (v, theta_z) or "xz" (w, theta_y) for bending; None otherwise
    family: str  # dominant DOF family: axial | torsional | bending_xy | bending_xz
    energy_share: dict[str, float]
    in_basis: bool = False
    origin: str = "eigen"  # "eigen": a linear mode; "static": a static correction vector (basis.py)

    @property
    def omega(self) -> float:
        return 2.0 * np.pi * self.frequency_hz

    def as_dict(self) -> dict:
        return {
            "index": self.index,
            "frequency_hz": self.frequency_hz,
            "kind": self.kind,
            "plane": self.plane,
            "family": self.family,
            "in_basis": self.in_basis,
            "origin": self.origin,
            "energy_share": {k: round(v, 6) for k, v in self.energy_share.items()},
        }


@dataclass
class ModalAnalysis:
    """Modes in ascending frequency with their mass-normalised shapes.

    `shapes` has shape (n_dof, n_modes) on the full DOF vector (zeros at the
    constrained DOFs); phi^T M phi = 1.
    """

    fe: FEModel
    bc: object
    modes: list[Mode]
    shapes: np.ndarray
    eigenvalues: np.ndarray = field(repr=False)

    def frequencies(self, kind: str | None = None, plane: str | None = None) -> np.ndarray:
        return np.array(
            [m.frequency_hz for m in self.modes if (kind is None or m.kind == kind) and (plane is None or m.plane == plane)]
        )

    def counts(self, in_basis_only: bool = False) -> dict[str, int]:
        out: dict[str, int] = {}
        for m in self.modes:
            if in_basis_only and not m.in_basis:
                continue
            key = m.kind if m.plane is None else f"{m.kind}_{m.plane}"
            out[key] = out.get(key, 0) + 1
        return out


def _family_blocks(fe: FEModel, free: np.ndarray) -> dict[str, np.ndarray] | None:
    """Positions (in `free`) of each family, or None if the families are coupled."""
    fam_of = np.empty(fe.n_dof, dtype=np.int64)
    fams = fe.family_dofs()
    names = list(fams)
    for i, name in enumerate(names):
        fam_of[fams[name]] = i
    f_free = fam_of[free]
    for A in (fe.K, fe.M):
        Af = A[free][:, free].tocoo()
        if np.any(f_free[Af.row] != f_free[Af.col]) and np.max(np.abs(Af.data[f_free[Af.row] != f_free[Af.col]])) > 0:
            return None
    return {name: np.flatnonzero(f_free == i) for i, name in enumerate(names)}


def _eig_lowest(K: sp.spmatrix, M: sp.spmatrix, f_max_hz: float, k_min: int, sigma: float):
    """All eigenpairs below f_max_hz (at least k_min of them, if they exist)."""
    n = K.shape[0]
    if n == 0:
        return np.zeros(0), np.zeros((0, 0))
    lam_max = (2.0 * np.pi * f_max_hz) ** 2
    if n <= 400:
        lam, vec = scipy.linalg.eigh(K.toarray(), M.toarray())
        keep = max(k_min, int(np.searchsorted(lam, lam_max, side="right")) + 1)
        return lam[: min(keep, n)], vec[:, : min(keep, n)]
    Kc, Mc = K.tocsc(), M.tocsc()
    # factorise K - sigma M once and reuse it for every enlargement of k
    lu = sla.splu((Kc - sigma * Mc).tocsc())
    OPinv = sla.LinearOperator((n, n), matvec=lu.solve, dtype=float)
    k = min(max(k_min, 12), n - 2)
    # a fixed starting vector: ARPACK's default is random, which makes the basis (signs,
    # rounding) differ from run to run and, through the chaotic dynamics, the results too
    v0 = np.random.default_rng(20140701).standard_normal(n)
    while True:
        lam, vec = sla.eigsh(Kc, k=k, M=Mc, sigma=sigma, OPinv=OPinv, which="LM", v0=v0)
        order = np.argsort(lam)
        lam, vec = lam[order], vec[:, order]
        if lam[-1] > lam_max or k >= n - 2:
            keep = max(k_min, int(np.searchsorted(lam, lam_max, side="right")) + 1)
            return lam[:keep], vec[:, :keep]
        k = min(2 * k, n - 2)


def compute_modes(
    fe: FEModel,
    bc="lifting",
    f_max_hz: float | dict[str, float] = 200.0,
    min_modes: int = 0,
    rigid_tol_hz: float = 1e-3,
) -> ModalAnalysis:
    """Modes of `fe` with boundary conditions `bc`.

    f_max_hz: compute every mode up to this frequency (a float, or a dict per family
    'axial', 'torsional', 'bending_xy', 'bending_xz'); at least `min_modes` modes in all
    are returned (the lowest ones), to list modes above the bands.
    """
    free = free_dofs(fe, bc)
    Kf = fe.K[free][:, free].tocsr()
    Mf = fe.M[free][:, free].tocsr()
    # a small negative shift: K - sigma M is positive definite even with rigid modes
    sigma = -1.0
    blocks = _family_blocks(fe, free)
    lams, vecs = [], []
    if blocks is not None:
        for name, pos in blocks.items():
            fmax = f_max_hz[name] if isinstance(f_max_hz, dict) else f_max_hz
            lam, v = _eig_lowest(Kf[pos][:, pos], Mf[pos][:, pos], fmax, min_modes, sigma)
            full = np.zeros((free.size, lam.size))
            full[pos, :] = v
            lams.append(lam)
            vecs.append(full)
        lam = np.concatenate(lams)
        vec = np.hstack(vecs)
        fam_index = np.concatenate([np.full(l.size, i) for i, l in enumerate(lams)])
    else:
        fmax = max(f_max_hz.values()) if isinstance(f_max_hz, dict) else f_max_hz
        lam, vec = _eig_lowest(Kf, Mf, fmax, min_modes, sigma)
        fam_index = np.zeros(lam.size)
    # ascending frequency; exact ties (the two bending planes) in family order xy, xz
    key = np.round(np.sqrt(np.abs(lam)), 9)
    order = np.lexsort((fam_index, key))
    lam, vec = lam[order], vec[:, order]
    shapes = np.zeros((fe.n_dof, lam.size))
    shapes[free, :] = vec
    # mass normalisation on the global M, and a sign convention (largest entry positive)
    mnorm = np.sqrt(np.einsum("ij,ij->j", shapes, fe.M @ shapes))
    shapes /= mnorm
    big = np.argmax(np.abs(shapes), axis=0)
    shapes *= np.sign(shapes[big, np.arange(shapes.shape[1])])
    modes = classify(fe, shapes, lam, rigid_tol_hz)
    return ModalAnalysis(fe=fe, bc=bc, modes=modes, shapes=shapes, eigenvalues=lam)


def classify(fe: FEModel, shapes: np.ndarray, lam: np.ndarray, rigid_tol_hz: float = 1e-3) -> list[Mode]:
    """Kind of each mode from its kinetic-energy share per DOF family."""
    Mphi = fe.M @ shapes
    e = shapes * Mphi  # energy density per DOF (sums to 1 per mode)
    per_dof = {name: e[k::6, :].sum(axis=0) for k, name in enumerate(DOF_NAMES)}
    fam = {
        "axial": per_dof["u"],
        "torsional": per_dof["theta_x"],
        "bending_xy": per_dof["v"] + per_dof["theta_z"],
        "bending_xz": per_dof["w"] + per_dof["theta_y"],
    }
    names = list(fam)
    share = np.vstack([fam[n] for n in names])
    share = share / share.sum(axis=0, keepdims=True)
    modes = []
    for j in range(lam.size):
        f_hz = float(np.sqrt(max(lam[j], 0.0)) / (2.0 * np.pi))
        family = names[int(np.argmax(share[:, j]))]
        kind, plane = FAMILY_KIND[family]
        if f_hz < rigid_tol_hz:
            kind, plane = "rigid", None
        modes.append(
            Mode(
                index=j,
                frequency_hz=f_hz,
                kind=kind,
                plane=plane,
                family=family,
                energy_share={n: float(share[i, j]) for i, n in enumerate(names)},
            )
        )
    return modes
