"""The bench's pooled score: every final design tried from every cell's final trajectories.

The runner scores each final design by the rule of `codesign.bench.scoring` from the starts it
has alone (cold, homotopy, own) and saves the winners (`final_solutions.npz`). Here, after
the bench, each cell's design is scored again by the same rule over a larger candidate set:
its run's scored solutions as they are (source ``run``) and every *other* cell's final
solutions of the same task, re-solved warm at this design (source ``pool:<task>/<strategy>/
seed<k>``), so Fixed is also tried from nested's trajectories and nested from CMA-ES's. The
winners are audited by `codesign.inner.verify` with refinement. Written per cell:

* ``score.json`` - the pooled score (`Score.to_dict`), the run's own values beside it
  (``phi_run``, ``phi_cold``, ``phi_standalone``, ``phi_own``), the audit and the final
  record (with trajectories) the report draws;
* ``scored_solutions.npz`` - the winners' OCP solutions (what ``codesign verify --run`` audits).

Everything it reads is committed (result.json, final_solutions.npz); a missing file is an
error naming it, never a silent fallback. The pool is the same for every cell of a task, so
the result does not depend on the order in which cells are scored.

Incremental (issue #38). Every solve goes through the bench's store of candidate solves
(`codesign.bench.store`, ``<out>/store``), shared with the runs' own final scores: a cell's score is
the rule applied to stored solves, and only the solves the store lacks are made (adding a
strategy solves its cells' final solutions warm at every other design, and what follows from
those new candidates). A cell whose inputs (`inputs_key`: the rule, its design, its own and every
pool member's final solutions) are those its score.json was made from is not opened at all; a
score.json is rewritten only when its contents apart from times change (`store.content`).
"""

from __future__ import annotations

import hashlib
import json
import multiprocessing as mp
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any, Callable

import numpy as np

from ..evaluator import Evaluator
from ..inner import interrupt
from ..inner.ocp import OCPSolution
from ..task import Task
from . import journal, runner, store

SCORE, SCORED_SOLUTIONS = "score.json", "scored_solutions.npz"
SCORED_REFERENCE = "scored_reference_solutions.npz"  # the reference stage's winners (under NeuralFoil)
Log = Callable[[str], None]


def cell_label(cell: Path) -> str:
    """``<task>/<strategy>/seed<k>`` of a cell directory ``.../runs/<task>/<strategy>/seed<k>``."""
    return "/".join(Path(cell).parts[-3:])


def finished_cells(out: str | Path) -> list[Path]:
    """Every cell under ``<out>/runs`` with a result.json (sorted). An unfinished cell (no
    result.json) is left out; the report shows it as incomplete."""
    return sorted(p.parent for p in Path(out, "runs").glob(f"*/*/seed*/{runner.RESULT}"))


def task_pool(cells: list[Path]) -> dict[str, list[tuple[str, list[OCPSolution | None]]]]:
    """Per task, (cell label, final solutions) of every cell that has a final design.
    Raises FileNotFoundError naming a cell's missing final_solutions.npz, ValueError naming a
    cell run without a final score (`codesign run --final-score none`: nothing to pool)."""
    pools: dict[str, list[tuple[str, list[OCPSolution | None]]]] = {}
    for cell in cells:
        d = json.loads((cell / runner.RESULT).read_text())
        if d.get("final_score") == "none":
            raise ValueError(f"{cell / runner.RESULT}: this run has no final score (--final-score none), so the "
                             f"bench cannot pool it; run it again without --final-score none (or remove {cell})")
        if d.get("final_record") is None:
            continue
        _, sols, task, _ = runner.final_solutions(cell)
        pools.setdefault(task, []).append((cell_label(cell), sols))
    return pools


def inputs_key(task: Task, design: np.ndarray, own: list[OCPSolution | None],
               others: list[tuple[str, list[OCPSolution | None]]], refine: bool = True) -> str:
    """What one cell's pooled score depends on: the task's rule (`store.rule_key`, every value
    that changes a solve; not its comments or path) and the [score] keys that choose among
    solves, the audit's 2x check on or off, the cell's design, its own final solutions and every
    pool member's (label and solutions, by `store.solution_key`). A score.json made from the
    same key is up to date; one new cell of the task changes the key of every other (a new
    candidate for each), and only its new solves are made (the store holds the rest)."""
    sp = task.score
    blob = [store.rule_key(task), [getattr(sp, k) for k in store.SELECTION_KEYS], bool(refine),
            store.array_key(np.asarray(design, dtype=float)),
            [None if s is None else store.solution_key(s) for s in own],
            [[label, [None if s is None else store.solution_key(s) for s in sols]] for label, sols in others]]
    return hashlib.sha256(json.dumps(blob).encode()).hexdigest()[:16]


