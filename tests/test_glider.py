"""Closed-form and cross-backend checks of codesign.inner.glider (the planar glider dynamics).

References used here are independent of the module under test: ballistic motion,
flat-plate aerodynamics written out by hand (normal force only), the glide relation
tan(gamma) = -D/L, the work-energy theorem, and the paper's platform table.
"""

from __future__ import annotations

import dataclasses

import casadi as ca
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.optimize import least_squares

from codesign.aero import backend
from codesign.inner import glider as gl
from codesign.inner.ocp import CASADI
from codesign.task import load_task


@pytest.fixture(scope="module")
def p() -> gl.GliderParams:
    return load_task("perching").glider


def _f(p: gl.GliderParams, u: float = 0.0):
    """solve_ivp right-hand side of the flat-plate glider with constant control u."""
    return lambda t, x: np.asarray(gl.dynamics_flat_plate(p, x, u), dtype=float)


# ---------------------------------------------------------------- platform table
def test_params_from_paper_table(p: gl.GliderParams) -> None:
    # tasks/glider.toml: m_f, m_w, m_e = 26, 35, 4 g; l_f = -27 mm, l_w = -10 mm,
    # hinge l = 260 mm, elevator arm l_e = 20 mm (elevator mass at 280 mm).
    assert (p.m_f, p.m_w, p.m_e) == (0.026, 0.035, 0.004)
    assert p.mass == pytest.approx(0.065, abs=1e-15)
    # l_cm = (0.026 * -0.027 + 0.035 * -0.010 + 0.004 * 0.280) / 0.065
    #      = (-0.000702 - 0.000350 + 0.001120) / 0.065 = 0.000068 / 0.065
    l_cm = 0.000068 / 0.065
    assert l_cm == pytest.approx(1.0461538461538e-3, rel=1e-12)
    assert p.l_cm == pytest.approx(l_cm, rel=1e-12)
    # I = 0.026 (-0.027 - l_cm)^2 + 0.035 (-0.010 - l_cm)^2 + 0.004 (0.280 - l_cm)^2
    #   = 0.026 * 0.0280461538^2 + 0.035 * 0.0110461538^2 + 0.004 * 0.2789538462^2
    #   = 2.04512e-5 + 4.27059e-6 + 3.11261e-4 = 3.35983e-4 kg m^2
    inertia = (0.026 * (-0.027 - l_cm) ** 2 + 0.035 * (-0.010 - l_cm) ** 2
               + 0.004 * (0.280 - l_cm) ** 2)
    assert inertia == pytest.approx(3.359828615e-4, rel=1e-9)
    assert p.inertia == pytest.approx(inertia, rel=1e-12)
    # Lever arms aft of the centre of mass.
    assert p.arm_wing == pytest.approx(-0.010 - l_cm, rel=1e-12)
    assert p.arm_hinge == pytest.approx(0.260 - l_cm, rel=1e-12)
    # Parallel-axis theorem as a second, independent route to the inertia:
    # I_cm = sum m_i l_i^2 - M l_cm^2.
    i_origin = 0.026 * 0.027 ** 2 + 0.035 * 0.010 ** 2 + 0.004 * 0.280 ** 2
    assert p.inertia == pytest.approx(i_origin - 0.065 * l_cm ** 2, rel=1e-12)


def test_reynolds_number(p: gl.GliderParams) -> None:
    # 6 m/s on the 0.12 m wing: 1.225 * 6 * 0.12 / 1.789e-5 = 49 301.3
    assert gl.reynolds(p, 6.0, p.c_w) == pytest.approx(1.225 * 0.72 / 1.789e-5, rel=1e-14)
    assert gl.reynolds(p, 6.0, p.c_w) == pytest.approx(49301.3, rel=1e-6)


