"""Mesh refinement to tolerance (issue #37): the mesh's pure functions, the refinement loop on a
manufactured case whose local errors are known in closed form, and the start transfer across
two different meshes against a smooth trajectory."""

from __future__ import annotations

import numpy as np
import pytest

from codesign.inner import mesh
from codesign.inner.ocp import GliderOCP, OCPSolution, transfer_start
from codesign.inner.refinement import RefinementRule, refine_to_tolerance

TOL = 1e-3


def test_split_counts_follow_the_error_ratio():
    e = np.array([0.5e-3, 1e-3, 2e-3, 0.2, 50.0, np.nan])
    # (e / tol)^(1/3): 2^(1/3) -> 2 (the least split), 200^(1/3) = 5.85 -> 6, 5e4 -> the cap, NaN (the
    # integrator failed there) -> the cap
    assert mesh.split_counts(e, TOL, 3.0, 8).tolist() == [1, 1, 2, 6, 8, 8]
    with pytest.raises(ValueError):
        mesh.split_counts(e, 0.0, 3.0, 8)


def test_grading_splits_the_longer_neighbour_and_keeps_a_graded_mesh():
    r = np.array([0.25, 0.25, 0.5, 0.5, 1.0, 1.0, 1.0, 1.0])
    assert mesh.graded(np.ones(8, int), r, 2.0).tolist() == [1] * 8  # the task's graded start needs nothing
    n = mesh.graded(np.array([1, 1, 1, 1, 6, 1, 1, 1]), r, 2.0)
    lengths = mesh.split(r, n)
    assert np.all(np.maximum(lengths[1:] / lengths[:-1], lengths[:-1] / lengths[1:]) <= 2.0 + 1e-12)
    # interval 4 at 1/6; its neighbours brought to within 2x (0.5 / 2 = 0.25, 1 / 3), and theirs in turn
    assert n.tolist() == [1, 1, 1, 2, 6, 3, 2, 1]
    assert mesh.split(r, n).sum() == pytest.approx(r.sum(), rel=1e-15)  # the duration's bounds are kept
    assert mesh.doubled(r).tolist() == np.repeat(r / 2, 2).tolist()


def test_rounding_up_the_count_splits_the_longest_and_keeps_the_grading():
    r = np.array([0.25, 0.25, 0.5, 0.5, 1.0, 1.0, 1.0, 1.0])
    n = mesh.graded(np.array([1, 1, 1, 1, 6, 1, 1, 1]), r, 2.0)  # 17 intervals (the test above)
    up = mesh.rounded_up(n, r, 8)
    assert up.sum() == 24 and np.all(up >= n)
    # the 7 added pieces go to the longest pieces first: the unsplit last interval (1.0), then the
    # halves (0.5) of intervals 2 and 6 and of the new ones, never to interval 4 (1/6)
    assert up[4] == n[4] and up[7] > n[7]
    lengths = mesh.split(r, up)
    assert np.all(np.maximum(lengths[1:] / lengths[:-1], lengths[:-1] / lengths[1:]) <= 2.0 + 1e-12)
    assert mesh.rounded_up(up, r, 8).tolist() == up.tolist() and mesh.rounded_up(n, r, 1).tolist() == n.tolist()
    rule = RefinementRule(TOL, 4, 100, multiple=8)
    e = np.where(np.arange(8) == 4, 0.2, 1e-4)
    assert len(rule.next_mesh(r, e)) % 8 == 0
    with pytest.raises(ValueError):
        mesh.rounded_up(n, r, 0)


def _solution(ratios: np.ndarray, duration: float = 2.0) -> OCPSolution:
    """A stand-in solution on a mesh: only its interval lengths matter to the refinement loop."""
    h = np.asarray(ratios) * duration / np.sum(ratios)
    M = len(h)
    z = np.zeros((M + 1, 7))
    return OCPSolution(status="Solve_Succeeded", success=True, iterations=3, cpu_s=0.01, objective=1.0,
                       terminal_cost=1.0, X=z, U=np.zeros(M + 1), Xm=np.zeros((M, 7)), Um=np.zeros(M), h=h,
                       primal=np.zeros(1), lam_g=np.zeros(1), lam_x=np.zeros(1), x0=np.zeros(7))