_EVALUATORS: dict[str, Evaluator] = {}
_TASKS: dict[str, Task] = {}


def task_for(task: str, overrides: dict[str, Any]) -> Task:
    """The task a cell ran (its file with the bench's overrides; the quick bench overrides the
    horizon), read once per (task, overrides) in this process: cheap, no solver is built."""
    from ..task import load_task  # noqa: PLC0415

    key = json.dumps([task, overrides], sort_keys=True)
    if key not in _TASKS:
        t = load_task(task)
        _TASKS[key] = t.with_overrides(**overrides) if overrides else t
    return _TASKS[key]


def evaluator_for(task: str, overrides: dict[str, Any]) -> Evaluator:
    """One Evaluator per (task, overrides) in this process, on `task_for`'s task."""
    key = json.dumps([task, overrides], sort_keys=True)
    if key not in _EVALUATORS:
        _EVALUATORS[key] = Evaluator(task_for(task, overrides))
    return _EVALUATORS[key]


def bench_overrides(out: str | Path) -> dict[str, Any]:
    """The task overrides the bench in `out` ran with (bench.json's "overrides"; {} without one)."""
    try:
        return dict(json.loads((Path(out) / "bench.json").read_text()).get("overrides") or {})
    except (OSError, ValueError):
        return {}


def cell_inputs(cell: Path, pool: list[tuple[str, list[OCPSolution | None]]], overrides: dict[str, Any],
                refine: bool) -> str | None:
    """The cell's `inputs_key` (None for a run without a final design), from its files and the
    task as read (no solver built). Raises FileNotFoundError naming a missing file."""
    res = json.loads((cell / runner.RESULT).read_text())
    if res.get("final_record") is None:
        return None
    design, own, task, _ = runner.final_solutions(cell)
    label = cell_label(cell)
    others = [(f"pool:{lab}", sols) for lab, sols in pool if lab != label]
    return inputs_key(task_for(task, overrides), design, own, others, refine)


def score_cell(cell: str | Path, pool: list[tuple[str, list[OCPSolution | None]]], key: str = "",
               overrides: dict[str, Any] | None = None, refine: bool = True,
               store_root: str | Path | None = None, fresh: bool = False) -> dict[str, Any]:
    """The pooled score of one cell's final design (score.json's contents, written unless only
    its times would change). `key`: the cell's `inputs_key`; `overrides`: the task overrides the
    cell ran with; `refine=False` audits the winners without the 2x-mesh re-solve (score.json
    says so: "refined": false); `store_root`: the store of candidate solves (None: none, every
    solve made here); `fresh`: every solve made again, its record in the store replaced. Raises runner.ResumeError if the task file changed since the run,
    FileNotFoundError for a missing file."""
    cell = Path(cell)
    res = json.loads((cell / runner.RESULT).read_text())
    base = {"cell": cell_label(cell), "task": res["task"], "strategy": res["strategy"], "seed": res["seed"],
            "scored": time.strftime("%Y-%m-%d %H:%M:%S %Z"),
            "command": "codesign rescore" + ("" if refine else " --no-refine"),
            "phi_run": res.get("phi"), "run_score": res.get("score"), "inputs_key": key, "refined": refine}
    if res.get("final_record") is None:
        d = {**base, "phi": None, "score": None, "verify": None, "final_record": None,
             "pool": [], "note": "the run has no final design (no feasible design was found)"}
        _write_if_changed(cell / SCORE, d)
        return d
    design, own, task, fingerprint = runner.final_solutions(cell)
    ev = evaluator_for(task, overrides or {})
    if ev.task.fingerprint() != fingerprint:
        raise runner.ResumeError(f"{cell / runner.RESULT}: the task file {ev.task.path} changed since this run "
                                 f"(fingerprint {fingerprint} != {ev.task.fingerprint()}); it cannot be re-scored")
    others = [(f"pool:{label}", sols) for label, sols in pool if label != base["cell"]]
    t0 = time.process_time()
    sc = runner.scorer_for(ev, store_root, read=not fresh)
    score = sc.score(design, cold=False, homotopy=False, given=[("run", own)], pool=others)
    rec = score.record()
    verified = runner.audit(ev, rec, refine=refine, known=score.winner_audits())
    journal.save_solutions(cell / SCORED_SOLUTIONS, rec.solutions)
    if score.reference_states is not None:
        journal.save_solutions(cell / SCORED_REFERENCE, score.reference_solutions)
    run_score = res.get("score") or {}
    sd = score.to_dict()
    d = {**base, "phi": sd["phi"], "phi_reference": sd.get("phi_reference"), "reference_gap": sd.get("reference_gap"),
         "phi_cold": run_score.get("phi_cold"),
         "phi_standalone": run_score.get("phi_standalone"), "phi_own": run_score.get("phi_own"),
         "feasible": score.feasible, "cpu_s": round(time.process_time() - t0, 2),
         "pool": [label for label, _ in others], "score": sd, "verify": verified,
         "final_record": rec.to_dict(trajectories=True),
         "reference_record": None if score.reference_states is None else score.record(reference=True).to_dict(trajectories=True),
         "store_counts": sc.store.counts()}
    _write_if_changed(cell / SCORE, journal.json_safe(d))
    return d


