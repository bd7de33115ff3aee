"""The report from saved data alone: synthetic run directories (hand-written result.json,
score.json and trace.csv), the awkward cases (incomplete runs, no feasible design, torn trace
lines, a missing score.json), the aggregation over seeds, the anytime view, the agreement
with `codesign evaluate`, and the real runs under reports/runs."""

from __future__ import annotations

import csv
import json
import re
import shutil
from pathlib import Path

import numpy as np
import pytest

from codesign import geometry
from codesign.report import page as report, rundata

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


RULE = "per state: cold, homotopy, own and pool candidates; lowest verified objective wins (test rule)"


def real_runs_scored() -> bool:
    """Whether the committed runs carry the bench's pooled scores yet (score.json)."""
    return any(REAL_RUNS.glob("*/*/seed*/score.json"))


def trace_row(strategy, task, k, cpu, phi, best, feasible=True, d=None, seed=0, objective=None) -> dict:
    return {"strategy": strategy, "task": task, "seed": seed, "eval": k, "cpu_s": f"{cpu:.4f}",
            "phi": "" if phi is None else f"{phi:.10g}", "best_phi": "" if best is None else f"{best:.10g}",
            **({} if objective is None else {"objective": f"{objective:.10g}"}),
            "feasible": int(feasible), "ok": int(phi is not None), "status": "ok" if feasible else "infeasible",
            "error": "", "max_violation": "0", "n_converged": 4, "eval_cpu_s": "5.0", "mode": "warm",
            "design": json.dumps(d if d is not None else design(k))}


#: a synthetic final record's state i has OCP objective OBJECTIVE + Phi + i (under the task
#: surrogate) and REFERENCE_OBJECTIVE + Phi + i under NeuralFoil: mean objective = that + Phi + 1.5
OBJECTIVE, REFERENCE_OBJECTIVE = 600.0, 610.0


def score_dict(phi: float | None, sources: list[str], run_sources: list[str] | None = None) -> dict | None:
    """A score dict (`Score.to_dict`) whose states won from `sources`, every cost `phi`."""
    if phi is None:
        return None
    return {"rule": RULE, "homotopy_steps": 8, "verify_candidates": 3, "phi": phi, "verified": True,
            "feasible": True, "cpu_s": 12.0,
            "states": [{"index": i, "source": src, "verified": True, "objective": phi + 1.0, "terminal_cost": phi,
                        "candidates": []} for i, src in enumerate(sources)]}


def make_run(root: Path, task: str, strategy: str, *, budget=600.0, used=100.0, stop="finished",
             phis=(17.4, 16.0, 16.5, 15.0), final=True, result=True, seed=0, verify="pass",
             pooled=None, phi_run=None, standalone=None, sources=None, score=True,
             peak_rss={"process": 1400.0, "children": 650.0}, reference_gap: float | None = 0.0,
             objectives=None) -> Path:
    """A run directory: trace with the given search Phis (all feasible, at CPU s used*(k+1)/n),
    result.json (the run's own score `phi_run`, "verify" null as in bench cells) and, with
    `score`, score.json: the pooled Phi `pooled` (default min(phis) + 0.1), `standalone`
    (default the pooled Phi), the winning `sources` (default "run" for each state) and
    `verify`: "pass" (a passing audit of the final design, null without one), a verify dict,
    or None (no "verify" key); its Phi under NeuralFoil is the pooled Phi x (1 + `reference_gap`)
    (None: scored without the reference stage). `objectives`: the trace's mean OCP objective per
    row (None: a trace written before that column existed)."""
    d = root / "runs" / task / strategy / f"seed{seed}"
    d.mkdir(parents=True)
    rows, best = [], np.inf
    for k, phi in enumerate(phis):
        best = min(best, phi)
        rows.append(trace_row(strategy, task, k + 1, used * (k + 1) / len(phis), phi, best,
                              d=design(0) if k == 0 else design(k), seed=seed,
                              objective=objectives[k] if objectives else None))
    with open(d / "trace.csv", "w", newline="") as fh:
        # the trace of a run made before the objective column existed, unless objectives are given
        w = csv.DictWriter(fh, TRACE_COLUMNS + (["objective"] if objectives else []))
        w.writeheader()
        w.writerows(rows)
    if not result:
        return d
    k_best = int(np.argmin(phis)) if phis else 0
    phi = (pooled if pooled is not None else float(min(phis)) + 0.1) if final and phis else None
    run_phi = phi_run if phi_run is not None else phi
    fr = None if phi is None else {
        "task": task, "design": design(k_best), "cost": phi, "costs": [phi] * 4, "ok": True,
        "feasible": True, "statuses": ["Solve_Succeeded"] * 4,
        "states": [{"index": i, "cost": phi, "objective": OBJECTIVE + phi + i} for i in range(4)],
        "constraints": {"confidence_mean": 0.75, "lift_to_drag_mean": 2.9, "thickness_margin_min": 0.2,
                        "te_thickness": 0.00257, "max_violation": 0.0},
        "trajectories": trajectories(task)}
    payload = {"strategy": strategy, "task": task, "seed": seed, "budget_cpu_s": budget,
               "cpu_used_s": used, "overshoot_s": max(0.0, used - budget), "n_evaluations": len(phis),
               "stop_reason": stop, "phi": run_phi, "feasible": None if fr is None else True,
               "final_cpu_s": 30.0, "machine": MACHINE, "final_record": fr, "verify": None, "peak_rss_mb": peak_rss,
               "score": score_dict(run_phi, ["glide", "homotopy", "own", "continuation"])}
    (d / "result.json").write_text(json.dumps(payload))
    if score:
        write_score(d, payload, phi, standalone, sources, verify, reference_gap)
    return d


