"""A full nested co-design run per task: Phi at start and end, constraints, iterations.

    .venv/bin/python benchmarks/nested.py [--budget-cpu 900] [--tasks perching landing] [--out reports]

Runs the nested strategy through the runner (so the budget, the trace and the final cold
re-evaluation are the same as in `make bench`) into <out>/nested_runs/<task>/seed<k>/ (apart
from the bench's cells under <out>/runs/, which it would otherwise replace), then writes
<out>/nested.md and <out>/nested_airfoils.png (NACA 4412 against each task's final design).
"""

from __future__ import annotations

import argparse
import csv
import json
import time
from pathlib import Path

import numpy as np

from codesign import geometry
from codesign.bench import runner


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--budget-cpu", type=float, default=900.0)
    ap.add_argument("--tasks", nargs="+", default=["perching", "landing"])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default="reports")
    a = ap.parse_args()
    out = Path(a.out)
    rows, designs = [], {}
    for task in a.tasks:
        d = out / "nested_runs" / task / f"seed{a.seed}"
        res = runner.run("nested", task, a.budget_cpu, a.seed, d)
        trace = list(csv.DictReader(open(d / "trace.csv")))
        log = [json.loads(line) for line in open(d / "strategy_log.jsonl")] if (d / "strategy_log.jsonl").is_file() else []
        phi0 = float(trace[0]["phi"]) if trace and trace[0]["phi"] else float("nan")
        fin = res.final
        phi1 = fin.cost if fin is not None and fin.ok else float("nan")
        c = fin.constraints if fin is not None else {}
        skipped = sum(len(e.get("skipped_states", [])) for e in log)
        rows.append((task, phi0, phi1, 100 * (1 - phi1 / phi0), len(log), res.cpu_used_s, c, fin.feasible if fin else None, skipped))
        designs[task] = None if fin is None else fin.design
        print(f"{task:9} Phi {phi0:.3f} -> {phi1:.3f} ({100 * (1 - phi1 / phi0):.1f} % lower), {len(log)} iterations, "
              f"{res.cpu_used_s:.0f} CPU s, feasible {fin.feasible if fin else None}, constraints {c}", flush=True)
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(len(designs), 1, figsize=(7, 2.4 * len(designs)), squeeze=False)
    for ax, (task, des) in zip(axes[:, 0], designs.items()):
        c0 = geometry.coordinates(geometry.NACA4412)
        ax.plot(c0[:, 0], c0[:, 1], "k--", lw=1, label="start: NACA 4412")
        if des is not None:
            c1 = geometry.coordinates(des)
            ax.plot(c1[:, 0], c1[:, 1], "C3", label="end: nested")
        ax.set_aspect("equal")
        ax.set_title(f"{task}: airfoil at the start and the end of the nested run")
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "nested_airfoils.png", dpi=110)
    lines = ["# Nested co-design runs (Adam on the augmented Lagrangian, implicit gradients)", "",
             f"`benchmarks/nested.py --budget-cpu {a.budget_cpu:g}`, {time.strftime('%Y-%m-%d')}, seed {a.seed}; "
             "end Phi is the runner's cold re-evaluation of the best feasible design.", "",
             "| task | Phi start (NACA 4412) | Phi end | reduction | iterations | CPU s | mean confidence | mean L/D | thickness margin | TE | feasible | skipped state-iterations |",
             "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | --- | ---: |"]
    for t, p0, p1, red, it, cpu, c, feas, sk in rows:
        lines.append(f"| {t} | {p0:.3f} | {p1:.3f} | {red:.1f} % | {it} | {cpu:.0f} | {c.get('confidence_mean', np.nan):.3f} | "
                     f"{c.get('lift_to_drag_mean', np.nan):.3f} | {c.get('thickness_margin_min', np.nan):.4f} | "
                     f"{c.get('te_thickness', np.nan):.5f} | {feas} | {sk} |")
    lines += ["", "Paper: 29.5 % (perching, 19.06 -> 13.43) and 28.4 % (landing, 182.94 -> 131.01).", "",
              "![airfoils](nested_airfoils.png)"]
    (out / "nested.md").write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