# --------------------------------------------------------------------- free fall
@pytest.mark.parametrize("x0", [
    [0.0, 10.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    [-8.5, 1.0, 0.3, -0.2, 6.0, 3.0, 0.0],
    [1.0, -2.0, -1.0, 0.3, -2.0, 5.0, 2.5],   # spinning: theta(t) = theta0 + thetadot0 t
])
def test_free_fall_without_aerodynamics(p: gl.GliderParams, x0: list[float]) -> None:
    q = dataclasses.replace(p, S_w=0.0, S_e=0.0)
    t_end = 1.5
    sol = solve_ivp(_f(q, u=0.0), (0.0, t_end), x0, method="DOP853", rtol=1e-10, atol=1e-12,
                    dense_output=True)
    assert sol.success
    t = np.linspace(0.0, t_end, 31)
    x = sol.sol(t)
    g = 9.81
    np.testing.assert_allclose(x[0], x0[0] + x0[4] * t, rtol=0, atol=1e-8)
    np.testing.assert_allclose(x[1], x0[1] + x0[5] * t - 0.5 * g * t ** 2, rtol=0, atol=1e-8)
    np.testing.assert_allclose(x[2], x0[2] + x0[6] * t, rtol=0, atol=1e-8)
    np.testing.assert_allclose(x[3], x0[3], rtol=0, atol=1e-12)       # u = 0
    np.testing.assert_allclose(x[4], x0[4], rtol=0, atol=1e-8)
    np.testing.assert_allclose(x[5], x0[5] - g * t, rtol=0, atol=1e-8)
    np.testing.assert_allclose(x[6], x0[6], rtol=0, atol=1e-8)
    if x0[6] == 0.0:
        assert np.max(np.abs(x[2] - x0[2])) < 1e-12


def test_control_is_elevator_rate(p: gl.GliderParams) -> None:
    x = np.array([0.0, 1.0, 0.1, -0.2, 6.0, 0.5, 0.3])
    assert gl.dynamics_flat_plate(p, x, 2.5)[3] == 2.5
    assert gl.dynamics_flat_plate(p, x, -1.0)[:3] == [6.0, 0.5, 0.3]


# ------------------------------------------------------------- zero incidence
@pytest.mark.parametrize("theta", [0.0, 0.4, -0.7])
@pytest.mark.parametrize("speed", [1.0, 6.0, 12.0])
def test_zero_incidence_gives_no_aerodynamic_force(p: gl.GliderParams, theta: float,
                                                   speed: float) -> None:
    # Velocity along the body axis, elevator neutral, no rotation: both flat plates at
    # alpha = 0 carry CL = CD = CM = 0, so only gravity acts.
    x = np.array([0.0, 2.0, theta, 0.0, speed * np.cos(theta), speed * np.sin(theta), 0.0])
    f = gl.dynamics_flat_plate(p, x, 0.0)
    assert abs(gl.wing_flow(p, x).alpha) < 1e-15
    assert abs(gl.elevator_flow(p, x, 0.0).alpha) < 1e-15
    assert abs(f[4]) < 1e-12                # horizontal: no drag at alpha = 0
    assert abs(f[5] + p.g) < 1e-12          # vertical aero force zddot + g = 0
    assert abs(f[6]) < 1e-12                # no torque


def test_zero_incidence_symmetric_section_any_model(p: gl.GliderParams) -> None:
    # dynamics() with caller-given wing coefficients: a symmetric section at zero
    # incidence (CL = CM = 0) but with friction drag CD = 0.02 -> pure drag along -v.
    V = 6.0
    x = np.array([0.0, 2.0, 0.0, 0.0, V, 0.0, 0.0])
    f = gl.dynamics(p, x, 0.0, (0.0, 0.02, 0.0))
    speed = np.sqrt(V ** 2 + gl.SPEED_EPS)
    drag = 0.5 * p.rho * speed * V * p.S_w * 0.02
    assert f[4] == pytest.approx(-drag / p.mass, rel=1e-12)
    assert abs(f[5] + p.g) < 1e-12
    # Drag acts at the wing's aerodynamic centre, on the body axis: no moment about the c.m.
    assert abs(f[6]) < 1e-12


# ------------------------------------------------------- hand-written sign checks
def test_elevator_incidence_force_and_torque_by_hand(p: gl.GliderParams) -> None:
    """Level flight, elevator deflected by delta, wing removed: forces/torque in closed form."""
    q = dataclasses.replace(p, S_w=0.0)
    V, delta = 6.0, 0.15
    x = np.array([0.0, 2.0, 0.0, delta, V, 0.0, 0.0])
    f = gl.dynamics_flat_plate(q, x, 0.0)
    speed = np.sqrt(V ** 2 + gl.SPEED_EPS)          # |v| is regularised, v itself is not
    qS = 0.5 * p.rho * speed * V * p.S_e
    # Flat plate at alpha = delta: pure normal force 2 sin(delta) on the plate's normal
    # (-sin delta, cos delta).
    normal = 2.0 * np.sin(delta) * qS
    fx, fz = -normal * np.sin(delta), normal * np.cos(delta)
    assert f[4] == pytest.approx(fx / p.mass, rel=1e-12)
    assert f[5] == pytest.approx(fz / p.mass - p.g, rel=1e-12)
    # The elevator's aerodynamic centre sits at -a_h (1, 0) - l_e (cos delta, sin delta)
    # from the c.m. (phi is measured like theta, counter-clockwise).
    rx = -p.arm_hinge - p.l_e * np.cos(delta)
    rz = -p.l_e * np.sin(delta)
    moment = 0.5 * p.rho * speed ** 2 * p.S_e * p.c_e * (-0.25 * np.sin(2 * delta))
    torque = rx * fz - rz * fx + moment
    assert torque < 0.0        # positive tail lift pitches the nose down
    assert f[6] == pytest.approx(torque / p.inertia, rel=1e-12)


def test_wing_lift_is_up_for_positive_incidence(p: gl.GliderParams) -> None:
    q = dataclasses.replace(p, S_e=0.0)
    x = np.array([0.0, 2.0, 0.1, 0.0, 6.0, 0.0, 0.0])      # alpha_w = 0.1 rad
    fl = gl.wing_flow(q, x)
    assert fl.alpha == pytest.approx(0.1, abs=1e-15)
    fx, fz, m = gl.surface_load(q, fl, q.S_w, q.c_w, 0.8, 0.05, -0.1)
    k = 0.5 * p.rho * fl.speed * p.S_w
    assert fz == pytest.approx(k * 6.0 * 0.8, rel=1e-12)     # lift up
    assert fx == pytest.approx(-k * 6.0 * 0.05, rel=1e-12)   # drag back
    assert m == pytest.approx(k * fl.speed * p.c_w * -0.1, rel=1e-12)
    assert fl.speed == pytest.approx(6.0, rel=1e-9)


def test_pitch_rate_changes_surface_velocity(p: gl.GliderParams) -> None:
    # Nose-up rotation at rest: the tail (aft of the c.m.) moves down, so it sees an
    # upward relative wind; the wing's centre (ahead of the c.m.) moves up.
    w = 2.0
    x = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, w])
    e = gl.elevator_flow(p, x, 0.0)
    assert e.vx == pytest.approx(0.0, abs=1e-15)
    assert e.vz == pytest.approx(-(p.arm_hinge + p.l_e) * w, rel=1e-12)
    wf = gl.wing_flow(p, x)
    assert wf.vz == pytest.approx(-p.arm_wing * w, rel=1e-12)
    assert wf.vz > 0
    # The elevator rate u adds l_e u on the elevator only.
    e2 = gl.elevator_flow(p, x, 3.0)
    assert e2.vz == pytest.approx(-(p.arm_hinge + p.l_e) * w - p.l_e * 3.0, rel=1e-12)