def write_score(d: Path, res: dict, phi: float | None, standalone: float | None, sources: list[str] | None,
                verify, reference_gap: float | None = 0.0) -> None:
    """score.json as `codesign rescore` writes it (the no-final-design form when `phi` is None)."""
    cell = f"{res['task']}/{res['strategy']}/seed{res['seed']}"
    base = {"cell": cell, "task": res["task"], "strategy": res["strategy"], "seed": res["seed"],
            "scored": "2026-12-16 08:00:00 UTC", "command": "codesign rescore", "phi_run": res["phi"]}
    if phi is None:
        out = {**base, "phi": None, "score": None, "verify": None, "final_record": None, "pool": [],
               "note": "the run has no final design (no feasible design was found)"}
    else:
        out = {**base, "phi": phi, "phi_cold": phi + 0.5, "phi_standalone": standalone if standalone is not None
               else phi, "phi_own": phi + 0.2, "feasible": True, "cpu_s": 40.0,
               "pool": [f"pool:{res['task']}/fixed/seed0"], "score": score_dict(phi, sources or ["run"] * 4),
               "final_record": res["final_record"]}
        if verify == "pass":
            out["verify"] = verify_dict(res["task"], res["final_record"]["design"], phi)
        elif verify is not None:
            out["verify"] = verify
        if reference_gap is not None:
            out["phi_reference"], out["reference_gap"] = phi * (1 + reference_gap), reference_gap
            out["score"]["phi_reference"] = out["phi_reference"]
            out["score"]["reference"] = {"rule": "test reference rule", "verified": True, "states": []}
            out["reference_record"] = {"states": [{"index": i, "cost": out["phi_reference"],
                                                   "objective": REFERENCE_OBJECTIVE + phi + i} for i in range(4)]}
    (d / "score.json").write_text(json.dumps(out))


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
            f"{kind}_{t}.png" for kind in ("convergence", "anytime", "airfoil_evolution", "trajectories", "airfoils")
            for t in ("perching", "landing")]:
        assert (root / name).stat().st_size > 0, name


def test_cost_table_has_ours_beside_the_papers(synthetic):
    md = synthetic[1].read_text()
    assert table_row(md, "fixed")[1:9] == ["17.50", "17.50", "+0.0 %", "19.06", "18.80", "18.80", "+0.0 %", "182.94"]
    assert table_row(md, "nested")[1:9] == ["15.10", "15.10", "+0.0 %", "13.43", "not run", "not run", "n/a", "131.01"]
    assert table_row(md, "evolutionary")[1] == "incomplete"
    assert table_row(md, "cmaes")[5].startswith("n/a")  # never found a feasible design


def rows_of(root: Path) -> dict:
    return {(r["task"], r["strategy"]): r for r in csv.DictReader(open(root / "results.csv"))}


def test_budget_accuracy_and_unequal_budgets(synthetic):
    root, md = synthetic
    text = md.read_text()
    assert "budgets differ between runs: this is not an equal-budget table" in text.lower()
    section = text.split("## Budget accuracy")[1].split("\n## ")[0]
    nested = next(ln for ln in section.splitlines() if ln.startswith("| perching | nested |"))
    assert "| 600 | 630.0 | 1.050 | 30.0 | budget | within target | 1400 / 650 |" in nested
    assert re.search(r"Peak resident memory \(.*\): 1400-1400 MB over \d+ of \d+ runs; its finished child "
                     r"processes \(evaluation workers\): up to 650 MB\.", section)
    assert float(rows_of(root)["perching", "nested"]["peak_rss_process_mb"]) == 1400.0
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


def test_a_resumed_bench_names_its_last_invocation(tmp_path):
    """bench.json is written when an invocation ends: a bench resumed across machines records
    only the last invocations, and the header says its span is the last one's, not the bench's."""
    make_run(tmp_path, "landing", "fixed", budget=300.0, used=50.0, phis=(18.7,))
    (tmp_path / "bench.json").write_text(json.dumps({
        "budget_cpu_s": 300.0, "started": "2026-12-24 00:14:11 UTC", "finished": "2026-12-24 00:14:49 UTC",
        "wall_s": 38.0, "cpu_s": 73.0, "invocations": 2, "total_wall_s": 3733.0, "total_cpu_s": 6818.0}))
    text = tables(tmp_path).read_text()
    assert ("Bench (the last of 2 recorded invocations; bench.log has them all): started 2026-12-24 00:14:11 UTC"
            in text)
    assert "over its 2 recorded invocations (killed or stopped, and resumed): 3733 s wall" in text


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


@pytest.mark.skipif(not real_runs_scored(), reason="reports/runs has no score.json yet: the bench that "
                    "writes the pooled scores has not finished (runs again once it has)")
def test_real_runs(tmp_path):
    shutil.copytree(REAL_RUNS, tmp_path / "runs")
    text = report.make_report(tmp_path).read_text()
    for s in ("fixed", "sequential", "evolutionary", "cmaes", "nested"):
        assert f"| {s} |" in text
    assert "## Budget accuracy" in text
    for t in ("perching", "landing"):
        for kind in ("convergence", "anytime", "airfoil_evolution", "trajectories", "airfoils"):
            assert (tmp_path / f"{kind}_{t}.png").stat().st_size > 0


def test_null_phi_corrupt_result_and_missing_trajectories(tmp_path):
    d = make_run(tmp_path, "perching", "cmaes", budget=300.0, used=310.0, stop="budget")
    r = json.loads((d / "score.json").read_text())
    r["final_record"]["trajectories"] = [None, None, None, None]
    (d / "score.json").write_text(json.dumps({**r, "phi": None, "feasible": False}))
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
    text = tables(tmp_path).read_text()
    runs = text.split("## Runs")[1].split("\n## ")[0]
    nested = table_row(runs, "perching | nested")
    assert nested[18:23] == ["FAILED (local_error, replay)", "4.0e-03", "-0.20%", "8.00%", "ok"]
    assert table_row(runs, "perching | fixed")[18] == "not verified"
    assert table_row(runs, "landing | fixed")[18:21] == ["passed", "2.0e-05", "-0.20%"]
    cost = text.split("## Runs")[0]
    # the ranked cell carries one verdict, its own (issue #37): the task surrogate's audit is the Runs
    # table's and the Verification section's, not the ranked number's
    assert table_row(cost, "nested")[1] == "15.10"
    assert table_row(cost, "fixed")[1] == "17.50" and table_row(cost, "fixed")[5] == "18.80"
    assert "Landing (paper) [1]" in cost and "cbe0783 gives 30.20 for Fixed" in cost and "paper_gap.md" in cost
    assert "(verify FAILED)" not in cost and "(not verified)" not in cost
    section = text.split("## Verification")[1].split("\n## ")[0]
    rows = [ln for ln in section.splitlines() if ln.startswith("| perching | nested |")]
    assert [table_row(ln, "perching | nested")[3] for ln in rows] == ["1", "2", "3", "4"]
    first = table_row(rows[0], "perching | nested")
    assert first[5:11] == ["12.0000", "4.0e-03 (zdot)", "11.0400", "-8.00%", "11.9760", "-0.20%"]
    assert first[11:16] == ["0.0080", "0.0210", "0.0017", "0.710", "12.00%"]
    assert first[16] == "FAILED (local_error, replay)" and table_row(rows[1], "perching | nested")[16] == "yes"
    assert "| landing | fixed | 0 | 1 |" in section and "| perching | fixed |" not in section.split("Not verified")[0]
    assert "Not verified (final design but no audit in score.json): perching/fixed/seed0" in section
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
    text = tables(tmp_path).read_text()
    assert table_row(text, "perching | nested")[18:21] == ["FAILED (refinement)", "2.0e-05", "-3.00%"]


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
    text = tables(tmp_path).read_text()
    assert table_row(text, "perching | nested")[18:20] == ["FAILED (converged)", "2.0e-05"]
    assert table_row(text, "perching | cmaes")[18] == "n/a (no final design)"
    section = text.split("## Verification")[1]
    row = next(ln for ln in section.splitlines() if ln.startswith("| perching | nested | 0 | 3 |"))
    cells = table_row(row, "perching | nested")
    assert cells[4:7] == ["Infeasible_Problem_Detected", "n/a", "n/a"]
    assert cells[16] == "FAILED (converged): the OCP did not converge"


