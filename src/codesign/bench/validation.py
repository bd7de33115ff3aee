"""Generalisation: every final design scored on initial states it was not designed for.

Each task file's `[validation]` states are near, not equal to, its design states. After the
bench's pooled score, each cell's final design is scored on them by the scoring rule's
standalone candidates (`codesign.bench.scoring`: the cold starts and the K-step design homotopy
from NACA 4412, lowest objective among the audited winners); no strategy ever solved these
states, so there is no own or pool candidate. Written per cell:

* ``validation.json`` - Phi on the validation states (`Score.to_dict` under "score"), the
  design, the key of what it was made from, CPU seconds.

The report sets it beside the design states' standalone Phi (the same rule on the design
states, score.json's "phi_standalone"), with each strategy's improvement over Fixed on both.
Both are under the task surrogate (the rule without its reference stage): the generalisation
table compares like with like; the ranked Phi under NeuralFoil is the pooled score's.
Everything it reads is committed (score.json); a missing file is an error naming it.
"""

from __future__ import annotations

import hashlib
import json
import time
from pathlib import Path
from typing import Any

from ..inner import interrupt
from . import journal, rescore, runner, store

VALIDATION = "validation.json"


def validation_key(design: list[float], task: Any) -> str:
    """What a cell's validation score depends on: the design, the validation states, the task's
    fingerprint and the scoring rule's numbers (a changed one makes the score stale)."""
    sp = task.score
    blob = json.dumps([design, task.validation_states, task.fingerprint(), sp.homotopy_steps, sp.verify_candidates]
                      # issue #37's refinement to tolerance is part of the rule: a score made without it is stale
                      + [sp.mesh_passes, sp.mesh_max_intervals, sp.mesh_max_split, sp.mesh_order, sp.mesh_grading,
                         sp.mesh_interval_multiple,
                         task.verify.local_error_max, task.verify.replay_change_max, task.verify.refinement_change_max])
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def validate_cell(cell: str | Path, overrides: dict[str, Any] | None = None,
                  store_root: str | Path | None = None, fresh: bool = False) -> dict[str, Any]:
    """Score one cell's final design (its pooled score's, score.json) on its task's validation
    states, every solve through the store at `store_root` (`codesign.bench.store`; None: none;
    `fresh`: every solve made again, its record replaced); writes and returns validation.json's
    contents. Raises FileNotFoundError naming a
    missing score.json, runner.ResumeError if the task file changed since the run, and
    task.TaskError if the task has no validation states."""
    cell = Path(cell)
    path = cell / rescore.SCORE
    if not path.is_file():
        raise FileNotFoundError(f"{path} is missing: run `codesign rescore --out <bench dir>` first")
    sc = json.loads(path.read_text())
    res = json.loads((cell / runner.RESULT).read_text())
    base = {"cell": sc["cell"], "task": sc["task"], "strategy": sc["strategy"], "seed": sc["seed"],
            "scored": time.strftime("%Y-%m-%d %H:%M:%S %Z"), "command": "codesign validate"}
    ran = rescore.task_for(sc["task"], overrides or {})  # the task file as the cell ran it: no solver built
    if ran.fingerprint() != res["task_fingerprint"]:
        raise runner.ResumeError(f"{cell / runner.RESULT}: the task file {ran.path} changed since this run "
                                 f"(fingerprint {res['task_fingerprint']} != {ran.fingerprint()})")
    if sc.get("final_record") is None:
        d = {**base, "phi": None, "score": None, "key": None, "note": "the run has no final design"}
    else:
        design = sc["final_record"]["design"]
        states = [list(s) for s in ran.validation_task().ocp.initial_states]
        val = rescore.evaluator_for(sc["task"], {**(overrides or {}), "initial_states": states})
        t0 = time.process_time()
        score = runner.scorer_for(val, store_root, read=not fresh).score(design, reference=False)  # the task surrogate's rule (see the docstring)
        d = {**base, "phi": score.to_dict()["phi"], "feasible": score.feasible, "design": design,
             "validation_states": states, "key": validation_key(design, ran),
             "cpu_s": round(time.process_time() - t0, 2), "score": score.to_dict()}
    journal.write_atomic(cell / VALIDATION, json.dumps(journal.json_safe(d), indent=1))
    return d


def _validate_in_worker(cell: str, overrides: dict[str, Any], store_root: str | None = None,
                        fresh: bool = False) -> dict[str, Any]:
    interrupt.check()
    try:
        d = validate_cell(cell, overrides, store_root, fresh)
        return {"cell": d["cell"], "phi": d["phi"], "error": None}
    except Exception as exc:  # noqa: BLE001 - recorded, the other cells go on
        return {"cell": rescore.cell_label(Path(cell)), "phi": None, "error": f"{type(exc).__name__}: {exc}"}


def up_to_date(cell: Path, overrides: dict[str, Any]) -> dict[str, Any] | None:
    """The cell's line if validation.json was made from the same design, states and rule."""
    try:
        d = json.loads((cell / VALIDATION).read_text())
        sc = json.loads((cell / rescore.SCORE).read_text())
    except (OSError, ValueError):
        return None
    fr = sc.get("final_record")
    if fr is None:
        return {"cell": d["cell"], "phi": None, "error": None, "kept": True} if d.get("key") is None else None
    key = validation_key(fr["design"], rescore.task_for(sc["task"], overrides))
    return {"cell": d["cell"], "phi": d.get("phi"), "error": None, "kept": True} if d.get("key") == key else None


def validate_bench(out: str | Path, jobs: int = 1, log: rescore.Log | None = print, fresh: bool = False,
                   overrides: dict[str, Any] | None = None, executor: str = "process",
                   scheduler: str | None = None) -> list[dict[str, Any]]:
    """validation.json for every scored cell under `out` whose task has validation states
    (`jobs` worker processes, or tasks of the Dask cluster at `scheduler` with
    `executor="dask"`), every solve through the bench's store (`<out>/store`); an up-to-date
    one is kept, not dispatched, unless `fresh`. Returns one line per cell: cell, phi, error."""
    overrides = rescore.bench_overrides(out) if overrides is None else dict(overrides)
    cells = [c for c in rescore.finished_cells(out) if (c / rescore.SCORE).is_file()]
    cells = [c for c in cells if rescore.task_for(c.parts[-3], overrides).validation_states]
    lines, todo = [], []
    for c in cells:
        kept = None if fresh else up_to_date(c, overrides)
        if kept is not None:
            lines.append(kept)
        else:
            todo.append((str(c), overrides, str(Path(out) / store.STORE_DIR), fresh))
    if log and lines:
        log(f"[validate] {len(lines)} cell(s) validated from the same design already: kept, not dispatched")
    return lines + rescore.map_cells(_validate_in_worker, todo, jobs, log, _line, executor, scheduler)


def _line(r: dict[str, Any]) -> str:
    if r["error"]:
        return f"[validate] {r['cell']}: FAILED: {r['error']}"
    return f"[validate] {r['cell']}: Phi on the validation states {'n/a' if r['phi'] is None else format(r['phi'], '.4f')}"
