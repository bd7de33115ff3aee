"""The Bench section of results.md (only when the bench wrote a bench.json): the budget, seeds and jobs, the
whole bench's wall and CPU time over its invocations, the cells by status, the runs with another budget
and the failed cells.

Reads bench.json (`rundata.load_bench`) and the runs' budget_cpu_s.
"""

from __future__ import annotations

from typing import Any

from .rundata import fmt, to_float


def bench_lines(bench: dict[str, Any], runs: list[dict[str, Any]]) -> list[str]:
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
