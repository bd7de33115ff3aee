"""The OCP under a batched wing model (`codesign.inner.model_ocp`) against the task's own OCP: with the
task surrogate as the batched model it is the same NLP, so its constraint values, Jacobian and
Hessian of the Lagrangian must be CasADi's, and its solution the task OCP's."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from codesign.aero import aerodynamics as aero
from codesign import geometry
from codesign.inner.model_ocp import ModelOCP


@pytest.fixture(scope="module")
def setup(short_evaluator):
    ev = short_evaluator
    W, _, _ = ev.design_maps(geometry.NACA4412)
    model = aero.surrogate_model(W, ev.task.envelope, ev.task.surrogate)
    return ev, ModelOCP(ev.ocp), model, W


def _dense(fn, *args):
    out = fn(*args)
    return [np.asarray(ca.DM(o).full()) for o in (out if isinstance(out, (tuple, list)) else [out])]


def test_derivatives_are_the_task_nlps(setup, naca_record):
    """At a perturbed point of a solution, with random multipliers: g, dg/dv and the Hessian of
    the Lagrangian assembled from the model's blocks equal CasADi's for the task NLP."""
    ev, mo, model, W = setup
    sol = naca_record.solutions[0]
    rng = np.random.default_rng(0)
    v = sol.primal + 1e-3 * rng.standard_normal(sol.primal.shape)
    lam_g = rng.standard_normal(len(ev.ocp.lbg))
    p = np.concatenate([W, ev.ocp.target(sol.x0)])
    g_task, J_task = _dense(ev.ocp.nlp_function("nlp_jac_g"), v, p)
    H_task = _dense(ev.ocp.nlp_function("nlp_hess_l"), v, p, 1.0, lam_g)[0]
    solver = mo._solver
    mo.model = model
    try:
        g, J = _dense(solver.get_function("nlp_jac_g"), v, p)
        H = _dense(solver.get_function("nlp_hess_l"), v, p, 1.0, lam_g)[0]
    finally:
        mo.model = None
    np.testing.assert_allclose(g, g_task, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(J, J_task, rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(np.triu(H), np.triu(H_task), rtol=1e-8, atol=1e-8)


def test_solution_under_the_task_model_is_the_task_ocps(setup, naca_record):
    """Started from a task solution, the model OCP with the task surrogate converges to the task
    OCP's own solution: objective to 1e-8; states to 5e-5, the spread of two IPOPT solves to the
    task's tolerance 1e-6 along this flat valley (the same NLP evaluated in another order)."""
    ev, mo, model, W = setup
    for sol in naca_record.solutions:
        start = ev.ocp.solve(W, sol.x0, sol, warm=True)
        moved = mo.solve(model, sol.x0, start)
        assert moved.success, moved.status
        assert moved.extras["model"] == aero.TASK
        assert abs(moved.objective - start.objective) <= 1e-8 * abs(start.objective)
        np.testing.assert_allclose(moved.X, start.X, atol=5e-5)
        assert mo.mismatch(model, moved) < 1e-8


def test_neuralfoil_solution_satisfies_neuralfoil(setup, naca_record):
    """Under the reference model the solution's lifted coefficients are NeuralFoil's (to IPOPT's
    tolerance) and its terminal cost differs from the surrogate's solution."""
    ev, mo, _, W = setup
    sol = naca_record.solutions[1]
    ref = aero.reference_model(geometry.NACA4412, ev.task)
    out = mo.solve(ref, sol.x0, sol)
    assert out.success, out.status
    assert mo.mismatch(ref, out) < 1e-6
    assert out.extras["model"] == aero.REFERENCE and set(out.extras["model_calls"]) == {"value", "jacobian", "hessian"}
    assert out.terminal_cost != pytest.approx(sol.terminal_cost, rel=1e-6)


def test_start_must_be_converged(setup):
    ev, mo, model, _ = setup
    failed = ev.ocp._failed(np.zeros(7), "x", 0.0)
    with pytest.raises(ValueError, match="converged"):
        mo.solve(model, np.zeros(7), failed)
