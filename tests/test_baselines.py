"""The baseline strategies (evolutionary, CMA-ES; sequential's registration) and the penalty
they share. The sequential baseline's own tests are in test_sequential.py.

Everything runs on the short perching task (N = 12, two states) with tiny populations."""

from __future__ import annotations

import csv
import dataclasses
import json
import random
from pathlib import Path

import numpy as np
import pytest

from codesign import geometry
from codesign.bench import runner
from codesign import strategies as strat
from codesign.strategies import penalty
from codesign.task import load_task

from conftest import short_perching

NEW = ("sequential", "evolutionary", "cmaes", "ngopt")


def rows_of(out: Path) -> list[dict[str, str]]:
    with open(out / "trace.csv", newline="") as fh:
        return list(csv.DictReader(fh))


def fake(record, design, cost):
    """A record like `record` for another design and cost (no OCP solved)."""
    return dataclasses.replace(record, design=list(map(float, design)), cost=float(cost))


# -------------------------------------------------------------------------- registry
def test_baselines_registered_by_entry_point():
    import importlib.metadata

    eps = {ep.name: ep.value for ep in importlib.metadata.entry_points(group=strat.ENTRY_POINT_GROUP)}
    assert eps["sequential"] == "baselines.sequential:SequentialStrategy"
    assert eps["evolutionary"] == "baselines.evolutionary:EvolutionaryStrategy"
    assert eps["cmaes"] == "baselines.cmaes:CMAESStrategy"
    assert eps["ngopt"] == "baselines.ngopt:NGOptStrategy"
    av = strat.available()
    for name in NEW:
        assert av[name].name == name


# --------------------------------------------------------------------------- penalty
def test_penalty_ranks_feasible_infeasible_failed(naca_record):
    assert naca_record.ok and naca_record.feasible
    feasible = naca_record
    g_bad = list(naca_record.g)
    g_bad[0] = 0.02                                   # mean confidence 0.58 < 0.6
    cheaper_but_infeasible = dataclasses.replace(naca_record, g=g_bad, feasible=False,
                                                 cost=naca_record.cost - 1.0)
    failed = dataclasses.replace(naca_record, cost=float("nan"))
    errored = dataclasses.replace(naca_record, error="surrogate fit is not finite")
    failed_infeasible = dataclasses.replace(failed, g=g_bad, feasible=False)
    broken = dataclasses.replace(naca_record, g=[float("nan")] * len(naca_record.g))
    f = penalty.fitness
    assert f(feasible) == naca_record.cost                       # feasible: Phi itself
    assert f(cheaper_but_infeasible) == pytest.approx(naca_record.cost - 1.0 + penalty.RHO * 0.02**2)
    assert f(feasible) < f(cheaper_but_infeasible) < f(failed) < f(failed_infeasible) < f(broken)
    assert f(failed) == f(errored) == penalty.PHI_FAILED         # NaN Phi: the documented constant
    assert f(broken) == penalty.PHI_BROKEN
    # a failure ranks last among typical designs: even a badly infeasible converged one
    very_bad = dataclasses.replace(naca_record, g=[0.5] * len(naca_record.g), feasible=False)
    assert f(very_bad) < f(failed)


def test_repair_clips_into_the_box():
    task = load_task("perching")
    lower, upper = task.design_box()
    x = geometry.NACA4412.copy()
    x[0], x[8], x[17] = 2.0, -3.0, -0.01
    y = penalty.repair(x, lower, upper)
    task.check_design(y)
    assert y[0] == upper[0] and y[8] == lower[8] and y[17] == 0.0
    np.testing.assert_array_equal(np.delete(y, [0, 8, 17]), np.delete(x, [0, 8, 17]))
    x[17] = 0.03                                   # inside the sanity box, above the task's bound
    assert penalty.repair(x, lower, upper)[17] == task.design.te_thickness_max == 0.01


@pytest.mark.parametrize("name, opts", [
    ("evolutionary", dict(population=8, generations=4, sigma=0.2, mutpb=0.5)),
    ("cmaes", dict(popsize=6, generations=4, sigma0=0.2)),
    ("ngopt", dict(evaluations=600, num_workers=20)),  # NGOpt picks CMA here: a wide batch
])
def test_population_requests_stay_in_the_task_box(naca_record, name, opts):
    """A fitness that rewards a thick trailing edge and a wide spread (TE sigma 0.02, twice
    the TE box) push the TE gene against the task's bound 0.01: no request crosses it. Fake
    records, no OCP."""
    task = short_perching()
    lower, upper = task.design_box()
    s = strat.create(name, task, seed=1, **opts)
    np.testing.assert_array_equal(s.lower, lower)
    np.testing.assert_array_equal(s.upper, upper)
    te = []
    for _ in range(20):
        reqs = s.ask()
        if reqs is None:
            break
        for r in reqs:
            assert np.all(r.design >= lower) and np.all(r.design <= upper), r.design
            task.check_design(r.design)
            te.append(r.design[17])
        s.tell(reqs, [fake(naca_record, r.design, 20.0 - 100.0 * r.design[17]) for r in reqs])
    assert max(te) > 0.0075                        # the bound was pressed on, and held


