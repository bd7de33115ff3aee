"""Saved run data, read back: what `report` and `figures` draw from (never the evaluator).

Input: ``<out>/runs/<task>/<strategy>/seed<k>/{result.json, score.json, trace.csv}`` as the
runner and ``codesign rescore`` write them, and ``<out>/bench.json`` if the bench wrote one.
A run directory with a trace but no (readable) result.json is a run in progress or killed:
"incomplete". A complete run's reported values come from its score.json (the bench's pooled
score): ``phi``, the subset values beside it, the winning sources, the final record and
``"verify"``, the audit of the winners by ``codesign verify`` (`verify.VerifyReport.to_dict`,
read here as plain data: `verify_summary`). A complete run without score.json is an error
(`MissingScoreError`), never a silent fallback to the run's own score.

The aggregations over seeds are pandas groupbys over tidy frames (`runs_frame`,
`seed_stats`, `time_to_target`, `best_at_fractions`, `anytime_curves`).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from .. import geometry
from ..bench import resolution
from ..bench.trace import read_trace, to_float  # noqa: F401  (read here by the report's callers)

PAPER_ORDER = ["fixed", "sequential", "evolutionary", "cmaes", "ngopt", "nested", "nested-sqp"]
TASKS = ["perching", "landing"]
#: the checks of ``codesign verify`` in the order the report names them; "refinement" is the
#: design-level one (Phi moves by at most ``refinement_change_max`` under 2x mesh refinement)
VERIFY_CHECKS = ("converged", "local_error", "replay", "surrogate", "refined_converged", "refinement")
#: the pooled score of a run, written by ``codesign rescore`` (or the bench after all cells)
SCORE = "score.json"
#: a cell's score on its task's validation states (`codesign.bench.validation`), when made
VALIDATION = "validation.json"
#: what a complete run takes from its score.json (the values the report shows)
SCORE_KEYS = ("phi", "phi_reference", "reference_gap", "phi_run", "phi_cold", "phi_standalone", "phi_own",
              "feasible", "pool", "score", "verify", "final_record", "reference_record", "scored", "note")
#: the strategies whose result does not depend on the seed (each is run once, seed 0); the nested
#: family takes a seeded start since issue #25 (`geometry.seeded_start`), so it is sampled like a seed
DETERMINISTIC = ("fixed", "sequential")
#: the anytime targets: fractions below Fixed's pooled Phi
TARGET_LEVELS = (0.05, 0.10, 0.20)
#: the fractions of the budget at which the anytime view reads the best-so-far Phi
BUDGET_FRACTIONS = (0.25, 0.50, 1.00)


def _read_json(path: Path) -> dict[str, Any] | None:
    try:
        d = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    return d if isinstance(d, dict) else None




class MissingScoreError(FileNotFoundError):
    """A complete run (result.json) has no pooled score (score.json) beside it."""

    def __init__(self, path: Path, out: Path):
        super().__init__(f"{path}: missing: the run is complete but has no pooled score; "
                         f"run `codesign rescore --out {Path(out).as_posix()}` first")
        self.path = path


def _base_run(d: Path, res: dict[str, Any] | None, trace: list[dict[str, str]]) -> dict[str, Any]:
    """A run's dict before its score: result.json's keys over defaults, status, trace, dir."""
    seed = d.name[4:]
    r: dict[str, Any] = {
        "task": d.parent.parent.name, "strategy": d.parent.name,
        "seed": int(seed) if seed.isdigit() else seed, "phi": None, "feasible": None,
        "budget_cpu_s": None, "cpu_used_s": to_float(trace[-1]["cpu_s"]) if trace else None,
        "overshoot_s": None, "n_evaluations": len(trace), "stop_reason": "incomplete",
        "final_record": None, "machine": {}, **(res or {})}
    r["run_score"] = (res or {}).get("score")
    r["status"] = "complete" if res is not None else "incomplete"
    r["trace"], r["dir"] = trace, str(d)
    r["machine"] = r.get("machine") or {}
    return r


def _apply_score(r: dict[str, Any], d: Path, out: Path) -> None:
    """Make a complete run's score.json its reported values (`SCORE_KEYS`); raises
    `MissingScoreError` without one, ValueError when it is unreadable."""
    path = d / SCORE
    if not path.is_file():
        raise MissingScoreError(path, out)
    score = _read_json(path)
    if score is None:
        raise ValueError(f"{path}: unreadable (not a JSON object); rerun `codesign rescore --out {out}`")
    for k in SCORE_KEYS:
        r[k] = score.get(k)


def _derived(r: dict[str, Any]) -> None:
    """cpu_ratio (used / budget CPU s) and search_best_phi (the trace's last best-so-far)."""
    used, budget = to_float(r.get("cpu_used_s")), to_float(r.get("budget_cpu_s"))
    r["cpu_ratio"] = used / budget if used is not None and budget else None
    best = [b for b in (to_float(row.get("best_phi")) for row in r["trace"]) if b is not None]
    r["search_best_phi"] = best[-1] if best else None


def load_runs(out: Path) -> list[dict[str, Any]]:
    """Every run under out/runs: result.json (if any), its score.json's reported values
    (`SCORE_KEYS`; ``phi`` is the pooled score, ``phi_run`` the run's own, ``run_score``
    result.json's score dict) and derived fields: ``status`` ("complete" with a result.json,
    else "incomplete"), ``trace`` (list of row dicts), ``dir``, ``cpu_ratio`` (used / budget
    CPU s), ``search_best_phi`` (the trace's last best-so-far feasible Phi, from the search's
    own evaluations). Raises `MissingScoreError` (a FileNotFoundError naming the file) for a
    complete run without score.json."""
    runs = []
    for d in sorted(p for p in Path(out, "runs").glob("*/*/seed*") if p.is_dir()):
        res = _read_json(d / "result.json")
        trace = read_trace(d / "trace.csv")
        if res is None and not trace:
            continue
        r = _base_run(d, res, trace)
        if res is not None:
            _apply_score(r, d, Path(out))
        r["validation"] = _read_json(d / VALIDATION)
        _derived(r)
        runs.append(r)
    order = {n: i for i, n in enumerate(TASKS + PAPER_ORDER)}
    return sorted(runs, key=lambda r: (order.get(r["task"], 99), r["task"], order.get(r["strategy"], 99),
                                       r["strategy"], str(r["seed"])))



def load_bench(out: Path) -> dict[str, Any] | None:
    """``<out>/bench.json`` (what the bench wrote about itself), or None."""
    return _read_json(Path(out) / "bench.json")



def task_file(task: str) -> dict[str, Any]:
    """The parsed ``tasks/<task>.toml`` (read as data, not as a `Task`), or {} if unreadable."""
    from ..task import TASKS_DIR, TaskError, read_toml
    try:
        return read_toml(TASKS_DIR / f"{task}.toml")
    except TaskError:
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
    """The pooled score of the run's final design under the task surrogate, if it is feasible."""
    return to_float(r.get("phi")) if r["status"] == "complete" and r.get("feasible") else None


def final_phi_reference(r: dict[str, Any]) -> float | None:
    """The pooled score of the run's final design under the reference model (NeuralFoil
    itself), if it is feasible, was scored so and every state has a verified winner
    (`unverified`): what the table ranks by."""
    if r["status"] != "complete" or not r.get("feasible") or unverified(r):
        return None
    return to_float(r.get("phi_reference"))


def ranked_phi(r: dict[str, Any]) -> float | None:
    """The Phi a run is ranked by: under NeuralFoil when it was scored so (never the task
    surrogate's in its place: a run whose stage under NeuralFoil has an unverified state has
    none), else the task surrogate's."""
    if reference_stage(r):
        return final_phi_reference(r)
    return None if unverified(r) else final_phi(r)


def ranked_stage(r: dict[str, Any]) -> dict[str, Any]:
    """The stage of the run's pooled score its ranked Phi comes from: score.json's score.reference
    when it was scored under NeuralFoil, else the task stage (score.json's score); {} without."""
    score = r.get("score")
    if not isinstance(score, dict):
        return {}
    return reference_stage(r) or score


def unverified(r: dict[str, Any]) -> list[str]:
    """Why the run's ranked Phi (`ranked_stage`) is not a verified number, one reason per state
    without a verified winner ("state 3: local error 0.0031 at t = 0.041 s"); [] when every state
    has one, or without a score. A score made before issue #37's rule has no reasons: its states
    whose audit failed are named with the checks they failed (their winners were never refined)."""
    stage = ranked_stage(r)
    if not stage or r.get("status") != "complete" or not r.get("feasible"):
        return []
    if refined_to_tolerance(r):
        return [str(x) for x in stage.get("unverified") or []]
    out = []
    for st in [s for s in stage.get("states") or [] if isinstance(s, dict)]:
        if not st.get("verified"):
            w = next((c for c in st.get("candidates") or [] if c.get("source") == st.get("source")), {})
            failed = [k for k, ok in (w.get("checks") or {}).items() if not ok]
            out.append(f"state {int(st.get('index', 0)) + 1}: audit failed ({', '.join(failed) or 'no winner'}; "
                       f"scored before issue #37's mesh refinement)")
    return out


def refined_to_tolerance(r: dict[str, Any]) -> bool:
    """Whether the run's ranked stage was scored by issue #37's rule (its winners refined to
    tolerance; such a score records its unverified states, an older one does not)."""
    return "unverified" in (ranked_stage(r) or {})


def mean_objective(record: dict[str, Any] | None) -> float | None:
    """The mean over the states of a saved record's OCP objective (None unless every state has one)."""
    values = [to_float(s.get("objective")) for s in (record or {}).get("states") or []]
    return float(np.mean(values)) if values and all(v is not None for v in values) else None


def ranked_objective(r: dict[str, Any]) -> float | None:
    """The pooled winners' mean OCP objective under the model the run is ranked by (`ranked_phi`):
    score.json's reference_record when the run was scored under NeuralFoil, else its final_record."""
    if reference_stage(r):
        return mean_objective(r.get("reference_record")) if final_phi_reference(r) is not None else None
    return mean_objective(r.get("final_record")) if ranked_phi(r) is not None else None


def band_epsilon(task: str) -> float:
    """The task file's `[score] band_objective_rtol` (0 when the file has none: a band of the
    winners alone)."""
    return float(task_file(task).get("score", {}).get("band_objective_rtol", 0.0))


def refined_tried(r: dict[str, Any]) -> bool:
    """Whether the run's pooled score tried the refined candidates (README "Scoring rule" 5,
    `[score] refined_candidates`): every state with a winner carries the score's "refined" note
    (`scoring.Scorer._refined`). score.json's rule text predates the step, so this reads the data."""
    states = [st for st in score_states(r.get("score")) if st.get("source") is not None]
    return bool(states) and all("refined" in st for st in states)


def ranked_band(r: dict[str, Any]) -> tuple[float | None, float | None]:
    """(low, high) of the band of the Phi the run is ranked by (`ranked_phi`; `codesign.bench.resolution`):
    the reference stage's states when it was scored under NeuralFoil, else the task stage's;
    (None, None) without a feasible scored design."""
    if ranked_phi(r) is None:
        return None, None
    b = resolution.score_band(ranked_stage(r).get("states"), band_epsilon(r["task"]))
    return (b.low, b.high) if b.n else (None, None)


def rank_tables(frame: pd.DataFrame) -> dict[str, pd.DataFrame]:
    """Per task, `resolution.rank_table` over its runs' bands (`runs_frame`'s band_low / band_high)."""
    have = frame.dropna(subset=["band_low", "band_high"])
    return {t: resolution.rank_table(g.rename(columns={"band_low": "low", "band_high": "high"}))
            for t, g in have.groupby("task", sort=False)}


def shown_record(r: dict[str, Any]) -> tuple[dict[str, Any] | None, str]:
    """The record whose trajectories a figure draws, and its model: the reference stage's winners
    (score.json's reference_record) when saved, else the task surrogate's (final_record)."""
    ref = r.get("reference_record") or {}
    if ref.get("trajectories"):
        return ref, "NeuralFoil"
    return r.get("final_record"), "task surrogate"


def verify_threshold(task: str, key: str) -> float | None:
    """The task file's ``[verify]`` threshold `key` (None if it has none)."""
    return to_float(task_file(task).get("verify", {}).get(key))


def reference_threshold(task: str) -> float | None:
    """The task file's ``[verify] reference_change_max`` (None if it has none)."""
    return verify_threshold(task, "reference_change_max")


def reference_marked(r: dict[str, Any]) -> bool:
    """A run whose two Phi (under NeuralFoil, under the task surrogate) differ by more than its
    task's threshold, or whose Phi under NeuralFoil is missing while the task's is not."""
    gap, limit = to_float(r.get("reference_gap")), reference_threshold(r["task"])
    if final_phi(r) is None:
        return False
    if final_phi_reference(r) is None or gap is None:
        return True
    return limit is not None and abs(gap) > limit



def run_label(r: dict[str, Any], runs: list[dict[str, Any]]) -> str:
    """A legend label: the strategy, its seed when it has several, and "(incomplete)"."""
    many = sum(q["task"] == r["task"] and q["strategy"] == r["strategy"] for q in runs) > 1
    return r["strategy"] + (f" seed {r['seed']}" if many else "") + \
        (" (incomplete)" if r["status"] == "incomplete" else "")



def representative(rs: list[dict[str, Any]]) -> dict[str, Any] | None:
    """Of one strategy's runs on one task: the median-Phi seed (the lower middle one for an
    even count) of those with a final feasible Phi, else the longest trace."""
    if not rs:
        return None
    scored = sorted((r for r in rs if ranked_phi(r) is not None), key=lambda r: (ranked_phi(r), str(r["seed"])))
    return scored[(len(scored) - 1) // 2] if scored else max(rs, key=lambda r: len(r["trace"]))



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
    if states and not refined:
        failed.add("refinement not run")  # a check that was not made is not a pass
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
    failed = failed_checks(v)
    return {"passed": bool(v.get("passed")) and not failed, "failed_checks": failed,
            "local_error_max": max(errs, default=None), "phi_change": to_float(v.get("phi_change")),
            "replay_change_max": max(replays, default=None), "surrogate_ok": all(sur) if sur else None}



def reference_stage(r: dict[str, Any]) -> dict[str, Any]:
    """The run's reference stage (score.json's score.reference: rule, model, states), {} without one."""
    score = r.get("score")
    ref = score.get("reference") if isinstance(score, dict) else None
    return ref if isinstance(ref, dict) else {}


def reference_audit(r: dict[str, Any]) -> tuple[int, int] | None:
    """(states whose winner under NeuralFoil passed its audit, states) of the run's reference
    stage (score.json's score.reference.states[].verified: local error, open-loop replay and
    the wing check with NeuralFoil as the wing, `scoring` REFERENCE_RULE), or None without one."""
    states = [s for s in reference_stage(r).get("states") or [] if isinstance(s, dict) and s.get("source") is not None]
    if not states:
        return None
    return sum(bool(s.get("verified")) for s in states), len(states)


def resolution_counts(runs: list[dict[str, Any]], limit: float = 0.01) -> dict[str, Any]:
    """Issue #25's figures over the runs with an audit: rows (runs), rows that pass verify, rows
    whose refinement check held (every state's refined solve converged and |Phi change| <=
    `limit`, the tasks' `[verify] refinement_change_max`), states, states that gained a candidate
    from the 2x mesh (the score's "refined" note, `scoring.Scorer._refined`) and states it won;
    ``failed_by_check``: per failed check (`failed_checks`), the rows failing it; of the rows with
    a reference stage (``reference_rows``), those whose every winner under NeuralFoil passed its
    audit (``reference_verified``, `reference_audit`)."""
    out: dict[str, Any] = {"rows": 0, "passed": 0, "refinement_held": 0, "states": 0, "refined_added": 0,
                           "refined_won": 0, "failed_by_check": {}, "reference_rows": 0, "reference_verified": 0}
    for r in runs:
        s = verify_summary(r)
        if s is None:
            continue
        out["rows"] += 1
        out["passed"] += bool(s["passed"])
        for check in s["failed_checks"]:
            out["failed_by_check"][check] = out["failed_by_check"].get(check, 0) + 1
        ref = reference_audit(r)
        if ref is not None:
            out["reference_rows"] += 1
            out["reference_verified"] += ref[0] == ref[1]
        converged = all((st.get("checks") or {}).get("refined_converged", False) for st in verify_states(r["verify"]))
        out["refinement_held"] += bool(converged and s["phi_change"] is not None and abs(s["phi_change"]) <= limit)
        for st in score_states(r.get("score")):
            out["states"] += 1
            out["refined_added"] += bool((st.get("refined") or {}).get("added"))
            out["refined_won"] += st.get("source") == "refined"
    return out


# ------------------------------------------------------------------ the score's winners
def score_states(score: dict[str, Any] | None) -> list[dict[str, Any]]:
    """The per-state entries of a score dict (score.json's or result.json's "score")."""
    return [s for s in (score or {}).get("states") or [] if isinstance(s, dict)]


def compact_source(source: Any, task: str) -> str:
    """A winning source, short: "pool:perching/nested/seed0" -> "pool:nested/seed0" on its
    own task; None -> "none"."""
    if source is None:
        return "none"
    text = str(source)
    return text.replace(f"pool:{task}/", "pool:", 1) if text.startswith(f"pool:{task}/") else text


def winning_sources(r: dict[str, Any]) -> list[str]:
    """Where each state's winning trajectory came from in the pooled score, compact."""
    return [compact_source(s.get("source"), r["task"]) for s in score_states(r.get("score"))]


def run_winning_sources(r: dict[str, Any]) -> list[str]:
    """Where each state's winner came from in the run's own score (glide, continuation,
    homotopy, own)."""
    return [compact_source(s.get("source"), r["task"]) for s in score_states(r.get("run_score"))]


def standalone_gap(r: dict[str, Any]) -> float | None:
    """phi_standalone / phi - 1 (signed fraction) of a run with a final feasible Phi."""
    phi, alone = final_phi(r), to_float(r.get("phi_standalone"))
    return None if phi is None or alone is None or phi == 0 else alone / phi - 1.0


# ------------------------------------------------------------------ tidy frames and seed statistics
#: the numeric columns of `runs_frame`
RUN_VALUES = ("phi", "phi_reference", "objective", "reference_gap", "phi_run", "phi_standalone", "phi_cold",
              "phi_own", "search_best_phi", "n_evaluations", "cpu_used_s", "budget_cpu_s")


def runs_frame(runs: list[dict[str, Any]]) -> pd.DataFrame:
    """The tidy table of runs: one row per (task, strategy, seed), its status and
    `RUN_VALUES` (``phi`` / ``phi_reference`` are the pooled Phi of a complete run's feasible
    final design under the task surrogate / NeuralFoil, else NaN; ``objective`` its pooled
    winners' mean OCP objective under the ranked model, `ranked_objective`; ``band_low`` /
    ``band_high`` the ranked Phi's band, `ranked_band`)."""
    rows = [{"task": r["task"], "strategy": r["strategy"], "seed": r["seed"], "status": r["status"],
             **{k: to_float(r.get(k)) for k in RUN_VALUES}, "phi": final_phi(r),
             "phi_reference": final_phi_reference(r), "objective": ranked_objective(r),
             **dict(zip(("band_low", "band_high"), ranked_band(r)))} for r in runs]
    frame = pd.DataFrame(rows, columns=["task", "strategy", "seed", "status", *RUN_VALUES, "band_low", "band_high"])
    return frame.astype({k: float for k in RUN_VALUES + ("band_low", "band_high")})


def generalisation_frame(runs: list[dict[str, Any]]) -> pd.DataFrame:
    """One row per complete run with a validation score: task, strategy, seed, ``design`` (the
    standalone Phi on the design states, score.json's phi_standalone), ``validation`` (the same
    rule on the validation states, validation.json's phi) and ``verified`` (every validation
    winner passed its audit)."""
    rows = []
    for r in runs:
        v = r.get("validation")
        if r["status"] != "complete" or not v:
            continue
        rows.append({"task": r["task"], "strategy": r["strategy"], "seed": r["seed"],
                     "design": to_float(r.get("phi_standalone")), "validation": to_float(v.get("phi")),
                     "verified": bool((v.get("score") or {}).get("verified"))})
    frame = pd.DataFrame(rows, columns=["task", "strategy", "seed", "design", "validation", "verified"])
    return frame.astype({"design": float, "validation": float})


def seed_stats(frame: pd.DataFrame, column: str = "phi") -> pd.DataFrame:
    """Per (task, strategy): median, min, max and n (seeds with a value) of `column`."""
    have = frame.dropna(subset=[column])
    return have.groupby(["task", "strategy"])[column].agg(median="median", min="min", max="max", n="count")


def fixed_targets(frame: pd.DataFrame, levels: tuple[float, ...] = TARGET_LEVELS) -> dict[str, dict[float, float]]:
    """Per task with a Fixed Phi: {level: (1 - level) x Fixed's median pooled Phi}."""
    fixed = seed_stats(frame[frame["strategy"] == "fixed"])
    return {task: {lv: (1.0 - lv) * float(row["median"]) for lv in levels}
            for (task, _), row in fixed.iterrows()}


# ------------------------------------------------------------------ anytime: the search's best-so-far
def best_curve(trace: list[dict[str, str]]) -> tuple[np.ndarray, np.ndarray]:
    """(CPU s, best-so-far feasible Phi) of a trace's rows that have a best-so-far value."""
    pts = [(to_float(row.get("cpu_s")), to_float(row.get("best_phi"))) for row in trace]
    pts = [(c, b) for c, b in pts if c is not None and b is not None]
    return np.array([c for c, _ in pts], dtype=float), np.array([b for _, b in pts], dtype=float)


def objective_curve(trace: list[dict[str, str]]) -> tuple[np.ndarray, np.ndarray]:
    """(CPU s, best-so-far mean OCP objective) over a trace's converged feasible rows (empty for a
    trace written before the objective column existed)."""
    pts = [(to_float(row.get("cpu_s")), to_float(row.get("objective"))) for row in trace
           if row.get("feasible") == "1" and row.get("ok") == "1"]
    pts = [(c, v) for c, v in pts if c is not None and v is not None]
    cpu = np.array([c for c, _ in pts], dtype=float)
    return cpu, np.minimum.accumulate(np.array([v for _, v in pts], dtype=float)) if pts else np.array([])


def best_at(cpu: np.ndarray, best: np.ndarray, at: np.ndarray) -> np.ndarray:
    """The best-so-far value at each CPU s of `at` (the last row at or before it); +inf
    before the first feasible design."""
    i = np.searchsorted(cpu, np.asarray(at, dtype=float), side="right") - 1
    return np.where(i >= 0, best[np.clip(i, 0, None)] if len(best) else np.inf, np.inf)


def first_reach(cpu: np.ndarray, best: np.ndarray, target: float) -> float:
    """The first CPU s at which the best-so-far is <= `target` (NaN if never)."""
    hit = np.flatnonzero(best <= target)
    return float(cpu[hit[0]]) if len(hit) else float("nan")


def flat_from(cpu: np.ndarray, best: np.ndarray, fall: float = 1e-3, window: float = 0.3) -> float:
    """The budget B (CPU s, one of the curve's rows) from which a best-so-far curve has stopped
    falling: the smallest B such that at B and at every later row B' the best-so-far fell by
    at most `fall` (relative) over the last `window` of [0, B'], i.e.
    best(B' (1 - window)) - best(B') <= fall |best(B')|. NaN for an empty curve, or when the
    curve is still falling at its last row. A run's end beyond its last improvement does not
    count: the answer is at most the curve's last row."""
    cpu, best = np.asarray(cpu, dtype=float), np.asarray(best, dtype=float)
    if not len(cpu):
        return float("nan")
    before = best_at(cpu, best, cpu * (1.0 - window))
    flat = np.isfinite(best) & (before - best <= fall * np.abs(best))
    if not flat[-1]:
        return float("nan")
    falling = np.flatnonzero(~flat)
    return float(cpu[falling[-1] + 1] if len(falling) else cpu[0])


def _complete(runs: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The runs with a result.json (the anytime view leaves runs in progress out)."""
    return [r for r in runs if r["status"] == "complete"]


def time_to_target(runs: list[dict[str, Any]], targets: dict[str, dict[float, float]]) -> pd.DataFrame:
    """Per (task, strategy, level) over the complete runs: ``n`` seeds, ``reached`` (seeds
    whose trace reaches the target), ``cpu_s`` (median over the seeds that reach it; NaN,
    "not reached", when fewer than half the seeds do)."""
    rows = [{"task": r["task"], "strategy": r["strategy"], "seed": r["seed"], "level": lv,
             "cpu_s": first_reach(*best_curve(r["trace"]), target)}
            for r in _complete(runs) for lv, target in targets.get(r["task"], {}).items()]
    frame = pd.DataFrame(rows, columns=["task", "strategy", "seed", "level", "cpu_s"]).astype({"cpu_s": float})
    g = frame.groupby(["task", "strategy", "level"])["cpu_s"]
    out = g.agg(n="size", reached="count", cpu_s="median")
    out.loc[2 * out["reached"] < out["n"], "cpu_s"] = np.nan
    return out


#: (challenger, reference) pairs of the head-to-head table: the second-order upper level against
#: Adam on the same implicit gradients (issue #13's target: the challenger reaches the
#: reference's final Phi in at most a third of the reference's CPU time)
#: (challenger, reference, value, target): the head-to-head sections, the challenger's CPU s to the
#: reference's final best-so-far `value` ("phi" or "objective", the mean OCP objective) at most
#: `target` times the reference's own (issue #13: nested-sqp; issue #24: simultaneous)
HEAD_TO_HEAD = (("nested-sqp", "nested", "phi", 1 / 3), ("simultaneous", "nested", "objective", 1 / 5))
CURVES = {"phi": best_curve, "objective": objective_curve}


def head_to_head(runs: list[dict[str, Any]], challenger: str, reference: str, value: str = "phi") -> pd.DataFrame:
    """Per (task, seed) where both strategies have a complete run, from their traces (each run's
    own best-so-far feasible `value`, Phi or the mean OCP objective, not the pooled score):
    ``ref_final`` and ``chal_final`` (the final best-so-far), ``ref_cpu`` and ``chal_cpu`` (the
    CPU s at which each first reached its own final), ``chal_to_ref`` (CPU s at which the
    challenger first reached the reference's final; NaN if never) and ``ref_to_chal`` (the
    other way round)."""
    curve = CURVES[value]
    done = {(r["task"], r["strategy"], r["seed"]): curve(r["trace"]) for r in _complete(runs)}
    rows = []
    for (task, strategy, seed), (ref_c, ref_b) in done.items():
        if strategy != reference or (task, challenger, seed) not in done or not len(ref_b):
            continue
        chal_c, chal_b = done[(task, challenger, seed)]
        if not len(chal_b):
            continue
        ref_final, chal_final = float(ref_b[-1]), float(chal_b[-1])
        rows.append({"task": task, "seed": seed, "ref_final": ref_final, "chal_final": chal_final,
                     "ref_cpu": first_reach(ref_c, ref_b, ref_final),
                     "chal_cpu": first_reach(chal_c, chal_b, chal_final),
                     "chal_to_ref": first_reach(chal_c, chal_b, ref_final),
                     "ref_to_chal": first_reach(ref_c, ref_b, chal_final)})
    cols = ["task", "seed", "ref_final", "chal_final", "ref_cpu", "chal_cpu", "chal_to_ref", "ref_to_chal"]
    return pd.DataFrame(rows, columns=cols).astype({c: float for c in cols[2:]})


def _budget(r: dict[str, Any]) -> float | None:
    """A run's CPU budget (s), or its used CPU s when it recorded none."""
    return to_float(r.get("budget_cpu_s")) or to_float(r.get("cpu_used_s"))


def best_at_fractions(runs: list[dict[str, Any]], fractions: tuple[float, ...] = BUDGET_FRACTIONS) -> pd.DataFrame:
    """Per (task, strategy, fraction) over the complete runs: ``n`` seeds and ``best_phi``,
    the median over seeds of the best-so-far Phi at that fraction of each run's budget
    (+inf, none yet, for a seed without a feasible design by then)."""
    rows = []
    for r in _complete(runs):
        budget = _budget(r)
        if budget is None:
            continue
        values = best_at(*best_curve(r["trace"]), np.array(fractions) * budget)
        rows += [{"task": r["task"], "strategy": r["strategy"], "fraction": f, "best_phi": float(v)}
                 for f, v in zip(fractions, values)]
    frame = pd.DataFrame(rows, columns=["task", "strategy", "fraction", "best_phi"]).astype({"best_phi": float})
    return frame.groupby(["task", "strategy", "fraction"])["best_phi"].agg(n="size", best_phi="median")


def _horizon(r: dict[str, Any]) -> float:
    """The CPU s up to which a run's best-so-far is drawn: its budget, or its use if longer."""
    return max(_budget(r) or 0.0, to_float(r.get("cpu_used_s")) or 0.0)


def anytime_curves(runs: list[dict[str, Any]], task: str, points: int = 300) -> pd.DataFrame:
    """Per strategy on `task`, over its complete runs: the best-so-far Phi on a common CPU s
    grid (`points` steps from 0 to the longest run's budget, plus every trace row's CPU s;
    each run up to its own budget), its median, min and max over
    seeds and the seed count there (+inf where no seed has a feasible design yet)."""
    rs = [r for r in _complete(runs) if r["task"] == task and _budget(r) is not None]
    if not rs:
        return pd.DataFrame(columns=["strategy", "cpu_s", "median", "min", "max", "n"])
    grid = np.linspace(0.0, max(_horizon(r) for r in rs), points)
    grid = np.union1d(grid, np.concatenate([best_curve(r["trace"])[0] for r in rs] + [[_horizon(r) for r in rs]]))
    rows = [{"strategy": r["strategy"], "seed": r["seed"], "cpu_s": x, "best_phi": float(v)}
            for r in rs for x, v in zip(grid, best_at(*best_curve(r["trace"]), grid)) if x <= _horizon(r)]
    g = pd.DataFrame(rows).groupby(["strategy", "cpu_s"])["best_phi"]
    return g.agg(median="median", min="min", max="max", n="size").reset_index()
