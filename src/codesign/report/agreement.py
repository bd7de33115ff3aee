"""The section 'Agreement with `codesign evaluate`' of results.md: which rows' standalone value is more than
`AGREEMENT_TOL` from their pooled Phi, and why (the states whose winner is not a standalone start).

Reads each run's pooled Phi and standalone value (score.json, `rundata.standalone_gap`) and the winning
sources of its states (`rundata.winning_sources`, `run_winning_sources`).
"""

from __future__ import annotations

from typing import Any

from .rundata import final_phi, fmt, run_winning_sources, standalone_gap, winning_sources
from .text import pct, run_name


#: |phi_standalone / phi - 1| above which a row disagrees with `codesign evaluate`
AGREEMENT_TOL = 0.02


def agreement_lines(runs: list[dict[str, Any]]) -> list[str]:
    """Which rows' standalone value (`codesign evaluate`) is more than `AGREEMENT_TOL` from Phi, and why."""
    rows = [(r, standalone_gap(r)) for r in runs if final_phi(r) is not None]
    off = [(r, g) for r, g in rows if g is not None and abs(g) > AGREEMENT_TOL]
    missing = [run_name(r) for r, g in rows if g is None]
    tol = f"{100 * AGREEMENT_TOL:g} %"
    L = ["## Agreement with `codesign evaluate`", "",
         f"Check: |standalone / Phi - 1| <= {tol} for every row with a feasible final design (standalone = cold "
         "starts + design homotopy, what `codesign evaluate --design best_design.json` gives; Phi = the pooled "
         "score)."]
    if not rows:
        return L + ["", "No row has a feasible final design.", ""]
    L.append(f"{len(rows) - len(off) - len(missing)} of {len(rows)} rows are within {tol}." if off or missing
             else f"All {len(rows)} rows are within {tol}.")
    L += [""] + [f"- **{run_name(r)}**: standalone {fmt(r.get('phi_standalone'))} vs Phi {fmt(r.get('phi'))} "
                 f"({pct(g)}); {_gap_reason(r)}." for r, g in off]
    if missing:
        L.append(f"- no standalone value: {', '.join(missing)}")
    return L + [""]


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
