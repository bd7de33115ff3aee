"""Tests of codesign.inner.verify: the audit's own checks against closed-form cases, and the
audit of real (short-horizon) glider solutions.

References: the exact interval map expm(h A) of linear systems (with a quadratic control
folded into an augmented state), the Hermite-Simpson map of a linear system (the (2,2)
Pade approximant, known in closed form), `glider.dynamics` for the independent rigid-body
equations, and the `neuralfoil` package for the surrogate audit.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg import expm

from codesign.aero import aerodynamics as aero
from codesign import geometry
from codesign.inner import glider as gl
from codesign.inner import verify as vf
from codesign.aero import surrogate as sg
from codesign.evaluator import Evaluator
from codesign.inner.ocp import GliderOCP, coarsen_primal, refine_primal

from conftest import SHORT_REFERENCE, short_perching

OMEGA = 6.0  # rad/s: the oscillator x'' = -omega^2 x


def oscillator() -> np.ndarray:
    return np.array([[0.0, 1.0], [-OMEGA**2, 0.0]])


def hermite_simpson_map(A: np.ndarray, h: float) -> np.ndarray:
    """The Hermite-Simpson step of x' = A x: (I - hA/2 + h^2A^2/12)^-1 (I + hA/2 + h^2A^2/12)."""
    I, hA = np.eye(len(A)), h * A
    return np.linalg.solve(I - hA / 2 + hA @ hA / 12, I + hA / 2 + hA @ hA / 12)


def hs_trajectory(A: np.ndarray, x0: np.ndarray, h: float, n: int) -> np.ndarray:
    R = hermite_simpson_map(A, h)
    X = [x0]
    for _ in range(n):
        X.append(R @ X[-1])
    return np.array(X)


def no_control(n):
    """Zero control on n Hermite-Simpson intervals, as `OCPSolution.control_points` gives it."""
    return np.array([0.0, 0.5, 1.0]), np.zeros((n, 3))


# ------------------------------------------------------------------ closed-form checks
@pytest.mark.parametrize("h", [0.02, 0.1, 0.25])
def test_local_error_is_the_exact_hermite_simpson_defect(h):
    """On x' = A x the gap after one interval is |(expm(hA) - R(hA)) x_k| exactly."""
    A, n = oscillator(), 8
    X = hs_trajectory(A, np.array([1.0, 0.5]), h, n)
    gaps = vf.local_errors(lambda x, u: A @ x, X, no_control(n), np.full(n, h))
    exact = np.abs((X[:-1] @ (expm(h * A) - hermite_simpson_map(A, h)).T))
    np.testing.assert_allclose(gaps, exact, rtol=1e-6, atol=1e-12)


def test_a_coarse_transcription_fails_and_a_fine_one_passes():
    A, x0, T = oscillator(), np.array([1.0, 0.0]), 2.0
    scaled = {}
    for n in (8, 200):
        X = hs_trajectory(A, x0, T / n, n)
        gaps = vf.local_errors(lambda x, u: A @ x, X, no_control(n), np.full(n, T / n))
        scaled[n] = float((gaps / vf.state_scale(X)).max())
    assert scaled[8] > 1e-3, "omega h = 1.5: Hermite-Simpson is far from the exact map"
    assert scaled[200] < 1e-6


def test_exact_nodes_have_no_local_error_and_a_moved_node_is_found():
    A, h, n = oscillator(), 0.05, 10
    E = expm(h * A)
    X = [np.array([0.3, -1.0])]
    for _ in range(n):
        X.append(E @ X[-1])
    X = np.array(X)
    gaps = vf.local_errors(lambda x, u: A @ x, X, no_control(n), np.full(n, h))
    assert gaps.max() < 1e-9
    X[6, 1] += 1e-3
    gaps = vf.local_errors(lambda x, u: A @ x, X, no_control(n), np.full(n, h))
    k, i = np.unravel_index(gaps.argmax(), gaps.shape)
    assert (k, i) == (5, 1) and gaps[k, i] == pytest.approx(1e-3, rel=1e-6)


