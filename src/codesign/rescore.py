"""The bench's pooled score: every final design tried from every cell's final trajectories.

The runner scores each final design by the rule of `codesign.scoring` from the starts it
has alone (cold, homotopy, own) and saves the winners (`final_solutions.npz`). Here, after
the bench, each cell's design is scored again by the same rule over a larger candidate set:
its run's scored solutions as they are (source ``run``) and every *other* cell's final
solutions of the same task, re-solved warm at this design (source ``pool:<task>/<strategy>/
seed<k>``), so Fixed is also tried from nested's trajectories and nested from CMA-ES's. The
winners are audited by `codesign.verify` with refinement. Written per cell:

* ``score.json`` - the pooled score (`Score.to_dict`), the run's own values beside it
  (``phi_run``, ``phi_cold``, ``phi_standalone``, ``phi_own``), the audit and the final
  record (with trajectories) the report draws;
* ``scored_solutions.npz`` - the winners' OCP solutions (what ``codesign verify --run`` audits).

Everything it reads is committed (result.json, final_solutions.npz); a missing file is an
error naming it, never a silent fallback. The pool is the same for every cell of a task, so
the result does not depend on the order in which cells are scored.
"""

from __future__ import annotations

import json
import multiprocessing as mp
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any, Callable

import numpy as np

from . import journal, runner
from .evaluator import Evaluator
from .ocp import OCPSolution

SCORE, SCORED_SOLUTIONS = "score.json", "scored_solutions.npz"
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
    Raises FileNotFoundError naming a cell's missing final_solutions.npz."""
    pools: dict[str, list[tuple[str, list[OCPSolution | None]]]] = {}
    for cell in cells:
        d = json.loads((cell / runner.RESULT).read_text())
        if d.get("final_record") is None:
            continue
        _, sols, task, _ = runner.final_solutions(cell)
        pools.setdefault(task, []).append((cell_label(cell), sols))
    return pools


_EVALUATORS: dict[str, Evaluator] = {}


def score_cell(cell: str | Path, pool: list[tuple[str, list[OCPSolution | None]]]) -> dict[str, Any]:
    """The pooled score of one cell's final design (score.json's contents, also written).
    Raises runner.ResumeError if the task file changed since the run, FileNotFoundError for
    a missing file."""
    cell = Path(cell)
    res = json.loads((cell / runner.RESULT).read_text())
    base = {"cell": cell_label(cell), "task": res["task"], "strategy": res["strategy"], "seed": res["seed"],
            "scored": time.strftime("%Y-%m-%d %H:%M:%S %Z"), "command": "codesign rescore",
            "phi_run": res.get("phi"), "run_score": res.get("score")}
    if res.get("final_record") is None:
        d = {**base, "phi": None, "score": None, "verify": None, "final_record": None,
             "pool": [], "note": "the run has no final design (no feasible design was found)"}
        journal.write_atomic(cell / SCORE, json.dumps(d, indent=1))
        return d
    design, own, task, fingerprint = runner.final_solutions(cell)
    ev = _EVALUATORS.get(task)
    if ev is None:
        ev = _EVALUATORS[task] = Evaluator(task)
    if ev.task.fingerprint() != fingerprint:
        raise runner.ResumeError(f"{cell / runner.RESULT}: the task file {ev.task.path} changed since this run "
                                 f"(fingerprint {fingerprint} != {ev.task.fingerprint()}); it cannot be re-scored")
    others = [(f"pool:{label}", sols) for label, sols in pool if label != base["cell"]]
    t0 = time.process_time()
    score = runner.scorer_for(ev).score(design, cold=False, homotopy=False, given=[("run", own)], pool=others)
    rec = score.record()
    verified = runner.audit(ev, rec)
    journal.save_solutions(cell / SCORED_SOLUTIONS, rec.solutions)
    run_score = res.get("score") or {}
    d = {**base, "phi": score.to_dict()["phi"], "phi_cold": run_score.get("phi_cold"),
         "phi_standalone": run_score.get("phi_standalone"), "phi_own": run_score.get("phi_own"),
         "feasible": score.feasible, "cpu_s": round(time.process_time() - t0, 2),
         "pool": [label for label, _ in others], "score": score.to_dict(), "verify": verified,
         "final_record": rec.to_dict(trajectories=True)}
    journal.write_atomic(cell / SCORE, json.dumps(journal.json_safe(d), indent=1))
    return d


def _score_in_worker(cell: str, pool: list[tuple[str, list[OCPSolution | None]]]) -> dict[str, Any]:
    try:
        d = score_cell(cell, pool)
        return {"cell": d["cell"], "phi": d["phi"], "phi_run": d["phi_run"], "error": None}
    except Exception as exc:  # noqa: BLE001 - recorded, the other cells go on
        return {"cell": cell_label(Path(cell)), "phi": None, "phi_run": None, "error": f"{type(exc).__name__}: {exc}"}


def rescore_bench(out: str | Path, jobs: int = 1, log: Log | None = print) -> list[dict[str, Any]]:
    """Pooled score of every finished cell under `out` (`jobs` worker processes, landing's
    heavier cells first). Returns one line per cell: cell, phi, phi_run, error. Raises
    FileNotFoundError (naming the file) before any solve when a cell's data is missing."""
    cells = finished_cells(out)
    if not cells:
        raise FileNotFoundError(f"{Path(out) / 'runs'}: no finished run (result.json) to score")
    pools = task_pool(cells)
    todo = [(str(c), pools.get(json.loads((c / runner.RESULT).read_text())["task"], [])) for c in cells]
    todo.sort(key=lambda t: -len(t[1]) * (3 if "/landing/" in t[0] else 1))
    lines = []
    if jobs <= 1:
        results = (_score_in_worker(c, p) for c, p in todo)
        for r in results:
            lines.append(r)
            if log:
                log(_line(r))
        return lines
    from .bench import _init_worker  # noqa: PLC0415 - the same parent-death rule as the bench's workers
    from .executor import _environ, worker_env
    with _environ(worker_env()), ProcessPoolExecutor(jobs, mp_context=mp.get_context("spawn"),
                                                     initializer=_init_worker) as ex:
        for r in ex.map(_score_in_worker, [c for c, _ in todo], [p for _, p in todo]):
            lines.append(r)
            if log:
                log(_line(r))
    return lines


def _line(r: dict[str, Any]) -> str:
    if r["error"]:
        return f"[rescore] {r['cell']}: FAILED: {r['error']}"
    phi = "n/a" if r["phi"] is None else f"{r['phi']:.4f}"
    run = "n/a" if r["phi_run"] is None else f"{r['phi_run']:.4f}"
    return f"[rescore] {r['cell']}: Phi {phi} (the run's own score {run})"
