"""The Budget accuracy section of results.md: every run's used/budget CPU s against `RATIO_TARGET`, its stop
reason and its peak resident memory, with the memory's spread over the runs; and `peak_rss`, a run's peak
resident memory (results.csv's columns too).

Reads each run's result.json (budget_cpu_s, cpu_used_s, cpu_ratio, overshoot_s, stop_reason, peak_rss_mb).
"""

from __future__ import annotations

from typing import Any

from .rundata import fmt, to_float


#: used/budget a run stopped by the budget may reach (the overshoot: about one IPOPT iteration per worker
#: and the strategy's bookkeeping, `codesign.bench.runner`).
RATIO_TARGET = 1.05


def budget_accuracy_lines(runs: list[dict[str, Any]]) -> list[str]:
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


def _verdict(r: dict[str, Any]) -> str:
    """A run's budget accuracy against `RATIO_TARGET`."""
    if r["status"] == "incomplete":
        return "incomplete"
    if r.get("stop_reason") != "budget":
        return "finished early"
    ratio = r["cpu_ratio"]
    return "n/a" if ratio is None else ("within target" if ratio <= RATIO_TARGET else "**over target**")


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
