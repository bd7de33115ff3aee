"""The collocation mesh of a final solve, and its refinement to tolerance (issue #37).

A mesh is the interval ratios r (M,): collocation interval j lasts r_j regular steps h, the
manoeuvre's one free duration being h sum(r) (the tasks' `uniform_steps`). The task's own mesh
is its steps' ratios (`[ocp] horizon`, `start_steps`) split evenly into their `segments`.

Refinement (the method of Patterson, Hager & Rao 2015 and of Dymos's grid refinement, h part):
each interval whose local error e_j exceeds the tolerance is split into

    n_j = clip(ceil((e_j / tol)^(1 / order)), 2, max_split)

equal intervals, `order` being the error's assumed order in the interval length; then every
pair of neighbours is brought within a length ratio of `grading` by splitting the longer one
(a mesh whose interval lengths jump by more lets the solution move its transient onto the
unrefined neighbour: measured on perching cmaes seed 2, state 3, NOTES "Mesh refinement to
tolerance"); last, the longest pieces are split once more until the interval count is a
multiple of `multiple` (fewer distinct NLPs to build). The sum of the ratios, so the duration's
bounds, is unchanged. Only splits: the degree stays the task's (`[ocp] degree`), since the
intervals that fail are the start's transient, where the control saturates and chatters between
its bounds (a non-smooth stretch a higher degree does not resolve).

`MeshOCPs` holds the NLPs a task's refined solves need: the task mesh's own and one NLP per
interval count whose ratios are parameters (`GliderOCP(task, intervals=M)`), so a new mesh of a
count seen before costs no build. Pure functions but `MeshOCPs`; nothing here knows about
designs, models' names or the clock.
"""

from __future__ import annotations

from collections import OrderedDict
from typing import Any, Callable

import numpy as np

from ..task import Task
from .ocp import GliderOCP, OCPSolution


def task_mesh(task: Task) -> np.ndarray:
    """The task's own mesh as interval ratios (M,): each step's ratio split evenly over its segments."""
    o = task.ocp
    return np.repeat(o.step_ratios() / o.segments, o.segments)


def mesh_of(sol: OCPSolution, task: Task) -> np.ndarray:
    """The interval ratios of a solution's mesh, read off its interval lengths (their sum kept
    at the task mesh's, which refinement keeps): the task mesh itself when it is that."""
    base = task_mesh(task)
    h = np.asarray(sol.h, dtype=float)
    r = h * (base.sum() / h.sum())
    return base if len(r) == len(base) and np.allclose(r, base, rtol=1e-9, atol=0.0) else r


def is_task_mesh(ratios: np.ndarray, task: Task) -> bool:
    base = task_mesh(task)
    return len(ratios) == len(base) and bool(np.allclose(ratios, base, rtol=1e-9, atol=0.0))


def split_counts(errors: np.ndarray, tol: float, order: float, max_split: int) -> np.ndarray:
    """Pieces per interval (M,) for local errors `errors` (M,): 1 where e_j <= tol, else
    clip(ceil((e_j / tol)^(1 / order)), 2, max_split) (the module docstring)."""
    e = np.asarray(errors, dtype=float)
    if tol <= 0 or order <= 0 or max_split < 2:
        raise ValueError(f"need tol > 0, order > 0 and max_split >= 2, got {tol}, {order}, {max_split}")
    bad = ~(e <= tol)  # a NaN error (the integrator failed there) is a failing interval
    with np.errstate(invalid="ignore", over="ignore"):
        wanted = np.ceil(np.where(np.isfinite(e), e / tol, np.inf) ** (1.0 / order))
    return np.where(bad, np.clip(np.nan_to_num(wanted, posinf=max_split), 2, max_split), 1).astype(int)


def graded(counts: np.ndarray, ratios: np.ndarray, grading: float) -> np.ndarray:
    """`counts` raised until every two neighbouring intervals' lengths (ratios / counts) are
    within a factor `grading` (>= 1; the longer one split more), the least such raise."""
    if grading < 1:
        raise ValueError(f"grading must be >= 1, got {grading}")
    n, r = np.array(counts, dtype=int), np.asarray(ratios, dtype=float)
    changed = True
    while changed:
        changed = False
        for a, b in ((j, j + 1) for j in range(len(r) - 1)):
            for long, short in ((a, b), (b, a)):
                limit = grading * r[short] / n[short]
                if r[long] / n[long] > limit * (1 + 1e-12):
                    n[long] = int(np.ceil(r[long] / limit * (1 - 1e-12)))
                    changed = True
    return n


