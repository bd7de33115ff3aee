"""nested-sqp's upper level (SLSQP through ask/tell) on a closed-form problem: a quadratic Phi
with one active linear constraint, whose constrained minimum is known exactly. Fake records,
no OCP: what is checked is the wiring (scaling, the constraint's sign and Jacobian, bounds,
restarts, the thread's hand-over), not the OCPs' gradients (test_sensitivity does those)."""

from __future__ import annotations

import dataclasses
import gc
import threading
import time

import numpy as np
import pytest

from codesign import geometry
from codesign import strategies as strat
from codesign.evaluator import StateResult
from codesign.strategies import nested_sqp

from conftest import short_perching

N_G = 11  # the Evaluator's constraint vector: confidence, L/D, 8 thickness margins, TE


def quadratic_problem():
    """Phi = 15 + |(psi - c) / s|^2 (s: nested-sqp's scale, so the problem is round in
    SLSQP's variables), g_0 = a . (psi - NACA) - b <= 0 active at the optimum (the other 10
    constraints constant and slack). Returns (evaluate(design, like) -> record, psi*): psi* the
    projection of c onto a . (x - NACA) = b - margin in the metric of s."""
    s2 = nested_sqp.SCALE ** 2
    rng = np.random.default_rng(3)
    c = geometry.NACA4412 + 0.01 * rng.standard_normal(18)
    c[17] = 0.004
    a = rng.standard_normal(18)
    a[17] = 0.0
    b = 0.5 * float(a @ (c - geometry.NACA4412))          # c itself is infeasible: the constraint binds
    if b < 0:
        a, b = -a, -b
    # row 0 stands for an envelope row: SLSQP keeps ENVELOPE_MARGIN to spare on it
    bm = b - nested_sqp.ENVELOPE_MARGIN
    star = c - (float(a @ (c - geometry.NACA4412)) - bm) / float(a @ (s2 * a)) * s2 * a

    def evaluate(design, like):
        psi = np.asarray(design, dtype=float)
        phi = 15.0 + float(np.sum((psi - c) ** 2 / s2))
        g = np.full(N_G, -1.0)
        g[0] = float(a @ (psi - geometry.NACA4412)) - b
        jac = np.zeros((N_G, 18))
        jac[0] = a
        state = StateResult(0, "Solve_Succeeded", True, phi, phi, 1, 0.0, "warm", 1.0)
        return dataclasses.replace(like, design=psi.tolist(), cost=phi, states=[state], g=g.tolist(),
                                   feasible=bool(np.all(g <= 1e-9)), grad=2.0 * (psi - c) / s2, g_jac=jac,
                                   grad_states=[0], error=None)

    return evaluate, star


def drive(s, evaluate, like, limit=300):
    """ask / tell until the strategy stops; returns the designs it asked for, in order."""
    asked = []
    while len(asked) < limit:
        reqs = s.ask()
        if reqs is None:
            return asked
        assert len(reqs) == 1 and reqs[0].gradient
        asked.append(reqs[0].design)
        s.tell(reqs, [evaluate(reqs[0].design, like)])
    raise AssertionError("nested-sqp did not stop")


def test_reaches_the_constrained_minimum(naca_record):
    """SLSQP converges to psi* (the minimum with the margin kept on the row-0 constraint); the
    best feasible design (by the Evaluator's g <= 0, without the margin) is at least as good."""
    evaluate, star = quadratic_problem()
    task = short_perching()
    s = strat.create("nested-sqp", task, evaluations=300)
    asked = drive(s, evaluate, naca_record)
    assert len(asked) < 300 and s.runs and "Optimization terminated successfully" in s.runs[0], s.runs
    # converged (ftol 1e-4 on Phi): the last iterate's Phi near Phi(psi*), and the iterate near
    # psi* (0.02 of a spread, from 1.6 at NACA 4412), on the constraint's feasible side
    last = evaluate(asked[-1], naca_record)
    assert abs(last.cost - evaluate(star, naca_record).cost) < 1e-3 and last.feasible
    assert np.abs((asked[-1] - star) / nested_sqp.SCALE).max() < 0.02
    assert s.best_record.feasible and s.best_record.cost <= last.cost
    # the first request is NACA 4412 itself, cold (no start yet)
    s2 = strat.create("nested-sqp", task)
    first = s2.ask()[0]
    np.testing.assert_array_equal(first.design, geometry.NACA4412)
    assert first.start is None


def test_stops_at_its_evaluation_cap_and_stays_in_the_box(naca_record):
    evaluate, _ = quadratic_problem()
    task = short_perching()
    lower, upper = task.design_box()
    s = strat.create("nested-sqp", task, evaluations=5)
    seen = []
    while (reqs := s.ask()) is not None:
        seen.append(reqs[0].design)
        assert np.all(reqs[0].design >= lower) and np.all(reqs[0].design <= upper)
        s.tell(reqs, [evaluate(reqs[0].design, naca_record)])
    assert len(seen) == 5 and s.runs[-1] == "evaluation cap"
    assert s.trace_info[-1]["ended"] == "evaluation cap" and s.trace_info[-1]["requests"] == 5


def test_a_failed_record_is_a_high_flat_value(naca_record):
    failed = dataclasses.replace(naca_record, cost=float("nan"), grad=None,
                                 states=[dataclasses.replace(st, converged=False) for st in naca_record.states])
    phi, grad, g, jac = nested_sqp.upper_values(failed)
    assert phi == nested_sqp.FAILED_PHI and not grad.any()
    np.testing.assert_array_equal(g, naca_record.g)
    assert jac.shape == (len(naca_record.g), 18)


def test_the_slsqp_thread_ends_with_the_strategy(naca_record):
    """A run the budget stops leaves SLSQP waiting for a record; collecting the strategy ends it."""
    s = strat.create("nested-sqp", short_perching())
    s.ask()
    threads = [t for t in threading.enumerate() if t.name.startswith("slsqp-") and t.is_alive()]
    assert threads
    del s
    gc.collect()
    deadline = time.monotonic() + 5.0
    while any(t.is_alive() for t in threads) and time.monotonic() < deadline:
        time.sleep(0.01)
    assert not any(t.is_alive() for t in threads)