def _write_if_changed(path: Path, d: dict[str, Any]) -> bool:
    """Write score.json unless the one there has the same contents apart from times and the
    store's counts (`store.content`); returns whether it was written."""
    try:
        old = json.loads(path.read_text())
    except (OSError, ValueError):
        old = None
    if old is not None and store.content(old) == store.content(json.loads(json.dumps(d))):
        return False
    journal.write_atomic(path, json.dumps(d, indent=1))
    return True


def scored_solutions(out: str | Path) -> tuple[np.ndarray, list[OCPSolution | None], str, str]:
    """(design (18,), the pooled score's solutions, task name, task fingerprint) of a scored
    cell, like `runner.final_solutions`. Raises FileNotFoundError naming a missing file,
    ValueError if the cell has no final design."""
    out = Path(out)
    for name in (SCORE, SCORED_SOLUTIONS, runner.RESULT):
        if not (out / name).is_file():
            raise FileNotFoundError(f"{out / name} is missing: run `codesign rescore --out <bench dir>` first")
    d = json.loads((out / SCORE).read_text())
    if d.get("final_record") is None:
        raise ValueError(f"{out / SCORE}: the run has no final design")
    res = json.loads((out / runner.RESULT).read_text())
    return (np.asarray(d["final_record"]["design"], dtype=float), journal.load_solutions(out / SCORED_SOLUTIONS),
            res["task"], res["task_fingerprint"])


def _score_in_worker(cell: str, pool: list[tuple[str, list[OCPSolution | None]]], key: str,
                     overrides: dict[str, Any], refine: bool, store_root: str | None = None,
                     fresh: bool = False) -> dict[str, Any]:
    interrupt.check()  # queued before the user's Ctrl-C reached this worker: not started
    try:
        d = score_cell(cell, pool, key, overrides, refine, store_root, fresh)
        return {"cell": d["cell"], "phi": d["phi"], "phi_reference": d.get("phi_reference"), "phi_run": d["phi_run"],
                "error": None, "store": d.get("store_counts"), "cpu_s": d.get("cpu_s")}
    except Exception as exc:  # noqa: BLE001 - recorded, the other cells go on
        return {"cell": cell_label(Path(cell)), "phi": None, "phi_reference": None, "phi_run": None,
                "error": f"{type(exc).__name__}: {exc}"}


def up_to_date(cell: Path, key: str) -> dict[str, Any] | None:
    """The cell's score line if its score.json was made from the same inputs (`inputs_key`)."""
    try:
        d = json.loads((cell / SCORE).read_text())
    except (OSError, ValueError):
        return None
    if d.get("inputs_key") != key or (d.get("final_record") is not None and not (cell / SCORED_SOLUTIONS).is_file()):
        return None
    return {"cell": d["cell"], "phi": d.get("phi"), "phi_reference": d.get("phi_reference"), "phi_run": d.get("phi_run"),
            "error": None, "kept": True}


def select_cells(cells: list[Path], only: list[str] | None) -> list[Path]:
    """The cells named by `only` (each ``task/strategy`` or ``task/strategy/seedK``), in the
    order of `cells`; all of them when `only` is empty. Raises ValueError naming a selector that
    matches no finished cell, before any work."""
    if not only:
        return list(cells)

    def matches(lab: str, sel: str) -> bool:
        return lab == sel or lab.startswith(sel.rstrip("/") + "/")

    labels = [cell_label(c) for c in cells]
    for sel in only:
        if not any(matches(lab, sel) for lab in labels):
            raise ValueError(f"--cell {sel}: no finished cell matches (cells are task/strategy/seedK: "
                             f"{', '.join(labels[:3])}, ...)")
    return [c for c, lab in zip(cells, labels)
            if any(matches(lab, sel) for sel in only)]


