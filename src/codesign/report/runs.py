"""The Runs section of results.md: one row per run (every seed) with its pooled Phi and the values beside it,
the search, the audit of its final design and the winning sources, then what the columns mean.

Reads each run's result.json and score.json as `rundata.load_runs` gives them (its scores, reference stage,
final record, the winners' sources: `rundata.winning_sources`) and the audit saved there
(`rundata.verify_summary`).
"""

from __future__ import annotations

from typing import Any

from .rundata import fmt, ranked_objective, reference_marked, reference_stage, to_float, verify_summary, winning_sources
from .text import MARK_FAILED, MARK_UNVERIFIED, pct, sci


def runs_lines(runs: list[dict[str, Any]]) -> list[str]:
    """One row per run (every seed): the pooled Phi and the values beside it, the search,
    its verification and the winning sources."""
    L = ["## Runs", "", "| task | strategy | seed | status | Phi under NeuralFoil (pooled) | "
         "mean OCP objective (pooled, ranked model) | Phi (pooled) | gap | "
         "run's own score | standalone | "
         "cold only | own start | search best | feasible | per-state costs | evaluations | CPU s | stop | "
         "verified | local error max | Phi change (2x mesh) | max abs replay change | surrogate | winning sources |",
         "| --- | --- | ---: | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | --- | --- | ---: | ---: | --- "
         "| --- | ---: | ---: | ---: | --- | --- |"]
    L += ["| " + " | ".join(_run_cells(r) + _verify_row_cells(r) + [_sources_cell(r)]) + " |" for r in runs]
    return L + ["", "Phi under NeuralFoil (pooled): score.json's phi_reference, the reference stage's Phi (what the "
                "cost table ranks by; '(not all verified)' when a state's NeuralFoil winner failed its audit). Mean "
                "OCP objective: the same winners' mean over the states of the OCP objective (terminal plus running "
                "cost, what the planner minimises and the simultaneous strategy's own objective; under NeuralFoil "
                "when the run was scored so, else under the task surrogate). Phi "
                "(pooled): score.json's Phi under the task surrogate. Gap: the first over the second, - 1 ('(marked)' "
                "beyond the task's [verify] reference_change_max). Run's own score: the run's "
                "result.json (its own starts only). Standalone: cold starts + design homotopy, what `codesign "
                "evaluate --design best_design.json` gives. Cold only: the cold starts alone. Own start: the "
                "strategy's own trajectories. Search best: the search's own best-so-far (trace.csv), often "
                "warm-started. Verification columns: the pooled winners audited by `codesign verify` (see "
                "Verification below); local error is scaled, refinement and replay changes are relative. Winning "
                "sources: per state, whose trajectory won ('run': the run's own scored solution; "
                "'pool:<strategy>/seed<k>': another cell's final solution re-solved at this design)."]


def _run_cells(r: dict[str, Any]) -> list[str]:
    """The Runs table's cells of one run before its verification cells."""
    fr = r.get("final_record") or {}
    costs = ", ".join(fmt(c) for c in fr.get("costs") or []) or "n/a"
    note = " (no final design)" if r["status"] == "complete" and not fr else ""
    gap = to_float(r.get("reference_gap"))
    ref = reference_stage(r)
    ref_cell = fmt(r.get("phi_reference")) + ("" if not ref else "" if ref.get("verified") else " (not all verified)")
    return [r["task"], r["strategy"], str(r["seed"]), f"{r['status']}{note}", ref_cell,
            fmt(ranked_objective(r)), fmt(r.get("phi")),
            "n/a" if gap is None else f"{100 * gap:+.1f} %" + (" (marked)" if reference_marked(r) else ""),
            fmt(r.get("phi_run")), fmt(r.get("phi_standalone")), fmt(r.get("phi_cold")), fmt(r.get("phi_own")),
            fmt(r["search_best_phi"]), str(r.get("feasible") if r.get("feasible") is not None else "n/a"), costs,
            str(r.get("n_evaluations", "n/a")), fmt(r.get("cpu_used_s"), 1), str(r.get("stop_reason", "n/a"))]


def _verify_row_cells(r: dict[str, Any]) -> list[str]:
    """The Runs table's verification cells of one run."""
    s = verify_summary(r) or {}
    sur = s.get("surrogate_ok")
    return [_verify_cell(r), sci(s.get("local_error_max")), pct(s.get("phi_change")),
            pct(s.get("replay_change_max"), signed=False), "n/a" if sur is None else ("ok" if sur else MARK_FAILED)]


def _verify_cell(r: dict[str, Any]) -> str:
    """Whether the run's final design passed `codesign verify`: "passed", "FAILED (checks)",
    "not verified" (no audit saved), or n/a when there is no final design to audit."""
    s = verify_summary(r)
    if s is not None:
        return "passed" if s["passed"] else MARK_FAILED + (f" ({', '.join(s['failed_checks'])})"
                                                           if s["failed_checks"] else "")
    if r["status"] == "incomplete":
        return "n/a (incomplete)"
    return "n/a (no final design)" if not r.get("final_record") else MARK_UNVERIFIED


def _sources_cell(r: dict[str, Any]) -> str:
    """The winning source of every state, compact ("run,run,pool:nested/seed0,run"), or n/a."""
    return ",".join(winning_sources(r)) or "n/a"
