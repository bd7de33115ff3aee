"""The bench's tables, from saved run data alone (never from the evaluator).

Output in ``<out>``: ``results.md`` (the cost table beside the paper's, the runs with the
verification of their final designs, the per-state audits, budget accuracy, constraints,
provenance), ``results.csv`` (one row per run; ``phi_refined_change`` and
``replay_change_max`` are relative changes as fractions), ``evaluations.csv`` (every
evaluation of every run); `make_report` also redraws every figure (`figures`).
The audits are the ``"verify"`` dicts `codesign verify` saved in each result.json (read by
`rundata.verify_summary`); nothing here re-runs them. Times are CPU seconds unless said otherwise.
"""

from __future__ import annotations

import csv
import time
from pathlib import Path
from typing import Any

import numpy as np

from . import figures
from .rundata import (TASKS, final_phi, fmt, load_bench, load_runs, paper_numbers, strategies_in, tasks_in,
                      to_float, verify_states, verify_summary, worst_local_error)

#: used/budget a run stopped by the budget may reach (the overshoot is one started request).
RATIO_TARGET = 1.05
#: package versions the runs should record; read at report time if they did not
VERSION_KEYS = ["codesign", "python", "casadi", "jax", "neuralfoil", "numpy", "scipy", "deap", "cma"]
#: results.csv's columns, one row per run
RESULT_COLUMNS = ["task", "strategy", "seed", "status", "phi", "feasible", "search_best_phi", "budget_cpu_s",
                  "cpu_used_s", "cpu_ratio", "overshoot_s", "n_evaluations", "stop_reason", "paper_phi",
                  "verified", "local_error_max", "phi_refined_change", "replay_change_max"]
#: how a final design that failed `codesign verify`, or has no saved audit, is marked
MARK_FAILED, MARK_UNVERIFIED = "FAILED", "not verified"
#: what the cost table's 'ours' numbers are (printed under it)
COST_TABLE_NOTE = [
    "Every number in 'ours' is the runner's own re-score of the strategy's best feasible design,",
    "the same procedure for every strategy: each OCP is solved from the two cold starts (glide,",
    "flat-plate continuation) and re-solved from the strategy's own trajectory for that design, and",
    "the lower converged terminal cost counts, every solve made by the runner. 'cold only' below is",
    "the cold starts alone; 'search best' is the strategy's own value, often warm-started. Cold",
    "starts can miss the basin a design's optimised trajectories sit in, most for designs far from",
    "NACA 4412; see NOTES.md.", ""]
#: footnotes to the paper's column of a task (caveats of the reference numbers themselves)
PAPER_NOTES = {
    "landing": "the paper's landing numbers are not reproducible from its public code (cvlab-epfl/AEROCOD "
               "at commit cbe0783 gives 30.20 for Fixed at the paper's settings); see paper_gap.md"}


def _budget_line(runs: list[dict[str, Any]]) -> str:
    """The budget every run had, or a loud line when the budgets differ."""
    budgets: dict[float, list[str]] = {}
    for r in runs:
        b = to_float(r.get("budget_cpu_s"))
        if b is not None:
            budgets.setdefault(b, []).append(f"{r['task']}/{r['strategy']}" + (
                f"/seed{r['seed']}" if len({q['seed'] for q in runs}) > 1 else ""))
    if not budgets:
        return "Budget: n/a (no run recorded one)."
    if len(budgets) == 1:
        return f"Budget: {next(iter(budgets)):g} CPU s per run (all {len(runs)} runs)."
    groups = "; ".join(f"{b:g} CPU s: {', '.join(v)}" for b, v in sorted(budgets.items()))
    return f"**Budgets differ between runs: this is not an equal-budget table.** {groups}."



def _machines(runs: list[dict[str, Any]], bench: dict[str, Any] | None) -> list[dict[str, Any]]:
    """The machine records of the bench and of every run."""
    ms = [bench["machine"]] if bench and isinstance(bench.get("machine"), dict) else []
    return ms + [r["machine"] for r in runs if r["machine"]]