def test_the_control_is_the_transcriptions_quadratic():
    """x' = A x + B u with u the quadratic through (u_a, u_m, u_b): the exact end state, from
    the augmented system z = (x, u(t), u'(t)) with u'' constant, matches the integrator."""
    A, B = oscillator(), np.array([0.0, 1.0])
    h, ua, um, ub = 0.3, 1.0, -2.0, 0.5
    # u(s) = ua (1-s)(1-2s) + 4 um s(1-s) + ub s(2s-1), s = t/h: u(0), u'(0), u''
    du0 = (-3 * ua + 4 * um - ub) / h
    ddu = (4 * ua - 8 * um + 4 * ub) / h**2
    Aug = np.zeros((5, 5))
    Aug[:2, :2], Aug[:2, 2] = A, B
    Aug[2, 3] = 1.0  # u' = v
    Aug[3, 4] = 1.0  # v' = w (w = u'' constant)
    x0 = np.array([0.2, 0.1])
    z_end = expm(h * Aug) @ np.concatenate([x0, [ua, du0, ddu]])
    assert z_end[2] == pytest.approx(ub)  # the quadratic does end at u_b
    end = vf.integrate_interval(lambda x, u: A @ x + B * u, x0, h,
                              vf.polynomial_control([0.0, 0.5, 1.0], [ua, um, ub]), 1e-12, 1e-12)
    np.testing.assert_allclose(end, z_end[:2], rtol=1e-9, atol=1e-12)


def test_replay_chains_the_intervals():
    A, h, n = oscillator(), 0.1, 12
    xs = vf.replay(lambda x, u: A @ x, np.array([1.0, 0.0]), no_control(n), np.full(n, h))
    np.testing.assert_allclose(xs[-1], expm(n * h * A) @ np.array([1.0, 0.0]), rtol=1e-8, atol=1e-9)


def test_collocation_weights_sum_to_the_duration(naca_record):
    """A Hermite-Simpson solution's time weights are Simpson's rule: h/6 on each node of an
    interval, 4h/6 on its midpoint; they sum to the duration."""
    sol = naca_record.solutions[0]
    h = sol.h
    wn, wm = sol.time_weights()
    assert wn.sum() + wm.sum() == pytest.approx(h.sum())
    simpson_n = np.zeros(len(h) + 1)
    simpson_n[:-1] += h / 6.0
    simpson_n[1:] += h / 6.0
    np.testing.assert_allclose(wn, simpson_n, rtol=1e-15)
    np.testing.assert_allclose(wm, 4.0 * h / 6.0, rtol=1e-15)


# ------------------------------------------------------------------ the glider
def test_rigid_body_equations_agree_with_the_glider_module():
    """Two codes, one physics: the Newton-Euler form here against glider.dynamics."""
    task = short_perching()
    p = task.glider
    wing = vf.surrogate_wing(task, np.asarray(aero.task_maps(geometry.NACA4412, task)[0]).ravel())
    f = vf.rigid_body_rhs(p, wing)
    rng = np.random.default_rng(3)
    for _ in range(20):
        x = np.array([rng.uniform(-9, 0), rng.uniform(0, 2), rng.uniform(-1, 1), rng.uniform(-1, 0.4),
                      rng.uniform(2, 8), rng.uniform(-3, 3), rng.uniform(-8, 8)])
        u = rng.uniform(-13, 13)
        fl = gl.wing_flow(p, x)
        ref = np.array(gl.dynamics(p, x, u, wing(fl.alpha, gl.reynolds(p, fl.speed, p.c_w))))
        np.testing.assert_allclose(f(x, u), ref, rtol=1e-6, atol=1e-6)