@pytest.mark.skipif(not real_runs_scored(), reason="reports/runs has no score.json yet: the bench that "
                    "writes the pooled scores has not finished (runs again once it has)")
def test_committed_runs_carry_their_verification():
    """Every committed run has its pooled score (score.json) and every one with a final design
    carries the audit of that design (score.json's "verify", from `codesign verify`), with
    every field the report reads."""
    results = sorted(REAL_RUNS.glob("*/*/seed*/result.json"))
    problems = []
    for path in results:
        where = path.parent.relative_to(REAL_RUNS)
        if not (path.parent / "score.json").is_file():
            problems.append(f"{where}: no score.json")
            continue
        res = json.loads((path.parent / "score.json").read_text())
        if res.get("final_record") is None:
            continue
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


# ------------------------------------------------------------------ pooled scores, seeds, anytime
def test_refuses_without_score_json(tmp_path):
    """A complete run without its pooled score is an error naming the file, never a fallback
    to the run's own score; an incomplete run needs none."""
    make_run(tmp_path, "perching", "fixed", used=40.0, phis=(17.4,))
    make_run(tmp_path, "perching", "cmaes", result=False)
    make_run(tmp_path, "perching", "nested", score=False)
    missing = tmp_path / "runs" / "perching" / "nested" / "seed0" / "score.json"
    with pytest.raises(FileNotFoundError) as err:
        report.make_report(tmp_path)
    assert str(missing) in str(err.value)
    assert f"codesign rescore --out {tmp_path.as_posix()}" in str(err.value)
    assert not (tmp_path / "results.md").exists()


@pytest.fixture(scope="module")
def seeds(tmp_path_factory):
    """Fixed (pooled 20.0), nested, and CMA-ES with 3 seeds (pooled 15, 16, 13: median and
    mean differ; standalone +0 %, +3 %, +1 %): search traces at CPU s 25, 50, 75, 100 (budget 100)."""
    root = tmp_path_factory.mktemp("seeds")
    make_run(root, "perching", "fixed", used=40.0, phis=(20.5,), pooled=20.0)
    traces = [(21.0, 18.5, 17.5, 15.0), (21.0, 19.5, 17.5, 16.0), (21.0, 20.9, 17.5, 17.2)]
    for seed, (phi, alone) in enumerate([(15.0, None), (16.0, 16.48), (13.0, 13.13)]):
        make_run(root, "perching", "cmaes", seed=seed, budget=100.0, used=100.0, stop="budget",
                 phis=traces[seed], pooled=phi, phi_run=phi + 0.3, standalone=alone,
                 sources=["run", "pool:perching/nested/seed0", "run", "run"])
    make_run(root, "perching", "nested", used=60.0, phis=(19.0, 16.0), pooled=15.5, phi_run=15.9)
    return root, report.make_report(root).read_text()


def tables(out: Path) -> Path:
    """results.md and the other tables from the saved data in `out`, without redrawing the figures
    (`make_report` is the figures, then `page.write_tables`; drawing them is nine tenths of its CPU).
    For the tests that read the tables; the figures have tests of their own."""
    return report.write_tables(out, rundata.load_runs(out), rundata.load_bench(out))


def section(md: str, title: str) -> str:
    return md.split(f"## {title}")[1].split("\n## ")[0]


def test_median_and_range_over_seeds(seeds):
    root, md = seeds
    assert table_row(md, "cmaes")[1] == "15.00 [13.00–16.00] (3 seeds)"
    assert table_row(md, "fixed")[1] == "20.00" and table_row(md, "nested")[1] == "15.50"
    stats = rundata.seed_stats(rundata.runs_frame(rundata.load_runs(root)))
    assert stats.loc[("perching", "cmaes")].tolist() == [15.0, 13.0, 16.0, 3]
    runs = section(md, "Runs")
    # Phi under NeuralFoil, its winners' mean OCP objective under NeuralFoil (610 + 16 + 1.5), Phi, gap, ...
    assert table_row(runs, "perching | cmaes | 1")[4:10] == ["16.00", "627.50", "16.00", "+0.0 %", "16.30", "16.48"]
    assert table_row(runs, "perching | cmaes | 1")[-1] == "run,pool:nested/seed0,run,run"
    rows = {(r["strategy"], r["seed"]): r for r in csv.DictReader(open(root / "results.csv"))}
    assert float(rows["cmaes", "1"]["standalone_gap"]) == pytest.approx(0.03)
    assert float(rows["cmaes", "1"]["objective"]) == pytest.approx(627.5)  # under NeuralFoil, as ranked
    assert float(rows["cmaes", "1"]["phi_run"]) == pytest.approx(16.3)
    assert rows["cmaes", "1"]["sources"] == "run,pool:nested/seed0,run,run"
    assert {"phi_standalone", "phi_own"} <= set(rows["cmaes", "1"])