def _versions(machines: list[dict[str, Any]]) -> tuple[str, str]:
    """('name v, ...' recorded with the runs, 'name v, ...' read now for the ones missing)."""
    from importlib import metadata
    recorded, now = [], []
    for k in VERSION_KEYS:
        vals = sorted({str(m[k]) for m in machines if m.get(k) is not None})
        if vals:
            recorded.append(f"{k} {' / '.join(vals)}")
        else:
            try:
                now.append(f"{k} {metadata.version(k)}")
            except metadata.PackageNotFoundError:
                now.append(f"{k} not installed")
    return ", ".join(recorded) or "none recorded", ", ".join(now)



def _machine_lines(runs: list[dict[str, Any]], bench: dict[str, Any] | None) -> list[str]:
    """Hosts, package versions and dates."""
    ms = _machines(runs, bench)
    hosts = sorted({f"{m.get('processor')} ({m.get('machine')}), {m.get('cpus')} CPUs, "
                    f"{m.get('memory_gb')} GiB" for m in ms}) or ["n/a (not recorded)"]
    recorded, now = _versions(ms)
    dates = sorted(str(r["machine"]["date"]) for r in runs if r["machine"].get("date"))
    lines = [f"Machine: {'; '.join(hosts)}." + (" **Runs come from different machines.**" if len(hosts) > 1 else ""),
             f"Versions (recorded with the runs): {recorded}."]
    if now:
        lines.append(f"Report-time versions (not recorded with the runs, read when this report was made): {now}.")
    if bench and (bench.get("started") or bench.get("finished")):
        lines.append(f"Bench: started {bench.get('started', 'n/a')}, finished {bench.get('finished', 'n/a')}.")
    lines.append("Runs finished: " + (f"{dates[0]} to {dates[-1]}" if dates else "n/a") +
                 f"; report made {time.strftime('%Y-%m-%d %H:%M:%S UTC', time.gmtime())}.")
    return lines



def _verify_note(rs: list[dict[str, Any]]) -> str:
    """' (verify FAILED)', ' (not verified)' (or their counts over seeds) for the runs of a
    cost cell whose final design did not pass `codesign verify`; '' when every one passed."""
    sums = [verify_summary(r) for r in rs]
    failed = sum(s is not None and not s["passed"] for s in sums)
    missing = sum(s is None for s in sums)
    many = len(rs) > 1
    notes = ([f"verify {MARK_FAILED}" + (f" for {failed} of {len(rs)} seeds" if many else "")] if failed else []) + \
        ([MARK_UNVERIFIED + (f": {missing} of {len(rs)} seeds" if many else "")] if missing else [])
    return "".join(f" ({n})" for n in notes)


def _cost_cell(rs: list[dict[str, Any]]) -> str:
    """The 'ours' cell: mean final Phi over the seeds with a feasible final design, marked
    when one of those final designs failed verification or was not verified."""
    if not rs:
        return "not run"
    done = [r for r in rs if r["status"] == "complete"]
    if not done:
        return "incomplete"
    counted = [r for r in done if final_phi(r) is not None]
    phis = [final_phi(r) for r in counted]
    cell = fmt(float(np.mean(phis))) if phis else "n/a"
    if len(phis) > 1:
        cell += f" (mean of {len(phis)} seeds)"
    cell += _verify_note(counted)
    if len(done) > len(phis):
        cell += f" ({len(done) - len(phis)} without feasible design)" if phis else " (no feasible design)"
    if len(rs) > len(done):
        cell += f" (+{len(rs) - len(done)} incomplete)"
    return cell


def _verdict(r: dict[str, Any]) -> str:
    """A run's budget accuracy against `RATIO_TARGET`."""
    if r["status"] == "incomplete":
        return "incomplete"
    if r.get("stop_reason") != "budget":
        return "finished early"
    ratio = r["cpu_ratio"]
    return "n/a" if ratio is None else ("within target" if ratio <= RATIO_TARGET else "**over target**")