# --------------------------------------------------------------- steady glide
def _trim(p: gl.GliderParams, phi: float) -> tuple[float, float, float]:
    def residual(v: np.ndarray) -> list[float]:
        V, gamma, theta = v
        x = np.array([0.0, 0.0, theta, phi, V * np.cos(gamma), V * np.sin(gamma), 0.0])
        f = gl.dynamics_flat_plate(p, x, 0.0)
        return [f[4] / p.g, f[5] / p.g, f[6] * p.inertia / (p.mass * p.g * p.c_w)]

    r = least_squares(residual, [5.0, -0.3, -0.2], xtol=1e-15, ftol=1e-15, gtol=1e-15)
    assert r.success and np.max(np.abs(r.fun)) < 1e-12, r
    return tuple(float(v) for v in r.x)  # type: ignore[return-value]


@pytest.mark.parametrize("phi", [-0.3, -0.2])
def test_steady_glide_equilibrium(p: gl.GliderParams, phi: float) -> None:
    V, gamma, theta = _trim(p, phi)
    assert 1.0 < V < 20.0 and -np.pi / 4 < gamma < 0.0      # a genuine descending glide
    x = np.array([0.0, 0.0, theta, phi, V * np.cos(gamma), V * np.sin(gamma), 0.0])
    f = gl.dynamics_flat_plate(p, x, 0.0)
    assert max(abs(f[4]), abs(f[5]), abs(f[6])) < 1e-10

    # Independent closed form: thetadot = 0, so both surfaces see the c.m. velocity,
    # at incidences theta - gamma and theta + phi - gamma; flat-plate CL, CD by hand.
    qbar = 0.5 * p.rho * (V ** 2 + gl.SPEED_EPS)
    aw, ae = theta - gamma, theta + phi - gamma
    lift = qbar * (p.S_w * np.sin(2 * aw) + p.S_e * np.sin(2 * ae))
    drag = qbar * (p.S_w * 2 * np.sin(aw) ** 2 + p.S_e * 2 * np.sin(ae) ** 2)
    assert np.tan(gamma) == pytest.approx(-drag / lift, rel=1e-9)
    assert np.hypot(lift, drag) == pytest.approx(p.mass * p.g, rel=1e-9)   # |F| = m g
    assert lift / drag == pytest.approx(1.0 / np.tan(-gamma), rel=1e-9)     # L/D = cot(-gamma)

    # Sum of forces from the module's own surface loads: exactly m g upward.
    w = gl.wing_flow(p, x)
    e = gl.elevator_flow(p, x, 0.0)
    fw = gl.surface_load(p, w, p.S_w, p.c_w, *gl.flat_plate(w.alpha))
    fe = gl.surface_load(p, e, p.S_e, p.c_e, *gl.flat_plate(e.alpha))
    assert fw[0] + fe[0] == pytest.approx(0.0, abs=1e-10)
    assert fw[1] + fe[1] == pytest.approx(p.mass * p.g, rel=1e-10)
    # A flat plate carries a pure normal force: no component along its chord.
    assert fw[0] * np.cos(theta) + fw[1] * np.sin(theta) == pytest.approx(0.0, abs=1e-12)
    assert (fe[0] * np.cos(theta + phi) + fe[1] * np.sin(theta + phi)
            == pytest.approx(0.0, abs=1e-12))


