"""The Radau (Legendre-Gauss-Radau) transcription (issue #23, lever 2), against closed forms
and against the Hermite-Simpson transcription it sits beside.

References: Radau IIA's points and weights for d = 2 (1/3, 1; 3/4, 1/4) and its stability
function, the (d-1, d) Pade approximant of exp (closed form for d = 2); polynomial exactness
of the differentiation and quadrature; the exact interval map expm(h A) of a linear system
through `verify.local_errors` (DOP853); solve_ivp on the glider for the solved OCP.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg import expm

from codesign.inner import verify as vf
from codesign.bench.journal import load_solutions, save_solutions
from codesign.inner.ocp import GliderOCP, coarsen_primal, interval_points, lagrange_basis, radau_matrices, refine_primal
from codesign.task import load_task

from conftest import PERCHING_STATES, PLAIN, short_perching
from test_ocp import naca_W

RADAU = {"transcription": "radau", "degree": 3}


# ------------------------------------------------------------------ the scheme
def test_radau_points_and_weights_for_degree_two():
    tau = interval_points("radau", 2)
    np.testing.assert_allclose(tau, [0.0, 1.0 / 3.0, 1.0], atol=1e-15)
    _, w = radau_matrices(tau)
    np.testing.assert_allclose(w, [0.75, 0.25], rtol=1e-13)


@pytest.mark.parametrize("d", [1, 2, 3, 5, 7])
def test_differentiation_and_quadrature_are_exact_on_polynomials(d):
    """D differentiates every polynomial of degree <= d exactly at the Radau points; the weights
    integrate every polynomial of degree <= 2d - 2 exactly over [0, 1] (Radau quadrature), and
    not degree 2d - 1 (for d >= 2)."""
    tau = interval_points("radau", d)
    D, w = radau_matrices(tau)
    for k in range(d + 1):
        np.testing.assert_allclose(D @ tau ** k, k * tau[1:] ** max(k - 1, 0) * (k > 0), atol=1e-10)
    for k in range(2 * d - 1):
        assert w @ tau[1:] ** k == pytest.approx(1.0 / (k + 1), rel=1e-12)
    if d >= 2:
        assert abs(w @ tau[1:] ** (2 * d - 1) - 1.0 / (2 * d)) > 1e-8


def radau_map(A: np.ndarray, h: float, d: int) -> np.ndarray:
    """One Radau step of x' = A x, from the collocation equations D X = h A X_1..d."""
    tau = interval_points("radau", d)
    D, _ = radau_matrices(tau)
    n = len(A)
    # unknowns X_1..X_d (d n); D[:, 0] x0 + D[:, 1:] X = h (I_d kron A) X
    K = np.kron(D[:, 1:], np.eye(n)) - h * np.kron(np.eye(d), A)
    rhs = -np.kron(D[:, :1], np.eye(n))
    return np.linalg.solve(K, rhs)[-n:]  # the last point is the next node


def test_the_step_of_degree_two_is_the_pade_1_2_approximant():
    """Radau IIA with two stages has the stability function (1 + z/3) / (1 - 2z/3 + z^2/6)."""
    for z in (-3.0, -0.2, 0.5, 2.0):
        R = radau_map(np.array([[z]]), 1.0, 2)[0, 0]
        assert R == pytest.approx((1 + z / 3) / (1 - 2 * z / 3 + z * z / 6), rel=1e-12)


@pytest.mark.parametrize("d, h", [(3, 0.1), (5, 0.4)])
def test_verify_measures_the_exact_radau_defect(d, h):
    """On the oscillator x' = A x, a Radau trajectory's one-interval gaps (verify's DOP853 from
    each node) are |(expm(hA) - R_d(hA)) x_k| exactly; the defect falls like h^(2d) (h, h/2
    chosen so that the smaller gap stays well above the integrator's tolerance)."""
    A = np.array([[0.0, 1.0], [-36.0, 0.0]])
    gaps_at = {}
    for step in (h, h / 2):
        R, n = radau_map(A, step, d), 6
        X = [np.array([1.0, 0.5])]
        for _ in range(n):
            X.append(R @ X[-1])
        X = np.array(X)
        controls = (interval_points("radau", d)[1:], np.zeros((n, d)))
        gaps = vf.local_errors(lambda x, u: A @ x, X, controls, np.full(n, step), 1e-13, 1e-13)
        exact = np.abs(X[:-1] @ (expm(step * A) - R).T)
        np.testing.assert_allclose(gaps, exact, rtol=1e-5, atol=1e-12)
        gaps_at[step] = gaps.max()
    assert np.log2(gaps_at[h] / gaps_at[h / 2]) == pytest.approx(2 * d, abs=0.6)


