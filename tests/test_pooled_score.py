"""The bench's pooled score (codesign.bench.rescore) on a two-cell bench of the short task: every other
cell's final solutions as candidates, refusals before any work, the pool key, cell selection."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
from conftest import SHORT, short_perching, write_short_task_file

from codesign.bench import journal, rescore, runner


@pytest.fixture(scope="module")
def tiny_bench(tmp_path_factory, short_evaluator):
    """Two finished cells of a short-task bench: fixed and a 6-evaluation CMA-ES, their final scores
    made through the bench's store `<out>/store`, as `codesign bench` makes them: the pooled score
    then solves what the pool adds (a score through the store is the score without it: test_store.py)."""
    from codesign.bench.store import STORE_DIR

    out = tmp_path_factory.mktemp("bench")
    for name, budget, opts in (("fixed", 5.0, {}), ("cmaes", 10.0, dict(popsize=4, sigma0=0.05))):
        runner.run(name, "perching", budget, 0, out / "runs" / "perching" / name / "seed0",
                   evaluator=short_evaluator, audit_final=False, store=out / STORE_DIR, **opts)
    return out


def test_pooled_score_tries_every_other_cell(tiny_bench, tmp_path):
    out = tmp_path / "b"
    shutil.copytree(tiny_bench, out)
    lines = rescore.rescore_bench(out, overrides=SHORT, log=None)
    assert [r["error"] for r in lines] == [None, None]
    for name, other in (("fixed", "cmaes"), ("cmaes", "fixed")):
        d = json.loads((out / "runs" / "perching" / name / "seed0" / rescore.SCORE).read_text())
        res = json.loads((out / "runs" / "perching" / name / "seed0" / runner.RESULT).read_text())
        assert d["pool"] == [f"pool:perching/{other}/seed0"]
        assert d["phi_run"] == res["phi"] and d["phi_standalone"] == res["score"]["phi_standalone"]
        for s in d["score"]["states"]:
            assert [c["source"] for c in s["candidates"]][:2] == ["run", f"pool:perching/{other}/seed0"]
            assert {c["source"] for c in s["candidates"][2:]} <= {"refined"}
        assert d["verify"]["mesh"]["intervals"] == 12 and d["final_record"]["trajectories"]
        design, sols, _, _ = rescore.scored_solutions(out / "runs" / "perching" / name / "seed0")
        assert [s.terminal_cost for s in sols] == pytest.approx(d["final_record"]["costs"], rel=1e-12)
    again = rescore.rescore_bench(out, overrides=SHORT, log=None)  # same data: kept, not re-solved
    assert all(r.get("kept") for r in again)


def test_pooled_score_refuses_missing_data(tiny_bench, tmp_path):
    out = tmp_path / "b"
    shutil.copytree(tiny_bench, out)
    (out / "runs" / "perching" / "cmaes" / "seed0" / runner.FINAL_SOLUTIONS).unlink()
    with pytest.raises(FileNotFoundError, match="final_solutions.npz"):
        rescore.rescore_bench(out, overrides=SHORT, log=None)
    assert not list(out.glob("runs/*/*/*/score.json"))  # refused before anything was written
    empty = tmp_path / "empty"
    (empty / "runs").mkdir(parents=True)
    with pytest.raises(FileNotFoundError, match="no finished run"):
        rescore.rescore_bench(empty, log=None)


def test_pooled_score_refuses_a_changed_task(tiny_bench, tmp_path):
    out = tmp_path / "b"
    shutil.copytree(tiny_bench, out)
    lines = rescore.rescore_bench(out, overrides={**SHORT, "horizon": 5, "duration_guess": 0.3}, log=None)
    assert all("changed since this run" in (r["error"] or "") for r in lines)
    assert short_perching().fingerprint() != short_perching(horizon=5, duration_guess=0.3).fingerprint()


@pytest.mark.slow
def test_pooled_score_under_neuralfoil(tiny_bench, tmp_path):
    """`codesign rescore` with the reference stage: score.json carries Phi under NeuralFoil beside
    the task surrogate's and their gap, the reference winners are saved, and a changed rule key
    (an override) makes the scores stale."""
    from conftest import SHORT_REFERENCE

    out = tmp_path / "b"
    shutil.copytree(tiny_bench, out)
    over = {**SHORT, **SHORT_REFERENCE}
    lines = rescore.rescore_bench(out, overrides=over, log=None, refine=False)
    assert [r["error"] for r in lines] == [None, None] and all(r["phi_reference"] is not None for r in lines)
    for name in ("fixed", "cmaes"):
        cell = out / "runs" / "perching" / name / "seed0"
        d = json.loads((cell / rescore.SCORE).read_text())
        assert d["phi_reference"] == pytest.approx(d["score"]["phi_reference"])
        assert d["reference_gap"] == pytest.approx(d["phi_reference"] / d["phi"] - 1)
        sols = journal.load_solutions(cell / rescore.SCORED_REFERENCE)
        assert np.mean([s.terminal_cost for s in sols]) == pytest.approx(d["phi_reference"], rel=1e-12)
    assert all(r.get("kept") for r in rescore.rescore_bench(out, overrides=over, log=None, refine=False))
    changed = rescore.rescore_bench(out, overrides={**over, "reference_solves": 1}, log=None, refine=False)
    assert not any(r.get("kept") for r in changed)


def test_the_inputs_key_follows_the_task_values_not_its_comments(tmp_path):
    """A score.json is kept while its inputs_key matches: a comment edited in the task file keeps
    the key (and every score), a value of the rule changes it, and so does a new pool member."""
    from codesign.bench.rescore import inputs_key
    from codesign.task import load_task

    text = write_short_task_file(tmp_path / "a.toml").read_text()
    (tmp_path / "b.toml").write_text(text.replace("[score]", "# a comment\n[score]\n# another", 1))
    (tmp_path / "c.toml").write_text(text.replace("reference_solves = 3", "reference_solves = 2", 1))
    assert "reference_solves = 3" in text
    design = np.zeros(18)
    keys = [inputs_key(load_task(str(tmp_path / f"{n}.toml")), design, [], []) for n in "abc"]
    assert keys[0] == keys[1] != keys[2]
    a = load_task(str(tmp_path / "a.toml"))
    assert inputs_key(a, design, [], [], refine=False) != keys[0]
    assert inputs_key(a, design + 1e-12, [], []) != keys[0]
    assert inputs_key(a, design, [], [("pool:perching/x/seed0", [None])]) != keys[0]


@pytest.fixture(scope="module")
def third_cell(tmp_path_factory, short_evaluator):
    """A third cell for the tiny bench (CMA-ES, seed 1), run apart."""
    out = tmp_path_factory.mktemp("third") / "seed1"
    runner.run("cmaes", "perching", 10.0, 1, out, evaluator=short_evaluator, audit_final=False, popsize=4, sigma0=0.05)
    return out


def _runs_only(src, dst):
    """A copy of a bench's runs without their scores or store: what a from-scratch score starts from."""
    shutil.copytree(src / "runs", dst / "runs", ignore=shutil.ignore_patterns(rescore.SCORE, "scored_*.npz"))