@pytest.fixture(scope="module")
def short_audit():
    """A short, deliberately coarse perching transcription (N = 12, h up to 0.1 s) and its audit."""
    task = short_perching()
    ev = Evaluator(task)
    rec = ev.evaluate(geometry.NACA4412)
    assert rec.ok
    return task, ev, rec, vf.Verifier(task, ev.ocp).audit(rec.design, rec.W, rec.solutions)


def test_a_coarse_glider_transcription_fails_verification(short_audit):
    _, _, rec, report = short_audit
    assert not report.passed
    for s in report.states:
        assert s.local_error_max > 1e-2 and not s.checks["local_error"] and not s.passed
        assert set(s.local_error_by_state) == set(gl.STATE_NAMES)
        assert s.terminal_cost == pytest.approx(rec.costs[s.index])
    d = report.to_dict()
    for key in ("task", "design", "states", "phi", "phi_refined", "passed"):
        assert key in d
    for key in ("local_error_max", "local_error_by_state", "replay_terminal_cost", "terminal_cost",
                "refined_terminal_cost", "surrogate_errors", "min_confidence_visited", "post_stall_time_fraction"):
        assert key in d["states"][0]


def test_surrogate_audit_matches_neuralfoil_and_catches_a_wrong_model(short_audit):
    task, ev, rec, report = short_audit
    for s in report.states:
        e = s.surrogate_errors
        assert e["n_points"] > 0 and e["cl_rms"] < 0.03 and e["cm_rms"] < 0.01
        assert 0.0 < s.min_confidence_visited <= 1.0 and 0.0 <= s.post_stall_time_fraction <= 1.0
    # the flat plate is not NeuralFoil's NACA 4412: the same path audited with its fit fails
    plate = vf.surrogate_audit(task, geometry.NACA4412, ev._W_flat_plate, rec.solutions[0])
    assert plate["cl_rms"] > 0.1


def test_low_confidence_time_is_where_neuralfoil_weighs_and_doubts(short_audit):
    """Issue #40's column: the share of the flight time where the gate gives NeuralFoil more than
    half the wing's weight and NeuralFoil's confidence is below the constraint's. A threshold of
    0 finds none; one above 1 finds all the time on NeuralFoil's side of the gate; the task's
    threshold lies between, as the audit records it."""
    from dataclasses import replace

    task, _, rec, report = short_audit
    sol = rec.solutions[0]
    w = np.concatenate(sol.time_weights())
    alpha, _ = vf.wing_inputs(task.glider, np.concatenate([sol.X, sol.Xm]))
    gate = np.asarray(sg.gate(alpha, task.envelope, task.surrogate.gate_slope, sg.NUMPY, task.surrogate.gate_margin_deg))
    nf_side = float(w[gate > 0.5].sum() / w.sum())
    at = lambda c: vf.low_confidence_time_fraction(  # noqa: E731
        replace(task, constraints=replace(task.constraints, confidence_min=c)), geometry.NACA4412, sol)
    assert at(0.0) == 0.0 and at(1.01) == pytest.approx(nf_side) and nf_side > 0.5
    got = report.states[0].low_confidence_time_fraction
    assert got == pytest.approx(at(task.constraints.confidence_min)) and 0.0 <= got <= nf_side
    assert at(0.3) <= at(0.6) <= at(0.9)


def test_refined_start_keeps_the_coarse_points_and_resolves(short_audit):
    task, ev, rec, _ = short_audit
    coarse, fine = ev.ocp, GliderOCP(task.with_overrides(segments=2 * task.ocp.segments))
    sol = rec.solutions[0]
    v = refine_primal(coarse, fine, sol.primal)
    Xf = np.stack([v[i:i + 7] for i in fine.node0])
    np.testing.assert_array_equal(Xf[0::2], sol.X)
    np.testing.assert_array_equal(Xf[1::2], sol.Xm)
    np.testing.assert_array_equal(v[fine.h_idx], sol.primal[coarse.h_idx])
    with pytest.raises(ValueError):
        refine_primal(coarse, coarse, sol.primal)


