"""nested-inexact: nested's upper loop, each warm evaluation's inner solves capped (issue #23).
The conformance suite (tests/test_strategies.py) runs it through the runner under `make test-slow`."""

from __future__ import annotations

import numpy as np
import pytest

from codesign import strategies as strat
from codesign.inner.ocp import WarmStop


def test_first_iterate_is_exact_then_every_step_is_tracked(short_task, short_evaluator):
    """The first request has nothing to track (a cold, exact evaluation); each later one
    warm-starts from the last record with the strategy's WarmStop, and the step is nested's
    own at its smaller step (the same Adam update on the same record)."""
    s = strat.create("nested-inexact", short_task, inner_iterations=5, inner_obj_change=1e-4)
    n = strat.create("nested", short_task, lr=0.002, decay=0.998)  # nested-inexact's steps
    first = s.ask()
    assert len(first) == 1 and first[0].warm_stop is None and first[0].start is None and first[0].gradient
    np.testing.assert_array_equal(first[0].design, n.ask()[0].design)
    rec = short_evaluator.evaluate(first[0].design, gradient=True)
    assert rec.ok and rec.grad is not None
    s.tell(first, [rec])
    n.tell(n.ask(), [rec])
    second = s.ask()
    assert second[0].start is rec and second[0].warm_stop == WarmStop(obj_change=1e-4, max_iter=5, newton=3, constr_viol=1e-5)
    np.testing.assert_array_equal(second[0].design, n.ask()[0].design)
    tracked = short_evaluator.evaluate(second[0].design, start=rec, gradient=True, warm_stop=second[0].warm_stop)
    assert tracked.mode == "inexact" and tracked.grad is not None
    assert all(st.iterations <= 5 for st in tracked.states if st.path == "warm")
    assert all(st.path in ("newton", "warm", "warm+") for st in tracked.states), [st.path for st in tracked.states]


def test_refuses_a_bad_inner_setting(short_task):
    with pytest.raises(ValueError, match="at least 1"):
        strat.create("nested-inexact", short_task, inner_iterations=0)
    assert strat.create("nested-inexact", short_task).iterations == 400
