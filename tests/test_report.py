"""The report from saved data alone: synthetic run directories (hand-written result.json and
trace.csv), the awkward cases (incomplete runs, no feasible design, torn trace lines), and the
real runs under reports/runs."""

from __future__ import annotations

import csv
import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from codesign import geometry, report, rundata

TRACE_COLUMNS = ["strategy", "task", "seed", "eval", "cpu_s", "phi", "best_phi", "feasible", "ok",
                 "status", "error", "max_violation", "n_converged", "eval_cpu_s", "mode", "design"]
REAL_RUNS = Path(__file__).resolve().parents[1] / "reports" / "runs"
MACHINE = {"codesign": "0.1.0", "python": "3.11.7", "machine": "x86_64", "processor": "x86_64",
           "cpus": 2, "memory_gb": 23.6, "casadi": "3.8.2", "jax": "0.10.2", "date": "2026-12-13 05:29:53 UTC"}


def design(k: int) -> list[float]:
    """NACA 4412 with the upper surface thickened by 0.01 k."""
    d = geometry.NACA4412.copy()
    d[:8] += 0.01 * k
    return [float(v) for v in d]


def trajectories(task: str, n: int = 5) -> list[dict]:
    out = []
    for i in range(4):
        t = np.linspace(0.0, 2.0, n)
        x0, z0 = (-8.5 - i, 1.0) if task == "perching" else (0.0, 2.0 + i)
        X = np.zeros((n, 7))
        X[:, 0] = np.linspace(x0, x0 + 8.0, n)
        X[:, 1] = np.linspace(z0, 0.0, n)
        X[:, 4], X[:, 5] = 6.0 - t, -0.5
        out.append({"t": t.tolist(), "X": X.tolist(), "U": [0.0] * n, "h": np.diff(t).tolist()})
    return out


def trace_row(strategy, task, k, cpu, phi, best, feasible=True, d=None) -> dict:
    return {"strategy": strategy, "task": task, "seed": 0, "eval": k, "cpu_s": f"{cpu:.4f}",
            "phi": "" if phi is None else f"{phi:.10g}", "best_phi": "" if best is None else f"{best:.10g}",
            "feasible": int(feasible), "ok": int(phi is not None), "status": "ok" if feasible else "infeasible",
            "error": "", "max_violation": "0", "n_converged": 4, "eval_cpu_s": "5.0", "mode": "warm",
            "design": json.dumps(d if d is not None else design(k))}