def _bench_lines(bench: dict[str, Any], runs: list[dict[str, Any]]) -> list[str]:
    """The Bench section, from bench.json: budget, wall and CPU time, cells, failed cells."""
    cells = [c for c in bench.get("cells", []) if isinstance(c, dict)]
    counts: dict[str, int] = {}
    for c in cells:
        counts[str(c.get("status"))] = counts.get(str(c.get("status")), 0) + 1
    b = to_float(bench.get("budget_cpu_s"))
    lines = ["## Bench", "",
             f"- budget per run: {fmt(b, 0)} CPU s; seed {bench.get('seed', 'n/a')}; jobs {bench.get('jobs', 'n/a')}",
             f"- whole bench: {fmt(bench.get('wall_s'), 0)} s wall, {fmt(bench.get('cpu_s'), 0)} CPU s "
             f"(all cells, setup included); started {bench.get('started', 'n/a')}, finished {bench.get('finished', 'n/a')}"
             + ("" if int(bench.get("invocations") or 1) <= 1 else
                f"; over its {bench['invocations']} invocations (killed and resumed): "
                f"{fmt(bench.get('total_wall_s'), 0)} s wall, {fmt(bench.get('total_cpu_s'), 0)} CPU s"),
             "- cells: " + (", ".join(f"{n} {s}" for s, n in sorted(counts.items())) or "none listed")]
    odd = [f"{r['task']}/{r['strategy']}/seed{r['seed']} ({fmt(r.get('budget_cpu_s'), 0)})" for r in runs
           if b is not None and to_float(r.get("budget_cpu_s")) not in (None, b)]
    if odd:
        lines.append(f"- runs whose budget is not the bench's {b:g} CPU s (older runs?): {', '.join(odd)}")
    failed = [c for c in cells if c.get("status") == "failed"]
    if failed:
        lines += ["", "**Failed cells:**", "", "| task | strategy | seed | wall s | error |",
                  "| --- | --- | ---: | ---: | --- |"]
        lines += [f"| {c.get('task')} | {c.get('strategy')} | {c.get('seed')} | {fmt(c.get('wall_s'), 1)} | "
                  f"{str(c.get('error') or '').replace('|', '/').replace(chr(10), ' ')} |" for c in failed]
    return lines + [""]




# ------------------------------------------------------------------ verification cells
def _sci(x: Any) -> str:
    """A local error (scaled, dimensionless) as 1.2e-04, or n/a."""
    v = to_float(x)
    return "n/a" if v is None else f"{v:.1e}"


def _pct(x: Any, signed: bool = True) -> str:
    """A relative change as a percentage (+0.31%), or n/a."""
    v = to_float(x)
    return "n/a" if v is None else f"{100.0 * v:{'+' if signed else ''}.2f}%"


def _verify_cell(r: dict[str, Any]) -> str:
    """Whether the run's final design passed `codesign verify`: "passed", "FAILED (checks)",
    "not verified" (no audit saved), or n/a when there is no final design to audit."""
    s = verify_summary(r)
    if s is not None:
        return "passed" if s["passed"] else MARK_FAILED + (f" ({', '.join(s['failed_checks'])})"
                                                           if s["failed_checks"] else "")
    if r["status"] == "incomplete":
        return "n/a (incomplete)"
    return "n/a (no final design)" if not r.get("final_record") else MARK_UNVERIFIED


def _state_passed_cell(state: dict[str, Any]) -> str:
    """One state's verdict: "yes", or FAILED with its failed checks and error."""
    if state.get("passed"):
        return "yes"
    bad = [k for k, ok in (state.get("checks") or {}).items() if not ok]
    err = str(state.get("error") or "").replace("|", "/").replace("\n", " ")
    return MARK_FAILED + (f" ({', '.join(bad)})" if bad else "") + (f": {err}" if err else "")


def _verify_row_cells(r: dict[str, Any]) -> list[str]:
    """The Runs table's verification cells of one run."""
    s = verify_summary(r) or {}
    sur = s.get("surrogate_ok")
    return [_verify_cell(r), _sci(s.get("local_error_max")), _pct(s.get("phi_change")),
            _pct(s.get("replay_change_max"), signed=False), "n/a" if sur is None else ("ok" if sur else MARK_FAILED)]


