"""Where one nested upper iteration's CPU goes, at the task files' (verified) mesh.

    .venv/bin/python -P benchmarks/iteration_profile.py [--tasks perching landing] [--iterations 6]
        [--variant NAME KEY=VALUE ...] [--no-score] [--out reports]

For each task and each variant (the task file as it is, "task file", plus every `--variant`:
a name and task overrides, e.g. `--variant float32 nf_precision=float32`), one fresh
Evaluator and:

- setup: the Evaluator's build (solvers, JAX maps, flat-plate starts) and the gradient
  machinery's build (`Evaluator.prepare_gradient`), both one-off and outside any budget;
- a cold evaluation of NACA 4412 (both cold starts, every state) and a standalone score
  (`codesign.bench.scoring`: cold starts + design homotopy), the population methods' and the
  final score's unit of work;
- `--iterations` upper iterations of the nested strategy (ask / evaluate with gradient /
  tell, driven here exactly as the runner drives it). Iteration 0 starts cold; the table
  gives the median of iterations 1.. (warm from the previous iterate) split into the fit
  (NeuralFoil over the envelope + least squares), the warm OCP solves, the adjoints, the
  chain rule through the fit, and the rest (overhead: the strategy's step, bookkeeping).

Variants of one task run one after the other in the same process, so their ratios are
measured side by side (the machine is shared: compare ratios, not absolute seconds).
Prints one block per (task, variant) and writes <out>/iteration_profile.md.
"""

from __future__ import annotations

import argparse
import resource
import time
from pathlib import Path
from statistics import median
from typing import Any

import numpy as np

from codesign import geometry
from codesign import strategies
from codesign.evaluator import Evaluator
from codesign.bench.scoring import Scorer
from codesign.task import load_task

#: Targets of issue #11 (CPU s on the 2-core machine).
TARGETS = {"perching": {"iteration": 1.0}, "landing": {"iteration": 0.7},
           "cold": 8.0, "warm": 0.6, "score": 20.0, "chain": 0.3}


def parse_value(text: str) -> Any:
    """A --variant value: int, float, true/false, or the string itself."""
    low = text.lower()
    if low in ("true", "false"):
        return low == "true"
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    return text


def nested_iterations(ev: Evaluator, iterations: int) -> list[dict[str, float]]:
    """Drive the nested strategy for `iterations` upper iterations; one row of CPU s per iteration."""
    strategy = strategies.create("nested", ev.task, seed=0, iterations=iterations)
    rows = []
    while (requests := strategy.ask()) is not None:
        t0 = time.process_time()
        req = requests[0]
        rec = ev.evaluate(req.design, start=req.start, gradient=req.gradient)
        t_eval = time.process_time() - t0
        strategy.tell(requests, [rec])
        total = time.process_time() - t0
        solves = sum(s.cpu_s for s in rec.states)
        rows.append({"total": total, "fit": rec.cpu_fit_s, "solves": solves, "adjoint": rec.cpu_adjoint_s,
                     "chain": rec.cpu_grad_s - rec.cpu_adjoint_s,
                     "overhead": total - rec.cpu_fit_s - solves - rec.cpu_grad_s,
                     "warm_eval": t_eval - rec.cpu_grad_s, "phi": rec.cost,
                     "ipopt_iters": float(np.mean([s.iterations for s in rec.states])),
                     "paths": ",".join(s.path for s in rec.states)})
    return rows


