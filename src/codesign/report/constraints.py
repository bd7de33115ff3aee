"""The section 'Constraints of the final designs' of results.md: the upper-level constraints of every run's
final design (mean confidence, mean L/D, thickness margin, trailing-edge thickness).

Reads each run's final record (score.json's final_record, its "constraints").
"""

from __future__ import annotations

from typing import Any

from .rundata import fmt


def constraint_lines(runs: list[dict[str, Any]]) -> list[str]:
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
