"""Geometric stiffness, gyroscopic whirl, solver agreement, reduced vs full model, kernel vs twin."""

import math

import numpy as np
import pytest
import scipy.linalg

from uqdrill import Parameters
from uqdrill.fe import assemble, dof
from uqdrill.integrate import newmark as nk
from uqdrill.integrate.solver import SimulationError, SolverSettings, integrate, kernel_operators
from uqdrill.rom import Bands, reduced_basis
from uqdrill.rom.operators import build_operators
from uqdrill.simulation import simulate

from dyn_helpers import model

PINNED_PINNED = [(0, "u"), (0, "theta_x"), (0, "v"), (0, "w"), (-1, "v"), (-1, "w")]


@pytest.fixture(scope="module")
def preloaded():
    """Pinned-pinned string with every axial mode, so a uniform strain is represented exactly."""
    p = Parameters.preset("consistent", g=0.0)
    fe = assemble(p, 40)
    rb = reduced_basis(fe, Bands(bending_hz=20.0, axial_hz=1e9, torsional_hz=1.0), bc=PINNED_PINNED)
    ops = build_operators(rb, p)
    return p, fe, rb, ops


def _state_with_uniform_strain(fe, rb, strain):
    q = np.zeros(fe.n_dof)
    q[dof(np.arange(fe.n_nodes), "u")] = strain * fe.x
    return rb.Phi.T @ (fe.M @ q)


def _bending_frequencies(rb, ops, eta, plane="xz"):
    KG = np.zeros((ops.m, ops.m))
    nk.geometric_tangent(eta, kernel_operators(ops, Parameters()), KG)
    idx = [i for i, m in enumerate(rb.modes) if m.kind == "bending" and m.plane == plane]
    lam = scipy.linalg.eigvalsh((rb.Kr + KG)[np.ix_(idx, idx)])
    return lam


def test_axial_preload_lowers_pinned_pinned_frequencies(preloaded):
    p, fe, rb, ops = preloaded
    P1 = math.pi**2 * p.E * p.inertia / p.L**2
    P = 0.5 * P1
    eta = _state_with_uniform_strain(fe, rb, -P / (p.E * p.area))
    lam0 = _bending_frequencies(rb, ops, np.zeros(ops.m))
    lam = _bending_frequencies(rb, ops, eta)
    f0 = np.sqrt(lam0[:4]) / (2 * np.pi)
    f = np.sqrt(lam[:4]) / (2 * np.pi)
    n = np.arange(1, 5)
    np.testing.assert_allclose(f, f0 * np.sqrt(1 - P / (n**2 * P1)), rtol=5e-3)


def test_buckling_at_the_euler_load(preloaded):
    p, fe, rb, ops = preloaded
    P1 = math.pi**2 * p.E * p.inertia / p.L**2
    for factor, stable in ((0.98, True), (1.02, False)):
        eta = _state_with_uniform_strain(fe, rb, -factor * P1 / (p.E * p.area))
        assert (_bending_frequencies(rb, ops, eta)[0] > 0) == stable


def _check_force_and_tangent(ops, eta, rng):
    kops = kernel_operators(ops, Parameters())
    KG = np.zeros((ops.m, ops.m))
    nk.geometric_tangent(eta, kops, KG)
    dq = rng.normal(size=ops.m) * 1e-6
    F1, F2, q = np.zeros(ops.m), np.zeros(ops.m), np.zeros(kops.gp_u_cols.size)
    e1 = nk.geometric_force(eta + dq, kops, F1, q)
    e2 = nk.geometric_force(eta - dq, kops, F2, q)
    np.testing.assert_allclose(-(F1 - F2) / 2, KG @ dq, rtol=1e-6, atol=1e-9 * np.abs(KG @ dq).max())
    np.testing.assert_allclose(KG, KG.T, atol=1e-9 * np.abs(KG).max())
    # the force is minus the gradient of the returned energy
    F0 = np.zeros(ops.m)
    nk.geometric_force(eta, kops, F0, q)
    assert e1 - e2 == pytest.approx(-2 * F0 @ dq, rel=1e-6)


def test_geometric_force_matches_its_tangent(preloaded):
    p, fe, rb, ops = preloaded
    rng = np.random.default_rng(3)
    _check_force_and_tangent(ops, rng.normal(size=ops.m) * 0.05, rng)


