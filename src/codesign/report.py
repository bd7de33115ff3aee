"""The bench's tables, from saved run data alone (never from the evaluator).

Output in ``<out>``: ``results.md`` (the cost table beside the paper's, budget accuracy,
constraints, provenance), ``results.csv`` (one row per run), ``evaluations.csv`` (every
evaluation of every run); `make_report` also redraws every figure (`figures`).
Times are CPU seconds unless said otherwise.
"""

from __future__ import annotations

import csv
import time
from pathlib import Path
from typing import Any

import numpy as np

from . import figures
from .rundata import (TASKS, _final_phi, _float, _fmt, _paper_numbers, _strategies,
                      _tasks, load_bench, load_runs)

#: used/budget a run stopped by the budget may reach (the overshoot is one started request).
RATIO_TARGET = 1.05
#: package versions the runs should record; read at report time if they did not
VERSION_KEYS = ["codesign", "python", "casadi", "jax", "neuralfoil", "numpy", "scipy", "deap", "cma"]


def _budget_line(runs: list[dict[str, Any]]) -> str:
    budgets: dict[float, list[str]] = {}
    for r in runs:
        b = _float(r.get("budget_cpu_s"))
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



def _cost_cell(rs: list[dict[str, Any]]) -> str:
    """The 'ours' cell: mean final Phi over the seeds with a feasible final design."""
    if not rs:
        return "not run"
    done = [r for r in rs if r["status"] == "complete"]
    if not done:
        return "incomplete"
    phis = [_final_phi(r) for r in done if _final_phi(r) is not None]
    cell = _fmt(float(np.mean(phis))) if phis else "n/a"
    if len(phis) > 1:
        cell += f" (mean of {len(phis)} seeds)"
    if len(done) > len(phis):
        cell += f" ({len(done) - len(phis)} without feasible design)" if phis else " (no feasible design)"
    if len(rs) > len(done):
        cell += f" (+{len(rs) - len(done)} incomplete)"
    return cell



def _verdict(r: dict[str, Any]) -> str:
    if r["status"] == "incomplete":
        return "incomplete"
    if r.get("stop_reason") != "budget":
        return "finished early"
    ratio = r["cpu_ratio"]
    return "n/a" if ratio is None else ("within target" if ratio <= RATIO_TARGET else "**over target**")



def _bench_lines(bench: dict[str, Any], runs: list[dict[str, Any]]) -> list[str]:
    cells = [c for c in bench.get("cells", []) if isinstance(c, dict)]
    counts: dict[str, int] = {}
    for c in cells:
        counts[str(c.get("status"))] = counts.get(str(c.get("status")), 0) + 1
    b = _float(bench.get("budget_cpu_s"))
    lines = ["## Bench", "",
             f"- budget per run: {_fmt(b, 0)} CPU s; seed {bench.get('seed', 'n/a')}; jobs {bench.get('jobs', 'n/a')}",
             f"- whole bench: {_fmt(bench.get('wall_s'), 0)} s wall, {_fmt(bench.get('cpu_s'), 0)} CPU s "
             f"(all cells, setup included); started {bench.get('started', 'n/a')}, finished {bench.get('finished', 'n/a')}"
             + ("" if int(bench.get("invocations") or 1) <= 1 else
                f"; over its {bench['invocations']} invocations (killed and resumed): "
                f"{_fmt(bench.get('total_wall_s'), 0)} s wall, {_fmt(bench.get('total_cpu_s'), 0)} CPU s"),
             "- cells: " + (", ".join(f"{n} {s}" for s, n in sorted(counts.items())) or "none listed")]
    odd = [f"{r['task']}/{r['strategy']}/seed{r['seed']} ({_fmt(r.get('budget_cpu_s'), 0)})" for r in runs
           if b is not None and _float(r.get("budget_cpu_s")) not in (None, b)]
    if odd:
        lines.append(f"- runs whose budget is not the bench's {b:g} CPU s (older runs?): {', '.join(odd)}")
    failed = [c for c in cells if c.get("status") == "failed"]
    if failed:
        lines += ["", "**Failed cells:**", "", "| task | strategy | seed | wall s | error |",
                  "| --- | --- | ---: | ---: | --- |"]
        lines += [f"| {c.get('task')} | {c.get('strategy')} | {c.get('seed')} | {_fmt(c.get('wall_s'), 1)} | "
                  f"{str(c.get('error') or '').replace('|', '/').replace(chr(10), ' ')} |" for c in failed]
    return lines + [""]