def test_coarsening_inverts_the_refinement_and_the_continued_check_keeps_the_solution(short_audit):
    """coarsen_primal(refine_primal(v)) is v (Hermite-Simpson halved: the fine nodes are the coarse
    nodes and midpoints); the refined solve continued warm (`Verifier.refined_solve`, issue #25)
    stays with the coarse solution's optimum, and brought back it re-converges on the task mesh
    to the same objective; the refined solve is reused by the audit (the same object)."""
    task, ev, rec, _ = short_audit
    v = vf.Verifier(task, ev.ocp)
    sol = rec.solutions[0]
    up = refine_primal(ev.ocp, v.fine, sol.primal)
    back = coarsen_primal(v.fine, ev.ocp, up)
    np.testing.assert_array_equal(back[ev.ocp.node0[:, None] + np.arange(8)], sol.primal[ev.ocp.node0[:, None] + np.arange(8)])
    np.testing.assert_array_equal(back[ev.ocp.mid0[:, None] + np.arange(8)], sol.primal[ev.ocp.mid0[:, None] + np.arange(8)])
    np.testing.assert_array_equal(back[ev.ocp.h_idx], sol.primal[ev.ocp.h_idx])
    fine = v.refined_solve(rec.W, sol)  # this coarse mesh's own error in the objective is 0.1 %
    assert fine.success and fine.objective == pytest.approx(sol.objective, rel=1e-2)
    assert v.refined_solve(rec.W, sol) is fine
    again = v.coarsened_solve(rec.W, fine)
    assert again.success and again.objective == pytest.approx(sol.objective, rel=1e-6)
    a = v.audit_state(0, rec.design, rec.W, sol)
    assert a.refined_terminal_cost == pytest.approx(fine.terminal_cost) and a.refined_objective_change is not None


@pytest.mark.slow
def test_the_continued_check_passes_two_states_the_cold_check_failed():
    """Issue #25, item 1: perching Fixed state 1 and nested state 3 of the Hermite-Simpson bench
    (committed scored solutions, tests/data) moved by -10.7 % and -13.5 % under the check's
    cold re-solve; continued, each moves by at most 0.5 %."""
    import json
    from pathlib import Path
    from codesign.bench.journal import load_solutions
    from codesign.task import load_task
    data = Path(__file__).parent / "data"
    states = json.loads((data / "refinement_states.json").read_text())
    task = load_task("perching").with_overrides(transcription="hermite-simpson", segments=4, cold_levels=3,
                                                cold_degree=0, fit_alpha_deg=0.0, fit_n_alpha=0, degree_alpha=20)
    ev = Evaluator(task)
    v = vf.Verifier(task, ev.ocp)
    for name, st in states.items():
        assert task.fingerprint() == st["task_fingerprint"], name
        W, _, _ = ev.design_maps(np.asarray(st["design"]))
        sol = load_solutions(data / f"{name}.npz")[0]
        a = v.audit_state(st["state"] - 1, np.asarray(st["design"]), W, sol)
        assert a.checks["refined_converged"] and abs(a.refined_change) <= 0.005, (name, a.refined_change)


