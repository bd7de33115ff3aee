"""The Evaluator: the only road from a design to a cost.

    design psi --(NeuralFoil on the envelope)--> surrogate W, constraints g
               --(4 OCPs, one per initial state)--> terminal costs --> Phi = mean

Cold evaluation is deterministic: each OCP is solved from two starts, a simulated open-loop
glide and the flat-plate solution (continuation), the converged one with the lower OCP
objective counting (what the planner minimises). Each
cold start is mesh-sequenced (the task's `cold_levels`): solved on a mesh with
2^(levels-1) times fewer segments per step, then refined level by level to the task's
mesh, each level started from the one before (`ocp.refine_primal`); a Radau task's
`cold_degree` adds a first level at that lower degree on the coarsest mesh. Warm
evaluation starts each OCP from a previous record's solution (primal and multipliers) and
falls back to the cold path on failure. A failed OCP is recorded (status, NaN cost), never
raised; Phi is NaN unless every OCP converged, so a failure can never pass for a cost.

An evaluation may be given a CPU allowance (`evaluate(max_cpu_s=)`: the runner passes what is
left of the run's budget): no OCP solve is started once the evaluation has used it, and the
states not solved by then are recorded as failed with status BUDGET_CUT (the record is then
`budget_cut`, never a cost, never cached). The allowance also reaches inside IPOPT (each OCP's
iteration callback, `GliderOCP.set_deadline`): a solve running past it stops at its next
iteration and its state is cut too. So an evaluation runs past its allowance by about one
IPOPT iteration.
"""

from __future__ import annotations

import time
from collections import OrderedDict
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from . import geometry
from .aero import aerodynamics as aero
from .aero import constraints as cons
from .aero import surrogate as sg
from .inner import interrupt
from .inner.ocp import CAPPED, GliderOCP, OCPSolution, refine_primal
from .inner.ocp import WarmStop  # part of the interface: a strategy asks for it (Request.warm_stop), never imports the solver
from .inner.joint_nlp import JointStep  # likewise (Request.joint): the simultaneous strategy's joint solve
from .task import Task, load_task

#: The status of a state whose OCP was not solved because the evaluation's CPU allowance
#: (`Evaluator.evaluate(max_cpu_s=)`) was used up before the solve could start.
BUDGET_CUT = "Budget_Cut"


class _BudgetCut(Exception):
    """Raised before an OCP solve once the evaluation's CPU allowance is used (internal)."""


@dataclass
class StateResult:
    """One OCP of an evaluation: initial state `index`, how it was solved and what it cost."""

    index: int
    status: str
    converged: bool
    cost: float
    objective: float
    iterations: int
    cpu_s: float
    path: str
    duration: float
    cold_cost: float | None = None  # a score's record: the cold starts' terminal cost (NaN if they failed)

    @classmethod
    def cut(cls, index: int, cpu_s: float = 0.0) -> "StateResult":
        """A state the evaluation's CPU allowance left unsolved (BUDGET_CUT; `cpu_s` charged)."""
        return cls(index, BUDGET_CUT, False, np.nan, np.nan, 0, cpu_s, "cut", np.nan)

    def to_dict(self) -> dict[str, Any]:
        return {k: (_num(v) if isinstance(v, float) else v) for k, v in self.__dict__.items()}


