"""One simultaneous step at NACA 4412, and what it costs beside a nested step's solves.

    .venv/bin/python -P benchmarks/studies/joint_nlp.py [--tasks perching landing] [--radii 0.25 1]
        [--variants frozen first-order] [--out reports]

For each task, one Evaluator, a cold evaluation of NACA 4412 (the start of every strategy) and
its linearisation (`aerodynamics.design_linearisation`); then for each variant of the joint NLP
(`codesign.inner.joint_nlp.JointNLP`: "frozen", the default, the step basis at the start's flow and
the step's change of the wing coefficients lifted as variables; "first-order", the basis expanded
to first order in the flow; "first-order-inline", that change written into each point's lifting
constraint instead of lifted) its
build (one-off, outside any budget) and, per trust-region radius (SEARCH_SPREAD units), one
joint solve from NACA 4412's solutions: IPOPT iterations, CPU s split into the Hessian, the
constraint Jacobian and the rest (mostly MUMPS), the predicted decrease of the mean OCP
objective, and the step's warm evaluation (fresh fit, 4 warm solves from the joint
trajectories: the actual decrease, and the ratio). Beside it, the same design evaluated warm
from NACA 4412's own solutions, i.e. what a nested step pays for its 4 solves there.
Everything of one task runs in one process, so the ratios are side by side (the machine is
shared: compare ratios, not absolute seconds). Prints one table per task and writes
<out>/joint_nlp.md.
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from codesign.aero import aerodynamics as aero
from codesign.aero import constraints as cons
from codesign import geometry
from codesign.evaluator import Evaluator
from codesign.inner.joint_nlp import JointNLP
from codesign.task import load_task

#: variant -> JointNLP options: the step's change of the wing coefficients lifted as variables or
#: not; the step basis to first order in the flow about the start, or frozen at the start's flow
VARIANTS = {"frozen": {"lift_step": True, "first_order": False},
            "first-order": {"lift_step": True, "first_order": True},
            "first-order-inline": {"lift_step": False, "first_order": True}}


def task_rows(name: str, radii: list[float], variants: list[str]) -> list[str]:
    task = load_task(name)
    ev = Evaluator(task)
    psi = geometry.NACA4412
    cold = ev.evaluate(psi)
    m0 = cold.objective
    t0 = time.process_time()
    W, J, g, G = aero.design_linearisation(psi, task)
    cpu_lin = time.process_time() - t0
    lower, upper = task.design_box()
    rows = [f"### {name}", "",
            f"NACA 4412 cold: mean OCP objective {m0:.4f}, Phi {cold.cost:.4f}, {cold.cpu_s:.1f} CPU s; "
            f"linearisation (W, dW/dpsi, g, dg/dpsi) {cpu_lin:.2f} CPU s.", "",
            "| variant | build CPU s | radius | joint iterations | joint CPU s | Hessian | Jacobian | rest | "
            "predicted decrease | step's warm evaluation CPU s | actual decrease | ratio | nested's 4 warm solves "
            "at the same design, CPU s |",
            "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
    for variant in variants:
        t0 = time.process_time()
        nlp = JointNLP(ev.ocp, len(task.ocp.initial_states), geometry.N_PARAMS, len(cons.CONSTRAINT_NAMES),
                       **VARIANTS[variant])
        nlp.prepare()
        build = time.process_time() - t0
        for r in radii:
            spread = r * geometry.SEARCH_SPREAD
            lo, hi = np.minimum(np.maximum(lower - psi, -spread), 0), np.maximum(np.minimum(upper - psi, spread), 0)
            js = nlp.solve(W, J, g, G, cold.solutions, lo, hi, rho=1e4)
            st = nlp._ipopt(None).stats()
            hess, jac = st.get("t_proc_nlp_hess_l", 0.0), st.get("t_proc_nlp_jac_g", 0.0)
            new = np.clip(psi + np.clip(js.d, lo, hi), lower, upper)
            step = ev.evaluate(new, start=replace(cold, solutions=js.solutions), use_cache=False)
            nested = ev.evaluate(new, start=cold, use_cache=False)
            actual = m0 - step.objective
            pred = m0 - js.model
            line = (f"| {variant} | {build:.1f} | {r:g} | {js.iterations} ({js.status}) | {js.cpu_s:.1f} | {hess:.1f} | "
                    f"{jac:.1f} | {js.cpu_s - hess - jac:.1f} | {pred:.3f} | {step.cpu_s:.1f} | {actual:.3f} | "
                    f"{actual / pred if pred > 0 else float('nan'):.2f} | {nested.cpu_s:.1f} |")
            print(line, flush=True)
            rows.append(line)
    return rows + [""]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tasks", nargs="+", default=["perching", "landing"])
    ap.add_argument("--radii", nargs="+", type=float, default=[0.25, 1.0])
    ap.add_argument("--variants", nargs="+", choices=sorted(VARIANTS), default=["frozen", "first-order"])
    ap.add_argument("--out", type=Path, default=Path("reports"))
    args = ap.parse_args()
    command = ("benchmarks/studies/joint_nlp.py --tasks " + " ".join(args.tasks) + " --radii "
               + " ".join(f"{r:g}" for r in args.radii) + " --variants " + " ".join(args.variants))
    lines = ["# One simultaneous step at NACA 4412", "", f"Made by `.venv/bin/python -P {command}` "
             f"({time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}). See the script's docstring for the columns.", ""]
    for name in args.tasks:
        lines += task_rows(name, args.radii, args.variants)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "joint_nlp.md").write_text("\n".join(lines))
    print(f"wrote {args.out / 'joint_nlp.md'}")


if __name__ == "__main__":
    main()
