"""Newton tracking of an OCP solution across a design change (issue #23): the tracker of
nested-inexact, `sensitivity.OCPSensitivity.newton_step` / `track`, against IPOPT's tight solve."""

from __future__ import annotations

import numpy as np
import pytest

from codesign import geometry
from codesign.inner.ocp import WarmStop


def test_newton_steps_track_a_small_design_change(short_evaluator, naca_record):
    """From NACA 4412's solutions, Newton steps of the KKT system at a design 1e-3 away reach
    a point feasible to the task's tol, closer to the new optimum (a tight IPOPT solve) than the
    old solution was, with the same terminal cost to 1e-4 (a feasible first step ends it);
    proximal steps reach 1e-5 in about as many steps."""
    ev = short_evaluator
    ev.prepare_gradient()
    d = geometry.NACA4412 + 0.001 * np.random.default_rng(3).standard_normal(18)
    d[17] = geometry.NACA4412[17]
    W2 = np.asarray(ev.design_maps(d)[0])
    for i, x0 in enumerate(ev.task.ocp.initial_states):
        base = naca_record.solutions[i]
        ref = ev.ocp.solve(W2, np.asarray(x0), base, warm=True, tol=1e-10)
        one = ev._sensitivity.newton_step(base, W2)
        tracked, cpu = ev._sensitivity.track(base, W2, 3, prox=0.0)  # plain Newton: to the task's tol
        assert ref.success and tracked is not None and tracked.extras["newton"] and cpu > 0
        p = np.concatenate([W2, ev.ocp.target(np.asarray(x0))])
        assert ev.ocp.violation(tracked.primal, p, *ev.ocp.bounds(np.asarray(x0))) <= ev.task.ocp.tol
        assert not one.success or tracked.iterations == 1
        assert tracked.terminal_cost == pytest.approx(ref.terminal_cost, rel=1e-4)
        assert np.max(np.abs(tracked.primal - ref.primal)) < np.max(np.abs(base.primal - ref.primal))
        # proximal steps (what nested-inexact takes) move less and are feasible to 1e-5 as soon
        prox, _ = ev._sensitivity.track(base, W2, 3, prox=1.0, feasible_to=1e-5)
        assert prox is not None and prox.iterations <= tracked.iterations + 1
        assert ev.ocp.violation(prox.primal, p, *ev.ocp.bounds(np.asarray(x0))) <= 1e-5
        assert prox.terminal_cost == pytest.approx(ref.terminal_cost, rel=1e-3)


@pytest.mark.slow  # an evaluation with gradient; the tracker itself is the test above
def test_an_evaluation_with_newton_tracking(short_evaluator, naca_record):
    """Request-level: a warm evaluation asking for Newton tracking solves every state by it
    (path "newton") at a small design change, in mode "inexact"."""
    d = geometry.NACA4412 + 0.001 * np.random.default_rng(3).standard_normal(18)
    d[17] = geometry.NACA4412[17]
    rec = short_evaluator.evaluate(d, start=naca_record, warm_stop=WarmStop(max_iter=8, newton=3, constr_viol=1e-5),
                                  gradient=True)
    assert rec.ok and rec.mode == "inexact" and rec.grad is not None
    assert [s.path for s in rec.states] == ["newton"] * len(rec.states)