# ----------------------------------------------------------- energy bookkeeping
def _aero_power(p: gl.GliderParams, x: np.ndarray, u: float) -> float:
    """Power of the aerodynamic loads on the rigid glider: sum F_i . v_i + thetadot M_i,
    minus the work the actuator does turning the elevator (u * (rho_e x F_e))."""
    w = gl.wing_flow(p, x)
    e = gl.elevator_flow(p, x, u)
    cl_w, cd_w, _ = gl.flat_plate(w.alpha)
    cl_e, cd_e, _ = gl.flat_plate(e.alpha)
    _, _, m_w = gl.surface_load(p, w, p.S_w, p.c_w, *gl.flat_plate(w.alpha))
    fxe, fze, m_e = gl.surface_load(p, e, p.S_e, p.c_e, *gl.flat_plate(e.alpha))
    # F . v = -1/2 rho |v| S CD |v|^2 (lift does no work); |v| carries SPEED_EPS.
    power = (-0.5 * p.rho * w.speed * (w.vx ** 2 + w.vz ** 2) * p.S_w * cd_w
             - 0.5 * p.rho * e.speed * (e.vx ** 2 + e.vz ** 2) * p.S_e * cd_e
             + x[6] * (m_w + m_e))
    theta_e = x[2] + x[3]
    rho_x, rho_z = -p.l_e * np.cos(theta_e), -p.l_e * np.sin(theta_e)
    return float(power - u * (rho_x * fze - rho_z * fxe))


def _energy_rate(p: gl.GliderParams, x: np.ndarray, u: float) -> tuple[float, float]:
    """dE/dt by the chain rule on dynamics(), and the scale of its terms."""
    f = gl.dynamics_flat_plate(p, x, u)
    terms = [p.mass * x[4] * f[4], p.mass * x[5] * f[5], p.inertia * x[6] * f[6],
             p.mass * p.g * x[5]]
    return float(sum(terms)), float(sum(abs(t) for t in terms))