def test_statically_corrected_geometric_force_matches_its_tangent():
    # the paper's bands: 8 axial modes + the static correction vector, slaved dropped axial modes
    p = Parameters.preset("enoc2014")
    rb, ops = model(p, 30, Bands(static_correction=True))
    assert ops.ax_lam_inv.size == 8 + 1
    rng = np.random.default_rng(5)
    _check_force_and_tangent(ops, rng.normal(size=ops.m) * 0.05, rng)


def timoshenko_whirl(p, L, spin):
    """Backward and forward whirl of the first mode of a pinned-pinned spinning Timoshenko shaft [rad/s].

    (kGA k^2 - rho A w^2)(EI k^2 + kGA - rho I w^2 -+ rho I_p spin w) - (kGA k)^2 = 0
    """
    k = math.pi / L
    A, I, Ip, kGA = p.area, p.inertia, p.polar_inertia, p.shear_factor * p.G * p.area
    out = []
    for s in (+1.0, -1.0):
        # expand into a quartic in w
        a = np.poly1d([-p.rho * A, 0.0, kGA * k * k])
        b = np.poly1d([-p.rho * I, s * p.rho * Ip * spin, p.E * I * k * k + kGA])
        roots = (a * b - (kGA * k) ** 2).roots
        roots = np.real(roots[(np.abs(np.imag(roots)) < 1e-6 * np.abs(roots)) & (np.real(roots) > 0)])
        out.append(roots.min())
    return sorted(out)


def test_gyroscopic_whirl_splitting_matches_campbell_diagram():
    # short, stubby rotor spun fast: forward and backward whirl split visibly
    p = Parameters.preset("consistent", L=2.0)
    fe = assemble(p, 24)
    rb = reduced_basis(fe, Bands(bending_hz=5e3, axial_hz=1.0, torsional_hz=1.0), bc=PINNED_PINNED)
    idx = [i for i, m in enumerate(rb.modes) if m.kind == "bending"]
    K = rb.Kr[np.ix_(idx, idx)]
    G = rb.Gr[np.ix_(idx, idx)]
    n = len(idx)
    for spin in (0.0, 1500.0, 3000.0):
        A = np.block([[np.zeros((n, n)), np.eye(n)], [-K, -spin * G]])
        w = np.sort(np.abs(np.imag(np.linalg.eigvals(A))))
        w = w[w > 1e-6][::2][:2]  # pairs of +-i w; first two whirl frequencies
        exact = timoshenko_whirl(p, p.L, spin)
        np.testing.assert_allclose(w, exact, rtol=5e-3)
    assert exact[1] / exact[0] > 1.01  # the splitting is real at 3000 rad/s


def run_both(p, n_el, t_end, settings, bands=None):
    rb, ops = model(p, n_el, bands)
    t = np.arange(0, t_end + 1e-12, 1e-3)
    a = integrate(ops, p, settings, t_end, t, kernel="numba")
    b = integrate(ops, p, settings, t_end, t, kernel="numpy")
    return ops, a, b


