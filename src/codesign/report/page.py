"""The bench's tables, from saved run data alone (never from the evaluator).

Output in ``<out>``, all made by ``codesign report --out <out>`` (results.md says so first and
names the others): ``results.md`` (the scoring rule, the cost table beside the paper's, the
runs with their scores and the verification of their final designs, the agreement with
``codesign evaluate``, determinism, the anytime view, the per-state audits, budget accuracy,
constraints, provenance), ``results.csv`` (one row per run; ``phi_refined_change``,
``replay_change_max`` and ``standalone_gap`` are relative changes as fractions),
``evaluations.csv`` (every evaluation of every run); `make_report` also redraws every figure
(`figures`). The reported Phi of a run is its pooled score (score.json, `codesign rescore`);
the audits are the ``"verify"`` dicts saved there (read by `rundata.verify_summary`); nothing
here re-runs them. Seeds are aggregated with pandas (`rundata.runs_frame`, `seed_stats`).
Times are CPU seconds unless said otherwise.
"""

from __future__ import annotations

import csv
import time
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from . import figures
from ..bench.resolution import resolved_pairs
from .rundata import (BUDGET_FRACTIONS, DETERMINISTIC, HEAD_TO_HEAD, TARGET_LEVELS, TASKS, band_epsilon, best_at_fractions,
                      final_phi, final_phi_reference, fixed_targets, ranked_objective, fmt, generalisation_frame, head_to_head,
                      load_bench, load_runs, ranked_stage, reference_marked, reference_threshold, refined_to_tolerance, unverified,
                      paper_numbers, rank_tables, reference_audit, reference_stage, score_states, ranked_band, refined_tried, resolution_counts, run_winning_sources, runs_frame,
                      seed_stats, standalone_gap, strategies_in, tasks_in, time_to_target, to_float, verify_states,
                      verify_summary, verify_threshold, winning_sources, worst_local_error)

#: used/budget a run stopped by the budget may reach (the overshoot: about one IPOPT iteration per worker
#: and the strategy's bookkeeping, `codesign.runner`).
RATIO_TARGET = 1.05
#: package versions the runs should record; read at report time if they did not
VERSION_KEYS = ["codesign", "python", "casadi", "jax", "neuralfoil", "numpy", "scipy", "deap", "cma"]
#: results.csv's columns, one row per run
RESULT_COLUMNS = ["task", "strategy", "seed", "status", "phi_reference", "band_low", "band_high", "objective", "phi",
                  "reference_gap",
                  "reference_marked",
                  "phi_run", "phi_standalone", "phi_cold", "phi_own",
                  "standalone_gap", "sources", "feasible", "search_best_phi", "budget_cpu_s", "cpu_used_s",
                  "cpu_ratio", "overshoot_s", "n_evaluations", "stop_reason", "paper_phi", "verified",
                  "local_error_max", "phi_refined_change", "replay_change_max", "peak_rss_process_mb",
                  "peak_rss_children_mb"]
#: |phi_standalone / phi - 1| above which a row disagrees with `codesign evaluate`
AGREEMENT_TOL = 0.02
#: how a final design that failed `codesign verify`, or has no saved audit, is marked
MARK_FAILED, MARK_UNVERIFIED = "FAILED", "not verified"
#: the gap column's mark: a run's Phi under NeuralFoil and under the task surrogate differ by more
#: than the task's [verify] reference_change_max
MARK_GAP = "model gap"
#: a ranked cell's one verdict (issue #37): a state without a verified winner, so no ranked Phi
MARK_UNRESOLVED = "unverified"
#: what the cost table's 'ours' numbers are (printed under it)
COST_TABLE_NOTE = [
    "Every number in 'ours' is the pooled score (score.json) of the strategy's final feasible design,",
    "by the scoring rule above: the run's own scored solutions and every other cell's final solutions",
    "of the task, re-solved at the design, the winner per state chosen by the rule. 'NeuralFoil' is",
    "the rule's reference stage (the same starts solved under NeuralFoil itself: what the table ranks",
    "by); 'task surrogate' is its Phi under the Chebyshev fit the strategies searched with (the paper's",
    "quantity); 'gap' is NeuralFoil's / the surrogate's - 1. With several seeds a cell is the median",
    "[min–max] over the seeds with a feasible final design (n seeds). The Runs table puts the run's own",
    "score, the standalone value (`codesign evaluate`), the cold-only value and the search's own best",
    "beside it; see NOTES.md.", ""]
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
        k = int(bench.get("invocations") or 1)
        # bench.json is written when an invocation ends, so a resumed bench's span is that of its
        # last invocation; the earlier ones are in bench.log (and the runs' own dates, below)
        lines.append(f"Bench{'' if k <= 1 else f' (the last of {k} recorded invocations; bench.log has them all)'}: "
                     f"started {bench.get('started', 'n/a')}, finished {bench.get('finished', 'n/a')}.")
    lines.append("Runs finished: " + (f"{dates[0]} to {dates[-1]}" if dates else "n/a") +
                 f"; report made {time.strftime('%Y-%m-%d %H:%M:%S UTC', time.gmtime())}.")
    return lines



def _unverified_note(rs: list[dict[str, Any]]) -> str:
    """' (unverified: state 3, local error 0.2 at t = 0.040 s)', or per seed ' (unverified: seed 2:
    state 3, ...; seed 0: ...)': the runs of a ranked cell whose stage under NeuralFoil has a state
    without a verified winner (`rundata.unverified`), each with its first reason (and how many more
    states); such a run has no ranked Phi and is counted under the rank table."""
    bad = [(r, unverified(r)) for r in rs]
    bad = [(r, why) for r, why in bad if why]
    if not bad:
        return ""

    def one(why: list[str]) -> str:
        return why[0].replace(": ", ", ", 1) + (f" (+{len(why) - 1} more states)" if len(why) > 1 else "")

    if len(rs) == 1:
        return f" ({MARK_UNRESOLVED}: {one(bad[0][1])})"
    return f" ({MARK_UNRESOLVED}: " + "; ".join(f"seed {r['seed']}: {one(why)}" for r, why in bad) + ")"


def _gap_cell(rs: list[dict[str, Any]], gaps: pd.DataFrame) -> str:
    """The median [min–max] relative gap (Phi under NeuralFoil / under the task surrogate - 1),
    and how many seeds' gap exceeds the task's [verify] reference_change_max ('(> 2 %: 1 of 3)')."""
    key = (rs[0]["task"], rs[0]["strategy"]) if rs else None
    if key is None or key not in gaps.index:
        return "n/a"
    st = gaps.loc[key]
    med = f"{100 * st['median']:+.1f} %"
    cell = med if int(st["n"]) == 1 else f"{med} [{100 * st['min']:+.1f} to {100 * st['max']:+.1f}]"
    have = [r for r in rs if final_phi(r) is not None and final_phi_reference(r) is not None]
    over = sum(reference_marked(r) for r in have)
    limit = reference_threshold(rs[0]["task"])
    if over and limit is not None:
        cell += f" (> {limit:.0%}" + (f": {over} of {len(have)})" if len(have) > 1 else ")")
    return cell


