"""Model uncertainty of the drillstring ROM: random reduced matrices (nonparametric approach).

The reduced stiffness and mass matrices of a built model (`uqdrill.physics.rom.operators.ReducedOperators`)
become random matrices of the ensemble SG+ (`uqdrill.physics.random_matrices`): with the nominal
reduced matrices Kr = [L_K]^T [L_K] (diag omega^2) and Mr = I,

    [K] = [L_K]^T [G_K(delta_K)] [L_K],        [M] = [G_M(delta_M)].

What "the same model with random reduced matrices" means for every other operator the
kernel takes is fixed by one statement (docs/model-uncertainty.md): the random reduced
matrices are the restriction to the basis of rank-n modifications of the finite-element
operators,

    M~ = M + M Phi ([M] - I) Phi^T M,        K~ = K + K Phi Kr^-1 ([K] - Kr) Kr^-1 Phi^T K,

which leave the M- (K-) orthogonal complement of the basis untouched. Hence:

* the mass couplings of the lifted motion m_lu = Phi^T M e_u -> [M] m_lu, its rigid masses
  e^T M e -> e^T M e + m^T ([M] - I) m, and with them the damping of the lifted rigid motion
  (C = c M acts on the absolute velocity): c (V0 m_lu + Omega m_lt) -> [M] c (...);
* gravity, a load vector, stays nominal (`gravity="nominal"`, default: the reduced load vector
  of the nonparametric approach is deterministic), or follows the random mass
  (`gravity="random_mass"`: the weight Phi^T M~ g = [M] Phi^T M g of the mass operator M~);
* the rigid motions (axial translation, rotation: the lifted motion) have no stiffness and keep
  none (K e = 0 gives K~ e = 0); a basis with rigid modes gets a semi-definite [K] with the
  same null space (`uqdrill.physics.random_matrices.factor`);
* the reaction rows at x = 0 are read from the reduced forces: re_M -> [M] re_M,
  re_K -> [K] Kr^-1 re_K (so the static reaction to a load is the load, as in the nominal
  model), re_lift -> re_lift + re_M^T ([M] - I) m;
* the damping stays C = c M, now with the random mass (no separate damping dispersion: the
  kernel's damping is c times the mass); the gyroscopic matrix Gr, the lumped spin inertia
  and the point rows of the basis (its kinematics) stay nominal;
* ``germs="full"`` (default, Soize's approach as published): one germ per matrix, which
  couples every pair of modes, also across the mode families (axial, torsional, the two bending
  planes) that the straight-tube model keeps apart. Because an off-diagonal entry of [K] scales
  like delta / sqrt(n + 1) sqrt(lambda_j lambda_k), a soft bending mode (0.05 Hz) picks up a
  coupling to a stiff axial mode (12.7 Hz) of order delta / sqrt(n + 1) * 12.7 / 0.05 times its own
  stiffness: the eigenvalues move little, the mode shapes mix strongly. ``germs="families"``
  draws one independent germ per family (block-diagonal [G], blocks in the order of `families`):
  the families stay uncoupled and each frequency spreads like delta / sqrt(2 (n_f + 1));
* the static axial correction keeps the slaving of the dropped axial modes defined on the
  nominal axial family (`axial_correction="nominal"`, its energy is a function of the state
  only, so the energy balance holds), or drops it (`"off"`).

The kernel assumes a unit reduced mass, so a random [M] is followed by a change of reduced
coordinates eta = C xi with C^T [M] C = I, applied to every operator: Kr -> C^T [K] C,
Gr -> C^T Gr C, force and row vectors v -> C^T v, point rows B -> B C, and the modal tensors
of the polynomial forces recomputed from the transformed rows. C is block upper
triangular in the order (other, torsional, bending x-y, bending x-z, axial), so the axial rows
u' involve the axial coordinates only, and within the axial block it is rotated so that the
nominal slaving Lambda^-1 becomes diagonal again (the kernel's ``ax_lam_inv``). That change of
coordinates and the transformation of every operator block by its kind are
`uqdrill.physics.rom.transform` (its public names are re-exported here).
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field, replace
from typing import Any, Mapping

import numpy as np
import scipy.linalg as sl

from ..random_matrices import check_dispersion, factor, sample_germ
from .operators import ReducedOperators
# the change of coordinates and the transformation of every operator block by its kind
from .transform import (  # noqa: F401 (re-exported)
    AXIAL_CORRECTIONS, GRAVITY_MODELS, TRANSFORMED_KINDS, RandomMatrixError, _stiffness_factor, apply, families,
)

__all__ = [
    "MATRICES",
    "AXIAL_CORRECTIONS",
    "GRAVITY_MODELS",
    "OPTIONS",
    "DISPERSION_INPUTS",
    "ModelUncertainty",
    "RandomReducedMatrices",
    "RandomisedOperators",
    "RandomMatrixError",
    "families",
    "family_blocks",
    "GERM_STRUCTURES",
    "draw",
    "apply",
    "TRANSFORMED_KINDS",
    "randomise",
    "natural_frequencies",
    "tracked_frequencies",
]

#: the reduced matrices that can be random, in the order their germs are drawn
MATRICES = ("stiffness", "mass")
#: structure of the germs: one per matrix ("full") or one per mode family ("families")
GERM_STRUCTURES = ("full", "families")
#: the options of `ModelUncertainty` besides the dispersions
OPTIONS = ("axial_correction", "gravity", "germs")
#: study input names of dispersions declared as random variables -> matrix
DISPERSION_INPUTS = {f"dispersion_{k}": k for k in MATRICES}
_DAMPING_NOTE = ("the damping of this model is C = c M (ENOC 2014): it is random through the random mass "
                 "('mass'); an independent damping dispersion would need a full damping matrix in the kernel")




@dataclass(frozen=True)
class ModelUncertainty:
    """Dispersions of the random reduced matrices and how the ROM follows them.

    stiffness, mass: dispersion parameters delta_K, delta_M of the SG+ germs (0: nominal matrix).
    Each must lie in [0, sqrt((n+1)/(n+5))) for the n x n matrix; that bound is checked
    against the basis size by `check_sizes` (here: in [0, 1), the bound for n -> inf).
    axial_correction: "nominal" (default): the static axial correction keeps its nominal
    slaving of the dropped axial modes; "off": the geometric force without it.
    gravity: "nominal" (default): the reduced gravity load is deterministic; "random_mass":
    it is the weight of the random mass, [M] Phi^T f_g.
    germs: "full" (default): one SG+ germ per matrix, coupling every mode; "families": one
    independent germ per mode family (axial, torsional, bending x-y, bending x-z), so the
    random matrices keep the families uncoupled (the admissible range is then that of the
    smallest family).
    """

    stiffness: float = 0.0
    mass: float = 0.0
    axial_correction: str = "nominal"
    gravity: str = "nominal"
    germs: str = "full"

    def __post_init__(self):
        for k in MATRICES:
            v = getattr(self, k)
            if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)) or not math.isfinite(v):
                raise ValueError(f"model_uncertainty[{k!r}] = {v!r} must be a dispersion in [0, sqrt((n+1)/(n+5))) "
                                 "(n: the size of the reduced matrix; below 1 for any n)")
            if not 0.0 <= float(v) < 1.0:
                raise ValueError(f"model_uncertainty[{k!r}] = {v!r} is outside the admissible range "
                                 "[0, sqrt((n+1)/(n+5))) of the SG+ ensemble (below 1 for any n)")
            object.__setattr__(self, k, float(v))
        if self.axial_correction not in AXIAL_CORRECTIONS:
            raise ValueError(f"model_uncertainty['axial_correction'] = {self.axial_correction!r} unknown; "
                             f"choose one of {AXIAL_CORRECTIONS}")
        if self.gravity not in GRAVITY_MODELS:
            raise ValueError(f"model_uncertainty['gravity'] = {self.gravity!r} unknown; choose one of {GRAVITY_MODELS}")
        if self.germs not in GERM_STRUCTURES:
            raise ValueError(f"model_uncertainty['germs'] = {self.germs!r} unknown; choose one of {GERM_STRUCTURES}")

    @classmethod
    def from_mapping(cls, d: Mapping[str, Any] | "ModelUncertainty" | None) -> "ModelUncertainty":
        """From ``{"stiffness": 0.1, "mass": 0.05, "axial_correction": "nominal", "gravity": "nominal"}``;
        unknown keys are refused naming the allowed ones."""
        if d is None:
            return cls()
        if isinstance(d, ModelUncertainty):
            return d
        if not isinstance(d, Mapping):
            raise ValueError(f"model_uncertainty must be a dict of matrix name -> dispersion, got {type(d).__name__}")
        allowed = MATRICES + OPTIONS
        for k in d:
            if k == "damping":
                raise ValueError(f"model_uncertainty['damping']: {_DAMPING_NOTE}; allowed keys: {', '.join(allowed)}")
            if k not in allowed:
                import difflib

                close = difflib.get_close_matches(str(k), allowed, n=2)
                hint = f" (did you mean {', '.join(map(repr, close))}?)" if close else ""
                raise ValueError(f"model_uncertainty: unknown key {k!r}{hint}; allowed: {', '.join(allowed)} "
                                 "(the random reduced matrices and the options)")
        return cls(**dict(d))

    @property
    def active(self) -> bool:
        return any(getattr(self, k) > 0 for k in MATRICES)

    def dispersions(self) -> dict[str, float]:
        return {k: getattr(self, k) for k in MATRICES}

    def with_values(self, values: Mapping[str, float]) -> "ModelUncertainty":
        """A copy with some dispersions replaced (``{"stiffness": 0.12}``)."""
        return replace(self, **{k: float(v) for k, v in values.items()})

    def check_sizes(self, ops: ReducedOperators) -> dict[str, int]:
        """ValueError unless every dispersion is admissible for its matrix size; returns the sizes."""
        sizes = matrix_sizes(ops, self.germs)
        for k in MATRICES:
            check_dispersion(getattr(self, k), sizes[k], f"model_uncertainty[{k!r}]")
        return sizes

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        if d["germs"] == "full":  # the default is left out: studies declared before the option keep their hash
            del d["germs"]
        return d


def matrix_sizes(ops: ReducedOperators, germs: str = "full") -> dict[str, int]:
    """The germ size that bounds each dispersion: with ``germs="full"`` the rank of the nominal
    reduced stiffness (elastic part) and the basis size; with ``"families"`` the size of the
    smallest family block (`family_blocks`)."""
    if germs == "families":
        n = min(b.size for b in family_blocks(ops))
        return {"stiffness": n, "mass": n}
    return {"stiffness": _stiffness_factor(ops).shape[0], "mass": ops.m}


def family_blocks(ops: ReducedOperators) -> list[np.ndarray]:
    """The non-empty column sets of `families`, in its order: the blocks of ``germs="families"``."""
    return [c for c in families(ops).values() if c.size]




@dataclass
class RandomReducedMatrices:
    """One realisation of the random reduced matrices, in the nominal modal coordinates eta.

    stiffness, mass: [K], [M] (None: the nominal one); germ_*: the germs [G] they came from.
    """

    dispersions: dict[str, float]
    stiffness: np.ndarray | None = None
    mass: np.ndarray | None = None
    germ_stiffness: np.ndarray | None = None
    germ_mass: np.ndarray | None = None
    sizes: dict[str, int] = field(default_factory=dict)


def _child_streams(rng: np.random.Generator, k: int) -> list[np.random.Generator]:
    """k independent streams derived from ``rng`` (one draw of entropy each, in order)."""
    if not isinstance(rng, np.random.Generator):
        raise ValueError(f"model uncertainty needs rng = a numpy.random.Generator (the study passes the "
                         f"realisation's stream), got {type(rng).__name__}")
    ent = rng.integers(0, 2**63, size=(k, 4), dtype=np.int64)
    return [np.random.default_rng(np.random.SeedSequence([int(x) for x in row])) for row in ent]


def draw(ops: ReducedOperators, uncertainty: ModelUncertainty, rng: np.random.Generator) -> RandomReducedMatrices:
    """Draw [K] and [M] of one realisation from ``rng``.

    ``rng`` gives one child stream per matrix of `MATRICES`, always both and in that order, so
    the stiffness germ of a realisation does not depend on whether the mass is random.
    """
    sizes = uncertainty.check_sizes(ops)
    streams = _child_streams(rng, len(MATRICES))
    out = RandomReducedMatrices(dispersions=uncertainty.dispersions(), sizes=sizes)
    if uncertainty.germs == "families":
        return _draw_by_family(ops, uncertainty, streams, out)
    if uncertainty.stiffness > 0:
        L = _stiffness_factor(ops)
        G = sample_germ(L.shape[0], uncertainty.stiffness, streams[0])
        K = L.T @ G @ L
        out.germ_stiffness, out.stiffness = G, 0.5 * (K + K.T)
    if uncertainty.mass > 0:
        G = sample_germ(ops.m, uncertainty.mass, streams[1])
        out.germ_mass, out.mass = G, G  # nominal Mr = I: [M] = [G_M]
    return out


def _draw_by_family(ops: ReducedOperators, uncertainty: ModelUncertainty, streams, out: RandomReducedMatrices):
    """``germs="families"``: block-diagonal germs, one SG+ germ per family block, drawn in the
    order of `family_blocks` from the matrix's stream; entries between families stay nominal."""
    blocks = family_blocks(ops)
    if uncertainty.stiffness > 0:
        G = np.eye(ops.m)
        K = np.array(ops.Kr, dtype=float, copy=True)
        for cols in blocks:
            ix = np.ix_(cols, cols)
            L = factor(ops.Kr[ix], "a family block of the nominal reduced stiffness matrix")
            g = sample_germ(L.shape[0], uncertainty.stiffness, streams[0])
            if L.shape[0] != cols.size:  # a family with rigid modes: its germ acts on the range
                raise RandomMatrixError("germs='families' needs a positive-definite stiffness block per family")
            G[ix] = g
            K[ix] = L.T @ g @ L
        out.germ_stiffness, out.stiffness = G, 0.5 * (K + K.T)
    if uncertainty.mass > 0:
        G = np.eye(ops.m)
        for cols in blocks:
            G[np.ix_(cols, cols)] = sample_germ(cols.size, uncertainty.mass, streams[1])
        out.germ_mass, out.mass = G, G
    return out