def test_rule_text_and_command(seeds):
    root, md = seeds
    head = md.split("| Method |")[0]
    assert RULE in head and "K = 8 homotopy steps, verify_candidates = 3" in head
    assert "Every strategy's final design is scored by this same rule" in head
    assert f"`codesign report --out {root.as_posix()}`" in md.splitlines()[2]
    assert "median-Phi seed" in section(md, "Provenance")


def test_agreement_flags_three_percent_not_one(seeds):
    text = section(seeds[1], "Agreement with `codesign evaluate`")
    flagged = [ln for ln in text.splitlines() if ln.startswith("- **")]
    assert len(flagged) == 1 and flagged[0].startswith("- **perching/cmaes/seed1**")  # +3 %; seed2 is +1 %
    assert "+3.00%" in flagged[0] and "state 2: pool:nested/seed0" in flagged[0]
    assert "4 of 5 rows are within 2 %" in text


def test_determinism_line_and_link(seeds, tmp_path):
    # the deterministic strategies among the runs (fixed, cmaes x 3 seeds, nested): since issue #25
    # nested takes a seeded start, so only Fixed is
    assert "Fixed is deterministic" in section(seeds[1], "Determinism")
    assert "determinism.md" not in section(seeds[1], "Determinism")
    make_run(tmp_path, "perching", "fixed", used=40.0, phis=(17.4,))
    (tmp_path / "determinism.md").write_text("# same\n")
    assert "[determinism.md](determinism.md)" in tables(tmp_path).read_text()


def test_time_to_target_on_a_known_trace(seeds):
    """Targets 19, 18, 16 (5/10/20 % below Fixed's 20.0). CMA-ES seeds' best so far:
    seed0 21, 18.5, 17.5, 15; seed1 21, 19.5, 17.5, 16; seed2 21, 20.9, 17.5, 17.2 at CPU s
    25, 50, 75, 100."""
    root, md = seeds
    runs = rundata.load_runs(root)
    targets = rundata.fixed_targets(rundata.runs_frame(runs))
    assert targets["perching"] == pytest.approx({0.05: 19.0, 0.10: 18.0, 0.20: 16.0})
    reach = rundata.time_to_target(runs, targets)
    assert reach.loc[("perching", "cmaes", 0.05)].tolist() == [3, 3, 75.0]  # 50, 75, 75
    assert reach.loc[("perching", "cmaes", 0.20)].tolist() == [3, 2, 100.0]  # seed2 never
    assert np.isnan(reach.loc[("perching", "fixed", 0.05), "cpu_s"])
    table = section(md, "Anytime view")
    assert "not the pooled score" in table and "fewer than half the seeds" in table
    cmaes = table_row(table, "cmaes")
    assert cmaes[1:4] == ["75.0 s (3/3)", "75.0 s (3/3)", "100.0 s (2/3)"]
    assert cmaes[4:7] == ["21.00", "19.50", "16.00"]  # best so far at 25, 50, 100 % of the budget (medians)
    assert table_row(table, "fixed")[1] == "not reached (0/1)"
    assert (root / "anytime_perching.png").stat().st_size > 0


def test_not_reached_when_fewer_than_half_the_seeds_do(tmp_path):
    """Targets 19 and 16 below Fixed's 20.0: two of three seeds reach 19 (at CPU s 100), one
    reaches 16 (not reached: fewer than half)."""
    make_run(tmp_path, "landing", "fixed", used=40.0, phis=(20.5,), pooled=20.0)
    for seed, last in enumerate([15.0, 18.9, 19.8]):
        make_run(tmp_path, "landing", "evolutionary", seed=seed, budget=100.0, used=100.0, stop="budget",
                 phis=(21.0, last))
    runs = rundata.load_runs(tmp_path)
    reach = rundata.time_to_target(runs, rundata.fixed_targets(rundata.runs_frame(runs)))
    assert reach.loc[("landing", "evolutionary", 0.05)].tolist() == [3, 2, 100.0]
    row = reach.loc[("landing", "evolutionary", 0.20)]
    assert (row["n"], row["reached"]) == (3, 1) and np.isnan(row["cpu_s"])
    table = section(tables(tmp_path).read_text(), "Anytime view")
    assert table_row(table, "evolutionary")[1:4] == ["100.0 s (2/3)", "not reached (1/3)", "not reached (1/3)"]


def test_an_audit_without_refinement_is_not_a_pass():
    """A verify dict made without the 2x-mesh re-solve names that check as not run."""
    from codesign.report.rundata import failed_checks, verify_summary

    state = {"checks": {"converged": True, "local_error": True, "replay": True, "surrogate": True}}
    v = {"states": [state], "passed": True, "phi_refined": None, "phi_change": None,
         "thresholds": {"refinement_change_max": 0.01}}
    assert failed_checks(v) == ["refinement not run"]
    assert verify_summary({"verify": v})["passed"] is False
    refined = {**v, "states": [{"checks": {**state["checks"], "refined_converged": True}}],
               "phi_refined": 1.0, "phi_change": 0.001}
    assert failed_checks(refined) == [] and verify_summary({"verify": refined})["passed"] is True


def test_quick_bench_says_what_it_is_and_drops_the_paper(tmp_path):
    """A quick smoke bench's report: its title says it is one (mesh overrides and budget), the
    cost table has no paper columns, every figure is drawn (with the same label)."""
    make_run(tmp_path, "perching", "fixed", used=5.0, phis=(40.0,))
    make_run(tmp_path, "perching", "cmaes", used=20.0, phis=(41.0, 39.0), stop="budget")
    (tmp_path / "bench.json").write_text(json.dumps({"quick": True, "budget_cpu_s": 20.0,
                                                     "overrides": {"horizon": 8, "h_max": 0.4}}))
    text = report.make_report(tmp_path).read_text()
    first = text.splitlines()[0]
    assert first.startswith("# QUICK SMOKE BENCH (horizon = 8, h_max = 0.4; 20 CPU s per run)") and "not the benchmark" in first
    assert "(paper)" not in text and ("| Method | Perching (ours: NeuralFoil) | Perching (ours: task surrogate) | gap | "
                                      "Landing (ours: NeuralFoil) | Landing (ours: task surrogate) | gap |") in text
    for name in ("convergence", "anytime", "trajectories", "airfoils"):
        assert (tmp_path / f"{name}_perching.png").is_file()
    (tmp_path / "bench.json").write_text(json.dumps({"quick": False, "budget_cpu_s": 20.0}))
    assert "| Perching (paper) |" in tables(tmp_path).read_text()


