"""The ranked table of results.md, the first under its head: Method x task, ours (the pooled Phi under
NeuralFoil with its band and rank with ties, the pooled Phi under the task surrogate, and the gap between
them) beside the paper's, with its footnotes, what its marks and brackets mean and what 'ours' is.

Reads the runs' pooled scores (score.json: phi, phi_reference, reference_gap, the reference stage's bands
and audits) through `rundata.runs_frame`, `seed_stats`, `rank_tables` and `unverified`, each task's
[score] and [verify] settings (`rundata.band_epsilon`, `reference_threshold`), whether
`<out>/paper_gap.md` exists, and the paper's numbers (`rundata.paper_numbers`, handed in by `page`).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pandas as pd

from .rundata import (TASKS, band_epsilon, final_phi, final_phi_reference, fmt, rank_tables, ranked_stage,
                      reference_marked, reference_threshold, refined_to_tolerance, runs_frame, seed_stats,
                      strategies_in, tasks_in, unverified)
from .text import seed_range


#: the gap column's mark: a run's Phi under NeuralFoil and under the task surrogate differ by more
#: than the task's [verify] reference_change_max
MARK_GAP = "model gap"
#: a ranked cell's one verdict (issue #37): a state without a verified winner, so no ranked Phi
MARK_UNRESOLVED = "unverified"
#: what the cost table's 'ours' numbers are (printed under it)
COST_TABLE_NOTE = [
    "Every number in 'ours' is the pooled score (score.json) of the strategy's final feasible design,",
    "by the scoring rule above: the run's own scored solutions and every other cell's final solutions",
    "of the task, re-solved at the design, the winner per state chosen by the rule. 'NeuralFoil' is",
    "the rule's reference stage (the same starts solved under NeuralFoil itself: what the table ranks",
    "by); 'task surrogate' is its Phi under the Chebyshev fit the strategies searched with (the paper's",
    "quantity); 'gap' is NeuralFoil's / the surrogate's - 1. With several seeds a cell is the median",
    "[min–max] over the seeds with a feasible final design (n seeds). The Runs table puts the run's own",
    "score, the standalone value (`codesign evaluate`), the cold-only value and the search's own best",
    "beside it; see NOTES.md.", ""]
#: footnotes to the paper's column of a task (caveats of the reference numbers themselves)
PAPER_NOTES = {
    "landing": "the paper's landing numbers are not reproducible from its public code (cvlab-epfl/AEROCOD "
               "at commit cbe0783 gives 30.20 for Fixed at the paper's settings); see paper_gap.md"}


def cost_table_lines(out: Path, runs: list[dict[str, Any]], paper: dict[str, dict[str, float]]) -> list[str]:
    """The main table: Method x task, ours (seed statistics of the pooled Phi under NeuralFoil,
    then under the task surrogate, and the gap between them) beside the paper's, with its
    footnotes. A run scored without the reference stage has no NeuralFoil number ("n/a"). The rank
    tables under it: `ranks`."""
    frame = runs_frame(runs)
    stats, ref, gaps = seed_stats(frame), seed_stats(frame, "phi_reference"), seed_stats(frame, "reference_gap")
    ranks = rank_tables(frame)
    cost_tasks = TASKS + [t for t in tasks_in(runs) if t not in TASKS]
    notes: list[str] = []
    with_paper = any(paper.values())  # no paper columns beside a quick smoke bench
    heads = [f"{t.capitalize()} (ours: NeuralFoil) | {t.capitalize()} (ours: task surrogate) | gap"
             + (f" | {_paper_header(t, notes)}" if with_paper else "") for t in cost_tasks]
    L = ["| Method | " + " | ".join(heads) + " |",
         "| --- |" + (" ---: | ---: | ---: | ---: |" if with_paper else " ---: | ---: | ---: |") * len(cost_tasks)]
    marks: set[str] = set()
    for s in strategies_in(runs):
        cells = []
        for t in cost_tasks:
            rs = [r for r in runs if r["task"] == t and r["strategy"] == s]
            cell = _cost_cell(rs, ref, final_phi_reference, ranks=ranks, reference=True)
            marks |= {m for m in (MARK_UNRESOLVED,) if m in cell}
            gap = _gap_cell(rs, gaps)
            marks |= {MARK_GAP} if "(>" in gap else set()
            cells += [cell, _cost_cell(rs, stats), gap]
            cells += [fmt(paper.get(t, {}).get(s))] if with_paper else []
        L.append(f"| {s} | " + " | ".join(cells) + " |")
    L.append("")
    gap = "[paper_gap.md](paper_gap.md)" if (out / "paper_gap.md").is_file() else "paper_gap.md"
    L += [f"[{i}] {n.replace('paper_gap.md', gap)}." for i, n in enumerate(notes, 1)]
    return L + ([""] if notes else []) + _marker_lines(marks, runs) + _band_note(runs)


def _paper_header(task: str, notes: list[str]) -> str:
    """The '(paper)' column header of a task, with its footnote marker if it has a note."""
    head = f"{task.capitalize()} (paper)"
    if task in PAPER_NOTES:
        notes.append(PAPER_NOTES[task])
        head += f" [{len(notes)}]"
    return head


def _cost_cell(rs: list[dict[str, Any]], stats: pd.DataFrame, value: Any = final_phi,
               ranks: dict[str, pd.DataFrame] | None = None, reference: bool = False) -> str:
    """An 'ours' cell of one (task, strategy): the seed statistics of a pooled final Phi
    (`seed_stats` of the column `value` reads), with its band and rank when `ranks` has them;
    in the ranked column (`reference`) its one verdict (issue #37, item 5): the runs with an
    unverified state named with their reason (`_unverified_note`), the other flags being the
    Verification section's and the gap column's; counting the seeds without a feasible design
    or incomplete."""
    if not rs:
        return "not run"
    done = [r for r in rs if r["status"] == "complete"]
    if not done:
        return "incomplete"
    counted = [r for r in done if final_phi(r) is not None or (reference and unverified(r))]
    key = (rs[0]["task"], rs[0]["strategy"])
    table = (ranks or {}).get(key[0])
    band = table.loc[key[1]] if table is not None and key[1] in table.index else None
    cell = _banded(stats.loc[key], band) if key in stats.index else ""
    if reference:
        cell = (cell + _unverified_note(counted)).strip()
    cell = cell or "n/a"
    if len(done) > len(counted):
        cell += f" ({len(done) - len(counted)} without feasible design)" if counted else " (no feasible design)"
    if len(rs) > len(done):
        cell += f" (+{len(rs) - len(done)} incomplete)"
    return cell


def _banded(stats: pd.Series, band: pd.Series | None) -> str:
    """'m [low–high] (rank k)' for one seed, 'm [low–high] (rank k; n seeds min–max)' for more:
    the median over seeds, the band (`codesign.bench.resolution`: its best seed's low to its worst
    seed's high) and the rank with ties of the task's rank table (`rundata.rank_tables`)."""
    n = int(stats["n"])
    seeds = "" if n == 1 else f"; {n} seeds {fmt(stats['min'])}–{fmt(stats['max'])}"
    if band is None:
        return seed_range(stats)
    return f"{fmt(stats['median'])} [{fmt(band['low'])}–{fmt(band['high'])}] (rank {int(band['rank'])}{seeds})"


def _unverified_note(rs: list[dict[str, Any]]) -> str:
    """' (unverified: state 3, local error 0.2 at t = 0.040 s)', or per seed ' (unverified: seed 2:
    state 3, ...; seed 0: ...)': the runs of a ranked cell whose stage under NeuralFoil has a state
    without a verified winner (`rundata.unverified`), each with its first reason (and how many more
    states); such a run has no ranked Phi and is counted under the rank table."""
    bad = [(r, unverified(r)) for r in rs]
    bad = [(r, why) for r, why in bad if why]
    if not bad:
        return ""

    def one(why: list[str]) -> str:
        return why[0].replace(": ", ", ", 1) + (f" (+{len(why) - 1} more states)" if len(why) > 1 else "")

    if len(rs) == 1:
        return f" ({MARK_UNRESOLVED}: {one(bad[0][1])})"
    return f" ({MARK_UNRESOLVED}: " + "; ".join(f"seed {r['seed']}: {one(why)}" for r, why in bad) + ")"


def _gap_cell(rs: list[dict[str, Any]], gaps: pd.DataFrame) -> str:
    """The median [min–max] relative gap (Phi under NeuralFoil / under the task surrogate - 1),
    and how many seeds' gap exceeds the task's [verify] reference_change_max ('(> 2 %: 1 of 3)')."""
    key = (rs[0]["task"], rs[0]["strategy"]) if rs else None
    if key is None or key not in gaps.index:
        return "n/a"
    st = gaps.loc[key]
    med = f"{100 * st['median']:+.1f} %"
    cell = med if int(st["n"]) == 1 else f"{med} [{100 * st['min']:+.1f} to {100 * st['max']:+.1f}]"
    have = [r for r in rs if final_phi(r) is not None and final_phi_reference(r) is not None]
    over = sum(reference_marked(r) for r in have)
    limit = reference_threshold(rs[0]["task"])
    if over and limit is not None:
        cell += f" (> {limit:.0%}" + (f": {over} of {len(have)})" if len(have) > 1 else ")")
    return cell


def _marker_lines(marks: set[str], runs: list[dict[str, Any]]) -> list[str]:
    """What the ranked cells' verdict and the gap column's mark mean (only those the table uses),
    and how many runs' scores predate issue #37's refinement to tolerance."""
    scored = [r for r in runs if r.get("status") == "complete" and r.get("feasible") and ranked_stage(r)]
    older = [r for r in scored if not refined_to_tolerance(r)]
    if not older:
        L = ["Every ranked number is a verified solution of the continuous problem under NeuralFoil: each state's "
             "winner was refined to tolerance and passed its audit (local error, open-loop replay, the continued 2x "
             "refinement, all with NeuralFoil as the wing; README \"Scoring rule\")."]
    else:
        L = [f"{len(older)} of {len(scored)} runs were scored before issue #37's rule (their `score.json` says which "
             "rule): their winners were audited on the task mesh but never refined to tolerance, and a state whose "
             "audit failed now leaves the run unranked. A ranked number of such a run passed that audit (local "
             "error, open-loop replay, the 2x check, with NeuralFoil as the wing) on the task mesh; `codesign "
             "rescore` scores them by the current rule."]
    L[-1] += (" The audit of the same designs under the task surrogate (its fit along the path among the checks) "
              "is in the Verification section.")
    if MARK_UNRESOLVED in marks:
        L.append(f"'({MARK_UNRESOLVED}: state k, ...)': a state of that run has no candidate that passed its audit "
                 "after refinement (the reason is its lowest-objective candidate's): the run has no ranked Phi, is "
                 "not in the rank table, and is counted under it.")
    if MARK_GAP in marks:
        L.append("'(> x %)' in the gap column: the run's Phi under NeuralFoil and under the task surrogate differ by "
                 "more than the task's [verify] reference_change_max: the surrogate's number is not a property of "
                 "the design at that resolution.")
    return [ln + "  " for ln in L] + [""] + COST_TABLE_NOTE


def _band_note(runs: list[dict[str, Any]]) -> list[str]:
    """What the brackets and ranks of the NeuralFoil column mean, with each task's epsilon."""
    eps = ", ".join(f"{t} {band_epsilon(t):.2g}" for t in tasks_in(runs))
    return [f"'m [low–high] (rank k)' under NeuralFoil: the median Phi over seeds, its band and its rank with ties "
            "(`codesign.bench.resolution`). A state's band is the range of the terminal costs of its converged candidates "
            f"whose OCP objective is within epsilon of the winner's (`[score] band_objective_rtol`: {eps}; "
            "reports/band_epsilon.md); a run's band is the mean of its states' lows and highs; a strategy's band "
            "runs from its best seed's low to its worst seed's high. The seeds' range of Phi follows the rank.", ""]
