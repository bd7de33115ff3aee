"""The bench's tables, from saved run data alone (never from the evaluator).

Output in ``<out>``, all made by ``codesign report --out <out>`` (results.md says so first and
names the others): ``results.md`` (the scoring rule, the cost table beside the paper's, the
runs with their scores and the verification of their final designs, the agreement with
``codesign evaluate``, determinism, the anytime view, the per-state audits, budget accuracy,
constraints, provenance), ``results.csv`` (one row per run; ``phi_refined_change``,
``replay_change_max`` and ``standalone_gap`` are relative changes as fractions),
``evaluations.csv`` (every evaluation of every run); `make_report` also redraws every figure
(`figures`). The reported Phi of a run is its pooled score (score.json, `codesign rescore`);
the audits are the ``"verify"`` dicts saved there (read by `rundata.verify_summary`); nothing
here re-runs them. Seeds are aggregated with pandas (`rundata.runs_frame`, `seed_stats`).
Times are CPU seconds unless said otherwise.

The page is assembled here from one module per part, in the order results.md shows them: `header`
(title, command), `summary` (the first screen: the verdict and one ranked table per task, issue #40),
`rule` (the scoring rule) and `header`'s budget and machines, `ranked` (the ranked table),
`ranks` (the rank tables), `runs`, `agreement`, `determinism`, `anytime`, `head_to_head`,
`generalisation`, `verification`, `budgets` (budget accuracy), `constraints`, `bench_summary` and `provenance`;
`csvfiles` writes the two CSV files and `text` holds the formatting several of them share.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from . import figures
from .agreement import AGREEMENT_TOL, agreement_lines
from .anytime import ANYTIME_RULE, anytime_lines
from .bench_summary import bench_lines
from .budgets import RATIO_TARGET, budget_accuracy_lines, peak_rss
from .constraints import constraint_lines
from .csvfiles import RESULT_COLUMNS, write_evaluations_csv, write_results_csv
from .determinism import determinism_lines
from .generalisation import generalisation_lines
from .head_to_head import head_to_head_lines
from .header import VERSION_KEYS, setting_lines, title_lines
from .provenance import provenance_lines
from .ranked import COST_TABLE_NOTE, MARK_GAP, MARK_UNRESOLVED, PAPER_NOTES, cost_table_lines
from .ranks import rank_lines, ranking_lines
from .rule import rule_lines
from .rundata import fmt, load_bench, load_runs, paper_numbers
from .runs import runs_lines
from .summary import first_screen_lines
from .text import MARK_FAILED, MARK_UNVERIFIED
from .verification import mesh_text, verification_lines

#: what `codesign.report.page` gives its importers: the entry point, the page, and the names the
#: command line and the tests read from here (defined in the section modules, re-imported above)
__all__ = ["make_report", "write_tables", "quick_label", "mesh_text", "peak_rss", "RATIO_TARGET", "VERSION_KEYS",
           "RESULT_COLUMNS", "AGREEMENT_TOL", "MARK_FAILED", "MARK_UNVERIFIED", "MARK_GAP", "MARK_UNRESOLVED",
           "COST_TABLE_NOTE", "PAPER_NOTES", "ANYTIME_RULE"]


def write_tables(out: Path, runs: list[dict[str, Any]], bench: dict[str, Any] | None = None) -> Path:
    """results.csv, evaluations.csv and results.md; returns the path of results.md."""
    out = Path(out)
    label = quick_label(bench)
    paper = {} if label else paper_numbers()  # a smoke run's costs are not set beside the paper's
    write_results_csv(out, runs, paper)
    write_evaluations_csv(out, runs)
    L = title_lines(out, label) + first_screen_lines(runs, paper)  # the first screen (issue #40)
    believed = sorted(p.name for p in out.glob("believed_*.png"))
    if believed:
        L += ["What each search believed against what it got: " + ", ".join(f"[{n}]({n})" for n in believed)
              + " (figures.plot_believed).", ""]
    L += ["## The scoring rule and the setting", ""] + rule_lines(runs) + setting_lines(runs, bench)
    L += ["## Both models beside the paper's, with the flags", ""] + cost_table_lines(out, runs, paper)
    L += rank_lines(runs) + ranking_lines(runs) + runs_lines(runs) + [""]
    L += agreement_lines(runs) + determinism_lines(out, runs) + anytime_lines(runs)
    L += head_to_head_lines(runs) + generalisation_lines(runs)
    L += verification_lines(out, runs) + budget_accuracy_lines(runs) + constraint_lines(runs)
    if bench:
        L += bench_lines(bench, runs)
    L += provenance_lines(out, runs, bench)
    path = out / "results.md"
    path.write_text("\n".join(L) + "\n")
    return path


def make_report(out: str | Path) -> Path:
    """Redraw the tables and every figure from the saved data in `out`; returns results.md.
    Raises FileNotFoundError when there is no run, or (naming the file, `rundata.MissingScoreError`)
    when a complete run has no score.json: run `codesign rescore --out <out>` first."""
    out = Path(out)
    runs = load_runs(out)
    if not runs:
        raise FileNotFoundError(f"no runs under {out / 'runs'}: run `codesign bench` first")
    bench = load_bench(out)
    label = quick_label(bench)
    figures.plot_believed(out, runs, label=label)
    figures.plot_convergence(out, runs, label=label)
    figures.plot_anytime(out, runs, label=label)
    figures.plot_airfoil_evolution(out, runs, label=label)
    figures.plot_trajectories(out, runs, label=label)
    figures.plot_airfoils(out, runs, label=label)
    return write_tables(out, runs, bench)


def quick_label(bench: dict[str, Any] | None) -> str | None:
    """What a quick bench is, for its title and every figure (None for a real bench)."""
    if not bench or not bench.get("quick"):
        return None
    over = ", ".join(f"{k} = {v}" for k, v in (bench.get("overrides") or {}).items())
    return (f"QUICK SMOKE BENCH ({over}; {fmt(bench.get('budget_cpu_s'), 0)} CPU s per run): a test that the "
            "pipeline runs, not the benchmark; its costs are not comparable with `make bench` or the paper")