def test_the_short_mesh_is_uniform_and_sequenced(short_audit):
    """The task files' kind of mesh: uniform steps (one free duration), segments per step,
    cold starts solved first on the coarser level of the Evaluator's ladder."""
    task, ev, rec, report = short_audit
    o = task.ocp
    assert [l.segments for l in ev.ladder] == [o.segments // 2, o.segments] and ev.ladder[-1] is ev.ocp
    for sol in rec.solutions:
        assert sol.X.shape == (o.horizon * o.segments + 1, 7) and sol.h.shape == (o.horizon * o.segments,)
        np.testing.assert_allclose(sol.h, sol.h[0], rtol=1e-8)
    assert report.mesh == {"horizon": o.horizon, "segments": o.segments, "intervals": o.horizon * o.segments,
                           "refined_segments": 2 * o.segments, "h_min": o.h_min, "h_max": o.h_max,
                           "start_steps": []}


# ------------------------------------------------------------------ the aerodynamic checks
@pytest.mark.slow  # tens of CPU s: `make test-slow` (README, "Tests")
def test_the_reference_check_catches_a_biased_surrogate(short_evaluator, naca_record):
    """A surrogate whose CL is 0.5 too high and CD half (a deliberately biased fit of NACA 4412)
    flies its manoeuvres on lift NeuralFoil does not give: re-solved under NeuralFoil itself
    the terminal costs move by far more than [verify] reference_change_max, where the task's
    own fit stays within it (the short mesh's other checks fail either way)."""
    ev, task = short_evaluator, short_evaluator.task.with_overrides(**SHORT_REFERENCE)
    W = naca_record.W
    biased = W.reshape((3,) + task.surrogate.shape).copy()
    biased[0, 0, 0] += 0.5  # T_0 T_0: CL + 0.5 inside the envelope
    biased[1] *= 0.5        # and half the drag
    biased = biased.ravel()
    sols = [ev.ocp.solve(biased, s.x0, s, warm=True) for s in naca_record.solutions]
    assert all(s.success for s in sols)
    verifier = vf.Verifier(task, ev.ocp, model_ocp=lambda: ev.model_ocp)
    honest = verifier.audit(geometry.NACA4412, W, naca_record.solutions, refine=False, reference=True)
    wrong = verifier.audit(geometry.NACA4412, biased, sols, refine=False, reference=True)
    limit = task.verify.reference_change_max
    assert honest.reference_checked and abs(honest.phi_reference_change) <= limit
    assert abs(wrong.phi_reference_change) > 1.5 * limit and not wrong.passed
    for s in wrong.states:
        assert s.checks["reference_converged"] and s.reference_status in ("Solve_Succeeded", "Solved_To_Acceptable_Level")
        assert s.neuralfoil_replay_terminal_cost is not None
    d = wrong.to_dict()
    for key in ("phi_reference", "phi_reference_change", "phi_neuralfoil_replay", "reference_checked"):
        assert key in d
    for key in ("reference_terminal_cost", "reference_change", "neuralfoil_replay_terminal_cost"):
        assert key in d["states"][0]


# under `make test-slow` (issue #25 kept the default suite under 5 minutes): the audit under NeuralFoil (23 s); the scoring rule's reference stage test audits with NeuralFoil too
@pytest.mark.slow
def test_a_neuralfoil_solution_is_audited_with_neuralfoil(short_evaluator, naca_record):
    """A solution solved under the reference model: the integrator flies NeuralFoil (its replay
    matches the solver's cost as closely as the surrogate's own solution's does under the
    surrogate), and its coefficients match the neuralfoil package at the collocation points."""
    ev, task = short_evaluator, short_evaluator.task.with_overrides(**SHORT_REFERENCE)
    sol = ev.solve_under("reference", geometry.NACA4412, naca_record.solutions[0].x0, naca_record.solutions[0])
    assert sol.success
    v = vf.Verifier(task, ev.ocp)
    a = v.audit_state(0, geometry.NACA4412, None, sol, refine=True, model="reference")
    b = v.audit_state(0, geometry.NACA4412, naca_record.W, naca_record.solutions[0], refine=False)
    assert a.model == "reference" and a.refined_terminal_cost is None and "refined_converged" not in a.checks
    assert abs(a.replay_change) < max(2 * abs(b.replay_change), 1e-3)
    e = a.surrogate_errors
    assert e["n_points"] > 0 and e["cl_rms"] < 1e-6 and e["cm_rms"] < 1e-6 and e["cd_rel_rms"] < 1e-5
    # the task solution's own surrogate is not NeuralFoil to that accuracy
    assert b.surrogate_errors["cl_rms"] > 1e-3