def test_the_verifiers_polynomial_is_the_lagrange_interpolant():
    s = np.array([0.0, 0.5, 1.0])
    u = vf.polynomial_control(s, [1.0, -2.0, 0.5])
    q = lambda t: 1.0 * (1 - t) * (1 - 2 * t) - 2.0 * 4 * t * (1 - t) + 0.5 * t * (2 * t - 1)  # noqa: E731
    for t in np.linspace(0, 1, 7):
        assert u(t) == pytest.approx(q(t), abs=1e-14)
    tau = interval_points("radau", 4)[1:]
    vals = np.sin(3 * tau)
    u = vf.polynomial_control(tau, vals)
    for t in np.linspace(0, 1, 9):
        assert u(t) == pytest.approx(float(lagrange_basis(tau, [t])[0] @ vals), abs=1e-12)


# ------------------------------------------------------------------ the glider's OCP
@pytest.fixture(scope="module")
def radau_case():
    task = short_perching(horizon=16, h_max=0.05, duration_guess=0.48, **PLAIN, **RADAU)
    ocp = GliderOCP(task)
    W = naca_W(task).ravel()
    return task, ocp, W, [ocp.solve(W, np.array(x0)) for x0 in PERCHING_STATES]


def test_layout_counts_and_fixed_first_control(radau_case):
    task, ocp, W, sols = radau_case
    M, d = ocp.M, task.ocp.degree
    assert len(ocp.node0) == M + 1 and len(ocp.mid0) == M * (d - 1)
    assert ocp.n_x == (M * d + 1) * ocp.n_point + task.ocp.horizon
    starts = np.sort(np.concatenate([ocp.node0, ocp.mid0, ocp.h_idx]))
    assert len(np.unique(starts)) == len(starts)  # no two points share a variable
    lb, ub = ocp.bounds(np.array(PERCHING_STATES[0]))
    assert lb[7] == ub[7] == 0.0  # the first node's control enters nothing: fixed


def test_radau_solutions_converge_and_re_integrate(radau_case):
    """The solved trajectory flown by solve_ivp under the solution's own control polynomial
    (verify's check) and by the test suite's zero-order-free integration of node controls:
    both close to the nodes; the time weights sum to the duration."""
    task, ocp, W, sols = radau_case
    rhs = vf.rigid_body_rhs(task.glider, vf.surrogate_wing(task, W))
    for sol in sols:
        assert sol.success, sol.status
        assert sol.transcription == "radau" and len(sol.Xm) == ocp.M * 2
        wn, wm = sol.time_weights()
        assert wn.sum() + wm.sum() == pytest.approx(sol.duration, rel=1e-12)
        gaps = vf.local_errors(rhs, sol.X, sol.control_points(), sol.h) / vf.state_scale(sol.X)
        assert gaps.max() < 0.05, gaps.max()
        xs = vf.replay(rhs, sol.x0, sol.control_points(), sol.h)
        assert np.abs(xs - sol.X)[:, :2].max() < 0.05


def test_radau_and_hermite_simpson_agree_on_the_optimum(radau_case):
    """The same OCP transcribed twice: the optimal terminal costs agree to a few per cent on
    this coarse mesh, and Radau (3 points an interval) has the smaller local error."""
    task, ocp, W, sols = radau_case
    hs_task = short_perching(horizon=16, h_max=0.05, duration_guess=0.48, **PLAIN)
    hs = GliderOCP(hs_task)
    rhs = vf.rigid_body_rhs(task.glider, vf.surrogate_wing(task, W))
    for x0, sol in zip(PERCHING_STATES, sols):
        ref = hs.solve(W, np.array(x0))
        assert ref.success
        assert sol.terminal_cost == pytest.approx(ref.terminal_cost, rel=0.02)
        e_r = (vf.local_errors(rhs, sol.X, sol.control_points(), sol.h) / vf.state_scale(sol.X)).max()
        e_h = (vf.local_errors(rhs, ref.X, ref.control_points(), ref.h) / vf.state_scale(ref.X)).max()
        assert e_r < e_h


