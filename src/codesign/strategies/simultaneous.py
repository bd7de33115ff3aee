"""Simultaneous (all-at-once) co-design: one NLP over the design and every trajectory per
outer iteration, globalised by a trust region (Herber & Allison 2019's simultaneous family).

At the accepted design psi_k, with its 4 converged OCP solutions, the Evaluator solves the
joint NLP (`codesign.inner.joint_nlp`, `Evaluator.joint_step`)

    min_{d, s, V_1..4}  m_k(d) = 1/4 sum_i f_i(V_i; W_k + J_k d) + rho sum_j s_j
    s.t.  each state's OCP constraints at W_k + J_k d,   g_k + G_k d <= s,  s >= 0,
          |d_j| <= r_k spread_j (`geometry.SEARCH_SPREAD`),  psi_k + d in the design box,

warm from psi_k's trajectories and multipliers, then evaluates psi_k + d (a fresh fit and 4
warm solves from the joint trajectories). f_i is the OCP objective (terminal plus running
cost: what the planner minimises), so the strategy's own objective is the mean OCP objective,
not Phi; its merit is the l1 penalty function M(psi) = mean_i f_i(psi) + rho sum_j max(0, g_j(psi)).
With the predicted decrease pred = M(psi_k) - m_k(d) and the actual one
ared = M(psi_k) - M(psi_k + d), the ratio q = ared / pred decides (Nocedal & Wright,
Algorithm 4.1): the step is accepted when q > eta; r shrinks to a quarter of the step when
q < 1/4 (or the step failed), and doubles (up to `radius_max`) when q > 3/4 and the step
reached the boundary. A step rejected because the upper constraints came out more violated
than their linearisation said (the L/D margin, NeuralFoil's, is the one that does) is first
tried again from the same design at the same radius with a second-order correction: the
linearisation's observed error e = g(psi_k + d) - (g_k + G_k d) added to it, g_k + e + G_k d <= s
(Nocedal & Wright, section 18.3; once per rejection); only when that step fails too does r
shrink. The search ends when r < `radius_min`, when the predicted decrease is below `ftol`
relative to M, or after `iterations` joint steps.

The first design is the seed's start (`Strategy.perturbed_start`, `geometry.seeded_start`:
NACA 4412 plus a Gaussian of 1e-3 x `geometry.SEARCH_SPREAD`, seed 0 NACA 4412 itself),
evaluated cold; like the nested method's, the path is sensitive to rounding, so the bench runs
it on every seed.

The joint solve is work inside an evaluation request (`Request.joint`), so the runner's
clock, journal and resume charge and replay it like any evaluation; it is capped by what is
left of the budget (`budget_left()`, `JointStep.max_cpu_s`), so a step never runs the budget
over by more than its warm evaluation. The best design is the
feasible, converged record of lowest mean OCP objective (the strategy's own objective); the
table scores it by Phi like every other strategy's.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..evaluator import EvaluationRecord, JointStep
from . import Request, Strategy


def merit(rec: EvaluationRecord, rho: float) -> float:
    """The l1 merit: mean OCP objective + rho x the summed violation of the upper constraints."""
    return rec.objective + rho * float(np.sum(np.maximum(np.asarray(rec.g, dtype=float), 0.0)))


def trust_region_update(ratio: float, radius: float, step: float, eta: float = 0.1,
                        radius_max: float = 8.0) -> tuple[bool, float]:
    """(accept, next radius) from the ratio of actual to predicted decrease (NaN: the step
    failed) and the step's size `step` (same units as the radius): Nocedal & Wright, Algorithm 4.1,
    the shrink taken from the step actually made when it was shorter than the radius."""
    if not np.isfinite(ratio) or ratio < 0.25:
        new = 0.25 * (min(step, radius) if np.isfinite(ratio) and step > 0 else radius)
    elif ratio > 0.75 and step >= 0.99 * radius:
        new = min(2.0 * radius, radius_max)
    else:
        new = radius
    return bool(np.isfinite(ratio) and ratio > eta), float(new)


class SimultaneousStrategy(Strategy):
    """Trust-region steps of the joint NLP over the design and the 4 trajectories."""

    deterministic = False  # the seed perturbs the start: each seed is one sample of the path
    perturbed_start = True
    uses_joint = True

    def __init__(self, *args: Any, radius: float = 1.0, radius_min: float = 1e-3, radius_max: float = 8.0,
                 eta: float = 0.1, rho: float = 1e4, ftol: float = 1e-7, iterations: int = 200,
                 **kwargs: Any):
        super().__init__(*args, **kwargs)
        if not (0 < radius_min <= radius <= radius_max and 0 <= eta < 0.25 and rho >= 0 and ftol >= 0):
            raise ValueError("simultaneous: need 0 < radius_min <= radius <= radius_max, 0 <= eta < 1/4, "
                             f"rho >= 0, ftol >= 0 (got radius {radius}, radius_min {radius_min}, "
                             f"radius_max {radius_max}, eta {eta}, rho {rho}, ftol {ftol})")
        self.radius, self.radius_min, self.radius_max = float(radius), float(radius_min), float(radius_max)
        self.eta, self.rho, self.ftol, self.iterations = float(eta), float(rho), float(ftol), int(iterations)
        self.accepted: EvaluationRecord | None = None
        #: the second-order correction of the next step's linearised constraints (None: none)
        self.g_shift: tuple[float, ...] | None = None
        self.k = 0
        self.done = False
        self.trace_info: list[dict[str, Any]] = []

    def ask(self) -> list[Request] | None:
        if self.done:
            return None
        if self.accepted is None:
            return [Request(self.start.copy())] if self.k == 0 else None
        if self.k > self.iterations or self.radius < self.radius_min:
            return None
        left = self.budget_left()  # the joint solve stops where the budget does (journaled, replayed)
        if left <= 0:
            return None
        return [Request(np.asarray(self.accepted.design), start=self.accepted,
                        joint=JointStep(self.radius, self.rho, None if not np.isfinite(left) else float(left),
                                        self.g_shift))]

    def observe(self, records: list[EvaluationRecord]) -> None:
        """Keep the feasible, converged record of lowest mean OCP objective (this strategy's
        objective; ties keep the earlier)."""
        for r in records:
            if r.ok and r.feasible and (self.best_record is None
                                        or r.objective < self.best_record.objective):
                self.best_record = r

    def _log(self, entry: dict[str, Any]) -> None:
        """One strategy-log entry; a number that is not finite is written as null (strict JSON)."""
        self.trace_info.append({k: None if isinstance(v, float) and not np.isfinite(v) else v
                                for k, v in entry.items()})

    def tell(self, requests: list[Request], records: list[EvaluationRecord]) -> None:
        rec = records[0]
        self.observe([rec])
        if self.accepted is None:  # the cold start at the seed's start (seed 0: NACA 4412)
            self.k = 1
            if rec.ok:
                self.accepted = rec
            self._log({"iteration": 0, "accepted": rec.ok, "objective": rec.objective,
                                    "merit": merit(rec, self.rho) if rec.ok else None, "phi": rec.cost,
                                    "radius": self.radius})
            return
        joint = rec.joint or {}
        m_k = merit(self.accepted, self.rho)
        pred = m_k - float(joint.get("model_merit", np.nan))
        ared = m_k - merit(rec, self.rho) if rec.ok else float("nan")
        ratio = ared / pred if np.isfinite(ared) and np.isfinite(pred) and pred > 0 else float("nan")
        step = float(joint.get("step_radius", 0.0))
        accept, new_radius = trust_region_update(ratio, self.radius, step, self.eta, self.radius_max)
        correct = False
        if not accept and rec.ok and self.g_shift is None and joint.get("model_g") is not None:
            g_new, g_lin = np.asarray(rec.g, dtype=float), np.asarray(joint["model_g"], dtype=float)
            # the constraints, not the objective, were mispredicted: correct them, keep the radius
            correct = bool(np.sum(np.maximum(g_new, 0.0)) > np.sum(np.maximum(g_lin, 0.0)) + 1e-9)
            if correct:
                new_radius = self.radius
                self.g_shift = tuple(float(v) for v in g_new - g_lin)
        if not correct:
            self.g_shift = None
        self._log({"iteration": self.k, "radius": self.radius, "step": step, "predicted": pred,
                                "actual": ared, "ratio": ratio, "accepted": accept, "objective": rec.objective,
                                "merit": merit(rec, self.rho) if rec.ok else None, "phi": rec.cost,
                                "joint_status": joint.get("status"), "joint_iterations": joint.get("iterations"),
                                "joint_cpu_s": joint.get("cpu_s"), "next_radius": new_radius,
                                "second_order_correction": correct})
        # converged: the model predicts (next to) nothing from the accepted design
        if np.isfinite(pred) and pred <= self.ftol * max(1.0, abs(m_k)) and joint.get("success"):
            self.done = True
        if accept:
            self.accepted = rec
        self.radius = new_radius
        self.k += 1
