"""Random reduced matrices in the kernel's coordinates: every operator block transformed by its kind.

Part of the model uncertainty of `uqdrill.physics.rom.random_reduced` (which re-exports the public
names here; its docstring states the model). The kernel assumes a unit reduced mass, so a random
[M] is followed by a change of reduced coordinates eta = C xi with C^T [M] C = I (`_coordinates`),
applied to every operator by its kind in the one table `rom.operators.OPERATOR_KINDS` (`apply`,
`_transform`; the kinds it knows: `TRANSFORMED_KINDS`): Kr -> C^T [K] C, Gr -> C^T Gr C, force and
row vectors v -> C^T v, point rows B -> B C, and the modal tensors of the polynomial forces
recomputed from the transformed rows. Also the mode families of a basis (`families`) and the
factor of the nominal reduced stiffness, kept per operator set (`_stiffness_factor`).
"""

from __future__ import annotations

import weakref
from dataclasses import replace
from types import SimpleNamespace
from typing import Any, Mapping

import numpy as np
import scipy.linalg as sl

from ..random_matrices import factor
from .operators import OPERATOR_KINDS, RIGID_MASS_PAIRS, ReducedOperators, RowBlock, modal_tensors

__all__ = ["AXIAL_CORRECTIONS", "GRAVITY_MODELS", "RandomMatrixError", "TRANSFORMED_KINDS", "apply", "families"]

AXIAL_CORRECTIONS = ("nominal", "off")
GRAVITY_MODELS = ("nominal", "random_mass")


class RandomMatrixError(ValueError):
    """Random reduced matrices that cannot be used (not positive-definite to working precision)."""


#: the factor of each nominal operator set's Kr, computed once: id(ops) -> (weak reference to ops, L)
_FACTORS: dict[int, tuple[weakref.ref, np.ndarray]] = {}


def _stiffness_factor(ops: ReducedOperators) -> np.ndarray:
    """The factor of the nominal reduced stiffness (deterministic, so kept per operator set: every
    realisation of a study draws from the same nominal ``ops``)."""
    hit = _FACTORS.get(id(ops))
    if hit is not None and hit[0]() is ops:
        return hit[1]
    L = factor(ops.Kr, "the nominal reduced stiffness matrix")
    L.setflags(write=False)
    for k in [k for k, (ref, _) in _FACTORS.items() if ref() is None]:
        del _FACTORS[k]
    _FACTORS[id(ops)] = (weakref.ref(ops), L)
    return L