def rescore_bench(out: str | Path, jobs: int = 1, log: Log | None = print, fresh: bool = False,
                  overrides: dict[str, Any] | None = None, refine: bool = True,
                  only: list[str] | None = None, executor: str = "process",
                  scheduler: str | None = None) -> list[dict[str, Any]]:
    """Pooled score of every finished cell under `out` (`jobs` worker processes, or the tasks of
    the Dask cluster at `scheduler` with `executor="dask"`; landing's heavier cells first), every
    solve through the store ``<out>/store`` (`codesign.bench.store`); a cell whose score.json was made
    from the same inputs (`inputs_key`) is kept, not opened, unless `fresh` (which also ignores
    the store: every solve made again, the store's records replaced). `overrides`: the task overrides the cells ran with (default: the
    bench.json's in `out`); `refine=False`: audits without the 2x-mesh re-solve; `only`: score
    just these cells (`select_cells`; the pool is still every finished cell, so their scores are
    the ones a whole re-score gives). Returns one line per cell: cell, phi, phi_run, error.
    Raises FileNotFoundError (naming the file) before any solve when a cell's data is missing,
    ValueError when a selector matches no cell."""
    cells = finished_cells(out)
    if not cells:
        raise FileNotFoundError(f"{Path(out) / 'runs'}: no finished run (result.json) to score")
    chosen = select_cells(cells, only)
    overrides = bench_overrides(out) if overrides is None else dict(overrides)
    pools = task_pool(cells)
    root = Path(out) / store.STORE_DIR
    lines, todo = [], []
    for c in chosen:
        task = json.loads((c / runner.RESULT).read_text())["task"]
        key = cell_inputs(c, pools.get(task, []), overrides, refine) or ""
        kept = None if fresh else up_to_date(c, key)
        if kept is not None:
            lines.append(kept)
        else:
            todo.append((str(c), pools.get(task, []), key, overrides, refine, str(root), fresh))
    if log and lines:
        log(f"[rescore] {len(lines)} cell(s) kept: their inputs (rule, design, every pool member's final "
            f"solutions) are those their score.json was made from; not dispatched")
    todo.sort(key=lambda t: -len(t[1]) * (3 if "/landing/" in t[0] else 1))
    done = map_cells(_score_in_worker, todo, jobs, log, _line, executor, scheduler)
    if log and done:
        hits = sum((r.get("store") or {}).get("hits", 0) for r in done)
        misses = sum((r.get("store") or {}).get("misses", 0) for r in done)
        saved = sum((r.get("store") or {}).get("saved_cpu_s", 0.0) for r in done)
        log(f"[rescore] {len(done)} cell(s) scored: {hits} solve(s) from the store ({saved:.0f} CPU s they cost "
            f"when made), {misses} new")
    return lines + done


def map_cells(fn: Callable[..., dict[str, Any]], todo: list[tuple[Any, ...]], jobs: int, log: Log | None,
              line: Callable[[dict[str, Any]], str], executor: str = "process",
              scheduler: str | None = None) -> list[dict[str, Any]]:
    """fn(*args) for every args tuple of `todo`, in this process (jobs <= 1) or in `jobs`
    single-threaded worker processes, or as tasks of the Dask cluster at `scheduler`
    (`executor="dask"`, `dask_executor.map_tasks`), in order; each result is logged as
    `line(result)` when it arrives. fn must record its own failures in its result (one cell's
    error must not stop the others). On Ctrl-C the workers are stopped and KeyboardInterrupt
    raised: every cell finished by then has written its files, so the same command resumes."""
    out: list[dict[str, Any]] = []
    if executor == "dask" and todo:
        from .dask_executor import map_tasks
        return map_tasks(fn, todo, scheduler, log, line)
    if jobs <= 1 or len(todo) <= 1:
        for args in todo:
            out.append(fn(*args))
            if log:
                log(line(out[-1]))
        return out
    from .executor import die_with_parent, environ_set, stop_children, worker_env
    with environ_set(worker_env()), ProcessPoolExecutor(jobs, mp_context=mp.get_context("spawn"),
                                                        initializer=die_with_parent) as ex:
        try:
            for r in ex.map(fn, *zip(*todo)):
                out.append(r)
                if log:
                    log(line(r))
        except KeyboardInterrupt:
            stop_children()
            ex.shutdown(wait=True, cancel_futures=True)
            raise
    return out


def _line(r: dict[str, Any]) -> str:
    if r["error"]:
        return f"[rescore] {r['cell']}: FAILED: {r['error']}"
    phi = "n/a" if r["phi"] is None else f"{r['phi']:.4f}"
    run = "n/a" if r["phi_run"] is None else f"{r['phi_run']:.4f}"
    ref = r.get("phi_reference")
    ref = "" if "phi_reference" not in r else f", under NeuralFoil {'n/a' if ref is None else f'{ref:.4f}'}"
    st = r.get("store")
    got = "" if not st else f"; {st['hits']} solve(s) from the store, {st['misses']} new"
    return f"[rescore] {r['cell']}: Phi {phi}{ref} (the run's own score {run}{got})"
