"""At what budget does a search's best-so-far stop falling? (issue #23's last question)

    .venv/bin/python -P benchmarks/budget_flat.py RUN_DIR [RUN_DIR ...] [--fall 1e-3 5e-3] [--window 0.3]
    .venv/bin/python -P benchmarks/budget_flat.py reports/runs/*/nested*/seed*   # the committed bench

For each run directory (a `codesign run --out` directory, finished or stopped: its trace.csv
is read as written), prints the evaluations, the CPU s of the last one, the best-so-far Phi
(under the search's model, the task surrogate) at 300 CPU s and at the end, and per `--fall`
level the budget from which the curve is flat (and how much it fell over its last window): the smallest B such that at B and at every later
evaluation B' the best-so-far fell by at most that fraction over the last `--window` of [0, B']
(`codesign.rundata.flat_from`; "still falling" when it falls over the last window at its end).
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np
import pandas as pd

from codesign import rundata


def summary(run: Path, falls: list[float], window: float) -> dict:
    cpu, best = rundata.best_curve(rundata.read_trace(run / "trace.csv"))
    row = {"run": str(run), "evaluations": len(cpu), "cpu_end": float(cpu[-1]) if len(cpu) else math.nan,
           "best_300": float(rundata.best_at(cpu, best, [300.0])[0]) if len(cpu) else math.nan,
           "best_end": float(best[-1]) if len(best) else math.nan}
    # how much it still fell over the run's last window (relative to its end value)
    last = float(rundata.best_at(cpu, best, [cpu[-1] * (1.0 - window)])[0]) if len(cpu) else math.nan
    row[f"fall over the last {window:.0%}"] = (last - row["best_end"]) / abs(row["best_end"]) if len(cpu) else math.nan
    for f in falls:
        row[f"flat from (fall <= {f:g})"] = rundata.flat_from(cpu, best, f, window)
    return row


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("runs", nargs="+", type=Path)
    ap.add_argument("--fall", nargs="+", type=float, default=[1e-3, 5e-3])
    ap.add_argument("--window", type=float, default=0.3)
    a = ap.parse_args()
    missing = [str(r) for r in a.runs if not (r / "trace.csv").is_file()]
    if missing:
        raise SystemExit(f"error: no trace.csv in {', '.join(missing)}")
    frame = pd.DataFrame([summary(r, a.fall, a.window) for r in a.runs])
    flat = [c for c in frame.columns if c.startswith("flat")]
    frame[flat] = frame[flat].map(lambda v: "still falling" if np.isnan(v) else f"{v:.0f}")
    for c in ("cpu_end", "best_300", "best_end"):
        frame[c] = frame[c].map(lambda v: f"{v:.1f}" if c == "cpu_end" else f"{v:.4g}")
    fall = f"fall over the last {a.window:.0%}"
    frame[fall] = frame[fall].map(lambda v: f"{100 * v:.2f} %")
    print("| " + " | ".join(frame.columns) + " |")
    print("| --- | " + " | ".join(["---:"] * (len(frame.columns) - 1)) + " |")
    for row in frame.astype(str).itertuples(index=False):
        print("| " + " | ".join(row) + " |")


if __name__ == "__main__":
    main()
