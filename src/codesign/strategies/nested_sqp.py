"""Nested-SQP: the nested method's implicit gradients with a constrained quasi-Newton upper level.

The same evaluations as `nested` (each request asks for Phi, g, dPhi/dpsi and dg/dpsi, the
OCPs warm-started from the nearest evaluated design), but the upper level is SciPy's SLSQP:
the upper constraints g(psi) <= 0 are real constraints with their Jacobian (no augmented
Lagrangian, no multiplier schedule), the design box its bounds, and a BFGS model of the
Lagrangian's curvature chooses the step, with SLSQP's own line search. Every point SLSQP asks
for (iterates and line-search trials) is one request through the Evaluator, on the runner's
clock, like any other strategy's.

* Start: the seed's (`Strategy.perturbed_start`, `geometry.seeded_start`: NACA 4412 plus a
  Gaussian of 1e-3 x `geometry.SEARCH_SPREAD`, seed 0 NACA 4412 itself), as the nested method's,
  whose path is as sensitive to rounding: the bench runs it on every seed.
* Scaling: SLSQP works in y = (psi - psi_start) / s, s the CMA-ES baseline's initial spread
  (0.02 per CST weight and the LE weight, 0.002 chord for the TE thickness). Its first step
  with the identity Hessian is then s^2 dPhi/dpsi, about 0.015 in psi on perching (|dPhi/dpsi|
  about 40 at NACA 4412), the size of the nested method's first Adam steps (0.04).
* Margin: SLSQP meets the linearised constraints at each iterate, so the geometric rows of g
  (linear in psi) hold exactly, but it converges onto an active nonlinear one from either
  side: on the first 300 CPU s runs (NACA 4412 start) its iterates sat 1e-4 to 5e-3 outside
  mean L/D >= 2.5 for most of the run, and an infeasible iterate cannot be the final design.
  It therefore sees g + 0.01 <= 0 on the two envelope rows (mean confidence, mean L/D): a
  design it converges to is feasible with that much to spare.
* Failures: if no OCP of a request converged, SLSQP sees FAILED_PHI with a zero gradient, so
  its line search backs off. Phi is the mean over the converged states, as in `nested`.
* Restarts: when SLSQP stops (converged to `ftol`, or its line search gives up, which a
  Phi that jumps between local optima of the OCPs can make happen early), it is started again
  from the best feasible design so far (its record reused, not re-evaluated), with a fresh BFGS
  model, until `evaluations` requests; a run that did not improve that design ends the search.
* SLSQP drives its own loop (it calls back for f, c and their gradients). It runs in a daemon
  thread that blocks on a queue at each call back; `ask` hands the point to the runner and
  `tell` hands the record back, so the thread and the runner never run at once. A run that the
  budget stops leaves the thread waiting; it is told to finish when the strategy is collected.
"""

from __future__ import annotations

import queue
import threading
import weakref
from typing import Any

import numpy as np
from scipy.optimize import minimize

from .. import geometry
from ..evaluator import EvaluationRecord
from . import Request, Strategy
from .penalty import repair

#: the search's scale per coordinate (chord units): the design search's spread, also the
#: CMA-ES baseline's initial one (`geometry.SEARCH_SPREAD`)
SCALE = geometry.SEARCH_SPREAD
#: what SLSQP sees for a request where no OCP converged (with a zero gradient)
FAILED_PHI = 1.0e3
#: SLSQP sees g + MARGIN <= 0: 0.01 on the two envelope rows (mean confidence, mean L/D), which
#: are nonlinear in psi, 0 on the geometric rows (thickness, TE: linear, so held exactly)
ENVELOPE_MARGIN = 0.01


class _Stop(Exception):
    """Raised inside the SLSQP thread to end it (the strategy is done or gone)."""


class _Channel:
    """The two queues between SLSQP's thread and the strategy: points out, records in."""

    def __init__(self) -> None:
        self.points: queue.Queue[Any] = queue.Queue()
        self.records: queue.Queue[Any] = queue.Queue()

    def stop(self) -> None:
        self.records.put(None)


def _slsqp_run(channel: _Channel, y0: np.ndarray, bounds: list[tuple[float, float]], maxiter: int,
               ftol: float, known: EvaluationRecord | None) -> None:
    """One SLSQP run from y0 (the thread's body): each new point y goes out on the channel and
    the record comes back; f, c and their gradients at y are read from that record (`known`,
    if given, is y0's, evaluated before). Posts ("done", message) when SLSQP returns."""
    seen: dict[bytes, tuple[float, np.ndarray, np.ndarray, np.ndarray]] = {}
    if known is not None:
        seen[np.asarray(y0, dtype=float).tobytes()] = upper_values(known)

    def at(y: np.ndarray) -> tuple[float, np.ndarray, np.ndarray, np.ndarray]:
        key = np.asarray(y, dtype=float).tobytes()
        if key not in seen:
            channel.points.put(("point", np.array(y, dtype=float)))
            rec = channel.records.get()
            if rec is None:
                raise _Stop
            seen[key] = upper_values(rec)
        return seen[key]

    try:
        res = minimize(lambda y: at(y)[0], y0, jac=lambda y: at(y)[1] * SCALE, method="SLSQP", bounds=bounds,
                       constraints=[{"type": "ineq", "fun": lambda y: -(at(y)[2] + margin(at(y)[2].size)),
                                     "jac": lambda y: -at(y)[3] * SCALE[None, :]}],
                       options={"maxiter": maxiter, "ftol": ftol})
        channel.points.put(("done", f"{res.message} (status {res.status}, {res.nit} iterations)"))
    except _Stop:
        pass
    except Exception as exc:  # noqa: BLE001 - handed to the strategy, which raises it
        channel.points.put(("error", exc))