def write_validation(d: Path, phi: float | None, verified: bool = True) -> None:
    """validation.json as `codesign validate` writes it."""
    parts = d.parts
    score = None if phi is None else {**score_dict(phi, ["glide"] * 4), "verified": verified}
    (d / rundata.VALIDATION).write_text(json.dumps(
        {"cell": "/".join(parts[-3:]), "task": parts[-3], "strategy": parts[-2], "seed": int(parts[-1][4:]),
         "command": "codesign validate", "phi": phi, "key": "k", "score": score}))


def test_generalisation_table_sets_validation_beside_design_states(tmp_path):
    """Per task: the standalone Phi on the design states and the validation Phi, median [range]
    over seeds, each strategy's improvement over Fixed on both (pandas over the runs), the
    unverified seeds counted; runs without validation.json are left out, and without any the
    section is absent."""
    f = make_run(tmp_path, "perching", "fixed", standalone=20.0)
    write_validation(f, 22.0)
    for seed, (st, va, ok) in enumerate([(16.0, 20.0, True), (17.0, 21.0, False), (18.0, 23.0, True)]):
        write_validation(make_run(tmp_path, "perching", "cmaes", seed=seed, standalone=st), va, ok)
    make_run(tmp_path, "perching", "nested", standalone=15.0)     # no validation.json: not in the table
    text = report.write_tables(tmp_path, rundata.load_runs(tmp_path)).read_text()
    section = text.split("## Generalisation")[1].split("\n## ")[0]
    rows = {line.split(" | ")[0].lstrip("| "): line for line in section.splitlines() if line.startswith("| ")}
    assert rows["fixed"] == "| fixed | 20.00 | 22.00 | +0.00% | +0.00% |"
    assert rows["cmaes"] == ("| cmaes | 17.00 [16.00–18.00] (3 seeds) | 21.00 [20.00–23.00] (3 seeds) (1 unverified) "
                             "| +15.00% | +4.55% |")
    assert "nested" not in rows
    empty = tmp_path / "none"
    make_run(empty, "perching", "fixed")
    assert "## Generalisation" not in report.write_tables(empty, rundata.load_runs(empty)).read_text()


def test_head_to_head_cpu_to_the_same_phi(tmp_path):
    """nested: best so far 19, 17, 16 at CPU s 100, 200, 300 (its final 16 first at 300).
    nested-sqp: 18, 16.5, 15.8 at 50, 100, 150 (its final 15.8 at 150): it reaches 16 at 150
    (150/300 = 0.50, the 1/3 target missed); nested never reaches 15.8."""
    make_run(tmp_path, "landing", "fixed", used=40.0, phis=(20.5,), pooled=20.0)
    make_run(tmp_path, "landing", "nested", budget=300.0, used=300.0, phis=(19.0, 17.0, 16.0))
    make_run(tmp_path, "landing", "nested-sqp", budget=300.0, used=150.0, phis=(18.0, 16.5, 15.8))
    frame = rundata.head_to_head(rundata.load_runs(tmp_path), "nested-sqp", "nested")
    row = frame.iloc[0]
    assert (row["task"], row["ref_final"], row["chal_final"]) == ("landing", 16.0, 15.8)
    assert (row["ref_cpu"], row["chal_cpu"], row["chal_to_ref"]) == (300.0, 150.0, 150.0)
    assert np.isnan(row["ref_to_chal"])
    table = section(tables(tmp_path).read_text(), "nested-sqp against nested")
    assert table_row(table, "landing")[1:] == ["0", "16.00 (300.0 s)", "15.80 (150.0 s)", "150.0 s", "0.50",
                                              "not reached"]
    assert rundata.head_to_head(rundata.load_runs(tmp_path), "nested-sqp", "cmaes").empty



def test_head_to_head_cpu_to_the_same_mean_objective(tmp_path):
    """On the mean OCP objective (the trace's objective column, feasible rows only): nested 700,
    690, 680, 670 at 75, 150, 225, 300 s; simultaneous 700, 675, 668, 669 at 25, 50, 75, 100 s:
    its best-so-far 668 from 75 s reaches nested's final 670 at 75 s (75/300 = 0.25, the 1/5
    target missed); nested never reaches 668. A trace without the column (a run made before
    it existed) gives no row; Phi's head-to-head is unchanged by the column."""
    make_run(tmp_path, "perching", "fixed", used=40.0, phis=(20.5,), pooled=20.0)
    make_run(tmp_path, "perching", "nested", budget=300.0, used=300.0, phis=(19.0, 18.0, 17.0, 16.0),
             objectives=(700.0, 690.0, 680.0, 670.0))
    make_run(tmp_path, "perching", "simultaneous", budget=300.0, used=100.0, phis=(19.0, 18.5, 18.2, 18.1),
             objectives=(700.0, 675.0, 668.0, 669.0))
    frame = rundata.head_to_head(rundata.load_runs(tmp_path), "simultaneous", "nested", "objective")
    row = frame.iloc[0]
    assert (row["ref_final"], row["chal_final"], row["ref_cpu"], row["chal_cpu"]) == (670.0, 668.0, 300.0, 75.0)
    assert row["chal_to_ref"] == 75.0 and np.isnan(row["ref_to_chal"])
    table = section(tables(tmp_path).read_text(), "simultaneous against nested")
    assert "CPU s to the same mean OCP objective" in table and "at most a fifth" in table
    assert table_row(table, "perching")[1:] == ["0", "670.00 (300.0 s)", "668.00 (75.0 s)", "75.0 s", "0.25",
                                               "not reached"]
    old = tmp_path / "old"
    make_run(old, "perching", "nested", phis=(19.0, 16.0))
    make_run(old, "perching", "simultaneous", phis=(19.0, 18.0))
    assert rundata.head_to_head(rundata.load_runs(old), "simultaneous", "nested", "objective").empty
    assert len(rundata.head_to_head(rundata.load_runs(old), "simultaneous", "nested")) == 1


