"""The figures of issue #37 for re-scored cells: the ranked Phi before and after the refinement rule.

    .venv/bin/python -P benchmarks/refined_cells.py --before reports --after /tmp/scratch/reports \\
        perching/fixed/seed0 perching/cmaes/seed2 perching/nested/seed2 landing/fixed/seed0

Reads two bench directories' score.json of the same cells (`--before`: the committed bench, scored
by the rule before issue #37; `--after`: a scratch copy re-scored by `codesign rescore --cell`) and
prints, per cell: Phi under NeuralFoil before and after, the verified states, the reference stage's
CPU s before and after; per state of the ranked stage: the winner's source, its terminal cost before
and after, the mesh it ended on (intervals, smallest step), its local error, replay change and the
continued 2x solve's change of its terminal cost, the refinement's passes and CPU; or why the state
has no verified winner. Nothing is solved and nothing is written.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any


def _pct(x: Any) -> str:
    return "n/a" if x is None else f"{100 * x:+.2f} %"


def _num(x: Any, nd: int = 4) -> str:
    return "n/a" if x is None else f"{x:.{nd}f}"


def _stage(score: dict[str, Any]) -> dict[str, Any]:
    return (score.get("score") or {}).get("reference") or {}


def cell_lines(before: dict[str, Any], after: dict[str, Any], label: str) -> list[str]:
    """The lines of one cell."""
    b, a = _stage(before), _stage(after)
    ok = sum(bool(s.get("verified")) for s in a.get("states") or [])
    lines = [f"{label}: Phi under NeuralFoil {_num(before.get('phi_reference'))} -> {_num(after.get('phi_reference'))}"
             f" ({ok} of {len(a.get('states') or [])} states verified); reference stage {b.get('cpu_s', 0):.0f} -> "
             f"{a.get('cpu_s', 0):.0f} CPU s ({a.get('cpu_s', 0) / max(b.get('cpu_s', 1), 1e-9):.2f}x); cell "
             f"{before.get('cpu_s', 0):.0f} -> {after.get('cpu_s', 0):.0f} CPU s"]
    def errors(passes: list[dict[str, Any]]) -> str:
        return ", ".join(f"{p['local_error_max']:.1e}" for p in passes if p.get("local_error_max") is not None)

    for sb, sa in zip(b.get("states") or [], a.get("states") or []):
        k = sa.get("index", 0) + 1
        if sa.get("winner") is None:
            lines.append(f"  state {k}: no verified winner: {sa.get('reason')} (before: {_num(sb.get('terminal_cost'))})")
            continue
        w = sa["candidates"][sa["winner"]]
        res = w.get("resolution") or {}
        ref = res.get("refinement") or {}
        passes = ref.get("passes") or []
        mesh = res.get("mesh") or {}
        lines.append(
            f"  state {k}: {w['source']}: {_num(sb.get('terminal_cost'))} -> {_num(sa.get('terminal_cost'))} "
            f"({_pct(sa['terminal_cost'] / sb['terminal_cost'] - 1 if sb.get('terminal_cost') else None)}); mesh "
            f"{mesh.get('intervals')} intervals, smallest step {_num(mesh.get('smallest_step_s'), 5)} s; local error "
            f"{res.get('local_error_max', float('nan')):.2e}; replay {_pct(res.get('replay_change'))}; 2x "
            f"{_pct(res.get('refined_change'))} ({res.get('refined_iterations')} it, {res.get('refined_cpu_s') or 0:.0f} s); "
            f"{len(passes) - 1} passes ({' -> '.join(str(p['intervals']) for p in passes)}; worst errors "
            f"{errors(passes)}), "
            f"solves {ref.get('solve_cpu_s') or 0:.0f} s, errors {ref.get('error_cpu_s') or 0:.0f} s")
    return lines


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--before", type=Path, required=True, help="bench directory scored before (reports)")
    ap.add_argument("--after", type=Path, required=True, help="bench directory re-scored by the new rule")
    ap.add_argument("cells", nargs="+", help="task/strategy/seedK")
    args = ap.parse_args()
    for label in args.cells:
        before = json.loads((args.before / "runs" / label / "score.json").read_text())
        after = json.loads((args.after / "runs" / label / "score.json").read_text())
        print("\n".join(cell_lines(before, after, label)), flush=True)


if __name__ == "__main__":
    main()
