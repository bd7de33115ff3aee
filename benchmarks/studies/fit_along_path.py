"""Where the task surrogate fails the flight, and one remedy measured (issue #22, item 5).

For each cell given (default: the committed seed-0 cells of a task), every state's scored solution
(`scored_solutions.npz`) is read; at its collocation points the task surrogate is compared with
the reference model (NeuralFoil itself, `codesign.aero.aerodynamics`), and the error is located:
inside the envelope (|alpha| <= 20 deg), in the gate band (20-27 deg: the surrogate's polynomial
continued linearly, weighted by the gate from 0.99 to 0.5), beyond it (the flat plate dominates),
and at low Reynolds number (Re < 2e4). Per region: the share of flight time, the time-weighted
RMS of the CL error (gate-weighted: what the dynamics see), and the worst point (alpha, Re).

The remedy tried: the task surrogate fitted over the gate's range instead of the envelope's (the
task file's [surrogate] `fit_alpha_deg = 35`, `Task.fit_grid`: the gate unchanged, the upper
constraints still on the envelope's nodes), with the alpha degree raised to keep the envelope's
node and term density (28 x 12 on 56 x 32 nodes; the task's is 20 x 12 on 32 x 32). Per state,
the scored solution is re-solved under the task surrogate, the remedy and NeuralFoil (each from
the one before, `codesign.inner.model_ocp`), so the gap |Phi_model / Phi_NeuralFoil - 1| of each fit
is measured on the same local solution. The CPU per IPOPT iteration: each fit's own compiled
OCP solved warm from the other fit's solution (both move by the model change, so the iteration
counts are alike), side by side in this process, best of two.

    .venv/bin/python -P benchmarks/studies/fit_along_path.py --task perching --strategies nested-sqp nested cmaes fixed --out reports
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]   # the repository (this file is in benchmarks/studies/)
sys.path.insert(0, str(ROOT / "src"))

from codesign.aero import aerodynamics as aero  # noqa: E402
from codesign.bench import journal  # noqa: E402
from codesign.evaluator import Evaluator  # noqa: E402
from codesign.inner.model_ocp import ModelOCP  # noqa: E402
from codesign.inner.ocp import GliderOCP  # noqa: E402
from codesign.inner.verify import wing_inputs  # noqa: E402

REMEDY = dict(fit_alpha_deg=35.0, fit_n_alpha=56, degree_alpha=28)
LOW_RE = 2e4


def remedy_task(task):
    """The task with its surrogate fitted over +-35 deg (`Task.fit_grid`; the gate unchanged)."""
    return task.with_overrides(**REMEDY)


def regions(task, sol):
    """Per collocation point (nodes then midpoints): alpha (rad), Re, Simpson time weight and region name."""
    X = np.concatenate([sol.X, sol.Xm])
    wn, wm = sol.time_weights()
    alpha, re = wing_inputs(task.glider, X)
    a = np.abs(np.rad2deg(alpha))
    edge = task.envelope.alpha_max_deg + task.surrogate.gate_margin_deg
    name = np.where(a <= task.envelope.alpha_max_deg, "envelope", np.where(a <= edge, "gate band", "beyond"))
    return alpha, re, np.concatenate([wn, wm]), name


def locate(task, design, W, sol) -> dict:
    alpha, re, w, name = regions(task, sol)
    Z = np.stack([alpha, np.log10(re)], 1)
    task_model = aero.surrogate_model(W, task.envelope, task.surrogate)
    err = task_model.values(Z) - aero.reference_model(design, task).values(Z)  # gate-weighted already
    out = {}
    for region in ("envelope", "gate band", "beyond", "low Re"):
        m = (re < LOW_RE) if region == "low Re" else (name == region)
        if not m.any():
            out[region] = {"time_share": 0.0}
            continue
        k = int(np.argmax(np.where(m, np.abs(err[:, 0]), -1)))
        out[region] = {"time_share": float(w[m].sum() / w.sum()),
                       "cl_rms": float(np.sqrt(np.sum(w[m] * err[m, 0] ** 2) / w[m].sum())),
                       "cm_rms": float(np.sqrt(np.sum(w[m] * err[m, 2] ** 2) / w[m].sum())),
                       "worst": {"cl_error": float(err[k, 0]), "alpha_deg": float(np.rad2deg(alpha[k])),
                                 "re": float(re[k])}}
    return out


def per_iteration(ocp: GliderOCP, W: np.ndarray, x0: np.ndarray, start, repeats: int = 2) -> float:
    """CPU s per IPOPT iteration of a warm solve from `start` (the best of `repeats`)."""
    best = np.inf
    for _ in range(repeats):
        s = ocp.solve(W, x0, start, warm=True)
        if s.success and s.iterations > 0:
            best = min(best, s.cpu_s / s.iterations)
    return best


def study(ev, mo, rem_ocp, rem_task, cell: Path, log) -> dict:
    task = ev.task
    d = json.loads((cell / "score.json").read_text())
    design = np.asarray(d["final_record"]["design"], dtype=float)
    sols = journal.load_solutions(cell / "scored_solutions.npz")
    W, _, _ = ev.design_maps(design)
    Wr = np.asarray(aero.task_maps(design, rem_task)[0]).ravel()
    models = {"task": aero.surrogate_model(W, task.envelope, task.surrogate),
              "remedy": aero.surrogate_model(Wr, *rem_task.fit_grid(), "remedy"),
              "neuralfoil": aero.reference_model(design, task)}
    states, costs = [], {k: [] for k in models}
    for i, x0 in enumerate(task.ocp.initial_states):
        x0 = np.asarray(x0, dtype=float)
        start = ev.ocp.solve(W, x0, sols[i], warm=True)
        where = locate(task, design, W, start)
        prev, row = start, {"state": i + 1, "where": where}
        costs["task"].append(start.terminal_cost)
        solved = {}
        for name in ("remedy", "neuralfoil"):
            sol = mo.solve(models[name], x0, prev)
            costs[name].append(sol.terminal_cost if sol.success else np.nan)
            solved[name] = sol
            prev = sol if sol.success else prev
        remedy_sol = solved["remedy"] if solved["remedy"].success else start
        row["cpu_per_iteration"] = {"task": per_iteration(ev.ocp, W, x0, remedy_sol),
                                    "remedy": per_iteration(rem_ocp, Wr, x0, start)}
        states.append(row)
        log(f"  {cell.parts[-2]} state {i + 1}: " + ", ".join(f"{k} {v[-1]:.3f}" for k, v in costs.items())
            + f"; gate band time {where['gate band']['time_share']:.1%}")
    phi = {k: float(np.mean(v)) for k, v in costs.items()}
    return {"cell": "/".join(cell.parts[-3:]), "phi": phi, "states": states,
            "gap": {k: phi[k] / phi["neuralfoil"] - 1 for k in ("task", "remedy")}}


def lines_for(task: str, rows: list[dict]) -> list[str]:
    L = [f"### {task}", "", "Where the task surrogate's CL error sits along the scored trajectories (time-weighted "
         "RMS of the gate-weighted error; the worst point's alpha and Re), per state:", "",
         "| cell | state | envelope: time, CL RMS | gate band: time, CL RMS, worst (alpha, Re) | beyond: time | "
         "low Re: time, CL RMS |", "| --- | ---: | --- | --- | ---: | --- |"]
    for r in rows:
        for s in r["states"]:
            w = s["where"]
            e, g, b, lo = w["envelope"], w["gate band"], w["beyond"], w["low Re"]
            gb = (f"{g['time_share']:.0%}, {g['cl_rms']:.3f}, {g['worst']['cl_error']:+.2f} at "
                  f"({g['worst']['alpha_deg']:.1f} deg, {g['worst']['re']:.0f})") if g["time_share"] else "0 %"
            L.append(f"| {r['cell'].split('/')[1]} | {s['state']} | {e['time_share']:.0%}, {e.get('cl_rms', 0):.3f} | "
                     f"{gb} | {b['time_share']:.0%} | " + (f"{lo['time_share']:.0%}, {lo['cl_rms']:.3f}" if lo["time_share"]
                                                          else "0 %") + " |")
    L += ["", "The remedy (the fit over +-35 deg, 28 x 12 on 56 x 32 nodes): Phi under each model from the same "
          "local solution, the gap to NeuralFoil, and the CPU per IPOPT iteration of each fit's own OCP (median "
          "over the states, warm solves side by side):", "",
          "| cell | Phi task | Phi remedy | Phi NeuralFoil | gap task | gap remedy | ms / iteration task | remedy | ratio |",
          "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
    for r in rows:
        t = np.median([s["cpu_per_iteration"]["task"] for s in r["states"]]) * 1e3
        m = np.median([s["cpu_per_iteration"]["remedy"] for s in r["states"]]) * 1e3
        p, g = r["phi"], r["gap"]
        L.append(f"| {r['cell'].split('/')[1]} | {p['task']:.2f} | {p['remedy']:.2f} | {p['neuralfoil']:.2f} | "
                 f"{100 * g['task']:+.1f} % | {100 * g['remedy']:+.1f} % | {t:.1f} | {m:.1f} | {m / t:.2f} |")
    return L + [""]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--task", default="perching")
    ap.add_argument("--strategies", nargs="*", default=None)
    ap.add_argument("--runs", default=str(ROOT / "reports" / "runs"))
    ap.add_argument("--out", default=None, help="write fit_along_path_<task>.md and .json here")
    a = ap.parse_args()
    ev = Evaluator(a.task)
    mo = ModelOCP(ev.ocp, max_cpu_time=ev.task.score.reference_max_cpu_time)
    rem_task = remedy_task(ev.task)
    rem_ocp = GliderOCP(rem_task)
    rem_ocp.prepare()
    cells = sorted(Path(a.runs, a.task).glob("*/seed0"))
    if a.strategies:
        cells = [c for c in cells if c.parent.name in a.strategies]
    rows = []
    for cell in cells:
        print(f"[{a.task}] {cell.parent.name}", flush=True)
        rows.append(study(ev, mo, rem_ocp, rem_task, cell, lambda s: print(s, flush=True)))
    head = [f"## Where the fit fails the flight: {a.task}", "",
            f"Made by `.venv/bin/python -P benchmarks/studies/fit_along_path.py --task {a.task}"
            + (f" --strategies {' '.join(a.strategies)}" if a.strategies else "") + (f" --out {a.out}" if a.out else "")
            + f"` ({time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}); the method is the script's docstring.", ""]
    text = "\n".join(head + lines_for(a.task, rows))
    print(text)
    if a.out:
        Path(a.out, f"fit_along_path_{a.task}.md").write_text(text + "\n")
        Path(a.out, f"fit_along_path_{a.task}.json").write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
