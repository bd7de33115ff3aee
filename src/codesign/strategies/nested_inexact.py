"""Nested, inexact: the paper's upper loop on inner solutions that are tracked, not re-converged.

The bilevel methods of machine learning (approximate implicit differentiation with
warm-started inner solvers) take each outer step on an inner solution that has only been
moved a little towards the new design's optimum. Here every upper iteration is the nested
method's (`strategies.nested`: Adam on the augmented Lagrangian

    L = Phi + nu^T max(0, g) + mu/2 ||max(0, g)||^2,

lr_k = lr x decay^k, nu <- max(0, nu + mu g), each step projected into the design box), with
steps a fifth of nested's (lr 0.002, decay 0.998 over 400 iterations: the same path length as
nested's 0.01, 0.99 over 80), so that each state's last solution is near the new optimum,
and each state tracked rather than re-solved (`codesign.evaluator.WarmStop`, the solver's
`codesign.inner.ocp.WarmStop`): first up to `newton_steps` Newton steps of the KKT system on the
last solution's active set, with a proximal weight `prox` on the primal block (one real-time
iteration each, on the KKT matrix the implicit gradient factorises anyway), kept at the first
point feasible to `feasible_to` = 1e-5 (IPOPT's converged solutions are feasible to 3-7e-7 here,
its own acceptance is 1e-4); failing that, IPOPT warm for `inner_iterations` iterations at most,
or until the objective has stalled (relative change below `inner_obj_change` for 3 iterations
running), at a point feasible to `feasible_to`. The implicit
gradient is taken at that point: the KKT system's solution there, not at an optimum, which
is the approximation AID makes. Each iterate starts from the last one's tracked solutions,
so the inner problem keeps converging across the upper iterations while the design moves.

A warm solve that has not reached a feasible point in its iterations goes on from its last
iterate at the task's tolerance (the Evaluator's "warm+" path), and one that fails falls back
to the cold starts, as every warm solve does. The run's best
design is scored by the full rule like every other strategy's, so the inexactness never
reaches the table; the trace's Phi of an "inexact" row is its tracked solutions' cost.
"""

from __future__ import annotations

from typing import Any

from ..evaluator import WarmStop
from . import Request
from .nested import NestedStrategy


class NestedInexactStrategy(NestedStrategy):
    """Nested's Adam on the augmented Lagrangian, each evaluation's warm solves capped."""

    def __init__(self, *args: Any, newton_steps: int = 3, prox: float = 1.0, feasible_to: float = 1e-5,
                 inner_iterations: int = 8, inner_obj_change: float = 1e-5, lr: float = 0.002,
                 decay: float = 0.998, iterations: int = 400, **kwargs: Any):
        super().__init__(*args, lr=lr, decay=decay, iterations=iterations, **kwargs)
        self.warm_stop = WarmStop(obj_change=float(inner_obj_change), max_iter=int(inner_iterations),
                                  newton=int(newton_steps), prox=float(prox), constr_viol=float(feasible_to))

    def ask(self) -> list[Request] | None:
        requests = super().ask()
        if requests is None:
            return None
        # the first iterate has no solutions to track: its evaluation is cold, at the task's tolerance
        return [Request(r.design, start=r.start, gradient=True,
                        warm_stop=self.warm_stop if r.start is not None else None) for r in requests]
