"""The first screen of results.md (issue #40): the verdict in plain words, then one ranked table
per task. A reader who stops there knows which strategy wins, by how much, and how sure that is;
the flags, the task surrogate's column and the rule's details follow in the sections below.

Reads the runs (`rundata.load_runs`): each run's ranked Phi (`ranked_phi`: the pooled score under
NeuralFoil when it was scored so), the ranks with ties over its seeds' bands (`rank_tables`), the
ranked stage's states (`ranked_stage`: verified or not; each winner's resolution as score.json keeps
it, with the share of its flight where the gate gives NeuralFoil more than half the weight and
NeuralFoil's confidence is below the task's constraint, `inner.verify.low_confidence_time_fraction`),
the winners' mean OCP objective (`ranked_objective`), the search's CPU (result.json's cpu_used_s),
each task's confidence constraint (its task file) and the paper's numbers (handed in by `page`).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .rundata import (TASKS, fmt, rank_tables, ranked_objective, ranked_phi, ranked_stage, runs_frame,
                      strategies_in, task_file, tasks_in, to_float)
from .text import gain_over

#: the paper's strategy whose number the verdict sets beside the paper's Fixed
PAPER_BEST = "nested"


def state_counts(r: dict[str, Any]) -> tuple[int, int]:
    """(states with a verified winner, states) of the run's ranked stage; (0, 0) without one."""
    states = [s for s in (ranked_stage(r).get("states") or []) if isinstance(s, dict)]
    return sum(bool(s.get("verified")) for s in states), len(states)


def low_confidence_share(r: dict[str, Any]) -> float | None:
    """The share of the run's flight time (its ranked stage's winners, weighted by each winner's
    duration) where NeuralFoil weighs most and doubts itself; None when no winner recorded it
    (a score made before issue #40, or no winner)."""
    num = den = 0.0
    for st in ranked_stage(r).get("states") or []:
        if not isinstance(st, dict) or st.get("winner") is None:
            continue
        cands = st.get("candidates") or []
        res = (cands[st["winner"]].get("resolution") or {}) if st["winner"] < len(cands) else {}
        frac, t = to_float(res.get("low_confidence_time_fraction")), to_float(res.get("flight_time_s"))
        if frac is None or t is None:
            return None
        num, den = num + frac * t, den + t
    return num / den if den > 0 else None


def confidence_min(task: str) -> float | None:
    """The task's `[constraints] confidence_min` (the low-confidence column's threshold)."""
    try:
        return to_float((task_file(task).get("constraints") or {}).get("confidence_min", 0.6))
    except (FileNotFoundError, ValueError):
        return None


def _range(values: list[float], unit: str = "", scale: float = 1.0, nd: int = 2) -> str:
    if not values:
        return "n/a"
    lo, hi = min(values) * scale, max(values) * scale
    return f"{lo:.{nd}f}{unit}" if np.isclose(lo, hi) else f"{lo:.{nd}f}–{hi:.{nd}f}{unit}"


def task_rows(runs: list[dict[str, Any]], task: str) -> list[dict[str, Any]]:
    """One row per strategy of `task`: ranked ones by rank then best band low, the others after
    (never dropped). Keys: strategy, rank (None unranked), median, low, high, phis (the seeds'
    ranked Phi), seeds, verified, states, objective, low_conf (per seed), cpu (median), above (the
    strategies it is resolved ahead of, `resolution.rank_table`)."""
    rs_task = [r for r in runs if r["task"] == task]
    ranks = rank_tables(runs_frame(rs_task)).get(task)
    rows = []
    for s in strategies_in(rs_task):
        rs = [r for r in rs_task if r["strategy"] == s]
        phis = [p for p in (ranked_phi(r) for r in rs) if p is not None]
        counts = [state_counts(r) for r in rs]
        objs = [o for o in (ranked_objective(r) for r in rs) if o is not None]
        cpus = [c for c in (to_float(r.get("cpu_used_s")) for r in rs) if c is not None]
        ranked = ranks is not None and s in ranks.index
        rows.append({"strategy": s, "rank": int(ranks.at[s, "rank"]) if ranked else None,
                     "low": float(ranks.at[s, "low"]) if ranked else None,
                     "high": float(ranks.at[s, "high"]) if ranked else None,
                     "above": list(ranks.at[s, "above"]) if ranked else [],
                     "median": float(np.median(phis)) if phis else None, "phis": phis, "seeds": len(rs),
                     "verified": sum(v for v, _ in counts), "states": sum(n for _, n in counts),
                     "objective": float(np.median(objs)) if objs else None,
                     "low_conf": [c for c in (low_confidence_share(r) for r in rs) if c is not None],
                     "cpu": float(np.median(cpus)) if cpus else None})
    return sorted(rows, key=lambda x: (x["rank"] is None, x["rank"] or 0, x["low"] if x["low"] is not None else 0.0))


def _fixed(rows: list[dict[str, Any]]) -> float | None:
    return next((x["median"] for x in rows if x["strategy"] == "fixed"), None)


def task_order(runs: list[dict[str, Any]]) -> list[str]:
    """The tasks of `runs`, the paper's first (`TASKS`), then any other."""
    return [t for t in TASKS if t in tasks_in(runs)] + [t for t in tasks_in(runs) if t not in TASKS]