def test_refinement_interpolates_the_coarse_polynomials(radau_case):
    """refine_primal halves each Radau interval: the fine points lie on the coarse interval's
    state polynomial, so the refined start re-solves on the fine mesh to the same optimum."""
    task, ocp, W, sols = radau_case
    fine = GliderOCP(task.with_overrides(segments=2 * task.ocp.segments, duration_guess=task.ocp.duration_guess))
    sol = sols[0]
    v = refine_primal(ocp, fine, sol.primal)
    np.testing.assert_allclose(v[fine.node0[::2][:, None] + np.arange(7)], sol.X, atol=1e-12)  # coarse nodes kept
    # and their controls: a node's control is the interval's that ends there (it jumps at nodes)
    np.testing.assert_array_equal(v[fine.node0[::2] + 7], sol.U)
    # a fine point inside coarse interval 3 lies on that interval's state polynomial
    j, s = 3, 0.5 * fine.tau[1]
    on_poly = lagrange_basis(ocp.tau, [s])[0] @ np.stack([sol.primal[i:i + 7] for i in ocp.interval_starts(j)])
    np.testing.assert_allclose(v[fine.interval_starts(2 * j)[1]:][:7], on_poly, atol=1e-12)
    ref = fine.solve(W, sol.x0, fine.fill_lifted(v, W))
    assert ref.success and ref.terminal_cost == pytest.approx(sol.terminal_cost, rel=0.02)


def test_coarsening_a_radau_refinement_gives_the_coarse_points_back(radau_case):
    """coarsen_primal evaluates the fine intervals' polynomials at the coarse points: on a
    refined primal (the coarse polynomials sampled) it gives the coarse states, controls and
    steps back; and a continued refined solve stays with the coarse optimum."""
    task, ocp, W, sols = radau_case
    v = vf.Verifier(task, ocp)
    sol = sols[0]
    back = coarsen_primal(v.fine, ocp, refine_primal(ocp, v.fine, sol.primal))
    pts = np.concatenate([ocp.node0, ocp.mid0])
    np.testing.assert_allclose(back[pts[:, None] + np.arange(7)], sol.primal[pts[:, None] + np.arange(7)], atol=1e-9)
    np.testing.assert_allclose(back[ocp.mid0 + 7], sol.primal[ocp.mid0 + 7], atol=1e-9)  # controls inside intervals
    np.testing.assert_array_equal(back[ocp.h_idx], sol.primal[ocp.h_idx])
    fine = v.refined_solve(W, sol)
    assert fine.success and fine.objective == pytest.approx(sol.objective, rel=1e-3)


def test_radau_solutions_round_trip_through_the_journal(radau_case, tmp_path):
    *_, sols = radau_case
    path = tmp_path / "s.npz"
    save_solutions(path, sols)
    back = load_solutions(path)
    assert back[0].transcription == "radau"
    np.testing.assert_array_equal(back[0].tau, sols[0].tau)
    for a, b in zip(back[0].control_points(), sols[0].control_points()):
        np.testing.assert_array_equal(a, b)


def test_hermite_simpson_tasks_keep_their_fingerprint_and_files():
    """The transcription keys hash only when they leave Hermite-Simpson, and a Hermite-Simpson
    solution is written with the keys it had before them."""
    task = short_perching()
    assert task.ocp.transcription == "hermite-simpson"
    assert task.with_overrides(transcription="hermite-simpson", degree=5).fingerprint() == task.fingerprint()
    assert task.with_overrides(**RADAU).fingerprint() != task.fingerprint()
    with pytest.raises(Exception, match="transcription"):
        task.with_overrides(transcription="gauss")


def test_a_degree_change_on_the_same_mesh_keeps_the_trajectory(radau_case):
    """refine_primal from degree 3 to degree 5 on the same intervals (p-refinement): the nodes
    are kept and the new points lie on the degree-3 polynomials; the same mesh and points are
    refused (nothing to refine)."""
    task, ocp, W, sols = radau_case
    p5 = GliderOCP(task.with_overrides(degree=5, duration_guess=task.ocp.duration_guess))
    v = refine_primal(ocp, p5, sols[0].primal)
    np.testing.assert_allclose(v[p5.node0[:, None] + np.arange(7)], sols[0].X, atol=1e-12)
    j, s = 5, p5.tau[2]
    on_poly = lagrange_basis(ocp.tau, [s])[0] @ np.stack([sols[0].primal[i:i + 7] for i in ocp.interval_starts(j)])
    np.testing.assert_allclose(v[p5.interval_starts(j)[2]:][:7], on_poly, atol=1e-12)
    with pytest.raises(ValueError, match="other collocation points"):
        refine_primal(ocp, ocp, sols[0].primal)


