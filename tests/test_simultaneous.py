"""The simultaneous strategy: the design linearisation against central differences of the fit,
the joint NLP at r = 0 against the separate OCPs, and the trust region's accept / reject on the
short task. (Its conformance run, same-seed trace and resume are in test_strategies, slow.)"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from codesign.aero import aerodynamics as aero
from codesign import geometry
from codesign.bench import journal
from codesign.evaluator import BUDGET_CUT, JointStep
from codesign.task import load_task
from codesign.strategies.simultaneous import SimultaneousStrategy, merit, trust_region_update


@pytest.fixture(scope="module")
def linearisation(short_task):
    return aero.design_linearisation(geometry.NACA4412, short_task)


def test_design_linearisation_matches_central_differences_of_the_fit(short_task, linearisation):
    W, J, g, G = linearisation
    W0, g0, _ = aero.task_maps(geometry.NACA4412, short_task)
    assert np.array_equal(W, np.asarray(W0).ravel()) and np.array_equal(g, np.asarray(g0))
    for j in range(geometry.N_PARAMS):
        h = 1e-4 * geometry.SEARCH_SPREAD[j]
        e = np.zeros(geometry.N_PARAMS)
        e[j] = h
        Wp, gp, _ = aero.task_maps(geometry.NACA4412 + e, short_task)
        Wm, gm, _ = aero.task_maps(geometry.NACA4412 - e, short_task)
        dW = (np.asarray(Wp).ravel() - np.asarray(Wm).ravel()) / (2 * h)
        dg = (np.asarray(gp) - np.asarray(gm)) / (2 * h)
        assert np.linalg.norm(J[:, j] - dW) <= 1e-5 * np.linalg.norm(dW), j
        assert np.allclose(G[:, j], dg, rtol=1e-5, atol=1e-8 * np.abs(dg).max()), j


def test_joint_nlp_at_zero_radius_reproduces_the_4_separate_ocps(linearisation):
    """The short mesh with the perching task's 4 initial states (the short task has 2)."""
    from conftest import short_perching
    from codesign.evaluator import Evaluator

    ev = Evaluator(short_perching(initial_states=load_task("perching").ocp.initial_states))
    naca_record = ev.evaluate(geometry.NACA4412)
    assert naca_record.ok and len(naca_record.solutions) == 4
    W, (_, J, g, G) = naca_record.W, linearisation  # the fit does not depend on the states
    assert np.array_equal(W, linearisation[0])
    ev.prepare_joint()
    tol = 1e-10
    separate = [ev.ocp.solve(W, s.x0, s, warm=True, tol=tol) for s in naca_record.solutions]
    assert all(s.success for s in separate)
    zero = np.zeros(geometry.N_PARAMS)
    js = ev._joint.solve(W, J, g, G, naca_record.solutions, zero, zero, rho=1e4, tol=tol)
    assert js.success and np.array_equal(js.d, zero)
    for sep, joint, obj in zip(separate, js.solutions, js.objectives):
        assert obj == pytest.approx(sep.objective, rel=1e-8)
        assert joint.objective == obj and joint.terminal_cost == pytest.approx(sep.terminal_cost, rel=1e-6)
        assert np.max(np.abs(joint.primal - sep.primal)) < 1e-4  # a flat valley: the objective is the check
    assert js.model == pytest.approx(np.mean([s.objective for s in separate]), rel=1e-8)


def _step(ev, strategy):
    """Ask the strategy, answer with the Evaluator as the runner would, tell it; -> (request, record)."""
    req = strategy.ask()[0]
    rec = ev.evaluate(req.design, start=req.start, joint=req.joint)
    strategy.tell([req], [rec])
    return req, rec


def test_one_accepted_step_lowers_the_mean_objective(short_evaluator, short_task):
    s = SimultaneousStrategy(short_task, radius=0.5)
    first, cold = _step(short_evaluator, s)
    assert first.joint is None and s.accepted is cold and cold.ok
    req, rec = _step(short_evaluator, s)
    assert req.joint == JointStep(0.5, 1e4) and req.start is cold
    assert rec.mode == "joint" and rec.joint["origin"] == cold.design and rec.design != cold.design
    assert np.max(np.abs(np.asarray(rec.design) - cold.design) / geometry.SEARCH_SPREAD) <= 0.5 + 1e-9
    info = s.trace_info[-1]
    assert info["accepted"] and info["ratio"] > s.eta and s.accepted is rec
    assert rec.objective < cold.objective
    assert rec.joint["model_merit"] < merit(cold, s.rho)  # the model predicted the decrease
    # the record travels through the journal with its account (a resumed run checks "origin")
    assert journal.record_from_json(journal.record_to_json(rec)).joint == journal.json_safe(rec.joint)