@pytest.mark.slow
def test_incremental_scoring_gives_the_from_scratch_scores(tiny_bench, third_cell, tmp_path):
    """Issue #38: two cells scored, a third added and the bench re-scored through the store give
    the score.json files (apart from times) and winners that the three cells scored from scratch
    give; the increment solves only what is new."""
    from codesign.bench import store

    inc = tmp_path / "inc"
    shutil.copytree(tiny_bench, inc)
    first = rescore.rescore_bench(inc, overrides=SHORT, log=None)
    assert [r["error"] for r in first] == [None, None]
    shutil.copytree(third_cell, inc / "runs" / "perching" / "cmaes" / "seed1")
    logs: list[str] = []
    added = rescore.rescore_bench(inc, overrides=SHORT, log=logs.append)
    assert [r["error"] for r in added] == [None, None, None] and not any(r.get("kept") for r in added)
    scratch = tmp_path / "scratch"
    _runs_only(inc, scratch)
    fresh = rescore.rescore_bench(scratch, overrides=SHORT, log=None)
    for cell in ("fixed/seed0", "cmaes/seed0", "cmaes/seed1"):
        a, b = (json.loads((d / "runs" / "perching" / cell / rescore.SCORE).read_text()) for d in (inc, scratch))
        assert store.content(a) == store.content(b), cell
        sa, sb = (journal.load_solutions(d / "runs" / "perching" / cell / rescore.SCORED_SOLUTIONS) for d in (inc, scratch))
        assert all(np.array_equal(x.primal, y.primal) for x, y in zip(sa, sb))
    # the increment: the old cells' solves came from the store, a fraction of a from-scratch score's
    old = {r["cell"]: r["store"] for r in added}
    new = {r["cell"]: r["store"] for r in fresh}
    for cell in ("perching/fixed/seed0", "perching/cmaes/seed0"):
        assert old[cell]["hits"] > 0 and old[cell]["misses"] < new[cell]["misses"], (old[cell], new[cell])
    assert any("from the store" in m for m in logs)


def test_cells_are_selected_by_task_strategy_and_seed(tmp_path):
    """`codesign rescore --cell`: task/strategy takes every seed, task/strategy/seedK one; a
    selector that matches nothing is refused before any work, naming it."""
    from codesign.bench.rescore import select_cells

    cells = [tmp_path / "runs" / t / s / f"seed{k}" for t, s, k in
             [("landing", "cmaes", 0), ("landing", "cmaes", 1), ("landing", "fixed", 0), ("perching", "nested", 0)]]
    assert select_cells(cells, None) == cells
    assert select_cells(cells, ["landing/cmaes"]) == cells[:2]
    assert select_cells(cells, ["perching/nested/seed0", "landing/fixed"]) == [cells[2], cells[3]]
    # a prefix of a strategy's name is no match
    with pytest.raises(ValueError, match="--cell landing/cma: no finished cell matches"):
        select_cells(cells, ["landing/cma"])
