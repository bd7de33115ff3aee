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


THRESHOLDS = {"local_error_max": 1e-3, "refinement_change_max": 0.01, "replay_change_max": 0.05,
              "cl_rms_max": 0.03, "cd_rel_rms_max": 0.1, "cm_rms_max": 0.01, "rtol": 1e-10, "atol": 1e-12}
MESH = {"horizon": 50, "segments": 1, "intervals": 50, "refined_segments": 2, "h_min": 0.005, "h_max": 0.1}
STATE_KEYS = {"local_error_max", "local_error_by_state", "replay_terminal_cost", "terminal_cost",
              "refined_terminal_cost", "surrogate_errors", "min_confidence_visited", "post_stall_time_fraction"}
COMPONENTS = ["x", "z", "theta", "phi", "xdot", "zdot", "thetadot"]


def verify_state(i: int, cost: float, *, local_error: float = 2e-5, replay: float = 0.004,
                 refined: float = -0.002) -> dict:
    """One state's audit as `VerifyReport.to_dict` writes it; its checks follow the thresholds."""
    by = dict.fromkeys(COMPONENTS, local_error / 10)
    by["zdot"] = local_error
    checks = {"converged": True, "local_error": local_error <= THRESHOLDS["local_error_max"],
              "replay": abs(replay) <= THRESHOLDS["replay_change_max"], "surrogate": True,
              "refined_converged": True}
    return {"index": i, "status": "Solve_Succeeded", "terminal_cost": cost, "local_error_max": local_error,
            "local_error_by_state": by, "local_error_worst_interval": 7, "local_error_worst_h": 0.02,
            "intervals": 50, "scale": dict.fromkeys(COMPONENTS, 1.0),
            "replay_terminal_cost": cost * (1 + replay), "replay_change": replay,
            "refined_terminal_cost": cost * (1 + refined), "refined_change": refined,
            "refined_status": "Solve_Succeeded", "refined_iterations": 12,
            "surrogate_errors": {"n_points": 101, "n_collocation_points": 101, "cl_max": 0.02, "cl_rms": 0.008,
                                 "cd_rel_max": 0.05, "cd_rel_rms": 0.021, "cm_max": 0.004, "cm_rms": 0.0017},
            "min_confidence_visited": 0.71, "post_stall_time_fraction": 0.12, "checks": checks,
            "passed": all(checks.values()), "error": None}


def verify_dict(task: str, d: list[float], phi: float, states: list[dict] | None = None) -> dict:
    """A design's audit (`VerifyReport.to_dict`): four passing states of cost `phi` unless
    `states` is given; its Phi is the mean of the states' terminal costs."""
    states = states if states is not None else [verify_state(i, phi) for i in range(4)]
    phi = float(np.mean([s["terminal_cost"] for s in states]))
    refined = [s["refined_terminal_cost"] for s in states]
    phi_refined = float(np.mean(refined)) if all(c is not None for c in refined) else None
    change = None if phi_refined is None else (phi_refined - phi) / phi
    return {"task": task, "design": d, "phi": phi, "phi_refined": phi_refined, "phi_change": change,
            "phi_replay": float(np.mean([s["replay_terminal_cost"] for s in states])),
            "passed": all(s["passed"] for s in states) and change is not None and abs(change) <= 0.01,
            "cpu_s": 41.5, "scaling": "gap / max(1, max_t |x_i(t)|) per state component i, over the solver's "
            "trajectory", "thresholds": THRESHOLDS, "mesh": MESH, "states": states}


def trace_row(strategy, task, k, cpu, phi, best, feasible=True, d=None) -> dict:
    return {"strategy": strategy, "task": task, "seed": 0, "eval": k, "cpu_s": f"{cpu:.4f}",
            "phi": "" if phi is None else f"{phi:.10g}", "best_phi": "" if best is None else f"{best:.10g}",
            "feasible": int(feasible), "ok": int(phi is not None), "status": "ok" if feasible else "infeasible",
            "error": "", "max_violation": "0", "n_converged": 4, "eval_cpu_s": "5.0", "mode": "warm",
            "design": json.dumps(d if d is not None else design(k))}