def write_tables(out: Path, runs: list[dict[str, Any]], bench: dict[str, Any] | None = None) -> Path:
    """results.csv, evaluations.csv and results.md; returns the path of results.md."""
    out = Path(out)
    paper = _paper_numbers()
    with open(out / "results.csv", "w", newline="") as fh:
        cols = ["task", "strategy", "seed", "status", "phi", "feasible", "search_best_phi", "budget_cpu_s",
                "cpu_used_s", "cpu_ratio", "overshoot_s", "n_evaluations", "stop_reason", "paper_phi"]
        w = csv.DictWriter(fh, cols, extrasaction="ignore")
        w.writeheader()
        for r in runs:
            w.writerow({**r, "cpu_ratio": "" if r["cpu_ratio"] is None else f"{r['cpu_ratio']:.4f}",
                        "paper_phi": paper.get(r["task"], {}).get(r["strategy"])})
    with open(out / "evaluations.csv", "w", newline="") as fh:
        rows = [{**row, "run_status": r["status"]} for r in runs for row in r["trace"]]
        cols = list(dict.fromkeys(k for row in rows for k in row))
        w = csv.DictWriter(fh, cols, restval="")
        w.writeheader()
        w.writerows(rows)

    tasks, strategies = _tasks(runs), _strategies(runs)
    cost_tasks = TASKS + [t for t in tasks if t not in TASKS]
    L = ["# Results: mean terminal cost Phi over the 4 initial states (lower is better)", "",
         _budget_line(runs) + (f" The bench's budget: {_fmt(bench.get('budget_cpu_s'), 0)} CPU s per run."
                               if bench else ""), ""]
    L += [ln + "  " for ln in _machine_lines(runs, bench)] + [""]
    L += ["| Method | " + " | ".join(f"{t.capitalize()} (ours) | {t.capitalize()} (paper)" for t in cost_tasks) + " |",
          "| --- |" + " ---: | ---: |" * len(cost_tasks)]
    for s in strategies:
        cells = []
        for t in cost_tasks:
            cells += [_cost_cell([r for r in runs if r["task"] == t and r["strategy"] == s]),
                      _fmt(paper.get(t, {}).get(s))]
        L.append(f"| {s} | " + " | ".join(cells) + " |")
    L += ["", "Every number in 'ours' is the runner's own re-score of the strategy's best feasible design,",
          "the same procedure for every strategy: each OCP is solved from the two cold starts (glide,",
          "flat-plate continuation) and re-solved from the strategy's own trajectory for that design, and",
          "the lower converged terminal cost counts, every solve made by the runner. 'cold only' below is",
          "the cold starts alone; 'search best' is the strategy's own value, often warm-started. Cold",
          "starts can miss the basin a design's optimised trajectories sit in, most for designs far from",
          "NACA 4412; see NOTES.md.", ""]

    L += ["## Runs", "", "| task | strategy | seed | status | Phi (final) | cold only | search best | feasible | "
          "per-state costs | solver statuses | evaluations | stop |",
          "| --- | --- | ---: | --- | ---: | ---: | ---: | --- | --- | --- | ---: | --- |"]
    for r in runs:
        fr = r.get("final_record") or {}
        costs = ", ".join(_fmt(c) for c in fr.get("costs") or []) or "n/a"
        st = ", ".join(sorted({str(s) for s in fr.get("statuses") or []})) or "n/a"
        note = " (no final design)" if r["status"] == "complete" and not fr else ""
        L.append(f"| {r['task']} | {r['strategy']} | {r['seed']} | {r['status']}{note} | {_fmt(r.get('phi'))} | "
                 f"{_fmt(r.get('phi_cold'))} | {_fmt(r['search_best_phi'])} | {r.get('feasible') if r.get('feasible') is not None else 'n/a'} | "
                 f"{costs} | {st} | {r.get('n_evaluations', 'n/a')} | {r.get('stop_reason', 'n/a')} |")

    stopped = [r for r in runs if r["status"] == "complete" and r.get("stop_reason") == "budget"]
    ok = [r for r in stopped if r["cpu_ratio"] is not None and r["cpu_ratio"] <= RATIO_TARGET]
    worst = max((r["cpu_ratio"] for r in stopped if r["cpu_ratio"] is not None), default=None)
    L += ["", "## Budget accuracy", "",
          f"Target: used/budget <= {RATIO_TARGET:.2f} for runs that stopped on the budget (the budget is checked",
          "before each request; a started request runs to completion, each IPOPT solve capped by the task's",
          "max_cpu_time). Runs that finished early (fixed, sequential, nested after its iteration count) are",
          "listed as 'finished early': a ratio below 1 is expected there.",
          f"{len(ok)} of {len(stopped)} budget-stopped runs are within target"
          + (f"; the largest ratio is {worst:.3f}." if worst is not None else "."), "",
          "| task | strategy | seed | budget CPU s | used CPU s | used/budget | overshoot s | stop reason | target |",
          "| --- | --- | ---: | ---: | ---: | ---: | ---: | --- | --- |"]
    for r in runs:
        L.append(f"| {r['task']} | {r['strategy']} | {r['seed']} | {_fmt(r.get('budget_cpu_s'), 0)} | "
                 f"{_fmt(r.get('cpu_used_s'), 1)} | {_fmt(r['cpu_ratio'], 3)} | {_fmt(r.get('overshoot_s'), 1)} | "
                 f"{r.get('stop_reason', 'n/a')} | {_verdict(r)} |")

    L += ["", "## Constraints of the final designs", "",
          "| task | strategy | seed | mean confidence (>= 0.6) | mean L/D (>= 2.5) | "
          "min thickness margin (>= 0) | TE thickness |",
          "| --- | --- | ---: | ---: | ---: | ---: | ---: |"]
    for r in runs:
        c = (r.get("final_record") or {}).get("constraints") or {}
        L.append(f"| {r['task']} | {r['strategy']} | {r['seed']} | {_fmt(c.get('confidence_mean'), 3)} | "
                 f"{_fmt(c.get('lift_to_drag_mean'), 3)} | {_fmt(c.get('thickness_margin_min'), 4)} | "
                 f"{_fmt(c.get('te_thickness'), 5)} |")
    L.append("")
    if bench:
        L += _bench_lines(bench, runs)
    L += ["## Provenance", "",
          "- source: " + ("bench.json and " if bench else "no bench.json; ") +
          f"{len(runs)} run directories under runs/ "
          f"({sum(r['status'] == 'incomplete' for r in runs)} incomplete)",
          "- budgets (CPU s per run): " + (", ".join(f"{b:g}" for b in sorted(
              {_float(r.get('budget_cpu_s')) for r in runs} - {None})) or "n/a"),
          "- figures: " + ", ".join(sorted(p.name for p in out.glob("*.png") if p.name.startswith(figures.FIGURES)))]
    rescored = sorted({str(r["rescored"]) for r in runs if r.get("rescored")})
    if rescored:
        L.append(f"- final re-scores redone from the saved runs by `codesign rescore` "
                 f"({sum(bool(r.get('rescored')) for r in runs)} runs, {rescored[0]} to {rescored[-1]})")
    notes = out / "NOTES.md"
    if notes.is_file():
        L += ["", f"See [{notes.name}]({notes.name}) for how our numbers relate to the paper's."]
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