def _manufactured_errors(sol: OCPSolution) -> np.ndarray:
    """A closed-form local error: e(t, h) = (h / H(t))^3 per interval, H(t) a scale that is small
    over [0.2, 0.3] s (a transient) and large elsewhere, so that exactly the intervals inside the
    transient fail on a uniform mesh and the error falls as h^3 under refinement."""
    t = np.concatenate([[0.0], np.cumsum(sol.h)])
    mid = 0.5 * (t[:-1] + t[1:])
    scale = np.where((mid > 0.2) & (mid < 0.3), 0.02, 10.0)
    return np.repeat(((sol.h / scale) ** 3)[:, None], 7, axis=1) * np.arange(1, 8)[None] / 7.0


def test_refinement_splits_exactly_the_failing_intervals_and_converges():
    ratios = np.ones(40)  # 2 s over 40 intervals: h = 0.05 s; (0.05 / 0.02)^3 = 15.6 > tol inside the transient
    sol = _solution(ratios)
    first = _manufactured_errors(sol).max(axis=1)
    failing = np.flatnonzero(first > TOL)
    assert failing.tolist() == [4, 5]  # the two intervals whose midpoints lie in (0.2, 0.3)
    meshes_solved: list[np.ndarray] = []

    def solve_on(r: np.ndarray, prev: OCPSolution) -> OCPSolution:
        meshes_solved.append(r)
        return _solution(r)

    rule = RefinementRule(TOL, passes=4, max_intervals=200, max_split=8, order=3.0, grading=1e9)  # no grading
    out = refine_to_tolerance(sol, ratios, _manufactured_errors, solve_on, rule)
    assert out.resolved and out.reason is None and np.all(out.errors.max(axis=1) <= TOL)
    # pass 1 split intervals 4 and 5 into ceil(15625^(1/3)) = 25 -> the cap of 8 pieces, and nothing else;
    # pass 2 the 16 pieces (0.0305 each) into ceil(30.5^(1/3)) = 4: 4.8e-4, resolved
    first_split = meshes_solved[0]
    assert len(first_split) == 40 + 2 * 7
    assert np.allclose(first_split[:4], 1.0) and np.allclose(first_split[4:20], 1 / 8) and np.allclose(first_split[20:], 1.0)
    assert [p.intervals for p in out.passes] == [40, 54, 102] and len(meshes_solved) == 2
    assert out.passes[0].failing == 2 and out.passes[0].worst_state == "thetadot"  # the last component, scaled most
    assert out.passes[0].worst_time_s == pytest.approx(0.2)
    d = out.to_dict()
    assert d["resolved"] and d["mesh"]["intervals"] == len(out.ratios) and len(d["passes"]) == len(out.passes)


def test_refinement_stops_at_its_cap_with_the_reason():
    sol = _solution(np.ones(40))
    rule = RefinementRule(TOL, passes=1, max_intervals=200, max_split=2, order=3.0, grading=1e9)
    out = refine_to_tolerance(sol, np.ones(40), _manufactured_errors, lambda r, p: _solution(r), rule)
    assert not out.resolved and "after 1 refinement passes (the cap)" in out.reason and "t = 0.200 s" in out.reason
    small = RefinementRule(TOL, passes=4, max_intervals=41, max_split=8, order=3.0, grading=1e9)
    out = refine_to_tolerance(sol, np.ones(40), _manufactured_errors, lambda r, p: _solution(r), small)
    assert not out.resolved and "over the cap of 41" in out.reason and len(out.passes) == 1

    def failing(r: np.ndarray, prev: OCPSolution) -> OCPSolution:
        s = _solution(r)
        s.success, s.status = False, "Maximum_Iterations_Exceeded"
        return s

    out = refine_to_tolerance(sol, np.ones(40), _manufactured_errors, failing, RefinementRule(TOL, 4, 200))
    assert not out.resolved and "Maximum_Iterations_Exceeded" in out.reason and out.solution is sol


