"""The Provenance section, the last of results.md: where its numbers come from (bench.json, the run
directories, their budgets, the figures, the re-scores), the command that writes every file of the report,
and a link to NOTES.md.

Reads the runs (status, budget_cpu_s, scored), whether bench.json and `<out>/NOTES.md` exist, and the
figures in `<out>` (`figures.FIGURES`).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from . import figures
from .rundata import to_float
from .text import command


def provenance_lines(out: Path, runs: list[dict[str, Any]], bench: dict[str, Any] | None) -> list[str]:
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
             f"written by `{command(out)}` from the files above")
    notes = out / "NOTES.md"
    if notes.is_file():
        L += ["", f"See [{notes.name}]({notes.name}) for how our numbers relate to the paper's."]
    return L
