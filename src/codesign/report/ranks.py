"""The rank tables of results.md, under the ranked table (`ranked`): per task, the ranks with ties ('Ranks
with ties': which differences are resolved, which not, and the cells left unranked as unverified), then
the strategies ranked by the median Phi under NeuralFoil beside the rank the task surrogate's Phi gives
('Ranked by Phi under NeuralFoil': which gains over Fixed survive NeuralFoil).

Reads the runs' pooled scores through `rundata.runs_frame`, `rank_tables` and `seed_stats` (the pairs
with `codesign.bench.resolution.resolved_pairs`) and each run's unverified states (`rundata.unverified`).
"""

from __future__ import annotations

from typing import Any


from ..bench.resolution import resolved_pairs
from .rundata import fmt, rank_tables, runs_frame, seed_stats, tasks_in, unverified
from .text import gain_over


def rank_lines(runs: list[dict[str, Any]]) -> list[str]:
    """Per task, the rank table with ties (`rundata.rank_tables`), then in plain words which
    differences are resolved and which are not, and the cells left unranked as unverified."""
    ranks = rank_tables(runs_frame(runs))
    tasks = list(ranks) + [t for t in tasks_in(runs) if t not in ranks and any(unverified(r) for r in runs
                                                                                   if r["task"] == t)]
    if not tasks:
        return []
    L = ["### Ranks with ties (Phi under NeuralFoil)", "",
         "Strategy A is ranked above B only when A's worst seed's band high is below B's best seed's band low; "
         "otherwise they tie. A strategy's rank is 1 + the number of strategies ranked above it, so tied "
         "strategies share a rank.", ""]
    for t in tasks:
        if t not in ranks:
            L += [f"**{t}**", "", "No strategy has a verified Phi under NeuralFoil.", "", _unranked_line(t, runs), ""]
            continue
        table = ranks[t]
        L += [f"**{t}**", "", "| rank | strategy | band over seeds | ranked above | ties with |",
              "| ---: | --- | ---: | --- | --- |"]
        for s, row in table.iterrows():
            L.append(f"| {int(row['rank'])} | {s} | [{fmt(row['low'])}–{fmt(row['high'])}] | "
                     f"{', '.join(row['above']) or '—'} | {', '.join(row['tied']) or '—'} |")
        resolved, tied = resolved_pairs(table)
        L += ["", f"Resolved on {t} ({len(resolved)} of {len(resolved) + len(tied)} pairs): "
              + ("; ".join(f"{a} ahead of {b}" for a, b in resolved) if resolved else "none")
              + ". Not resolved: " + ("; ".join(f"{a} and {b}" for a, b in tied) if tied else "none") + ".", ""]
        if runs:
            L += [_unranked_line(t, runs), ""]
    return L


def _unranked_line(task: str, runs: list[dict[str, Any]]) -> str:
    """'Unverified (listed in the table, not ranked): 2 of 23 cells: cmaes/seed2 (state 3, local
    error ...); ...' for one task's runs with a final feasible design (`rundata.unverified`)."""
    have = [r for r in runs if r["task"] == task and r["status"] == "complete" and r.get("feasible")]
    bad = [(r, unverified(r)) for r in have]
    bad = [(r, why) for r, why in bad if why]
    head = f"Unverified on {task} (listed in the table above, not ranked): {len(bad)} of {len(have)} cells"
    if not bad:
        return head + "."
    return head + ": " + "; ".join(f"{r['strategy']}/seed{r['seed']} ({'; '.join(why)})" for r, why in bad) + "."


def ranking_lines(runs: list[dict[str, Any]]) -> list[str]:
    """Per task, the strategies ranked by the median pooled Phi under NeuralFoil, with their
    rank under the task surrogate and the improvement over Fixed under each, and one sentence:
    which gains over Fixed survive NeuralFoil."""
    frame = runs_frame(runs)
    ref, task = seed_stats(frame, "phi_reference"), seed_stats(frame, "phi")
    if ref.empty:
        return []
    L = ["### Ranked by Phi under NeuralFoil", "",
         "Rank by the median over seeds (lower is better); the rank the task surrogate's Phi would give "
         "beside it, and each strategy's improvement over Fixed under both models.", ""]
    for t in tasks_in(runs):
        if t not in ref.index.get_level_values(0):
            continue
        r_t, s_t = ref.loc[t]["median"].sort_values(), task.loc[t]["median"].sort_values()
        task_rank = {k: i + 1 for i, k in enumerate(s_t.index)}
        fixed_r, fixed_s = r_t.get("fixed"), s_t.get("fixed")
        L += [f"**{t}**", "", "| rank | strategy | Phi under NeuralFoil | Phi under the task surrogate | rank under "
              "the task surrogate | over Fixed (NeuralFoil) | over Fixed (task surrogate) |",
              "| ---: | --- | ---: | ---: | ---: | ---: | ---: |"]
        kept, lost = [], []
        n_ref, n_task = ref.loc[t]["n"], task.loc[t]["n"]
        for i, (s, v) in enumerate(r_t.items(), 1):
            sv = s_t.get(s)
            # a median over fewer seeds than the task surrogate's says so (a re-score under way)
            part = (f" ({int(n_ref[s])} of {int(n_task[s])} seeds)" if s in n_task.index and n_ref[s] < n_task[s]
                    else "")
            L.append(f"| {i} | {s} | {fmt(v)}{part} | {fmt(sv)} | {task_rank.get(s, 'n/a')} | {gain_over(v, fixed_r)} | "
                     f"{gain_over(sv, fixed_s)} |")
            if s != "fixed" and _below(sv, fixed_s):
                (kept if _below(v, fixed_r) else lost).append(s)
        L += ["", f"Of the strategies that beat Fixed under the task surrogate, under NeuralFoil "
              + (f"{', '.join(kept)} still do" if kept else "none still does")
              + (f"; {', '.join(lost)} no longer do{'es' if len(lost) == 1 else ''}." if lost else ".")
              + " (Medians; the seed ranges are in the table above.)", ""]
    return L


def _below(a: Any, b: Any) -> bool:
    """`a` beats `b` as the table shows them (`fmt`'s two decimals): a difference the reader
    cannot see is no gain (landing sequential reports NACA 4412, whose pooled Phi differs from
    Fixed's by 6e-10 through the pool's rounding)."""
    shown = fmt(a), fmt(b)
    return "n/a" not in shown and float(shown[0]) < float(shown[1])