def make_run(root: Path, task: str, strategy: str, *, budget=600.0, used=100.0, stop="finished",
             phis=(17.4, 16.0, 16.5, 15.0), final=True, result=True, seed=0, verify="pass") -> Path:
    """A run directory: trace with the given search Phis (all feasible), and result.json with
    `verify`: "pass" (a passing audit of the final design, null without one), a verify dict,
    or None (no "verify" key, as in runs made before `codesign verify`)."""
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
        if verify == "pass":
            payload["verify"] = None if fr is None else verify_dict(task, fr["design"], phi)
        elif verify is not None:
            payload["verify"] = verify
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
    assert [(c, p) for c, p, _ in rundata.improvements(rows)] == [(1.0, 17.0), (4.0, 16.0)]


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


def test_failed_and_missing_verification(tmp_path):
    """A final design that failed its audit is shown FAILED with the failed checks, in the
    Runs table, the cost table and the Verification section; one never audited as 'not
    verified'; neither is hidden."""
    states = [verify_state(0, 12.0, local_error=4e-3, replay=-0.08), verify_state(1, 11.5),
              verify_state(2, 11.6, replay=0.02), verify_state(3, 13.8)]
    make_run(tmp_path, "perching", "nested", verify=verify_dict("perching", design(3), 15.1, states))
    make_run(tmp_path, "perching", "fixed", used=40.0, phis=(17.4,), verify=None)
    make_run(tmp_path, "landing", "fixed", used=50.0, phis=(18.7,))
    text = report.make_report(tmp_path).read_text()
    runs = text.split("## Runs")[1].split("\n## ")[0]
    nested = table_row(runs, "perching | nested")
    assert nested[12:17] == ["FAILED (local_error, replay)", "4.0e-03", "-0.20%", "8.00%", "ok"]
    assert table_row(runs, "perching | fixed")[12] == "not verified"
    assert table_row(runs, "landing | fixed")[12:15] == ["passed", "2.0e-05", "-0.20%"]
    cost = text.split("## Runs")[0]
    assert table_row(cost, "nested")[1] == "15.10 (verify FAILED)"
    assert table_row(cost, "fixed")[1] == "17.50 (not verified)" and table_row(cost, "fixed")[3] == "18.80"
    assert "Landing (paper) [1]" in cost and "cbe0783 gives 30.20 for Fixed" in cost and "paper_gap.md" in cost
    assert "'(verify FAILED)'" in cost and "'(not verified)'" in cost
    section = text.split("## Verification")[1].split("\n## ")[0]
    rows = [ln for ln in section.splitlines() if ln.startswith("| perching | nested |")]
    assert [table_row(ln, "perching | nested")[3] for ln in rows] == ["1", "2", "3", "4"]
    first = table_row(rows[0], "perching | nested")
    assert first[5:11] == ["12.0000", "4.0e-03 (zdot)", "11.0400", "-8.00%", "11.9760", "-0.20%"]
    assert first[11:16] == ["0.0080", "0.0210", "0.0017", "0.710", "12.00%"]
    assert first[16] == "FAILED (local_error, replay)" and table_row(rows[1], "perching | nested")[16] == "yes"
    assert "| landing | fixed | 0 | 1 |" in section and "| perching | fixed |" not in section.split("Not verified")[0]
    assert "Not verified (final design but no audit in result.json): perching/fixed/seed0" in section
    assert "local error <= 0.001" in section and "|replay change| <= 5%" in section and "<= 1%" in section
    assert "max(1, max_t |x_i(t)|)" in section
    assert "Mesh (perching, landing: 50 free steps x 1 Hermite-Simpson segments = 50 intervals" in section
    assert f"codesign verify --run {tmp_path.as_posix()}/runs/<task>/<strategy>/seed<k>" in section
    rows = {(r["task"], r["strategy"]): r for r in csv.DictReader(open(tmp_path / "results.csv"))}
    assert rows["perching", "nested"]["verified"] == "failed"
    assert float(rows["perching", "nested"]["local_error_max"]) == pytest.approx(4e-3)
    assert float(rows["perching", "nested"]["replay_change_max"]) == pytest.approx(0.08)
    assert float(rows["perching", "nested"]["phi_refined_change"]) == pytest.approx(-0.002)
    assert rows["perching", "fixed"]["verified"] == "not verified" and rows["landing", "fixed"]["verified"] == "passed"


