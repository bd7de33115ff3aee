"""Tests of the inner OCP (codesign.inner.ocp.GliderOCP) on short horizons.

Independent references: terminal cost and the wing's flow by hand, the surrogate through its
NumPy path (not the OCP's CasADi graph), and the trajectory re-integrated with scipy's
solve_ivp from the transcription's own control representation.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from codesign.aero import aerodynamics as aero
from codesign import geometry
from codesign.inner import glider as gl
from codesign.aero import surrogate as sg
from codesign.inner.ocp import CAPPED, SUCCESS, GliderOCP, WarmStop
from codesign.task import load_task

from conftest import PERCHING_STATES, PLAIN, short_perching

BOUND_TOL = 1e-6  # IPOPT relaxes bounds by 1e-8 relative (bound_relax_factor)


def naca_W(task) -> np.ndarray:
    """Surrogate coefficients of NACA 4412 for `task`, shape (3, ka+1, kr+1)."""
    return np.asarray(aero.task_maps(geometry.NACA4412, task)[0])


# ---------------------------------------------------------------- independent references
def flow_ref(p: gl.GliderParams, x: np.ndarray) -> tuple[float, float]:
    """Wing angle of attack (rad) and Reynolds number, from the rigid-body kinematics."""
    l_cm = (p.m_f * p.l_f + p.m_w * p.l_w + p.m_e * (p.l + p.l_e)) / (p.m_f + p.m_w + p.m_e)
    a = p.l_w - l_cm
    vx = x[4] + a * x[6] * np.sin(x[2])
    vz = x[5] - a * x[6] * np.cos(x[2])
    speed = np.sqrt(vx**2 + vz**2 + 1e-8)
    return float(x[2] - np.arctan2(vz, vx)), float(p.rho * speed * p.c_w / p.mu)


def surrogate_at(W: np.ndarray, alpha: float, re: float, task) -> np.ndarray:
    """The library's NumPy surrogate (a code path separate from the OCP's CasADi graph, and
    fed with the (3, ka+1, kr+1) matrices, so it also checks the OCP's flattening of W)."""
    return np.array(sg.evaluate(W, alpha, re, task.envelope, task.surrogate), dtype=float)


def hs_control(sol, N: int):
    """The transcription's control between nodes: the quadratic through U_k, Um_k, U_k+1."""
    t = sol.times()

    def u(tt: float, k: int) -> float:
        s = (tt - t[k]) / sol.h[k]
        a, m, b = sol.U[k], sol.Um[k], sol.U[k + 1]
        return a * (1 - s) * (1 - 2 * s) + 4 * m * s * (1 - s) + b * s * (2 * s - 1)

    return t, u


def integrate(sol, task, W: np.ndarray) -> np.ndarray:
    """Re-integrate glider.dynamics (wing coefficients from surrogate.evaluate) interval by
    interval with solve_ivp; returns the states at the node times, shape (N+1, 7)."""
    p, N = task.glider, task.ocp.horizon
    t, u = hs_control(sol, N)
    x = np.array(sol.X[0], dtype=float)
    out = [x]
    for k in range(N):
        def rhs(tt, xx, k=k):
            fl = gl.wing_flow(p, xx)
            c = sg.evaluate(W, fl.alpha, gl.reynolds(p, fl.speed, p.c_w), task.envelope, task.surrogate)
            return gl.dynamics(p, xx, u(tt, k), tuple(float(ci) for ci in c))

        r = solve_ivp(rhs, (t[k], t[k + 1]), x, method="DOP853", rtol=1e-10, atol=1e-10)
        assert r.success, r.message
        x = r.y[:, -1]
        out.append(x)
    return np.array(out)


def control_effort(sol) -> float:
    """Integral of u^2 over the transcription's control (Simpson on each interval; exact for
    the square of the quadratic up to the 4th-order term, good enough as a measure)."""
    return float(np.sum(sol.h / 6.0 * (sol.U[:-1] ** 2 + 4 * sol.Um**2 + sol.U[1:] ** 2)))


# ----------------------------------------------------------------------------- fixtures
@pytest.fixture(scope="module")
def hs_task():
    """Perching, N = 16 with h <= 0.05 s: fine enough for a cm-level dynamics check."""
    return short_perching(horizon=16, h_max=0.05, duration_guess=0.48, **PLAIN)


@pytest.fixture(scope="module")
def hs_ocp(hs_task):
    return GliderOCP(hs_task)


