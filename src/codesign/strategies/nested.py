"""Nested: the paper's gradient-based co-design (Adam on the augmented Lagrangian).

The search starts at the seed's start (`Strategy.perturbed_start`, `geometry.seeded_start`:
NACA 4412 plus a Gaussian of 1e-3 x `geometry.SEARCH_SPREAD`; seed 0 is NACA 4412 itself). The
path is sensitive to rounding (reports/NOTES.md), so the bench runs it on every seed, as a
sample, like a stochastic strategy's.

Each upper iteration asks for one evaluation of the current design with its gradient
(implicit differentiation of every OCP, chain rule through the surrogate fit), warm-started
from the previous iterate's OCP solutions. With g(psi) <= 0 the upper constraints and
nu >= 0 their multipliers, the augmented Lagrangian (paper, "Algorithm") is

    L = Phi + nu^T max(0, g) + mu/2 ||max(0, g)||^2,

minimised by Adam (optax) with an exponentially decaying step, lr 0.01 x 0.99^k; after each
iteration nu <- max(0, nu + mu g) (grows with the violation, relaxes when satisfied).
Each step is projected (clipped) back into the task's design box (`Strategy.lower` / `upper`:
the geometry sanity box with TE thickness in the task file's [design] bounds, [0, 0.01]).
A state whose OCP fails even after the evaluator's cold retry is skipped for that
iteration's gradient (recorded in `trace_info`); an iteration where every state fails makes
no step and restarts cold.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import optax

from ..evaluator import EvaluationRecord
from . import Request, Strategy


class NestedStrategy(Strategy):
    """Adam on the augmented Lagrangian with implicit gradients through the OCPs."""

    deterministic = False  # the seed perturbs the start: each seed is one sample of the path
    perturbed_start = True
    uses_gradient = True

    def __init__(self, *args: Any, lr: float = 0.01, decay: float = 0.99, mu: float = 10.0,
                 iterations: int = 80, **kwargs: Any):
        super().__init__(*args, **kwargs)
        self.psi = self.start.copy()
        self.mu = float(mu)
        self.iterations = int(iterations)
        self.schedule = optax.exponential_decay(lr, transition_steps=1, decay_rate=decay)
        self.opt = optax.adam(self.schedule)
        self.opt_state = self.opt.init(self.psi)
        self.nu: np.ndarray | None = None
        self.k = 0
        self.last: EvaluationRecord | None = None
        self.trace_info: list[dict[str, Any]] = []

    def ask(self) -> list[Request] | None:
        if self.k >= self.iterations:
            return None
        return [Request(self.psi.copy(), start=self.last, gradient=True)]

    def tell(self, requests: list[Request], records: list[EvaluationRecord]) -> None:
        rec = records[0]
        self.observe([rec])
        g = np.asarray(rec.g, dtype=float)
        if self.nu is None:
            self.nu = np.zeros_like(g)
        viol = np.maximum(0.0, g)
        costs = [s.cost for s in rec.states if s.converged]
        phi = float(np.mean(costs)) if costs else float("nan")
        lagrangian = phi + float(self.nu @ viol) + 0.5 * self.mu * float(viol @ viol)
        info: dict[str, Any] = {"iteration": self.k, "phi": phi, "lagrangian": lagrangian,
                                "max_violation": float(viol.max(initial=0.0)),
                                "g": g.round(8).tolist(),
                                "skipped_states": [i for i in range(len(rec.states)) if i not in rec.grad_states],
                                "grad_errors": rec.grad_errors,
                                "lr": float(self.schedule(self.k)), "step_norm": 0.0}
        if rec.grad is None or rec.g_jac is None:
            self.last = None  # every OCP failed: no step, restart the next iteration cold
        else:
            weights = np.where(g > 0, self.nu + self.mu * viol, 0.0)
            grad_l = np.asarray(rec.grad) + np.asarray(rec.g_jac).T @ weights
            updates, self.opt_state = self.opt.update(grad_l, self.opt_state, self.psi)
            # projected step: back into the task's design box (the Evaluator refuses outside)
            new = np.clip(np.asarray(optax.apply_updates(self.psi, updates)), self.lower, self.upper)
            info["step_norm"] = float(np.linalg.norm(new - self.psi))
            info["grad_norm"] = float(np.linalg.norm(grad_l))
            self.psi = new
            self.last = rec
        self.nu = np.maximum(0.0, self.nu + self.mu * g)
        info["multipliers"] = self.nu.round(6).tolist()
        self.trace_info.append(info)
        self.k += 1
