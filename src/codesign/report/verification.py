"""The Verification section of results.md: one row per (run, initial state) of the audits of the final
designs, the counts of the resolution checks, then the thresholds, the scaling and the mesh of the audits;
and `mesh_text`, an audit's collocation mesh in words (`codesign verify` prints it too).

Reads the audits saved with the runs (score.json's "verify": `rundata.verify_summary`, `verify_states`,
`worst_local_error`, `resolution_counts`) and each task's [verify] refinement_change_max
(`rundata.verify_threshold`).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from .rundata import (fmt, resolution_counts, tasks_in, to_float, verify_states, verify_summary, verify_threshold,
                      worst_local_error)
from .text import MARK_FAILED, pct, run_name, sci


def verification_lines(out: Path, runs: list[dict[str, Any]]) -> list[str]:
    """One row per (run, initial state) of the audits saved with the runs, then the rules."""
    audited = [r for r in runs if verify_summary(r) is not None]
    L = ["## Verification", ""]
    if audited:
        L += ["| task | strategy | seed | state | status | terminal cost | local error max (component) | "
              "replay cost | replay change | refined cost | refined change | CL RMS | CD rel RMS | CM RMS | "
              "lowest confidence | post-stall time | passed |",
              "| --- | --- | ---: | ---: | --- | ---: | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | "
              "---: | ---: | --- |"]
        L += [_state_row(r, s) for r in audited for s in verify_states(r["verify"])]
        L.append("")
    missing = [run_name(r) for r in runs
               if verify_summary(r) is None and r.get("final_record")]
    if missing:
        L += [f"Not verified (final design but no audit in score.json): {', '.join(missing)}.", ""]
    if not audited:
        return L + ["No run carries an audit of its final design.", ""]
    return L + _resolution_summary(runs) + _verify_paragraph(out, audited)


def _state_row(r: dict[str, Any], state: dict[str, Any]) -> str:
    """One (run, initial state) row of the Verification table."""
    err, where = worst_local_error(state)
    se = state.get("surrogate_errors") or {}
    index = state.get("index")
    cells = [r["task"], r["strategy"], str(r["seed"]), str(index + 1) if isinstance(index, int) else "?",
             str(state.get("status") or "n/a"), fmt(state.get("terminal_cost"), 4),
             sci(err) + (f" ({where})" if where else ""), fmt(state.get("replay_terminal_cost"), 4),
             pct(state.get("replay_change")), fmt(state.get("refined_terminal_cost"), 4),
             pct(state.get("refined_change")), fmt(se.get("cl_rms"), 4), fmt(se.get("cd_rel_rms"), 4),
             fmt(se.get("cm_rms"), 4), fmt(state.get("min_confidence_visited"), 3),
             pct(state.get("post_stall_time_fraction"), signed=False), _state_passed_cell(state)]
    return "| " + " | ".join(cells) + " |"


def _state_passed_cell(state: dict[str, Any]) -> str:
    """One state's verdict: "yes", or FAILED with its failed checks and error."""
    if state.get("passed"):
        return "yes"
    bad = [k for k, ok in (state.get("checks") or {}).items() if not ok]
    err = str(state.get("error") or "").replace("|", "/").replace("\n", " ")
    return MARK_FAILED + (f" ({', '.join(bad)})" if bad else "") + (f": {err}" if err else "")


def _resolution_summary(runs: list[dict[str, Any]]) -> list[str]:
    """One paragraph of counts (`rundata.resolution_counts`): rows passing verify, rows whose
    refinement check held, states that gained a candidate from the 2x mesh and won with it."""
    limits = [verify_threshold(t, "refinement_change_max") for t in tasks_in(runs)]
    limit = min([x for x in limits if x is not None], default=0.01)
    c = resolution_counts(runs, limit)
    return [f"{c['passed']} of {c['rows']} rows pass `codesign verify`; the refinement check held (every state's "
            f"2x solve converged, |Phi change| <= {limit:.0%}) in {c['refinement_held']} of the {c['rows']}. "
            f"{c['refined_added']} of {c['states']} states gained a candidate from the 2x mesh (the scoring rule's "
            f"refined candidates), {c['refined_won']} of them as the winner." + _failed_by_check(c) +
            (f" Under NeuralFoil (the Phi the table ranks by), every state's winner passed its own audit (local "
             f"error, replay, NeuralFoil as the wing) in {c['reference_verified']} of the {c['reference_rows']} rows "
             "with a reference stage." if c["reference_rows"] else ""), ""]


