"""The scoring rule: a design's cost is the best verified trajectory found for it.

One rule for every strategy's final design, fixed before any result (README "Scoring rule",
the task file's `[score]` section). For each initial state the candidate solutions of the
state's OCP come from fixed kinds of start, every one solved here, at the design:

* ``glide``, ``continuation`` - the Evaluator's two cold starts (mesh-sequenced);
* ``homotopy`` - K warm steps on the straight line in psi from NACA 4412 (started from NACA
  4412's cold solution, K = `[score] homotopy_steps`);
* ``own`` - the strategy's own solution for the design, re-solved warm;
* ``run`` / ``pool:<cell>`` - in the bench's pooled score (`codesign.rescore`): the run's
  scored solution, and every final solution of every other cell of the same task, re-solved
  warm at this design.

Among the converged candidates, lowest OCP objective first (what the planner minimises and
would fly, not the terminal cost), the first `[score] verify_candidates` are audited in turn
by `codesign.verify` without refinement (local error, open-loop replay, surrogate along the
path); the first that passes wins. If none of them passes, the lowest objective wins and the
state is marked unverified. The winner's terminal cost counts; Phi is their mean (NaN unless
every state has a converged candidate). Beside it, by the same ranking over a subset of the
candidates (no audit): the cold-only value, the standalone value (cold + homotopy: what
`codesign evaluate` reports) and the own-start value.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any, Callable, Sequence

import numpy as np

from . import geometry, resolution
from .evaluator import EvaluationRecord, Evaluator, StateResult, pick_lowest_objective
from .ocp import OCPSolution
from .verify import Verifier

#: Candidate sources of each subset value reported beside Phi.
COLD = ("glide", "continuation")
STANDALONE = COLD + ("homotopy",)
OWN = ("own",)

RULE = ("per state: candidates from the cold starts, a K-step design homotopy from NACA 4412, the strategy's "
        "own solution and (bench) every other cell's final solution, all re-solved at the design; among the "
        "converged, lowest OCP objective first, the first verify_candidates are audited (local error, replay, "
        "surrogate) and the first that passes wins, else the lowest objective counts unverified; Phi = mean "
        "terminal cost of the winners")
REFERENCE_RULE = ("under the reference model (NeuralFoil itself, the surrogate's flat-plate gate): every distinct "
                  "converged candidate re-solved under the screening fit, the reference_solves lowest screened "
                  "objectives re-solved under NeuralFoil, the same audit (NeuralFoil as the wing) and lowest-objective "
                  "pick; Phi_reference = mean terminal cost of those winners, what the table ranks by")


@dataclass
class Candidate:
    """One solved start of one state: where it came from, the solution and (if audited) its checks."""

    source: str
    solution: OCPSolution
    audited: bool = False
    passed: bool | None = None
    checks: dict[str, bool] = field(default_factory=dict)
    screened: dict[str, Any] | None = None  # a reference candidate: the screening solve it started from

    def to_dict(self) -> dict[str, Any]:
        d = solution_summary(self.solution)
        d = {"source": self.source, **d, "audited": self.audited, "passed": self.passed, "checks": self.checks}
        if self.screened is not None:
            d["screened"] = self.screened
        return d


def solution_summary(s: OCPSolution) -> dict[str, Any]:
    """Status, objective, terminal cost, iterations and CPU s of one solve (JSON-ready)."""
    return {"status": s.status, "converged": bool(s.success),
            "objective": _num(s.objective) if s.success else None,
            "terminal_cost": _num(s.terminal_cost) if s.success else None,
            "iterations": int(s.iterations), "cpu_s": round(float(s.cpu_s), 4)}


@dataclass
class StateScore:
    """The candidates of one initial state and the winner (an index into them, None if none converged)."""

    index: int
    candidates: list[Candidate]
    winner: int | None
    verified: bool
    screened: list[dict[str, Any]] = field(default_factory=list)  # reference stage: every screening solve
    refined: dict[str, Any] | None = None  # the winner continued on the 2x mesh and brought back (issue #25)

    @property
    def solution(self) -> OCPSolution | None:
        return None if self.winner is None else self.candidates[self.winner].solution

    def best_of(self, sources: Sequence[str]) -> Candidate | None:
        """The converged candidate of those sources with the lowest objective (no audit)."""
        good = [c for c in self.candidates if c.source in sources and c.solution.success]
        return min(good, key=lambda c: c.solution.objective) if good else None

    def to_dict(self) -> dict[str, Any]:
        w = None if self.winner is None else self.candidates[self.winner]
        d = {"index": self.index, "source": None if w is None else w.source, "verified": self.verified,
             "objective": None if w is None else _num(w.solution.objective),
             "terminal_cost": None if w is None else _num(w.solution.terminal_cost),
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
    band_objective_rtol: float = 0.0  # epsilon of the bands (`codesign.resolution`)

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
        return [s.solution for s in self.states]

    @property
    def phi_reference(self) -> float:
        """Phi under the reference model: the mean terminal cost of the reference stage's
        winners (NaN unless every state has one, or without the stage)."""
        if self.reference_states is None:
            return float("nan")
        return _mean([None if s.solution is None else s.solution.terminal_cost for s in self.reference_states])

    @property
    def reference_solutions(self) -> list[OCPSolution | None]:
        return [s.solution for s in self.reference_states or []]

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
                s.index, "no candidate" if sol is None else sol.status, ok,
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
                s.index, "no candidate" if sol is None else sol.status, ok,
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
             "verified": all(s.verified for s in self.states), "feasible": self.feasible,
             "cpu_s": round(self.cpu_s, 3), "states": _with_bands(self.states, self.band_objective_rtol)}
        d.update(band_objective_rtol=self.band_objective_rtol,
                 phi_band=resolution.score_band(d["states"], self.band_objective_rtol).to_dict())
        if self.reference_states is not None:
            ref_states = _with_bands(self.reference_states, self.band_objective_rtol)
            d.update(phi_reference=_num(self.phi_reference), reference_gap=_num(self.reference_gap),
                     phi_reference_band=resolution.score_band(ref_states, self.band_objective_rtol).to_dict(),
                     reference={"rule": REFERENCE_RULE, **self.reference_spec,
                                "verified": all(s.verified for s in self.reference_states),
                                "cpu_s": round(self.reference_cpu_s, 3), "states": ref_states})
        return d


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
    NACA 4412's cold solutions, the homotopy's start, are computed once and kept."""

    def __init__(self, evaluator: Evaluator, verifier: Verifier | None = None,
                 progress: Callable[[str], None] | None = None):
        """`progress` receives one line per step of `score` (the homotopy, each state as it
        is decided): the command line shows them on a terminal."""
        self.ev = evaluator
        self.task = evaluator.task
        self.verifier = verifier if verifier is not None else Verifier(self.task, evaluator.ocp)
        self.progress = progress
        self._naca: list[OCPSolution] | None = None

    # -------------------------------------------------------------- starts
    def naca_solutions(self) -> list[OCPSolution]:
        """NACA 4412's solution per state by the cold rule (lowest objective of the two cold starts)."""
        if self._naca is None:
            W, _, _ = self.ev.design_maps(geometry.NACA4412)
            self._naca = [pick_lowest_objective(self.ev.cold_candidates(W, np.asarray(x0, float)))[0]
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
                sol = self.ev.ocp.solve(W, np.asarray(x0, float), prev[i], warm=True)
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
                cands += [Candidate(path, sol) for sol, path in self.ev.cold_candidates(W, x0)]
            if starts is not None and starts[i] is not None:
                cands.append(Candidate("homotopy", starts[i]))  # the line's last step is this design
            for source, sols in given:
                if i < len(sols) and sols[i] is not None:
                    cands.append(Candidate(source, sols[i]))
            for source, sols in ([("own", own)] if own is not None else []) + list(pool):
                if i < len(sols) and sols[i] is not None and sols[i].success:
                    cands.append(Candidate(source, self.ev.ocp.solve(W, x0, sols[i], warm=True)))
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
            self.ev.prepare_reference()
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

    def _pick(self, index: int, psi: np.ndarray, W: np.ndarray | None, cands: list[Candidate],
              model: str = "task") -> StateScore:
        """The rule's choice among one state's candidates (see the module docstring), solved
        under `model` ("task", or "reference": audited with NeuralFoil as the wing)."""
        order = sorted((k for k, c in enumerate(cands) if c.solution.success),
                       key=lambda k: cands[k].solution.objective)
        for k in order[: self.task.score.verify_candidates]:
            a = self.verifier.audit_state(index, psi, W, cands[k].solution, refine=False, model=model)
            cands[k].audited, cands[k].passed, cands[k].checks = True, bool(a.passed), dict(a.checks)
            if a.passed:
                return StateScore(index, cands, k, True)
        return StateScore(index, cands, order[0] if order else None, False)

    def _refined(self, index: int, psi: np.ndarray, W: np.ndarray, state: StateScore) -> StateScore:
        """Issue #25, item 2: the winner continued on the 2x mesh (the verifier's refined solve,
        which its audit then reuses) and brought back to the task mesh. A converged point that is
        a new local solution joins the candidates as "refined"; if its objective is lower than the
        winner's, the rule picks again (so it wins if it passes its audit). Never a failed check."""
        sol = state.solution
        if sol is None:
            return state
        fine = self.verifier.refined_solve(W, sol)
        back = self.verifier.coarsened_solve(W, fine) if fine.success else None
        note: dict[str, Any] = {"fine": solution_summary(fine),
                                "coarsened": None if back is None else solution_summary(back), "added": False}
        if back is not None and back.success:
            new = Candidate("refined", back)
            if len(distinct([c for c in state.candidates if c.solution.success] + [new], rtol=1e-6)) > \
                    len(distinct([c for c in state.candidates if c.solution.success], rtol=1e-6)):
                note["added"] = True
                cands = state.candidates + [new]
                if back.objective < sol.objective:
                    for c in cands:  # the rule's pick again, from scratch: the lowest objectives audited first
                        c.audited, c.passed, c.checks = False, None, {}
                    state = self._pick(index, psi, W, cands)
                else:
                    state.candidates = cands
        state.refined = note
        return state

    def _reference_state(self, index: int, psi: np.ndarray, x0: np.ndarray, state: StateScore) -> StateScore:
        """The reference stage for one state (module docstring): screen every distinct converged
        candidate of the task stage, solve the best `reference_solves` under NeuralFoil, pick."""
        from .aerodynamics import REFERENCE, SCREEN

        starts = distinct([c for c in state.candidates if c.solution.success])
        screened = [(c.source, self.ev.solve_under(SCREEN, psi, x0, c.solution)) for c in starts]
        ranked = distinct([Candidate(src, sol) for src, sol in screened if sol.success])
        ranked.sort(key=lambda c: c.solution.objective)
        if not ranked:  # no screening solve converged: NeuralFoil from the task stage's best starts
            ranked = sorted(starts, key=lambda c: c.solution.objective)
        finals = [Candidate(c.source, self.ev.solve_under(REFERENCE, psi, x0, c.solution),
                            screened=solution_summary(c.solution) if c.solution.extras.get("model") == SCREEN else None)
                  for c in ranked[: self.task.score.reference_solves]]
        pick = self._pick(index, psi, None, finals, model="reference")
        pick.screened = [{"source": src, **solution_summary(sol)} for src, sol in screened]
        return pick


def distinct(cands: list[Candidate], rtol: float = 1e-9) -> list[Candidate]:
    """The candidates whose solutions are not the same local solution as an earlier one's
    (objective and terminal cost both equal to `rtol`, relative): the first of each kept."""
    out: list[Candidate] = []
    for c in cands:
        s = c.solution
        if not any(abs(s.objective - o.solution.objective) <= rtol * abs(o.solution.objective)
                   and abs(s.terminal_cost - o.solution.terminal_cost) <= rtol * abs(o.solution.terminal_cost)
                   for o in out):
            out.append(c)
    return out


def _state_line(state: StateScore, n: int, cpu_s: float, model: str = "") -> str:
    """'state 2/4: terminal cost 16.61 (objective 583.5, from glide, verified), 31 CPU s so far'."""
    head = f"state {state.index + 1}/{n}{' ' + model if model else ''}:"
    if state.solution is None:
        return f"{head} no converged candidate ({len(state.candidates)} tried), {cpu_s:.0f} CPU s so far"
    c = state.candidates[state.winner]
    return (f"{head} terminal cost {state.solution.terminal_cost:.2f} (objective {state.solution.objective:.1f}, "
            f"from {c.source}, {'verified' if state.verified else 'NOT verified'}), {cpu_s:.0f} CPU s so far")
