"""Saved run data, read back: what `report` and `figures` draw from (never the evaluator).

Input: ``<out>/runs/<task>/<strategy>/seed<k>/{result.json, trace.csv}`` as the runner
writes them, and ``<out>/bench.json`` if the bench wrote one. A run directory with a
trace but no (readable) result.json is a run in progress or killed: "incomplete".
A result.json's ``"verify"`` is the audit of its final design by ``codesign verify``
(`verify.VerifyReport.to_dict`, read here as plain data: `verify_summary`).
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
#: the checks of ``codesign verify`` in the order the report names them; "refinement" is the
#: design-level one (Phi moves by at most ``refinement_change_max`` under 2x mesh refinement)
VERIFY_CHECKS = ("converged", "local_error", "replay", "surrogate", "refined_converged", "refinement")


def to_float(x: Any) -> float | None:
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
        if None in row or None in row.values() or to_float(row.get("cpu_s")) is None:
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
            "budget_cpu_s": None, "cpu_used_s": to_float(trace[-1]["cpu_s"]) if trace else None,
            "overshoot_s": None, "n_evaluations": len(trace), "stop_reason": "incomplete",
            "final_record": None, "machine": {}, **(res or {})}
        r["status"] = "complete" if res is not None else "incomplete"
        r["trace"], r["dir"] = trace, str(d)
        used, budget = to_float(r.get("cpu_used_s")), to_float(r.get("budget_cpu_s"))
        r["cpu_ratio"] = used / budget if used is not None and budget else None
        best = [to_float(row.get("best_phi")) for row in trace]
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



def task_file(task: str) -> dict[str, Any]:
    """The parsed ``tasks/<task>.toml`` (read as data, not as a `Task`), or {} if unreadable."""
    import tomllib

    from .task import TASKS_DIR
    p = TASKS_DIR / f"{task}.toml"
    try:
        return tomllib.loads(p.read_text())
    except (OSError, ValueError):
        return {}



def paper_numbers() -> dict[str, dict[str, float]]:
    """The paper's Phi per task and strategy, from the task files' ``[paper]`` tables."""
    return {t: task_file(t).get("paper", {}) for t in TASKS}



def fmt(x: Any, nd: int = 2) -> str:
    """`x` with `nd` decimals, or "n/a" when it is not a finite number."""
    v = to_float(x)
    return "n/a" if v is None else f"{v:.{nd}f}"



def strategies_in(runs: list[dict[str, Any]]) -> list[str]:
    """The strategies of `runs`: the paper's order first, then any others by name."""
    names = {r["strategy"] for r in runs}
    return [s for s in PAPER_ORDER if s in names] + sorted(names - set(PAPER_ORDER))



def tasks_in(runs: list[dict[str, Any]]) -> list[str]:
    """The tasks of `runs`: perching, landing, then any others by name."""
    names = {r["task"] for r in runs}
    return [t for t in TASKS if t in names] + sorted(names - set(TASKS))



def final_phi(r: dict[str, Any]) -> float | None:
    """The runner's re-score of the run's best design, if it is feasible."""
    return to_float(r.get("phi")) if r["status"] == "complete" and r.get("feasible") else None



def run_label(r: dict[str, Any], runs: list[dict[str, Any]]) -> str:
    """A legend label: the strategy, its seed when it has several, and "(incomplete)"."""
    many = sum(q["task"] == r["task"] and q["strategy"] == r["strategy"] for q in runs) > 1
    return r["strategy"] + (f" seed {r['seed']}" if many else "") + \
        (" (incomplete)" if r["status"] == "incomplete" else "")



def representative(rs: list[dict[str, Any]]) -> dict[str, Any] | None:
    """Of one strategy's runs on one task: the lowest final feasible Phi, else the longest trace."""
    if not rs:
        return None
    scored = [r for r in rs if final_phi(r) is not None]
    return min(scored, key=final_phi) if scored else max(rs, key=lambda r: len(r["trace"]))



def improvements(trace: list[dict[str, str]]) -> list[tuple[float, float, np.ndarray]]:
    """(CPU s, Phi, design) of every trace row that lowered the best-so-far feasible Phi."""
    out, best = [], np.inf
    for row in trace:
        phi = to_float(row.get("phi"))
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



def verify_states(v: dict[str, Any]) -> list[dict[str, Any]]:
    """The per-state audits of a verify dict (malformed entries dropped)."""
    return [s for s in v.get("states") or [] if isinstance(s, dict)]


def failed_checks(v: dict[str, Any]) -> list[str]:
    """Names of the failed checks of a verify dict, in `VERIFY_CHECKS` order: every check
    some state failed, and "refinement" when the mesh refinement was made and Phi moved by
    more than the threshold (or could not be compared while every state passed its own)."""
    states = verify_states(v)
    failed = {k for s in states for k, ok in (s.get("checks") or {}).items() if not ok}
    refined = v.get("phi_refined") is not None or any("refined_converged" in (s.get("checks") or {})
                                                       for s in states)
    change = to_float(v.get("phi_change"))
    limit = to_float((v.get("thresholds") or {}).get("refinement_change_max"))
    moved = change is not None and limit is not None and abs(change) > limit
    if refined and (moved or (change is None and not failed)):
        failed.add("refinement")
    return [k for k in VERIFY_CHECKS if k in failed] + sorted(failed - set(VERIFY_CHECKS))


def worst_local_error(state: dict[str, Any]) -> tuple[float | None, str | None]:
    """(largest scaled local error of one state's audit, the state component it is in)."""
    by = {k: to_float(e) for k, e in (state.get("local_error_by_state") or {}).items()}
    by = {k: e for k, e in by.items() if e is not None}
    worst = max(by, key=by.__getitem__) if by else None
    return to_float(state.get("local_error_max")), worst


def verify_summary(r: dict[str, Any]) -> dict[str, Any] | None:
    """What a results row says about the audit of its final design, or None when the run's
    result.json has no verify dict. Keys: ``passed``, ``failed_checks``, ``local_error_max``
    (max over states), ``phi_change`` (relative change of Phi under 2x mesh refinement,
    signed), ``replay_change_max`` (max over states of |relative replay change|),
    ``surrogate_ok`` (every state passed the surrogate check; None if none was made)."""
    v = r.get("verify")
    if not isinstance(v, dict):
        return None
    states = verify_states(v)
    errs = [e for e in (to_float(s.get("local_error_max")) for s in states) if e is not None]
    replays = [abs(c) for c in (to_float(s.get("replay_change")) for s in states) if c is not None]
    sur = [s["checks"]["surrogate"] for s in states if "surrogate" in (s.get("checks") or {})]
    return {"passed": bool(v.get("passed")), "failed_checks": failed_checks(v),
            "local_error_max": max(errs, default=None), "phi_change": to_float(v.get("phi_change")),
            "replay_change_max": max(replays, default=None), "surrogate_ok": all(sur) if sur else None}