def make_run(root: Path, task: str, strategy: str, *, budget=600.0, used=100.0, stop="finished",
             phis=(17.4, 16.0, 16.5, 15.0), final=True, result=True, seed=0) -> Path:
    """A run directory: trace with the given search Phis (all feasible), and result.json."""
    d = root / "runs" / task / strategy / f"seed{seed}"
    d.mkdir(parents=True)
    rows, best = [], np.inf
    for k, phi in enumerate(phis):
        best = min(best, phi)
        rows.append(trace_row(strategy, task, k + 1, used * (k + 1) / len(phis), phi, best,
                              d=design(0) if k == 0 else design(k)))
    with open(d / "trace.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, TRACE_COLUMNS)
        w.writeheader()
        w.writerows(rows)
    if result:
        k_best = int(np.argmin(phis)) if phis else 0
        phi = float(min(phis)) + 0.1 if final and phis else None
        fr = None if phi is None else {
            "task": task, "design": design(k_best), "cost": phi, "costs": [phi] * 4, "ok": True,
            "feasible": True, "statuses": ["Solve_Succeeded"] * 4,
            "constraints": {"confidence_mean": 0.75, "lift_to_drag_mean": 2.9, "thickness_margin_min": 0.2,
                            "te_thickness": 0.00257, "max_violation": 0.0},
            "trajectories": trajectories(task)}
        payload = {"strategy": strategy, "task": task, "seed": seed, "budget_cpu_s": budget,
                   "cpu_used_s": used, "overshoot_s": max(0.0, used - budget), "n_evaluations": len(phis),
                   "stop_reason": stop, "phi": phi, "feasible": None if fr is None else True,
                   "final_cpu_s": 30.0, "machine": MACHINE, "final_record": fr}
        (d / "result.json").write_text(json.dumps(payload))
    return d


def table_row(md: str, first: str) -> list[str]:
    line = next(ln for ln in md.splitlines() if ln.startswith(f"| {first} |"))
    return [c.strip() for c in line.strip("|").split("|")]


@pytest.fixture(scope="module")
def synthetic(tmp_path_factory):
    """Two tasks, unequal budgets, a budget-stopped run at 630/600, an incomplete run with a
    torn last trace line, a run that never found a feasible design, and a bench.json."""
    root = tmp_path_factory.mktemp("report")
    make_run(root, "perching", "fixed", used=40.0, phis=(17.4,))
    make_run(root, "perching", "nested", budget=600.0, used=630.0, stop="budget")
    d = make_run(root, "perching", "evolutionary", result=False, used=90.0)
    with open(d / "trace.csv", "a") as fh:
        fh.write('evolutionary,perching,0,5,95.1,14.2,14.2,1,1,ok,,0,4,5.0,warm,"[0.18, 0.2')  # torn
    d = make_run(root, "landing", "cmaes", budget=300.0, used=305.0, stop="budget", final=False, phis=())
    (d / "trace.csv").write_text("")
    make_run(root, "landing", "fixed", used=50.0, phis=(18.7,))
    (root / "bench.json").write_text(json.dumps({
        "budget_cpu_s": 600.0, "seed": 0, "jobs": 2, "wall_s": 1234.5, "cpu_s": 2345.6,
        "started": "2026-12-13 05:00:00 UTC", "finished": "2026-12-13 05:20:34 UTC", "machine": MACHINE,
        "cells": [{"task": "perching", "strategy": "fixed", "seed": 0, "status": "done", "wall_s": 40.0, "error": None},
                  {"task": "landing", "strategy": "nested", "seed": 0, "status": "failed", "wall_s": 3.0,
                   "error": "RuntimeError: IPOPT exploded"}]}))
    return root, report.make_report(root)


def test_files_exist(synthetic):
    root, md = synthetic
    assert md == root / "results.md"
    for name in ["results.md", "results.csv", "evaluations.csv"] + [
            f"{kind}_{t}.png" for kind in ("convergence", "airfoil_evolution", "trajectories", "airfoils")
            for t in ("perching", "landing")]:
        assert (root / name).stat().st_size > 0, name


def test_cost_table_has_ours_beside_the_papers(synthetic):
    md = synthetic[1].read_text()
    assert table_row(md, "fixed")[1:5] == ["17.50", "19.06", "18.80", "182.94"]
    assert table_row(md, "nested")[1:5] == ["15.10", "13.43", "not run", "131.01"]
    assert table_row(md, "evolutionary")[1] == "incomplete"
    assert table_row(md, "cmaes")[3].startswith("n/a")  # never found a feasible design


def test_budget_accuracy_and_unequal_budgets(synthetic):
    root, md = synthetic
    text = md.read_text()
    assert "budgets differ between runs: this is not an equal-budget table" in text.lower()
    section = text.split("## Budget accuracy")[1].split("\n## ")[0]
    nested = next(ln for ln in section.splitlines() if ln.startswith("| perching | nested |"))
    assert "| 600 | 630.0 | 1.050 | 30.0 | budget | within target |" in nested
    cmaes = next(ln for ln in section.splitlines() if ln.startswith("| landing | cmaes |"))
    assert "| 1.017 |" in cmaes
    assert "finished early" in next(ln for ln in section.splitlines() if ln.startswith("| perching | fixed |"))
    rows = {(r["task"], r["strategy"]): r for r in csv.DictReader(open(root / "results.csv"))}
    assert float(rows["perching", "nested"]["cpu_ratio"]) == pytest.approx(1.05)
    assert rows["perching", "evolutionary"]["status"] == "incomplete"
    assert rows["landing", "cmaes"]["phi"] == ""


def test_incomplete_run_and_torn_trace(synthetic):
    root, md = synthetic
    assert "| perching | evolutionary | 0 | incomplete |" in md.read_text()
    ev = list(csv.DictReader(open(root / "evaluations.csv")))
    evo = [r for r in ev if r["strategy"] == "evolutionary"]
    assert len(evo) == 4 and all(r["run_status"] == "incomplete" for r in evo)  # torn 5th line dropped
    assert {"strategy", "task", "seed", "cpu_s", "phi", "best_phi", "feasible", "status", "error"} <= set(ev[0])


def test_provenance_from_bench_json(synthetic):
    text = synthetic[1].read_text()
    assert "1234 s wall, 2346 CPU s" in text and "jobs 2" in text
    assert "2026-12-13 05:00:00 UTC" in text and "2026-12-13 05:20:34 UTC" in text
    assert "IPOPT exploded" in text and "| landing | nested |" in text
    assert "casadi 3.8.2" in text and "Report-time versions" in text and "numpy" in text
    assert "budget is not the bench's 600" in text  # landing/cmaes ran at 300


def test_equal_budgets_without_bench(tmp_path):
    m = dict(MACHINE, numpy="9.9.9")
    d = make_run(tmp_path, "landing", "nested", budget=300.0, used=200.0)
    r = json.loads((d / "result.json").read_text())
    (d / "result.json").write_text(json.dumps({**r, "machine": m}))
    make_run(tmp_path, "landing", "fixed", budget=300.0, used=50.0, phis=(18.7,))
    text = report.make_report(tmp_path).read_text()
    assert "Budget: 300 CPU s per run" in text and "budgets differ" not in text.lower()
    assert "numpy 9.9.9" in text and "## Bench" not in text
    assert not (tmp_path / "trajectories_perching.png").exists()
    assert (tmp_path / "trajectories_landing.png").is_file()


def test_improvements_follow_the_best_so_far():
    rows = [trace_row("x", "perching", 1, 1.0, 17.0, 17.0), trace_row("x", "perching", 2, 2.0, 18.0, 17.0),
            trace_row("x", "perching", 3, 3.0, 12.0, 17.0, feasible=False),
            trace_row("x", "perching", 4, 4.0, 16.0, 16.0)]
    rows = [{k: str(v) for k, v in r.items()} for r in rows]
    assert [(c, p) for c, p, _ in rundata._improvements(rows)] == [(1.0, 17.0), (4.0, 16.0)]


def test_real_runs(tmp_path):
    if not REAL_RUNS.is_dir():
        pytest.skip("no reports/runs")
    shutil.copytree(REAL_RUNS, tmp_path / "runs")
    text = report.make_report(tmp_path).read_text()
    for s in ("fixed", "sequential", "evolutionary", "cmaes", "nested"):
        assert f"| {s} |" in text
    assert "## Budget accuracy" in text
    for t in ("perching", "landing"):
        for kind in ("convergence", "airfoil_evolution", "trajectories", "airfoils"):
            assert (tmp_path / f"{kind}_{t}.png").stat().st_size > 0


def test_null_phi_corrupt_result_and_missing_trajectories(tmp_path):
    d = make_run(tmp_path, "perching", "cmaes", budget=300.0, used=310.0, stop="budget")
    r = json.loads((d / "result.json").read_text())
    r["final_record"]["trajectories"] = [None, None, None, None]
    (d / "result.json").write_text(json.dumps({**r, "phi": None, "feasible": False}))
    d = make_run(tmp_path, "perching", "nested")
    (d / "result.json").write_text((d / "result.json").read_text()[:200])  # killed while writing
    (tmp_path / "bench.json").write_text("{not json")
    text = report.make_report(tmp_path).read_text()
    assert table_row(text, "cmaes")[1] == "n/a (no feasible design)"
    assert table_row(text, "nested")[1] == "incomplete"
    assert "| perching | cmaes | 0 | 300 | 310.0 | 1.033 | 10.0 | budget | within target |" in text
    assert (tmp_path / "airfoil_evolution_perching.png").is_file()