def _failed_by_check(c: dict[str, Any]) -> str:
    """' Rows failing each check: surrogate 20, local_error 3.' of `rundata.resolution_counts`."""
    by = c["failed_by_check"]
    return (" Rows failing each check: " + ", ".join(f"{k} {n}" for k, n in by.items()) + ".") if by else ""


def _verify_paragraph(out: Path, audited: list[dict[str, Any]]) -> list[str]:
    """Thresholds (from the first audited run), scaling, mesh per task, the command for a row."""
    first = audited[0]
    v = first["verify"]
    other = [run_name(r) for r in audited if r["verify"].get("thresholds") != v.get("thresholds")]
    meshes: dict[str, list[str]] = {}
    for r in audited:
        text = mesh_text(r["verify"].get("mesh") or {})
        if r["task"] not in meshes.setdefault(text, []):
            meshes[text].append(r["task"])
    mesh = "; ".join(f"{', '.join(ts)}: {text}" for text, ts in meshes.items())
    return [f"Thresholds (from {run_name(first)}): {_thresholds_text(v.get('thresholds') or {})}."
            + (f" **Other thresholds in {', '.join(other)}.**" if other else "")
            + f" Local errors are scaled as {v.get('scaling') or 'n/a'}. Mesh ({mesh})."
            f" A state passes when its OCP converged and every check holds; a design, when every state"
            f" passes and Phi moves by at most the refinement tolerance. States are numbered from 1 as in"
            f" the trajectory figures. A row is reproduced by"
            f" `codesign verify --run {out.as_posix()}/runs/<task>/<strategy>/seed<k>`.", ""]


def _thresholds_text(t: dict[str, Any]) -> str:
    """The verify thresholds of one audit, in words."""
    def th(key: str, pct: bool = False) -> str:
        x = to_float(t.get(key))
        return "n/a" if x is None else (f"{100 * x:g}%" if pct else f"{x:g}")

    return (f"local error <= {th('local_error_max')}; |replay change| <= {th('replay_change_max', True)}; "
            f"|Phi change| under mesh refinement <= {th('refinement_change_max', True)}; surrogate against "
            f"NeuralFoil along the path: CL RMS <= {th('cl_rms_max')}, CD relative RMS <= {th('cd_rel_rms_max')}, "
            f"CM RMS <= {th('cm_rms_max')}; integrator rtol {th('rtol')}, atol {th('atol')}")


def mesh_text(m: dict[str, Any]) -> str:
    """The collocation mesh of one audit (VerifyReport.mesh) and its refinement, in words; keys
    missing from an older audit read 'n/a' (an audit without 'transcription' is Hermite-Simpson's)."""
    n, seg, fine = m.get("horizon"), m.get("segments"), m.get("refined_segments")
    start = m.get("start_steps") or []
    graded = (f", graded start: the first {len(start)} steps {', '.join(f'{r:g}' for r in start)} of a regular one"
              if start else "")
    radau = m.get("transcription") == "radau"
    scheme = f"Radau degree {m.get('degree', 'n/a')}" if radau else "Hermite-Simpson"
    if radau and m.get("refined_degree") != m.get("degree"):  # the p-refinement (`refinement="degree"`)
        refined = f"refined to degree {m.get('refined_degree', 'n/a')} on the same intervals"
    else:  # the rule: 2x the segments per step, the same scheme
        total = f" ({n * fine} intervals)" if isinstance(n, int) and isinstance(fine, int) else ""
        refined = f"refined to {fine if fine is not None else 'n/a'} segments per step{total}"
    return (f"{n if n is not None else 'n/a'} free steps x {seg if seg is not None else 'n/a'} {scheme} "
            f"segments = {m.get('intervals', 'n/a')} intervals{graded}, h in [{m.get('h_min', 'n/a')}, "
            f"{m.get('h_max', 'n/a')}] s; {refined}")
