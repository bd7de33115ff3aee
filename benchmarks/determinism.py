"""Deterministic strategies give the same numbers twice: each run twice, compared bit for bit.

The bench runs a strategy marked `deterministic` (fixed, sequential: the seed is unused) on
one seed only. (The nested family, nested, nested-sqp, nested-inexact and simultaneous, takes a
seeded start since issue #25, `geometry.seeded_start`, and runs on every seed: seeds 0 and 1
differ there by design.) This shows why that is enough: for each task, each such strategy is
driven twice through ask/tell (seeds 0 and 1, two fresh instances, one Evaluator whose record
cache is emptied in between, so the second run solves everything again) for up to
`--requests` evaluations, and every asked design and every returned Phi are compared exactly.
The runner's CPU budget only decides where such a run stops, never what it asks. Writes
<out>/determinism.md.

    .venv/bin/python -P benchmarks/determinism.py --out reports
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any

import numpy as np

from codesign import strategies as strat
from codesign.evaluator import Evaluator
from codesign.bench.executor import SerialExecutor

DEFAULT = ("fixed", "sequential")


def drive(name: str, ev: Evaluator, seed: int, requests: int) -> list[tuple[np.ndarray, float]]:
    """(design, Phi) of every evaluation a fresh strategy asks for, up to `requests`."""
    ev.clear_cache()
    s = strat.create(name, ev.task, seed=seed)
    ex, out = SerialExecutor(ev), []
    while len(out) < requests:
        reqs = s.ask()
        if not reqs:
            break
        reqs = reqs[: requests - len(out)]
        recs = ex.map(reqs)
        s.tell(reqs, recs)
        out += [(np.asarray(r.design), float(r.cost)) for r in recs]
    return out


def compare(a: list[tuple[np.ndarray, float]], b: list[tuple[np.ndarray, float]]) -> dict[str, Any]:
    same_designs = len(a) == len(b) and all(np.array_equal(x[0], y[0]) for x, y in zip(a, b))
    same_phi = len(a) == len(b) and all(x[1] == y[1] or (np.isnan(x[1]) and np.isnan(y[1])) for x, y in zip(a, b))
    return {"n": (len(a), len(b)), "designs": same_designs, "phi": same_phi,
            "phis": [round(x[1], 6) for x in a]}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--tasks", nargs="+", default=["perching", "landing"])
    p.add_argument("--strategies", nargs="+", default=list(DEFAULT))
    p.add_argument("--requests", type=int, default=4, help="evaluations per run (default 4)")
    p.add_argument("--out", default="reports")
    a = p.parse_args()
    rows = []
    for task in a.tasks:
        ev = Evaluator(task)
        for name in a.strategies:
            if getattr(strat.available()[name], "uses_gradient", False):
                ev.prepare_gradient()
            t0 = time.process_time()
            first, second = drive(name, ev, 0, a.requests), drive(name, ev, 1, a.requests)
            r = {"task": task, "strategy": name, **compare(first, second), "cpu_s": time.process_time() - t0}
            print(r, flush=True)
            rows.append(r)
    lines = ["# Deterministic strategies, run twice", "",
             f"`.venv/bin/python -P benchmarks/determinism.py --requests {a.requests} --out {a.out}`, "
             f"{time.strftime('%Y-%m-%d %H:%M %Z')}. Each strategy driven twice (seeds 0 and 1, fresh "
             "instances, the Evaluator's cache emptied in between) for up to "
             f"{a.requests} evaluations; designs and Phi compared exactly (bit for bit).", "",
             "| task | strategy | evaluations (run 1, run 2) | same designs | same Phi | Phi of run 1 | CPU s (both) |",
             "| --- | --- | --- | --- | --- | --- | --- |"]
    for r in rows:
        lines.append(f"| {r['task']} | {r['strategy']} | {r['n'][0]}, {r['n'][1]} | {'yes' if r['designs'] else 'NO'} | "
                     f"{'yes' if r['phi'] else 'NO'} | {', '.join(f'{v:.4f}' for v in r['phis'])} | {r['cpu_s']:.0f} |")
    Path(a.out, "determinism.md").write_text("\n".join(lines) + "\n")
    print(f"wrote {Path(a.out, 'determinism.md')}")


if __name__ == "__main__":
    main()