def test_a_gain_over_fixed_the_table_cannot_show_is_none(tmp_path):
    """A strategy whose median equals Fixed's at the table's two decimals (landing sequential,
    reporting NACA 4412, 6e-10 apart through the pool) is not named as beating Fixed; one
    0.01 below is."""
    make_run(tmp_path, "landing", "fixed", pooled=19.587278828820327, reference_gap=0.0)
    make_run(tmp_path, "landing", "sequential", pooled=19.587278828236222, reference_gap=0.0)
    make_run(tmp_path, "landing", "cmaes", pooled=19.577, reference_gap=0.0)
    ranked = tables(tmp_path).read_text().split("### Ranked by Phi under NeuralFoil")[1]
    sentence = ranked.split("Of the strategies that beat Fixed")[1].split("\n")[0]
    assert "cmaes still do" in sentence and "sequential" not in sentence


def test_the_table_ranks_by_neuralfoil_and_marks_the_model_gap(tmp_path):
    """Phi under NeuralFoil first, the task surrogate's beside it and the gap; a cell whose gap
    exceeds the task's [verify] reference_change_max (2 %) is marked, one with no NeuralFoil
    number is marked as not scored so;
    the ranking follows NeuralFoil's Phi and names the gains over Fixed that do not survive."""
    make_run(tmp_path, "perching", "fixed", used=40.0, phis=(17.4,), pooled=20.0, reference_gap=0.01)
    make_run(tmp_path, "perching", "nested", pooled=16.0, reference_gap=0.30)   # 20.80 under NeuralFoil
    make_run(tmp_path, "perching", "cmaes", pooled=18.0, reference_gap=0.015)   # 18.27
    make_run(tmp_path, "perching", "sequential", pooled=19.0, reference_gap=None)  # never scored so
    md = tables(tmp_path).read_text()
    cost = md.split("## Runs")[0]
    assert table_row(cost, "fixed")[1:4] == ["20.20", "20.00", "+1.0 %"]
    # the gap's mark is the gap column's, not the ranked cell's (issue #37, item 5)
    assert table_row(cost, "nested")[1:4] == ["20.80", "16.00", "+30.0 % (> 2%)"]
    assert table_row(cost, "cmaes")[1:4] == ["18.27", "18.00", "+1.5 %"]
    assert table_row(cost, "sequential")[1:4] == ["n/a", "19.00", "n/a"]
    assert "'(> x %)' in the gap column" in cost
    # the rule's reference stage is named with the share of runs scored so
    assert "**Reference stage** (3 of 4 scored runs): test reference rule." in cost
    assert "**1 of 4 scored runs have no reference stage yet**" in cost
    ranked = cost.split("### Ranked by Phi under NeuralFoil")[1]
    order = [table_row(ln, ln.split("|")[1].strip())[1] for ln in ranked.splitlines() if re.match(r"\| \d+ \|", ln)]
    assert order == ["cmaes", "fixed", "nested"]
    assert table_row(ranked, "3")[1:5] == ["nested", "20.80", "16.00", "1"]  # first under the surrogate
    assert "under NeuralFoil cmaes still do; nested no longer does." in ranked
    runs = section(md, "Runs")
    assert table_row(runs, "perching | nested | 0")[4:8] == ["20.80", "627.50", "16.00", "+30.0 % (marked)"]
    rows = {r["strategy"]: r for r in csv.DictReader(open(tmp_path / "results.csv"))}
    assert float(rows["nested"]["phi_reference"]) == pytest.approx(20.8) and rows["nested"]["reference_marked"] == "True"
    assert rows["cmaes"]["reference_marked"] == "False" and rows["sequential"]["phi_reference"] == ""


def test_the_ranking_says_when_neuralfoil_covers_fewer_seeds(tmp_path):
    """While a re-score is under way, a strategy ranked on fewer seeds under NeuralFoil than under
    the task surrogate says how many: its median is not yet the whole strategy's."""
    make_run(tmp_path, "perching", "fixed", used=40.0, phis=(17.4,), pooled=20.0)
    for seed, gap in ((0, 0.01), (1, None), (2, None)):
        make_run(tmp_path, "perching", "cmaes", seed=seed, pooled=18.0 + seed, reference_gap=gap)
    ranked = tables(tmp_path).read_text().split("### Ranked by Phi under NeuralFoil")[1]
    assert table_row(ranked, "1")[1:3] == ["cmaes", "18.18 (1 of 3 seeds)"]
    assert table_row(ranked, "2")[1:3] == ["fixed", "20.00"]


def test_flat_from_finds_where_a_best_so_far_curve_stops_falling():
    """A curve that falls 1 %, 1 %, then by 1e-4 a row: flat (fall <= 1e-3 over the last 30 %)
    from the first row whose window no longer holds a 1 % drop; still falling at its end: NaN."""
    cpu = np.arange(1.0, 101.0)
    best = np.where(cpu < 40, 20.0 - 0.2 * (cpu >= 20) - 0.2 * (cpu >= 30), 19.6) - 1e-5 * cpu
    got = rundata.flat_from(cpu, best)
    # the last drop is at 30 s: a window [0.7 B, B] holds it while 0.7 B < 30, i.e. B < 42.86
    assert got == 43.0
    # drops of 1.0 % (0.2 / 20, 0.2 / 19.8) pass a 2 % rule; the first row falls from no design at all
    assert rundata.flat_from(cpu, best, fall=2e-2) == 2.0
    assert np.isnan(rundata.flat_from(cpu, 20.0 - 0.01 * cpu))  # 0.05 % a row: over 30 % it falls >0.1 %
    assert np.isnan(rundata.flat_from(np.array([]), np.array([])))


# ------------------------------------------------------------------ bands and ranks (issue #25)
def _banded_states(winner: tuple[float, float], other: tuple[float, float]) -> list[dict]:
    """Four reference-stage states, each a winner and one more converged candidate."""
    (jw, pw), (jo, po) = winner, other
    return [{"index": i, "source": "run", "verified": True, "objective": jw, "terminal_cost": pw,
             "candidates": [{"source": "run", "converged": True, "objective": jw, "terminal_cost": pw},
                            {"source": "pool:x", "converged": True, "objective": jo, "terminal_cost": po}]}
            for i in range(4)]


