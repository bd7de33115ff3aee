"""Does mesh sequencing pay for the cold starts? CPU and optimum per number of levels.

    .venv/bin/python -P benchmarks/studies/cold_levels.py [--tasks perching landing] [--levels 1 2 3]

For each task and each `cold_levels` (1: the task's mesh solved directly; L: solved on
meshes with 2^(L-1), ..., 1 times fewer segments per step, each level started from the one
before), NACA 4412's two cold starts (simulated glide, flat-plate continuation) are solved
for every initial state (`Evaluator.cold_candidates`). Prints per state each start's OCP
objective, terminal cost and CPU s, and per (task, levels) the total cold CPU.
"""

from __future__ import annotations

import argparse

import numpy as np

from codesign.aero import aerodynamics
from codesign import geometry
from codesign.evaluator import Evaluator
from codesign.task import load_task


def cold_levels(task_name: str, levels: int) -> None:
    task = load_task(task_name).with_overrides(cold_levels=levels)
    ev = Evaluator(task)
    W = np.asarray(aerodynamics.task_maps(geometry.NACA4412, task)[0]).ravel()
    total = 0.0
    lines = []
    for i, x0 in enumerate(task.ocp.initial_states):
        candidates = ev.cold_candidates(W, np.asarray(x0, dtype=float))
        total += sum(c.cpu_s for c, _ in candidates)
        lines.append(f"  state {i + 1}: " + "; ".join(
            f"{path} objective {c.objective:.2f}, terminal {c.terminal_cost:.2f}, {c.cpu_s:.1f} s" if c.success
            else f"{path} {c.status}, {c.cpu_s:.1f} s" for c, path in candidates))
    print(f"{task_name}, cold_levels = {levels}: cold CPU {total:.1f} s", flush=True)
    print("\n".join(lines), flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--tasks", nargs="+", default=["perching", "landing"])
    ap.add_argument("--levels", nargs="+", type=int, default=[1, 2, 3])
    a = ap.parse_args()
    for t in a.tasks:
        for levels in a.levels:
            cold_levels(t, levels)


if __name__ == "__main__":
    main()