def _seed_range(stats: pd.Series) -> str:
    """'m' for one seed, else 'median [min–max] (n seeds)' of a `seed_stats` row."""
    n = int(stats["n"])
    if n == 1:
        return fmt(stats["median"])
    return f"{fmt(stats['median'])} [{fmt(stats['min'])}–{fmt(stats['max'])}] ({n} seeds)"


def _banded(stats: pd.Series, band: pd.Series | None) -> str:
    """'m [low–high] (rank k)' for one seed, 'm [low–high] (rank k; n seeds min–max)' for more:
    the median over seeds, the band (`codesign.resolution`: its best seed's low to its worst
    seed's high) and the rank with ties of the task's rank table (`rundata.rank_tables`)."""
    n = int(stats["n"])
    seeds = "" if n == 1 else f"; {n} seeds {fmt(stats['min'])}–{fmt(stats['max'])}"
    if band is None:
        return _seed_range(stats)
    return f"{fmt(stats['median'])} [{fmt(band['low'])}–{fmt(band['high'])}] (rank {int(band['rank'])}{seeds})"


def _cost_cell(rs: list[dict[str, Any]], stats: pd.DataFrame, value: Any = final_phi,
               ranks: dict[str, pd.DataFrame] | None = None, reference: bool = False) -> str:
    """An 'ours' cell of one (task, strategy): the seed statistics of a pooled final Phi
    (`seed_stats` of the column `value` reads), with its band and rank when `ranks` has them;
    in the ranked column (`reference`) its one verdict (issue #37, item 5): the runs with an
    unverified state named with their reason (`_unverified_note`), the other flags being the
    Verification section's and the gap column's; counting the seeds without a feasible design
    or incomplete."""
    if not rs:
        return "not run"
    done = [r for r in rs if r["status"] == "complete"]
    if not done:
        return "incomplete"
    counted = [r for r in done if final_phi(r) is not None or (reference and unverified(r))]
    key = (rs[0]["task"], rs[0]["strategy"])
    table = (ranks or {}).get(key[0])
    band = table.loc[key[1]] if table is not None and key[1] in table.index else None
    cell = _banded(stats.loc[key], band) if key in stats.index else ""
    if reference:
        cell = (cell + _unverified_note(counted)).strip()
    cell = cell or "n/a"
    if len(done) > len(counted):
        cell += f" ({len(done) - len(counted)} without feasible design)" if counted else " (no feasible design)"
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
             f"- budget per run: {fmt(b, 0)} CPU s; " + (f"seeds {bench['seeds']} (stochastic strategies; "
             "deterministic ones the first only)" if bench.get("seeds") else f"seed {bench.get('seed', 'n/a')}")
             + f"; jobs {bench.get('jobs', 'n/a')}" + (f"; `{bench['command']}`" if bench.get("command") else ""),
             f"- whole bench: {fmt(bench.get('wall_s'), 0)} s wall, {fmt(bench.get('cpu_s'), 0)} CPU s "
             f"(all cells, setup included); started {bench.get('started', 'n/a')}, finished {bench.get('finished', 'n/a')}"
             + ("" if int(bench.get("invocations") or 1) <= 1 else
                f"; over its {bench['invocations']} recorded invocations (killed or stopped, and resumed): "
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


def _score_csv(r: dict[str, Any]) -> dict[str, Any]:
    """The score columns of results.csv: the standalone gap (fraction) and the winning sources."""
    gap = standalone_gap(r)
    return {"standalone_gap": "" if gap is None else f"{gap:.6f}", "sources": ",".join(winning_sources(r)),
            "reference_marked": reference_marked(r) if final_phi(r) is not None else ""}


def _write_results_csv(out: Path, runs: list[dict[str, Any]], paper: dict[str, dict[str, float]]) -> None:
    """results.csv: one row per run."""
    with open(out / "results.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, RESULT_COLUMNS, extrasaction="ignore")
        w.writeheader()
        for r in runs:
            w.writerow({**r, "cpu_ratio": "" if r["cpu_ratio"] is None else f"{r['cpu_ratio']:.4f}",
                        "paper_phi": paper.get(r["task"], {}).get(r["strategy"]), **_score_csv(r),
                        "objective": ranked_objective(r), **dict(zip(("band_low", "band_high"), ranked_band(r))),
                        **_verify_csv(r), **dict(zip(("peak_rss_process_mb", "peak_rss_children_mb"), peak_rss(r)))})


def _write_evaluations_csv(out: Path, runs: list[dict[str, Any]]) -> None:
    """evaluations.csv: every trace row of every run, with the run's status."""
    with open(out / "evaluations.csv", "w", newline="") as fh:
        rows = [{**row, "run_status": r["status"]} for r in runs for row in r["trace"]]
        cols = list(dict.fromkeys(k for row in rows for k in row))
        w = csv.DictWriter(fh, cols, restval="")
        w.writeheader()
        w.writerows(rows)


# ------------------------------------------------------------------ results.md, section by section
def _command(out: Path) -> str:
    """The command that writes every file of the report."""
    return f"codesign report --out {out.as_posix()}"


def _header_lines(out: Path, runs: list[dict[str, Any]], bench: dict[str, Any] | None,
                  label: str | None = None) -> list[str]:
    """Title (a quick bench says so first), the command that made the report, the scoring
    rule, budget and machine lines."""
    title = "Results: mean terminal cost Phi over the 4 initial states (lower is better)"
    L = [f"# {label}" if label else f"# {title}", ""] + ([f"{title}.", ""] if label else []) + [
         f"Made by `{_command(out)}` from the saved runs alone (no solve); it also wrote results.csv, "
         "evaluations.csv and the figures listed under Provenance.", ""]
    L += _rule_lines(runs)
    L += [_budget_line(runs) + (f" The bench's budget: {fmt(bench.get('budget_cpu_s'), 0)} CPU s per run."
                                if bench else ""), ""]
    return L + [ln + "  " for ln in _machine_lines(runs, bench)] + [""]


def _rule_of(r: dict[str, Any]) -> tuple[str, Any, Any] | None:
    """(rule text, K homotopy steps, verify_candidates) of a run's pooled score, or None."""
    sc = r.get("score")
    if not isinstance(sc, dict) or not sc.get("rule"):
        return None
    return str(sc["rule"]), sc.get("homotopy_steps"), sc.get("verify_candidates")


def _reference_rule_of(r: dict[str, Any]) -> tuple[str, Any, Any, Any] | None:
    """(rule text, model, reference_solves, screening fit) of a run's reference stage, or None."""
    ref = reference_stage(r)
    if not ref.get("rule"):
        return None
    screen = ref.get("screen") or {}
    fit = (f"{' x '.join(map(str, screen.get('degree', [])))} over +-{screen.get('alpha_deg'):g} deg"
           if screen else "n/a")
    return str(ref["rule"]), ref.get("model"), ref.get("reference_solves"), fit


def _reference_rule_lines(runs: list[dict[str, Any]]) -> list[str]:
    """The reference stage (score.json's score.reference), and how many runs were scored with it."""
    scored = [r for r in runs if r.get("score")]
    rules: dict[tuple[str, Any, Any, Any], list[str]] = {}
    for r in scored:
        rule = _reference_rule_of(r)
        if rule is not None:
            rules.setdefault(rule, []).append(_run_name(r))
    L = []
    for (text, model, n, fit), names in rules.items():
        count = "" if len(names) == len(scored) else f" ({len(names)} of {len(scored)} scored runs)"
        L.append(f"**Reference stage**{count}: {text}. Model {model}, reference_solves = {n}, screening fit {fit}.")
    missing = len(scored) - sum(map(len, rules.values()))
    if missing:
        L.append(f"**{missing} of {len(scored)} scored runs have no reference stage yet** (their score.json predates "
                 "it; marked in the table).")
    return [part for ln in L for part in ("", ln)]


def _refined_rule_lines(runs: list[dict[str, Any]]) -> list[str]:
    """The rule's refined candidates (README "Scoring rule" 5), read from score.json
    (`rundata.refined_tried`: its rule text predates them); loud when only some runs tried them."""
    scored = [r for r in runs if score_states(r.get("score"))]
    tried = [r for r in scored if refined_tried(r)]
    if not tried:
        return []
    count = "" if len(tried) == len(scored) else f" ({len(tried)} of {len(scored)} scored runs; the others without)"
    return ["", f"**Refined candidates**{count}: each state's winner is also continued on the 2x mesh (warm, the "
            "refinement check's own solve) and brought back to the task mesh; a new local solution joins the "
            "candidates as `refined` and the rule picks again (`[score] refined_candidates`; the Verification "
            "section counts the states that gained one)."]


def _rule_lines(runs: list[dict[str, Any]]) -> list[str]:
    """The scoring rule (from score.json), K and verify_candidates; loud when runs differ."""
    rules: dict[tuple[str, Any, Any], list[str]] = {}
    for r in runs:
        rule = _rule_of(r)
        if rule is not None:
            rules.setdefault(rule, []).append(_run_name(r))
    if not rules:
        return ["Scoring rule: n/a (no run has a pooled score with a final design).", ""]
    L = []
    for (text, k, cands), names in rules.items():
        where = "" if len(rules) == 1 else f" ({', '.join(names)})"
        L.append(f"**Scoring rule**{where}: {text}. K = {k} homotopy steps, verify_candidates = {cands}.")
    if len(rules) > 1:
        L.append("**The runs were scored by different rules: their costs are not comparable.**")
    L += _refined_rule_lines(runs) + _reference_rule_lines(runs)
    return L + ["", "Every strategy's final design is scored by this same rule (`codesign rescore`, score.json), "
                "whatever the strategy did during its search.", ""]


def _paper_header(task: str, notes: list[str]) -> str:
    """The '(paper)' column header of a task, with its footnote marker if it has a note."""
    head = f"{task.capitalize()} (paper)"
    if task in PAPER_NOTES:
        notes.append(PAPER_NOTES[task])
        head += f" [{len(notes)}]"
    return head


def _cost_table_lines(out: Path, runs: list[dict[str, Any]], paper: dict[str, dict[str, float]]) -> list[str]:
    """The main table: Method x task, ours (seed statistics of the pooled Phi under NeuralFoil,
    then under the task surrogate, and the gap between them) beside the paper's, with its
    footnotes. A run scored without the reference stage has no NeuralFoil number ("n/a")."""
    frame = runs_frame(runs)
    stats, ref, gaps = seed_stats(frame), seed_stats(frame, "phi_reference"), seed_stats(frame, "reference_gap")
    ranks = rank_tables(frame)
    cost_tasks = TASKS + [t for t in tasks_in(runs) if t not in TASKS]
    notes: list[str] = []
    with_paper = any(paper.values())  # no paper columns beside a quick smoke bench
    heads = [f"{t.capitalize()} (ours: NeuralFoil) | {t.capitalize()} (ours: task surrogate) | gap"
             + (f" | {_paper_header(t, notes)}" if with_paper else "") for t in cost_tasks]
    L = ["| Method | " + " | ".join(heads) + " |",
         "| --- |" + (" ---: | ---: | ---: | ---: |" if with_paper else " ---: | ---: | ---: |") * len(cost_tasks)]
    marks: set[str] = set()
    for s in strategies_in(runs):
        cells = []
        for t in cost_tasks:
            rs = [r for r in runs if r["task"] == t and r["strategy"] == s]
            cell = _cost_cell(rs, ref, final_phi_reference, ranks=ranks, reference=True)
            marks |= {m for m in (MARK_UNRESOLVED,) if m in cell}
            gap = _gap_cell(rs, gaps)
            marks |= {MARK_GAP} if "(>" in gap else set()
            cells += [cell, _cost_cell(rs, stats), gap]
            cells += [fmt(paper.get(t, {}).get(s))] if with_paper else []
        L.append(f"| {s} | " + " | ".join(cells) + " |")
    L.append("")
    gap = "[paper_gap.md](paper_gap.md)" if (out / "paper_gap.md").is_file() else "paper_gap.md"
    L += [f"[{i}] {n.replace('paper_gap.md', gap)}." for i, n in enumerate(notes, 1)]
    return L + ([""] if notes else []) + _marker_lines(marks, runs) + _band_note(runs) + _rank_lines(ranks, runs) + \
        _ranking_lines(runs)


def _band_note(runs: list[dict[str, Any]]) -> list[str]:
    """What the brackets and ranks of the NeuralFoil column mean, with each task's epsilon."""
    eps = ", ".join(f"{t} {band_epsilon(t):.2g}" for t in tasks_in(runs))
    return [f"'m [low–high] (rank k)' under NeuralFoil: the median Phi over seeds, its band and its rank with ties "
            "(`codesign.resolution`). A state's band is the range of the terminal costs of its converged candidates "
            f"whose OCP objective is within epsilon of the winner's (`[score] band_objective_rtol`: {eps}; "
            "reports/band_epsilon.md); a run's band is the mean of its states' lows and highs; a strategy's band "
            "runs from its best seed's low to its worst seed's high. The seeds' range of Phi follows the rank.", ""]


def _unranked_line(task: str, runs: list[dict[str, Any]]) -> str:
    """'Unverified (listed in the table, not ranked): 2 of 23 cells: cmaes/seed2 (state 3, local
    error ...); ...' for one task's runs with a final feasible design (`rundata.unverified`)."""
    have = [r for r in runs if r["task"] == task and r["status"] == "complete" and r.get("feasible")]
    bad = [(r, unverified(r)) for r in have]
    bad = [(r, why) for r, why in bad if why]
    head = f"Unverified on {task} (listed in the table above, not ranked): {len(bad)} of {len(have)} cells"
    if not bad:
        return head + "."
    return head + ": " + "; ".join(f"{r['strategy']}/seed{r['seed']} ({'; '.join(why)})" for r, why in bad) + "."


def _rank_lines(ranks: dict[str, pd.DataFrame], runs: list[dict[str, Any]] | None = None) -> list[str]:
    """Per task, the rank table with ties (`rundata.rank_tables`), then in plain words which
    differences are resolved and which are not, and the cells left unranked as unverified."""
    runs = runs or []
    tasks = list(ranks) + [t for t in tasks_in(runs) if t not in ranks and any(unverified(r) for r in runs
                                                                                   if r["task"] == t)]
    if not tasks:
        return []
    L = ["### Ranks with ties (Phi under NeuralFoil)", "",
         "Strategy A is ranked above B only when A's worst seed's band high is below B's best seed's band low; "
         "otherwise they tie. A strategy's rank is 1 + the number of strategies ranked above it, so tied "
         "strategies share a rank.", ""]
    for t in tasks:
        if t not in ranks:
            L += [f"**{t}**", "", "No strategy has a verified Phi under NeuralFoil.", "", _unranked_line(t, runs), ""]
            continue
        table = ranks[t]
        L += [f"**{t}**", "", "| rank | strategy | band over seeds | ranked above | ties with |",
              "| ---: | --- | ---: | --- | --- |"]
        for s, row in table.iterrows():
            L.append(f"| {int(row['rank'])} | {s} | [{fmt(row['low'])}–{fmt(row['high'])}] | "
                     f"{', '.join(row['above']) or '—'} | {', '.join(row['tied']) or '—'} |")
        resolved, tied = resolved_pairs(table)
        L += ["", f"Resolved on {t} ({len(resolved)} of {len(resolved) + len(tied)} pairs): "
              + ("; ".join(f"{a} ahead of {b}" for a, b in resolved) if resolved else "none")
              + ". Not resolved: " + ("; ".join(f"{a} and {b}" for a, b in tied) if tied else "none") + ".", ""]
        if runs:
            L += [_unranked_line(t, runs), ""]
    return L


def _below(a: Any, b: Any) -> bool:
    """`a` beats `b` as the table shows them (`fmt`'s two decimals): a difference the reader
    cannot see is no gain (landing sequential reports NACA 4412, whose pooled Phi differs from
    Fixed's by 6e-10 through the pool's rounding)."""
    shown = fmt(a), fmt(b)
    return "n/a" not in shown and float(shown[0]) < float(shown[1])


def _ranking_lines(runs: list[dict[str, Any]]) -> list[str]:
    """Per task, the strategies ranked by the median pooled Phi under NeuralFoil, with their
    rank under the task surrogate and the improvement over Fixed under each, and one sentence:
    which gains over Fixed survive NeuralFoil."""
    frame = runs_frame(runs)
    ref, task = seed_stats(frame, "phi_reference"), seed_stats(frame, "phi")
    if ref.empty:
        return []
    L = ["### Ranked by Phi under NeuralFoil", "",
         "Rank by the median over seeds (lower is better); the rank the task surrogate's Phi would give "
         "beside it, and each strategy's improvement over Fixed under both models.", ""]
    for t in tasks_in(runs):
        if t not in ref.index.get_level_values(0):
            continue
        r_t, s_t = ref.loc[t]["median"].sort_values(), task.loc[t]["median"].sort_values()
        task_rank = {k: i + 1 for i, k in enumerate(s_t.index)}
        fixed_r, fixed_s = r_t.get("fixed"), s_t.get("fixed")
        L += [f"**{t}**", "", "| rank | strategy | Phi under NeuralFoil | Phi under the task surrogate | rank under "
              "the task surrogate | over Fixed (NeuralFoil) | over Fixed (task surrogate) |",
              "| ---: | --- | ---: | ---: | ---: | ---: | ---: |"]
        kept, lost = [], []
        n_ref, n_task = ref.loc[t]["n"], task.loc[t]["n"]
        for i, (s, v) in enumerate(r_t.items(), 1):
            sv = s_t.get(s)
            imp = lambda a, f: "n/a" if a is None or f is None or not np.isfinite(a) else f"{100 * (1 - a / f):+.1f} %"  # noqa: E731
            # a median over fewer seeds than the task surrogate's says so (a re-score under way)
            part = (f" ({int(n_ref[s])} of {int(n_task[s])} seeds)" if s in n_task.index and n_ref[s] < n_task[s]
                    else "")
            L.append(f"| {i} | {s} | {fmt(v)}{part} | {fmt(sv)} | {task_rank.get(s, 'n/a')} | {imp(v, fixed_r)} | "
                     f"{imp(sv, fixed_s)} |")
            if s != "fixed" and _below(sv, fixed_s):
                (kept if _below(v, fixed_r) else lost).append(s)
        L += ["", f"Of the strategies that beat Fixed under the task surrogate, under NeuralFoil "
              + (f"{', '.join(kept)} still do" if kept else "none still does")
              + (f"; {', '.join(lost)} no longer do{'es' if len(lost) == 1 else ''}." if lost else ".")
              + " (Medians; the seed ranges are in the table above.)", ""]
    return L


def _marker_lines(marks: set[str], runs: list[dict[str, Any]]) -> list[str]:
    """What the ranked cells' verdict and the gap column's mark mean (only those the table uses),
    and how many runs' scores predate issue #37's refinement to tolerance."""
    scored = [r for r in runs if r.get("status") == "complete" and r.get("feasible") and ranked_stage(r)]
    older = [r for r in scored if not refined_to_tolerance(r)]
    if not older:
        L = ["Every ranked number is a verified solution of the continuous problem under NeuralFoil: each state's "
             "winner was refined to tolerance and passed its audit (local error, open-loop replay, the continued 2x "
             "refinement, all with NeuralFoil as the wing; README \"Scoring rule\")."]
    else:
        L = [f"{len(older)} of {len(scored)} runs were scored before issue #37's rule (their `score.json` says which "
             "rule): their winners were audited on the task mesh but never refined to tolerance, and a state whose "
             "audit failed now leaves the run unranked. A ranked number of such a run passed that audit (local "
             "error, open-loop replay, the 2x check, with NeuralFoil as the wing) on the task mesh; `codesign "
             "rescore` scores them by the current rule."]
    L[-1] += (" The audit of the same designs under the task surrogate (its fit along the path among the checks) "
              "is in the Verification section.")
    if MARK_UNRESOLVED in marks:
        L.append(f"'({MARK_UNRESOLVED}: state k, ...)': a state of that run has no candidate that passed its audit "
                 "after refinement (the reason is its lowest-objective candidate's): the run has no ranked Phi, is "
                 "not in the rank table, and is counted under it.")
    if MARK_GAP in marks:
        L.append("'(> x %)' in the gap column: the run's Phi under NeuralFoil and under the task surrogate differ by "
                 "more than the task's [verify] reference_change_max: the surrogate's number is not a property of "
                 "the design at that resolution.")
    return [ln + "  " for ln in L] + [""] + COST_TABLE_NOTE


def _sources_cell(r: dict[str, Any]) -> str:
    """The winning source of every state, compact ("run,run,pool:nested/seed0,run"), or n/a."""
    return ",".join(winning_sources(r)) or "n/a"


def _run_cells(r: dict[str, Any]) -> list[str]:
    """The Runs table's cells of one run before its verification cells."""
    fr = r.get("final_record") or {}
    costs = ", ".join(fmt(c) for c in fr.get("costs") or []) or "n/a"
    note = " (no final design)" if r["status"] == "complete" and not fr else ""
    gap = to_float(r.get("reference_gap"))
    ref = reference_stage(r)
    ref_cell = fmt(r.get("phi_reference")) + ("" if not ref else "" if ref.get("verified") else " (not all verified)")
    return [r["task"], r["strategy"], str(r["seed"]), f"{r['status']}{note}", ref_cell,
            fmt(ranked_objective(r)), fmt(r.get("phi")),
            "n/a" if gap is None else f"{100 * gap:+.1f} %" + (" (marked)" if reference_marked(r) else ""),
            fmt(r.get("phi_run")), fmt(r.get("phi_standalone")), fmt(r.get("phi_cold")), fmt(r.get("phi_own")),
            fmt(r["search_best_phi"]), str(r.get("feasible") if r.get("feasible") is not None else "n/a"), costs,
            str(r.get("n_evaluations", "n/a")), fmt(r.get("cpu_used_s"), 1), str(r.get("stop_reason", "n/a"))]


def _runs_lines(runs: list[dict[str, Any]]) -> list[str]:
    """One row per run (every seed): the pooled Phi and the values beside it, the search,
    its verification and the winning sources."""
    L = ["## Runs", "", "| task | strategy | seed | status | Phi under NeuralFoil (pooled) | "
         "mean OCP objective (pooled, ranked model) | Phi (pooled) | gap | "
         "run's own score | standalone | "
         "cold only | own start | search best | feasible | per-state costs | evaluations | CPU s | stop | "
         "verified | local error max | Phi change (2x mesh) | max abs replay change | surrogate | winning sources |",
         "| --- | --- | ---: | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | --- | --- | ---: | ---: | --- "
         "| --- | ---: | ---: | ---: | --- | --- |"]
    L += ["| " + " | ".join(_run_cells(r) + _verify_row_cells(r) + [_sources_cell(r)]) + " |" for r in runs]
    return L + ["", "Phi under NeuralFoil (pooled): score.json's phi_reference, the reference stage's Phi (what the "
                "cost table ranks by; '(not all verified)' when a state's NeuralFoil winner failed its audit). Mean "
                "OCP objective: the same winners' mean over the states of the OCP objective (terminal plus running "
                "cost, what the planner minimises and the simultaneous strategy's own objective; under NeuralFoil "
                "when the run was scored so, else under the task surrogate). Phi "
                "(pooled): score.json's Phi under the task surrogate. Gap: the first over the second, - 1 ('(marked)' "
                "beyond the task's [verify] reference_change_max). Run's own score: the run's "
                "result.json (its own starts only). Standalone: cold starts + design homotopy, what `codesign "
                "evaluate --design best_design.json` gives. Cold only: the cold starts alone. Own start: the "
                "strategy's own trajectories. Search best: the search's own best-so-far (trace.csv), often "
                "warm-started. Verification columns: the pooled winners audited by `codesign verify` (see "
                "Verification below); local error is scaled, refinement and replay changes are relative. Winning "
                "sources: per state, whose trajectory won ('run': the run's own scored solution; "
                "'pool:<strategy>/seed<k>': another cell's final solution re-solved at this design)."]


def _gap_reason(r: dict[str, Any]) -> str:
    """Why a run's pooled Phi differs from its standalone value: the states whose winner
    is not a cold or homotopy start (with the run's own source behind a 'run' winner)."""
    pooled, own = winning_sources(r), run_winning_sources(r)
    standalone = {"glide", "continuation", "homotopy"}
    odd = []
    for i, src in enumerate(pooled):
        behind = own[i] if src == "run" and i < len(own) else None
        if src != "run" or behind not in standalone:
            odd.append(f"state {i + 1}: {src}" + (f" ({behind})" if behind else ""))
    if not odd:
        return ("every state's winner is a cold or homotopy start: the gap comes from the audit (a "
                "lower-objective standalone candidate failed verification) or the objective ranking")
    return "won by other trajectories with a lower verified objective: " + "; ".join(odd)


def _agreement_lines(runs: list[dict[str, Any]]) -> list[str]:
    """Which rows' standalone value (`codesign evaluate`) is more than `AGREEMENT_TOL` from Phi, and why."""
    rows = [(r, standalone_gap(r)) for r in runs if final_phi(r) is not None]
    off = [(r, g) for r, g in rows if g is not None and abs(g) > AGREEMENT_TOL]
    missing = [_run_name(r) for r, g in rows if g is None]
    tol = f"{100 * AGREEMENT_TOL:g} %"
    L = ["## Agreement with `codesign evaluate`", "",
         f"Check: |standalone / Phi - 1| <= {tol} for every row with a feasible final design (standalone = cold "
         "starts + design homotopy, what `codesign evaluate --design best_design.json` gives; Phi = the pooled "
         "score)."]
    if not rows:
        return L + ["", "No row has a feasible final design.", ""]
    L.append(f"{len(rows) - len(off) - len(missing)} of {len(rows)} rows are within {tol}." if off or missing
             else f"All {len(rows)} rows are within {tol}.")
    L += [""] + [f"- **{_run_name(r)}**: standalone {fmt(r.get('phi_standalone'))} vs Phi {fmt(r.get('phi'))} "
                 f"({_pct(g)}); {_gap_reason(r)}." for r, g in off]
    if missing:
        L.append(f"- no standalone value: {', '.join(missing)}")
    return L + [""]


def _determinism_lines(out: Path, runs: list[dict[str, Any]]) -> list[str]:
    """One line: which of the strategies run here are deterministic, and the determinism check if there is one."""
    present = set(strategies_in(runs))
    det = [s for s in DETERMINISTIC if s in present]
    names = (", ".join(det[:-1]) + f" and {det[-1]}" if len(det) > 1 else "".join(det)).capitalize()
    check = out / "determinism.md"
    link = f" The check that repeated runs agree: [{check.name}]({check.name})." if check.is_file() else ""
    what = (f"{names} {'are' if len(det) > 1 else 'is'} deterministic (the seed is unused): each runs once, seed 0; "
            "the others run several seeds (the stochastic ones; the nested family from a seeded start, NACA 4412 "
            "perturbed by 1e-3 of the search spread, seed 0 NACA 4412 itself)." if det else "Every strategy here "
            "runs several seeds.")
    return ["## Determinism", "", what + link, ""]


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
            f"|Phi change| under mesh refinement <= {th('refinement_change_max', True)}; surrogate against "
            f"NeuralFoil along the path: CL RMS <= {th('cl_rms_max')}, CD relative RMS <= {th('cd_rel_rms_max')}, "
            f"CM RMS <= {th('cm_rms_max')}; integrator rtol {th('rtol')}, atol {th('atol')}")


def mesh_text(m: dict[str, Any]) -> str:
    """The collocation mesh of one audit (VerifyReport.mesh) and its refinement, in words; keys
    missing from an older audit read 'n/a' (an audit without 'transcription' is Hermite-Simpson's)."""
    n, seg, fine = m.get("horizon"), m.get("segments"), m.get("refined_segments")
    start = m.get("start_steps") or []
    graded = (f", graded start: the first {len(start)} steps {', '.join(f'{r:g}' for r in start)} of a regular one"
              if start else "")
    radau = m.get("transcription") == "radau"
    scheme = f"Radau degree {m.get('degree', 'n/a')}" if radau else "Hermite-Simpson"
    if radau and m.get("refined_degree") != m.get("degree"):  # the p-refinement (`refinement="degree"`)
        refined = f"refined to degree {m.get('refined_degree', 'n/a')} on the same intervals"
    else:  # the rule: 2x the segments per step, the same scheme
        total = f" ({n * fine} intervals)" if isinstance(n, int) and isinstance(fine, int) else ""
        refined = f"refined to {fine if fine is not None else 'n/a'} segments per step{total}"
    return (f"{n if n is not None else 'n/a'} free steps x {seg if seg is not None else 'n/a'} {scheme} "
            f"segments = {m.get('intervals', 'n/a')} intervals{graded}, h in [{m.get('h_min', 'n/a')}, "
            f"{m.get('h_max', 'n/a')}] s; {refined}")


def _verify_paragraph(out: Path, audited: list[dict[str, Any]]) -> list[str]:
    """Thresholds (from the first audited run), scaling, mesh per task, the command for a row."""
    first = audited[0]
    v = first["verify"]
    other = [_run_name(r) for r in audited if r["verify"].get("thresholds") != v.get("thresholds")]
    meshes: dict[str, list[str]] = {}
    for r in audited:
        text = mesh_text(r["verify"].get("mesh") or {})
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
        L += [f"Not verified (final design but no audit in score.json): {', '.join(missing)}.", ""]
    if not audited:
        return L + ["No run carries an audit of its final design.", ""]
    return L + _resolution_summary(runs) + _verify_paragraph(out, audited)


def _resolution_summary(runs: list[dict[str, Any]]) -> list[str]:
    """One paragraph of counts (`rundata.resolution_counts`): rows passing verify, rows whose
    refinement check held, states that gained a candidate from the 2x mesh and won with it."""
    limits = [verify_threshold(t, "refinement_change_max") for t in tasks_in(runs)]
    limit = min([x for x in limits if x is not None], default=0.01)
    c = resolution_counts(runs, limit)
    return [f"{c['passed']} of {c['rows']} rows pass `codesign verify`; the refinement check held (every state's "
            f"2x solve converged, |Phi change| <= {limit:.0%}) in {c['refinement_held']} of the {c['rows']}. "
            f"{c['refined_added']} of {c['states']} states gained a candidate from the 2x mesh (the scoring rule's "
            f"refined candidates), {c['refined_won']} of them as the winner." + _failed_by_check(c) +
            (f" Under NeuralFoil (the Phi the table ranks by), every state's winner passed its own audit (local "
             f"error, replay, NeuralFoil as the wing) in {c['reference_verified']} of the {c['reference_rows']} rows "
             "with a reference stage." if c["reference_rows"] else ""), ""]


def _failed_by_check(c: dict[str, Any]) -> str:
    """' Rows failing each check: surrogate 20, local_error 3.' of `rundata.resolution_counts`."""
    by = c["failed_by_check"]
    return (" Rows failing each check: " + ", ".join(f"{k} {n}" for k, n in by.items()) + ".") if by else ""


# ------------------------------------------------------------------ anytime view
ANYTIME_RULE = (
    "These use the search's own best-so-far feasible Phi (trace.csv's best_phi), not the pooled score. "
    "Targets: {levels} below Fixed's pooled Phi on the task. Time to a target: the first CPU s at which "
    "best_phi <= target; the median over the seeds that reach it, 'not reached' when fewer than half the "
    "seeds reach it; (k/n): seeds that reached it of the strategy's complete runs. Best so far at {fracs} of "
    "each run's budget: the median over seeds ('none' when the median seed had no feasible design yet). "
    "Figures: anytime_<task>.png.")


def _reach_cell(row: pd.Series) -> str:
    """'123.4 s (2/3)' or 'not reached (1/3)' of a `time_to_target` row."""
    return f"{_cpu_cell(row['cpu_s'])} ({int(row['reached'])}/{int(row['n'])})"


def _best_cell(value: Any) -> str:
    """A median best-so-far Phi, 'none' when it is +inf (no feasible design yet)."""
    v = float(value)
    return "none" if np.isinf(v) else fmt(v)


def _anytime_table(task: str, strategies: list[str], reach: pd.DataFrame, best: pd.DataFrame,
                   targets: dict[float, float]) -> list[str]:
    """One task's anytime table: time to each target and best so far at each budget fraction."""
    heads = [f"-{100 * lv:g} % ({fmt(t)})" for lv, t in targets.items()] + \
        [f"best at {100 * f:g} %" for f in BUDGET_FRACTIONS]
    L = ["| strategy | " + " | ".join(heads) + " |", "| --- |" + " ---: |" * len(heads)]
    for s in strategies:
        cells = [_reach_cell(reach.loc[(task, s, lv)]) if (task, s, lv) in reach.index else "n/a"
                 for lv in targets]
        cells += [_best_cell(best.loc[(task, s, f), "best_phi"]) if (task, s, f) in best.index else "n/a"
                  for f in BUDGET_FRACTIONS]
        L.append(f"| {s} | " + " | ".join(cells) + " |")
    return L + [""]


def _anytime_lines(runs: list[dict[str, Any]]) -> list[str]:
    """Per task: CPU s to reach 5/10/20 % below Fixed's pooled Phi, and the best so far at
    25/50/100 % of the budget, over seeds (from trace.csv)."""
    levels = ", ".join(f"{100 * lv:g} %" for lv in TARGET_LEVELS)
    fracs = ", ".join(f"{100 * f:g} %" for f in BUDGET_FRACTIONS)
    L = ["## Anytime view", "", ANYTIME_RULE.format(levels=levels, fracs=fracs), ""]
    targets = fixed_targets(runs_frame(runs))
    reach, best = time_to_target(runs, targets), best_at_fractions(runs)
    for t in tasks_in(runs):
        strategies = [s for s in strategies_in(runs) if any(r["task"] == t and r["strategy"] == s for r in runs)]
        if t not in targets:
            L += [f"### {t}", "", "No Fixed run with a feasible final design: no targets.", ""]
            continue
        fixed = targets[t][TARGET_LEVELS[0]] / (1.0 - TARGET_LEVELS[0])
        L += [f"### {t} (Fixed's pooled Phi {fmt(fixed)})", ""]
        L += _anytime_table(t, strategies, reach, best, targets[t])
    return L


def _head_to_head_lines(runs: list[dict[str, Any]]) -> list[str]:
    """Per `HEAD_TO_HEAD` pair present: each run's final best-so-far Phi (or mean OCP objective)
    and the CPU s at which the other strategy reaches it (issue #13: nested-sqp against
    nested-Adam; issue #24: simultaneous against nested, on the mean OCP objective)."""
    L = []
    for chal, ref, value, target in HEAD_TO_HEAD:
        frame = head_to_head(runs, chal, ref, value)
        if frame.empty:
            continue
        what = "Phi" if value == "phi" else "mean OCP objective"
        L += [f"## {chal} against {ref}: CPU s to the same {what}", "",
              f"From the two runs' traces (each run's own best-so-far feasible {what} under the task surrogate, "
              f"not the pooled score). Target: {chal} reaches {ref}'s final {what} in at most "
              f"{'a third' if abs(target - 1 / 3) < 1e-12 else 'a fifth' if abs(target - 0.2) < 1e-12 else f'{target:g} x'} "
              f"of the CPU s {ref} took to reach it. 'not reached': never within the run's budget.", "",
              f"| task | seed | {ref}'s final {what} (reached at) | {chal}'s final {what} (reached at) | "
              f"{chal} reaches {ref}'s final at | {chal}'s time / {ref}'s (target <= {target:.2f}) | "
              f"{ref} reaches {chal}'s final at |", "| --- | ---: | ---: | ---: | ---: | ---: | ---: |"]
        for _, r in frame.iterrows():
            ratio = r["chal_to_ref"] / r["ref_cpu"] if r["ref_cpu"] > 0 else float("nan")
            L.append(f"| {r['task']} | {int(r['seed'])} | {fmt(r['ref_final'])} ({_cpu_cell(r['ref_cpu'])}) | "
                     f"{fmt(r['chal_final'])} ({_cpu_cell(r['chal_cpu'])}) | {_cpu_cell(r['chal_to_ref'])} | "
                     f"{fmt(to_float(ratio), 2)} | {_cpu_cell(r['ref_to_chal'])} |")
        L.append("")
    return L


def _cpu_cell(value: Any) -> str:
    """'123.4 s', or 'not reached' for NaN."""
    v = to_float(value)
    return "not reached" if v is None else f"{v:.1f} s"


def _budget_accuracy_lines(runs: list[dict[str, Any]]) -> list[str]:
    """Used/budget CPU s of every run against `RATIO_TARGET`."""
    stopped = [r for r in runs if r["status"] == "complete" and r.get("stop_reason") == "budget"]
    ok = [r for r in stopped if r["cpu_ratio"] is not None and r["cpu_ratio"] <= RATIO_TARGET]
    worst = max((r["cpu_ratio"] for r in stopped if r["cpu_ratio"] is not None), default=None)
    L = ["## Budget accuracy", "",
         f"Target: used/budget <= {RATIO_TARGET:.2f} for runs that stopped on the budget (a started request",
         "is given what is left of the budget as its CPU allowance; no OCP solve starts past it and a solve",
         "in flight stops at its next IPOPT iteration; a request cut so is charged, never told: NOTES.md,",
         "'Every budget holds'). Runs that finished early (fixed; sequential; a search whose own stopping",
         "rule ended it) are listed as 'finished early': a ratio below 1 is expected there.",
         f"{len(ok)} of {len(stopped)} budget-stopped runs are within target"
         + (f"; the largest ratio is {worst:.3f}." if worst is not None else "."),
         _memory_line(runs), "",
         "| task | strategy | seed | budget CPU s | used CPU s | used/budget | overshoot s | stop reason | target "
         "| peak RSS MB (process / children) |",
         "| --- | --- | ---: | ---: | ---: | ---: | ---: | --- | --- | ---: |"]
    for r in runs:
        proc, kids = peak_rss(r)
        L.append(f"| {r['task']} | {r['strategy']} | {r['seed']} | {fmt(r.get('budget_cpu_s'), 0)} | "
                 f"{fmt(r.get('cpu_used_s'), 1)} | {fmt(r['cpu_ratio'], 3)} | {fmt(r.get('overshoot_s'), 1)} | "
                 f"{r.get('stop_reason', 'n/a')} | {_verdict(r)} | {fmt(proc, 0)} / {fmt(kids, 0)} |")
    return L + [""]


def peak_rss(r: dict[str, Any]) -> tuple[float | None, float | None]:
    """(process, children) peak resident memory in MB of a run (result.json's peak_rss_mb, as
    `runner.peak_rss_mb` writes it: the process's own peak so far and its finished children's
    largest), (None, None) when the run did not record it."""
    v = r.get("peak_rss_mb")
    if isinstance(v, dict):
        return to_float(v.get("process")), to_float(v.get("children"))
    return to_float(v), None


def _memory_line(runs: list[dict[str, Any]]) -> str:
    """The spread of the runs' peak resident memory, the flat-memory check across a bench. A
    bench worker runs several cells in one process, so its peak so far is a running maximum:
    memory that grew from cell to cell would show as rising values."""
    procs = [p for p in (peak_rss(r)[0] for r in runs) if p is not None]
    if not procs:
        return "Peak resident memory: not recorded by these runs (older runner)."
    kids = [k for k in (peak_rss(r)[1] for r in runs) if k is not None]
    return (f"Peak resident memory (the run's process, a running maximum over the cells its bench worker ran): "
            f"{min(procs):.0f}-{max(procs):.0f} MB over {len(procs)} of {len(runs)} runs"
            + (f"; its finished child processes (evaluation workers): up to {max(kids):.0f} MB." if kids else "."))


def _improvement(stats: pd.DataFrame, task: str, strategy: str) -> str:
    """The strategy's median Phi below Fixed's on the task, in % of Fixed's ('n/a' without both)."""
    if (task, "fixed") not in stats.index or (task, strategy) not in stats.index:
        return "n/a"
    fixed = float(stats.loc[(task, "fixed"), "median"])
    return _pct((fixed - float(stats.loc[(task, strategy), "median"])) / fixed)


def _generalisation_lines(runs: list[dict[str, Any]]) -> list[str]:
    """Phi of every final design on the design states and on the task's validation states, by the
    same (standalone) rule, and each strategy's improvement over Fixed on both (issue #13)."""
    frame = generalisation_frame(runs)
    if frame.empty:
        return []
    design, valid = seed_stats(frame, "design"), seed_stats(frame, "validation")
    unverified = frame[~frame["verified"]].groupby(["task", "strategy"]).size()
    L = ["## Generalisation: the final designs on states they were not designed for", "",
         "Each task file's `[validation]` states (4 initial states near the design states; the file says how they "
         "were chosen) were never solved by any strategy. Every final design is scored on them by the scoring "
         "rule's standalone candidates (cold starts and the design homotopy from NACA 4412, audited winners: "
         "`codesign validate`, validation.json), and, for a like-for-like comparison, the design-state column is the "
         "same rule on the design states (the Runs table's 'standalone'), not the pooled Phi of the table above. "
         "Improvement: the median's distance below Fixed's, in % of Fixed's; the median [min–max] over seeds where "
         "stochastic. '(k unverified)': seeds with a validation winner that failed its audit.", ""]
    for task in [t for t in tasks_in(runs) if t in set(frame["task"])]:
        L += [f"### {task}", "", "| strategy | Phi, design states | Phi, validation states | improvement over "
              "Fixed, design | improvement over Fixed, validation |", "| --- | ---: | ---: | ---: | ---: |"]
        for s in [s for s in strategies_in(runs) if (task, s) in valid.index or (task, s) in design.index]:
            key = (task, s)
            note = f" ({int(unverified[key])} unverified)" if key in unverified.index else ""
            L.append(f"| {s} | {_seed_range(design.loc[key]) if key in design.index else 'n/a'} | "
                     f"{(_seed_range(valid.loc[key]) if key in valid.index else 'n/a') + note} | "
                     f"{_improvement(design, task, s)} | {_improvement(valid, task, s)} |")
        L.append("")
    return L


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
         "- figures: " + ", ".join(sorted(p.name for p in out.glob("*.png") if p.name.startswith(figures.FIGURES))),
         "- figures showing one design per strategy (airfoil evolution, final airfoils, trajectories) show its "
         "median-Phi seed; convergence shows every seed; anytime shows the median over seeds with a min–max band"]
    scored = sorted({str(r["scored"]) for r in runs if r.get("scored")})
    if scored:
        L.append(f"- pooled scores (score.json) by `codesign rescore`: "
                 f"{sum(bool(r.get('scored')) for r in runs)} runs, scored {scored[0]} to {scored[-1]}")
    L.append(f"- every file of this report (results.md, results.csv, evaluations.csv and the figures) is "
             f"written by `{_command(out)}` from the files above")
    notes = out / "NOTES.md"
    if notes.is_file():
        L += ["", f"See [{notes.name}]({notes.name}) for how our numbers relate to the paper's."]
    return L


