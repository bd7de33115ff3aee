"""The report's two CSV files beside results.md: results.csv (one row per run, `RESULT_COLUMNS`; relative
changes as fractions) and evaluations.csv (every evaluation of every run, with the run's status).

Reads each run as `rundata.load_runs` gives it (result.json, score.json and the audit saved there,
trace.csv) and the paper's numbers (`rundata.paper_numbers`, handed in by `page`).
"""

from __future__ import annotations

import csv
from pathlib import Path
from typing import Any

from .budgets import peak_rss
from .rundata import (final_phi, ranked_band, ranked_objective, reference_marked, standalone_gap, verify_summary,
                      winning_sources)


#: results.csv's columns, one row per run
RESULT_COLUMNS = ["task", "strategy", "seed", "status", "phi_reference", "band_low", "band_high", "objective", "phi",
                  "reference_gap",
                  "reference_marked",
                  "phi_run", "phi_standalone", "phi_cold", "phi_own",
                  "standalone_gap", "sources", "feasible", "search_best_phi", "budget_cpu_s", "cpu_used_s",
                  "cpu_ratio", "overshoot_s", "n_evaluations", "stop_reason", "paper_phi", "verified",
                  "local_error_max", "phi_refined_change", "replay_change_max", "peak_rss_process_mb",
                  "peak_rss_children_mb"]


def write_results_csv(out: Path, runs: list[dict[str, Any]], paper: dict[str, dict[str, float]]) -> None:
    """results.csv: one row per run."""
    with open(out / "results.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, RESULT_COLUMNS, extrasaction="ignore")
        w.writeheader()
        for r in runs:
            w.writerow({**r, "cpu_ratio": "" if r["cpu_ratio"] is None else f"{r['cpu_ratio']:.4f}",
                        "paper_phi": paper.get(r["task"], {}).get(r["strategy"]), **_score_csv(r),
                        "objective": ranked_objective(r), **dict(zip(("band_low", "band_high"), ranked_band(r))),
                        **_verify_csv(r), **dict(zip(("peak_rss_process_mb", "peak_rss_children_mb"), peak_rss(r)))})


def write_evaluations_csv(out: Path, runs: list[dict[str, Any]]) -> None:
    """evaluations.csv: every trace row of every run, with the run's status."""
    with open(out / "evaluations.csv", "w", newline="") as fh:
        rows = [{**row, "run_status": r["status"]} for r in runs for row in r["trace"]]
        cols = list(dict.fromkeys(k for row in rows for k in row))
        w = csv.DictWriter(fh, cols, restval="")
        w.writeheader()
        w.writerows(rows)


def _verify_csv(r: dict[str, Any]) -> dict[str, Any]:
    """The verify columns of results.csv (relative changes as fractions, not percentages)."""
    s = verify_summary(r)
    if s is None:
        return {"verified": "not verified" if r.get("final_record") else "", "local_error_max": "",
                "phi_refined_change": "", "replay_change_max": ""}
    return {"verified": "passed" if s["passed"] else "failed", "local_error_max": s["local_error_max"],
            "phi_refined_change": s["phi_change"], "replay_change_max": s["replay_change_max"]}


def _score_csv(r: dict[str, Any]) -> dict[str, Any]:
    """The score columns of results.csv: the standalone gap (fraction) and the winning sources."""
    gap = standalone_gap(r)
    return {"standalone_gap": "" if gap is None else f"{gap:.6f}", "sources": ",".join(winning_sources(r)),
            "reference_marked": reference_marked(r) if final_phi(r) is not None else ""}
