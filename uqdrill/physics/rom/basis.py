"""Reduced basis: band selection of the linear modes, static correction vectors, projected matrices.

Default bands (ENOC 2014): every rigid mode, bending modes up to 10 Hz, axial and
torsional modes up to 200 Hz. With the default left-end treatment (lifting, see
`uqdrill.physics.fe.boundary`) there is no rigid mode and the `enoc2014` preset gives
17 + 17 bending + 8 axial + 13 torsional = 55 modes (docs/model.md explains the
difference with the paper's 56). With the static correction (`Bands.static_correction`),
two static correction vectors are added: the static response of the string to a unit
bit force and to a unit bit torque, made mass-orthogonal to the modes (modal truncation
augmentation), so the truncated axial and torsional families carry the bit load at x = L
exactly in statics.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

from ..fe.assembly import FEModel, assemble
from ..fe.boundary import constrained_dofs, free_dofs
from ..determinism import single_blas_thread
from ..params import Parameters
from .modes import ModalAnalysis, Mode, compute_modes


@dataclass(frozen=True)
class Bands:
    """Frequency bands [Hz] of the modes kept in the reduced basis."""

    bending_hz: float = 10.0
    axial_hz: float = 200.0
    torsional_hz: float = 200.0
    include_rigid: bool = True
    #: static correction of the truncated axial (and torsional) families: static correction
    #: vectors for the bit force and torque in the basis, and the quasi-static response of the
    #: dropped axial modes in the geometric force (docs/model.md, "static axial correction")
    static_correction: bool = True

    def __post_init__(self):
        for name in ("bending_hz", "axial_hz", "torsional_hz"):
            v = getattr(self, name)
            if isinstance(v, bool) or not (isinstance(v, (int, float)) and np.isfinite(v) and v > 0):
                raise ValueError(f"band {name!r} = {v!r} Hz must be a positive finite number")
        for name in ("include_rigid", "static_correction"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"Bands.{name} = {getattr(self, name)!r} must be True or False")

    def limit(self, mode: Mode) -> float:
        return {"bending": self.bending_hz, "axial": self.axial_hz, "torsional": self.torsional_hz}.get(mode.kind, np.inf)

    def selects(self, mode: Mode) -> bool:
        if mode.kind == "rigid":
            return self.include_rigid
        return mode.frequency_hz <= self.limit(mode)

    def family_limits(self) -> dict[str, float]:
        return {
            "axial": self.axial_hz,
            "torsional": self.torsional_hz,
            "bending_xy": self.bending_hz,
            "bending_xz": self.bending_hz,
        }


@dataclass
class ReducedBasis:
    """Mass-normalised reduced basis and the projected linear operators.

    Phi: (n_dof, m) on the full DOF vector (zero rows at constrained DOFs).
    Projected: Mr = Phi^T M Phi (= I), Kr = Phi^T K Phi (= diag omega^2, exactly: `_diagonal_stiffness`), Cr = c Mr,
    Gr = Phi^T G Phi (gyroscopic, per unit spin), f_gravity = Phi^T f_g.
    """

    fe: FEModel
    bc: object
    bands: Bands
    modes: list[Mode]  # the selected modes, ascending in frequency
    Phi: np.ndarray
    Mr: np.ndarray
    Kr: np.ndarray
    Gr: np.ndarray
    f_gravity: np.ndarray
    analysis: ModalAnalysis = field(repr=False)

    @property
    def size(self) -> int:
        return self.Phi.shape[1]

    @property
    def static_corrected(self) -> bool:
        """True when the basis holds the static correction vectors (Bands.static_correction, no rigid mode)."""
        return any(m.origin == "static" for m in self.modes)

    @property
    def omega(self) -> np.ndarray:
        return np.array([m.omega for m in self.modes])

    @property
    def Cr(self) -> np.ndarray:
        return self.fe.params.c * self.Mr

    def counts(self) -> dict[str, int]:
        out: dict[str, int] = {}
        for m in self.modes:
            key = m.kind if m.plane is None else f"{m.kind}_{m.plane}"
            key += "_static" if m.origin == "static" else ""
            out[key] = out.get(key, 0) + 1
        return out

    def constrained(self) -> np.ndarray:
        return constrained_dofs(self.fe, self.bc)

    def summary(self) -> str:
        c = self.counts()
        parts = ", ".join(f"{v} {k}" for k, v in sorted(c.items()))
        return (
            f"reduced basis: {self.size} modes ({parts}) of {self.fe.n_dof} DOF "
            f"({self.fe.n_elements} elements), bands: bending <= {self.bands.bending_hz:g} Hz, "
            f"axial <= {self.bands.axial_hz:g} Hz, torsional <= {self.bands.torsional_hz:g} Hz, "
            f"rigid {'kept' if self.bands.include_rigid else 'dropped'}, "
            f"static correction {'on' if self.static_corrected else 'off'}; left end: {self.bc}"
        )


@single_blas_thread
def reduced_basis(
    fe: FEModel,
    bands: Bands | None = None,
    bc="lifting",
    min_modes: int = 0,
) -> ReducedBasis:
    bands = bands or Bands()
    # a little above the band limits so that the first mode outside each band is listed
    limits = {k: 1.05 * v for k, v in bands.family_limits().items()}
    analysis = compute_modes(fe, bc=bc, f_max_hz=limits, min_modes=min_modes)
    sel = []
    for m in analysis.modes:
        m.in_basis = bands.selects(m)
        if m.in_basis:
            sel.append(m.index)
    Phi = np.ascontiguousarray(analysis.shapes[:, sel])
    modes = [analysis.modes[i] for i in sel]
    if bands.static_correction and not any(m.kind == "rigid" for m in analysis.modes):
        # (with rigid modes, i.e. without the lifting, K is singular and there is nothing to correct)
        Phi, modes = _with_static_correction(fe, bc, Phi, modes)
    Mr = Phi.T @ (fe.M @ Phi)
    Kr = _diagonal_stiffness(Phi.T @ (fe.K @ Phi))
    Gr = Phi.T @ (fe.G @ Phi)
    fg = Phi.T @ fe.f_gravity
    return ReducedBasis(
        fe=fe,
        bc=bc,
        bands=bands,
        modes=modes,
        Phi=Phi,
        Mr=0.5 * (Mr + Mr.T),
        Kr=Kr,
        Gr=0.5 * (Gr - Gr.T),
        f_gravity=fg,
        analysis=analysis,
    )


#: the largest off-diagonal entry of the projected stiffness of the basis, relative to its largest diagonal
#: one, that is taken for rounding (`_diagonal_stiffness`)
KR_ROUNDING = 1e-9


def _diagonal_stiffness(Kr: np.ndarray) -> np.ndarray:
    """Phi^T K Phi of the basis as the diagonal matrix it is: the modes are K-orthogonal eigenvectors and the
    static correction vectors are made K-orthogonal to them, so the off-diagonal entries are the rounding
    of the projection (about 1e-15 of the diagonal). Exactly diagonal, the kernel multiplies by the
    diagonal instead of the whole matrix (`integrate.phases.solve.residual`); a larger off-diagonal entry
    is a defect of the basis and raises."""
    d = np.diag(Kr).copy()
    off = np.abs(Kr - np.diag(d)).max() if Kr.size else 0.0
    scale = np.abs(d).max() if d.size else 0.0
    if off > KR_ROUNDING * scale:
        raise RuntimeError(f"the projected stiffness of the reduced basis is not diagonal: off-diagonal "
                           f"{off:.3g} against a diagonal of {scale:.3g} (the basis is not K-orthogonal)")
    return np.diag(d)


def _with_static_correction(fe: FEModel, bc, Phi: np.ndarray, modes: list[Mode]):
    """Phi and modes with the static correction vectors of the bit force and of the bit torque.

    Each vector is the static response K^-1 e to a unit load e at x = L (axial force, torque),
    made M-orthogonal to the kept modes (which makes it K-orthogonal to them as well, since they
    are eigenvectors) and mass-normalised; its frequency is its Rayleigh quotient. Inserted in
    ascending frequency order, so Kr stays diagonal.
    """
    import scipy.sparse.linalg as sla

    from ..fe.assembly import dof
    from .modes import classify

    free = free_dofs(fe, bc)
    Kf = fe.K[free][:, free].tocsc()
    lu = sla.splu(Kf)
    last = fe.n_nodes - 1
    vecs = []
    for name in ("u", "theta_x"):
        g = int(dof(last, name))
        pos = np.searchsorted(free, g)
        if pos >= free.size or free[pos] != g:
            continue
        e = np.zeros(free.size)
        e[pos] = 1.0
        x = np.zeros(fe.n_dof)
        x[free] = lu.solve(e)
        for _ in range(2):  # twice, for orthogonality to rounding
            x -= Phi @ (Phi.T @ (fe.M @ x))
            for y in vecs:
                x -= y * (y @ (fe.M @ x))
        nrm = float(np.sqrt(x @ (fe.M @ x)))
        if nrm <= 1e-12 * float(np.sqrt(np.abs(x).max() + 1e-300)):
            continue  # already in the span of the modes
        vecs.append(x / nrm)
    if not vecs:
        return Phi, modes
    V = np.column_stack(vecs)
    lam = np.einsum("ij,ij->j", V, fe.K @ V)
    extra = classify(fe, V, lam)
    for mo in extra:
        mo.origin, mo.in_basis, mo.index = "static", True, -1
    allP = np.hstack([Phi, V])
    allm = modes + extra
    order = np.argsort([mo.frequency_hz for mo in allm], kind="stable")
    return np.ascontiguousarray(allP[:, order]), [allm[i] for i in order]


STRUCTURAL_FIELDS = ("rho", "E", "G", "R_int", "R_ext", "L", "A", "I", "I_p", "kappa", "g", "gravity_direction")


def structural_key(params: Parameters) -> tuple:
    """The parameters that shape M, K, G, gravity and hence the basis.

    Changing any other parameter (wall, friction, bit-rock, imposed motion, damping c,
    regularisations) reuses the same reduced basis.
    """
    return tuple((n, getattr(params, n)) for n in STRUCTURAL_FIELDS)


@lru_cache(maxsize=8)
def _cached_basis(key: tuple, n_elements: int, bands: Bands, bc: str) -> ReducedBasis:
    params = Parameters(**dict(key), preset_name="custom")
    fe = assemble(params, n_elements)
    return reduced_basis(fe, bands, bc)


def cached_reduced_basis(params: Parameters, n_elements: int = 500, bands: Bands | None = None, bc: str = "lifting") -> ReducedBasis:
    """Reduced basis for `params`, rebuilt only when a structural parameter changes.

    The returned basis' `fe.params` carries the structural fields only; use the
    caller's `params` for force-side values.
    """
    return _cached_basis(structural_key(params), int(n_elements), bands or Bands(), bc)