def write_tables(out: Path, runs: list[dict[str, Any]], bench: dict[str, Any] | None = None) -> Path:
    """results.csv, evaluations.csv and results.md; returns the path of results.md."""
    out = Path(out)
    label = quick_label(bench)
    paper = {} if label else paper_numbers()  # a smoke run's costs are not set beside the paper's
    _write_results_csv(out, runs, paper)
    _write_evaluations_csv(out, runs)
    L = _header_lines(out, runs, bench, label) + _cost_table_lines(out, runs, paper) + _runs_lines(runs) + [""]
    L += _agreement_lines(runs) + _determinism_lines(out, runs) + _anytime_lines(runs)
    L += _head_to_head_lines(runs) + _generalisation_lines(runs)
    L += _verification_lines(out, runs) + _budget_accuracy_lines(runs) + _constraint_lines(runs)
    if bench:
        L += _bench_lines(bench, runs)
    L += _provenance_lines(out, runs, bench)
    path = out / "results.md"
    path.write_text("\n".join(L) + "\n")
    return path


def make_report(out: str | Path) -> Path:
    """Redraw the tables and every figure from the saved data in `out`; returns results.md.
    Raises FileNotFoundError when there is no run, or (naming the file, `rundata.MissingScoreError`)
    when a complete run has no score.json: run `codesign rescore --out <out>` first."""
    out = Path(out)
    runs = load_runs(out)
    if not runs:
        raise FileNotFoundError(f"no runs under {out / 'runs'}: run `codesign bench` first")
    bench = load_bench(out)
    label = quick_label(bench)
    figures.plot_convergence(out, runs, label=label)
    figures.plot_anytime(out, runs, label=label)
    figures.plot_airfoil_evolution(out, runs, label=label)
    figures.plot_trajectories(out, runs, label=label)
    figures.plot_airfoils(out, runs, label=label)
    return write_tables(out, runs, bench)


def quick_label(bench: dict[str, Any] | None) -> str | None:
    """What a quick bench is, for its title and every figure (None for a real bench)."""
    if not bench or not bench.get("quick"):
        return None
    over = ", ".join(f"{k} = {v}" for k, v in (bench.get("overrides") or {}).items())
    return (f"QUICK SMOKE BENCH ({over}; {fmt(bench.get('budget_cpu_s'), 0)} CPU s per run): a test that the "
            "pipeline runs, not the benchmark; its costs are not comparable with `make bench` or the paper")
