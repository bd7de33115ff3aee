"""Which aerodynamic model scores a design: the convergence study behind the reference stage.

For NACA 4412 (the fixed cell) and every committed seed-0 final design of a task, each state's
scored solution (`scored_solutions.npz`) is re-converged on the task surrogate, then solved
again under a sequence of wing models, each started from the previous one's solution (the same
local solution continued, as the mesh study did):

* two finer fits of the task surrogate's own family (alpha over the envelope, +-20 deg, the
  polynomial continued linearly past it under the gate), each from the task solution;
* fits of NeuralFoil over the gate's range (+-35 deg, the gate unchanged) of rising degree;
* NeuralFoil itself (`codesign.aero.aerodynamics.reference_model`), from the finest of those fits.

Printed per design: Phi under each model, the change from one fit to the next, and the CPU s
and IPOPT iterations of the NeuralFoil solves; beside it, each fit's RMS error against
NeuralFoil at 4000 random points of the envelope and of the gate band (20-27 deg). The rule,
fixed before the first run: a fit may be the reference model only if, on every design, Phi
moves less than 0.5 % under the next refinement and lies within 0.5 % of NeuralFoil's;
otherwise NeuralFoil itself is the reference, and the fits only rank a state's candidates.

    .venv/bin/python -P benchmarks/studies/reference_fit.py --tasks perching landing --out reports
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
from codesign.inner import glider
from codesign.bench import journal  # noqa: E402
from codesign.aero import surrogate as sg  # noqa: E402
from codesign.aero.backend import NUMPY  # noqa: E402
from codesign.evaluator import Evaluator  # noqa: E402
from codesign.inner.model_ocp import ModelOCP  # noqa: E402
from codesign.aero.surrogate import Envelope, SurrogateSpec  # noqa: E402

#: (degree_alpha, degree_re, n_alpha, n_re) of the task surrogate's family, finer than the task's
ENVELOPE_FITS = [(40, 24, 64, 48), (80, 48, 128, 80)]
#: the same over the gate's range (+-35 deg), coarsest first
GATE_FITS = [(20, 12, 32, 32), (40, 24, 64, 48), (80, 48, 128, 80), (120, 72, 192, 112), (160, 96, 256, 144)]
HALF = 35.0


def fit_grid(task, fit, half=None):
    """(Envelope, SurrogateSpec) of a fit: the envelope's own alpha range (half None) or +-half."""
    da, dr, na, nr = fit
    env, spec = task.envelope, task.surrogate
    if half is None:
        return Envelope(env.alpha_min_deg, env.alpha_max_deg, env.re_min, env.re_max, na, nr), \
            SurrogateSpec(da, dr, spec.model_size, spec.gate_slope, spec.gate_margin_deg)
    return Envelope(-half, half, env.re_min, env.re_max, na, nr), \
        SurrogateSpec(da, dr, spec.model_size, spec.gate_slope, spec.gate_margin_deg + env.alpha_max_deg - half)


def fit_errors(task, design, grids, n=4000, seed=0):
    """RMS of (CL, CD relative, CM) against NeuralFoil at n random points of the envelope and
    of the gate band |alpha| in [20, 27] deg, per fit grid (the NeuralFoil port, float64)."""
    rng = np.random.default_rng(seed)
    env = task.envelope
    lr = rng.uniform(env.log_re_min, env.log_re_max, n)
    edge = env.alpha_max_deg + task.surrogate.gate_margin_deg
    sets = {"envelope": rng.uniform(env.alpha_min_deg, env.alpha_max_deg, n),
            "gate band": np.sign(rng.uniform(-1, 1, n)) * rng.uniform(env.alpha_max_deg, edge, n)}
    out = {}
    for where, a in sets.items():
        ref = aero.reference_model(design, task).values(np.stack([np.deg2rad(a), lr], 1))
        for name, (grid, spec, W) in grids.items():
            got = np.stack(sg.evaluate(np.asarray(W).reshape((3,) + spec.shape), np.deg2rad(a), 10 ** lr, grid, spec), 1)
            g = np.asarray(sg.gate(np.deg2rad(a), env, task.surrogate.gate_slope, NUMPY, task.surrogate.gate_margin_deg))
            # compare the polynomial parts: the gate and the plate are the same in both
            plate = np.stack(glider.flat_plate(np.deg2rad(a)), 1)
            nf = (ref - (1 - g)[:, None] * plate) / g[:, None]
            pol = (got - (1 - g)[:, None] * plate) / g[:, None]
            e = pol - nf
            out.setdefault(name, {})[where] = [float(np.sqrt(np.mean(e[:, 0] ** 2))),
                                               float(np.sqrt(np.mean((e[:, 1] / nf[:, 1]) ** 2))),
                                               float(np.sqrt(np.mean(e[:, 2] ** 2)))]
    return out