# ---------------------------------------------------------------------- evolutionary
def drive(s, evaluator, max_batches=100):
    """Run a strategy by hand (ask / evaluate / tell); return the batches of (request, record)."""
    batches = []
    for _ in range(max_batches):
        outer = random.getstate()
        reqs = s.ask()
        assert random.getstate() == outer, "the strategy touched the global random state"
        if reqs is None:
            return batches
        recs = [evaluator.evaluate(r.design, start=r.start) for r in reqs]
        s.tell(reqs, recs)
        batches.append(list(zip(reqs, recs)))
    raise AssertionError("strategy did not finish")


def test_evolutionary_protocol(short_task, short_evaluator):
    s = strat.create("evolutionary", short_task, seed=0, population=6, generations=2)
    batches = drive(s, short_evaluator)
    (seed_req, seed_rec), = batches[0]
    np.testing.assert_array_equal(seed_req.design, geometry.NACA4412)
    assert seed_req.start is None                                # NACA 4412: cold
    assert len(batches[1]) == 5                                  # rest of generation 0
    assert all(r.start is seed_rec for r, _ in batches[1])      # warm from NACA 4412
    assert s.generation == 2 and len(s.population) == 6
    seen = {id(rec) for b in batches for _, rec in b}
    designs = set()
    for b in batches:
        for req, _ in b:
            short_task.check_design(req.design)
            designs.add(req.design.tobytes())
    assert len(designs) == sum(len(b) for b in batches)         # no design requested twice
    for b in batches[2:]:
        assert all(req.start is not None and id(req.start) in seen for req, _ in b)
    for ind in s.population:
        assert ind.fitness.valid and ind.record is not None
        assert ind.fitness.values[0] == penalty.fitness(ind.record)
    assert s.best_record is not None and s.best_record.feasible


@pytest.mark.slow  # determinism under a seed stays in the default suite: test_strategies (fixed, cmaes)
def test_evolutionary_same_seed_same_trace(tmp_path, short_evaluator):
    opts = dict(population=6, generations=2)
    outs = {}
    for tag, seed in (("a", 0), ("b", 0), ("c", 1)):
        res = runner.run("evolutionary", "perching", 200.0, seed, tmp_path / tag,
                         evaluator=short_evaluator, **opts)
        assert res.stop_reason == "finished"
        outs[tag] = rows_of(tmp_path / tag)
    a, b, c = outs["a"], outs["b"], outs["c"]
    assert [r["phi"] for r in a] == [r["phi"] for r in b]
    assert [r["design"] for r in a] == [r["design"] for r in b]
    assert [r["mode"] for r in a] == [r["mode"] for r in b]
    assert a[0]["design"] == c[0]["design"] and a[1]["design"] != c[1]["design"]


# ---------------------------------------------------------------------------- CMA-ES
def test_cmaes_protocol(short_task, short_evaluator):
    state = np.random.get_state()
    s = strat.create("cmaes", short_task, seed=0, popsize=4, generations=2)
    batches = drive(s, short_evaluator)
    after = np.random.get_state()
    assert state[0] == after[0] and np.array_equal(state[1], after[1]) and state[2:] == after[2:]
    assert [len(b) for b in batches] == [1, 4, 4]
    (req0, rec0), = batches[0]
    np.testing.assert_array_equal(req0.design, geometry.NACA4412)
    assert req0.start is None
    assert all(r.start is rec0 for r, _ in batches[1])          # warm from the incumbent
    best_after_1 = min([rec0] + [rec for _, rec in batches[1]], key=penalty.fitness)
    assert all(r.start is best_after_1 for r, _ in batches[2])
    for b in batches:
        for req, _ in b:
            short_task.check_design(req.design)
    assert s.generation == 2 and s.es.countiter == 2