def rounded_up(counts: np.ndarray, ratios: np.ndarray, multiple: int) -> np.ndarray:
    """`counts` with pieces added, one at a time to the interval whose pieces are longest
    (ratios / counts; the first such), until their sum is a multiple of `multiple` (>= 1).
    Halving the longest piece of a mesh graded within a factor g >= 2 keeps it graded (its
    neighbours are no longer than it), so this never undoes `graded`; it only bounds the number
    of distinct interval counts, hence of NLPs built and of JAX compilations (`MeshOCPs`)."""
    if multiple < 1:
        raise ValueError(f"multiple must be >= 1, got {multiple}")
    n, r = np.array(counts, dtype=int), np.asarray(ratios, dtype=float)
    while n.sum() % multiple:
        n[int(np.argmax(r / n))] += 1
    return n


def split(ratios: np.ndarray, counts: np.ndarray) -> np.ndarray:
    """The mesh with interval j split into counts[j] equal intervals."""
    r, n = np.asarray(ratios, dtype=float), np.asarray(counts, dtype=int)
    if r.shape != n.shape or np.any(n < 1):
        raise ValueError("one count >= 1 per interval")
    return np.repeat(r / n, n)


def doubled(ratios: np.ndarray) -> np.ndarray:
    """Every interval halved: the mesh of the refinement check (`[verify] refinement_change_max`)."""
    return split(ratios, np.full(len(ratios), 2))


def summary(ratios: np.ndarray, h: np.ndarray) -> dict[str, Any]:
    """A mesh as score.json records it: intervals, and the smallest and largest interval (s)
    of a solution with interval lengths h on it."""
    h = np.asarray(h, dtype=float)
    return {"intervals": int(len(ratios)), "smallest_step_s": float(h.min()), "largest_step_s": float(h.max())}


class MeshOCPs:
    """A task's NLPs by mesh: `base` (the task mesh's, the Evaluator's) and, for any other
    mesh, one parametric-mesh NLP per interval count (`GliderOCP(task, intervals=M)`, built on
    first use, the last `keep` kept), viewed on the mesh's ratios; the same for the OCP under a
    batched wing model (`codesign.inner.model_ocp.ModelOCP`, `model_ocp`)."""

    def __init__(self, task: Task, base: GliderOCP, base_model: Callable[[], Any] | None = None, keep: int = 32,
                 model_max_cpu_time: float | None = None):
        self.task, self.base, self.keep = task, base, keep
        self._base_model = base_model
        self.model_max_cpu_time = model_max_cpu_time or task.score.reference_max_cpu_time
        self._ocps: OrderedDict[int, GliderOCP] = OrderedDict()
        self._models: OrderedDict[int, Any] = OrderedDict()
        #: CPU s spent building NLPs (the refinement's one-off cost per interval count)
        self.build_cpu_s = 0.0

    def ocp(self, ratios: np.ndarray) -> GliderOCP:
        """The task surrogate's NLP on mesh `ratios` (the base itself on the task mesh)."""
        if is_task_mesh(ratios, self.task):
            return self.base
        return self._parametric(len(ratios)).on(ratios)

    def model_ocp(self, ratios: np.ndarray) -> tuple[Any, np.ndarray | None]:
        """(the NLP under a batched wing model for mesh `ratios`, the `mesh` argument its
        `solve` takes: None on the task mesh, else the ratios)."""
        if is_task_mesh(ratios, self.task) and self._base_model is not None:
            return self._base_model(), None
        from .model_ocp import ModelOCP
        M = len(ratios)
        if M not in self._models:
            import time
            t0 = time.process_time()
            scale = max(1.0, M / len(task_mesh(self.task)))
            self._models[M] = ModelOCP(self._parametric(M), max_cpu_time=self.model_max_cpu_time * scale)
            self.build_cpu_s += time.process_time() - t0
            while len(self._models) > self.keep:
                self._models.popitem(last=False)
        self._models.move_to_end(M)
        return self._models[M], np.asarray(ratios, dtype=float)

    def _parametric(self, M: int) -> GliderOCP:
        if M not in self._ocps:
            import time
            t0 = time.process_time()
            self._ocps[M] = GliderOCP(self.task, intervals=M)
            self.build_cpu_s += time.process_time() - t0
            while len(self._ocps) > self.keep:
                self._ocps.popitem(last=False)
        self._ocps.move_to_end(M)
        return self._ocps[M]
