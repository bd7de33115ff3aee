"""How many envelope nodes the surrogate fit and the envelope constraints need (issue #11).

    .venv/bin/python -P benchmarks/studies/envelope_nodes.py [--task perching] [--grids 32x32 32x16 ...]
        [--designs reports/runs] [--repeats 5]

The chain rule through the fit (NeuralFoil's backward pass over the envelope's node grid) is
linear in the number of nodes; the task files' 32 x 32 is the paper code's number, not a
requirement of the (20, 12) fit, which needs more than 20 x 12 nodes. For each node grid
(n_alpha x n_re, Chebyshev-Gauss, same envelope and degrees) and each design (NACA 4412 and
every `best_design.json` under --designs), it prints:

- the blended surrogate's held-out RMS errors (CL, relative CD, CM) against the `neuralfoil`
  package on the 40 x 40 held-out grid of `surrogate_fit.py`;
- the constraints' two envelope aggregates, mean confidence and mean L/D, and their change
  from the 32 x 32 grid and from a 64 x 64 reference of the same Chebyshev-weighted mean;
- the CPU s of `aerodynamics.design_gradients` (the chain rule: dPhi/dpsi and dg/dpsi), the
  grids alternated `--repeats` times in one process, minimum reported.

The acceptance rule (fixed before this script was first run): a grid replaces 32 x 32 if, on
every design, each held-out RMS error stays within the fit thresholds and within 10 % of the
32 x 32 grid's, and each aggregate moves by less than 1 % of its constraint bound (0.006 in
confidence, 0.025 in L/D) from the 32 x 32 grid's. Among the grids that pass, the one with the
fewest nodes.
"""

from __future__ import annotations

import argparse
import datetime as dt
import os
import shlex
import sys
import time
from pathlib import Path

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")
os.environ.setdefault("XLA_FLAGS", "--xla_cpu_multi_thread_eigen=false")

import jax  # noqa: E402
import numpy as np  # noqa: E402

from codesign.aero import aerodynamics
from codesign import geometry  # noqa: E402
from codesign.aero import surrogate as sg  # noqa: E402
from codesign.task import Task, load_task  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))   # benchmarks/, the maintained tool; also under -P
from surrogate_fit import THRESHOLDS, errors, held_out_grid, neuralfoil_reference  # noqa: E402

REFERENCE = (64, 64)
BASE = (32, 32)
RMS_TOLERANCE = 0.10                  # relative to the 32 x 32 grid's RMS error
AGGREGATE_TOLERANCE = {"confidence_mean": 0.006, "lift_to_drag_mean": 0.025}  # 1 % of the bounds


def parse_grid(text: str) -> tuple[int, int]:
    """'32x16' -> (32, 16)."""
    a, r = text.lower().split("x")
    return int(a), int(r)


def designs_from(root: Path | None) -> dict[str, np.ndarray]:
    """NACA 4412 and every final design under `root` (<task>/<strategy>/<seed>/best_design.json)."""
    out = {"naca4412": np.asarray(geometry.NACA4412, dtype=float)}
    if root is not None:
        for path in sorted(root.glob("*/*/*/best_design.json")):
            name = "/".join(path.parent.relative_to(root).parts)
            out[name] = geometry.load_design(path)
    return out


def measure(task: Task, design: np.ndarray, alpha_deg: np.ndarray, re: np.ndarray,
            ref: dict[str, np.ndarray]) -> dict[str, float]:
    """Held-out blend errors and envelope aggregates of one design on `task`'s grid."""
    W, _, summary = aerodynamics.task_maps(design, task)
    pred = sg.evaluate(np.asarray(W), np.deg2rad(alpha_deg), re, task.envelope, task.surrogate)
    e = errors(pred, ref)
    return {"rms_cl": e["rms_cl"], "rms_rel_cd": e["rms_rel_cd"], "rms_cm": e["rms_cm"],
            "confidence_mean": float(summary["confidence_mean"]),
            "lift_to_drag_mean": float(summary["lift_to_drag_mean"])}


def chain_rule_cpu(tasks: dict[tuple[int, int], Task], design: np.ndarray, repeats: int) -> dict:
    """Minimum CPU s of design_gradients per grid, the grids alternated in this process."""
    rng = np.random.default_rng(0)
    cot = rng.standard_normal(tasks[BASE].surrogate.n_coefficients)
    for t in tasks.values():                                   # compile outside the clock
        jax.block_until_ready(aerodynamics.design_gradients(design, t, cot))
    times: dict[tuple[int, int], list[float]] = {g: [] for g in tasks}
    for _ in range(repeats):
        for g, t in tasks.items():
            c0 = time.process_time()
            jax.block_until_ready(aerodynamics.design_gradients(design, t, cot))
            times[g].append(time.process_time() - c0)
    return {g: min(v) for g, v in times.items()}


def passes(row: dict[str, float], base: dict[str, float]) -> bool:
    """The acceptance rule of the module docstring, for one design."""
    for k, limit in THRESHOLDS.items():
        if row[k] > limit or row[k] > (1.0 + RMS_TOLERANCE) * base[k]:
            return False
    return all(abs(row[k] - base[k]) < tol for k, tol in AGGREGATE_TOLERANCE.items())


