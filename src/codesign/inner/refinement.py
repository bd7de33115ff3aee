"""Mesh refinement to tolerance: continue a solution on finer meshes until every interval's
local error passes (issue #37; ARCHITECTURE: "a final solve is refined until its audit passes").

    pass 0: the solution's local errors e_j (the verifier's: each interval re-integrated by an
            adaptive integrator of independent equations, scaled per component);
    while some e_j > tol and the cap is not reached:
        split the failing intervals (`codesign.inner.mesh`: pieces from e_j / tol, neighbours graded),
        continue the solution warm on the new mesh (`ocp.transfer_start`), measure e_j again.

The cap (`[score] mesh_passes`, `mesh_max_intervals`) ends a refinement that does not reach the
tolerance: the solution is then *not resolved*, and the scoring rule does not let it win
(`codesign.bench.scoring`). A failed solve on a refined mesh ends it too, with the last converged
solution and the solver's status as the reason. The loop is generic: the error and the solve
are functions given by the caller (the scoring rule: the task surrogate or NeuralFoil), so the
same driver refines under any wing model, and tests drive it with manufactured errors.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field
from typing import Any, Callable

import numpy as np

from . import mesh as meshes
from .glider import STATE_NAMES
from .ocp import OCPSolution


@dataclass(frozen=True)
class RefinementRule:
    """The refinement's numbers: tol, the largest scaled local error an interval may keep
    (`[verify] local_error_max`); passes, the most refined meshes tried (`[score] mesh_passes`);
    max_intervals, the largest mesh (`[score] mesh_max_intervals`); max_split, order, grading
    and multiple, `codesign.inner.mesh.split_counts` / `graded` / `rounded_up`'s (`[score]
    mesh_max_split`, `mesh_order`, `mesh_grading`, `mesh_interval_multiple`)."""

    tol: float
    passes: int
    max_intervals: int
    max_split: int = 12
    order: float = 2.5
    grading: float = 2.0
    multiple: int = 1

    def next_mesh(self, ratios: np.ndarray, errors: np.ndarray) -> np.ndarray:
        """The mesh after one pass over interval errors `errors` (M,)."""
        counts = meshes.split_counts(errors, self.tol, self.order, self.max_split)
        counts = meshes.graded(counts, ratios, self.grading)
        return meshes.split(ratios, meshes.rounded_up(counts, ratios, self.multiple))


@dataclass
class MeshPass:
    """One mesh of a refinement and the solution's local error on it. `solve`: the solve that
    made the solution on this mesh (None for pass 0, the solution refined); `worst_*`: where
    the largest scaled error sits (interval, its start time s, state component)."""

    intervals: int
    smallest_step_s: float
    local_error_max: float | None
    failing: int | None
    worst_interval: int | None = None
    worst_time_s: float | None = None
    worst_state: str | None = None
    solve: dict[str, Any] | None = None
    error_cpu_s: float = 0.0


@dataclass
class Refinement:
    """The outcome: `solution` (the last converged, on `ratios`), `resolved` (every interval
    within tol), `reason` (why not, else None), the passes, CPU s of the solves and of the
    error measurements, and the final scaled local errors (M, 7)."""

    solution: OCPSolution
    ratios: np.ndarray
    resolved: bool
    reason: str | None
    passes: list[MeshPass] = field(default_factory=list)
    errors: np.ndarray | None = None
    solve_cpu_s: float = 0.0
    error_cpu_s: float = 0.0

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready: resolved, reason, the final mesh (intervals, smallest and largest step),
        its worst local error and where, and every pass."""
        last = self.passes[-1] if self.passes else None
        return {"resolved": self.resolved, "reason": self.reason,
                "mesh": meshes.summary(self.ratios, self.solution.h),
                "local_error_max": None if last is None else last.local_error_max,
                "worst_interval": None if last is None else last.worst_interval,
                "worst_time_s": None if last is None else last.worst_time_s,
                "worst_state": None if last is None else last.worst_state,
                "solve_cpu_s": round(self.solve_cpu_s, 3), "error_cpu_s": round(self.error_cpu_s, 3),
                "passes": [asdict(p) for p in self.passes]}


ErrorsOf = Callable[[OCPSolution], np.ndarray]
SolveOn = Callable[[np.ndarray, OCPSolution], OCPSolution]


def measured(sol: OCPSolution, ratios: np.ndarray, errors_of: ErrorsOf, tol: float,
             solve: dict[str, Any] | None = None) -> tuple[MeshPass, np.ndarray | None, str | None]:
    """One pass's record: the scaled local errors (M, 7) of `sol` on `ratios` and where the
    worst is; (pass, errors or None, the integrator's failure or None)."""
    t0 = time.process_time()
    h = np.asarray(sol.h, dtype=float)
    try:
        E = np.asarray(errors_of(sol), dtype=float)
    except RuntimeError as exc:
        p = MeshPass(len(ratios), float(h.min()), None, None, solve=solve, error_cpu_s=time.process_time() - t0)
        return p, None, f"integration: {exc}"
    e = np.where(np.isfinite(E), E, np.inf).max(axis=1)
    k = int(np.argmax(e))
    t_start = np.concatenate([[0.0], np.cumsum(h)])
    p = MeshPass(len(ratios), float(h.min()), float(e.max()), int((e > tol).sum()), k, float(t_start[k]),
                 STATE_NAMES[int(np.argmax(np.where(np.isfinite(E[k]), E[k], np.inf)))], solve=solve,
                 error_cpu_s=time.process_time() - t0)
    return p, E, None


def refine_to_tolerance(sol: OCPSolution, ratios: np.ndarray, errors_of: ErrorsOf, solve_on: SolveOn,
                        rule: RefinementRule) -> Refinement:
    """Refine `sol` (converged, on mesh `ratios`) until every interval's scaled local error
    (`errors_of(solution)` -> (M, 7)) is within `rule.tol`, each refined mesh solved by
    `solve_on(new ratios, previous solution)` (a warm continuation), or until the cap."""
    if not sol.success:
        raise ValueError("refinement starts from a converged solution")
    cur, r = sol, np.asarray(ratios, dtype=float)
    out = Refinement(cur, r, False, None)
    solve: dict[str, Any] | None = None
    for k in range(rule.passes + 1):
        p, E, failure = measured(cur, r, errors_of, rule.tol, solve)
        out.passes.append(p)
        out.error_cpu_s += p.error_cpu_s
        out.solution, out.ratios, out.errors = cur, r, E
        if failure is not None:
            out.reason = failure
            return out
        if p.failing == 0:
            out.resolved = True
            return out
        if k == rule.passes:
            out.reason = (f"local error {p.local_error_max:.3g} > {rule.tol:g} at t = {p.worst_time_s:.3f} s "
                          f"({p.worst_state}) after {rule.passes} refinement passes (the cap)")
            return out
        new = rule.next_mesh(r, E.max(axis=1))
        if len(new) > rule.max_intervals:
            out.reason = (f"local error {p.local_error_max:.3g} > {rule.tol:g} at t = {p.worst_time_s:.3f} s "
                          f"({p.worst_state}); the next mesh has {len(new)} intervals, over the cap of "
                          f"{rule.max_intervals}")
            return out
        nxt = solve_on(new, cur)
        out.solve_cpu_s += float(nxt.cpu_s)
        solve = {"status": nxt.status, "iterations": int(nxt.iterations), "cpu_s": round(float(nxt.cpu_s), 3),
                 "objective": float(nxt.objective) if nxt.success else None,
                 "terminal_cost": float(nxt.terminal_cost) if nxt.success else None}
        if not nxt.success:
            out.passes.append(MeshPass(len(new), float(np.min(new) * np.sum(cur.h) / np.sum(new)), None, None,
                                       solve=solve))
            out.reason = (f"the solve on the refined mesh of {len(new)} intervals failed ({nxt.status}); "
                          f"local error {p.local_error_max:.3g} at t = {p.worst_time_s:.3f} s before it")
            return out
        cur, r = nxt, new
    return out  # not reached: the loop returns at k == rule.passes
