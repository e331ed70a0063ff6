"""Two-node, 12-DOF Timoshenko beam element (shear-interdependent shape functions).

Degrees of freedom per node, in this order: u, v, w, theta_x, theta_y, theta_z.
Element DOF vector: [node a (0..5), node b (6..11)].

Kinematics (ENOC 2014 Eq. 1): u_x = u - y theta_z + z theta_y, so in the x-y plane
theta_z ~ v' and in the x-z plane theta_y ~ -w' (Euler-Bernoulli limit). The shear
strains are gamma_xy = v' - theta_z and gamma_xz = w' + theta_y.

Bending uses the interdependent interpolation element (IIE) of Friedman & Kosmatka
(1993): cubic v, quadratic theta, derived from the homogeneous Timoshenko equations;
shear strain is constant on the element, so there is no shear locking, and the functions
reduce to the Hermite cubics when phi = 12 EI / (kappa G A h^2) -> 0. Axial and
torsional fields are linear.

Everything is integrated by Gauss-Legendre quadrature; the same interpolation matrices
are used by the nonlinear (geometric) force, so the linear matrices here are exactly the
tangent of that force at the reference configuration.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# field indices in the interpolation matrices
U, V, W, TX, TY, TZ = range(6)

# element DOF indices of the two bending planes: (v-like, theta-like) at nodes a and b
XY_DOFS = np.array([1, 5, 7, 11])  # v1, theta_z1, v2, theta_z2 (theta_z = +v')
XZ_DOFS = np.array([2, 4, 8, 10])  # w1, theta_y1, w2, theta_y2 (theta_y = -w')
XZ_SIGN = np.array([1.0, -1.0, 1.0, -1.0])


@dataclass(frozen=True)
class SectionProperties:
    """What the element needs from the parameters (SI units)."""

    rho: float
    E: float
    G: float
    A: float
    I: float
    I_p: float
    kappa: float

    @classmethod
    def from_parameters(cls, p) -> "SectionProperties":
        return cls(p.rho, p.E, p.G, p.area, p.inertia, p.polar_inertia, p.shear_factor)

    def shear_parameter(self, h: float) -> float:
        """phi = 12 EI / (kappa G A h^2)."""
        return 12.0 * self.E * self.I / (self.kappa * self.G * self.A * h * h)


def iie_functions(xi: np.ndarray, h: float, phi: float):
    """IIE shape functions of one bending plane, convention theta = +v'.

    Returns (Nv, dNv, Nt, dNt), each of shape (len(xi), 4), for the DOFs
    (v_a, theta_a, v_b, theta_b); derivatives are with respect to x = xi h.
    """
    xi = np.asarray(xi, dtype=float)[:, None]
    d = 1.0 / (1.0 + phi)
    x2, x3 = xi * xi, xi * xi * xi
    Nv = d * np.hstack(
        [
            2 * x3 - 3 * x2 - phi * xi + 1 + phi,
            h * (x3 - (2 + phi / 2) * x2 + (1 + phi / 2) * xi),
            -(2 * x3 - 3 * x2 - phi * xi),
            h * (x3 - (1 - phi / 2) * x2 - (phi / 2) * xi),
        ]
    )
    dNv = d / h * np.hstack(
        [
            6 * x2 - 6 * xi - phi,
            h * (3 * x2 - (4 + phi) * xi + (1 + phi / 2)),
            -(6 * x2 - 6 * xi - phi),
            h * (3 * x2 - (2 - phi) * xi - phi / 2),
        ]
    )
    Nt = d * np.hstack(
        [
            6.0 / h * (x2 - xi),
            3 * x2 - (4 + phi) * xi + 1 + phi,
            -6.0 / h * (x2 - xi),
            3 * x2 - (2 - phi) * xi,
        ]
    )
    dNt = d / h * np.hstack(
        [
            6.0 / h * (2 * xi - 1),
            6 * xi - (4 + phi),
            -6.0 / h * (2 * xi - 1),
            6 * xi - (2 - phi),
        ]
    )
    return Nv, dNv, Nt, dNt


def interpolation(xi: np.ndarray, h: float, phi: float):
    """Field interpolation at points xi in [0, 1].

    Returns (N, dN), arrays of shape (n_points, 6, 12): N[q, f, :] gives field f
    (u, v, w, theta_x, theta_y, theta_z) at point q from the 12 element DOFs, dN its
    x-derivative.
    """
    xi = np.asarray(xi, dtype=float)
    nq = xi.size
    N = np.zeros((nq, 6, 12))
    dN = np.zeros((nq, 6, 12))
    lin = np.stack([1.0 - xi, xi], axis=1)
    dlin = np.tile(np.array([-1.0 / h, 1.0 / h]), (nq, 1))
    for f in (U, TX):
        N[:, f, [f, 6 + f]] = lin
        dN[:, f, [f, 6 + f]] = dlin
    Nv, dNv, Nt, dNt = iie_functions(xi, h, phi)
    # x-y plane: v and theta_z = v'
    N[:, V, XY_DOFS] = Nv
    dN[:, V, XY_DOFS] = dNv
    N[:, TZ, XY_DOFS] = Nt
    dN[:, TZ, XY_DOFS] = dNt
    # x-z plane: w and theta_y = -w'. With t = -theta_y the plane is identical to x-y.
    N[:, W, XZ_DOFS] = Nv * XZ_SIGN
    dN[:, W, XZ_DOFS] = dNv * XZ_SIGN
    N[:, TY, XZ_DOFS] = -Nt * XZ_SIGN
    dN[:, TY, XZ_DOFS] = -dNt * XZ_SIGN
    return N, dN


def gauss_points(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Gauss-Legendre points and weights on [0, 1]."""
    x, w = np.polynomial.legendre.leggauss(n)
    return 0.5 * (x + 1.0), 0.5 * w