@pytest.fixture(scope="module")
def W_naca(hs_task):
    return naca_W(hs_task)


@pytest.fixture(scope="module")
def hs_solutions(hs_ocp, W_naca):
    return [hs_ocp.solve(W_naca.ravel(), np.array(x0)) for x0 in PERCHING_STATES]


# -------------------------------------------------------------------------------- tests
@pytest.mark.parametrize("i", range(len(PERCHING_STATES)))
def test_converges_within_bounds(hs_task, hs_ocp, hs_solutions, i):
    sol, o, N = hs_solutions[i], hs_task.ocp, hs_task.ocp.horizon
    assert sol.success and sol.status in SUCCESS, sol.status
    assert 0 < sol.iterations < o.max_iter
    assert sol.X.shape == (N + 1, 7) and sol.U.shape == (N + 1,)
    assert sol.Xm.shape == (N, 7) and sol.Um.shape == (N,) and sol.h.shape == (N,)
    for a in (sol.X, sol.U, sol.Xm, sol.Um, sol.h):
        assert np.all(np.isfinite(a))
    np.testing.assert_array_equal(sol.X[0], PERCHING_STATES[i])
    np.testing.assert_array_equal(sol.x0, PERCHING_STATES[i])
    phi = np.concatenate([sol.X[:, 3], sol.Xm[:, 3]])
    assert phi.min() >= o.phi_min - BOUND_TOL and phi.max() <= o.phi_max + BOUND_TOL
    assert np.abs(np.concatenate([sol.U, sol.Um])).max() <= o.u_max + BOUND_TOL
    assert sol.h.min() >= o.h_min - BOUND_TOL and sol.h.max() <= o.h_max + BOUND_TOL
    assert sol.duration == pytest.approx(np.sum(sol.h))
    np.testing.assert_allclose(np.diff(sol.times()), sol.h)
    assert sol.times()[0] == 0.0
    # the glider actually flew towards the perch
    assert sol.X[-1, 0] > sol.X[0, 0] + 2.0


@pytest.mark.parametrize("i", range(len(PERCHING_STATES)))
def test_lifted_variables_match_flow_and_surrogate(hs_task, hs_solutions, W_naca, i):
    """z = (alpha_w, log10 Re_w) at the nodes equals the wing's flow computed by hand, and
    c = (CL, CD, CM) equals the NumPy surrogate there."""
    sol, p = hs_solutions[i], hs_task.glider
    for k, x in enumerate(sol.X):
        alpha, re = flow_ref(p, x)
        np.testing.assert_allclose(sol.extras["z"][k], [alpha, np.log10(re)], atol=1e-7)
        np.testing.assert_allclose(sol.extras["c"][k], surrogate_at(W_naca, alpha, re, hs_task), atol=1e-7)


@pytest.mark.parametrize("i", range(len(PERCHING_STATES)))
def test_terminal_cost_by_hand(hs_task, hs_solutions, i):
    sol, o = hs_solutions[i], hs_task.ocp
    e = sol.X[-1] - np.asarray(o.x_target)
    by_hand = float(np.sum(np.asarray(o.Q) * e**2))
    assert sol.terminal_cost == pytest.approx(by_hand, rel=1e-10, abs=1e-12)
    assert sol.objective >= sol.terminal_cost > 0


@pytest.mark.parametrize("i", range(len(PERCHING_STATES)))
def test_dynamics_match_true_integration(hs_task, hs_solutions, W_naca, i):
    """solve_ivp of the true dynamics under the transcription's control reproduces the
    collocated states to a few cm (Hermite-Simpson with h <= 0.05 s vs adaptive DOP853;
    an error in the dynamics or the control representation gives errors of metres).

    The control between nodes is the Hermite-Simpson quadratic through U_k, Um_k, U_k+1;
    the node controls alone (piecewise linear) do NOT reproduce the trajectory, see
    test_control_effort_is_penalised_everywhere."""
    sol = hs_solutions[i]
    Y = integrate(sol, hs_task, W_naca)
    err = np.abs(Y - sol.X)
    assert err[:, :2].max() < 0.08, err[:, :2].max(axis=0)       # x, z (m) at every node
    assert err[-1, 2] < 0.05, err[-1]                             # theta (rad)
    assert err[:, 3].max() < 1e-5                                 # phi = integral of u: exact
    assert err[-1, 4:6].max() < 0.2, err[-1]                      # velocities (m/s)
    assert err[-1, 6] < 0.5, err[-1]                              # pitch rate (rad/s)