def test_energy_rate_equals_aerodynamic_power_along_trajectory(p: gl.GliderParams) -> None:
    x0 = np.array([-8.5, 1.0, 0.0, -0.25, 6.0, 3.0, 0.0])

    def rhs(t: float, y: np.ndarray) -> np.ndarray:
        return np.append(gl.dynamics_flat_plate(p, y[:7], 0.0), _aero_power(p, y[:7], 0.0))

    sol = solve_ivp(rhs, (0.0, 1.5), np.append(x0, 0.0), method="DOP853", rtol=1e-11,
                    atol=1e-12, dense_output=True)
    assert sol.success
    ts = np.linspace(0.0, 1.5, 151)
    ys = sol.sol(ts)
    # The trajectory is not trivial: it pitches and loses energy.
    assert np.ptp(ys[2]) > 0.05 and ys[7, -1] < -0.1
    for k in range(ts.size):
        x = ys[:7, k]
        rate, scale = _energy_rate(p, x, 0.0)
        assert abs(rate - _aero_power(p, x, 0.0)) <= 1e-10 * scale, ts[k]
    # Integrated: E(t) - E(0) equals the work of the aerodynamic loads.
    e = np.array([gl.mechanical_energy(p, ys[:7, k]) for k in range(ts.size)])
    e0 = gl.mechanical_energy(p, x0)
    np.testing.assert_allclose(e - e0, ys[7], rtol=0, atol=1e-8 * abs(e0))
    # ... and the dense derivative of E agrees with the chain rule (finite differences).
    hstep = 1e-5
    for tk in ts[5:-5:10]:
        ep = gl.mechanical_energy(p, sol.sol(tk + hstep)[:7])
        em = gl.mechanical_energy(p, sol.sol(tk - hstep)[:7])
        rate, scale = _energy_rate(p, sol.sol(tk)[:7], 0.0)
        assert (ep - em) / (2 * hstep) == pytest.approx(rate, abs=1e-5 * scale)


def test_energy_rate_with_elevator_motion_at_random_states(p: gl.GliderParams) -> None:
    rng = np.random.default_rng(7)
    for _ in range(200):
        x = np.array([rng.uniform(-5, 5), rng.uniform(0, 5), rng.uniform(-1, 1),
                      rng.uniform(-1.0, 0.4), rng.uniform(0.5, 10), rng.uniform(-4, 4),
                      rng.uniform(-6, 6)])
        u = rng.uniform(-13, 13)
        rate, scale = _energy_rate(p, x, u)
        assert abs(rate - _aero_power(p, x, u)) <= 1e-11 * scale


def test_energy_is_conserved_without_aerodynamics(p: gl.GliderParams) -> None:
    q = dataclasses.replace(p, S_w=0.0, S_e=0.0)
    x0 = np.array([0.0, 3.0, 0.2, 0.0, 4.0, 2.0, 5.0])
    sol = solve_ivp(_f(q), (0.0, 1.0), x0, method="DOP853", rtol=1e-11, atol=1e-12)
    e = [gl.mechanical_energy(q, sol.y[:, k]) for k in range(sol.y.shape[1])]
    # E = 1/2 m v^2 + 1/2 I w^2 + m g z at the start, by hand.
    e0 = 0.5 * 0.065 * 20.0 + 0.5 * q.inertia * 25.0 + 0.065 * 9.81 * 3.0
    np.testing.assert_allclose(e, e0, rtol=1e-9)


# ------------------------------------------------------------------- backends
def _random_states(n: int, seed: int = 3) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    xs = np.column_stack([
        rng.uniform(-10, 2, n), rng.uniform(0, 5, n), rng.uniform(-1.5, 1.5, n),
        rng.uniform(-1.05, 0.39, n), rng.uniform(-2, 10, n), rng.uniform(-5, 5, n),
        rng.uniform(-8, 8, n),
    ])
    us = rng.uniform(-13, 13, n)
    coeffs = np.column_stack([rng.uniform(-1, 1.5, n), rng.uniform(0.01, 0.3, n),
                              rng.uniform(-0.2, 0.1, n)])
    return xs, us, coeffs