def test_the_table_shows_bands_and_ranks_with_ties(tmp_path):
    """perching's epsilon is 2.1e-4: fixed's band [19-20] (a candidate 1e-4 away), nested's
    [15-16]; cmaes seed 0 [16.5-17] (1e-5 away), seed 1 [15.5-15.5] (its other candidate, 1e-3
    away, is outside), so cmaes's band over seeds is [15.5-17]. nested and cmaes tie (rank 1),
    both ahead of fixed (rank 3); the words say which pairs are resolved."""
    bands = {"fixed": [((1000.0, 20.0), (1000.1, 19.0))], "nested": [((900.0, 15.0), (900.05, 16.0))],
             "cmaes": [((950.0, 17.0), (950.01, 16.5)), ((950.0, 15.5), (951.0, 10.0))]}
    for s, per_seed in bands.items():
        for seed, (w, o) in enumerate(per_seed):
            d = make_run(tmp_path, "perching", s, seed=seed, pooled=w[1])
            sc = json.loads((d / "score.json").read_text())
            sc["score"]["reference"]["states"] = _banded_states(w, o)
            sc["phi_reference"] = w[1]
            (d / "score.json").write_text(json.dumps(sc))
    md = tables(tmp_path).read_text()
    ranks = section(md, "Ranks with ties (Phi under NeuralFoil)")
    assert table_row(ranks, "1")[1:3] in (["nested", "[15.00–16.00]"], ["cmaes", "[15.50–17.00]"])
    assert table_row(ranks, "3")[1:5] == ["fixed", "[19.00–20.00]", "—", "—"]
    assert "ahead of fixed" in ranks and "Not resolved: " in ranks and "nested and cmaes" in ranks.replace(
        "cmaes and nested", "nested and cmaes")
    assert table_row(md, "fixed")[1].startswith("20.00 [19.00–20.00] (rank 3)")
    assert table_row(md, "cmaes")[1].startswith("16.25 [15.50–17.00] (rank 1; 2 seeds 15.50–17.00)")
    csv_rows = list(csv.DictReader(open(tmp_path / "results.csv")))
    fixed = next(r for r in csv_rows if r["strategy"] == "fixed")
    assert (float(fixed["band_low"]), float(fixed["band_high"])) == (19.0, 20.0)


def test_resolution_counts_read_the_audits_and_the_refined_notes():
    ok = {"passed": True, "phi_change": 0.004, "states": [{"checks": {"refined_converged": True}, "passed": True}]}
    far = {"passed": False, "phi_change": 0.03, "thresholds": {"refinement_change_max": 0.01},
           "states": [{"checks": {"refined_converged": True}, "passed": True}]}
    runs = [{"verify": ok, "score": {"states": [{"source": "refined", "refined": {"added": True}},
                                                {"source": "run", "refined": {"added": False}}]}},
            {"verify": far, "score": {"states": [{"source": "run", "refined": {"added": True}}]}},
            {"verify": None, "score": None}]
    assert rundata.resolution_counts(runs, 0.01) == {"rows": 2, "passed": 1, "refinement_held": 1, "states": 3,
                                                     "refined_added": 2, "refined_won": 1,
                                                     "failed_by_check": {"refinement": 1},
                                                     "reference_rows": 0, "reference_verified": 0}


def test_refined_tried_reads_every_winning_state_s_note():
    """score.json's rule text predates the refined candidates: the report reads them from the
    states' "refined" notes, and says when only some runs have them."""
    from codesign.report.rule import _refined_rule_lines

    tried = {"task": "perching", "strategy": "fixed", "seed": 0,
             "score": {"states": [{"source": "run", "refined": {"added": False}}, {"source": None}]}}
    older = {"task": "perching", "strategy": "cmaes", "seed": 0, "score": {"states": [{"source": "run"}]}}
    assert rundata.refined_tried(tried) and not rundata.refined_tried(older)
    assert not rundata.refined_tried({"score": {"states": [{"source": None}]}})  # no winner: nothing tried
    assert _refined_rule_lines([older]) == []
    line = _refined_rule_lines([tried, older])[1]
    assert line.startswith("**Refined candidates** (1 of 2 scored runs; the others without)")
    assert _refined_rule_lines([tried])[1].startswith("**Refined candidates**: ")


def test_the_neuralfoil_column_shows_its_own_audit():
    """The Phi the table ranks by is the reference stage's: a state whose winner under NeuralFoil
    failed its audit is counted in the Verification counts, and (issue #37) leaves the run without
    a ranked Phi: a score made before the rule is named with the checks its states failed."""
    from codesign.report.ranked import _marker_lines

    def run(verified: list[bool]) -> dict:
        states = [{"index": i, "source": "run", "verified": v,
                   "candidates": [{"source": "run", "checks": {"local_error": v, "replay": True}}]}
                  for i, v in enumerate(verified)]
        return {"task": "perching", "strategy": "cmaes", "seed": 0, "status": "complete", "feasible": True,
                "phi": 18.0, "phi_reference": 18.5, "verify": {"passed": True, "states": []},
                "score": {"states": [], "reference": {"states": states + [{"source": None, "verified": False}]}}}
    good, bad = run([True] * 4), run([True, False, False, True])
    assert rundata.reference_audit(good) == (4, 4) and rundata.reference_audit(bad) == (2, 4)
    assert rundata.reference_audit({"score": {"states": []}}) is None
    c = rundata.resolution_counts([good, bad])
    assert (c["reference_rows"], c["reference_verified"]) == (2, 1)
    good["score"]["reference"]["states"].pop()  # a state without a winner is unverified too: keep the 4 good ones
    assert rundata.unverified(good) == [] and rundata.ranked_phi(good) == 18.5
    assert rundata.unverified(bad)[0] == "state 2: audit failed (local_error; scored before issue #37's mesh refinement)"
    assert rundata.ranked_phi(bad) is None and rundata.final_phi_reference(bad) is None
    assert rundata.final_phi(bad) == 18.0  # the task surrogate's column keeps its number; it never stands in
    # the report says how many scores predate the rule (none refined to tolerance): never "every ranked
    # number was refined" over such scores
    assert not rundata.refined_to_tolerance(good)
    older = _marker_lines(set(), [good, bad])[0]
    assert older.startswith("2 of 2 runs were scored before issue #37's rule") and "refined to tolerance" in older
    good["score"]["reference"]["unverified"] = []
    assert rundata.refined_to_tolerance(good)
    assert _marker_lines(set(), [good])[0].startswith("Every ranked number is a verified solution")