def study_design(ev, mo, cell: Path, log) -> dict:
    task = ev.task
    d = json.loads((cell / "score.json").read_text())
    design = np.asarray(d["final_record"]["design"], dtype=float)
    sols = journal.load_solutions(cell / "scored_solutions.npz")
    W, _, _ = ev.design_maps(design)
    grids = {"task 20x12": (task.envelope, task.surrogate, W)}
    for fit in ENVELOPE_FITS:
        grid, spec = fit_grid(task, fit)
        grids[f"envelope {fit[0]}x{fit[1]}"] = (grid, spec, np.asarray(sg.fit(design, grid, spec)))
    for fit in GATE_FITS:
        grid, spec = fit_grid(task, fit, HALF)
        grids[f"gate {fit[0]}x{fit[1]}"] = (grid, spec, np.asarray(sg.fit(design, grid, spec)))
    models = {name: aero.surrogate_model(Wf, grid, spec, name) for name, (grid, spec, Wf) in grids.items()}
    models["neuralfoil"] = aero.reference_model(design, task)
    costs: dict[str, list[float]] = {k: [] for k in models}
    nf_runs = []
    for i, x0 in enumerate(task.ocp.initial_states):
        x0 = np.asarray(x0, dtype=float)
        start = ev.ocp.solve(W, x0, sols[i], warm=True) if sols[i] is not None else None
        if start is None or not start.success:
            for k in costs:
                costs[k].append(np.nan)
            continue
        costs["task 20x12"].append(start.terminal_cost)
        prev = start
        for name, m in models.items():
            if name == "task 20x12":
                continue
            origin = start if name.startswith("envelope") or name == "gate 20x12" else prev
            t0 = time.process_time()
            sol = mo.solve(m, x0, origin)
            costs[name].append(sol.terminal_cost if sol.success else np.nan)
            if name.startswith("gate") or name == "neuralfoil":
                prev = sol if sol.success else prev
            if name == "neuralfoil":
                nf_runs.append({"state": i + 1, "iterations": sol.iterations, "cpu_s": round(time.process_time() - t0, 1),
                                "status": sol.status, "mismatch": mo.mismatch(m, sol) if sol.success else None})
        log(f"  {cell.parts[-2]} state {i + 1}: " + ", ".join(f"{k} {v[-1]:.3f}" for k, v in costs.items()))
    phi = {k: float(np.mean(v)) if np.all(np.isfinite(v)) else None for k, v in costs.items()}
    return {"cell": "/".join(cell.parts[-3:]), "phi": phi, "costs": costs, "neuralfoil_solves": nf_runs,
            "fit_rms": fit_errors(task, design, grids)}


