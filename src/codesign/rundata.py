"""Saved run data, read back: what `report` and `figures` draw from (never the evaluator).

Input: ``<out>/runs/<task>/<strategy>/seed<k>/{result.json, trace.csv}`` as the runner
writes them, and ``<out>/bench.json`` if the bench wrote one. A run directory with a
trace but no (readable) result.json is a run in progress or killed: "incomplete".
"""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path
from typing import Any

import numpy as np

from . import geometry

PAPER_ORDER = ["fixed", "sequential", "evolutionary", "cmaes", "nested"]
TASKS = ["perching", "landing"]


def _float(x: Any) -> float | None:
    """A finite float, or None for '', None, nan, inf and garbage."""
    try:
        v = float(x)
    except (TypeError, ValueError):
        return None
    return v if np.isfinite(v) else None



def _read_json(path: Path) -> dict[str, Any] | None:
    try:
        d = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    return d if isinstance(d, dict) else None



def read_trace(path: Path) -> list[dict[str, str]]:
    """Rows of a trace.csv as strings; a torn last line and malformed rows are dropped."""
    try:
        text = path.read_text(errors="replace")
    except OSError:
        return []
    if not text.endswith("\n"):  # the runner writes whole lines: a missing newline is a torn line
        text = text[: text.rfind("\n") + 1]
    rows = []
    for row in csv.DictReader(io.StringIO(text)):
        if None in row or None in row.values() or _float(row.get("cpu_s")) is None:
            continue
        rows.append(row)
    return rows



def load_runs(out: Path) -> list[dict[str, Any]]:
    """Every run under out/runs: its result.json (if any) with derived fields attached.

    Added keys: ``status`` ("complete" with a result.json, else "incomplete"), ``trace``
    (list of row dicts), ``dir``, ``cpu_ratio`` (used / budget CPU s), ``search_best_phi``
    (the trace's last best-so-far feasible Phi, from the search's own evaluations)."""
    runs = []
    for d in sorted(p for p in Path(out, "runs").glob("*/*/seed*") if p.is_dir()):
        res = _read_json(d / "result.json")
        trace = read_trace(d / "trace.csv")
        if res is None and not trace:
            continue
        seed = d.name[4:]
        r: dict[str, Any] = {
            "task": d.parent.parent.name, "strategy": d.parent.name,
            "seed": int(seed) if seed.isdigit() else seed, "phi": None, "feasible": None,
            "budget_cpu_s": None, "cpu_used_s": _float(trace[-1]["cpu_s"]) if trace else None,
            "overshoot_s": None, "n_evaluations": len(trace), "stop_reason": "incomplete",
            "final_record": None, "machine": {}, **(res or {})}
        r["status"] = "complete" if res is not None else "incomplete"
        r["trace"], r["dir"] = trace, str(d)
        used, budget = _float(r.get("cpu_used_s")), _float(r.get("budget_cpu_s"))
        r["cpu_ratio"] = used / budget if used is not None and budget else None
        best = [_float(row.get("best_phi")) for row in trace]
        best = [b for b in best if b is not None]
        r["search_best_phi"] = best[-1] if best else None
        r["machine"] = r.get("machine") or {}
        if r.get("phi_cold") is None:  # older result.json: the final record carries it
            r["phi_cold"] = (r.get("final_record") or {}).get("cold_cost")
        runs.append(r)
    order = {n: i for i, n in enumerate(TASKS + PAPER_ORDER)}
    return sorted(runs, key=lambda r: (order.get(r["task"], 99), r["task"], order.get(r["strategy"], 99),
                                       r["strategy"], str(r["seed"])))



def load_bench(out: Path) -> dict[str, Any] | None:
    """``<out>/bench.json`` (what the bench wrote about itself), or None."""
    return _read_json(Path(out) / "bench.json")



def _task_file(task: str) -> dict[str, Any]:
    import tomllib

    from .task import TASKS_DIR
    p = TASKS_DIR / f"{task}.toml"
    try:
        return tomllib.loads(p.read_text())
    except (OSError, ValueError):
        return {}



def _paper_numbers() -> dict[str, dict[str, float]]:
    return {t: _task_file(t).get("paper", {}) for t in TASKS}



def _fmt(x: Any, nd: int = 2) -> str:
    v = _float(x)
    return "n/a" if v is None else f"{v:.{nd}f}"



def _strategies(runs: list[dict[str, Any]]) -> list[str]:
    names = {r["strategy"] for r in runs}
    return [s for s in PAPER_ORDER if s in names] + sorted(names - set(PAPER_ORDER))



def _tasks(runs: list[dict[str, Any]]) -> list[str]:
    names = {r["task"] for r in runs}
    return [t for t in TASKS if t in names] + sorted(names - set(TASKS))



def _final_phi(r: dict[str, Any]) -> float | None:
    """The runner's re-score of the run's best design, if it is feasible."""
    return _float(r.get("phi")) if r["status"] == "complete" and r.get("feasible") else None



def _label(r: dict[str, Any], runs: list[dict[str, Any]]) -> str:
    many = sum(q["task"] == r["task"] and q["strategy"] == r["strategy"] for q in runs) > 1
    return r["strategy"] + (f" seed {r['seed']}" if many else "") + \
        (" (incomplete)" if r["status"] == "incomplete" else "")



def _representative(rs: list[dict[str, Any]]) -> dict[str, Any] | None:
    """Of one strategy's runs on one task: the lowest final feasible Phi, else the longest trace."""
    if not rs:
        return None
    scored = [r for r in rs if _final_phi(r) is not None]
    return min(scored, key=_final_phi) if scored else max(rs, key=lambda r: len(r["trace"]))



def _improvements(trace: list[dict[str, str]]) -> list[tuple[float, float, np.ndarray]]:
    """(CPU s, Phi, design) of every trace row that lowered the best-so-far feasible Phi."""
    out, best = [], np.inf
    for row in trace:
        phi = _float(row.get("phi"))
        if row.get("feasible") != "1" or phi is None or phi >= best:
            continue
        try:
            design = np.asarray(json.loads(row["design"]), dtype=float)
        except (KeyError, TypeError, ValueError):
            continue
        if design.shape == (geometry.N_PARAMS,):
            best = phi
            out.append((float(row["cpu_s"]), phi, design))
    return out
