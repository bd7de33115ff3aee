"""IPOPT options for the nested method's warm solves: iterations and CPU over real design steps.

    .venv/bin/python -P benchmarks/warm_options.py [--task perching] [--steps 6]
        [--variants base mu1e-3 monotone ...]

Replays the first `--steps` upper iterations of the committed nested run
(reports/runs/<task>/nested/seed0/evaluations.jsonl): for each initial state, a cold solve
at the first design, then warm solves from design k to k+1, each from the last converged
solution, under the task file's IPOPT options changed by one variant. Prints per state the
warm iteration counts, then the total warm CPU, iterations, ms per iteration and the last
terminal costs. Variants run one per process (`--variants` runs them one after the other).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]

#: Each variant: IPOPT options over the warm solver's (and, for the linear-solver options,
#: the cold solver's too, so both solves of a state see the same factorisation).
VARIANTS: dict[str, dict[str, Any]] = {
    "base": {},
    "mu1e-3": {"mu_init": 1e-3},
    "monotone": {"mu_strategy": "monotone"},
    "monotone1e-4": {"mu_strategy": "monotone", "mu_init": 1e-4},
    "probing": {"mu_oracle": "probing"},
    "push1e-3": {"warm_start_bound_push": 1e-3, "warm_start_mult_bound_push": 1e-3,
                 "warm_start_slack_bound_push": 1e-3},
    "pivot_amd": {"mumps_pivot_order": 0},
    "pivot_metis": {"mumps_pivot_order": 5},
    "fill": {},  # no option: the lifted z, c are recomputed for the new design first
    "primal": {},  # no option: the previous primal only, solved with the cold options (no multipliers)
}
LINEAR_SOLVER = ("pivot_amd", "pivot_metis")


def replay(task_name: str, variant: str, steps: int) -> None:
    from codesign import constraints
    from codesign import ocp as ocpmod
    from codesign.ocp import GliderOCP
    from codesign.task import load_task

    task = load_task(task_name)
    path = ROOT / "reports" / "runs" / task_name / "nested" / "seed0" / "evaluations.jsonl"
    rows = [json.loads(line) for line in path.read_text().splitlines()]
    if len(rows) <= steps:
        raise SystemExit(f"error: {path} has {len(rows)} evaluations, fewer than --steps + 1 = {steps + 1}")
    designs = [np.array(json.loads(r["row"]["design"])) for r in rows[:steps + 1]]
    Ws = [np.asarray(constraints.design_maps(d, task)[0]).ravel() for d in designs]
    ocpmod.IPOPT_WARM = {**ocpmod.IPOPT_WARM, **VARIANTS[variant]}
    if variant in LINEAR_SOLVER:
        ocpmod.IPOPT_COLD = {**ocpmod.IPOPT_COLD, **VARIANTS[variant]}
    ocp = GliderOCP(task)
    iterations, cpu, last = 0, 0.0, []
    for i, x0 in enumerate(task.ocp.initial_states):
        sol = ocp.solve(Ws[0], x0)
        counts = []
        for k in range(1, steps + 1):
            start = dataclasses.replace(sol, primal=ocp.fill_lifted(sol.primal, Ws[k])) if variant == "fill" else sol
            new = ocp.solve(Ws[k], x0, start, warm=variant != "primal")
            counts.append(new.iterations if new.success else f"{new.iterations} failed")
            iterations += new.iterations
            cpu += new.cpu_s
            sol = new if new.success else sol
        last.append(round(sol.terminal_cost, 3))
        print(f"{variant}: state {i + 1} warm iterations {counts}", flush=True)
    print(f"{task_name} {variant}: warm solves {cpu:.2f} CPU s, {iterations} iterations, "
          f"{1000 * cpu / max(iterations, 1):.1f} ms / iteration, last terminal costs {last}", flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--task", default="perching")
    ap.add_argument("--steps", type=int, default=6)
    ap.add_argument("--variants", nargs="+", default=["base"], choices=sorted(VARIANTS))
    ap.add_argument("--one", default=None, help=argparse.SUPPRESS)  # a child process's variant
    a = ap.parse_args()
    if a.one:
        replay(a.task, a.one, a.steps)
        return
    for v in a.variants:  # one process each: the module-level option tables stay clean
        subprocess.run([sys.executable, "-P", __file__, "--task", a.task, "--steps", str(a.steps), "--one", v],
                       check=True)


if __name__ == "__main__":
    main()