def interleaved_asks(strategies, record, rounds: int) -> list[list[np.ndarray]]:
    """Drive the strategies in turn for `rounds` rounds on fake records (cost: squared distance
    from NACA 4412, plus 10); per strategy, the (batch, 18) designs of each batch it asked."""
    asked: list[list[np.ndarray]] = [[] for _ in strategies]
    for _ in range(rounds):
        for k, s in enumerate(strategies):
            reqs = s.ask()
            if reqs is None:
                continue
            asked[k].append(np.array([r.design for r in reqs]))
            s.tell(reqs, [fake(record, r.design, float(np.sum((r.design - geometry.NACA4412) ** 2)) + 10.0)
                          for r in reqs])
    return asked


def test_cmaes_same_seed_same_designs(naca_record):
    """Two instances with one seed, interleaved, ask the same designs; another seed differs."""
    task = short_perching()
    s1, s2, s3 = (strat.create("cmaes", task, seed=k, popsize=5, generations=3) for k in (4, 4, 5))
    asked = dict(zip((1, 2, 3), interleaved_asks([s1, s2, s3], naca_record, 4)))
    assert len(asked[1]) == 4                       # seed + 3 generations
    for a, b in zip(asked[1], asked[2]):
        np.testing.assert_array_equal(a, b)
    assert not np.array_equal(asked[1][1], asked[3][1])


@pytest.mark.slow  # the same check through the conformance suite: test_strategies::test_same_seed_same_trace[cmaes]
def test_cmaes_same_seed_same_trace(tmp_path, short_evaluator):
    opts = dict(popsize=4, generations=2)
    a = runner.run("cmaes", "perching", 200.0, 3, tmp_path / "a", evaluator=short_evaluator, **opts)
    b = runner.run("cmaes", "perching", 200.0, 3, tmp_path / "b", evaluator=short_evaluator, **opts)
    ra, rb = rows_of(tmp_path / "a"), rows_of(tmp_path / "b")
    assert a.n_evaluations == b.n_evaluations == 9
    assert [r["phi"] for r in ra] == [r["phi"] for r in rb]
    assert [r["design"] for r in ra] == [r["design"] for r in rb]


# ---------------------------------------------------------------------------- ngopt
def test_ngopt_same_seed_same_designs_and_its_budget(naca_record):
    """Two instances with one seed, interleaved, ask the same designs and another seed
    differs; batches of num_workers; NGOpt's choice for (18 dims, a box, 2 workers) is the
    documented MetaModel; it stops after `evaluations` asks; the global RNGs are untouched.
    Fake records, no OCP."""
    task = short_perching()
    s1, s2, s3 = (strat.create("ngopt", task, seed=k, evaluations=9, num_workers=2) for k in (4, 4, 5))
    state, outer = np.random.get_state(), random.getstate()
    asked = dict(zip((1, 2, 3), interleaved_asks([s1, s2, s3], naca_record, 8)))
    after = np.random.get_state()
    assert state[0] == after[0] and np.array_equal(state[1], after[1]) and random.getstate() == outer
    assert [len(a) for a in asked[1]] == [2, 2, 2, 2, 1]           # 9 evaluations, then None
    assert s1.ask() is None and s1.optimizer.num_tell == 9
    assert s1.algorithm == "MetaModel"
    for a, b in zip(asked[1], asked[2]):
        np.testing.assert_array_equal(a, b)
    assert not np.array_equal(asked[1][1], asked[3][1])


def test_ngopt_warm_starts_from_the_incumbent(naca_record):
    """Every request after the first batch warm-starts from the lowest penalised record so far."""
    task = short_perching()
    s = strat.create("ngopt", task, seed=0, evaluations=6)
    told = []
    for batch in range(3):
        reqs = s.ask()
        if batch == 0:
            assert all(r.start is None for r in reqs)
        else:
            assert all(r.start is min(told, key=penalty.fitness) for r in reqs)
        recs = [fake(naca_record, r.design, 20.0 - batch - 0.1 * i) for i, r in enumerate(reqs)]
        s.tell(reqs, recs)
        told += recs


def test_loading_the_ngopt_plugin_moves_no_global_rng():
    """Importing nevergrad draws from numpy's global RNG; the plug-in module puts it back (run
    in a fresh interpreter, where the import really happens, after the library it builds on)."""
    import subprocess
    import sys

    code = ("import numpy as np, random; import codesign.strategies, baselines.cmaes; np.random.seed(7); "
            "random.seed(7); a = np.random.get_state()[2]; r = random.getstate(); import baselines.ngopt; "
            "print(np.random.get_state()[2] == a and random.getstate() == r)")
    out = subprocess.run([sys.executable, "-W", "ignore", "-c", code], capture_output=True, text=True, timeout=120)
    assert out.stdout.strip() == "True", out.stderr[-2000:]
