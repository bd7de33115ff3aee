"""`codesign bench`: cells in parallel worker processes, bench.json, the report, skip on rerun."""

from __future__ import annotations

import json

import pytest

from codesign.bench import cells as bench, runner
from codesign.report.page import make_report

from conftest import SHORT

#: CPU s per cell of the two-cell bench: about 20 CMA-ES evaluations on the short mesh.
BUDGET = 4.0


@pytest.fixture
def short_quick(monkeypatch):
    """`--quick` on the test suite's short mesh (12 intervals, 2 initial states) instead of the
    smoke bench's 32 intervals and 4 states: the same pipeline (workers, pooled scores, the
    report, skip on rerun) in a fraction of the time; `make test-slow` runs the real smoke bench
    (test_make_bench_quick_end_to_end)."""
    monkeypatch.setattr(bench, "QUICK_OVERRIDES", dict(SHORT))
    return bench.QUICK_OVERRIDES


def test_plan_starts_whole_budget_strategies_first():
    """Deterministic strategies run on the first seed only, stochastic ones (and the nested
    family, whose seed perturbs its start) on every seed."""
    cells = bench.plan(["perching", "landing"], ["fixed", "nested", "sequential", "cmaes"], [4, 5, 6])
    assert len(cells) == 2 * (1 + 3 + 1 + 3) and len(set(cells)) == len(cells)
    assert [(s, k) for _, s, k in cells[:12]] == [(s, k) for s in ("nested", "cmaes") for k in (4, 5, 6)
                                                  for _ in range(2)]
    assert {(s, k) for _, s, k in cells[12:]} == {("fixed", 4), ("sequential", 4)}


SEEDED_START = ("nested", "nested-sqp", "nested-inexact", "simultaneous")


def test_plan_runs_the_seeded_start_strategies_on_every_seed():
    """Issue #25: the rounding-sensitive gradient methods take a seeded start
    (`geometry.seeded_start`), so the bench samples them on every seed like cmaes."""
    seeds = [0, 1, 2]
    cells = bench.plan(["perching", "landing"], [*SEEDED_START, "fixed", "cmaes"], seeds)
    for name in (*SEEDED_START, "cmaes"):
        assert sorted((t, k) for t, s, k in cells if s == name) == sorted(
            (t, k) for t in ("perching", "landing") for k in seeds), name
    assert sorted((t, k) for t, s, k in cells if s == "fixed") == [("landing", 0), ("perching", 0)]


def test_unknown_strategy_fails_before_anything_runs(tmp_path):
    with pytest.raises(KeyError, match="no-such"):
        bench.bench(tmp_path, strategies=["fixed", "no-such"], log=None)
    assert not (tmp_path / "runs").exists()