@dataclass
class RandomisedOperators:
    """The operators of one realisation with its random matrices and coordinates."""

    ops: ReducedOperators
    matrices: RandomReducedMatrices
    C: np.ndarray | None  # eta = C xi (None: xi = eta)
    uncertainty: ModelUncertainty

    def describe(self) -> dict[str, Any]:
        """What a simulation records about its random matrices (JSON-ready)."""
        out: dict[str, Any] = {"approach": "nonparametric (Soize): random reduced matrices of the ensemble SG+",
                               **self.uncertainty.to_dict(), "matrix_size": dict(self.matrices.sizes),
                               "coordinates": "nominal modal" if self.C is None else
                               "xi with eta = C xi, C^T [M] C = I (modal_coordinates hold xi)"}
        for k in MATRICES:
            G = getattr(self.matrices, f"germ_{k}")
            if G is not None:
                n = G.shape[0]
                out[f"germ_{k}_frobenius_deviation"] = float(np.linalg.norm(G - np.eye(n)) / math.sqrt(n))
        return out

    def to_json(self) -> str:
        return json.dumps(self.describe())


def randomise(ops: ReducedOperators, uncertainty: ModelUncertainty | Mapping[str, Any],
              rng: np.random.Generator) -> RandomisedOperators:
    """Draw the random matrices of one realisation from ``rng`` and apply them to ``ops``.

    Runs with one BLAS thread (like the kernel), so the operators do not depend on the
    thread count of the machine or worker."""
    from threadpoolctl import threadpool_limits

    mu = ModelUncertainty.from_mapping(uncertainty)
    with threadpool_limits(limits=1):
        mats = draw(ops, mu, rng)
        new, C = apply(ops, mats.stiffness, mats.mass, mu.axial_correction, mu.gravity)
    return RandomisedOperators(new, mats, C, mu)