def test_the_cold_path_sequenced_by_degree():
    """cold_degree = 3 under degree 5: the Evaluator's ladder solves degree 3 first, then
    degree 5 on the same mesh, and the cold record converges; the key is refused outside
    Radau or at or above the degree, and an unset key leaves the fingerprint alone."""
    from codesign import geometry
    from codesign.evaluator import Evaluator
    from codesign.task import TaskError
    task = short_perching(horizon=16, h_max=0.05, duration_guess=0.48, **PLAIN, transcription="radau",
                          degree=5, cold_degree=3,
                          initial_states=[PERCHING_STATES[0]])
    ev = Evaluator(task)
    assert [(o.segments, o.task.ocp.degree) for o in ev.ladder] == [(1, 3), (1, 5)]
    rec = ev.evaluate(geometry.NACA4412)
    assert rec.ok and rec.solutions[0].transcription == "radau" and len(rec.solutions[0].tau) == 6
    with pytest.raises(TaskError, match="cold_degree"):
        short_perching(cold_degree=2)
    with pytest.raises(TaskError, match="cold_degree"):
        short_perching(transcription="radau", degree=3, cold_degree=3)
    plain = short_perching(transcription="radau", degree=5)
    assert plain.with_overrides(cold_degree=0).fingerprint() == plain.fingerprint()


def test_the_degree_refinement_raises_a_radau_degree_on_the_same_mesh(radau_case):
    """The p-refinement a Radau audit can ask for: degree d + 2 on the same intervals (the
    refined OCP solved from the interpolated solution converges near the coarse optimum), and
    the audit's mesh record says so in words; the rule stays 2x the segments, with the keys
    every earlier audit has, and a degree refinement of Hermite-Simpson is refused."""
    from codesign.report.page import mesh_text
    task, ocp, W, sols = radau_case
    assert vf.refined_task(task).ocp.segments == 2 * task.ocp.segments
    fine = vf.refined_task(task, "degree").ocp
    assert (fine.transcription, fine.degree, fine.segments, fine.cold_degree) == ("radau", 5, task.ocp.segments, 0)
    assert fine.max_cpu_time == 2 * task.ocp.max_cpu_time
    v = vf.Verifier(task, ocp, refinement="degree")  # the whole audit is the verify suite's; here the refined solve alone
    start = v.fine.fill_lifted(refine_primal(ocp, v.fine, sols[0].primal), W)
    ref = v.fine.solve(W, sols[0].x0, start)
    assert ref.success and len(ref.tau) == 6
    assert ref.terminal_cost == pytest.approx(sols[0].terminal_cost, rel=0.02)
    mesh = vf.refined_mesh(task, "degree")
    assert mesh["refined_segments"] == mesh["segments"] and (mesh["degree"], mesh["refined_degree"]) == (3, 5)
    assert "Radau degree 3" in mesh_text(mesh) and "refined to degree 5 on the same intervals" in mesh_text(mesh)
    rule = vf.refined_mesh(task)  # the rule's own refinement: 2x the segments at the same degree
    assert (rule["refined_segments"], rule["refined_degree"]) == (2 * task.ocp.segments, task.ocp.degree)
    assert f"refined to {2 * task.ocp.segments} segments per step" in mesh_text(rule)
    assert "same intervals" not in mesh_text(rule)
    hs = short_perching()
    assert vf.refined_task(hs).ocp.segments == 2 * hs.ocp.segments
    assert set(vf.refined_mesh(hs)) == {"horizon", "segments", "intervals", "refined_segments", "h_min",
                                         "h_max", "start_steps"}
    assert "Hermite-Simpson" in mesh_text(vf.refined_mesh(hs))
    with pytest.raises(ValueError, match="radau"):
        vf.Verifier(hs, refinement="degree")
