"""The head of results.md: its title (a quick bench says so first) and the command that made it; under the
scoring rule (`rule`), the budget line and the machine lines (hosts, package versions, dates).

Reads the runs (`rundata.load_runs`: budget_cpu_s, the machine each recorded) and bench.json
(`rundata.load_bench`: budget, machine, started, finished, invocations); the versions of `VERSION_KEYS` no
run recorded are read from the installed packages when the report is made.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

from .rundata import fmt, to_float
from .text import command


#: package versions the runs should record; read at report time if they did not
VERSION_KEYS = ["codesign", "python", "casadi", "jax", "neuralfoil", "numpy", "scipy", "deap", "cma"]


def title_lines(out: Path, label: str | None = None) -> list[str]:
    """Title (a quick bench says so first) and the command that made the report."""
    title = "Results: mean terminal cost Phi over the 4 initial states (lower is better)"
    L = [f"# {label}" if label else f"# {title}", ""] + ([f"{title}.", ""] if label else []) + [
         f"Made by `{command(out)}` from the saved runs alone (no solve); it also wrote results.csv, "
         "evaluations.csv and the figures listed under Provenance.", ""]
    return L


def setting_lines(runs: list[dict[str, Any]], bench: dict[str, Any] | None) -> list[str]:
    """The budget and machine lines under the scoring rule (`rule`)."""
    L = [_budget_line(runs) + (f" The bench's budget: {fmt(bench.get('budget_cpu_s'), 0)} CPU s per run."
                               if bench else ""), ""]
    return L + [ln + "  " for ln in _machine_lines(runs, bench)] + [""]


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