@pytest.mark.parametrize(
    "solver, static",
    [
        (dict(geometric_tangent_every=3), True),
        (dict(wall_scheme="trapezoidal", refine_release=True), False),
        (dict(method="fixed_point", dt=1e-3), False),
        (dict(onset_lookahead="on"), True),
        (dict(onset_lookahead="off"), True),
        (dict(newton_damping=False), True),
    ],
)
def test_numba_kernel_matches_numpy_twin_with_shocks(solver, static):
    p = Parameters.preset("enoc2014", mu_fs=0.001)
    ops, a, b = run_both(p, 20, 0.12, SolverSettings(t_startup=0.01, **solver), Bands(static_correction=static))
    assert a.entries_per_node.sum() > 0 and a.episode_time.size > 0  # the run hits the wall
    assert np.count_nonzero(ops.Kr - np.diag(np.diag(ops.Kr))) == 0  # the kernel's product by the diagonal of Kr
    assert a.stats["steps"] == b.stats["steps"] and a.stats["iterations"] == b.stats["iterations"]
    for k in ("rejected_steps", "rejected_for_contact", "rejected_for_release", "geometric_tangents", "min_step",
              "lookahead_fired", "lookahead_false", "lookahead_missed", "damped_iterations"):
        assert a.stats[k] == b.stats[k], k  # the step control is one code (integrate/control.py)
    if "method" not in solver:  # the Newton damping fires in this run (by default), or never when off
        assert (a.stats["damped_iterations"] > 0) == solver.get("newton_damping", True)
    if solver.get("onset_lookahead") == "on":  # the look-ahead takes the contact steps of this run
        assert a.stats["lookahead_fired"] > 0 and a.stats["rejected_for_contact"] < a.stats["lookahead_fired"]
    if solver.get("onset_lookahead") == "off":  # every onset found on the solved step and redone
        assert a.stats["lookahead_fired"] == 0 and a.stats["rejected_for_contact"] > 0
    np.testing.assert_allclose(a.eta, b.eta, atol=1e-9 * np.abs(a.eta).max())
    np.testing.assert_allclose(a.energy, b.energy, atol=1e-9 * np.abs(a.energy).max())
    np.testing.assert_array_equal(a.entries_per_node, b.entries_per_node)
    np.testing.assert_array_equal(a.episode_node, b.episode_node)
    np.testing.assert_allclose(a.episode_time, b.episode_time, rtol=1e-9)
    np.testing.assert_allclose(a.episode_speed, b.episode_speed, rtol=1e-6)
    assert a.energy_error == pytest.approx(b.energy_error, rel=1e-6, abs=1e-9)


def test_the_twins_dense_update_matches_the_kernels_woodbury_update(monkeypatch):
    """The twin inverting A + U S U^T (its branch for more than WOODBURY_NODES nodes in contact, forced here
    for every update) follows the kernel's Woodbury update step for step: the two are one solve."""
    from uqdrill.physics.integrate import reference

    monkeypatch.setattr(reference, "WOODBURY_NODES", -1)
    p = Parameters.preset("enoc2014", mu_fs=0.001)
    ops, a, b = run_both(p, 20, 0.12, SolverSettings(t_startup=0.01), Bands(static_correction=True))
    assert a.entries_per_node.sum() > 0  # contact tangents in the updates
    assert a.stats["steps"] == b.stats["steps"] and a.stats["iterations"] == b.stats["iterations"]
    np.testing.assert_allclose(a.eta, b.eta, atol=1e-9 * np.abs(a.eta).max())


def test_the_parameters_of_the_motion_enter_the_kernel_once():
    """No reduced operator holds a parameter of the motion or of the forces: the operators of two
    parameter sets that share the structure are equal, and the kernel's operators differ only in
    their parameter fields (contract.PARAMETER_OPERATORS), from which the kernel forms the constant
    load itself (rom.operators.lifted_load)."""
    import dataclasses

    from uqdrill.physics.integrate import contract as kc

    p = Parameters.preset("enoc2014")
    q = p.replace(omega=1.3 * p.omega, v0=2.0 * p.v0, c=3.0 * p.c, mu_fs=0.5 * p.mu_fs, k_fs1=2.0 * p.k_fs1,
                  gamma_br=1.5 * p.gamma_br)
    rb, a = model(p, 12)
    b = build_operators(rb, q)
    for f in dataclasses.fields(a):
        x, y = getattr(a, f.name), getattr(b, f.name)
        for part in ("mat", "cols") if hasattr(x, "mat") else (None,):
            np.testing.assert_array_equal(getattr(x, part) if part else x, getattr(y, part) if part else y,
                                          err_msg=f.name)
    ka, kb = kernel_operators(a, p), kernel_operators(b, q)
    differ = {n for n in kc.Operators._fields if not np.array_equal(getattr(ka, n), getattr(kb, n))}
    assert differ == {"omega", "v0", "c", "mufs", "k1", "gbr"}
    assert kb.omega == q.omega and kb.v0 == q.v0 and kb.c == q.c