def test_refinement_failure_is_named(tmp_path):
    """Phi moving more than the tolerance under mesh refinement fails the design even when
    every state passes its own checks."""
    states = [verify_state(i, 15.1, refined=-0.03) for i in range(4)]
    v = verify_dict("perching", design(3), 15.1, states)
    assert not v["passed"]
    make_run(tmp_path, "perching", "nested", verify=v)
    text = report.make_report(tmp_path).read_text()
    assert table_row(text, "perching | nested")[12:15] == ["FAILED (refinement)", "2.0e-05", "-3.00%"]


def test_unconverged_state_and_no_final_design(tmp_path):
    """A state whose OCP did not converge is a failed audit with its error; a run without a
    final design has nothing to verify."""
    dead = {"index": 2, "status": "Infeasible_Problem_Detected", "terminal_cost": None, "local_error_max": None,
            "local_error_by_state": {}, "replay_terminal_cost": None, "replay_change": None,
            "refined_terminal_cost": None, "refined_change": None, "surrogate_errors": {},
            "min_confidence_visited": None, "post_stall_time_fraction": None, "checks": {"converged": False},
            "passed": False, "error": "the OCP did not converge"}
    v = {**verify_dict("perching", design(3), 15.1), "phi": None, "phi_refined": None, "phi_change": None,
         "passed": False}
    v["states"][2] = dead
    make_run(tmp_path, "perching", "nested", verify=v)
    make_run(tmp_path, "perching", "cmaes", final=False, phis=())
    text = report.make_report(tmp_path).read_text()
    assert table_row(text, "perching | nested")[12:14] == ["FAILED (converged)", "2.0e-05"]
    assert table_row(text, "perching | cmaes")[12] == "n/a (no final design)"
    section = text.split("## Verification")[1]
    row = next(ln for ln in section.splitlines() if ln.startswith("| perching | nested | 0 | 3 |"))
    cells = table_row(row, "perching | nested")
    assert cells[4:7] == ["Infeasible_Problem_Detected", "n/a", "n/a"]
    assert cells[16] == "FAILED (converged): the OCP did not converge"


def test_committed_runs_carry_their_verification():
    """Every committed run with a final design carries the audit of that design (result.json's
    "verify", from `codesign verify`), with every field the report reads."""
    results = sorted(REAL_RUNS.glob("*/*/seed*/result.json"))
    if not results:
        pytest.skip("no reports/runs")
    problems = []
    for path in results:
        res = json.loads(path.read_text())
        if res.get("final_record") is None:
            continue
        where = path.parent.relative_to(REAL_RUNS)
        v = res.get("verify")
        if not isinstance(v, dict):
            problems.append(f"{where}: no verify record of its final design")
            continue
        missing = {"task", "design", "states", "phi", "phi_refined", "passed"} - set(v)
        if missing or not v.get("states"):
            problems.append(f"{where}: verify lacks {sorted(missing) or 'states'}")
            continue
        problems += [f"{where} state {s.get('index')}: lacks {sorted(STATE_KEYS - set(s))}"
                     for s in v["states"] if STATE_KEYS - set(s)]
    assert not problems, "\n".join(problems)