# --------------------------------------------------------------------------- natural frequencies
def natural_frequencies(K: np.ndarray, M: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Frequencies [Hz] (ascending) and M-orthonormal modes (columns) of K x = omega^2 M x."""
    lam, X = sl.eigh(K) if M is None else sl.eigh(K, M)
    return np.sqrt(np.clip(lam, 0.0, None)) / (2 * math.pi), X


def tracked_frequencies(ops: ReducedOperators, K: np.ndarray | None = None, M: np.ndarray | None = None) -> dict[str, float]:
    """First bending, axial and torsional natural frequencies [Hz] of the ROM with [K], [M].

    ``ops``: the nominal operators (their Kr is the nominal stiffness, Mr = I). first_bending:
    the lowest frequency whose mode lies mainly (modal assurance > 1/2) in the bending
    families; first_axial / first_torsional: the mode with the largest modal assurance with
    the nominal first axial / torsional mode, MAC_ik = (x_i^T [M] e_k)^2 / (e_k^T [M] e_k). The
    bending share of a mode x is sum_bending x_k^2 / sum_k x_k^2 (its nominal kinetic energy).
    """
    Kn = np.asarray(ops.Kr, float)
    Kp = Kn if K is None else K
    Mp = np.eye(ops.m) if M is None else M
    f, X = natural_frequencies(Kp, Mp)
    mac = (Mp @ X) ** 2 / np.diag(Mp)[:, None]  # (k, i): (e_k^T M x_i)^2 / M_kk, sums to 1 over i
    fam = families(ops)
    lam_n = np.diag(Kn)
    out = {}
    bend = np.concatenate([fam["bending_xy"], fam["bending_xz"]])
    share = (X[bend] ** 2).sum(axis=0) / (X**2).sum(axis=0)  # share of the nominal kinetic energy
    i = int(np.flatnonzero(share > 0.5)[0]) if np.any(share > 0.5) else int(np.argmax(share))
    out["first_bending"] = float(f[i])
    for name in ("axial", "torsional"):
        cols = fam[name]
        k = int(cols[np.argmin(lam_n[cols])])
        out[f"first_{name}"] = float(f[int(np.argmax(mac[k]))])
    return out