def test_backends_agree(p: gl.GliderParams) -> None:
    xs, us, coeffs = _random_states(50)

    xs_sym, u_sym, c_sym = ca.SX.sym("x", 7), ca.SX.sym("u"), ca.SX.sym("c", 3)
    f_ca = ca.Function("f", [xs_sym, u_sym],
                       [ca.vertcat(*gl.dynamics_flat_plate(p, xs_sym, u_sym, CASADI))])
    g_ca = ca.Function("g", [xs_sym, u_sym, c_sym],
                       [ca.vertcat(*gl.dynamics(p, xs_sym, u_sym, (c_sym[0], c_sym[1], c_sym[2]),
                                                CASADI))])
    f_jax = jax.jit(lambda x, u: jnp.stack(gl.dynamics_flat_plate(p, x, u, backend.JAX)))
    g_jax = jax.jit(lambda x, u, c: jnp.stack(gl.dynamics(p, x, u, (c[0], c[1], c[2]), backend.JAX)))

    for x, u, c in zip(xs, us, coeffs):
        ref_f = np.array(gl.dynamics_flat_plate(p, x, u, backend.NUMPY), dtype=float)
        ref_g = np.array(gl.dynamics(p, x, u, tuple(c), backend.NUMPY), dtype=float)
        assert np.all(np.isfinite(ref_f)) and np.all(np.isfinite(ref_g))
        atol_f = 1e-12 * max(1.0, np.max(np.abs(ref_f)))
        atol_g = 1e-12 * max(1.0, np.max(np.abs(ref_g)))
        np.testing.assert_allclose(np.asarray(f_jax(jnp.asarray(x), u)), ref_f, rtol=1e-12, atol=atol_f)
        np.testing.assert_allclose(np.asarray(g_jax(jnp.asarray(x), u, jnp.asarray(c))), ref_g,
                                   rtol=1e-12, atol=atol_g)
        np.testing.assert_allclose(np.asarray(f_ca(x, u)).ravel(), ref_f, rtol=1e-12, atol=atol_f)
        np.testing.assert_allclose(np.asarray(g_ca(x, u, c)).ravel(), ref_g, rtol=1e-12, atol=atol_g)


def test_numpy_backend_vectorises_over_states(p: gl.GliderParams) -> None:
    xs, us, _ = _random_states(20, seed=11)
    batched = np.array(gl.dynamics_flat_plate(p, xs.T, us), dtype=float)
    single = np.array([gl.dynamics_flat_plate(p, x, u) for x, u in zip(xs, us)], dtype=float).T
    np.testing.assert_allclose(batched, single, rtol=1e-14, atol=1e-14)


def test_jax_gradient_matches_finite_differences(p: gl.GliderParams) -> None:
    # d(thetaddot)/d(state) via JAX against central differences of the NumPy model.
    x = np.array([0.0, 1.0, 0.1, -0.2, 6.0, 1.0, 0.5])
    grad = np.asarray(jax.grad(lambda s: gl.dynamics_flat_plate(p, s, 1.0, backend.JAX)[6])(
        jnp.asarray(x)))
    h = 1e-6
    fd = np.array([(gl.dynamics_flat_plate(p, x + h * e, 1.0)[6]
                    - gl.dynamics_flat_plate(p, x - h * e, 1.0)[6]) / (2 * h) for e in np.eye(7)])
    np.testing.assert_allclose(grad, fd, rtol=1e-6, atol=1e-6 * np.max(np.abs(fd)))


def test_wing_conditions_agree_with_the_verifiers_kinematics():
    """Two codes, one kinematics: the flight conditions a strategy reads (glider.wing_conditions,
    as the OCP sees them) against the verifier's own (verify.wing_inputs)."""
    from codesign.inner import verify
    from codesign.task import load_task

    p = load_task("perching").glider
    rng = np.random.default_rng(4)
    X = np.column_stack([rng.uniform(-9, 0, 50), rng.uniform(0, 2, 50), rng.uniform(-1, 1, 50),
                         rng.uniform(-1, 0.4, 50), rng.uniform(1, 8, 50), rng.uniform(-3, 3, 50), rng.uniform(-8, 8, 50)])
    a, r = gl.wing_conditions(p, X)
    a_v, r_v = verify.wing_inputs(p, X)
    np.testing.assert_allclose(a, a_v, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(r, r_v, rtol=1e-8)