def _solve_nominal(L: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Kr^+ v for Kr = L^T L (L upper triangular square, or rank-revealing rectangular)."""
    if L.shape[0] == L.shape[1]:
        return sl.solve_triangular(L, sl.solve_triangular(L, v, trans="T", lower=False), lower=False)
    return sl.lstsq(L, sl.lstsq(L.T, v)[0])[0]


def families(ops: ReducedOperators) -> dict[str, np.ndarray]:
    """Columns (modes) of the basis by family, read from the point rows they appear in.

    axial: the columns of the u' rows; torsional: theta_x at the nodes; bending_xy: v', v,
    theta_z; bending_xz: w', w, theta_y; other: the rest (none for the drillstring basis).
    """
    m = ops.m
    taken = np.zeros(m, dtype=bool)
    out: dict[str, np.ndarray] = {}
    groups = (("axial", (ops.gp_u,)), ("torsional", (ops.nd_tx,)), ("bending_xy", (ops.gp_v, ops.nd_v, ops.nd_tz)),
              ("bending_xz", (ops.gp_w, ops.nd_w, ops.nd_ty)))
    for name, blocks in groups:
        mask = np.zeros(m, dtype=bool)
        for b in blocks:
            mask[b.cols] = True
        mask &= ~taken
        out[name] = np.flatnonzero(mask)
        taken |= mask
    out["other"] = np.flatnonzero(~taken)
    return out


def _coordinates(M: np.ndarray, fam: Mapping[str, np.ndarray], lam_inv_axial: np.ndarray | None):
    """C (m, m) with C^T M C = I, block upper triangular in the family order; and the diagonal
    slaving of the axial block in xi (or None).

    Rows of eta of a family involve xi of that family and the later ones only; the axial
    block is last and rotated so that C_AA^-1 Lambda_A^-1 C_AA^-T is diagonal.
    """
    m = M.shape[0]
    try:
        cf = sl.cho_factor(M, lower=False)
    except sl.LinAlgError:
        raise RandomMatrixError("the random reduced mass matrix is not positive-definite to working precision "
                                "(Cholesky failed)") from None
    Ri = sl.solve_triangular(cf[0], np.eye(m), lower=False)  # M = R^T R, M^-1 = R^-1 R^-T
    H = Ri @ Ri.T
    order = [fam["other"], fam["torsional"], fam["bending_xy"], fam["bending_xz"], fam["axial"]]
    perm = np.concatenate(order).astype(np.int64)
    Hp = H[np.ix_(perm, perm)]
    try:
        Lr = sl.cholesky(Hp[::-1, ::-1], lower=True)
    except sl.LinAlgError:
        raise RandomMatrixError("the inverse of the random reduced mass matrix is not positive-definite to working "
                                "precision") from None
    Cp = np.ascontiguousarray(Lr[::-1, ::-1])  # upper triangular, Cp Cp^T = Hp
    ax = None
    nA = fam["axial"].size
    if lam_inv_axial is not None and lam_inv_axial.size:
        S0 = Cp[m - nA:, m - nA:]
        N = sl.solve_triangular(S0, np.diag(lam_inv_axial), lower=False)
        N = sl.solve_triangular(S0, N.T, lower=False)  # S0^-1 Lambda^-1 S0^-T
        E, Q = sl.eigh(0.5 * (N + N.T))
        if E.min() <= 0:
            raise RandomMatrixError("the axial slaving is not positive-definite in the random coordinates")
        Cp[:, m - nA:] = Cp[:, m - nA:] @ Q
        ax = E
    C = np.empty((m, m))
    C[np.ix_(perm, perm)] = Cp
    return C, ax


def _rows(block: RowBlock, C: np.ndarray, m: int) -> RowBlock:
    return RowBlock.from_rows(block.full(m) @ C, 1e-12)


def apply(ops: ReducedOperators, K: np.ndarray | None = None, M: np.ndarray | None = None,
          axial_correction: str = "nominal", gravity: str = "nominal") -> tuple[ReducedOperators, np.ndarray | None]:
    """The operators of ``ops`` (nominal) with the random reduced stiffness ``K`` and mass ``M``.

    K, M are in the nominal modal coordinates eta (None: nominal). Returns the new operators
    and C (eta = C xi, None when the mass is nominal: then xi = eta). RandomMatrixError when a
    matrix is not positive-definite to working precision. Every field transforms by its kind in
    `rom.operators.OPERATOR_KINDS` (`_transform`).
    """
    if axial_correction not in AXIAL_CORRECTIONS:
        raise ValueError(f"axial_correction = {axial_correction!r} unknown; choose one of {AXIAL_CORRECTIONS}")
    if gravity not in GRAVITY_MODELS:
        raise ValueError(f"gravity = {gravity!r} unknown; choose one of {GRAVITY_MODELS}")
    m = ops.m
    for name, A in (("stiffness", K), ("mass", M)):
        if A is not None:
            A = np.asarray(A, dtype=float)
            if A.shape != (m, m) or not np.all(np.isfinite(A)):
                raise RandomMatrixError(f"the random reduced {name} matrix must be a finite {m} x {m} matrix")
    x = SimpleNamespace(ops=ops, m=m, gravity=gravity)
    x.Kp = np.asarray(ops.Kr, dtype=float) if K is None else 0.5 * (np.asarray(K, float) + np.asarray(K, float).T)
    x.stiffness_covector = {k: np.asarray(getattr(ops, k), float) for k, kind in OPERATOR_KINDS.items()
                            if kind == "stiffness_covector"}
    if K is not None:
        # the reaction's elastic part is a functional of the reduced elastic force Kr eta
        Lk = _stiffness_factor(ops)
        x.stiffness_covector = {k: x.Kp @ _solve_nominal(Lk, v) for k, v in x.stiffness_covector.items()}
    x.lam_inv = np.asarray(ops.ax_lam_inv, float)
    if axial_correction == "off":
        x.lam_inv = np.zeros(0)
    if M is None:
        new = {k: _transform_nominal_mass(k, kind, x) for k, kind in OPERATOR_KINDS.items()}
        return replace(ops, **{k: v for k, v in new.items() if v is not None}), None
    x.Mp = 0.5 * (np.asarray(M, float) + np.asarray(M, float).T)
    x.fam = families(ops)  # its axial family is the columns of the u' rows, in their order
    x.C, x.ax = _coordinates(x.Mp, x.fam, x.lam_inv if x.lam_inv.size else None)
    new = {}
    for k, kind in OPERATOR_KINDS.items():  # the tensors last: they are built from the new rows
        if not kind.endswith("_tensor"):
            new[k] = _transform(k, kind, x)
    x.new = new
    for k, kind in OPERATOR_KINDS.items():
        if kind.endswith("_tensor"):
            new[k] = _transform(k, kind, x)
    return replace(ops, **{k: v for k, v in new.items() if v is not None}), x.C


_EMPTY3 = np.zeros((0, 0, 0))


def _f64(a):
    return np.ascontiguousarray(a, dtype=np.float64)


def _transform_nominal_mass(name: str, kind: str, x) -> Any:
    """The field `name` of kind `kind` under a random stiffness only (None: unchanged)."""
    if kind == "stiffness":
        return _f64(x.Kp)
    if kind == "stiffness_covector":
        return _f64(x.stiffness_covector[name])
    if kind == "axial_slaving":
        return _f64(x.lam_inv)
    if kind == "geometric_tensor" and not x.lam_inv.size:  # the geometric tensors belong to the correction
        return _EMPTY3
    return None


def _transform(name: str, kind: str, x) -> Any:
    """The field `name` of kind `kind` in the coordinates xi (eta = x.C xi) of the random mass x.Mp
    (None: unchanged)."""
    if kind not in TRANSFORMED_KINDS:
        raise ValueError(f"operator {name!r}: no transformation of kind {kind!r} under random reduced matrices")
    ops, C, Mp, m = x.ops, x.C, x.Mp, x.m
    if kind == "invariant":
        return None
    if kind == "stiffness":
        return _f64(0.5 * ((C.T @ x.Kp @ C) + (C.T @ x.Kp @ C).T))
    if kind == "gyroscopic":
        G = C.T @ np.asarray(getattr(ops, name), float) @ C
        return _f64(0.5 * (G - G.T))
    if kind == "rows":
        return _rows(getattr(ops, name), C, m)
    if kind == "axial_rows":  # the axial columns only, in the order of the slaving
        A = x.fam["axial"]
        full_u = getattr(ops, name).full(m) @ C
        if A.size and np.abs(np.delete(full_u, A, axis=1)).max(initial=0.0) > 0.0:
            raise RandomMatrixError("the change of coordinates mixed the axial rows with other families")
        return RowBlock(_f64(full_u[:, A]), A.astype(np.int64))
    if kind == "axial_slaving":
        return _f64(x.ax if x.ax is not None else np.zeros(0))
    if kind == "rigid_mass":
        row, lift = RIGID_MASS_PAIRS[name]
        D = Mp - np.eye(m)
        return float(getattr(ops, name) + np.asarray(getattr(ops, row), float) @ D @ np.asarray(getattr(ops, lift), float))
    f_g = np.asarray(ops.f_gravity, float)
    f_g_new = Mp @ f_g if x.gravity == "random_mass" else f_g
    if kind == "covector":
        v = np.asarray(getattr(ops, name), float)
    elif kind == "mass_covector":
        v = Mp @ np.asarray(getattr(ops, name), float)
    elif kind == "stiffness_covector":
        v = x.stiffness_covector[name]
    elif kind == "gravity":
        v = f_g_new
    elif kind in ("geometric_tensor", "gyroscopic_tensor"):
        n = x.new
        if getattr(x, "tensors", None) is None:  # the modal tensors of the polynomial forces (multilinear in the rows)
            x.tensors = modal_tensors(n["gp_u"], n["gp_v"], n["gp_w"], ops.gp_EAw, n["nd_tx"], n["nd_ty"], n["nd_tz"],
                                      ops.node_J)
        Tv, Tw, Gy = x.tensors
        if kind == "gyroscopic_tensor":
            return Gy if np.asarray(getattr(ops, name)).size else _EMPTY3
        has_geo = np.asarray(ops.geo_Tv).size > 0 and n["ax_lam_inv"].size > 0
        return (Tv if name == "geo_Tv" else Tw) if has_geo else _EMPTY3
    else:  # pragma: no cover (TRANSFORMED_KINDS lists every branch)
        raise AssertionError(kind)
    return _f64(C.T @ v)


#: the kinds `apply` transforms (every kind of OPERATOR_KINDS must be one)
TRANSFORMED_KINDS = ("invariant", "stiffness", "gyroscopic", "rows", "axial_rows", "axial_slaving", "rigid_mass",
                     "covector", "mass_covector", "stiffness_covector", "gravity", "geometric_tensor",
                     "gyroscopic_tensor")