@pytest.mark.parametrize("i", range(len(PERCHING_STATES)))
def test_warm_start_from_perturbed_coefficients(hs_task, hs_ocp, hs_solutions, i):
    """Slightly different coefficients (a design 0.002 away): a warm start from the old
    solution converges in far fewer iterations than a cold start, to a solution of the NEW
    problem (its lifted coefficients are the new surrogate's)."""
    d = geometry.NACA4412 + 0.002 * np.random.default_rng(11).standard_normal(18)
    d[17] = geometry.NACA4412[17]
    W2 = np.asarray(aero.task_maps(d, hs_task)[0])
    x0 = np.array(PERCHING_STATES[i])
    base = hs_solutions[i]
    cold = hs_ocp.solve(W2.ravel(), x0)
    warm = hs_ocp.solve(W2.ravel(), x0, base, warm=True)
    assert cold.success and warm.success, (cold.status, warm.status)
    assert warm.warm and not cold.warm
    # (x3 before the running cost was Simpson-weighted; cold solves got 2.5x cheaper then)
    assert warm.iterations * 2 <= cold.iterations, (warm.iterations, cold.iterations)
    for k, x in enumerate(warm.X):
        alpha, re = flow_ref(hs_task.glider, x)
        np.testing.assert_allclose(warm.extras["c"][k], surrogate_at(W2, alpha, re, hs_task), atol=1e-7)
    assert warm.terminal_cost == pytest.approx(base.terminal_cost, rel=0.05)
    np.testing.assert_array_equal(warm.X[0], x0)


def test_landing_stays_above_ground_and_touches_down():
    L = load_task("landing")
    states = [L.ocp.initial_states[0], L.ocp.initial_states[2]]
    task = L.with_overrides(horizon=12, initial_states=states, duration_guess=0.36, **PLAIN)
    ocp, W = GliderOCP(task), naca_W(task)
    p, o = task.glider, task.ocp
    l_cm = (p.m_f * p.l_f + p.m_w * p.l_w + p.m_e * (p.l + p.l_e)) / (p.m_f + p.m_w + p.m_e)
    for x0 in states:
        sol = ocp.solve(W.ravel(), np.array(x0))
        assert sol.success, sol.status
        np.testing.assert_array_equal(sol.X[0], x0)
        for X in (sol.X, sol.Xm):
            assert X[:, 1].min() >= -BOUND_TOL                          # centre of mass
            tail = X[:, 1] - (p.l - l_cm) * np.sin(X[:, 2])             # elevator hinge
            assert tail.min() >= -BOUND_TOL
            assert np.abs(X[:, 2]).max() <= np.pi / 2 + BOUND_TOL
        assert abs(sol.X[-1, 1]) <= 1e-7                                # touchdown
        assert sol.X[:-1, 1].max() > 0.5                                # it did fly
        xt = np.array(o.x_target, dtype=float)
        xt[0] = x0[0]                                                   # target_x_is_start
        e = sol.X[-1] - xt
        assert sol.terminal_cost == pytest.approx(float(np.sum(np.asarray(o.Q) * e**2)), rel=1e-10)


@pytest.mark.parametrize("bad_w, bad_x0, match", [
    ("nan", None, "finite"),
    ("short", None, "coefficients"),
    ("long", None, "coefficients"),
    (None, [0.0] * 6, "initial state"),
    (None, [0.0] * 8, "initial state"),
    (None, [-8.5, 1.0, 0.0, 0.0, np.inf, 3.0, 0.0], "initial state"),
    (None, [-8.5, 1.0, 0.0, 0.0, np.nan, 3.0, 0.0], "initial state"),
])
def test_bad_inputs_raise_value_error(hs_ocp, W_naca, bad_w, bad_x0, match):
    w = W_naca.ravel().copy()
    if bad_w == "nan":
        w[5] = np.nan
    elif bad_w == "short":
        w = w[:-1]
    elif bad_w == "long":
        w = np.concatenate([w, [0.0]])
    x0 = PERCHING_STATES[0] if bad_x0 is None else bad_x0
    with pytest.raises(ValueError, match=match):
        hs_ocp.solve(w, np.array(x0))


def test_cpu_time_cap_is_a_recorded_failure():
    task = short_perching(max_cpu_time=0.01)
    ocp = GliderOCP(task)
    sol = ocp.solve(naca_W(task).ravel(), np.array(PERCHING_STATES[0]))  # must not raise
    assert not sol.success
    assert sol.status == "Maximum_CpuTime_Exceeded"
    assert sol.cpu_s < 1.0 and sol.iterations < 10
    assert np.all(np.isfinite(sol.X)) and np.isfinite(sol.terminal_cost)  # a usable iterate