def ranked_table_lines(rows: list[dict[str, Any]], task: str) -> list[str]:
    """The task's ranked table: rank (ties shared), strategy, Phi under NeuralFoil as median [band],
    the seeds' range, verified states, gain over Fixed, mean OCP objective, the share of flight
    time where NeuralFoil's confidence is below the constraint's, the search's CPU."""
    fixed, cmin = _fixed(rows), confidence_min(task)
    conf = f"flight time at NeuralFoil confidence < {fmt(cmin)}" if cmin is not None else "low-confidence flight time"
    L = [f"**{task.capitalize()}** (Phi: the rule's pooled score under NeuralFoil, lower is better)", "",
         f"| rank | strategy | Phi: median [band] | seeds' range | verified states | gain over Fixed "
         f"| mean OCP objective | {conf} | search CPU s |",
         "| ---: | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
    for x in rows:
        n_ranked = len(x["phis"])
        if x["rank"] is None:
            phi = "not ranked"
        else:
            phi = f"{fmt(x['median'])} [{fmt(x['low'])}–{fmt(x['high'])}]"
        seeds = _range(x["phis"]) + (f" ({n_ranked} of {x['seeds']} seeds)" if n_ranked != x["seeds"]
                                     else f" ({x['seeds']} seed{'s' if x['seeds'] != 1 else ''})")
        gain = "—" if x["strategy"] == "fixed" else gain_over(x["median"], fixed)
        L.append(f"| {x['rank'] if x['rank'] is not None else '—'} | {x['strategy']} | {phi} | "
                 f"{seeds if x['phis'] else 'n/a'} | {x['verified']} of {x['states']} | {gain} | {fmt(x['objective'])} | "
                 f"{_range(x['low_conf'], ' %', 100.0, 1)} | {fmt(x['cpu'], 0)} |")
    return L + [""]


def verdict_lines(rows_by_task: dict[str, list[dict[str, Any]]], paper: dict[str, dict[str, float]]) -> list[str]:
    """At most 4 lines per task, in plain words: how many strategies are ranked and states verified,
    which strategies share rank 1 and whom they are resolved ahead of, by how much against Fixed
    under NeuralFoil, and the paper's numbers beside ours. `rows_by_task`: `task_rows` per task."""
    blocks: list[list[str]] = []
    for t, rows in rows_by_task.items():
        L: list[str] = []
        ranked = [x for x in rows if x["rank"] is not None]
        unranked = [x["strategy"] for x in rows if x["rank"] is None]
        v, n = sum(x["verified"] for x in rows), sum(x["states"] for x in rows)
        line = (f"**{t.capitalize()}**: {len(ranked)} of {len(rows)} strategies ranked, {v} of {n} states "
                f"verified under NeuralFoil")
        L.append(line + (f"; not ranked (a state without a verified winner in every seed): {', '.join(unranked)}."
                         if unranked else "."))
        fixed = _fixed(rows)
        if ranked:
            top = [x for x in ranked if x["rank"] == 1]
            ahead = set.intersection(*(set(x["above"]) for x in top))
            names = " and ".join(x["strategy"] for x in top)
            gains = ", ".join(f"{x['strategy']} {gain_over(x['median'], fixed)}" for x in top if x["strategy"] != "fixed")
            others = len(ranked) - len(top)
            nxt = next((x for x in ranked if x["rank"] != 1), None)
            worst_top = max(x["median"] for x in top)
            margin = (f", {100.0 * (1.0 - worst_top / nxt['median']):.1f} % below the next, {nxt['strategy']}"
                      if nxt is not None and nxt["median"] else "")
            L.append(f"Rank 1: {names} (median Phi {', '.join(fmt(x['median']) for x in top)}{margin}"
                     + (f"; gain over Fixed's {fmt(fixed)}: {gains}" if fixed is not None and gains else "") + "); "
                     + (f"resolved ahead of {len(ahead)} of the {others} other ranked strategies"
                        + (f" ({', '.join(sorted(ahead))})" if ahead else "")
                        + ("; the rest tie with it within the bands." if len(ahead) < others else ".")
                        if others else "no other strategy is ranked."))
        p = paper.get(t) or {}
        if p.get("fixed") is not None and p.get(PAPER_BEST) is not None:
            ours = next((x["median"] for x in rows if x["strategy"] == PAPER_BEST), None)
            here = (f"here {PAPER_BEST} {fmt(ours)} against Fixed {fmt(fixed)} (gain {gain_over(ours, fixed)}) under NeuralFoil"
                    if ours is not None and fixed is not None else
                    "here " + " and ".join(n for n, v in ((PAPER_BEST, ours), ("Fixed", fixed)) if v is None)
                    + " not ranked (a state without a verified winner)")
            L.append(f"The paper: {PAPER_BEST} {fmt(p[PAPER_BEST])} against Fixed {fmt(p['fixed'])} "
                     f"(gain {gain_over(p[PAPER_BEST], p['fixed'])}); {here}.")
        blocks.append(L)
    out: list[str] = []
    for b in blocks:  # a hard line break (two spaces) between a task's lines, a blank line between tasks
        out += [ln + "  " for ln in b[:-1]] + b[-1:] + [""]
    return out


def first_screen_lines(runs: list[dict[str, Any]], paper: dict[str, dict[str, float]]) -> list[str]:
    """The verdict, then each task's ranked table (`ranked_table_lines`)."""
    rows = {t: task_rows(runs, t) for t in task_order(runs)}
    L = ["## Verdict", ""] + verdict_lines(rows, paper)
    for t, of_task in rows.items():
        L += ranked_table_lines(of_task, t)
    return L
