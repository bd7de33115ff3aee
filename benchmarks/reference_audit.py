"""Where the winners under NeuralFoil fail their own audit: the numbers behind the checks.

    .venv/bin/python -P benchmarks/reference_audit.py reports/runs/landing/cmaes/seed1 [more cells]

score.json keeps only the pass/fail of each reference-stage audit (`score.reference.states[]`:
local error, open-loop replay, NeuralFoil as the wing). This re-runs that same audit
(`Verifier.audit_state(..., model="reference")`, no solve) on a cell's saved winners under
NeuralFoil (scored_reference_solutions.npz) and prints, per state, the largest scaled local
error, its state component, interval and step, and the replay's change, beside the threshold.
Nothing is written; the figures back reports/NOTES.md "The regenerated bench (issue #25)".
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np

from codesign.bench.journal import load_solutions
from codesign.bench.rescore import SCORE, SCORED_REFERENCE
from codesign.report.rundata import fmt, worst_local_error
from codesign.task import load_task
from codesign.inner.verify import Verifier


def audit_cell(cell: Path) -> None:
    """Print the reference-stage audit of one cell's winners under NeuralFoil."""
    score = json.loads((cell / SCORE).read_text())
    task = load_task(score["task"])
    design = np.asarray(score["final_record"]["design"], dtype=float)
    sols = load_solutions(cell / SCORED_REFERENCE)
    v = Verifier(task)
    states = score["score"]["reference"]["states"]
    print(f"{cell}: local error <= {task.verify.local_error_max:g}, |replay change| <= {task.verify.replay_change_max:.0%}")
    for i, (sol, st) in enumerate(zip(sols, states)):
        t0 = time.process_time()
        a = v.audit_state(i, design, None, sol, refine=False, model="reference")
        err, worst = worst_local_error(asdict(a))
        replay = float("nan") if a.replay_change is None else 100 * a.replay_change
        print(f"  state {i + 1} ({st['source']}; saved verdict {'pass' if st.get('verified') else 'fail'}): "
              f"local error {'n/a' if err is None else f'{err:.2e}'} in {worst} at interval "
              f"{a.local_error_worst_interval} (h {fmt(a.local_error_worst_h, 4)} s), replay change {replay:+.2f} %"
              + (f", {a.error}" if a.error else "") + ", "
              f"passed {a.passed} ({time.process_time() - t0:.1f} CPU s)", flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("cells", nargs="+", type=Path, help="cell directories <runs>/<task>/<strategy>/seed<k>")
    for cell in ap.parse_args().cells:
        audit_cell(cell)


if __name__ == "__main__":
    main()
