"""Does the transcription tell the truth? Re-simulate each optimal control on a fine grid.

For each task and initial state, the cold OCP solution of a design (NACA 4412, or designs
given with --design) is replayed open loop: the control is the Hermite-Simpson quadratic
through (u_k, u_mid, u_k+1) on each interval, the dynamics are integrated by RK4 with
`--substeps` steps per interval, the wing coefficients come from the same surrogate. The
terminal state and the terminal cost of the simulation are compared with the solver's.
A large gap means the optimiser exploits discretisation error (a flare inside one long
interval, say), and its cost is not a cost the glider can fly. Writes <out>/mesh_check.md.

    .venv/bin/python -P benchmarks/mesh_check.py --out reports [--design reports/runs/landing/nested/seed0/best_design.json]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from codesign import geometry
from codesign import glider as gl
from codesign.evaluator import Evaluator


def simulate(ev: Evaluator, sol, W: np.ndarray, substeps: int, restart: bool = False) -> np.ndarray:
    """RK4 replay of `sol` (node/midpoint controls, time steps). Open loop from x0 (returns the
    final state, (7,)), or, with `restart`, each interval from the solver's own node state
    (returns the (N, 7) end-of-interval states: the local, per-interval error)."""
    p, ocp = ev.task.glider, ev.ocp
    ends = []

    def f(x: np.ndarray, u: float) -> np.ndarray:
        fl = gl.wing_flow(p, x)
        z = np.array([fl.alpha, np.log10(gl.reynolds(p, fl.speed, p.c_w))])
        c = np.asarray(ocp.aero_fn(z, W)).ravel()
        return np.array(gl.dynamics(p, x, u, (c[0], c[1], c[2])), dtype=float)

    x = np.array(sol.x0, dtype=float)
    for k, h in enumerate(sol.h):
        if restart:
            x = np.array(sol.X[k], dtype=float)
        ua, um, ub = sol.U[k], sol.Um[k], sol.U[k + 1]

        def u(s: float) -> float:  # quadratic through (0, ua), (1/2, um), (1, ub)
            return ua * (1 - s) * (1 - 2 * s) + 4 * um * s * (1 - s) + ub * s * (2 * s - 1)

        dt = h / substeps
        for j in range(substeps):
            s0 = j / substeps
            k1 = f(x, u(s0))
            k2 = f(x + 0.5 * dt * k1, u(s0 + 0.5 / substeps))
            k3 = f(x + 0.5 * dt * k2, u(s0 + 0.5 / substeps))
            k4 = f(x + dt * k3, u(s0 + 1.0 / substeps))
            x = x + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        ends.append(x)
    return np.array(ends) if restart else x


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--tasks", nargs="+", default=["perching", "landing"])
    ap.add_argument("--design", nargs="*", default=[], help="best_design.json files (task taken from each)")
    ap.add_argument("--substeps", type=int, default=40)
    ap.add_argument("--out", default="reports")
    a = ap.parse_args()
    cases = [(t, "NACA 4412", geometry.NACA4412) for t in a.tasks]
    for path in a.design:
        import json
        d = json.loads(Path(path).read_text())
        cases.append((d.get("task"), f"{d.get('strategy', '?')} ({path})", geometry.load_design(path)))
    lines = ["# Mesh check: solver's terminal state vs an RK4 replay of its control", "",
             f"`benchmarks/mesh_check.py`, RK4 with {a.substeps} sub-steps per interval, the same surrogate, "
             f"{time.strftime('%Y-%m-%d %H:%M %Z')}.", "",
             "| task | design | state | solver terminal cost | replayed terminal cost | terminal state gap (open loop) | "
             "largest one-interval gap | largest h (s) |",
             "| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: |"]
    evaluators: dict[str, Evaluator] = {}
    for task, label, design in cases:
        ev = evaluators.setdefault(task, Evaluator(task))
        rec = ev.evaluate(design)
        Q = np.diag(np.asarray(ev.task.ocp.Q, dtype=float))
        for i, sol in enumerate(rec.solutions):
            if sol is None or not sol.success:
                lines.append(f"| {task} | {label} | {i + 1} | failed | | | |")
                continue
            xs = simulate(ev, sol, rec.W, a.substeps)
            e = xs - ev.ocp.target(sol.x0)
            replayed = float(e @ Q @ e)
            gap = np.abs(xs - sol.X[-1])
            local = np.abs(simulate(ev, sol, rec.W, a.substeps, restart=True) - sol.X[1:])
            k, j = np.unravel_index(int(local.argmax()), local.shape)
            lines.append(f"| {task} | {label} | {i + 1} | {sol.terminal_cost:.3f} | {replayed:.3f} | "
                         f"{gap.max():.3g} (state {int(gap.argmax())}) | {local.max():.3g} (state {j}, "
                         f"interval {k + 1}, h {sol.h[k]:.3f}) | {sol.h.max():.3f} |")
            print(lines[-1], flush=True)
    lines += ["", "State index: 0 x, 1 z, 2 theta, 3 phi, 4 xdot, 5 zdot, 6 thetadot (m, rad, m/s, rad/s).",
              "Open loop: from x0 with the solver's control; errors grow through the unstable glide,",
              "so this is an upper bound. One interval: each interval restarted from the solver's node",
              "state: the transcription's local error, independent of that growth."]
    path = Path(a.out) / "mesh_check.md"
    path.write_text("\n".join(lines) + "\n")
    print(path)


if __name__ == "__main__":
    main()
