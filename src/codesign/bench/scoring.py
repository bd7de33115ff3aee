"""The scoring rule: a design's cost is the best verified trajectory found for it.

One rule for every strategy's final design, fixed before any result (README "Scoring rule",
the task file's `[score]` section). For each initial state the candidate solutions of the
state's OCP come from fixed kinds of start, every one solved here, at the design:

* ``glide``, ``continuation`` - the Evaluator's two cold starts (mesh-sequenced);
* ``homotopy`` - K warm steps on the straight line in psi from NACA 4412 (started from NACA
  4412's cold solution, K = `[score] homotopy_steps`);
* ``own`` - the strategy's own solution for the design, re-solved warm;
* ``run`` / ``pool:<cell>`` - in the bench's pooled score (`codesign.bench.rescore`): the run's
  scored solution, and every final solution of every other cell of the same task, re-solved
  warm at this design.

Among the converged candidates, lowest OCP objective first (what the planner minimises and
would fly, not the terminal cost), one per local solution, the first `[score] verify_candidates`
are **refined to tolerance and audited** in turn (issue #37; `Verifier.resolve`): the intervals
whose local error exceeds `[verify] local_error_max` are split and the solution continued warm
on the new mesh until every interval passes or the cap (`[score] mesh_passes`,
`mesh_max_intervals`; `codesign.inner.refinement`), then the refined solution is audited on its mesh:
local error, open-loop replay and the continued 2x check (its terminal cost moves by at most
`[verify] refinement_change_max`). The first that passes wins, with its refined solution; if none
does, the state has **no winner** (its reason, from the lowest-objective candidate, is kept:
"state 2: local error 0.0031 at t = 0.041 s") and the score no Phi: no unverified number stands
in for a verified one. The surrogate's fit along the path is reported, not part of the pass (a
check of the task surrogate, not of the solution). Phi is the mean of the winners' terminal
costs. Beside it, by the lowest objective over a subset of the candidates (no audit, task mesh):
the cold-only value, the standalone value (cold + homotopy: what `codesign evaluate` reports)
and the own-start value. The reference stage (`_reference_state`) picks among its NeuralFoil
solves by the same rule, refined and audited under NeuralFoil.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field, replace
from typing import Any, Callable, Sequence

import numpy as np

from .. import geometry
from ..evaluator import EvaluationRecord, Evaluator, StateResult, pick_lowest_objective
from ..inner.ocp import OCPSolution, transfer_start
from ..inner.refinement import RefinementRule
from ..inner.verify import StateAudit, Verifier
from . import resolution
from .store import SolveStore, arrays_of, rule_key, solution_key, solve_key

#: Candidate sources of each subset value reported beside Phi.
COLD = ("glide", "continuation")
STANDALONE = COLD + ("homotopy",)
OWN = ("own",)

RULE = ("per state: candidates from the cold starts, a K-step design homotopy from NACA 4412, the strategy's "
        "own solution and (bench) every other cell's final solution, all re-solved at the design; among the "
        "converged, lowest OCP objective first, the first verify_candidates distinct ones are refined to tolerance "
        "(failing intervals split and the solution continued until every local error is within local_error_max, "
        "up to mesh_passes meshes of mesh_max_intervals) and audited (local error, replay, continued 2x refinement); "
        "the first that passes wins with its refined solution, else the state has no winner and the design no Phi; "
        "Phi = mean terminal cost of the winners")
REFERENCE_RULE = ("under the reference model (NeuralFoil itself, the surrogate's flat-plate gate): every distinct "
                  "converged candidate re-solved under the screening fit, the reference_solves lowest screened "
                  "objectives re-solved under NeuralFoil, then the same pick: refined to tolerance and audited with "
                  "NeuralFoil as the wing (its 2x check solved under NeuralFoil), the first that passes wins, else no "
                  "winner; Phi_reference = mean terminal cost of those winners, what the table ranks by")


@dataclass
class Candidate:
    """One solved start of one state: where it came from, the solution (on the task mesh) and,
    if audited, the audit after its refinement to tolerance (`Verifier.resolve`): `resolved`
    is the refined solution, `resolution` its mesh and checks (JSON-ready), `passed` whether it
    may win. `same_as`: the source of an earlier candidate with the same local solution (not
    audited again)."""

    source: str
    solution: OCPSolution
    audited: bool = False
    passed: bool | None = None
    checks: dict[str, bool] = field(default_factory=dict)
    screened: dict[str, Any] | None = None  # a reference candidate: the screening solve it started from
    resolved: OCPSolution | None = None
    resolution: dict[str, Any] | None = None
    same_as: str | None = None
    audit: StateAudit | None = None  # the full audit of `resolved` (`verify.StateAudit`)

    def to_dict(self) -> dict[str, Any]:
        d = solution_summary(self.solution)
        d = {"source": self.source, **d, "audited": self.audited, "passed": self.passed, "checks": self.checks}
        if self.resolution is not None:
            d["resolution"] = self.resolution
        if self.same_as is not None:
            d["same_as"] = self.same_as
        if self.screened is not None:
            d["screened"] = self.screened
        return d


def resolution_summary(a: Any) -> dict[str, Any]:
    """What score.json keeps of a candidate's audit after refinement (`verify.StateAudit`): the
    final mesh, its local error and where, the replay's and the continued 2x solve's changes of
    the terminal cost, the checks, the refinement's passes, and the share of its flight time where
    NeuralFoil weighs most and doubts itself (`verify.low_confidence_time_fraction`, issue #40)."""
    ref = a.refinement or {}
    return {"resolved": bool(a.resolved), "terminal_cost": _num(a.terminal_cost),
            "mesh": a.mesh, "local_error_max": a.local_error_max, "worst_interval": a.local_error_worst_interval,
            "worst_time_s": a.local_error_worst_time,
            "worst_state": max(a.local_error_by_state, key=a.local_error_by_state.get) if a.local_error_by_state else None,
            "replay_change": a.replay_change, "refined_change": a.refined_change,
            "refined_status": a.refined_status, "refined_iterations": a.refined_iterations,
            "refined_cpu_s": a.refined_cpu_s, "error": a.error,
            "low_confidence_time_fraction": a.low_confidence_time_fraction, "flight_time_s": a.flight_time_s,
            "refinement": {k: ref.get(k) for k in ("resolved", "reason", "solve_cpu_s", "error_cpu_s", "passes")}}


def unresolved_reason(index: int, res: dict[str, Any] | None, limits: Any) -> str:
    """Why a state has no verified winner, from its lowest-objective candidate's resolution
    (`resolution_summary`): 'state 2: local error 0.0031 at t = 0.041 s', 'state 1: replay change
    +12.0 %', 'state 3: the 2x refinement moves its terminal cost by +1.4 %', ...; `limits`:
    the task's [verify] thresholds."""
    head = f"state {index + 1}"
    if res is None:
        return f"{head}: no converged candidate"
    ref = res.get("refinement") or {}
    if res.get("error"):
        return f"{head}: {res['error']}"
    if ref.get("reason"):  # the refinement stopped short: its cap, a failed solve, the integrator
        return f"{head}: {ref['reason']}"
    err = res.get("local_error_max")
    if err is not None and err > limits.local_error_max:
        return f"{head}: local error {err:.2g} at t = {res.get('worst_time_s') or 0.0:.3f} s"
    rc = res.get("replay_change")
    if rc is None or abs(rc) > limits.replay_change_max:
        return f"{head}: replay change {'n/a' if rc is None else f'{100 * rc:+.1f} %'}"
    fc = res.get("refined_change")
    if fc is None:
        return f"{head}: the 2x refinement did not converge ({res.get('refined_status')})"
    if abs(fc) > limits.refinement_change_max:
        return f"{head}: the 2x refinement moves its terminal cost by {100 * fc:+.2f} %"
    return f"{head}: the lifted coefficients disagree with the neuralfoil package"


def solution_summary(s: OCPSolution) -> dict[str, Any]:
    """Status, objective, terminal cost, iterations and CPU s of one solve (JSON-ready)."""
    return {"status": s.status, "converged": bool(s.success),
            "objective": _num(s.objective) if s.success else None,
            "terminal_cost": _num(s.terminal_cost) if s.success else None,
            "iterations": int(s.iterations), "cpu_s": round(float(s.cpu_s), 4)}


@dataclass
class StateScore:
    """The candidates of one initial state and the winner: an index into them, None when no
    candidate was resolved by its audit (then `reason` says why, from the lowest-objective one).
    The winner's solution is its refined one (`Candidate.resolved`)."""

    index: int
    candidates: list[Candidate]
    winner: int | None
    verified: bool
    screened: list[dict[str, Any]] = field(default_factory=list)  # reference stage: every screening solve
    refined: dict[str, Any] | None = None  # the winner continued on the 2x mesh and brought back (issue #25)
    reason: str | None = None

    @property
    def solution(self) -> OCPSolution | None:
        """The winner's solution after its refinement to tolerance (None without a winner)."""
        if self.winner is None:
            return None
        c = self.candidates[self.winner]
        return c.resolved if c.resolved is not None else c.solution

    @property
    def best(self) -> Candidate | None:
        """The winner, or without one the lowest-objective converged candidate (unverified)."""
        if self.winner is not None:
            return self.candidates[self.winner]
        good = [c for c in self.candidates if c.solution.success]
        return min(good, key=lambda c: c.solution.objective) if good else None

    def best_of(self, sources: Sequence[str]) -> Candidate | None:
        """The converged candidate of those sources with the lowest objective (no audit)."""
        good = [c for c in self.candidates if c.source in sources and c.solution.success]
        return min(good, key=lambda c: c.solution.objective) if good else None

    def to_dict(self) -> dict[str, Any]:
        w = None if self.winner is None else self.candidates[self.winner]
        sol = self.solution
        d = {"index": self.index, "source": None if w is None else w.source, "verified": self.verified,
             "objective": None if sol is None else _num(sol.objective),
             "terminal_cost": None if sol is None else _num(sol.terminal_cost),
             "winner": self.winner,
             "candidate_objective": None if w is None else _num(w.solution.objective),
             "reason": self.reason,
             "candidates": [c.to_dict() for c in self.candidates]}
        if self.screened:
            d["screened"] = self.screened
        if self.refined is not None:
            d["refined"] = self.refined
        return d


@dataclass
class Score:
    """A design's score: its states' candidates and winners, the design maps, CPU seconds."""

    task: str
    fingerprint: str
    design: np.ndarray
    W: np.ndarray
    g: np.ndarray
    constraints: dict[str, float]
    states: list[StateScore]
    cpu_s: float
    homotopy_steps: int
    verify_candidates: int
    reference_states: list[StateScore] | None = None  # None: the reference stage was not run
    reference_cpu_s: float = 0.0
    reference_spec: dict[str, Any] = field(default_factory=dict)
    band_objective_rtol: float = 0.0  # epsilon of the bands (`codesign.bench.resolution`)

    @property
    def feasible(self) -> bool:
        return bool(np.all(self.g <= 0.0))

    @property
    def phi(self) -> float:
        """Mean terminal cost of the winners (NaN unless every state has one)."""
        return _mean([None if s.solution is None else s.solution.terminal_cost for s in self.states])

    def phi_of(self, sources: Sequence[str]) -> float:
        """Phi by the lowest objective among `sources`' converged candidates only (NaN if a
        state has none)."""
        best = [s.best_of(sources) for s in self.states]
        return _mean([None if c is None else c.solution.terminal_cost for c in best])

    @property
    def solutions(self) -> list[OCPSolution | None]:
        """Per state, the winner's refined solution, or the lowest-objective candidate's where
        no candidate was resolved (unverified: a start for the pool, never a cost)."""
        return _solutions(self.states)

    @property
    def phi_reference(self) -> float:
        """Phi under the reference model: the mean terminal cost of the reference stage's
        winners (NaN unless every state has one, or without the stage)."""
        if self.reference_states is None:
            return float("nan")
        return _mean([None if s.solution is None else s.solution.terminal_cost for s in self.reference_states])

    @property
    def reference_solutions(self) -> list[OCPSolution | None]:
        return _solutions(self.reference_states or [])

    def winner_audits(self) -> list[StateAudit | None]:
        """Per state, the audit of its winner's refined solution (`Verifier.resolve`'s, with the
        continued 2x check), None where the state has no winner."""
        return [None if s.winner is None else s.candidates[s.winner].audit for s in self.states]

    def unverified(self, reference: bool = False) -> list[str]:
        """The reasons of the states without a verified winner (`StateScore.reason`), in state order."""
        states = self.reference_states if reference else self.states
        return [s.reason or f"state {s.index + 1}: not verified" for s in states or [] if s.winner is None]

    @property
    def reference_gap(self) -> float:
        """Phi_reference / Phi - 1 (NaN when either is missing)."""
        return self.phi_reference / self.phi - 1.0 if np.isfinite(self.phi_reference) and np.isfinite(self.phi) \
            else float("nan")

    def record(self, reference: bool = False) -> EvaluationRecord:
        """The score as an EvaluationRecord (mode "score"; each state's path is its winner's
        source and cold_cost the cold-only terminal cost), for the report and the journal;
        `reference`: the reference stage's winners instead (mode "reference", no W, cold_cost
        unset)."""
        if reference:
            return self._reference_record()
        states = []
        for s in self.states:
            sol, cold = s.solution, s.best_of(COLD)
            ok = sol is not None and sol.success
            states.append(StateResult(
                s.index, _status(s), ok,
                sol.terminal_cost if ok else np.nan, sol.objective if ok else np.nan,
                0 if sol is None else sol.iterations, sum(c.solution.cpu_s for c in s.candidates),
                "none" if s.winner is None else s.candidates[s.winner].source,
                sol.duration if ok else np.nan,
                np.nan if cold is None else cold.solution.terminal_cost))
        return EvaluationRecord(self.task, self.fingerprint, self.design.tolist(), self.phi, states,
                                self.constraints, self.g.tolist(), self.feasible, self.cpu_s, 0.0, "score",
                                solutions=self.solutions, W=self.W)

    def _reference_record(self) -> EvaluationRecord:
        if self.reference_states is None:
            raise ValueError("this score has no reference stage")
        states = []
        for s in self.reference_states:
            sol = s.solution
            ok = sol is not None and sol.success
            states.append(StateResult(
                s.index, _status(s), ok,
                sol.terminal_cost if ok else np.nan, sol.objective if ok else np.nan,
                0 if sol is None else sol.iterations, sum(c.solution.cpu_s for c in s.candidates),
                "none" if s.winner is None else s.candidates[s.winner].source, sol.duration if ok else np.nan))
        return EvaluationRecord(self.task, self.fingerprint, self.design.tolist(), self.phi_reference, states,
                                self.constraints, self.g.tolist(), self.feasible, self.reference_cpu_s, 0.0, "reference",
                                solutions=self.reference_solutions)

    def to_dict(self) -> dict[str, Any]:
        d = {"rule": RULE, "homotopy_steps": self.homotopy_steps, "verify_candidates": self.verify_candidates,
             "phi": _num(self.phi), "phi_cold": _num(self.phi_of(COLD)),
             "phi_standalone": _num(self.phi_of(STANDALONE)), "phi_own": _num(self.phi_of(OWN)),
             "verified": all(s.verified for s in self.states), "unverified": self.unverified(),
             "feasible": self.feasible,
             "cpu_s": round(self.cpu_s, 3), "states": _with_bands(self.states, self.band_objective_rtol)}
        d.update(band_objective_rtol=self.band_objective_rtol,
                 phi_band=resolution.score_band(d["states"], self.band_objective_rtol).to_dict())
        if self.reference_states is not None:
            ref_states = _with_bands(self.reference_states, self.band_objective_rtol)
            d.update(phi_reference=_num(self.phi_reference), reference_gap=_num(self.reference_gap),
                     phi_reference_band=resolution.score_band(ref_states, self.band_objective_rtol).to_dict(),
                     reference={"rule": REFERENCE_RULE, **self.reference_spec,
                                "verified": all(s.verified for s in self.reference_states),
                                "unverified": self.unverified(reference=True),
                                "cpu_s": round(self.reference_cpu_s, 3), "states": ref_states})
        return d


def _solutions(states: Sequence[StateScore]) -> list[OCPSolution | None]:
    out = []
    for s in states:
        best = s.best
        out.append(s.solution if s.winner is not None else (None if best is None else best.solution))
    return out


def _status(s: StateScore) -> str:
    """A state's status in the score's record: its winner's solver status, or why it has none."""
    if s.winner is not None:
        return s.solution.status
    return "no candidate" if s.best is None else f"unverified: {s.reason}"


def _with_bands(states: Sequence[StateScore], epsilon: float) -> list[dict[str, Any]]:
    """The states' dicts, each with its band (`resolution.score_state_band`)."""
    out = []
    for st in states:
        d = st.to_dict()
        d["band"] = resolution.score_state_band(d, epsilon).to_dict()
        out.append(d)
    return out


def _num(x: float) -> float | None:
    return float(x) if x is not None and np.isfinite(x) else None


def _mean(costs: list[float | None]) -> float:
    return float(np.mean(costs)) if costs and all(c is not None and np.isfinite(c) for c in costs) else float("nan")


def homotopy_designs(start: np.ndarray, design: np.ndarray, steps: int) -> list[np.ndarray]:
    """The K designs start + (k/K)(design - start), k = 1..K (the last is `design` exactly)."""
    start, design = np.asarray(start, float), np.asarray(design, float)
    return [start + (k / steps) * (design - start) for k in range(1, steps)] + [design.copy()] if steps else []


class Scorer:
    """Applies the scoring rule with one Evaluator's OCPs (and one Verifier for the audits).
    NACA 4412's cold solutions, the homotopy's start, are computed once and kept.

    Every solve and audit goes through `store` (`codesign.bench.store`: one key per solve, from the
    task's rule, the model, the design, the initial state and the start's key): a solve the
    store holds is served from it, so a score is the rule applied to stored solves and only
    what is new is solved. Without a store (`SolveStore(None)`) every call solves."""

    def __init__(self, evaluator: Evaluator, verifier: Verifier | None = None,
                 progress: Callable[[str], None] | None = None, store: SolveStore | None = None):
        """`progress` receives one line per step of `score` (the homotopy, each state as it
        is decided): the command line shows them on a terminal."""
        self.ev = evaluator
        self.task = evaluator.task
        self.verifier = verifier if verifier is not None else Verifier(self.task, evaluator.ocp)
        self.progress = progress
        self.store = store if store is not None else SolveStore(None)
        self.rule_key = rule_key(self.task)
        self._naca: list[OCPSolution] | None = None

    # -------------------------------------------------------------- solves, through the store
    def _key(self, kind: str, model: str, psi: np.ndarray, x0: Any, start: str = "") -> str:
        return solve_key(kind, self.rule_key, model, psi, x0, start)

    def _cold(self, psi: np.ndarray, W: np.ndarray, x0: np.ndarray) -> list[tuple[OCPSolution, str]]:
        """The Evaluator's two cold starts of one state at `psi`: [(solution, path)]."""
        got = self.store.solve_group(self.task.name, self._key("cold", "task", psi, x0),
                                     lambda: [(path, sol) for sol, path in self.ev.cold_candidates(W, x0)])
        return [(sol, path) for path, sol in got]

    def _warm(self, psi: np.ndarray, W: np.ndarray, x0: np.ndarray, start: OCPSolution) -> OCPSolution:
        """A warm solve on the task mesh from `start`, a solution on any mesh (issue #37, item 4:
        a refined winner is mapped onto the task mesh by interpolation in time, `ocp.transfer_start`)."""
        def solve() -> OCPSolution:
            s = arrays_of(start)
            if len(s.primal) != self.ev.ocp.n_x:
                s = transfer_start(self.ev.ocp, s, W)
            return self.ev.ocp.solve(W, x0, s, warm=True)
        return self.store.solve(self.task.name, self._key("warm", "task", psi, x0, solution_key(start)), solve)

    def _under(self, model: str, psi: np.ndarray, x0: np.ndarray, start: OCPSolution) -> OCPSolution:
        """The state's OCP under the wing model `model` ("screen", "reference"), warm from `start`."""
        def solve() -> OCPSolution:
            self.ev.prepare_reference()  # a one-off build, only when something is solved
            return self.ev.solve_under(model, psi, x0, arrays_of(start))
        return self.store.solve(self.task.name, self._key("warm", model, psi, x0, solution_key(start)), solve)

    def _resolve(self, index: int, psi: np.ndarray, W: np.ndarray | None, sol: OCPSolution,
                 model: str) -> tuple[StateAudit, OCPSolution]:
        """`Verifier.resolve` of one candidate (refined to tolerance, then audited), through the
        store: (the audit, the refined solution); a refined solution that resolved keeps its arrays."""
        x0 = np.asarray(self.task.ocp.initial_states[index], float)

        def run() -> tuple[dict[str, Any], OCPSolution, bool]:
            ref, a = self.verifier.resolve(index, psi, W, arrays_of(sol), self.refinement_rule(), model)
            out = replace(ref.solution, extras=dict(ref.solution.extras))  # never the candidate's own object
            return asdict(a), out, bool(a.resolved)
        audit, refined = self.store.audit(self.task.name, self._key("resolve", model, psi, x0, solution_key(sol)), run)
        return StateAudit(**audit), refined

    # -------------------------------------------------------------- starts
    def naca_solutions(self) -> list[OCPSolution]:
        """NACA 4412's solution per state by the cold rule (lowest objective of the two cold starts)."""
        if self._naca is None:
            psi = np.asarray(geometry.NACA4412, float)
            W, _, _ = self.ev.design_maps(psi)
            self._naca = [pick_lowest_objective(self._cold(psi, W, np.asarray(x0, float)))[0]
                          for x0 in self.task.ocp.initial_states]
        return self._naca

    def homotopy(self, design: np.ndarray) -> list[OCPSolution | None]:
        """Per state, the last of K warm solves along the line from NACA 4412 to `design` (a
        failed step leaves the previous converged solution as the next step's start); None
        where the last step failed or NACA 4412's own solve did."""
        steps = self.task.score.homotopy_steps
        prev: list[OCPSolution | None] = [s if s.success else None for s in self.naca_solutions()]
        last: list[OCPSolution | None] = list(prev)
        for psi in homotopy_designs(geometry.NACA4412, design, steps):
            W, _, _ = self.ev.design_maps(psi)
            for i, x0 in enumerate(self.task.ocp.initial_states):
                if prev[i] is None:
                    continue
                sol = self._warm(psi, W, np.asarray(x0, float), prev[i])
                last[i] = sol if sol.success else None
                if sol.success:
                    prev[i] = sol
        return last

    # -------------------------------------------------------------- the rule
    def score(self, design: Any, own: Sequence[OCPSolution | None] | None = None,
              cold: bool = True, homotopy: bool = True,
              given: Sequence[tuple[str, Sequence[OCPSolution | None]]] = (),
              pool: Sequence[tuple[str, Sequence[OCPSolution | None]]] = (),
              reference: bool | None = None) -> Score:
        """Score one design (18,). `own`: the strategy's solutions for it (re-solved warm);
        `given`: (source, solutions) already solved at this design, taken as they are (the
        pooled score's "run"); `pool`: (source, solutions) of other designs, re-solved warm.
        `cold` / `homotopy` switch those starts off (the pooled score reuses the run's).
        `reference`: run the reference stage (default: the task's `[score] reference`).
        Raises geometry.DesignError for a design outside the task's box, before any solve."""
        t0 = time.process_time()
        psi = self.task.check_design(design)
        W, g, report = self.ev.design_maps(psi)
        starts = self.homotopy(psi) if homotopy and self.task.score.homotopy_steps else None
        if starts is not None:
            self._say(f"design homotopy from NACA 4412: {self.task.score.homotopy_steps} steps per state done "
                      f"({time.process_time() - t0:.0f} CPU s so far)")
        states = []
        for i, x0 in enumerate(self.task.ocp.initial_states):
            x0 = np.asarray(x0, float)
            cands: list[Candidate] = []
            if cold:
                cands += [Candidate(path, sol) for sol, path in self._cold(psi, W, x0)]
            if starts is not None and starts[i] is not None:
                cands.append(Candidate("homotopy", starts[i]))  # the line's last step is this design
            for source, sols in given:
                if i < len(sols) and sols[i] is not None:
                    # a solution on another mesh (a refined winner) is a start, re-solved on the task mesh
                    on_mesh = len(sols[i].primal) == self.ev.ocp.n_x or not sols[i].success
                    cands.append(Candidate(source, sols[i] if on_mesh else self._warm(psi, W, x0, sols[i])))
            for source, sols in ([("own", own)] if own is not None else []) + list(pool):
                if i < len(sols) and sols[i] is not None and sols[i].success:
                    cands.append(Candidate(source, self._warm(psi, W, x0, sols[i])))
            state = self._pick(i, psi, W, cands)
            if self.task.score.refined_candidates:
                state = self._refined(i, psi, W, state)
            states.append(state)
            self._say(_state_line(states[-1], len(self.task.ocp.initial_states), time.process_time() - t0))
        score = Score(self.task.name, self.task.fingerprint(), psi, W, np.asarray(g), report, states,
                      time.process_time() - t0, self.task.score.homotopy_steps, self.task.score.verify_candidates,
                      band_objective_rtol=self.task.score.band_objective_rtol)
        if self.task.score.uses_reference if reference is None else reference:
            t1 = time.process_time()
            score.reference_states = []
            for i, x0 in enumerate(self.task.ocp.initial_states):
                score.reference_states.append(self._reference_state(i, psi, np.asarray(x0, float), states[i]))
                self._say(_state_line(score.reference_states[-1], len(self.task.ocp.initial_states),
                                      time.process_time() - t0, "under NeuralFoil"))
            score.reference_cpu_s = time.process_time() - t1
            score.cpu_s = time.process_time() - t0
            sp = self.task.score
            score.reference_spec = {"model": sp.reference, "reference_solves": sp.reference_solves,
                                    "screen": {"alpha_deg": sp.screen_alpha_deg,
                                               "degree": [sp.screen_degree_alpha, sp.screen_degree_re],
                                               "nodes": [sp.screen_n_alpha, sp.screen_n_re]}}
        return score

    def _say(self, line: str) -> None:
        if self.progress is not None:
            self.progress(line)

    def refinement_rule(self) -> RefinementRule:
        """The task's mesh refinement to tolerance (`[verify] local_error_max`, `[score] mesh_*`)."""
        sp = self.task.score
        return RefinementRule(self.task.verify.local_error_max, sp.mesh_passes, sp.mesh_max_intervals,
                              sp.mesh_max_split, sp.mesh_order, sp.mesh_grading,
                              sp.mesh_interval_multiple)

    def _pick(self, index: int, psi: np.ndarray, W: np.ndarray | None, cands: list[Candidate],
              model: str = "task") -> StateScore:
        """The rule's choice among one state's candidates (solved under `model`: "task", or
        "reference", audited with NeuralFoil as the wing): the converged ones, lowest objective
        first, one per local solution (`same_solution`); the first `verify_candidates` are refined
        to tolerance and audited in turn (`Verifier.resolve`: local error, replay, the continued 2x
        check), and the first resolved wins with its refined solution. None resolved: the state
        has no winner (issue #37: no unverified number stands in), its reason the first's."""
        order = sorted((k for k, c in enumerate(cands) if c.solution.success),
                       key=lambda k: cands[k].solution.objective)
        tried, first = [], None
        for k in order:
            c = cands[k]
            twin = next((o for o in tried if same_solution(o.solution, c.solution)), None)
            if twin is not None:
                c.same_as = twin.source
                continue
            if len(tried) == self.task.score.verify_candidates:
                break
            tried.append(c)
            a, refined = self._resolve(index, psi, W, c.solution, model)
            c.audited, c.passed, c.checks = True, bool(a.resolved), dict(a.checks)
            c.resolved, c.resolution, c.audit = refined, resolution_summary(a), a
            first = c.resolution if first is None else first
            if a.resolved:
                return StateScore(index, cands, k, True)
        reason = unresolved_reason(index, first, self.task.verify) if order else f"state {index + 1}: no converged candidate"
        return StateScore(index, cands, None, False, reason=reason)

    def _refined(self, index: int, psi: np.ndarray, W: np.ndarray, state: StateScore) -> StateScore:
        """Issue #25, item 2: the winner continued on the 2x mesh (the verifier's refined solve,
        which its audit made) and brought back to the task mesh. A converged point that is a new
        local solution joins the candidates as "refined"; if its objective is lower than the
        winner's (both on the task mesh), the rule picks again (so it wins if it resolves). Never
        a failed check."""
        sol = state.solution
        if sol is None:
            return state
        x0 = np.asarray(self.task.ocp.initial_states[index], float)
        fine = self.store.solve(self.task.name, self._key("refined", "task", psi, x0, solution_key(sol)),
                                lambda: self.verifier.refined_solve(W, arrays_of(sol)))
        back = self.store.solve(self.task.name, self._key("coarsened", "task", psi, x0, solution_key(fine)),
                                lambda: self.verifier.coarsened_solve(W, arrays_of(fine))) if fine.success else None
        note: dict[str, Any] = {"fine": solution_summary(fine),
                                "coarsened": None if back is None else solution_summary(back), "added": False}
        if back is not None and back.success:
            new = Candidate("refined", back)
            if len(distinct([c for c in state.candidates if c.solution.success] + [new], rtol=1e-6)) > \
                    len(distinct([c for c in state.candidates if c.solution.success], rtol=1e-6)):
                note["added"] = True
                if back.objective < state.candidates[state.winner].solution.objective:
                    # the rule's pick again, from scratch (the lowest objectives audited first), on
                    # fresh copies: the state given is left as it was
                    fresh = [replace(c, audited=False, passed=None, checks={}, resolved=None, resolution=None,
                                     same_as=None, audit=None) for c in state.candidates]
                    state = self._pick(index, psi, W, fresh + [new])
                else:
                    state = replace(state, candidates=state.candidates + [new])
        state.refined = note
        return state

    def _reference_state(self, index: int, psi: np.ndarray, x0: np.ndarray, state: StateScore) -> StateScore:
        """The reference stage for one state (module docstring): screen every distinct converged
        candidate of the task stage, solve the best `reference_solves` under NeuralFoil, pick."""
        from ..aero.aerodynamics import REFERENCE, SCREEN

        starts = distinct([c for c in state.candidates if c.solution.success])
        screened = [(c.source, self._under(SCREEN, psi, x0, c.solution)) for c in starts]
        ranked = distinct([Candidate(src, sol) for src, sol in screened if sol.success])
        ranked.sort(key=lambda c: c.solution.objective)
        if not ranked:  # no screening solve converged: NeuralFoil from the task stage's best starts
            ranked = sorted(starts, key=lambda c: c.solution.objective)
        finals = [Candidate(c.source, self._under(REFERENCE, psi, x0, c.solution),
                            screened=solution_summary(c.solution) if c.solution.extras.get("model") == SCREEN else None)
                  for c in ranked[: self.task.score.reference_solves]]
        pick = self._pick(index, psi, None, finals, model="reference")
        pick.screened = [{"source": src, **solution_summary(sol)} for src, sol in screened]
        return pick


def same_solution(a: OCPSolution, b: OCPSolution, rtol: float = 1e-9) -> bool:
    """Whether two solutions are the same local solution: objective and terminal cost both equal
    to `rtol`, relative."""
    return (abs(a.objective - b.objective) <= rtol * abs(b.objective)
            and abs(a.terminal_cost - b.terminal_cost) <= rtol * abs(b.terminal_cost))


def distinct(cands: list[Candidate], rtol: float = 1e-9) -> list[Candidate]:
    """The candidates whose solutions are not the same local solution as an earlier one's
    (objective and terminal cost both equal to `rtol`, relative): the first of each kept."""
    out: list[Candidate] = []
    for c in cands:
        if not any(same_solution(c.solution, o.solution, rtol) for o in out):
            out.append(c)
    return out


def _state_line(state: StateScore, n: int, cpu_s: float, model: str = "") -> str:
    """'state 2/4: terminal cost 16.61 (objective 583.5, from glide, verified on 66 intervals),
    31 CPU s so far', or 'state 2/4: NOT verified (state 2: local error 0.0031 at t = 0.041 s)'."""
    head = f"state {state.index + 1}/{n}{' ' + model if model else ''}:"
    if state.solution is None:
        if state.best is None:
            return f"{head} no converged candidate ({len(state.candidates)} tried), {cpu_s:.0f} CPU s so far"
        return f"{head} NOT verified ({state.reason}), {cpu_s:.0f} CPU s so far"
    c = state.candidates[state.winner]
    return (f"{head} terminal cost {state.solution.terminal_cost:.2f} (objective {state.solution.objective:.1f}, "
            f"from {c.source}, verified on {len(state.solution.h)} intervals), {cpu_s:.0f} CPU s so far")