def test_simulated_guess_is_finite_for_any_valid_duration_guess():
    """Regression: the cold guess used to be ONE RK4 step of duration_guess/N per interval,
    which diverges above ~0.045 s although the task accepts steps up to h_max = 0.1 s."""
    task = short_perching(duration_guess=0.58)  # in [N h_min, N h_max] = [0.03, 0.6]; 0.048 s per interval
    assert task.ocp.horizon * task.ocp.h_min <= task.ocp.duration_guess <= task.ocp.horizon * task.ocp.h_max
    ocp = GliderOCP(task)
    w = naca_W(task).ravel()
    with np.errstate(all="ignore"):
        guess = ocp.simulated_guess(w, np.array(PERCHING_STATES[0]))
    assert np.all(np.isfinite(guess))
    assert ocp.solve(w, np.array(PERCHING_STATES[0])).success


def test_control_effort_is_penalised_everywhere(hs_task, hs_solutions, W_naca):
    """With R 10^4 times larger, the control effort (integral of u^2 over the
    transcription's own control) must drop to a small fraction."""
    heavy = GliderOCP(hs_task.with_overrides(R=10.0))
    for i, x0 in enumerate(PERCHING_STATES):
        sol = heavy.solve(W_naca.ravel(), np.array(x0))
        assert sol.success and hs_solutions[i].success
        assert control_effort(sol) <= 0.1 * control_effort(hs_solutions[i]), (
            control_effort(sol), control_effort(hs_solutions[i]), np.abs(sol.Um).max())


@pytest.mark.skipif(__import__("shutil").which("gcc") is None, reason="no C compiler: the interpreted graph is used")
def test_compiled_surrogate_gives_the_interpreted_numbers(monkeypatch):
    """The NLP IPOPT solves with the surrogate as compiled call nodes against the inlined SX
    graph: the same constraints (1e-10) at random points and the same solve."""
    import casadi as ca

    from codesign.inner.ocp import COMPILE_ENV

    task = short_perching()
    monkeypatch.setenv(COMPILE_ENV, "1")
    compiled = GliderOCP(task)
    monkeypatch.setenv(COMPILE_ENV, "0")
    plain = GliderOCP(task)
    assert compiled.compiled_surrogate and not plain.compiled_surrogate
    g_compiled = ca.Function("g", [compiled.nlp["x"], compiled.nlp["p"]], [compiled.nlp["g"]])
    rng = np.random.default_rng(4)
    for _ in range(3):
        v = 0.3 * rng.standard_normal(plain.n_x)
        p = np.concatenate([0.05 * rng.standard_normal(plain.n_w), rng.standard_normal(7)])
        a, b = np.asarray(g_compiled(v, p)).ravel(), np.asarray(plain.constraint_fn(v, p)).ravel()
        assert np.max(np.abs(a - b)) <= 1e-10 * max(1.0, np.max(np.abs(b)))
    W = np.asarray(aero.task_maps(geometry.NACA4412, task)[0]).ravel()
    x0 = np.array(PERCHING_STATES[0])
    s1, s0 = compiled.solve(W, x0), plain.solve(W, x0)
    assert s1.success and s0.success
    assert s1.iterations == s0.iterations
    assert s1.objective == pytest.approx(s0.objective, rel=1e-10)
    assert np.max(np.abs(s1.primal - s0.primal)) <= 1e-8


