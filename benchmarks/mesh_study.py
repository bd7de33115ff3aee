"""Which transcription resolves the glider? Accuracy and CPU time of candidate meshes.

For each task and each candidate mesh (free steps N, Hermite-Simpson segments per step,
h_max), NACA 4412 is evaluated cold (the Evaluator's two starts per state), a nearby design
is evaluated warm from that record, and the cold solutions are audited by
`codesign.inner.verify` (local error, open-loop replay, 2x refinement; a Radau mesh also by degree
+ 2 on the same intervals, `Verifier(refinement="degree")`). Prints one row per (task, mesh),
with each state's refined solve (status, IPOPT iterations), and writes <out>/mesh_study.md.

    .venv/bin/python -P benchmarks/mesh_study.py --out reports
    .venv/bin/python -P benchmarks/mesh_study.py --tasks perching --meshes 50x1:0.1 50x2:0.1 --states 0
    .venv/bin/python -P benchmarks/mesh_study.py --tasks perching --meshes 50x4u/3:0.1@0.25,0.5 \
        --design reports/runs/perching/sequential/seed0/best_design.json
    .venv/bin/python -P benchmarks/mesh_study.py --tasks perching --meshes 60x4u/3:0.1@0.25,0.25,0.5,0.5 \
        60x1u:0.1@0.25,0.25,0.5,0.5+radau3 --out reports --name radau_mesh.md   # issue #23, lever 2
"""

from __future__ import annotations

import argparse
import shlex
import sys
import time
from pathlib import Path

import numpy as np

from codesign import geometry
from codesign.evaluator import Evaluator
from codesign.task import load_task
from codesign.inner.verify import Verifier

DEFAULT_MESHES = ["50x1:0.1", "50x2:0.1", "50x4:0.1", "50x2u/2:0.1", "50x4u/3:0.1"]


def parse_mesh(text: str) -> dict:
    """'NxS[u][/L]:HMAX[@R1,R2,...][+radauD]' -> task overrides: horizon N free steps, S
    segments each, 'u' for uniform steps (one free duration), L cold-start levels (mesh
    sequencing), h_max HMAX s, the first steps' relative lengths R1, R2, ... (`start_steps`: a
    graded start), and '+radauD[/C]' for Radau collocation of degree D (default Hermite-Simpson),
    its cold starts solved at degree C first (`cold_degree`)."""
    text, _, scheme = text.partition("+")
    radau = {}
    if scheme:
        degree, _, cold = scheme[5:].partition("/")
        if not scheme.startswith("radau") or not degree.isdigit() or not (cold.isdigit() or not cold):
            raise SystemExit(f"mesh {text}+{scheme}: the transcription suffix is +radauD[/C] (D the degree, "
                             "C the cold path's first degree)")
        radau = {"transcription": "radau", "degree": int(degree), "cold_degree": int(cold or 0)}
    text, _, grading = text.partition("@")
    steps, rest = text.split("x")
    rest, h_max = rest.split(":")
    rest, _, levels = rest.partition("/")
    uniform = rest.endswith("u")
    return {"horizon": int(steps), "segments": int(rest.rstrip("u")), "h_max": float(h_max),
            "uniform_steps": uniform, "cold_levels": int(levels or 1),
            "start_steps": [float(r) for r in grading.split(",")] if grading else [], **radau}


def nearby(design: np.ndarray, seed: int = 0, scale: float = 0.005) -> np.ndarray:
    """A design a small random step from `design` (the warm path's typical request)."""
    d = design + scale * np.random.default_rng(seed).standard_normal(design.shape)
    d[17] = design[17]
    return geometry.validate_design(d)


def study(task_name: str, mesh: str, states: list[int] | None, design: np.ndarray = geometry.NACA4412) -> dict:
    base = load_task(task_name)
    over = {**parse_mesh(mesh), "duration_guess": base.ocp.duration_guess}
    if states is not None:
        over["initial_states"] = [list(base.ocp.initial_states[i]) for i in states]
    task = base.with_overrides(**over)
    ev = Evaluator(task)
    t0 = time.process_time()
    rec = ev.evaluate(design)
    cold = time.process_time() - t0
    warm_rec = ev.evaluate(nearby(design), start=rec)
    report = Verifier(task, ev.ocp).audit(rec.design, rec.W, rec.solutions)
    s = report.states
    by_degree = (Verifier(task, ev.ocp, refinement="degree").audit(rec.design, rec.W, rec.solutions)
                 if task.ocp.transcription == "radau" else None)
    def worst(key):
        vals = [getattr(a, key) for a in s]
        return None if any(v is None for v in vals) else max(abs(v) for v in vals)
    jac, hess = ev.ocp.nlp_function("nlp_jac_g"), ev.ocp.nlp_function("nlp_hess_l")
    size = {"variables": ev.ocp.n_x, "constraints": len(ev.ocp.lbg),
            "kkt_nnz": jac.sparsity_out(1).nnz() + hess.sparsity_out(0).nnz(),
            "points": len(ev.ocp.node0) + len(ev.ocp.mid0),
            "cold_iterations": sum(x.iterations for x in rec.solutions if x.success),
            "warm_iterations": sum(x.iterations for x in warm_rec.solutions if x is not None and x.success)}
    return {**size, "task": task_name, "mesh": mesh, "intervals": task.ocp.horizon * task.ocp.segments,
            "phi": rec.cost, "cold_s": cold, "warm_s": warm_rec.cpu_s, "warm_ok": warm_rec.ok,
            "compile_s": ev.compile_cpu_s, "local": worst("local_error_max"),
            "replay": worst("replay_change"), "refined": report.phi_change, "passed": report.passed,
            "verify_s": report.cpu_s, "h_max_used": max(float(np.max(x.h)) for x in rec.solutions if x.success),
            "duration": [round(float(x.duration), 3) for x in rec.solutions if x.success],
            "per_state_local": [a.local_error_max for a in s],
            "refined_status": [solves(a) for a in s],
            "degree_refined": by_degree.phi_change if by_degree else None,
            "degree_passed": by_degree.passed if by_degree else None,
            "degree_status": [solves(a) for a in by_degree.states] if by_degree else []}


