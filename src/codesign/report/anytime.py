"""The Anytime view of results.md: per task, the CPU s each strategy takes to reach 5/10/20 % below Fixed's
pooled Phi and its best so far at 25/50/100 % of its budget, over seeds (the rule: `ANYTIME_RULE`).

Reads each run's trace.csv (the search's own best-so-far Phi against CPU s: `rundata.time_to_target`,
`best_at_fractions`) and Fixed's pooled Phi (`rundata.fixed_targets` of `rundata.runs_frame`).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pandas as pd

from .rundata import (BUDGET_FRACTIONS, TARGET_LEVELS, best_at_fractions, fixed_targets, fmt, runs_frame,
                      strategies_in, tasks_in, time_to_target)
from .text import cpu_cell


ANYTIME_RULE = (
    "These use the search's own best-so-far feasible Phi (trace.csv's best_phi), not the pooled score. "
    "Targets: {levels} below Fixed's pooled Phi on the task. Time to a target: the first CPU s at which "
    "best_phi <= target; the median over the seeds that reach it, 'not reached' when fewer than half the "
    "seeds reach it; (k/n): seeds that reached it of the strategy's complete runs. Best so far at {fracs} of "
    "each run's budget: the median over seeds ('none' when the median seed had no feasible design yet). "
    "Figures: anytime_<task>.png.")


def anytime_lines(runs: list[dict[str, Any]]) -> list[str]:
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


def _reach_cell(row: pd.Series) -> str:
    """'123.4 s (2/3)' or 'not reached (1/3)' of a `time_to_target` row."""
    return f"{cpu_cell(row['cpu_s'])} ({int(row['reached'])}/{int(row['n'])})"


def _best_cell(value: Any) -> str:
    """A median best-so-far Phi, 'none' when it is +inf (no feasible design yet)."""
    v = float(value)
    return "none" if np.isinf(v) else fmt(v)
