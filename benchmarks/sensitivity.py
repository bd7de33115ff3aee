"""Cost of the implicit gradient against the forward solve, and its growth with the horizon.

    .venv/bin/python benchmarks/sensitivity.py [--horizons 25 50 100 200] [--dense-max 100] [--out reports]

For each horizon N (perching, initial state 2, NACA 4412): a cold solve, then a warm solve
after a small design step (the forward solve a gradient-based strategy pays per iteration),
then dPhi/dw by the three adjoint solvers of codesign.inner.sensitivity (banded = the O(N)
method, sparse LU = the second path, dense LU = the baseline), and their log-log slopes.
The chain rule through the fit (dw/dpsi, N-independent) is timed once. CPU seconds.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from codesign.aero import aerodynamics
from codesign import geometry
from codesign.inner.ocp import GliderOCP
from codesign.inner.sensitivity import OCPSensitivity
from codesign.task import load_task


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--horizons", nargs="+", type=int, default=[25, 50, 100, 200])
    ap.add_argument("--dense-max", type=int, default=100, help="largest N for the dense baseline")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--out", default=None)
    a = ap.parse_args()
    base = load_task("perching")
    x0 = np.array(base.ocp.initial_states[1])
    psi1 = geometry.NACA4412.copy()
    psi1[:8] *= 1.003
    rows = []
    for N in a.horizons:
        task = base.with_overrides(horizon=N, initial_states=[list(x0)], max_cpu_time=900.0, max_iter=3000)
        ocp = GliderOCP(task)
        ocp.prepare()
        W0 = np.asarray(aerodynamics.task_maps(geometry.NACA4412, task)[0]).ravel()
        W1 = np.asarray(aerodynamics.task_maps(psi1, task)[0]).ravel()
        cold = ocp.solve(W0, x0)
        warm = ocp.solve(W1, x0, cold, warm=True) if cold.success else cold
        if not warm.success:
            print(f"N={N:4d}  skipped: {'cold' if not cold.success else 'warm'} solve failed ({warm.status})", flush=True)
            continue
        sens = OCPSensitivity(ocp)
        times, grads = {}, {}
        for m in ("banded", "sparse", "dense"):
            if m == "dense" and N > a.dense_max:
                continue
            best = np.inf
            for _ in range(a.repeats if m != "dense" else 1):
                r = sens.gradient(warm, W1, m)
                best = min(best, r.cpu_s)
            times[m], grads[m] = best, r.grad_w
        agree = max(np.max(np.abs(grads[m] - grads["banded"])) / np.max(np.abs(grads["banded"])) for m in grads)
        rows.append((N, cold.cpu_s, cold.iterations, warm.cpu_s, warm.iterations, times, agree, r.kkt_size,
                     warm.success and cold.success))
        print(f"N={N:4d}  KKT {r.kkt_size:6d}  cold {cold.cpu_s:6.2f} s ({cold.iterations} it)  warm {warm.cpu_s:5.2f} s "
              f"({warm.iterations} it)  gradient: " + "  ".join(f"{m} {t:.3f} s" for m, t in times.items())
              + f"  | banded/warm {times['banded'] / warm.cpu_s:.2f}  | solvers agree to {agree:.1e}", flush=True)
    slopes = {}
    Ns = np.log([r[0] for r in rows])
    for m in ("banded", "sparse", "dense"):
        pts = [(np.log(r[0]), np.log(r[5][m])) for r in rows if m in r[5]]
        if len(pts) >= 2:
            x, y = map(np.array, zip(*pts))
            slopes[m] = float(np.polyfit(x, y, 1)[0])
    x = Ns
    slopes["warm forward"] = float(np.polyfit(x, np.log([r[3] for r in rows]), 1)[0])
    print("log-log slopes (time ~ N^slope): " + ", ".join(f"{k} {v:.2f}" for k, v in slopes.items()))
    task = base
    W = aerodynamics.task_maps(geometry.NACA4412, task)[0]
    aerodynamics.design_gradients(geometry.NACA4412, task, np.ones(np.asarray(W).shape))
    t0 = time.process_time()
    [np.asarray(x) for x in aerodynamics.design_gradients(geometry.NACA4412, task, np.ones(np.asarray(W).shape))]
    chain = time.process_time() - t0
    print(f"chain rule through the fit (dPhi/dw -> dPhi/dpsi, plus dg/dpsi): {chain:.2f} s per design (N-independent)")
    if a.out:
        lines = ["# Implicit gradient: cost and horizon scaling", "",
                 f"`benchmarks/sensitivity.py`, {time.strftime('%Y-%m-%d')}, perching state 2, NACA 4412 "
                 "(+0.3 % upper weights for the warm solve), CPU seconds (best of 3 for banded/sparse).", "",
                 "| N | KKT size | cold solve s | warm solve s (iters) | banded s | sparse s | dense s | banded / warm | solvers agree |",
                 "| ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
        for N, c, ci, w, wi, t, ag, n, ok in rows:
            lines.append(f"| {N} | {n} | {c:.2f} | {w:.2f} ({wi}) | {t['banded']:.3f} | {t['sparse']:.3f} | "
                         f"{t.get('dense', float('nan')):.3f} | {t['banded'] / w:.2f} | {ag:.1e} |")
        lines += ["", "Log-log slopes: " + ", ".join(f"{k} {v:.2f}" for k, v in slopes.items()) + ".",
                  f"Chain rule through the fit: {chain:.2f} s per design, independent of N."]
        Path(a.out).mkdir(parents=True, exist_ok=True)
        (Path(a.out) / "sensitivity.md").write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
