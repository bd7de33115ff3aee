"""The refinement check on the two states issue #25 names, three ways.

    .venv/bin/python -P benchmarks/studies/refinement_states.py

Perching Fixed state 1 and nested state 3 of the Hermite-Simpson bench (the committed scored
solutions, kept in tests/data with their designs; the task file as it was then: Hermite-Simpson
60 x 4, 3 cold levels, the envelope fit). Each is re-solved on the 2x mesh (a) as the check did
before issue #25, cold options from the interpolated primal; (b) the same after re-converging the
state on the task mesh first; (c) continued, warm from the interpolated primal and bound
multipliers (`Verifier.refined_solve`, the check since issue #25). Printed: objective and terminal
cost, their relative changes, IPOPT iterations and CPU s.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from codesign.evaluator import Evaluator
from codesign.bench.journal import load_solutions
from codesign.inner.ocp import refine_primal
from codesign.task import load_task
from codesign.inner.verify import Verifier

DATA = Path(__file__).resolve().parents[2] / "tests" / "data"
#: the perching task file's values before issue #25 (its fingerprint is checked against the runs')
OLD_PERCHING = dict(transcription="hermite-simpson", segments=4, cold_levels=3, cold_degree=0,
                    fit_alpha_deg=0.0, fit_n_alpha=0, degree_alpha=20)


def main() -> None:
    task = load_task("perching").with_overrides(**OLD_PERCHING)
    ev = Evaluator(task)
    v = Verifier(task, ev.ocp)
    for name, st in json.loads((DATA / "refinement_states.json").read_text()).items():
        if task.fingerprint() != st["task_fingerprint"]:
            raise SystemExit(f"{name}: task fingerprint {task.fingerprint()} != the run's {st['task_fingerprint']}")
        W, _, _ = ev.design_maps(np.asarray(st["design"]))
        sol = load_solutions(DATA / f"{name}.npz")[0]
        again = ev.ocp.solve(W, sol.x0, sol, warm=True)
        ways = {"(a) cold from the solution": lambda: v.fine.solve(W, sol.x0, v.fine.fill_lifted(refine_primal(ev.ocp, v.fine, sol.primal), W)),
                "(b) cold after re-converging": lambda: v.fine.solve(W, sol.x0, v.fine.fill_lifted(refine_primal(ev.ocp, v.fine, again.primal), W)),
                "(c) continued (the check)": lambda: v.refined_solve(W, sol)}
        print(f"{st['cell']} state {st['state']}: objective {sol.objective:.4f}, terminal cost {sol.terminal_cost:.4f}")
        for label, solve in ways.items():
            t0 = time.process_time()
            f = solve()
            cpu = time.process_time() - t0
            if not f.success:
                print(f"  {label}: {f.status} ({f.iterations} it, {cpu:.1f} s)")
                continue
            print(f"  {label}: objective {f.objective:.4f} ({f.objective / sol.objective - 1:+.2e}), terminal cost "
                  f"{f.terminal_cost:.4f} ({100 * (f.terminal_cost / sol.terminal_cost - 1):+.2f} %), {f.iterations} it, "
                  f"{cpu:.1f} s", flush=True)


if __name__ == "__main__":
    main()