@dataclass
class EvaluationRecord:
    """Everything one evaluation produced. `cost` is the paper's Phi (mean terminal cost)."""

    task: str
    fingerprint: str
    design: list[float]
    cost: float
    states: list[StateResult]
    constraints: dict[str, float]
    g: list[float]
    feasible: bool
    cpu_s: float
    cpu_fit_s: float
    mode: str
    error: str | None = None
    solutions: list[OCPSolution | None] = field(default_factory=list, repr=False)
    W: np.ndarray | None = field(default=None, repr=False)
    grad: np.ndarray | None = field(default=None, repr=False)
    g_jac: np.ndarray | None = field(default=None, repr=False)
    grad_states: list[int] = field(default_factory=list)
    grad_errors: list[str] = field(default_factory=list)
    cpu_grad_s: float = 0.0  # the gradient's CPU s: the adjoints plus the chain rule through the fit
    cpu_adjoint_s: float = 0.0  # of which the OCPs' adjoint solves
    #: a joint step's account (mode "joint", `Evaluator.evaluate(..., joint=)`): the design it
    #: stepped from ("origin"), the trust region, the joint NLP's status and the step's model
    joint: dict[str, Any] | None = None

    @property
    def ok(self) -> bool:
        """Every OCP converged and the cost is a number."""
        return bool(self.error is None and all(s.converged for s in self.states) and np.isfinite(self.cost))

    @property
    def objective(self) -> float:
        """The mean over the states of the OCP objective (terminal plus running cost, what the
        planner minimises); NaN unless the record is `ok`."""
        return float(np.mean([s.objective for s in self.states])) if self.ok else float("nan")

    @property
    def budget_cut(self) -> bool:
        """The evaluation was cut by its CPU allowance: some state's OCP was not solved (BUDGET_CUT)."""
        return any(s.status == BUDGET_CUT for s in self.states)

    @property
    def cold_cost(self) -> float:
        """Phi from the cold starts alone (a score's record, mode "score"; NaN otherwise or if
        any state failed)."""
        c = [np.nan if s.cold_cost is None else s.cold_cost for s in self.states]
        return float(np.mean(c)) if c and np.all(np.isfinite(c)) else np.nan

    @property
    def costs(self) -> list[float]:
        return [s.cost for s in self.states]

    @property
    def converged(self) -> list[bool]:
        return [s.converged for s in self.states]

    def to_dict(self, trajectories: bool = False) -> dict[str, Any]:
        d: dict[str, Any] = {
            "task": self.task, "fingerprint": self.fingerprint, "design": self.design,
            "cost": _num(self.cost), "costs": [_num(c) for c in self.costs],
            "converged": self.converged, "statuses": [s.status for s in self.states],
            "ok": self.ok, "feasible": self.feasible, "constraints": self.constraints,
            "g": self.g, "cpu_s": self.cpu_s, "cpu_fit_s": self.cpu_fit_s, "mode": self.mode,
            "error": self.error, "states": [s.to_dict() for s in self.states],
        }
        if self.mode == "score":
            d["cold_cost"] = _num(self.cold_cost)
        if self.joint is not None:
            d["joint"] = self.joint
        if self.grad is not None:
            d.update(grad=self.grad.tolist(), grad_states=self.grad_states, cpu_grad_s=self.cpu_grad_s,
                     cpu_adjoint_s=self.cpu_adjoint_s, grad_errors=self.grad_errors)
        if trajectories:
            d["trajectories"] = [None if s is None or not s.success else {
                "t": s.times().tolist(), "X": s.X.tolist(), "U": s.U.tolist(), "h": s.h.tolist()}
                for s in self.solutions]
        return d


def _num(x: float) -> float | None:
    """JSON has no NaN: a missing number is null."""
    return float(x) if np.isfinite(x) else None


def pick_lowest_objective(candidates: list[tuple[OCPSolution, str]]) -> tuple[OCPSolution, str]:
    """The converged (solution, label) with the lowest OCP objective (the last candidate, a
    failure, when none converged). Ties keep the earlier candidate."""
    good = [c for c in candidates if c[0].success]
    return min(good, key=lambda c: c[0].objective) if good else candidates[-1]


