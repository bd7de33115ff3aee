"""CPU s for one run to reach another's final best-so-far Phi or mean OCP objective.

    .venv/bin/python -P benchmarks/head_to_head.py CHALLENGER_RUN REFERENCE_RUN [--value objective|phi]

The report's head-to-head (`rundata.head_to_head`) over two run directories of any age: a
trace written before trace.csv had its `objective` column gets it from the run's journal
(evaluations.jsonl: each record's mean OCP objective over its states, when every state
converged), so the committed bench's nested runs can be raced on the objective too. Prints
each run's final best-so-far (feasible rows only) and when it was first reached, the CPU s at
which each reaches the other's, and the challenger's time over the reference's.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from codesign.bench import journal
from codesign.report import rundata


def trace(run: Path) -> list[dict[str, str]]:
    """The run's trace rows, with the mean OCP objective filled in from its journal if missing."""
    rows = rundata.read_trace(run / "trace.csv")
    if rows and "objective" in rows[0]:
        return rows
    objectives = {}
    for entry in journal.read_json_lines(run / "evaluations.jsonl"):
        states = entry["record"]["states"]
        ok = states and all(s["converged"] and s["objective"] is not None for s in states)
        objectives[str(entry["eval"])] = f"{np.mean([s['objective'] for s in states]):.10g}" if ok else ""
    return [{**row, "objective": objectives.get(row["eval"], "")} for row in rows]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("challenger", type=Path)
    ap.add_argument("reference", type=Path)
    ap.add_argument("--value", choices=sorted(rundata.CURVES), default="objective")
    args = ap.parse_args()
    curve = rundata.CURVES[args.value]
    (cc, cb), (rc, rb) = curve(trace(args.challenger)), curve(trace(args.reference))
    if not len(cb) or not len(rb):
        raise SystemExit("a run has no feasible row with that value")
    c_final, r_final = float(cb[-1]), float(rb[-1])
    c_to_r, r_to_c = rundata.first_reach(cc, cb, r_final), rundata.first_reach(rc, rb, c_final)
    r_cpu = rundata.first_reach(rc, rb, r_final)
    print(f"value: {args.value}")
    print(f"reference  {args.reference}: final {r_final:.6g} first at {r_cpu:.1f} CPU s; "
          f"reaches the challenger's final at {r_to_c:.1f} s")
    print(f"challenger {args.challenger}: final {c_final:.6g} first at {rundata.first_reach(cc, cb, c_final):.1f} "
          f"CPU s; reaches the reference's final at {c_to_r:.1f} s")
    print(f"challenger's time / reference's: {c_to_r / r_cpu:.2f}" if r_cpu > 0 else "reference's time is 0")


if __name__ == "__main__":
    main()
