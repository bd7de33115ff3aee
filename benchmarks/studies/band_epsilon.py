"""The band's epsilon and the continued refinement check, on NACA 4412 (issue #25).

    .venv/bin/python -P benchmarks/studies/band_epsilon.py [--tasks perching landing] [--out reports]

For each task (one process each, side by side), NACA 4412's two cold candidates per state
(`Evaluator.cold_candidates`) are re-solved on the 2x mesh by the verifier's continued solve
(`Verifier.refined_solve`: warm from the interpolated primal and bound multipliers) and, for
comparison, by the check as it was before issue #25 (cold options from the interpolated primal).
Printed and written to `<out>/band_epsilon.md`: per candidate its objective J and terminal
cost, and for each refined solve its iterations and the relative changes of J and of the terminal
cost. A refined solve *continued* the solution when its terminal cost moved by at most the task's
`[verify] refinement_change_max`; over those, delta = max |J_2x / J - 1| is the mesh's
resolution of the objective, and epsilon = 2 delta (two objectives each known to delta can swap
order on a finer mesh), rounded up to two significant digits: the `[score] band_objective_rtol`
the task files carry.
"""

from __future__ import annotations

import argparse
import math
import multiprocessing as mp
import time
from pathlib import Path
from typing import Any

import numpy as np

from codesign.aero import aerodynamics
from codesign import geometry
from codesign.evaluator import Evaluator
from codesign.task import load_task
from codesign.inner.verify import Verifier


def study(task_name: str) -> list[dict[str, Any]]:
    """One row per (state, cold candidate) of NACA 4412 on `task_name`'s committed task file."""
    task = load_task(task_name)
    ev = Evaluator(task)
    ver = Verifier(task, ev.ocp)
    W = np.asarray(aerodynamics.task_maps(geometry.NACA4412, task)[0]).ravel()
    rows = []
    for i, x0 in enumerate(task.ocp.initial_states):
        for sol, path in ev.cold_candidates(W, np.asarray(x0, dtype=float)):
            row: dict[str, Any] = {"task": task_name, "state": i + 1, "source": path, "ok": bool(sol.success),
                                   "J": sol.objective, "phi": sol.terminal_cost}
            if sol.success:
                for tag, solve in (("continued", lambda s: ver.refined_solve(W, s)),
                                   ("cold", lambda s: ver.fine.solve(W, s.x0, ver.fine.fill_lifted(
                                       _refined_primal(ver, s), W)))):
                    t0 = time.process_time()
                    fine = solve(sol)
                    row[tag] = {"status": fine.status, "ok": bool(fine.success), "iterations": fine.iterations,
                                "cpu_s": time.process_time() - t0,
                                "dJ": fine.objective / sol.objective - 1 if fine.success else None,
                                "dphi": fine.terminal_cost / sol.terminal_cost - 1 if fine.success else None}
            print(row, flush=True)
            rows.append(row)
    return rows


def _refined_primal(ver: Verifier, sol: Any) -> np.ndarray:
    from codesign.inner.ocp import refine_primal
    return refine_primal(ver.ocp, ver.fine, sol.primal)


def _cell(r: dict[str, Any] | None) -> str:
    if r is None:
        return "n/a"
    if not r["ok"]:
        return f"{r['status']} ({r['iterations']} it)"
    return f"{r['dJ']:+.2e} / {100 * r['dphi']:+.2f} % ({r['iterations']} it, {r['cpu_s']:.1f} s)"


def epsilon(rows: list[dict[str, Any]], limit: float) -> tuple[float, dict[str, Any]]:
    """(epsilon, the row of delta): 2 max |dJ| over the continued solves that kept their terminal
    cost within `limit`, rounded up to two significant digits."""
    kept = [r for r in rows if r.get("continued", {}).get("ok") and abs(r["continued"]["dphi"]) <= limit]
    worst = max(kept, key=lambda r: abs(r["continued"]["dJ"]))
    e = 2 * abs(worst["continued"]["dJ"])
    scale = 10 ** (math.floor(math.log10(e)) - 1)
    return math.ceil(e / scale) * scale, worst


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--tasks", nargs="+", default=["perching", "landing"])
    ap.add_argument("--out", default="reports")
    a = ap.parse_args()
    with mp.get_context("spawn").Pool(min(2, len(a.tasks))) as pool:
        rows = [r for part in pool.map(study, a.tasks) for r in part]
    limit = min(load_task(t).verify.refinement_change_max for t in a.tasks)
    eps, worst = epsilon(rows, limit)
    L = ["# The band's epsilon and the continued refinement check (issue #25)", "",
         f"Command: `.venv/bin/python -P benchmarks/studies/band_epsilon.py --tasks {' '.join(a.tasks)} --out {a.out}` "
         "(the committed task files; NACA 4412, both cold candidates of every state).", "",
         "Each refined solve on the 2x mesh: relative change of the objective J / of the terminal cost "
         "(IPOPT iterations, CPU s). *continued*: the check since issue #25 (`Verifier.refined_solve`, warm from "
         "the interpolated primal and bound multipliers); *cold*: the check before it (cold options from the "
         "interpolated primal).", "",
         "| task | state | candidate | J | terminal cost | continued | cold |", "| --- | ---: | --- | ---: | ---: | --- | --- |"]
    for r in rows:
        L.append(f"| {r['task']} | {r['state']} | {r['source']} | " + (f"{r['J']:.4f} | {r['phi']:.4f}" if r["ok"] else "failed | ")
                 + f" | {_cell(r.get('continued'))} | {_cell(r.get('cold'))} |")
    kept = sum(1 for r in rows if r.get("continued", {}).get("ok") and abs(r["continued"]["dphi"]) <= limit)
    conv = sum(1 for r in rows if r.get("continued", {}).get("ok"))
    cold_kept = sum(1 for r in rows if r.get("cold", {}).get("ok") and abs(r["cold"]["dphi"]) <= limit)
    L += ["", f"Continued solves converged: {conv} of {sum(r['ok'] for r in rows)}; terminal cost within "
          f"{limit:.0%}: {kept} (cold: {cold_kept}).",
          f"delta = max |dJ| over those = {abs(worst['continued']['dJ']):.3g} ({worst['task']} state {worst['state']}, "
          f"{worst['source']}); **epsilon = 2 delta, rounded up to two significant digits = {eps:.2g}**.", ""]
    Path(a.out).mkdir(parents=True, exist_ok=True)
    (Path(a.out) / "band_epsilon.md").write_text("\n".join(L))
    print("\n".join(L))


if __name__ == "__main__":
    main()
