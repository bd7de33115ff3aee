"""At what budget does a search's best-so-far stop falling? (issue #23's last question)

    .venv/bin/python -P benchmarks/budget_flat.py RUN_DIR [RUN_DIR ...] [--fall 1e-3 5e-3] [--window 0.3]
    .venv/bin/python -P benchmarks/budget_flat.py reports/runs/*/nested*/seed*   # the committed bench

For each run directory (a `codesign run --out` directory, finished or stopped: its trace.csv
is read as written), prints the evaluations, the CPU s of the last one, the best-so-far Phi
(under the search's model, the task surrogate) at 300 CPU s and at the end, and per `--fall`
level the budget from which the curve is flat (and how much it fell over its last window): the smallest B such that at B and at every later
evaluation B' the best-so-far fell by at most that fraction over the last `--window` of [0, B']
(`codesign.report.rundata.flat_from`; "still falling" when it falls over the last window at its end).
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np
import pandas as pd

from codesign.report import rundata


def summary(run: Path, falls: list[float], window: float) -> dict:
    cpu, best = rundata.best_curve(rundata.read_trace(run / "trace.csv"))
    fall = f"fall over the last {window:.0%}"
    if not len(cpu):
        return {"run": str(run), "evaluations": 0, "cpu_end": math.nan, "best_300": math.nan, "best_end": math.nan,
                fall: math.nan, **{f"flat from (fall <= {f:g})": math.nan for f in falls}}
    end = float(best[-1])
    # how much it still fell over the run's last window (relative to its end value)
    before = float(rundata.best_at(cpu, best, [cpu[-1] * (1.0 - window)])[0])
    row = {"run": str(run), "evaluations": len(cpu), "cpu_end": float(cpu[-1]),
           "best_300": float(rundata.best_at(cpu, best, [300.0])[0]), "best_end": end,
           fall: (before - end) / abs(end)}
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
    frame["cpu_end"] = frame["cpu_end"].map(lambda v: rundata.fmt(v, 1))
    frame[["best_300", "best_end"]] = frame[["best_300", "best_end"]].map(lambda v: rundata.fmt(v, 2))
    fall = f"fall over the last {a.window:.0%}"
    frame[fall] = frame[fall].map(lambda v: f"{rundata.fmt(100 * v)} %")
    print("| " + " | ".join(frame.columns) + " |")
    print("| --- | " + " | ".join(["---:"] * (len(frame.columns) - 1)) + " |")
    for row in frame.astype(str).itertuples(index=False):
        print("| " + " | ".join(row) + " |")


if __name__ == "__main__":
    main()