def test_fixed_point_and_newton_agree_where_both_converge():
    # mild bit (below buckling) and no wall: the fixed point converges at the nominal step
    p = Parameters.preset("enoc2014", g=0.0, R_bh=0.5, gamma_br=2e3)
    t = np.arange(0, 0.5 + 1e-12, 1e-3)
    rb, ops = model(p, 16)
    s = dict(dt=1e-3, dt_contact=1e-3, tol=1e-11, max_iter=200)
    a = integrate(ops, p, SolverSettings(method="newton", **s), t[-1], t)
    b = integrate(ops, p, SolverSettings(method="fixed_point", **s), t[-1], t)
    assert b.stats["rejected_steps"] == 0 and b.stats["iterations_per_step"] > a.stats["iterations_per_step"]
    np.testing.assert_allclose(a.eta, b.eta, atol=1e-7 * np.abs(a.eta).max())


def test_fixed_point_fails_clearly_at_the_paper_step_with_the_paper_bit():
    # model.md section 7: contraction factor ~50 with the bit dashpot at 2.5 ms
    p = Parameters.preset("enoc2014", g=0.0, R_bh=0.5)
    rb, ops = model(p, 10)
    t = np.arange(0, 0.05 + 1e-12, 1e-3)
    with pytest.raises(SimulationError) as exc:
        integrate(ops, p, SolverSettings(method="fixed_point", dt_min=1e-3, dt_contact=1e-3, max_iter=50), t[-1], t)
    assert "did not converge" in str(exc.value)
    assert 0.0 <= exc.value.time < 0.01


def test_reduced_model_converges_to_full_order_model_on_small_mesh():
    # 12 elements, 50 ms: sudden bit load (axial, torsional), geometric coupling, gravity.
    p = Parameters.preset("enoc2014")
    n_el, t_end = 12, 0.05
    t = np.arange(0, t_end + 1e-12, 1e-4)
    runs = {}
    bands = {
        "paper-like": Bands(bending_hz=4.0, axial_hz=100.0, torsional_hz=100.0),
        "wide": Bands(bending_hz=15.0, axial_hz=400.0, torsional_hz=400.0),
        "full": Bands(bending_hz=1e9, axial_hz=1e9, torsional_hz=1e9),
    }
    for name, b in bands.items():
        rb, ops = model(p, n_el, b)
        r = integrate(ops, p, SolverSettings(dt=2.5e-4, dt_contact=2.5e-5, t_startup=0.0), t_end, t)
        w = r.eta[:, ops.nd_w.cols] @ ops.nd_w.mat[ops.mid_node]
        runs[name] = (ops.m, w, r.eta @ ops.bit_u, r.etad @ ops.bit_tx)
    m_full, *ref_series = runs["full"]
    assert m_full == 6 * (n_el + 1) - 8  # every mode of the lifted model
    err = {}
    for name in ("paper-like", "wide"):
        m, *series = runs[name]
        assert m < m_full
        err[name] = [np.abs(a - b).max() / np.abs(b).max() for a, b in zip(series, ref_series)]
    # mid-span deflection, bit displacement, bit rotation speed
    assert all(e < 1e-2 for e in err["wide"]), err
    assert all(ew < ep for ew, ep in zip(err["wide"], err["paper-like"])), err


def test_diverging_or_unconverged_realisation_raises_with_time_and_cause():
    p = Parameters.preset("enoc2014")
    with pytest.raises(SimulationError) as exc:
        simulate(p, t_end=0.2, n_elements=10, solver=SolverSettings(max_iter=1, dt_min=1e-3, dt_contact=1e-3), progress=False)
    msg = str(exc.value)
    assert "simulation failed at t =" in msg and "did not converge" in msg


@pytest.mark.parametrize(
    "kwargs, words",
    [
        (dict(t_end=0.0), "t_end"),
        (dict(t_end=-1.0), "t_end"),
        (dict(t_end=float("nan")), "t_end"),
        (dict(n_elements=2), "n_elements"),
        (dict(t_end=0.1, output_interval=0.2), "output_interval"),
        (dict(t_end=0.1, transient=0.1), "transient"),
        (dict(t_end=1.0, snapshot_times=[2.0]), "snapshot_times"),
        (dict(solver={"dt": -1.0}), "dt"),
        (dict(solver={"method": "rk4"}), "method"),
    ],
)
def test_invalid_arguments_raise_before_any_work(kwargs, words, monkeypatch):
    import uqdrill.simulation as sim

    def boom(*a, **k):  # building the model would be "work"
        raise AssertionError("work started")

    monkeypatch.setattr(sim, "Drillstring", boom)
    with pytest.raises(ValueError, match=words):
        sim.simulate(Parameters(), **kwargs)