# ------------------------------------------------------------------ transfer across meshes
def _smooth(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A smooth state (n, 7) and control (n,) history of time t (s)."""
    t = np.asarray(t, dtype=float)[:, None]
    x = np.hstack([np.sin(1.3 * t + k) * (1 + 0.1 * k) for k in range(7)])
    return x, np.cos(2.1 * t[:, 0]) * 3.0


def _on_mesh(ocp: GliderOCP, duration: float) -> OCPSolution:
    """The smooth history put on `ocp`'s points (a solution-like start: primal, no multipliers)."""
    h = ocp.interval_ratios() * duration / ocp.interval_ratios().sum()
    t0 = np.concatenate([[0.0], np.cumsum(h)])
    v = np.zeros(ocp.n_x)
    v[ocp.h_idx] = ocp.ratios * duration / ocp.ratios.sum()
    for j in range(ocp.M):
        for i0, s in zip(ocp.interval_starts(j), ocp.tau):
            x, u = _smooth([t0[j] + s * h[j]])
            v[i0:i0 + 7], v[i0 + 7] = x[0], u[0]
    W = np.zeros(ocp.n_w)
    v = ocp.fill_lifted(v, W)
    return ocp.solution_of(v, 1.0, np.zeros(len(ocp.lbg)), np.zeros(ocp.n_x), v[:7], "Solve_Succeeded", True, 1, 0.0)


@pytest.fixture(scope="module")
def radau_meshes():
    """Two parametric Radau-5 meshes of one short task: 8 graded intervals and 13 others."""
    from conftest import short_perching

    task = short_perching(transcription="radau", degree=5, segments=1, cold_levels=1, horizon=8, duration_guess=0.24)
    a = GliderOCP(task, intervals=8).on(np.array([0.25, 0.25, 0.5, 0.5, 1.0, 1.0, 1.0, 1.0]))
    b = GliderOCP(task, intervals=13).on(np.array([0.5] * 6 + [1.0 / 3] * 3 + [0.5] * 4))
    return a, b


def test_transfer_across_two_meshes_keeps_a_smooth_trajectory(radau_meshes):
    a, b = radau_meshes
    duration = 1.0
    sol = _on_mesh(a, duration)
    start = transfer_start(b, sol, np.zeros(b.n_w))
    truth = _on_mesh(b, duration)
    pts = np.concatenate([b.node0[1:], b.mid0])
    err_x = np.abs(start.primal[pts[:, None] + np.arange(7)] - truth.primal[pts[:, None] + np.arange(7)]).max()
    err_u = np.abs(start.primal[pts + 7] - truth.primal[pts + 7]).max()
    # degree-5 state and degree-4 control polynomials on intervals of up to 0.17 s: (1.3 h)^6 / 6! ~ 1e-7
    assert err_x < 1e-6 and err_u < 1e-5, (err_x, err_u)
    assert start.primal[b.h_idx].sum() == pytest.approx(duration, rel=1e-12)  # the same manoeuvre's length
    # back onto the first mesh: its own points again, to the same accuracy
    back = transfer_start(a, start, np.zeros(a.n_w))
    assert np.abs(back.primal[a.node0[1:, None] + np.arange(7)] - sol.primal[a.node0[1:, None] + np.arange(7)]).max() < 1e-6


def test_transfer_onto_the_same_mesh_is_exact_and_a_node_takes_its_interval_s_control(radau_meshes):
    a, _ = radau_meshes
    sol = _on_mesh(a, 1.0)
    # a control that jumps at every node: each interval's control polynomial its own constant
    v = sol.primal.copy()
    for j in range(a.M):
        for i0 in a.interval_starts(j)[1:]:
            v[i0 + 7] = float(j)
    jumpy = a.solution_of(v, 1.0, np.zeros(len(a.lbg)), np.zeros(a.n_x), v[:7], "Solve_Succeeded", True, 1, 0.0)
    same = transfer_start(a, jumpy, np.zeros(a.n_w))
    pts = np.concatenate([a.node0[1:], a.mid0])
    assert np.abs(same.primal[pts[:, None] + np.arange(8)] - v[pts[:, None] + np.arange(8)]).max() < 1e-12
    # the end node of interval j carries interval j's control (Radau: the control jumps at nodes)
    assert [same.primal[a.node0[j + 1] + 7] for j in range(a.M)] == pytest.approx(list(range(a.M)), abs=1e-12)