class Evaluator:
    """Evaluate designs on one task. Builds the task's NLP once; caches cold records by design."""

    def __init__(self, task: Task | str, cache_size: int = 4096):
        interrupt.install()  # Ctrl-C stops an evaluation instead of failing one solve (codesign.inner.interrupt)
        self.task = load_task(task) if isinstance(task, str) else task
        self.ocp = GliderOCP(self.task)
        o = self.task.ocp
        #: the cold path's meshes, coarsest first, ending with the task's own (`self.ocp`)
        self.ladder = [GliderOCP(self.task.with_overrides(segments=o.segments >> (o.cold_levels - 1 - level),
                                                          cold_levels=1, duration_guess=o.duration_guess))
                       for level in range(o.cold_levels - 1)] + [self.ocp]
        if o.cold_degree:  # Radau: the coarsest mesh first at a lower degree (p-sequencing)
            self.ladder.insert(0, GliderOCP(self.task.with_overrides(
                segments=self.ladder[0].segments, degree=o.cold_degree, cold_degree=0, cold_levels=1,
                duration_guess=o.duration_guess)))
        self._W_flat_plate = sg.fit_flat_plate(*self.task.fit_grid()).ravel()
        self._flat_plate_solutions: dict[bytes, OCPSolution] = {}
        self._cache: OrderedDict[tuple[bytes, str], EvaluationRecord] = OrderedDict()
        self._cache_size = cache_size
        self._sensitivity: Any = None
        self._joint: Any = None
        self._model_ocp: Any = None
        self._models: OrderedDict[bytes, dict[str, Any]] = OrderedDict()
        #: process_time() after which no OCP solve is started (`evaluate(max_cpu_s=)`; inf: none)
        self._deadline = np.inf
        self.compile_cpu_s = self._warmup()
        self.n_evaluations = 0

    def _warmup(self) -> float:
        """Compile the JAX design maps, build both IPOPT solvers and solve the design-free
        flat-plate OCPs (the continuation start) once, so that this one-off cost (reported as
        `compile_cpu_s`) stays out of every evaluation's CPU time and every evaluation of a
        design costs the same whichever comes first."""
        t0 = time.process_time()
        aero.task_maps(geometry.NACA4412, self.task)
        for ocp in self.ladder:
            ocp.prepare(warm=ocp is self.ocp)
        for x0 in self.task.ocp.initial_states:
            self._flat_plate_solution(np.asarray(x0, dtype=float))
        return time.process_time() - t0

    def prepare_gradient(self) -> float:
        """Build the implicit-differentiation machinery (`sensitivity.OCPSensitivity`: it
        reuses the warm solver's Hessian and Jacobian and builds the terminal gradient and
        one vector-Jacobian product, about 5 CPU s at 200 intervals) once, like the solvers
        in `_warmup`, so that a gradient strategy's budget pays per design, not for a
        one-off build that no other strategy needs either (the runner calls it before its
        clock starts). Returns the CPU seconds spent (0 when already built)."""
        if self._sensitivity is not None:
            return 0.0
        t0 = time.process_time()
        from .inner.sensitivity import OCPSensitivity
        self._sensitivity = OCPSensitivity(self.ocp)
        return time.process_time() - t0

    def prepare_joint(self) -> float:
        """Build the simultaneous strategy's joint NLP (`codesign.inner.joint_nlp.JointNLP`: the
        design step and the task's 4 trajectories, the surrogate linear in the step; IPOPT
        generating its derivatives: about 50 CPU s on perching) once, off the clock like
        `prepare_gradient`.
        Returns the CPU seconds spent (0 when already built)."""
        if self._joint is not None:
            return 0.0
        t0 = time.process_time()
        from .inner.joint_nlp import JointNLP
        self._joint = JointNLP(self.ocp, len(self.task.ocp.initial_states), geometry.N_PARAMS,
                               len(cons.CONSTRAINT_NAMES))
        self._joint.prepare()
        return time.process_time() - t0

    # ------------------------------------------------------------ the reference model
    @property
    def model_ocp(self) -> Any:
        """The task's OCP under a batched wing model (`codesign.inner.model_ocp.ModelOCP`), built on
        first use (the reference stage of the scoring rule and `codesign verify` need it)."""
        if self._model_ocp is None:
            from .inner.model_ocp import ModelOCP
            self._model_ocp = ModelOCP(self.ocp, max_cpu_time=self.task.score.reference_max_cpu_time)
        return self._model_ocp

    def prepare_reference(self) -> float:
        """Build the model OCP and compile the reference and screening models' maps (one
        NeuralFoil pass each on NACA 4412), like `_warmup`: a one-off of the scoring rule's
        reference stage. Returns the CPU seconds spent (0 when already built)."""
        if self._model_ocp is not None:
            return 0.0
        t0 = time.process_time()
        mo = self.model_ocp
        Z = np.zeros((len(mo.points), 2)) + [0.0, 0.5 * (self.task.envelope.log_re_min + self.task.envelope.log_re_max)]
        for m in self.wing_models(geometry.NACA4412).values():
            m.values(Z), m.second_order(Z)  # what the model OCP calls at each iterate (`ModelOCP.evaluate`)
        return time.process_time() - t0

    def wing_models(self, design: Any) -> dict[str, Any]:
        """The screening fit and the reference model of one design, as point models
        (`codesign.aero.aerodynamics`), by name ("screen", "reference"); kept for the last few designs."""
        psi = self.task.check_design(design)
        key = psi.tobytes()
        if key not in self._models:
            self._models[key] = {aero.SCREEN: aero.screening_model(psi, self.task),
                                 aero.REFERENCE: aero.reference_model(psi, self.task)}
            while len(self._models) > 4:
                self._models.popitem(last=False)
        self._models.move_to_end(key)
        return self._models[key]

    def solve_under(self, model: str, design: Any, x0: np.ndarray, start: OCPSolution) -> OCPSolution:
        """One state's OCP at `design` under the wing model `model` ("screen" or "reference"),
        warm from `start` (a converged solution of this task's OCP under any model)."""
        return self.model_ocp.solve(self.wing_models(design)[model], np.asarray(x0, dtype=float), start)

    def clear_cache(self) -> None:
        """Forget every cached record (the runner does this before each run it shares an
        Evaluator with, so no strategy is handed another's evaluations for free)."""
        self._cache.clear()

    # ------------------------------------------------------------------ public
    def design_maps(self, design: Any) -> tuple[np.ndarray, np.ndarray, dict[str, float]]:
        """psi -> (W flat, g, constraint report), without solving any OCP. Raises
        geometry.DesignError for a design outside the sanity box or the task's design box."""
        psi = self.task.check_design(design)
        W, g, summary = aero.task_maps(psi, self.task)
        return np.asarray(W).ravel(), np.asarray(g), cons.constraint_report(g, summary, psi)

    def evaluate(self, design: Any, start: EvaluationRecord | None = None,
                 use_cache: bool = True, gradient: bool = False,
                 warm_stop: WarmStop | None = None, joint: JointStep | None = None,
                 max_cpu_s: float | None = None) -> EvaluationRecord:
        """Evaluate one design; `start` (a previous record) asks for warm-started OCPs;
        `gradient` also computes dPhi/dpsi (implicit differentiation of every converged OCP,
        then the chain rule through the fit) and dg/dpsi. `warm_stop` ends the warm solves
        early (`codesign.inner.ocp.WarmStop`: an inexact strategy's tracked inner solutions; the
        record's mode is then "inexact"); a cold solve, and a warm one that fails and falls
        back to the cold starts, keep the task's tolerance.

        A final design's score (every kind of start, the lowest objective among verified
        solutions) is `codesign.bench.scoring`'s job, not this method's.

        Raises geometry.DesignError for an invalid design vector or one outside the task's
        design box (`Task.check_design`), before any work; every solver problem is recorded
        in the returned record instead. A state whose OCP failed is left out of the gradient
        (`grad_states` lists the states used).

        With `joint` (a `JointStep`), `design` is the point a simultaneous step starts from and
        the record is of the design the step reaches (`joint_step`).

        `max_cpu_s` is the evaluation's CPU allowance (the runner's budget left; None: none):
        once this call has used it, no further OCP solve is started (the joint NLP of a joint
        step is capped by it too); the states left unsolved are recorded as failed with status
        BUDGET_CUT (`EvaluationRecord.budget_cut`; no gradient). A cut record is not cached."""
        if max_cpu_s is None:
            return self._evaluate(design, start, use_cache, gradient, warm_stop, joint)
        outer = self._deadline
        self._set_deadline(min(outer, time.process_time() + max(float(max_cpu_s), 0.0)))
        try:
            return self._evaluate(design, start, use_cache, gradient, warm_stop, joint)
        finally:
            self._set_deadline(outer)

    def _set_deadline(self, cpu_s: float) -> None:
        """The allowance's end, here (before each solve) and in every OCP's IPOPT iterations."""
        self._deadline = cpu_s
        for ocp in {id(o): o for o in [*self.ladder, self.ocp]}.values():
            ocp.set_deadline(cpu_s)

    def _evaluate(self, design: Any, start: EvaluationRecord | None, use_cache: bool, gradient: bool,
                  warm_stop: WarmStop | None, joint: JointStep | None) -> EvaluationRecord:
        """`evaluate` under the deadline in force (`self._deadline`)."""
        psi = self.task.check_design(design)
        if joint is not None:
            return self.joint_step(psi, start, joint)
        warm = start is not None and any(s is not None and s.success for s in start.solutions)
        # Only cold records are cached: a warm result depends on the record it started from.
        key = (psi.tobytes(), "cold" + ("+grad" if gradient else ""))
        use_cache = use_cache and not warm
        if use_cache and key in self._cache:
            self._cache.move_to_end(key)
            return self._cache[key]
        t0 = time.process_time()
        W, g, summary = aero.task_maps(psi, self.task)
        W = np.asarray(W).ravel()
        g = np.asarray(g)
        report = cons.constraint_report(g, summary, psi)
        cpu_fit = time.process_time() - t0
        feasible = bool(np.all(g <= 0.0))
        base = dict(task=self.task.name, fingerprint=self.task.fingerprint(), design=psi.tolist(),
                    constraints=report, g=g.tolist(), feasible=feasible, cpu_fit_s=cpu_fit)
        if not np.all(np.isfinite(W)):
            rec = EvaluationRecord(cost=np.nan, states=[], cpu_s=time.process_time() - t0,
                                   mode="cold", error="surrogate fit is not finite", **base)
            return self._store(key, rec, use_cache)
        states, sols, cut = [], [], False
        for i, x0 in enumerate(self.task.ocp.initial_states):
            prev = start.solutions[i] if warm and i < len(start.solutions) else None
            prev = prev if (prev and prev.success) else None
            t_state = time.process_time()
            try:
                if cut:
                    raise _BudgetCut
                sol, path = self._solve_state(W, np.asarray(x0), prev, warm_stop)
            except _BudgetCut:  # the allowance is used: this state and the later ones stay unsolved
                cut = True
                states.append(StateResult.cut(i, time.process_time() - t_state))
                sols.append(None)
                continue
            sols.append(sol)
            states.append(StateResult(i, sol.status, sol.success, sol.terminal_cost if sol.success else np.nan,
                                      sol.objective if sol.success else np.nan, sol.iterations,
                                      sol.cpu_s, path, sol.duration if sol.success else np.nan))
        costs = [s.cost for s in states]
        phi = float(np.mean(costs)) if all(s.converged for s in states) else np.nan
        mode = ("inexact" if warm_stop is not None else "warm") if warm else "cold"
        rec = EvaluationRecord(cost=phi, states=states, cpu_s=0.0, mode=mode, solutions=sols, W=W, **base)
        if gradient and not cut:
            self.attach_gradient(rec, psi)
        rec.cpu_s = time.process_time() - t0
        self.n_evaluations += 1
        return self._store(key, rec, use_cache and not cut)

    def joint_step(self, design: Any, start: EvaluationRecord | None, step: JointStep) -> EvaluationRecord:
        """One simultaneous step from psi_k = `design`: linearise the fit and the upper
        constraints there (`aerodynamics.design_linearisation`), solve the joint NLP over the
        design step and the 4 trajectories (`codesign.inner.joint_nlp`) warm from `start`'s
        solutions (a record of psi_k with every state converged: primal and multipliers)
        inside the trust region `step.radius` x `geometry.SEARCH_SPREAD` and the design box,
        then evaluate the design psi_k + d warm from the joint trajectories (a fresh fit and
        4 warm solves: the step's actual outcome). The record is that evaluation's, mode
        "joint", its `joint` dict the step's account (origin psi_k, the model's predicted
        mean objective and l1 merit, the joint solve's status, iterations and CPU s); its
        `cpu_s` includes the linearisation and the joint solve. A joint NLP that fails gives
        a record of psi_k with the error and no states (never a cost); one stopped by the
        evaluation's CPU allowance (`evaluate(max_cpu_s=)`) is a cut record instead (every
        state BUDGET_CUT, `budget_cut`), as the runner's budget rule wants."""
        psi = self.task.check_design(design)
        t0 = time.process_time()
        self.prepare_joint()  # outside a run's clock the runner has built it already
        info: dict[str, Any] = {"origin": psi.tolist(), "radius": float(step.radius), "rho": float(step.rho)}
        starts = [] if start is None else list(start.solutions)
        n = len(self.task.ocp.initial_states)
        if (len(starts) != n or not all(s is not None and s.success for s in starts)
                or not np.array_equal(np.asarray(start.design), psi)):
            raise ValueError("a joint step needs a start record of its design with every state converged")
        W, J, g, G = aero.design_linearisation(psi, self.task)
        cpu_lin = time.process_time() - t0
        lower, upper = self.task.design_box()
        spread = step.radius * geometry.SEARCH_SPREAD
        # the box as the step's bounds (never a step outside it), the trust region inside it
        d_lo, d_hi = np.maximum(lower - psi, -spread), np.minimum(upper - psi, spread)
        d_lo, d_hi = np.minimum(d_lo, 0.0), np.maximum(d_hi, 0.0)
        g_model = g if step.g_shift is None else g + np.asarray(step.g_shift, dtype=float)
        # the cap is the request's: what the linearisation took already counts against it; the
        # evaluation's own allowance (`evaluate(max_cpu_s=)`) caps it too
        caps = [c for c in (None if step.max_cpu_s is None else step.max_cpu_s - (time.process_time() - t0),
                            self._deadline - time.process_time()) if c is not None and np.isfinite(c)]
        cap = max(min(caps), 1e-6) if caps else None
        js = self._joint.solve(W, J, g_model, G, starts, d_lo, d_hi, step.rho, max_cpu_s=cap)
        js.d = np.clip(js.d, d_lo, d_hi)  # IPOPT relaxes its bounds by 1e-8 relative
        viol_model = np.maximum(g_model + G @ js.d, 0.0)
        start_objective = start.objective
        info.update(status=js.status, success=js.success, iterations=js.iterations, cpu_s=js.cpu_s,
                    cpu_linearise_s=cpu_lin, start_objective=start_objective,
                    start_merit=start_objective + step.rho * float(np.sum(np.maximum(g, 0.0))),
                    model_objective=js.model, model_objectives=js.objectives.tolist(),
                    model_merit=js.model + step.rho * float(np.sum(viol_model)),
                    model_g=(g_model + G @ js.d).tolist(),
                    g_shift=None if step.g_shift is None else list(step.g_shift),
                    step_radius=float(np.max(np.abs(js.d) / geometry.SEARCH_SPREAD)),
                    slack_max=float(np.max(js.slack, initial=0.0)))
        if not js.success:
            report = cons.constraint_report(g, aero.task_maps(psi, self.task)[2], psi)
            # stopped by the evaluation's allowance (or failing past it): a cut like `evaluate`'s
            # (every state BUDGET_CUT), never a failed step whose account depends on the clock
            cut = time.process_time() >= self._deadline
            states = [StateResult.cut(i) for i in range(n)] if cut else []
            return EvaluationRecord(task=self.task.name, fingerprint=self.task.fingerprint(), design=psi.tolist(),
                                    cost=np.nan, states=states, constraints=report, g=g.tolist(),
                                    feasible=bool(np.all(g <= 0.0)), cpu_s=time.process_time() - t0,
                                    cpu_fit_s=cpu_lin, mode="joint",
                                    error=None if cut else f"joint NLP: {js.status}", joint=info)
        new = np.clip(psi + js.d, lower, upper)  # psi + (bound - psi) can round past the bound
        rec = self.evaluate(new, start=replace(start, solutions=js.solutions), use_cache=False)
        rec.mode, rec.joint = "joint", info
        rec.cpu_s = time.process_time() - t0
        return rec

    def attach_gradient(self, rec: EvaluationRecord, psi: np.ndarray) -> None:
        """Set rec.grad (18,) and rec.g_jac from its solutions (the implicit gradient of Phi
        through each converged state, averaged, then the chain rule through the fit);
        a state whose adjoint fails is named in rec.grad_errors and left out."""
        self.prepare_gradient()  # outside a run's clock the runner has built it already
        t0 = time.process_time()
        used, grads = [], []
        for i, s in enumerate(rec.solutions):
            if s is None or not s.success:
                continue
            try:
                g = self._sensitivity.gradient(s, rec.W).grad_w
            except (np.linalg.LinAlgError, RuntimeError, ValueError) as exc:
                rec.grad_errors.append(f"state {i + 1}: {type(exc).__name__}: {exc}")
                continue
            if np.all(np.isfinite(g)):
                used.append(i)
                grads.append(g)
            else:
                rec.grad_errors.append(f"state {i + 1}: non-finite gradient")
        rec.cpu_adjoint_s = time.process_time() - t0
        if used:
            dphi_dw = np.mean(grads, axis=0)
            grad, _, g_jac = aero.design_gradients(psi, self.task, dphi_dw)
            rec.grad, rec.g_jac = np.asarray(grad), np.asarray(g_jac)
        rec.grad_states = used
        rec.cpu_grad_s = time.process_time() - t0

    # ---------------------------------------------------------------- helpers
    def _store(self, key: tuple[bytes, str], rec: EvaluationRecord, use_cache: bool) -> EvaluationRecord:
        if use_cache:
            self._cache[key] = rec
            while len(self._cache) > self._cache_size:
                self._cache.popitem(last=False)
        return rec

    def _solve_state(self, W: np.ndarray, x0: np.ndarray, prev: OCPSolution | None,
                     warm_stop: WarmStop | None = None) -> tuple[OCPSolution, str]:
        """Warm: from `prev`, falling back to cold. Cold: of the two deterministic starts
        (`cold_candidates`) the converged one with the lower OCP objective, what the planner
        minimises (`pick_lowest_objective`); different starts reach different local optima,
        so one fixed rule decides for every design. With `warm_stop.newton`, Newton steps of
        the KKT system track `prev` first (path "newton" when they reach a feasible point). A
        warm solve capped by `warm_stop` before it was feasible goes on from its last iterate
        at the task's tolerance (path "warm+") before any cold start."""
        cpu = 0.0
        if prev is not None:
            if warm_stop is not None and warm_stop.newton:
                self.prepare_gradient()  # the tracker is the implicit gradient's KKT system
                self._check_deadline()  # (the tracker's Newton steps are not an IPOPT solve)
                tracked, cpu = self._sensitivity.track(prev, W, warm_stop.newton, warm_stop.prox, warm_stop.constr_viol)
                if tracked is not None:
                    return tracked, "newton"
            sol = self._budgeted(self.ocp, W, x0, prev, warm=True, stop=warm_stop)
            cpu += sol.cpu_s
            if sol.success:
                sol.cpu_s = cpu
                return sol, "warm"
            if warm_stop is not None and sol.status == CAPPED:
                sol = self._budgeted(self.ocp, W, x0, sol, warm=True)
                cpu += sol.cpu_s
                if sol.success:
                    sol.cpu_s = cpu
                    return sol, "warm+"
        candidates = self.cold_candidates(W, x0)
        cpu += sum(c.cpu_s for c, _ in candidates)
        sol, path = pick_lowest_objective(candidates)
        sol.cpu_s = cpu
        return sol, ("warm>" if prev is not None else "") + path

    def cold_candidates(self, W: np.ndarray, x0: np.ndarray) -> list[tuple[OCPSolution, str]]:
        """The two cold starts of one state, solved (mesh-sequenced, `_cold_start`):
        [(solution, "glide"), (solution, "continuation")]; the second is missing when the
        flat-plate solution failed. Each solution carries its own CPU seconds."""
        out = [(self._cold_start(W, x0, None), "glide")]
        fp = self._flat_plate_solution(x0)
        if fp.success:
            out.append((self._cold_start(W, x0, fp.primal), "continuation"))
        return out

    def _cold_start(self, W: np.ndarray, x0: np.ndarray, start: np.ndarray | None) -> OCPSolution:
        """One cold start by mesh sequencing: solved on the coarsest mesh from `start` (a
        primal vector of that mesh, or None: the simulated glide), then on each finer mesh
        from the one before. If a level fails, the task's mesh is solved directly from the
        start instead (`start` is then interpolated up, or the glide). CPU s summed."""
        sol, cpu = self._budgeted(self.ladder[0], W, x0, start), 0.0
        cpu += sol.cpu_s
        for coarse, fine in zip(self.ladder[:-1], self.ladder[1:]):
            if not sol.success:
                break
            sol = self._budgeted(fine, W, x0, fine.fill_lifted(refine_primal(coarse, fine, sol.primal), W))
            cpu += sol.cpu_s
        if not sol.success and len(self.ladder) > 1:
            sol = self._budgeted(self.ocp, W, x0, None if start is None else self._lift_start(start, W, x0))
            cpu += sol.cpu_s
        sol.cpu_s = cpu
        return sol

    def _check_deadline(self) -> None:
        """Raise `_BudgetCut` if the evaluation's CPU allowance is used (before an OCP solve)."""
        if time.process_time() >= self._deadline:
            raise _BudgetCut

    def _budgeted(self, ocp: Any, *args: Any, **kwargs: Any) -> OCPSolution:
        """`ocp.solve(*args, **kwargs)` inside the evaluation's CPU allowance: `_BudgetCut`
        before the solve if the allowance is used, and after it if the solve failed once it was
        (stopped by its deadline, or failing past it), so that no record depends on where the
        CPU clock stopped a solve."""
        self._check_deadline()
        sol = ocp.solve(*args, **kwargs)
        if not sol.success and time.process_time() >= self._deadline:
            raise _BudgetCut
        return sol

    def _lift_start(self, start: np.ndarray, W: np.ndarray, x0: np.ndarray) -> np.ndarray:
        """A coarsest-mesh primal vector interpolated up to the task's mesh."""
        for coarse, fine in zip(self.ladder[:-1], self.ladder[1:]):
            start = fine.fill_lifted(refine_primal(coarse, fine, start), W)
        return start

    def _flat_plate_solution(self, x0: np.ndarray) -> OCPSolution:
        """Design-free flat-plate solution for a start state on the coarsest mesh (cached by
        state): the continuation start."""
        key = np.asarray(x0, dtype=float).tobytes()
        if key not in self._flat_plate_solutions:
            # a solve stopped by the allowance is not the state's flat-plate solution: never cached
            self._flat_plate_solutions[key] = self._budgeted(self.ladder[0], self._W_flat_plate, x0, None)
        return self._flat_plate_solutions[key]
