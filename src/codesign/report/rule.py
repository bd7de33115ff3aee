"""The scoring rule under results.md's title: the rule's text, K and verify_candidates, its refined
candidates and its reference stage (loud when the runs were scored differently).

Reads each run's pooled score (score.json's "score": rule, homotopy_steps, verify_candidates, the states'
refined candidates, and "reference", the stage under NeuralFoil: `rundata.reference_stage`).
"""

from __future__ import annotations

from typing import Any

from .rundata import reference_stage, refined_tried, score_states
from .text import run_name


def rule_lines(runs: list[dict[str, Any]]) -> list[str]:
    """The scoring rule (from score.json), K and verify_candidates; loud when runs differ."""
    rules: dict[tuple[str, Any, Any], list[str]] = {}
    for r in runs:
        rule = _rule_of(r)
        if rule is not None:
            rules.setdefault(rule, []).append(run_name(r))
    if not rules:
        return ["Scoring rule: n/a (no run has a pooled score with a final design).", ""]
    L = []
    for (text, k, cands), names in rules.items():
        where = "" if len(rules) == 1 else f" ({', '.join(names)})"
        L.append(f"**Scoring rule**{where}: {text}. K = {k} homotopy steps, verify_candidates = {cands}.")
    if len(rules) > 1:
        L.append("**The runs were scored by different rules: their costs are not comparable.**")
    L += _refined_rule_lines(runs) + _reference_rule_lines(runs)
    return L + ["", "Every strategy's final design is scored by this same rule (`codesign rescore`, score.json), "
                "whatever the strategy did during its search.", ""]


def _rule_of(r: dict[str, Any]) -> tuple[str, Any, Any] | None:
    """(rule text, K homotopy steps, verify_candidates) of a run's pooled score, or None."""
    sc = r.get("score")
    if not isinstance(sc, dict) or not sc.get("rule"):
        return None
    return str(sc["rule"]), sc.get("homotopy_steps"), sc.get("verify_candidates")


def _refined_rule_lines(runs: list[dict[str, Any]]) -> list[str]:
    """The rule's refined candidates (README "Scoring rule" 5), read from score.json
    (`rundata.refined_tried`: its rule text predates them); loud when only some runs tried them."""
    scored = [r for r in runs if score_states(r.get("score"))]
    tried = [r for r in scored if refined_tried(r)]
    if not tried:
        return []
    count = "" if len(tried) == len(scored) else f" ({len(tried)} of {len(scored)} scored runs; the others without)"
    return ["", f"**Refined candidates**{count}: each state's winner is also continued on the 2x mesh (warm, the "
            "refinement check's own solve) and brought back to the task mesh; a new local solution joins the "
            "candidates as `refined` and the rule picks again (`[score] refined_candidates`; the Verification "
            "section counts the states that gained one)."]


def _reference_rule_lines(runs: list[dict[str, Any]]) -> list[str]:
    """The reference stage (score.json's score.reference), and how many runs were scored with it."""
    scored = [r for r in runs if r.get("score")]
    rules: dict[tuple[str, Any, Any, Any], list[str]] = {}
    for r in scored:
        rule = _reference_rule_of(r)
        if rule is not None:
            rules.setdefault(rule, []).append(run_name(r))
    L = []
    for (text, model, n, fit), names in rules.items():
        count = "" if len(names) == len(scored) else f" ({len(names)} of {len(scored)} scored runs)"
        L.append(f"**Reference stage**{count}: {text}. Model {model}, reference_solves = {n}, screening fit {fit}.")
    missing = len(scored) - sum(map(len, rules.values()))
    if missing:
        L.append(f"**{missing} of {len(scored)} scored runs have no reference stage yet** (their score.json predates "
                 "it; marked in the table).")
    return [part for ln in L for part in ("", ln)]


def _reference_rule_of(r: dict[str, Any]) -> tuple[str, Any, Any, Any] | None:
    """(rule text, model, reference_solves, screening fit) of a run's reference stage, or None."""
    ref = reference_stage(r)
    if not ref.get("rule"):
        return None
    screen = ref.get("screen") or {}
    fit = (f"{' x '.join(map(str, screen.get('degree', [])))} over +-{screen.get('alpha_deg'):g} deg"
           if screen else "n/a")
    return str(ref["rule"]), ref.get("model"), ref.get("reference_solves"), fit
