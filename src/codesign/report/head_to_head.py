"""The head-to-head sections of results.md ('<challenger> against <reference>: CPU s to the same Phi', or
mean OCP objective): per `rundata.HEAD_TO_HEAD` pair present, each run's final best-so-far value and the
CPU s at which the other strategy reaches it.

Reads the two strategies' runs' trace.csv (`rundata.head_to_head`), not the pooled score.
"""

from __future__ import annotations

from typing import Any

from .rundata import HEAD_TO_HEAD, fmt, head_to_head, to_float
from .text import cpu_cell


def head_to_head_lines(runs: list[dict[str, Any]]) -> list[str]:
    """Per `HEAD_TO_HEAD` pair present: each run's final best-so-far Phi (or mean OCP objective)
    and the CPU s at which the other strategy reaches it (issue #13: nested-sqp against
    nested-Adam; issue #24: simultaneous against nested, on the mean OCP objective)."""
    L = []
    for chal, ref, value, target in HEAD_TO_HEAD:
        frame = head_to_head(runs, chal, ref, value)
        if frame.empty:
            continue
        what = "Phi" if value == "phi" else "mean OCP objective"
        L += [f"## {chal} against {ref}: CPU s to the same {what}", "",
              f"From the two runs' traces (each run's own best-so-far feasible {what} under the task surrogate, "
              f"not the pooled score). Target: {chal} reaches {ref}'s final {what} in at most "
              f"{'a third' if abs(target - 1 / 3) < 1e-12 else 'a fifth' if abs(target - 0.2) < 1e-12 else f'{target:g} x'} "
              f"of the CPU s {ref} took to reach it. 'not reached': never within the run's budget.", "",
              f"| task | seed | {ref}'s final {what} (reached at) | {chal}'s final {what} (reached at) | "
              f"{chal} reaches {ref}'s final at | {chal}'s time / {ref}'s (target <= {target:.2f}) | "
              f"{ref} reaches {chal}'s final at |", "| --- | ---: | ---: | ---: | ---: | ---: | ---: |"]
        for _, r in frame.iterrows():
            ratio = r["chal_to_ref"] / r["ref_cpu"] if r["ref_cpu"] > 0 else float("nan")
            L.append(f"| {r['task']} | {int(r['seed'])} | {fmt(r['ref_final'])} ({cpu_cell(r['ref_cpu'])}) | "
                     f"{fmt(r['chal_final'])} ({cpu_cell(r['chal_cpu'])}) | {cpu_cell(r['chal_to_ref'])} | "
                     f"{fmt(to_float(ratio), 2)} | {cpu_cell(r['ref_to_chal'])} |")
        L.append("")
    return L
