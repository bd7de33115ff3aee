"""Baselines under a CPU budget: sequential, evolutionary (DEAP), CMA-ES on both tasks.

For each baseline and task, one `runner.run` under the same CPU budget (population strategies
with `--workers` worker processes), then prints and writes to reports/baselines.md:
designs evaluated, best feasible Phi (the runner's cold re-score), CPU seconds used and the
overshoot past the budget, evaluations per CPU second, beside the paper's numbers; and the
parallel efficiency of population evaluation, 2 workers against 1, on one batch of warm
requests on the full perching task.

    .venv/bin/python benchmarks/baseline_runs.py --budget-cpu 300 [--workers 2] [--seed 0]
        [--tasks perching landing] [--strategies sequential evolutionary cmaes]
        [--out reports] [--reuse] [--skip-efficiency]

Runs go to <out>/runs/<task>/<strategy>/seed<k>/ (the layout `codesign report` reads);
`--reuse` keeps a run whose result.json has the same budget, seed and task fingerprint.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import sys
import time
from pathlib import Path

# (named baseline_runs.py, not baselines.py: run as a script, its folder comes first on
# sys.path, and a benchmarks/baseline_runs.py would shadow the `baselines` plug-in package)

import numpy as np  # noqa: E402

from codesign import geometry
from codesign.bench import runner  # noqa: E402
from codesign.evaluator import Evaluator  # noqa: E402
from codesign.bench.executor import ProcessExecutor  # noqa: E402
from codesign.strategies import Request  # noqa: E402
from codesign.task import load_task  # noqa: E402

POPULATION = {"evolutionary", "cmaes"}
PAPER_LABEL = {"sequential": "sequential", "evolutionary": "evolutionary"}


def trace(run_dir: Path) -> list[dict[str, str]]:
    with open(run_dir / "trace.csv", newline="") as fh:
        return list(csv.DictReader(fh))


def run_one(task: str, strategy: str, budget: float, seed: int, workers: int, runs: Path,
            reuse: bool) -> dict:
    out = runs / task / strategy / f"seed{seed}"
    fp = load_task(task).fingerprint()
    res_path = out / "result.json"
    wall = None
    if reuse and res_path.is_file():
        old = json.loads(res_path.read_text())
        if old.get("budget_cpu_s") == budget and old.get("task_fingerprint") == fp and old.get("seed") == seed:
            print(f"[baselines] {task:<9} {strategy:<13} reusing {out}", flush=True)
            return summarise(task, strategy, out, old, old.get("wall_s"))
    w = workers if strategy in POPULATION else 1
    print(f"[baselines] {task:<9} {strategy:<13} budget {budget:g} CPU s, {w} worker(s) ...", flush=True)
    t0 = time.time()
    runner.run(strategy, task, budget, seed, out, workers=w)
    wall = time.time() - t0
    payload = json.loads(res_path.read_text())
    payload["wall_s"] = round(wall, 1)
    res_path.write_text(json.dumps(payload, indent=1))
    return summarise(task, strategy, out, payload, wall)


def summarise(task: str, strategy: str, out: Path, payload: dict, wall: float | None) -> dict:
    rows = trace(out)
    n = len(rows)
    ok = [r for r in rows if r["ok"] == "1"]
    feas = [r for r in ok if r["feasible"] == "1"]
    d = {
        "task": task, "strategy": strategy, "seed": payload["seed"], "workers": payload.get("workers", 1),
        "budget": payload["budget_cpu_s"], "n": n, "n_ok": len(ok), "n_feasible": len(feas),
        "phi": payload["phi"], "trace_best": (float(rows[-1]["best_phi"]) if rows and rows[-1]["best_phi"] else None),
        "cpu": payload["cpu_used_s"], "overshoot": payload["overshoot_s"], "stop": payload["stop_reason"],
        "evals_per_cpu_s": n / payload["cpu_used_s"] if payload["cpu_used_s"] > 0 else float("nan"),
        "eval_cpu_sum": sum(float(r["eval_cpu_s"]) for r in rows), "wall": wall,
        "final_cpu": payload.get("final_cpu_s"), "paper": load_task(task).paper.get(PAPER_LABEL.get(strategy, "-")),
        "fixed_ours": fixed_phi(task),
        "modes": {m: sum(r["mode"] == m for r in rows) for m in ("cold", "warm")},
        "constraints": (payload.get("final_record") or {}).get("constraints"),
    }
    designed = rows[-1] if strategy == "sequential" and rows else None  # after NACA 4412's reference row
    if designed is not None:
        # the proxy stage runs inside ask(), between the reference evaluation and the designed one
        before = float(rows[-2]["cpu_s"]) if len(rows) > 1 else 0.0
        d["proxy_cpu"] = float(designed["cpu_s"]) - float(designed["eval_cpu_s"]) - before
        d["design"] = json.loads(designed["design"])
    return d


_REFERENCE: dict[str, tuple[Evaluator, object]] = {}


def reference(task: str):
    """(Evaluator, cold NACA 4412 record) on the full task: the Fixed baseline, same code."""
    if task not in _REFERENCE:
        ev = Evaluator(task)
        _REFERENCE[task] = (ev, ev.evaluate(geometry.NACA4412))
    return _REFERENCE[task]


def fixed_phi(task: str) -> float | None:
    rec = reference(task)[1]
    return rec.cost if rec.ok else None


def parallel_efficiency(task_name: str, n: int, seed: int) -> dict:
    """Wall-clock speed-up of one batch of `n` warm requests on 2 workers against 1."""
    task = load_task(task_name)
    naca = reference(task_name)[1]
    rng = np.random.default_rng(seed)
    reqs = []
    for _ in range(n):
        d = geometry.NACA4412 + 0.01 * rng.standard_normal(geometry.N_PARAMS)
        d[17] = abs(d[17])
        reqs.append(Request(np.clip(d, *task.design_box()), start=naca))
    out = {"task": task_name, "n": n, "load_before": os.getloadavg()}
    costs = {}
    for w in (1, 2):
        with ProcessExecutor(task, workers=w) as ex:
            clock, t0 = runner.CpuClock(), time.time()
            recs = ex.map(reqs)
            out[f"wall_{w}"], out[f"cpu_{w}"] = time.time() - t0, clock.elapsed()
            costs[w] = [r.cost for r in recs]
            out[f"eval_cpu_{w}"] = sum(r.cpu_s for r in recs)
    out["load_after"] = os.getloadavg()
    out["speedup"] = out["wall_1"] / out["wall_2"]
    out["efficiency"] = out["speedup"] / 2
    out["cpu_ratio"] = out["cpu_2"] / out["cpu_1"]
    out["same_costs"] = bool(np.allclose(costs[1], costs[2], atol=1e-9, equal_nan=True))
    return out


def fmt(x, spec=".2f", none="-") -> str:
    return none if x is None or (isinstance(x, float) and not np.isfinite(x)) else format(x, spec)


def write_report(path: Path, results: list[dict], eff: dict | None, args: argparse.Namespace,
                 wall_total: float) -> None:
    mi = runner.machine_info()
    lines = [f"# Baselines under a {args.budget_cpu:g} CPU-second budget", "",
             "Each row is one `runner.run` (seed "
             f"{args.seed}); Phi is the runner's own cold re-evaluation of the strategy's best "
             "feasible design (mean terminal cost over the 4 initial states, lower is better). "
             "Population strategies evaluated their batches on "
             f"{args.workers} worker processes. CPU seconds are the run's (this process and its "
             "workers); the overshoot is what the last started evaluations used past the budget.",
             "", "| task | strategy | designs evaluated | ok / feasible | best feasible Phi (ours) | Phi (paper) "
             "| Fixed (ours) | CPU s used | overshoot s | evals / CPU s | stop | wall s |",
             "| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | --- | ---: |"]
    for r in results:
        lines.append(f"| {r['task']} | {r['strategy']} | {r['n']} | {r['n_ok']} / {r['n_feasible']} | "
                     f"{fmt(r['phi'])} | {fmt(r['paper'])} | {fmt(r['fixed_ours'])} | {fmt(r['cpu'], '.1f')} | "
                     f"{fmt(r['overshoot'], '.1f')} | {fmt(r['evals_per_cpu_s'], '.3f')} | {r['stop']} | "
                     f"{fmt(r['wall'], '.0f')} |")
    fx = {r["task"]: r["fixed_ours"] for r in results}
    lines += ["", "Paper (Tab. results, perching / landing): Sequential 15.60 / 220.35, Evolutionary "
              "14.91 / 139.73 (Fixed 19.06 / 182.94, Nested 13.43 / 131.01); CMA-ES is not in the paper. "
              "'Fixed (ours)' is NACA 4412 evaluated cold by the same code in the same session "
              f"({', '.join(f'{k} {fmt(v)}' for k, v in fx.items())}): our landing costs are not on the "
              "paper's scale (reports/paper_gap.md), so read every row against our Fixed first.", ""]
    seq = [r for r in results if r["strategy"] == "sequential"]
    if seq:
        lines += ["## Sequential: the design-first stage", "",
                  "Proxy measured on the task's envelope nodes (32 x 32 Chebyshev grid, alpha in "
                  "[-20, 20] deg, Re in [1e3, 1e5]), mean aggregate, the same nodes and aggregate as "
                  "the L/D and confidence constraints (see baselines/sequential.py for why).", "",
                  "| task | proxy | proxy CPU s | mean confidence | mean L/D | min thickness margin | TE |",
                  "| --- | --- | ---: | ---: | ---: | ---: | ---: |"]
        for r in seq:
            c = r["constraints"] or {}
            proxy = "max mean L/D" if r["task"] == "perching" else "max mean CD s.t. L/D >= 2.5"
            lines.append(f"| {r['task']} | {proxy} | {fmt(r.get('proxy_cpu'), '.1f')} | "
                         f"{fmt(c.get('confidence_mean'), '.3f')} | {fmt(c.get('lift_to_drag_mean'), '.3f')} | "
                         f"{fmt(c.get('thickness_margin_min'), '.4f')} | {fmt(c.get('te_thickness'), '.4f')} |")
        lines.append("")
    lines += ["## Evaluations", "", "| task | strategy | cold | warm | sum of evaluation CPU s | "
              "best feasible Phi in the trace (warm-started) | final cold re-score CPU s |",
              "| --- | --- | ---: | ---: | ---: | ---: | ---: |"]
    for r in results:
        lines.append(f"| {r['task']} | {r['strategy']} | {r['modes']['cold']} | {r['modes']['warm']} | "
                     f"{fmt(r['eval_cpu_sum'], '.1f')} | {fmt(r['trace_best'])} | {fmt(r['final_cpu'], '.1f')} |")
    lines.append("")
    if eff is not None:
        lines += ["## Parallel efficiency of population evaluation", "",
                  f"One batch of {eff['n']} warm-started requests (NACA 4412 + N(0, 0.01) perturbations, "
                  f"warm from NACA 4412's record) on the full {eff['task']} task, through "
                  "`ProcessExecutor(workers=1)` and then `ProcessExecutor(workers=2)` (same requests, same "
                  f"records: {eff['same_costs']}).", "",
                  "| workers | wall s | CPU s (clock) | CPU s (sum of evaluations) |", "| ---: | ---: | ---: | ---: |",
                  f"| 1 | {eff['wall_1']:.1f} | {eff['cpu_1']:.1f} | {eff['eval_cpu_1']:.1f} |",
                  f"| 2 | {eff['wall_2']:.1f} | {eff['cpu_2']:.1f} | {eff['eval_cpu_2']:.1f} |", "",
                  f"Speed-up {eff['speedup']:.2f}x, parallel efficiency {eff['efficiency']:.2f} "
                  f"(speed-up / 2); CPU 2 workers / 1 worker = {eff['cpu_ratio']:.2f}. "
                  f"Load average (1, 5, 15 min) before {tuple(round(x, 2) for x in eff['load_before'])}, after "
                  f"{tuple(round(x, 2) for x in eff['load_after'])}: the 2 cores were shared with other jobs, "
                  "so the wall-clock figures are a lower bound on what an idle machine gives.", ""]
    lines += ["## Provenance", "",
              f"- machine: {mi['machine']}, {mi['cpus']} CPUs, {mi['memory_gb']} GiB; python {mi['python']}, "
              f"casadi {mi.get('casadi')}, jax {mi.get('jax')}; codesign {mi['codesign']}; {mi['date']}",
              f"- command: `.venv/bin/python benchmarks/baseline_runs.py --budget-cpu {args.budget_cpu:g} "
              f"--workers {args.workers} --seed {args.seed}`; {wall_total:.0f} s wall in all",
              f"- runs: `{args.runs}/<task>/<strategy>/seed{args.seed}/` (trace.csv, result.json, best_design.json)", ""]
    path.write_text("\n".join(lines))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--budget-cpu", type=float, default=300.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--tasks", nargs="+", default=["perching", "landing"])
    ap.add_argument("--strategies", nargs="+", default=["sequential", "evolutionary", "cmaes"])
    ap.add_argument("--out", default="reports")
    ap.add_argument("--runs", default=None, help="run directory (default <out>/runs)")
    ap.add_argument("--reuse", action="store_true", help="keep finished runs with the same budget")
    ap.add_argument("--skip-efficiency", action="store_true")
    ap.add_argument("--efficiency-batch", type=int, default=8)
    a = ap.parse_args()
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    a.runs = Path(a.runs) if a.runs else out / "runs"
    t0 = time.time()
    results = []
    for task in a.tasks:
        for s in a.strategies:
            r = run_one(task, s, a.budget_cpu, a.seed, a.workers, a.runs, a.reuse)
            results.append(r)
            print(f"[baselines] {task:<9} {s:<13} Phi {fmt(r['phi'])} (paper {fmt(r['paper'])})  "
                  f"{r['n']} designs ({r['n_feasible']} feasible)  {r['cpu']:.1f} CPU s "
                  f"(+{r['overshoot']:.1f} over)  {r['evals_per_cpu_s']:.3f} evals/CPU s  {r['stop']}", flush=True)
    eff = None
    if not a.skip_efficiency:
        eff = parallel_efficiency("perching", a.efficiency_batch, a.seed)
        print(f"[baselines] parallel efficiency: 1 worker {eff['wall_1']:.1f} s wall, 2 workers "
              f"{eff['wall_2']:.1f} s wall -> speed-up {eff['speedup']:.2f}, efficiency {eff['efficiency']:.2f}; "
              f"CPU ratio {eff['cpu_ratio']:.2f}; load {eff['load_before']} -> {eff['load_after']}", flush=True)
        (out / "baselines_efficiency.json").write_text(json.dumps(eff, indent=1))
    elif (out / "baselines_efficiency.json").is_file():
        eff = json.loads((out / "baselines_efficiency.json").read_text())
    path = out / "baselines.md"
    write_report(path, results, eff, a, time.time() - t0)
    print(f"[baselines] wrote {path}")


if __name__ == "__main__":
    main()