def test_graded_start_keeps_the_step_ratios_and_the_dynamics():
    """`start_steps` = (0.25, 0.5): the first two steps are a quarter and a half of a regular one
    in the cold guess and in the solution (the chain r_k h_k+1 = r_k+1 h_k and the scaled step
    bounds); the guess spans `duration_guess`; and the solved trajectory still re-integrates
    (solve_ivp, the same cm-level check as on the uniform mesh)."""
    task = short_perching(horizon=16, h_max=0.05, duration_guess=0.48, start_steps=[0.25, 0.5], **PLAIN)
    np.testing.assert_array_equal(task.ocp.step_ratios(), [0.25, 0.5] + [1.0] * 14)
    ocp = GliderOCP(task)
    w = naca_W(task).ravel()
    x0 = np.array(PERCHING_STATES[0])
    guess = ocp.simulated_guess(w, x0)
    np.testing.assert_allclose(guess[ocp.h_idx], 0.48 * ocp.ratios / ocp.ratios.sum())
    lb, ub = ocp.bounds(x0)
    np.testing.assert_allclose(ub[ocp.h_idx[:3]], [0.0125, 0.025, 0.05])
    sol = ocp.solve(w, x0)
    assert sol.success, sol.status
    np.testing.assert_allclose(sol.h / sol.h[-1], ocp.ratios[ocp.step_of], rtol=1e-9)
    assert sol.duration == pytest.approx(sol.h[-1] * ocp.ratios.sum() / task.ocp.segments)
    err = np.abs(integrate(sol, task, naca_W(task)) - sol.X)
    assert err[:, :2].max() < 0.08 and err[-1, 6] < 0.5, err.max(axis=0)


def test_an_ungraded_task_keeps_its_fingerprint():
    """Adding the `start_steps` key (empty by default) must not change an ungraded task's
    hash, so the saved runs of such a task stay resumable and re-scorable; a grading does."""
    task = load_task("landing")
    assert task.ocp.start_steps == ()
    graded = task.with_overrides(start_steps=[0.5])
    assert graded.fingerprint() != task.fingerprint()
    assert task.with_overrides(start_steps=[]).fingerprint() == task.fingerprint()


# ------------------------------------------------------------------ early stop (issue #23)
def test_warm_stop_refuses_bad_settings():
    with pytest.raises(ValueError, match="positive"):
        WarmStop(obj_change=0.0)
    with pytest.raises(ValueError, match="at least 1"):
        WarmStop(max_iter=0)


def test_a_capped_warm_solve_is_accepted_only_when_feasible(hs_task, hs_ocp, hs_solutions):
    """A warm solve capped at a few iterations ends at IPOPT's last iterate: accepted (a tracked
    inner solution) when it satisfies every constraint to the stop's tolerance, refused
    otherwise; the uncapped solve of the same problem converges, and a cold solve ignores the
    stop."""
    d = geometry.NACA4412 + 0.004 * np.random.default_rng(5).standard_normal(18)
    d[17] = geometry.NACA4412[17]
    W2 = np.asarray(aero.task_maps(d, hs_task)[0]).ravel()
    x0 = np.array(PERCHING_STATES[1])
    base = hs_solutions[1]
    full = hs_ocp.solve(W2, x0, base, warm=True)
    assert full.success and full.iterations > 3, (full.status, full.iterations)
    capped = hs_ocp.solve(W2, x0, base, warm=True, stop=WarmStop(max_iter=2))
    assert capped.iterations == 2 and capped.status == CAPPED
    viol = hs_ocp.violation(capped.primal, np.concatenate([W2, hs_ocp.target(x0)]), *hs_ocp.bounds(x0))
    assert capped.success == (viol <= 1e-6) == capped.extras["capped"], viol
    strict = hs_ocp.solve(W2, x0, base, warm=True, stop=WarmStop(max_iter=2, constr_viol=viol / 10))
    assert not strict.success and strict.extras["capped"] is False
    cold = hs_ocp.solve(W2, x0, None, stop=WarmStop(max_iter=2))
    assert cold.success and cold.iterations > 2 and "capped" not in cold.extras


def test_a_stalled_warm_solve_stops_on_a_feasible_point_near_the_optimum(hs_task, hs_ocp, hs_solutions):
    """The stall rule: no more iterations than the full solve, success, feasible, and an
    objective within a loose multiple of the stall level of the converged one."""
    d = geometry.NACA4412 + 0.004 * np.random.default_rng(6).standard_normal(18)
    d[17] = geometry.NACA4412[17]
    W2 = np.asarray(aero.task_maps(d, hs_task)[0]).ravel()
    for i in (0,):  # one state: the rule is the same on each
        x0 = np.array(PERCHING_STATES[i])
        full = hs_ocp.solve(W2, x0, hs_solutions[i], warm=True)
        early = hs_ocp.solve(W2, x0, hs_solutions[i], warm=True, stop=WarmStop(obj_change=1e-4))
        assert full.success and early.success, (full.status, early.status)
        assert early.iterations <= full.iterations
        p = np.concatenate([W2, hs_ocp.target(x0)])
        assert hs_ocp.violation(early.primal, p, *hs_ocp.bounds(x0)) <= 1e-6
        assert early.objective == pytest.approx(full.objective, rel=1e-2)