def profile(task_name: str, variant: str, overrides: dict[str, Any], iterations: int,
            score: bool = True) -> dict[str, Any]:
    """Every figure of one (task, variant)."""
    task = load_task(task_name)
    task = task.with_overrides(**overrides) if overrides else task
    t0 = time.process_time()
    ev = Evaluator(task)
    setup = time.process_time() - t0
    gradient_build = ev.prepare_gradient()
    t0 = time.process_time()
    cold = ev.evaluate(geometry.NACA4412, use_cache=False)
    cold_s = time.process_time() - t0
    t0 = time.process_time()
    scored = Scorer(ev).score(geometry.NACA4412, own=None, homotopy=True) if score else None
    score_s = time.process_time() - t0
    rows = nested_iterations(ev, iterations)
    warm = rows[1:] or rows
    med = {k: median(r[k] for r in warm) for k in ("total", "fit", "solves", "adjoint", "chain", "overhead",
                                                    "warm_eval", "ipopt_iters")}
    return {"task": task_name, "variant": variant, "overrides": overrides, "setup": setup,
            "gradient_build": gradient_build, "cold": cold_s, "cold_phi": cold.cost,
            "cold_iters": [s.iterations for s in cold.states], "score": score_s if score else None, "score_phi": scored.phi if scored else None,
            "first": rows[0], "median": med, "phis": [r["phi"] for r in rows], "n": len(warm),
            "rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0}


def block(r: dict[str, Any]) -> list[str]:
    """Markdown lines of one profile."""
    m, target = r["median"], TARGETS[r["task"]]["iteration"]
    over = ", ".join(f"{k}={v}" for k, v in r["overrides"].items()) or "as in the task file"
    return [f"### {r['task']}: {r['variant']} ({over})", "",
            f"- one-off: Evaluator build {r['setup']:.1f} s, gradient build {r['gradient_build']:.1f} s",
            f"- cold evaluation of NACA 4412: {r['cold']:.1f} s (target {TARGETS['cold']:.0f} s), Phi {r['cold_phi']:.3f}, "
            f"IPOPT iterations per state {r['cold_iters']}",
            (f"- standalone score (cold + homotopy): {r['score']:.1f} s (target {TARGETS['score']:.0f} s), Phi {r['score_phi']:.3f}"
             if r["score"] is not None else "- standalone score: not run (--no-score)"),
            f"- iteration 0 (cold start + gradient): {r['first']['total']:.1f} s",
            f"- peak RSS {r['rss_mb']:.0f} MB; Phi over the iterations {[round(p, 3) for p in r['phis']]}", "",
            f"Median of {r['n']} warm upper iterations (CPU s):", "",
            "| total | fit | warm solves | adjoints | chain rule | overhead | warm evaluation | IPOPT it / state |",
            "| ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |",
            f"| {m['total']:.2f} (target {target}) | {m['fit']:.2f} | {m['solves']:.2f} | {m['adjoint']:.2f} | "
            f"{m['chain']:.2f} (target {TARGETS['chain']}) | {m['overhead']:.2f} | {m['warm_eval']:.2f} "
            f"(target {TARGETS['warm']}) | {m['ipopt_iters']:.1f} |", ""]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--tasks", nargs="+", default=["perching", "landing"])
    ap.add_argument("--iterations", type=int, default=6)
    ap.add_argument("--variant", nargs="+", action="append", default=[], metavar="NAME KEY=VALUE",
                    help="a named set of task overrides, run after the task file's own settings")
    ap.add_argument("--no-base", action="store_true", help="leave out the task file's own settings")
    ap.add_argument("--no-score", action="store_true", help="leave out the standalone score (its reference stage is minutes)")
    ap.add_argument("--out", default=None, help="write iteration_profile.md here")
    a = ap.parse_args()
    variants = [] if a.no_base else [("task file", {})]
    for v in a.variant:
        try:
            variants.append((v[0], {k: parse_value(x) for k, x in (kv.split("=", 1) for kv in v[1:])}))
        except ValueError:
            ap.error(f"--variant {' '.join(v)}: expected NAME KEY=VALUE ...")
    for _, ov in variants:  # every override is checked before any work
        for t in a.tasks:
            load_task(t).with_overrides(**ov)
    command = "benchmarks/iteration_profile.py " + " ".join(
        [f"--tasks {' '.join(a.tasks)}", f"--iterations {a.iterations}"]
        + [f"--variant {' '.join(v)}" for v in a.variant] + (["--no-base"] if a.no_base else [])
        + (["--no-score"] if a.no_score else []))
    lines = ["# Upper-iteration profile", "", f"`{command}`, {time.strftime('%Y-%m-%d %H:%M %Z')}, "
             "CPU seconds (time.process_time), one process; the variants of a task ran one after the other "
             "in the same process.", ""]
    for t in a.tasks:
        for name, ov in variants:
            r = profile(t, name, ov, a.iterations, score=not a.no_score)
            text = block(r)
            print("\n".join(text), flush=True)
            lines += text
    if a.out:
        Path(a.out).mkdir(parents=True, exist_ok=True)
        (Path(a.out) / "iteration_profile.md").write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