def solves(a) -> str:
    """One state's refined solve: IPOPT iterations, its status when not a success, its change."""
    ok = a.refined_status == "Solve_Succeeded"
    change = f" {a.refined_change:+.1e}" if a.refined_change is not None else ""
    return f"{a.refined_iterations}{'' if ok else ' ' + str(a.refined_status)}{change}"


def command() -> str:
    """This invocation's command line, as a user would type it from the repository's root."""
    return " ".join([".venv/bin/python -P benchmarks/mesh_study.py"] + [shlex.quote(x) for x in sys.argv[1:]])


def fmt(v, spec=".3g"):
    return "n/a" if v is None else format(v, spec)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--tasks", nargs="+", default=["perching", "landing"])
    ap.add_argument("--meshes", nargs="+", default=DEFAULT_MESHES, help="NxS:HMAX (steps x segments : h_max s)")
    ap.add_argument("--states", nargs="*", type=int, default=None, help="initial-state indices (default all)")
    ap.add_argument("--design", default=None, help="design file (default NACA 4412)")
    ap.add_argument("--out", default=None)
    ap.add_argument("--name", default="mesh_study.md", help="file written in --out")
    a = ap.parse_args()
    design = geometry.NACA4412 if a.design is None else geometry.load_design(a.design)
    name = "NACA 4412" if a.design is None else a.design
    head = (f"| task | mesh N x segments : h_max @ start steps + transcription | intervals | points | variables | "
            f"constraints | KKT nnz | Phi ({name}) | max local error | "
            "max replay change | Phi change 2x | passed | refined solves 2x (its, change) | Phi change degree + 2 | "
            "passed, degree + 2 | refined solves degree + 2 | cold eval s | cold its | warm eval s | warm its | "
            "verify s | durations s |")
    lines = ["# Mesh study: accuracy and CPU time of candidate transcriptions", "",
             f"`{command()}`", "",
             f"{name}, {time.strftime('%Y-%m-%d %H:%M %Z')}, CPU seconds, one thread.",
             "Local error: one-interval gap scaled by max(1, max |x_i|) (target <= 1e-3); replay: relative change",
             "of a terminal cost flown open loop (target 5 %); refinement: relative change of Phi with twice the",
             "segments per step (target 1 %); a Radau mesh also with its degree raised by 2 on the same intervals",
             "(p-refinement, not the check's rule: measured beside it). Warm eval: a design 0.005 away, from",
             "NACA 4412's solutions. Verify s: the audit with 2x refinement.", "",
             head, "| " + " | ".join(["---"] * 2 + ["---:"] * 10 + ["---"] + ["---:", "---", "---"] + ["---:"] * 6) + " |"]
    print(head, flush=True)
    for t in a.tasks:
        for m in a.meshes:
            r = study(t, m, a.states, design)
            row = (f"| {t} | {m} | {r['intervals']} | {r['points']} | {r['variables']} | {r['constraints']} | "
                   f"{r['kkt_nnz']} | {fmt(r['phi'], '.3f')} | {fmt(r['local'])} | "
                   f"{fmt(r['replay'])} | {fmt(r['refined'])} | {r['passed']} | {'; '.join(r['refined_status'])} | "
                   f"{fmt(r['degree_refined'])} | {fmt(r['degree_passed'], '')} | {'; '.join(r['degree_status']) or 'n/a'} | "
                   f"{r['cold_s']:.1f} | "
                   f"{r['cold_iterations']} | {r['warm_s']:.2f}{'' if r['warm_ok'] else ' (failed)'} | "
                   f"{r['warm_iterations']} | {r['verify_s']:.1f} | {r['duration']} |")
            lines.append(row)
            print(row, "per-state local:", [fmt(v) for v in r["per_state_local"]], flush=True)
    if a.out:
        path = Path(a.out) / a.name
        path.write_text("\n".join(lines) + "\n")
        print(path)


if __name__ == "__main__":
    main()
