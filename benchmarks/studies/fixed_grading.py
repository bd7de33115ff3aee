"""The alternative to adaptive refinement that issue #37 asks to measure beside it: one finer start.

    .venv/bin/python -P benchmarks/studies/fixed_grading.py reports/runs/perching/cmaes/seed2 [more cells]

A fixed start grading applied to every design: the task mesh with its first `--first` intervals split
into `--split` pieces each (neighbours graded to within 2x, `codesign.inner.mesh.graded`). For each state of a
cell, the committed winner under NeuralFoil (scored_reference_solutions.npz, the rule before issue #37)
is continued on that mesh under NeuralFoil (`Verifier.solve_on`, the refinement's own continuation) and
audited with NeuralFoil as the wing (`Verifier.audit_state`: local error, replay; `--refine` adds the
continued 2x check): whether one fixed mesh resolves it, at what CPU. Printed per state; nothing is
written. The adaptive rule's figures for the same cells come from `benchmarks/refined_cells.py`.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from codesign.inner import mesh as meshes
from codesign.bench.journal import load_solutions
from codesign.bench.rescore import SCORE, SCORED_REFERENCE
from codesign.task import load_task
from codesign.inner.verify import Verifier


def fixed_mesh(ratios: np.ndarray, first: int, split: int) -> np.ndarray:
    """The task mesh with its first `first` intervals split into `split` each, neighbours graded."""
    counts = np.ones(len(ratios), dtype=int)
    counts[:first] = split
    return meshes.split(ratios, meshes.graded(counts, ratios, 2.0))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("cells", nargs="+", type=Path, help="cell directories <runs>/<task>/<strategy>/seed<k>")
    ap.add_argument("--first", type=int, default=8, help="intervals split at the start (default 8)")
    ap.add_argument("--split", type=int, default=4, help="pieces each (default 4)")
    ap.add_argument("--refine", action="store_true", help="also the continued 2x check")
    args = ap.parse_args()
    for cell in args.cells:
        score = json.loads((cell / SCORE).read_text())
        task = load_task(score["task"])
        design = np.asarray(score["final_record"]["design"], dtype=float)
        v = Verifier(task)
        ratios = fixed_mesh(meshes.task_mesh(task), args.first, args.split)
        print(f"{cell}: fixed mesh of {len(ratios)} intervals (the first {args.first} of the task mesh's "
              f"{len(meshes.task_mesh(task))} split into {args.split}, graded)", flush=True)
        for i, sol in enumerate(load_solutions(cell / SCORED_REFERENCE)):
            t0 = time.process_time()
            fine = v.solve_on(ratios, sol, "reference", design, None)
            solve = time.process_time() - t0
            if not fine.success:
                print(f"  state {i + 1}: the solve failed ({fine.status}, {solve:.0f} CPU s)", flush=True)
                continue
            a = v.audit_state(i, design, None, fine, refine=args.refine, model="reference")
            two = "" if not args.refine else f", 2x {100 * (a.refined_change or np.nan):+.2f} %"
            print(f"  state {i + 1}: terminal cost {sol.terminal_cost:.4f} -> {fine.terminal_cost:.4f}; local error "
                  f"{a.local_error_max:.2e} at t = {a.local_error_worst_time:.3f} s; replay "
                  f"{100 * a.replay_change:+.2f} %{two}; resolved {a.resolved}; solve {fine.iterations} it "
                  f"{solve:.0f} CPU s, audit {time.process_time() - t0 - solve:.0f} CPU s", flush=True)


if __name__ == "__main__":
    main()