def test_numba_kernel_matches_numpy_twin_under_random_reduced_matrices():
    """Every operator block transformed by the random mass and stiffness (rom.operators.OPERATOR_KINDS)
    reaches the kernel and the twin alike; snapshots inside steps too."""
    from uqdrill.rom.random_reduced import randomise

    p = Parameters.preset("enoc2014", mu_fs=0.001)
    rb, ops = model(p, 20, Bands(static_correction=True))
    rand = randomise(ops, {"stiffness": 0.1, "mass": 0.05}, np.random.default_rng(3))
    assert rand.C is not None
    assert np.count_nonzero(rand.ops.Kr - np.diag(np.diag(rand.ops.Kr))) > 0  # the kernel's product by the whole Kr
    t = np.arange(0, 0.08 + 1e-12, 1e-3)
    snaps = [0.0105, 0.05]
    settings = SolverSettings(t_startup=0.01)
    a = integrate(rand.ops, p, settings, t[-1], t, snaps, kernel="numba")
    b = integrate(rand.ops, p, settings, t[-1], t, snaps, kernel="numpy")
    assert a.entries_per_node.sum() > 0
    assert a.stats["steps"] == b.stats["steps"] and a.stats["rejected_steps"] == b.stats["rejected_steps"]
    np.testing.assert_allclose(a.eta, b.eta, atol=1e-9 * np.abs(a.eta).max())
    np.testing.assert_allclose(a.eta_snap, b.eta_snap, atol=1e-9 * np.abs(a.eta).max())
    np.testing.assert_allclose(a.reaction, b.reaction, atol=1e-9 * np.abs(a.reaction).max())
    np.testing.assert_allclose(a.energy, b.energy, atol=1e-9 * np.abs(a.energy).max())


@pytest.mark.parametrize("kernel", ["numba", "numpy"])
def test_a_diverging_state_fails_as_non_finite_not_as_a_linear_algebra_error(kernel):
    """A state so large that its contact tangents overflow (what a diverging realisation reaches, seen
    in a model-uncertainty study) stops the iteration before the Woodbury inverse: the step is halved
    down to dt_min and the realisation fails as non-finite, with its time; numba's LinAlgError ("Array
    must not contain infs or NaNs") never escapes. Kernel and twin take the same path."""
    p = Parameters.preset("enoc2014")
    rb, ops = model(p, 10)
    m = ops.m
    eta0 = np.zeros(m)
    lateral = np.abs(ops.nd_v.mat[ops.mid_node])
    eta0[ops.nd_v.cols[np.argmax(lateral)]] = 1e200  # far beyond the wall at every node
    t = np.arange(0, 0.01 + 1e-12, 1e-3)
    with pytest.raises(SimulationError) as exc:
        integrate(ops, p, SolverSettings(dt_min=1e-6), t[-1], t, eta0=eta0, kernel=kernel)
    assert "non-finite" in str(exc.value) and exc.value.time == 0.0, str(exc.value)
    assert "not invertible" not in str(exc.value) and exc.value.__cause__ is None, str(exc.value)


def test_an_empty_gyroscopic_tensor_is_no_force():
    """Reduced operators without the non-linear gyroscopic tensor (``gyro_G`` empty, the node rows
    kept) integrate as with a tensor of zeros: no gyroscopic force, the same results bit for bit."""
    import dataclasses

    p = Parameters.preset("enoc2014")
    rb, ops = model(p, 10)
    t = np.arange(0, 0.05 + 1e-12, 1e-3)
    zero = integrate(dataclasses.replace(ops, gyro_G=np.zeros_like(ops.gyro_G)), p, SolverSettings(), t[-1], t)
    empty = integrate(dataclasses.replace(ops, gyro_G=np.zeros((0, 0, 0))), p, SolverSettings(), t[-1], t)
    assert ops.gyro_G.size and zero.stats["steps"] == empty.stats["steps"]
    np.testing.assert_array_equal(zero.eta, empty.eta)
    np.testing.assert_array_equal(zero.energy, empty.energy)