def test_a_step_with_a_tiny_ratio_is_rejected_and_shrinks_the_radius(short_evaluator, short_task):
    s = SimultaneousStrategy(short_task, radius=0.5)
    _, cold = _step(short_evaluator, s)
    req = s.ask()[0]
    rec = short_evaluator.evaluate(req.design, start=req.start, joint=req.joint)
    pred = merit(cold, s.rho) - rec.joint["model_merit"]
    # the same step, its outcome made to realise 1e-3 of the predicted decrease
    shift = (merit(cold, s.rho) - 1e-3 * pred) - merit(rec, s.rho)
    worse = replace(rec, states=[replace(st, objective=st.objective + shift) for st in rec.states])
    assert merit(cold, s.rho) - merit(worse, s.rho) == pytest.approx(1e-3 * pred, rel=1e-6)
    s.tell([req], [worse])
    info = s.trace_info[-1]
    assert not info["accepted"] and info["ratio"] == pytest.approx(1e-3, rel=1e-6)
    assert s.accepted is cold and s.radius == pytest.approx(0.25 * min(info["step"], 0.5))
    assert s.ask()[0].joint.radius == s.radius


def test_trust_region_update_rules():
    assert trust_region_update(0.9, 1.0, 1.0) == (True, 2.0)  # very good, on the boundary: grow
    assert trust_region_update(0.9, 1.0, 0.5) == (True, 1.0)  # very good, inside: keep
    assert trust_region_update(0.5, 1.0, 1.0) == (True, 1.0)
    assert trust_region_update(0.2, 1.0, 0.4) == (True, 0.1)  # accepted, but the model was poor
    assert trust_region_update(0.05, 1.0, 1.0) == (False, 0.25)
    assert trust_region_update(float("nan"), 1.0, 0.0) == (False, 0.25)  # a failed step
    assert trust_region_update(0.9, 6.0, 6.0, radius_max=8.0) == (True, 8.0)


def test_a_joint_step_needs_a_converged_start(short_evaluator, naca_record):
    with pytest.raises(ValueError, match="start record"):
        short_evaluator.evaluate(geometry.NACA4412, start=None, joint=JointStep(0.5))
    other = np.asarray(naca_record.design) + 0.01 * geometry.SEARCH_SPREAD
    with pytest.raises(ValueError, match="start record of its design"):
        short_evaluator.evaluate(other, start=naca_record, joint=JointStep(0.5))
    with pytest.raises(ValueError, match="radius"):
        JointStep(-1.0)


def test_a_joint_solve_stops_at_its_cpu_cap_as_a_recorded_failure(short_evaluator, naca_record, short_task):
    rec = short_evaluator.evaluate(geometry.NACA4412, start=naca_record, joint=JointStep(0.5, max_cpu_s=1e-9))
    assert rec.error == "joint NLP: User_Requested_Stop" and rec.states == [] and not rec.ok
    assert rec.design == naca_record.design and rec.joint["origin"] == naca_record.design
    s = SimultaneousStrategy(short_task, radius=0.5)
    s.tell([], [naca_record])
    s.tell([s.ask()[0]], [rec])
    assert s.accepted is naca_record and not s.trace_info[-1]["accepted"] and s.radius == 0.125


def test_a_joint_solve_stopped_by_the_allowance_is_a_cut(short_evaluator, naca_record):
    """The evaluation's CPU allowance (the runner's budget left) stopping the joint NLP is a cut
    (charged, never journaled or told), not a failed step the strategy would shrink on."""
    rec = short_evaluator.evaluate(geometry.NACA4412, start=naca_record, joint=JointStep(0.5), max_cpu_s=1e-9)
    assert rec.budget_cut and rec.error is None and not rec.ok and np.isnan(rec.cost)
    assert [s.status for s in rec.states] == [BUDGET_CUT] * len(naca_record.states)
    assert rec.joint["status"] == "User_Requested_Stop"


@pytest.mark.slow  # 5-9 CPU s; the default suite is near its 5-minute limit on this machine
def test_a_step_rejected_for_its_constraints_is_retried_with_a_second_order_correction(
        short_evaluator, short_task):
    """The same step's outcome made to violate the L/D margin by 0.05 more than its linearisation
    said: rejected, the radius kept, the next step asks for the observed error as a shift of the
    linearised constraints (and the Evaluator applies it); a second rejection then shrinks."""
    s = SimultaneousStrategy(short_task, radius=0.5)
    _, cold = _step(short_evaluator, s)
    req = s.ask()[0]
    rec = short_evaluator.evaluate(req.design, start=req.start, joint=req.joint)
    g = np.asarray(rec.joint["model_g"])
    g[1] = 0.05  # the L/D margin violated
    bad = replace(rec, g=g.tolist())
    s.tell([req], [bad])
    info = s.trace_info[-1]
    assert not info["accepted"] and info["second_order_correction"] and s.radius == 0.5
    shift = np.asarray(s.g_shift)
    assert shift == pytest.approx(g - np.asarray(rec.joint["model_g"]), abs=1e-12) and shift[1] > 0
    retry = s.ask()[0]
    assert retry.joint.g_shift == s.g_shift and retry.joint.radius == 0.5 and retry.start is cold
    again = short_evaluator.evaluate(retry.design, start=retry.start, joint=retry.joint)
    assert again.joint["g_shift"] == list(s.g_shift)
    assert np.asarray(again.joint["model_g"])[1] <= 1e-6  # the corrected linearisation is satisfied
    worse = replace(again, states=[replace(st, objective=st.objective + 100.0) for st in again.states])
    s.tell([retry], [worse])
    assert not s.trace_info[-1]["accepted"] and not s.trace_info[-1]["second_order_correction"]
    assert s.radius < 0.5 and s.g_shift is None