# ------------------------------------------------------------------ results.csv, evaluations.csv
def _verify_csv(r: dict[str, Any]) -> dict[str, Any]:
    """The verify columns of results.csv (relative changes as fractions, not percentages)."""
    s = verify_summary(r)
    if s is None:
        return {"verified": "not verified" if r.get("final_record") else "", "local_error_max": "",
                "phi_refined_change": "", "replay_change_max": ""}
    return {"verified": "passed" if s["passed"] else "failed", "local_error_max": s["local_error_max"],
            "phi_refined_change": s["phi_change"], "replay_change_max": s["replay_change_max"]}


def _write_results_csv(out: Path, runs: list[dict[str, Any]], paper: dict[str, dict[str, float]]) -> None:
    """results.csv: one row per run."""
    with open(out / "results.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, RESULT_COLUMNS, extrasaction="ignore")
        w.writeheader()
        for r in runs:
            w.writerow({**r, "cpu_ratio": "" if r["cpu_ratio"] is None else f"{r['cpu_ratio']:.4f}",
                        "paper_phi": paper.get(r["task"], {}).get(r["strategy"]), **_verify_csv(r)})


def _write_evaluations_csv(out: Path, runs: list[dict[str, Any]]) -> None:
    """evaluations.csv: every trace row of every run, with the run's status."""
    with open(out / "evaluations.csv", "w", newline="") as fh:
        rows = [{**row, "run_status": r["status"]} for r in runs for row in r["trace"]]
        cols = list(dict.fromkeys(k for row in rows for k in row))
        w = csv.DictWriter(fh, cols, restval="")
        w.writeheader()
        w.writerows(rows)


# ------------------------------------------------------------------ results.md, section by section
def _header_lines(runs: list[dict[str, Any]], bench: dict[str, Any] | None) -> list[str]:
    """Title, budget and machine lines."""
    L = ["# Results: mean terminal cost Phi over the 4 initial states (lower is better)", "",
         _budget_line(runs) + (f" The bench's budget: {fmt(bench.get('budget_cpu_s'), 0)} CPU s per run."
                               if bench else ""), ""]
    return L + [ln + "  " for ln in _machine_lines(runs, bench)] + [""]


def _paper_header(task: str, notes: list[str]) -> str:
    """The '(paper)' column header of a task, with its footnote marker if it has a note."""
    head = f"{task.capitalize()} (paper)"
    if task in PAPER_NOTES:
        notes.append(PAPER_NOTES[task])
        head += f" [{len(notes)}]"
    return head


def _cost_table_lines(out: Path, runs: list[dict[str, Any]], paper: dict[str, dict[str, float]]) -> list[str]:
    """The main table: Method x task, ours beside the paper's, with its footnotes."""
    cost_tasks = TASKS + [t for t in tasks_in(runs) if t not in TASKS]
    notes: list[str] = []
    heads = [f"{t.capitalize()} (ours) | {_paper_header(t, notes)}" for t in cost_tasks]
    L = ["| Method | " + " | ".join(heads) + " |", "| --- |" + " ---: | ---: |" * len(cost_tasks)]
    marks: set[str] = set()
    for s in strategies_in(runs):
        cells = []
        for t in cost_tasks:
            cell = _cost_cell([r for r in runs if r["task"] == t and r["strategy"] == s])
            marks |= {m for m in (MARK_FAILED, MARK_UNVERIFIED) if m in cell}
            cells += [cell, fmt(paper.get(t, {}).get(s))]
        L.append(f"| {s} | " + " | ".join(cells) + " |")
    L.append("")
    gap = "[paper_gap.md](paper_gap.md)" if (out / "paper_gap.md").is_file() else "paper_gap.md"
    L += [f"[{i}] {n.replace('paper_gap.md', gap)}." for i, n in enumerate(notes, 1)]
    return L + ([""] if notes else []) + _marker_lines(marks)


def _marker_lines(marks: set[str]) -> list[str]:
    """What the verification markers in the cost table mean (only those it uses)."""
    if not marks:
        return ["Every cost in 'ours' comes from a final design that passed `codesign verify` (see Verification).",
                ""] + COST_TABLE_NOTE
    L = []
    if MARK_FAILED in marks:
        L.append(f"'(verify {MARK_FAILED})': the cell's final design failed `codesign verify`; the Runs table "
                 "names the failed checks, the Verification section gives the numbers.")
    if MARK_UNVERIFIED in marks:
        L.append(f"'({MARK_UNVERIFIED})': the cell's result.json carries no audit of its final design (a run "
                 "made before `codesign verify`; `make bench` regenerates it).")
    L.append("A marked cost is the NLP's value; it is not shown to solve the continuous problem.")
    return [ln + "  " for ln in L] + [""] + COST_TABLE_NOTE


def _runs_lines(runs: list[dict[str, Any]]) -> list[str]:
    """One row per run: final and search costs, solver statuses, and its verification."""
    L = ["## Runs", "", "| task | strategy | seed | status | Phi (final) | cold only | search best | feasible | "
         "per-state costs | solver statuses | evaluations | stop | verified | local error max | "
         "Phi change (2x mesh) | max abs replay change | surrogate |",
         "| --- | --- | ---: | --- | ---: | ---: | ---: | --- | --- | --- | ---: | --- "
         "| --- | ---: | ---: | ---: | --- |"]
    for r in runs:
        fr = r.get("final_record") or {}
        costs = ", ".join(fmt(c) for c in fr.get("costs") or []) or "n/a"
        st = ", ".join(sorted({str(s) for s in fr.get("statuses") or []})) or "n/a"
        note = " (no final design)" if r["status"] == "complete" and not fr else ""
        cells = [r["task"], r["strategy"], str(r["seed"]), f"{r['status']}{note}", fmt(r.get("phi")),
                 fmt(r.get("phi_cold")), fmt(r["search_best_phi"]),
                 str(r.get("feasible") if r.get("feasible") is not None else "n/a"), costs, st,
                 str(r.get("n_evaluations", "n/a")), str(r.get("stop_reason", "n/a")), *_verify_row_cells(r)]
        L.append("| " + " | ".join(cells) + " |")
    return L + ["", "Verification columns: the runner's final design audited by `codesign verify` (see "
                "Verification below); local error is scaled, refinement and replay changes are relative."]


def _state_row(r: dict[str, Any], state: dict[str, Any]) -> str:
    """One (run, initial state) row of the Verification table."""
    err, where = worst_local_error(state)
    se = state.get("surrogate_errors") or {}
    index = state.get("index")
    cells = [r["task"], r["strategy"], str(r["seed"]), str(index + 1) if isinstance(index, int) else "?",
             str(state.get("status") or "n/a"), fmt(state.get("terminal_cost"), 4),
             _sci(err) + (f" ({where})" if where else ""), fmt(state.get("replay_terminal_cost"), 4),
             _pct(state.get("replay_change")), fmt(state.get("refined_terminal_cost"), 4),
             _pct(state.get("refined_change")), fmt(se.get("cl_rms"), 4), fmt(se.get("cd_rel_rms"), 4),
             fmt(se.get("cm_rms"), 4), fmt(state.get("min_confidence_visited"), 3),
             _pct(state.get("post_stall_time_fraction"), signed=False), _state_passed_cell(state)]
    return "| " + " | ".join(cells) + " |"


def _run_name(r: dict[str, Any]) -> str:
    """task/strategy/seed<k>: a run directory under runs/."""
    return f"{r['task']}/{r['strategy']}/seed{r['seed']}"


def _thresholds_text(t: dict[str, Any]) -> str:
    """The verify thresholds of one audit, in words."""
    def th(key: str, pct: bool = False) -> str:
        x = to_float(t.get(key))
        return "n/a" if x is None else (f"{100 * x:g}%" if pct else f"{x:g}")

    return (f"local error <= {th('local_error_max')}; |replay change| <= {th('replay_change_max', True)}; "
            f"|Phi change| under 2x mesh refinement <= {th('refinement_change_max', True)}; surrogate against "
            f"NeuralFoil along the path: CL RMS <= {th('cl_rms_max')}, CD relative RMS <= {th('cd_rel_rms_max')}, "
            f"CM RMS <= {th('cm_rms_max')}; integrator rtol {th('rtol')}, atol {th('atol')}")


def _mesh_text(m: dict[str, Any]) -> str:
    """The collocation mesh of one audit and its refinement, in words."""
    n, seg, fine = m.get("horizon"), m.get("segments"), m.get("refined_segments")
    refined = f" ({n * fine} intervals)" if isinstance(n, int) and isinstance(fine, int) else ""
    return (f"{n if n is not None else 'n/a'} free steps x {seg if seg is not None else 'n/a'} Hermite-Simpson "
            f"segments = {m.get('intervals', 'n/a')} intervals, h in [{m.get('h_min', 'n/a')}, "
            f"{m.get('h_max', 'n/a')}] s; refined to {fine if fine is not None else 'n/a'} segments per step{refined}")


def _verify_paragraph(out: Path, audited: list[dict[str, Any]]) -> list[str]:
    """Thresholds (from the first audited run), scaling, mesh per task, the command for a row."""
    first = audited[0]
    v = first["verify"]
    other = [_run_name(r) for r in audited if r["verify"].get("thresholds") != v.get("thresholds")]
    meshes: dict[str, list[str]] = {}
    for r in audited:
        text = _mesh_text(r["verify"].get("mesh") or {})
        if r["task"] not in meshes.setdefault(text, []):
            meshes[text].append(r["task"])
    mesh = "; ".join(f"{', '.join(ts)}: {text}" for text, ts in meshes.items())
    return [f"Thresholds (from {_run_name(first)}): {_thresholds_text(v.get('thresholds') or {})}."
            + (f" **Other thresholds in {', '.join(other)}.**" if other else "")
            + f" Local errors are scaled as {v.get('scaling') or 'n/a'}. Mesh ({mesh})."
            f" A state passes when its OCP converged and every check holds; a design, when every state"
            f" passes and Phi moves by at most the refinement tolerance. States are numbered from 1 as in"
            f" the trajectory figures. A row is reproduced by"
            f" `codesign verify --run {out.as_posix()}/runs/<task>/<strategy>/seed<k>`.", ""]


def _verification_lines(out: Path, runs: list[dict[str, Any]]) -> list[str]:
    """One row per (run, initial state) of the audits saved with the runs, then the rules."""
    audited = [r for r in runs if verify_summary(r) is not None]
    L = ["## Verification", ""]
    if audited:
        L += ["| task | strategy | seed | state | status | terminal cost | local error max (component) | "
              "replay cost | replay change | refined cost | refined change | CL RMS | CD rel RMS | CM RMS | "
              "lowest confidence | post-stall time | passed |",
              "| --- | --- | ---: | ---: | --- | ---: | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | "
              "---: | ---: | --- |"]
        L += [_state_row(r, s) for r in audited for s in verify_states(r["verify"])]
        L.append("")
    missing = [_run_name(r) for r in runs
               if verify_summary(r) is None and r.get("final_record")]
    if missing:
        L += [f"Not verified (final design but no audit in result.json): {', '.join(missing)}.", ""]
    if not audited:
        return L + ["No run carries an audit of its final design.", ""]
    return L + _verify_paragraph(out, audited)


def _budget_accuracy_lines(runs: list[dict[str, Any]]) -> list[str]:
    """Used/budget CPU s of every run against `RATIO_TARGET`."""
    stopped = [r for r in runs if r["status"] == "complete" and r.get("stop_reason") == "budget"]
    ok = [r for r in stopped if r["cpu_ratio"] is not None and r["cpu_ratio"] <= RATIO_TARGET]
    worst = max((r["cpu_ratio"] for r in stopped if r["cpu_ratio"] is not None), default=None)
    L = ["## Budget accuracy", "",
         f"Target: used/budget <= {RATIO_TARGET:.2f} for runs that stopped on the budget (the budget is checked",
         "before each request; a started request runs to completion, each IPOPT solve capped by the task's",
         "max_cpu_time). Runs that finished early (fixed, sequential, nested after its iteration count) are",
         "listed as 'finished early': a ratio below 1 is expected there.",
         f"{len(ok)} of {len(stopped)} budget-stopped runs are within target"
         + (f"; the largest ratio is {worst:.3f}." if worst is not None else "."), "",
         "| task | strategy | seed | budget CPU s | used CPU s | used/budget | overshoot s | stop reason | target |",
         "| --- | --- | ---: | ---: | ---: | ---: | ---: | --- | --- |"]
    for r in runs:
        L.append(f"| {r['task']} | {r['strategy']} | {r['seed']} | {fmt(r.get('budget_cpu_s'), 0)} | "
                 f"{fmt(r.get('cpu_used_s'), 1)} | {fmt(r['cpu_ratio'], 3)} | {fmt(r.get('overshoot_s'), 1)} | "
                 f"{r.get('stop_reason', 'n/a')} | {_verdict(r)} |")
    return L + [""]


def _constraint_lines(runs: list[dict[str, Any]]) -> list[str]:
    """The upper-level constraints of every run's final design."""
    L = ["## Constraints of the final designs", "",
         "| task | strategy | seed | mean confidence (>= 0.6) | mean L/D (>= 2.5) | "
         "min thickness margin (>= 0) | TE thickness |",
         "| --- | --- | ---: | ---: | ---: | ---: | ---: |"]
    for r in runs:
        c = (r.get("final_record") or {}).get("constraints") or {}
        L.append(f"| {r['task']} | {r['strategy']} | {r['seed']} | {fmt(c.get('confidence_mean'), 3)} | "
                 f"{fmt(c.get('lift_to_drag_mean'), 3)} | {fmt(c.get('thickness_margin_min'), 4)} | "
                 f"{fmt(c.get('te_thickness'), 5)} |")
    return L + [""]


def _provenance_lines(out: Path, runs: list[dict[str, Any]], bench: dict[str, Any] | None) -> list[str]:
    """Where the numbers come from: bench.json, run directories, budgets, figures, re-scores."""
    L = ["## Provenance", "",
         "- source: " + ("bench.json and " if bench else "no bench.json; ") +
         f"{len(runs)} run directories under runs/ "
         f"({sum(r['status'] == 'incomplete' for r in runs)} incomplete)",
         "- budgets (CPU s per run): " + (", ".join(f"{b:g}" for b in sorted(
             {to_float(r.get('budget_cpu_s')) for r in runs} - {None})) or "n/a"),
         "- figures: " + ", ".join(sorted(p.name for p in out.glob("*.png") if p.name.startswith(figures.FIGURES)))]
    rescored = sorted({str(r["rescored"]) for r in runs if r.get("rescored")})
    if rescored:
        L.append(f"- final re-scores redone from the saved runs by `codesign rescore` "
                 f"({sum(bool(r.get('rescored')) for r in runs)} runs, {rescored[0]} to {rescored[-1]})")
    notes = out / "NOTES.md"
    if notes.is_file():
        L += ["", f"See [{notes.name}]({notes.name}) for how our numbers relate to the paper's."]
    return L


def write_tables(out: Path, runs: list[dict[str, Any]], bench: dict[str, Any] | None = None) -> Path:
    """results.csv, evaluations.csv and results.md; returns the path of results.md."""
    out = Path(out)
    paper = paper_numbers()
    _write_results_csv(out, runs, paper)
    _write_evaluations_csv(out, runs)
    L = _header_lines(runs, bench) + _cost_table_lines(out, runs, paper) + _runs_lines(runs) + [""]
    L += _verification_lines(out, runs) + _budget_accuracy_lines(runs) + _constraint_lines(runs)
    if bench:
        L += _bench_lines(bench, runs)
    L += _provenance_lines(out, runs, bench)
    path = out / "results.md"
    path.write_text("\n".join(L) + "\n")
    return path


def make_report(out: str | Path) -> Path:
    """Redraw the tables and every figure from the saved data in `out`; returns results.md."""
    out = Path(out)
    runs = load_runs(out)
    if not runs:
        raise FileNotFoundError(f"no runs under {out / 'runs'}: run `codesign bench` first")
    figures.plot_convergence(out, runs)
    figures.plot_airfoil_evolution(out, runs)
    figures.plot_trajectories(out, runs)
    figures.plot_airfoils(out, runs)
    return write_tables(out, runs, load_bench(out))
