"""Where the evaluator's time goes: fit, cold and warm OCP solves, whole evaluations.

    .venv/bin/python benchmarks/ocp_timing.py [--tasks perching landing] [--paper] [--out reports]

For each task, at the task file's settings: the surrogate fit (NeuralFoil on the envelope
plus least squares), one cold OCP solve per initial state (simulated-glide start), one
warm solve per state after a small design step (0.5 % of each Kulfan weight, seeded), and
the Evaluator's cold and warm 4-OCP evaluations. `--paper` repeats the OCP part at the paper
code's settings (N = 111, degree 25 x 25, 32 x 32 xxxlarge samples) for comparison with its
~21 s per perching solve. CPU seconds by time.process_time; one process, one thread.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from codesign.aero import aerodynamics
from codesign import geometry
from codesign.evaluator import Evaluator
from codesign.inner.ocp import GliderOCP
from codesign.task import Task, load_task

PAPER_CODE_SOLVE_S = 21.0  # measured on this kind of machine (shared/MEASUREMENTS.md)


def step_design(seed: int = 0, scale: float = 0.005) -> np.ndarray:
    rng = np.random.default_rng(seed)
    d = geometry.NACA4412.copy()
    d[:17] += scale * np.abs(d[:17]) * rng.standard_normal(17)
    return d


def time_ocp(task: Task, label: str) -> dict[str, float]:
    t0 = time.process_time()
    ocp = GliderOCP(task)
    ocp.prepare()
    build = time.process_time() - t0
    W0 = np.asarray(aerodynamics.task_maps(geometry.NACA4412, task)[0]).ravel()
    t0 = time.process_time()
    W1 = np.asarray(aerodynamics.task_maps(step_design(), task)[0]).ravel()
    fit = time.process_time() - t0
    cold, warm, it_c, it_w, ok = [], [], [], [], []
    for x0 in task.ocp.initial_states:
        s = ocp.solve(W0, x0)
        cold.append(s.cpu_s); it_c.append(s.iterations); ok.append(s.success)
        w = ocp.solve(W1, x0, s, warm=True)
        warm.append(w.cpu_s); it_w.append(w.iterations); ok.append(w.success)
    r = {"build_s": build, "fit_s": fit, "cold_mean_s": float(np.mean(cold)), "cold_max_s": float(np.max(cold)),
         "warm_mean_s": float(np.mean(warm)), "warm_max_s": float(np.max(warm)),
         "cold_iters": float(np.mean(it_c)), "warm_iters": float(np.mean(it_w)),
         "per_iter_ms": 1000 * float(np.sum(cold) / max(1, np.sum(it_c))), "all_converged": all(ok)}
    print(f"{label:34} build {build:5.1f} s | fit {fit:5.2f} s | cold solve {r['cold_mean_s']:6.2f} s "
          f"(max {r['cold_max_s']:.2f}, {r['cold_iters']:.0f} it, {r['per_iter_ms']:.1f} ms/it) | "
          f"warm solve {r['warm_mean_s']:5.2f} s (max {r['warm_max_s']:.2f}, {r['warm_iters']:.0f} it) | "
          f"converged {all(ok)}", flush=True)
    return r


def time_evaluator(task: Task) -> dict[str, float]:
    ev = Evaluator(task)
    t0 = time.process_time()
    rec = ev.evaluate(geometry.NACA4412)
    cold = time.process_time() - t0
    t0 = time.process_time()
    rec2 = ev.evaluate(step_design(), start=rec)
    warm = time.process_time() - t0
    print(f"{task.name:9} evaluator (4 OCPs): cold {cold:6.2f} s (Phi {rec.cost:.3f}) | warm {warm:5.2f} s "
          f"(Phi {rec2.cost:.3f}, iters {[s.iterations for s in rec2.states]}) | setup {ev.compile_cpu_s:.1f} s",
          flush=True)
    return {"eval_cold_s": cold, "eval_warm_s": warm, "phi": rec.cost, "phi_step": rec2.cost}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--tasks", nargs="+", default=["perching", "landing"])
    ap.add_argument("--paper", action="store_true", help="also at the paper code's settings")
    ap.add_argument("--out", default=None, help="write ocp_timing.md here")
    a = ap.parse_args()
    lines = ["# OCP and evaluator timing", "", f"`benchmarks/ocp_timing.py {'--paper' if a.paper else ''}`, "
             + time.strftime("%Y-%m-%d") + ", CPU seconds (time.process_time), one thread.", "",
             "| task | settings | fit s | cold solve s (mean / max) | cold iters | ms / iter | warm solve s (mean / max) | warm iters | eval cold s | eval warm s |",
             "| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
    for name in a.tasks:
        task = load_task(name)
        r = time_ocp(task, f"{name} (task file: N={task.ocp.horizon}, deg {task.surrogate.degree_alpha}x{task.surrogate.degree_re})")
        e = time_evaluator(task)
        lines.append(f"| {name} | task file | {r['fit_s']:.2f} | {r['cold_mean_s']:.2f} / {r['cold_max_s']:.2f} | "
                     f"{r['cold_iters']:.0f} | {r['per_iter_ms']:.1f} | {r['warm_mean_s']:.2f} / {r['warm_max_s']:.2f} | "
                     f"{r['warm_iters']:.0f} | {e['eval_cold_s']:.1f} | {e['eval_warm_s']:.2f} |")
        if a.paper:
            pt = task.with_overrides(horizon=111, degree_alpha=25, degree_re=25, model_size="xxxlarge",
                                     n_alpha=32, n_re=32)
            r = time_ocp(pt, f"{name} (paper code: N=111, deg 25x25)")
            lines.append(f"| {name} | paper code's N=111, 25x25 | {r['fit_s']:.2f} | {r['cold_mean_s']:.2f} / {r['cold_max_s']:.2f} | "
                         f"{r['cold_iters']:.0f} | {r['per_iter_ms']:.1f} | {r['warm_mean_s']:.2f} / {r['warm_max_s']:.2f} | "
                         f"{r['warm_iters']:.0f} | | |")
            if name == "perching":
                print(f"  paper code ~{PAPER_CODE_SOLVE_S:.0f} s per perching solve: cold speed-up "
                      f"{PAPER_CODE_SOLVE_S / r['cold_mean_s']:.1f}x, warm {PAPER_CODE_SOLVE_S / r['warm_mean_s']:.0f}x")
    if a.out:
        Path(a.out).mkdir(parents=True, exist_ok=True)
        (Path(a.out) / "ocp_timing.md").write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
