"""Random matrices of the nonparametric probabilistic approach (Soize 2000, 2005): the ensemble SG+.

A nominal symmetric positive-(semi)definite matrix [A] = [L_A]^T [L_A] becomes the random
matrix

    [A] = [L_A]^T [G(delta)] [L_A],        [G] = [L]^T [L],

with [L] upper triangular (indices j, k = 1 .. n, n the rank of [A])::

    L_jk = delta / sqrt(n + 1) U_jk,                  U_jk ~ N(0, 1),            j < k
    L_jj = delta / sqrt(n + 1) sqrt(2 V_j),           V_j ~ Gamma((n + 1) / (2 delta^2) + (1 - j) / 2, 1)

all independent. Then [G] is symmetric positive-definite almost surely, E[G] = I, and the
dispersion parameter is delta^2 = E ||G - I||_F^2 / n. The admissible range is
0 <= delta < sqrt((n + 1) / (n + 5)) (Soize 2000), inside which the second moment of
||G^-1|| is finite.

The construction is the Bartlett decomposition of a Wishart matrix: [G] is Wishart with
nu = (n + 1) / delta^2 degrees of freedom and scale (delta^2 / (n + 1)) I
(:func:`wishart_parameters`). That gives the moments used by the checks
(:func:`germ_moments`): Var(G_jk) = delta^2 (1 + [j = k]) / (n + 1),
E[G^-1] = I / (1 - delta^2), and E ||G^-1||_F^2 in closed form (inverse-Wishart moments).

Everything draws from a ``numpy.random.Generator`` passed in; nothing uses global state.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

__all__ = [
    "admissible_dispersion",
    "check_dispersion",
    "sample_germ",
    "factor",
    "numerical_rank",
    "FACTOR_RTOL",
    "random_matrix",
    "wishart_parameters",
    "germ_moments",
    "measured_dispersion",
    "frequency_perturbation",
]


def admissible_dispersion(n: int) -> float:
    """The supremum sqrt((n + 1) / (n + 5)) of the admissible dispersions of an n x n germ."""
    n = _size(n)
    return math.sqrt((n + 1) / (n + 5))


def _size(n: Any) -> int:
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ValueError(f"matrix size n = {n!r} must be an integer >= 1")
    return int(n)


def check_dispersion(delta: Any, n: int, name: str = "delta") -> float:
    """``delta`` as a float, or ValueError naming ``name`` and the admissible range for size n."""
    n = _size(n)
    hi = admissible_dispersion(n)
    if isinstance(delta, bool) or not isinstance(delta, (int, float, np.integer, np.floating)) or not math.isfinite(delta):
        raise ValueError(f"{name} = {delta!r} must be a finite number in [0, {hi:.6g}) "
                         f"(the admissible range sqrt((n+1)/(n+5)) of the SG+ ensemble for n = {n})")
    delta = float(delta)
    if not 0.0 <= delta < hi:
        raise ValueError(f"{name} = {delta!r} is outside the admissible range [0, {hi:.6g}) = "
                         f"[0, sqrt((n+1)/(n+5))) of the SG+ ensemble for an n x n matrix with n = {n}")
    return delta


def sample_germ(n: int, delta: float, rng: np.random.Generator, size: int | None = None) -> np.ndarray:
    """One germ [G] (n, n), or ``size`` of them (size, n, n), of dispersion ``delta``.

    Draws, in this order, the n x n standard normals of [U] (row by row; only the strict
    upper triangle is used) and then the n gamma variables V_1 .. V_n, per germ. delta = 0
    gives the identity and draws nothing.
    """
    n = _size(n)
    delta = check_dispersion(delta, n)
    if size is not None and (isinstance(size, bool) or not isinstance(size, (int, np.integer)) or size < 1):
        raise ValueError(f"size = {size!r} must be None or an integer >= 1")
    shape = () if size is None else (int(size),)
    if delta == 0.0:
        return np.broadcast_to(np.eye(n), shape + (n, n)).copy()
    if not isinstance(rng, np.random.Generator):
        raise ValueError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
    s = delta / math.sqrt(n + 1)
    j = np.arange(1, n + 1)
    shapes = (n + 1) / (2 * delta**2) + (1 - j) / 2.0
    m = 1 if size is None else int(size)
    L = np.empty((m, n, n))
    diag = (j - 1, j - 1)
    for k in range(m):
        u = rng.standard_normal((n, n))
        v = rng.standard_gamma(shapes)
        Lk = np.triu(u, 1)
        Lk[diag] = np.sqrt(2.0 * v)
        L[k] = Lk
    L *= s
    G = np.matmul(np.swapaxes(L, 1, 2), L)  # L^T L
    G = 0.5 * (G + np.swapaxes(G, 1, 2))
    return G[0] if size is None else G


#: Default relative tolerance of `factor`: an eigenvalue at or below ``rtol`` times the largest
#: is a zero of the matrix (its null space, e.g. a rigid-body mode of a stiffness).
FACTOR_RTOL = 1e-10
#: Eigenvalues within this factor of the tolerance (``rtol / AMBIGUITY`` .. ``rtol * AMBIGUITY``
#: times the largest) make the rank ambiguous: `factor` refuses such a matrix rather than let
#: rounding decide its rank.
FACTOR_AMBIGUITY = 10.0


def numerical_rank(A: np.ndarray, name: str = "matrix", rtol: float = FACTOR_RTOL) -> tuple[int, np.ndarray, np.ndarray]:
    """(rank, eigenvalues, eigenvectors) of a symmetric positive-(semi)definite [A], the rank decided
    from the eigenvalues: those above ``rtol`` times the largest count.

    The decision never depends on rounding: an eigenvalue within a factor `FACTOR_AMBIGUITY`
    of the threshold is refused (ValueError naming the matrix, the eigenvalue and the
    tolerance), so every eigenvalue counted as zero is at least ten times below the threshold
    and every one counted as positive ten times above it, far beyond the rounding of an
    eigensolver (about n eps times the largest eigenvalue, 1e-14 for n = 57). ValueError for a
    matrix that is not square, finite and symmetric, or that has an eigenvalue below
    ``-rtol * FACTOR_AMBIGUITY`` times the largest (not semi-definite); eigenvalues of either
    sign within the tolerance band are the rounding of zeros.
    """
    import scipy.linalg as sl

    A = np.asarray(A, dtype=float)
    if A.ndim != 2 or A.shape[0] != A.shape[1] or A.shape[0] == 0:
        raise ValueError(f"{name} must be a non-empty square matrix, got shape {A.shape}")
    if not (isinstance(rtol, (int, float)) and 0.0 < rtol < 1e-2):
        raise ValueError(f"rtol = {rtol!r} must be a number in (0, 0.01)")
    scale = float(np.abs(A).max())
    if not np.isfinite(scale) or scale == 0.0:
        raise ValueError(f"{name} must be finite and non-zero")
    if np.abs(A - A.T).max() > 1e-10 * scale:
        raise ValueError(f"{name} is not symmetric (largest asymmetry {np.abs(A - A.T).max():.3g})")
    lam, V = sl.eigh(0.5 * (A + A.T))
    top = float(lam.max())
    if top <= 0.0 or lam.min() <= -rtol * FACTOR_AMBIGUITY * top:
        raise ValueError(f"{name} is not positive semi-definite (eigenvalue {lam.min():.6g}, largest {top:.6g})")
    ratio = lam / top
    grey = (np.abs(ratio) > rtol / FACTOR_AMBIGUITY) & (np.abs(ratio) < rtol * FACTOR_AMBIGUITY)
    if grey.any():
        raise ValueError(f"the rank of {name} is ambiguous: eigenvalue {lam[grey][0]:.6g} is "
                         f"{ratio[grey][0]:.3g} times the largest, within a factor {FACTOR_AMBIGUITY:g} of the "
                         f"tolerance rtol = {rtol:g} that separates zero eigenvalues from positive ones; "
                         "pass an rtol that the spectrum clears")
    return int(np.count_nonzero(ratio > rtol)), lam, V


def factor(A: np.ndarray, name: str = "matrix", rtol: float = FACTOR_RTOL) -> np.ndarray:
    """[L_A] (r, n) with [A] = [L_A]^T [L_A] for a symmetric positive-(semi)definite [A].

    The rank r is decided first, from the eigenvalues (`numerical_rank`: those above ``rtol``
    times the largest, with an ambiguous spectrum refused), never by whether a Cholesky
    factorisation happens to succeed on this machine's rounding. Full rank (r = n): the upper
    Cholesky factor. Rank below n (e.g. a stiffness matrix with rigid-body modes):
    Lambda_e^(1/2) V_e^T from the eigenvectors of the r positive eigenvalues, so the random
    matrix keeps the null space of [A] (rigid-body modes stay without stiffness).
    """
    import scipy.linalg as sl

    r, lam, V = numerical_rank(A, name, rtol)
    A = np.asarray(A, dtype=float)
    if r == A.shape[0]:
        try:
            return sl.cholesky(0.5 * (A + A.T), lower=False)
        except sl.LinAlgError:  # positive-definite by its spectrum but too ill-conditioned for Cholesky
            pass
    keep = lam / float(lam.max()) > rtol
    return np.sqrt(lam[keep])[:, None] * V[:, keep].T


def random_matrix(A: np.ndarray, delta: float, rng: np.random.Generator, L: np.ndarray | None = None,
                  name: str = "matrix") -> np.ndarray:
    """One realisation [L_A]^T [G] [L_A] of the random matrix of nominal [A] (delta = 0: [A] itself)."""
    L = factor(A, name) if L is None else np.asarray(L, dtype=float)
    G = sample_germ(L.shape[0], check_dispersion(delta, L.shape[0], f"dispersion of {name}"), rng)
    out = L.T @ G @ L
    return 0.5 * (out + out.T)


def wishart_parameters(n: int, delta: float) -> tuple[float, float]:
    """(nu, s2): [G] is Wishart with nu = (n + 1) / delta^2 degrees of freedom and scale s2 I,
    s2 = delta^2 / (n + 1) (delta > 0)."""
    n = _size(n)
    delta = check_dispersion(delta, n)
    if delta == 0.0:
        raise ValueError("delta = 0: [G] = I is deterministic, not Wishart")
    return (n + 1) / delta**2, delta**2 / (n + 1)


def germ_moments(n: int, delta: float) -> dict[str, float]:
    """Closed-form moments of the germ of size n and dispersion delta (Wishart/inverse-Wishart).

    ``var_diagonal``, ``var_off_diagonal``: Var(G_jj), Var(G_jk); ``inverse_mean``: the
    factor c of E[G^-1] = c I (1 / (1 - delta^2)); ``inverse_frobenius_mean``:
    E ||G^-1||_F^2, finite for nu > n + 3, i.e. in the admissible range.
    """
    nu, s2 = wishart_parameters(n, delta)
    a = nu - n  # inverse-Wishart moments of W^-1, W ~ Wishart(I, nu), in terms of a = nu - p
    mean_inv = 1.0 / (a - 1.0)
    var_inv_diag = 2.0 / ((a - 1.0) ** 2 * (a - 3.0))
    var_inv_off = 1.0 / (a * (a - 1.0) * (a - 3.0))
    e2 = n * (mean_inv**2 + var_inv_diag) + n * (n - 1) * var_inv_off  # E ||W^-1||_F^2
    return {
        "n": float(n),
        "delta": float(delta),
        "wishart_dof": nu,
        "var_diagonal": 2.0 * delta**2 / (n + 1),
        "var_off_diagonal": delta**2 / (n + 1),
        "inverse_mean": mean_inv / s2,
        "inverse_frobenius_mean": e2 / s2**2,
    }


def measured_dispersion(G: np.ndarray) -> float:
    """Sample estimate sqrt(mean ||G - I||_F^2 / n) of delta from germs G (m, n, n)."""
    G = np.asarray(G, dtype=float)
    if G.ndim == 2:
        G = G[None]
    n = G.shape[-1]
    d = G - np.eye(n)
    return float(np.sqrt(np.mean(np.einsum("kij,kij->k", d, d)) / n))


def frequency_perturbation(lam: np.ndarray, k: int, delta: float, pair: Any = None) -> tuple[float, float | None]:
    """Mean ratio E[omega_k] / omega_k and CoV of a natural frequency of Lambda^(1/2) [G] Lambda^(1/2).

    Second-order perturbation theory in the germ fluctuation E = G - I, E[E_jk^2] = s2 (1 + [j = k]),
    s2 = delta^2 / (n + 1), for the eigenvalues ``lam`` (the nominal diagonal stiffness, unit mass):

    * non-degenerate mode k: lambda_k(K) = lambda_k (1 + E_kk + sum_j E_kj^2 lambda_j / (lambda_k - lambda_j)),
      so E[omega_k] / omega_k = 1 + s2 (S / 2 - 1/4) and CoV = sqrt(s2 / 2),
      S = sum_{j != k} lambda_j / (lambda_k - lambda_j);
    * the lowest of a degenerate pair ``pair`` (k in it): the lowest eigenvalue of the 2 x 2 block,
      1 + (E11 + E22)/2 - sqrt(((E11 - E22)/2)^2 + E12^2) + s2 S', whose mean is a Rayleigh mean:
      E[omega_min] / omega = 1 - sqrt(s2 pi / 2) / 2 + s2 S' / 2 - 3 s2 / 8 (S' over the other
      modes); CoV None (not a closed form here).
    """
    lam = np.asarray(lam, dtype=float)
    n = lam.size
    s2 = check_dispersion(delta, n) ** 2 / (n + 1)
    skip = {int(k)} | ({int(j) for j in pair} if pair is not None else set())
    others = np.array([j for j in range(n) if j not in skip], dtype=int)
    S = float(np.sum(lam[others] / (lam[k] - lam[others]))) if others.size else 0.0
    if pair is None:
        return 1.0 + s2 * (S / 2 - 0.25), math.sqrt(s2 / 2)
    return 1.0 - 0.5 * math.sqrt(s2 * math.pi / 2) + 0.5 * s2 * S - 3.0 * s2 / 8, None