def design_block(name: str, design: np.ndarray, tasks: dict[tuple[int, int], Task], reference: Task,
                 held_out: tuple[np.ndarray, np.ndarray]) -> tuple[list[str], dict[tuple[int, int], dict]]:
    """Markdown lines of one design's table, and its rows per grid (with "passes")."""
    alpha_deg, re = held_out
    ref = neuralfoil_reference(alpha_deg, re, reference.surrogate.model_size, design)
    rows = {g: measure(t, design, alpha_deg, re, ref) for g, t in tasks.items()}
    fine = measure(reference, design, alpha_deg, re, ref)
    base = rows[BASE]
    lines = [f"### {name}", "",
             f"{REFERENCE[0]} x {REFERENCE[1]} reference: mean confidence {fine['confidence_mean']:.4f}, "
             f"mean L/D {fine['lift_to_drag_mean']:.4f}", "",
             "| grid | RMS CL | RMS rel CD | RMS CM | mean conf (d 32x32, d 64x64) "
             "| mean L/D (d 32x32, d 64x64) | passes |",
             "| --- | ---: | ---: | ---: | ---: | ---: | --- |"]
    for g, row in rows.items():
        row["passes"] = passes(row, base)
        agg = [f"{row[k]:.4f} ({row[k] - base[k]:+.1e}, {row[k] - fine[k]:+.1e})"
               for k in ("confidence_mean", "lift_to_drag_mean")]
        lines.append(f"| {g[0]}x{g[1]} | {row['rms_cl']:.4f} | {row['rms_rel_cd']:.4f} | {row['rms_cm']:.4f} | "
                     f"{agg[0]} | {agg[1]} | {'yes' if row['passes'] else 'no'} |")
    return lines + [""], rows


def summary(per_design: list[dict[tuple[int, int], dict]], cpu: dict[tuple[int, int], float],
            repeats: int) -> list[str]:
    """The table over every design: chain-rule CPU, worst changes from 32 x 32, verdict."""
    lines = [f"Over {len(per_design)} designs; chain rule CPU s at NACA 4412, min of {repeats}, the grids "
             "alternated in one process:", "",
             "| grid | nodes | chain rule CPU s | ratio to 32x32 | worst RMS increase (CL, rel CD, CM) "
             "| worst abs change of mean conf, mean L/D | designs that fail the rule |",
             "| --- | ---: | ---: | ---: | --- | --- | ---: |"]
    for g in cpu:
        rms = [max(0.0, max(d[g][k] / d[BASE][k] - 1.0 for d in per_design)) for k in THRESHOLDS]
        agg = [max(abs(d[g][k] - d[BASE][k]) for d in per_design) for k in AGGREGATE_TOLERANCE]
        fails = sum(not d[g]["passes"] for d in per_design)
        lines.append(f"| {g[0]}x{g[1]} | {g[0] * g[1]} | {cpu[g]:.3f} | {cpu[g] / cpu[BASE]:.2f} | "
                     f"{rms[0]:+.1%}, {rms[1]:+.1%}, {rms[2]:+.1%} | {agg[0]:.1e}, {agg[1]:.1e} | {fails} |")
    smaller = [g for g in cpu if g[0] * g[1] < BASE[0] * BASE[1] and all(d[g]["passes"] for d in per_design)]
    if smaller:
        g = min(smaller, key=lambda g: g[0] * g[1])
        return lines + ["", f"Fewest nodes that pass on every design: {g[0]} x {g[1]}."]
    return lines + ["", f"No smaller grid passes on every design: keep {BASE[0]} x {BASE[1]}."]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--task", default="perching")
    ap.add_argument("--grids", nargs="+", default=["32x32", "32x24", "32x16", "24x16", "32x13"])
    ap.add_argument("--designs", type=Path, default=None,
                    help="directory of bench runs whose best_design.json files are measured too")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--out", type=Path, default=None, help="also write the output to this markdown file")
    args = ap.parse_args(argv)

    task = load_task(args.task)
    grids = [parse_grid(g) for g in args.grids]
    if BASE not in grids:
        grids.insert(0, BASE)
    tasks = {g: task.with_overrides(n_alpha=g[0], n_re=g[1]) for g in grids}
    reference = task.with_overrides(n_alpha=REFERENCE[0], n_re=REFERENCE[1])
    held_out = held_out_grid(task.envelope)
    designs = designs_from(args.designs)

    command = " ".join([".venv/bin/python -P benchmarks/studies/envelope_nodes.py", *map(shlex.quote, sys.argv[1:])])
    lines = ["# Envelope nodes: fit error, constraint aggregates and chain-rule CPU per node grid", "",
             f"`{command}`, {dt.datetime.now(dt.timezone.utc):%Y-%m-%d %H:%M} UTC, task {task.name}; "
             "the rule is in the script's docstring.", ""]
    per_design = []
    for name, design in designs.items():
        block, rows = design_block(name, design, tasks, reference, held_out)
        print("\n".join(block), flush=True)
        lines += block
        per_design.append(rows)
    tail = summary(per_design, chain_rule_cpu(tasks, designs["naca4412"], args.repeats), args.repeats)
    print("\n".join(tail))
    if args.out is not None:
        args.out.write_text("\n".join(lines + tail) + "\n")
        print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