def margin(n: int) -> np.ndarray:
    """The margin (n,) SLSQP adds to g: ENVELOPE_MARGIN on rows 0 and 1, 0 on the others."""
    out = np.zeros(n)
    out[:2] = ENVELOPE_MARGIN
    return out


def upper_values(rec: EvaluationRecord) -> tuple[float, np.ndarray, np.ndarray, np.ndarray]:
    """(Phi, dPhi/dpsi (18,), g (m,), dg/dpsi (m, 18)) of a record for the upper level: Phi the
    mean terminal cost over the converged states (the gradient's states); FAILED_PHI and a
    zero gradient when none converged."""
    g = np.asarray(rec.g, dtype=float)
    g_jac = np.zeros((g.size, len(rec.design))) if rec.g_jac is None else np.asarray(rec.g_jac, dtype=float)
    costs = [s.cost for s in rec.states if s.converged]
    if rec.grad is None or not costs:
        return FAILED_PHI, np.zeros(len(rec.design)), g, g_jac
    return float(np.mean(costs)), np.asarray(rec.grad, dtype=float), g, g_jac


class NestedSQPStrategy(Strategy):
    """SLSQP on Phi s.t. g <= 0 in the design box, with the implicit gradients and Jacobians.

    Options: evaluations (80, the nested method's iterations; each a request with gradients),
    maxiter (30, SLSQP iterations per run before a restart), ftol (1e-4, SLSQP's tolerance on
    Phi: below the OCPs' own noise of about 1e-3 relative, so it stops on a real plateau)."""

    deterministic = False  # the seed perturbs the start: each seed is one sample of the path
    perturbed_start = True
    uses_gradient = True

    def __init__(self, *args: Any, evaluations: int = 80, maxiter: int = 30, ftol: float = 1e-4, **kwargs: Any):
        super().__init__(*args, **kwargs)
        self.evaluations, self.maxiter, self.ftol = int(evaluations), int(maxiter), float(ftol)
        self.asked = 0
        self.runs: list[str] = []        # how each SLSQP run ended
        #: one entry per ended SLSQP run (the runner writes them to strategy_log.jsonl)
        self.trace_info: list[dict[str, Any]] = []
        self.last: EvaluationRecord | None = None
        self._origin = self.start.copy()
        self._channel: _Channel | None = None
        self._finalizer: weakref.finalize | None = None
        self._run_best: float | None = None  # the best feasible Phi when the current run started

    # ------------------------------------------------------------------ SLSQP runs
    def _start_run(self) -> None:
        """A new SLSQP run (thread) from the best feasible design so far (the seed's start at first)."""
        best = self.best()
        self._origin = self.start.copy() if best is None else best.copy()
        self._run_best = None if self.best_record is None else self.best_record.cost
        lo = (self.lower - self._origin) / SCALE
        hi = (self.upper - self._origin) / SCALE
        self._channel = _Channel()
        self._finalizer = weakref.finalize(self, self._channel.stop)
        threading.Thread(target=_slsqp_run, daemon=True, name=f"slsqp-{len(self.runs)}",
                         args=(self._channel, np.zeros(len(self._origin)), list(zip(lo, hi)), self.maxiter,
                               self.ftol, self.best_record)).start()

    def _end_run(self, message: str) -> None:
        self.runs.append(message)
        self.trace_info.append({"run": len(self.runs), "ended": message, "requests": self.asked,
                                "best_phi": None if self.best_record is None else float(self.best_record.cost)})
        if self._finalizer is not None:
            self._finalizer()
        self._channel = None

    def _next_point(self) -> np.ndarray | None:
        """SLSQP's next point, restarting it from the best design when a run ends; None when a
        run ended without improving the best feasible design (a restart would repeat it)."""
        while True:
            if self._channel is None:
                if self.runs and (self.best_record is None or self.best_record.cost == self._run_best):
                    return None
                self._start_run()
            kind, value = self._channel.points.get()
            if kind == "point":
                return value
            self._end_run(value if kind == "done" else f"error: {value}")
            if kind == "error":
                raise value

    # ----------------------------------------------------------------- protocol
    def ask(self) -> list[Request] | None:
        if self.asked >= self.evaluations:
            if self._channel is not None:
                self._end_run("evaluation cap")
            return None
        y = self._next_point()
        if y is None:
            return None
        psi = repair(self._origin + SCALE * y, self.lower, self.upper)
        self.asked += 1
        return [Request(psi, start=self._nearest(psi), gradient=True)]

    def tell(self, requests: list[Request], records: list[EvaluationRecord]) -> None:
        self.observe(records)
        if not records:  # the budget cut the request: the run is over
            return
        rec = records[0]
        self.last = rec
        if self._channel is not None:
            self._channel.records.put(rec)

    def _nearest(self, psi: np.ndarray) -> EvaluationRecord | None:
        """The warm start: of the last and the best record, the one whose design is nearest."""
        options = [r for r in (self.last, self.best_record) if r is not None and r.ok]
        return min(options, key=lambda r: float(np.linalg.norm(np.asarray(r.design) - psi)), default=None)
