"""Which bounds should the implicit gradient hold as active? dPhi_i/dw against differences.

For one task and NACA 4412: each state is solved at IPOPT tolerance `--tol` (the task's 1e-6
is what the strategies differentiate; 1e-10 is the gradient check's), then for each
threshold R of `codesign.inner.sensitivity.CLEAR_RATIO` (bounds with multiplier/distance above R
are equalities, below 1/R dropped, in between keep the barrier's curvature) the directional
derivative of that state's terminal cost along two random directions in w space is compared
with central differences of precise (tol 1e-10) warm solves. Prints the worst relative error
per state for each R, and how the bounds' ratios are spread.

    .venv/bin/python -P benchmarks/studies/active_set_threshold.py --task perching --tol 1e-6
    .venv/bin/python -P benchmarks/studies/active_set_threshold.py --task landing --tol 1e-10 --ratios 1e4 1e6 1e8
"""

from __future__ import annotations

import argparse

import numpy as np

from codesign import geometry
from codesign.inner import sensitivity as sens_module
from codesign.evaluator import Evaluator
from codesign.gradcheck import PRECISE_TOL
from codesign.inner.sensitivity import OCPSensitivity, complementarity_ratio

STEP = 1e-6  # central-difference step along a direction scaled to |w|


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--task", default="perching")
    ap.add_argument("--tol", type=float, default=1e-6, help="IPOPT tolerance of the differentiated solves")
    ap.add_argument("--ratios", nargs="+", type=float, default=[1e4, 1e5, 1e6, 1e7, 1e8])
    a = ap.parse_args()

    ev = Evaluator(a.task)
    rec = ev.evaluate(geometry.NACA4412, use_cache=False)
    w = np.asarray(rec.W, float).ravel()
    rng = np.random.default_rng(0)
    dirs = [rng.standard_normal(w.size) * np.maximum(np.abs(w), 1e-3 * np.abs(w).max()) for _ in range(2)]
    states = [np.asarray(x, float) for x in ev.task.ocp.initial_states]
    base = [ev.ocp.solve(w, x0, rec.solutions[i], warm=True, tol=a.tol) for i, x0 in enumerate(states)]

    def cost(i: int, wp: np.ndarray) -> float:
        s = ev.ocp.solve(wp, states[i], base[i], warm=True, tol=PRECISE_TOL)
        if not s.success:
            raise RuntimeError(f"state {i + 1}: precise solve failed ({s.status})")
        return s.terminal_cost

    fd = {(i, k): (cost(i, w + STEP * d) - cost(i, w - STEP * d)) / (2 * STEP)
          for i in range(len(states)) for k, d in enumerate(dirs)}
    sens = OCPSensitivity(ev.ocp)
    print(f"{a.task}, NACA 4412, differentiated solves at tol {a.tol:g}; worst relative error of "
          f"dPhi_i/dw . d over {len(dirs)} directions, per state")
    for ratio in a.ratios:
        sens_module.CLEAR_RATIO = ratio
        errs = [max(abs(sens.gradient(base[i], w).grad_w @ d - fd[(i, k)]) / abs(fd[(i, k)])
                    for k, d in enumerate(dirs)) for i in range(len(states))]
        print(f"  CLEAR_RATIO {ratio:8.0e}: " + "  ".join(f"state {i + 1} {e:.1e}" for i, e in enumerate(errs)))
    edges = [-np.inf, -6, -4, 0, 4, 5, 6, 8, np.inf]
    print("bounds per state by log10(multiplier/distance), bins " + " ".join(f"[{lo:g},{hi:g})" for lo, hi in zip(edges[:-1], edges[1:])))
    for i, s in enumerate(base):
        ratio = complementarity_ratio(s.lam_x, s.primal, *ev.ocp.bounds(s.x0))[0]
        counts = np.histogram(np.log10(np.maximum(ratio, 1e-300)), bins=edges)[0]
        print(f"  state {i + 1}: " + " ".join(str(c) for c in counts))


if __name__ == "__main__":
    main()