@pytest.mark.slow  # end to end, tens of CPU s: `make test-slow` (README, "Tests")
def test_quick_bench_two_cells_then_rerun_skips(tmp_path, short_quick):
    lines: list[str] = []
    s = bench.bench(tmp_path, budget_cpu_s=BUDGET, tasks=["perching"], strategies=["fixed", "cmaes"],
                    quick=True, jobs=2, progress_s=5.0, seeds=1, log=lines.append, report=make_report)
    assert [c["status"] for c in s["cells"]] == ["done", "done"], s["cells"]
    assert s["budget_cpu_s"] == BUDGET and s["overrides"] == bench.QUICK_OVERRIDES and s["jobs"] == 2
    assert s["cpu_s"] > 0 and s["wall_s"] > 0
    saved = json.loads((tmp_path / "bench.json").read_text())
    assert saved["cells"][0]["strategy"] == "cmaes" and saved["invocations"] == 1
    for strategy, cell in zip(("cmaes", "fixed"), s["cells"]):
        d = bench.cell_dir(tmp_path, "perching", strategy, 0)
        r = json.loads((d / "result.json").read_text())
        assert r["budget_cpu_s"] == BUDGET and r["phi"] is not None and r["verify"] is None  # audited pooled
        pooled = json.loads((d / "score.json").read_text())
        assert pooled["phi_run"] == r["phi"] and pooled["verify"]["states"] and cell["phi"] == pooled["phi"]
        # then the final design on the task's 4 validation states, by the standalone rule
        val = json.loads((d / "validation.json").read_text())
        assert val["design"] == pooled["final_record"]["design"] and val["phi"] is not None
        assert len(val["score"]["states"]) == len(val["validation_states"]) == 4
    cma = json.loads((bench.cell_dir(tmp_path, "perching", "cmaes", 0) / "result.json").read_text())
    assert cma["stop_reason"] == "budget" and cma["cpu_used_s"] >= BUDGET
    md = (tmp_path / "results.md").read_text()
    assert md.startswith("# QUICK SMOKE BENCH") and f"{BUDGET:g} CPU s" in md
    assert "## Generalisation" in md
    assert "19.06" not in md  # no paper numbers beside a smoke run's costs
    assert any("cmaes" in m and "done" in m for m in lines)
    # started again: both cells are finished, nothing is recomputed
    before = (bench.cell_dir(tmp_path, "perching", "cmaes", 0) / runner.JOURNAL).read_bytes()
    scored = (bench.cell_dir(tmp_path, "perching", "cmaes", 0) / "score.json").read_bytes()
    again = bench.bench(tmp_path, budget_cpu_s=BUDGET, tasks=["perching"], strategies=["fixed", "cmaes"],
                        quick=True, jobs=2, seeds=1, log=lines.append)
    assert [c["status"] for c in again["cells"]] == ["skipped", "skipped"]
    assert [c["phi"] for c in again["cells"]] == [c["phi"] for c in saved["cells"]]
    assert again["invocations"] == 2 and any("kept" in m for m in lines)  # the pooled scores too
    assert (bench.cell_dir(tmp_path, "perching", "cmaes", 0) / "score.json").read_bytes() == scored
    assert any("[validate]" in m and "kept" in m for m in lines)  # and the validation scores
    assert (bench.cell_dir(tmp_path, "perching", "cmaes", 0) / runner.JOURNAL).read_bytes() == before


# under `make test-slow` (issue #25 kept the default suite under 5 minutes): a whole short bench with a failing cell (33 s); the failure path of one cell is in test_runner
@pytest.mark.slow
def test_a_failing_cell_is_recorded_and_the_others_finish(tmp_path, short_quick):
    """A cell whose directory is held by another process fails with that reason; the rest run."""
    import fcntl

    d = bench.cell_dir(tmp_path, "perching", "cmaes", 0)
    d.mkdir(parents=True)
    with open(d / runner.LOCK, "a") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        s = bench.bench(tmp_path, budget_cpu_s=5.0, tasks=["perching"], strategies=["fixed", "cmaes"],
                        quick=True, jobs=1, seeds=1, log=None, refine=False, report=make_report)  # no 2x-mesh audit: not the point here
    status = {c["strategy"]: c for c in s["cells"]}
    assert status["cmaes"]["status"] == "failed" and "RunLocked" in status["cmaes"]["error"]
    assert status["fixed"]["status"] == "done"
    assert "failed" in (tmp_path / "results.md").read_text().lower()


@pytest.mark.slow
def test_make_bench_quick_end_to_end(tmp_path):
    """The whole smoke bench (every registered strategy, both tasks): `make bench-quick`."""
    s = bench.bench(tmp_path, quick=True, log=None, report=make_report)
    assert all(c["status"] == "done" for c in s["cells"]), s["cells"]
    assert (tmp_path / "results.md").is_file() and list(tmp_path.glob("convergence_*.png"))


def test_the_bench_on_dask_is_refused_without_a_scheduler_or_with_workers(tmp_path):
    """`bench --executor dask`: a scheduler address is required and each cell is one task (no
    worker processes of its own); both refused before anything is written."""
    with pytest.raises(ValueError, match="scheduler"):
        bench.bench(tmp_path / "a", executor="dask", strategies=["fixed"], log=None)
    with pytest.raises(ValueError, match="--workers must be 1"):
        bench.bench(tmp_path / "b", executor="dask", scheduler="tcp://127.0.0.1:1", workers=2,
                    strategies=["fixed"], log=None)
    with pytest.raises(ValueError, match="executor must be"):
        bench.bench(tmp_path / "c", executor="ray", strategies=["fixed"], log=None)
    pytest.importorskip("distributed")
    with pytest.raises(ConnectionError, match="tcp://127.0.0.1:9"):  # nothing listens there
        bench.bench(tmp_path / "d", executor="dask", scheduler="tcp://127.0.0.1:9", strategies=["fixed"], log=None)
    assert not any((tmp_path / n).exists() for n in "abcd")