def element_matrices(h: float, sec: SectionProperties, n_gauss: int = 4):
    """Consistent mass, stiffness and gyroscopic matrices of one element (12 x 12).

    * Mass: translational rho A (u, v, w), rotatory rho I (theta_y, theta_z) and
      rho I_p (theta_x).
    * Stiffness: EA u'^2 + G I_p theta_x'^2 + EI (theta_y'^2 + theta_z'^2)
      + kappa G A (gamma_xy^2 + gamma_xz^2).
    * Gyroscopic (per unit spin speed): G such that the gyroscopic force on the
      left-hand side is Omega G q_dot; rows theta_y: +rho I_p theta_z_dot,
      theta_z: -rho I_p theta_y_dot (skew-symmetric).

    Four Gauss points integrate all of these exactly (polynomials of degree <= 6).
    """
    phi = sec.shear_parameter(h)
    xi, wq = gauss_points(n_gauss)
    N, dN = interpolation(xi, h, phi)
    wq = wq * h
    mass_density = np.array([sec.rho * sec.A] * 3 + [sec.rho * sec.I_p, sec.rho * sec.I, sec.rho * sec.I])
    Me = np.einsum("q,qfi,f,qfj->ij", wq, N, mass_density, N)
    # strain-displacement rows
    eps = dN[:, U, :]
    kx, ky, kz = dN[:, TX, :], dN[:, TY, :], dN[:, TZ, :]
    gxy = dN[:, V, :] - N[:, TZ, :]
    gxz = dN[:, W, :] + N[:, TY, :]
    kGA = sec.kappa * sec.G * sec.A
    Ke = (
        np.einsum("q,qi,qj->ij", wq * sec.E * sec.A, eps, eps)
        + np.einsum("q,qi,qj->ij", wq * sec.G * sec.I_p, kx, kx)
        + np.einsum("q,qi,qj->ij", wq * sec.E * sec.I, ky, ky)
        + np.einsum("q,qi,qj->ij", wq * sec.E * sec.I, kz, kz)
        + np.einsum("q,qi,qj->ij", wq * kGA, gxy, gxy)
        + np.einsum("q,qi,qj->ij", wq * kGA, gxz, gxz)
    )
    rIp = sec.rho * sec.I_p
    Ge = np.einsum("q,qi,qj->ij", wq * rIp, N[:, TY, :], N[:, TZ, :])
    Ge = Ge - Ge.T
    return 0.5 * (Me + Me.T), 0.5 * (Ke + Ke.T), Ge


def element_gravity(h: float, sec: SectionProperties, g_yz: tuple[float, float], n_gauss: int = 4) -> np.ndarray:
    """Consistent nodal load of the distributed weight rho A (g_y, g_z)."""
    phi = sec.shear_parameter(h)
    xi, wq = gauss_points(n_gauss)
    N, _ = interpolation(xi, h, phi)
    q = sec.rho * sec.A * h * wq
    return g_yz[0] * q @ N[:, V, :] + g_yz[1] * q @ N[:, W, :]