def table(task: str, rows: list[dict]) -> list[str]:
    names = list(rows[0]["phi"])
    lines = [f"### {task}", "", "Phi under each model (each state continued from the model before; the envelope "
             "fits from the task solution):", "",
             "| design | " + " | ".join(names) + " |", "| --- |" + " ---: |" * len(names)]
    for r in rows:
        lines.append(f"| {r['cell'].split('/')[1]} | " + " | ".join("n/a" if r["phi"][n] is None else f"{r['phi'][n]:.2f}"
                                                               for n in names) + " |")
    gate = [n for n in names if n.startswith("gate")] + ["neuralfoil"]
    lines += ["", "Change of Phi from each gate-range fit to the next, and to NeuralFoil (%):", "",
              "| design | " + " | ".join(f"{a} -> {b}" for a, b in zip(gate, gate[1:])) + " | "
              + " | ".join(f"{a} -> neuralfoil" for a in gate[:-1]) + " |",
              "| --- |" + " ---: |" * (2 * len(gate) - 2)]
    for r in rows:
        p = r["phi"]
        cells = [(p[b] / p[a] - 1) * 100 if p[a] and p[b] else None for a, b in zip(gate, gate[1:])]
        cells += [(p["neuralfoil"] / p[a] - 1) * 100 if p[a] and p["neuralfoil"] else None for a in gate[:-1]]
        lines.append(f"| {r['cell'].split('/')[1]} | " + " | ".join("n/a" if c is None else f"{c:+.2f}" for c in cells) + " |")
    lines += ["", "NeuralFoil solves (from the finest fit's solution): iterations / CPU s per state, "
              "max |c - NeuralFoil| at the collocation points:", ""]
    for r in rows:
        lines.append(f"- {r['cell'].split('/')[1]}: " + "; ".join(
            f"state {s['state']} {s['iterations']} it / {s['cpu_s']} s ({s['status']}"
            + (f", {s['mismatch']:.0e})" if s["mismatch"] is not None else ")") for s in r["neuralfoil_solves"]))
    lines += ["", "Fit RMS against NeuralFoil, CL / CD relative / CM (envelope; gate band 20-27 deg), "
              "per fit, median over the designs:", "", "| fit | envelope | gate band |", "| --- | --- | --- |"]
    for n in names[:-1]:
        cells = []
        for where in ("envelope", "gate band"):
            m = np.median([r["fit_rms"][n][where] for r in rows], axis=0)
            cells.append(f"{m[0]:.4f} / {m[1]:.4f} / {m[2]:.4f}")
        lines.append(f"| {n} | " + " | ".join(cells) + " |")
    return lines + [""]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--tasks", nargs="+", default=["perching", "landing"])
    ap.add_argument("--runs", default=str(ROOT / "reports" / "runs"))
    ap.add_argument("--strategies", nargs="*", default=None, help="default: every committed seed-0 cell")
    ap.add_argument("--out", default=None, help="write reference_fit.md and .json here")
    ap.add_argument("--from-json", nargs="+", default=None, metavar="FILE",
                    help="no solve: render the tables of saved reference_fit.json files (runs made per task in parallel)")
    a = ap.parse_args()
    command = (f"`.venv/bin/python -P benchmarks/studies/reference_fit.py --tasks {' '.join(a.tasks)}"
               f"{' --out ' + a.out if a.out else ''}`")
    if a.from_json:
        command = ("the saved runs of `.venv/bin/python -P benchmarks/studies/reference_fit.py --tasks <task> --out <dir>`, one per "
                   f"task, rendered by `benchmarks/studies/reference_fit.py --from-json {' '.join(a.from_json)}"
                   f"{' --out ' + a.out if a.out else ''}`")
    out_lines = ["# Reference aerodynamics: the convergence study", "",
                 f"Made by {command} ({time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}); "
                 "see the script's docstring for the method and NOTES.md, \"Reference aerodynamics\", for what it decided.", ""]
    data = {}
    if a.from_json:
        for f in a.from_json:
            data.update(json.loads(Path(f).read_text()))
        for task in [t for t in ("perching", "landing") if t in data] + [t for t in data if t not in ("perching", "landing")]:
            out_lines += table(task, data[task])
        print("\n".join(out_lines))
        if a.out:
            Path(a.out, "reference_fit.md").write_text("\n".join(out_lines))
            Path(a.out, "reference_fit.json").write_text(json.dumps(data, indent=1))
        return
    for task in a.tasks:
        ev = Evaluator(task)
        mo = ModelOCP(ev.ocp, max_cpu_time=ev.task.score.reference_max_cpu_time)
        cells = sorted(Path(a.runs, task).glob("*/seed0"))
        if a.strategies:
            cells = [c for c in cells if c.parent.name in a.strategies]
        rows = []
        for cell in cells:
            print(f"[{task}] {cell.parent.name}", flush=True)
            rows.append(study_design(ev, mo, cell, lambda s: print(s, flush=True)))
        data[task] = rows
        lines = table(task, rows)
        print("\n".join(lines), flush=True)
        out_lines += lines
    if a.out:
        Path(a.out, "reference_fit.md").write_text("\n".join(out_lines))
        Path(a.out, "reference_fit.json").write_text(json.dumps(data, indent=1))


if __name__ == "__main__":
    main()