def test_an_unverified_cell_is_listed_with_its_reason_never_ranked(tmp_path):
    """Issue #37, item 3: a run whose stage under NeuralFoil has a state without a verified winner
    has no ranked Phi: the table shows its reason in the cell, the rank table leaves it out, and the
    count is printed under the rank table."""
    why = "state 3: local error 0.0021 > 0.001 at t = 0.041 s (thetadot) after 4 refinement passes (the cap)"
    for s, seed, phi in (("fixed", 0, 20.0), ("cmaes", 0, 18.0), ("cmaes", 1, 19.0)):
        d = make_run(tmp_path, "perching", s, seed=seed, pooled=phi)
        sc = json.loads((d / "score.json").read_text())
        sc["score"]["reference"]["states"] = _banded_states((900.0, phi), (901.0, phi))
        sc["phi_reference"] = phi
        if (s, seed) == ("cmaes", 1):  # scored by the rule of issue #37: no ranked Phi, its reason kept
            sc["phi_reference"], sc["score"]["phi_reference"] = None, None
            sc["score"]["reference"]["unverified"] = [why]
            sc["score"]["reference"]["states"][2].update(source=None, verified=False, reason=why)
        (d / "score.json").write_text(json.dumps(sc))
    md = tables(tmp_path).read_text()
    cost = md.split("## Runs")[0]
    cell = table_row(cost, "cmaes")[1]
    assert cell.startswith("18.00 [18.00–18.00] (rank ") and cell.endswith(
        "(unverified: seed 1: state 3, local error 0.0021 > 0.001 at t = 0.041 s (thetadot) after 4 refinement "
        "passes (the cap))")
    ranks = cost.split("### Ranks with ties")[1].split("###")[0]
    assert f"Unverified on perching (listed in the table above, not ranked): 1 of 3 cells: cmaes/seed1 ({why})." in ranks
    assert "'(unverified: state k, ...)'" in cost
    rows = {(r["strategy"], r["seed"]): r for r in csv.DictReader(open(tmp_path / "results.csv"))}
    assert rows[("cmaes", "1")]["phi_reference"] == "" and rows[("cmaes", "0")]["phi_reference"] != ""


def test_the_first_screen_gives_the_verdict_and_one_ranked_table_per_task(tmp_path):
    """Issue #40: the verdict in plain words and the ranked table (rank with ties, Phi under
    NeuralFoil with its band, the seeds' range, verified states, gain over Fixed, mean OCP
    objective, low-confidence flight time, CPU) come first, under 60 lines; the flags follow."""
    bands = {"fixed": [((1000.0, 20.0), (1000.1, 19.0))], "nested": [((900.0, 15.0), (900.05, 16.0))],
             "cmaes": [((950.0, 17.0), (950.01, 16.5)), ((950.0, 15.5), (951.0, 10.0))]}
    share = {"fixed": 0.003, "nested": 0.35, "cmaes": 0.01}
    for s, per_seed in bands.items():
        for seed, (w, o) in enumerate(per_seed):
            d = make_run(tmp_path, "perching", s, seed=seed, pooled=w[1], used=290.0 + seed)
            sc = json.loads((d / "score.json").read_text())
            states = _banded_states(w, o)
            for i, st in enumerate(states):  # two states of 1 s, two of 3 s: time-weighted
                st["winner"] = 0
                frac = share[s] * (2.0 if i < 2 else 2.0 / 3.0)
                st["candidates"][0]["resolution"] = {"low_confidence_time_fraction": frac,
                                                     "flight_time_s": 1.0 if i < 2 else 3.0}
            sc["score"]["reference"]["states"] = states
            sc["phi_reference"] = w[1]
            (d / "score.json").write_text(json.dumps(sc))
    make_run(tmp_path, "perching", "ngopt", pooled=18.0)  # its stage has no verified state: not ranked
    d = tmp_path / "runs" / "perching" / "ngopt" / "seed0"
    sc = json.loads((d / "score.json").read_text())
    sc["score"]["reference"]["states"] = [{"index": i, "source": None, "verified": False, "candidates": []}
                                          for i in range(4)]
    sc["score"]["reference"]["unverified"] = [f"state {i + 1}: no candidate resolved" for i in range(4)]
    (d / "score.json").write_text(json.dumps(sc))
    md = report.make_report(tmp_path).read_text()
    first = md.split("## The scoring rule and the setting")[0]
    assert len(first.splitlines()) < 60 and "## Verdict" in first
    verdict = section(md, "Verdict")
    assert "3 of 4 strategies ranked, 16 of 20 states verified under NeuralFoil" in verdict
    assert "not ranked (a state without a verified winner in every seed): ngopt" in verdict
    assert "Rank 1: nested and cmaes" in verdict and "nested +25.0 %" in verdict
    assert "resolved ahead of 1 of the 1 other ranked strategies (fixed)" in verdict
    rows = {k: table_row(first, k) for k in ("3", "—")}
    nested = next(ln for ln in first.splitlines() if ln.startswith("| 1 | nested |"))
    cells = [c.strip() for c in nested.strip("|").split("|")]
    assert cells[2:] == ["15.00 [15.00–16.00]", "15.00 (1 seed)", "4 of 4", "+25.0 %", f"{REFERENCE_OBJECTIVE + 16.5:.2f}",
                         "35.0 %", "290"]
    cmaes = next(ln for ln in first.splitlines() if ln.startswith("| 1 | cmaes |"))
    assert "15.50–17.00 (2 seeds)" in cmaes and "1.0 %" in cmaes and "| 8 of 8 |" in cmaes
    assert rows["3"][1] == "fixed" and rows["3"][5] == "—"
    assert rows["—"][1:4] == ["ngopt", "not ranked", "n/a"] and rows["—"][4] == "0 of 4"
    assert md.index("## Verdict") < md.index("## Both models beside the paper's") < md.index("### Ranks with ties")
    assert (tmp_path / "believed_perching.png").is_file() and "believed_perching.png" in md


def test_the_believed_figure_draws_every_seed_that_has_a_value(tmp_path):
    """The believed-against-scored figure: one axis per task, written when a seed has either Phi."""
    from codesign.report import figures

    make_run(tmp_path, "perching", "fixed")
    make_run(tmp_path, "landing", "fixed", result=False, phis=())  # no evaluation, no score: no figure
    runs = rundata.load_runs(tmp_path)
    paths = figures.plot_believed(tmp_path, runs)
    assert [p.name for p in paths] == ["believed_perching.png"]
