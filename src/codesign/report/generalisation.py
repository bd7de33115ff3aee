"""The Generalisation section of results.md: every final design's Phi on the design states and on its task's
validation states (both by the standalone rule), and each strategy's improvement over Fixed on both.

Reads each run's validation.json and standalone value (`rundata.generalisation_frame`, aggregated over
seeds by `rundata.seed_stats`).
"""

from __future__ import annotations

from typing import Any

import pandas as pd

from .rundata import generalisation_frame, seed_stats, strategies_in, tasks_in
from .text import pct, seed_range


def generalisation_lines(runs: list[dict[str, Any]]) -> list[str]:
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
            L.append(f"| {s} | {seed_range(design.loc[key]) if key in design.index else 'n/a'} | "
                     f"{(seed_range(valid.loc[key]) if key in valid.index else 'n/a') + note} | "
                     f"{_improvement(design, task, s)} | {_improvement(valid, task, s)} |")
        L.append("")
    return L


def _improvement(stats: pd.DataFrame, task: str, strategy: str) -> str:
    """The strategy's median Phi below Fixed's on the task, in % of Fixed's ('n/a' without both)."""
    if (task, "fixed") not in stats.index or (task, strategy) not in stats.index:
        return "n/a"
    fixed = float(stats.loc[(task, "fixed"), "median"])
    return pct((fixed - float(stats.loc[(task, strategy), "median"])) / fixed)
