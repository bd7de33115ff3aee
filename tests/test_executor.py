"""The executors: serial and worker-process evaluation of a batch of requests, on the short task."""

from __future__ import annotations

import csv
import json
import pickle
import time

import numpy as np
import psutil
import pytest

from codesign import cli, geometry
from codesign.bench import runner
from codesign.bench.executor import WORKER_ENV, ProcessExecutor, SerialExecutor, allowance, worker_env
from codesign.geometry import DesignError
from codesign.bench.runner import CpuClock
from codesign.strategies import Request

from conftest import perturbed_designs as designs  # noqa: E402




@pytest.fixture(scope="module")
def pool(short_task):
    ex = ProcessExecutor(short_task, workers=2)
    yield ex
    ex.close()


def test_records_pickle(naca_record):
    """Warm starts in a worker need the parent's record: it must survive pickling whole."""
    back = pickle.loads(pickle.dumps(Request(geometry.NACA4412, start=naca_record)))
    rec = back.start
    assert rec.cost == naca_record.cost and rec.ok and rec.design == naca_record.design
    assert rec.g == naca_record.g and rec.states == naca_record.states
    np.testing.assert_array_equal(rec.W, naca_record.W)
    for a, b in zip(rec.solutions, naca_record.solutions):
        np.testing.assert_array_equal(a.primal, b.primal)
        np.testing.assert_array_equal(a.lam_g, b.lam_g)
        assert a.success == b.success


def test_worker_env():
    env = worker_env({"XLA_FLAGS": "--xla_dump_to=/tmp/x --xla_cpu_multi_thread_eigen=true"})
    assert env["OMP_NUM_THREADS"] == env["OPENBLAS_NUM_THREADS"] == env["MKL_NUM_THREADS"] == "1"
    flags = env["XLA_FLAGS"].split()
    assert "--xla_cpu_multi_thread_eigen=false" in flags and "--xla_dump_to=/tmp/x" in flags
    assert "--xla_cpu_multi_thread_eigen=true" not in flags


def test_workers_are_single_threaded_children(pool):
    assert len(pool.info) == 2 and len(set(pool.pids)) == 2
    children = {p.pid for p in psutil.Process().children(recursive=True)}
    assert set(pool.pids) <= children
    for info in pool.info:
        assert info["env"]["OMP_NUM_THREADS"] == "1"
        assert info["env"]["OPENBLAS_NUM_THREADS"] == "1" and info["env"]["MKL_NUM_THREADS"] == "1"
        assert WORKER_ENV["XLA_FLAGS"] in info["env"]["XLA_FLAGS"]
        assert info["setup_cpu_s"] > 0


def test_two_workers_match_serial(pool, short_evaluator, naca_record, perturbed_design):
    d = designs(3, 2)
    reqs = [Request(geometry.NACA4412), Request(perturbed_design),
            Request(d[0], start=naca_record), Request(d[1], start=naca_record)]
    serial = SerialExecutor(short_evaluator).map(reqs)
    parallel = pool.map(reqs)
    assert len(parallel) == len(serial) == 4
    for s, p in zip(serial, parallel):
        assert p.design == s.design and p.mode == s.mode and p.ok == s.ok
        assert p.cost == pytest.approx(s.cost, abs=1e-9)
        np.testing.assert_allclose(p.costs, s.costs, atol=1e-9)
        assert [x.status for x in p.states] == [x.status for x in s.states]
        np.testing.assert_allclose(p.g, s.g, atol=1e-12)
        assert p.feasible == s.feasible
    assert [p.mode for p in parallel] == ["cold", "cold", "warm", "warm"]


def test_cpu_clock_counts_worker_cpu(pool, naca_record):
    """The clock counts the workers' CPU, not only this process's. Only ratios of one run's
    figures are asserted, so the test holds on a machine of any speed (issue #37, item 6: a floor
    of 0.5 CPU s failed on a fast machine, at 0.47)."""
    reqs = [Request(d, start=naca_record) for d in designs(11, 6)]   # new to the workers' caches
    clock, own0 = CpuClock(), time.process_time()
    recs = pool.map(reqs)
    elapsed, own = clock.elapsed(), time.process_time() - own0
    work = sum(r.cpu_s for r in recs)
    assert all(r.cpu_s > 0 and r.ok for r in recs)  # each request's solves ran and were timed, in a worker
    assert elapsed >= 0.8 * work, (elapsed, work)
    assert own < 0.5 * work          # the time is the workers', not this process's


def test_should_stop_and_order(pool, naca_record, short_evaluator):
    reqs = [Request(d, start=naca_record) for d in designs(3, 2) + designs(11, 3)]
    seen = []
    recs = pool.map(reqs, should_stop=lambda: True, on_record=lambda i, r: seen.append(i))
    assert len(recs) == 1 and seen == [0]            # the first request of a batch always runs
    seen.clear()
    recs = pool.map(reqs, should_stop=lambda: False, on_record=lambda i, r: seen.append(i))
    assert seen == list(range(len(reqs)))
    assert [r.design for r in recs] == [q.design.tolist() for q in reqs]
    seen.clear()
    recs = SerialExecutor(short_evaluator).map([Request(geometry.NACA4412), reqs[0]],
                                               should_stop=lambda: True,
                                               on_record=lambda i, r: seen.append(i))
    assert len(recs) == 1 and seen == [0]            # same rule in process


def test_budget_left_is_each_request_s_cpu_allowance(pool, naca_record, short_evaluator):
    """`budget_left()`, asked as each request starts, caps it (`Evaluator.evaluate(max_cpu_s=)`):
    with nothing left a started request is cut before its OCP solves, in a worker as in process;
    a pool's requests in flight get 1 / workers of what is left each."""
    assert allowance(None) is None and allowance(lambda: -3.0) == 0.0 and allowance(lambda: 10.0, 2) == 5.0
    reqs = [Request(d, start=naca_record) for d in designs(5, 2)]
    cut = pool.map(reqs, budget_left=lambda: 0.0)
    assert [r.budget_cut for r in cut] == [True, True] and not any(r.ok for r in cut)
    assert SerialExecutor(short_evaluator).map(reqs[:1], budget_left=lambda: 0.0)[0].budget_cut
    roomy = pool.map(reqs, budget_left=lambda: 1e6)
    assert all(r.ok and not r.budget_cut for r in roomy)


def test_worker_error_propagates(pool, naca_record):
    bad = geometry.NACA4412.copy()
    bad[0] = 5.0
    d = designs(3, 1)[0]
    seen = []
    with pytest.raises(DesignError, match="upper_0"):
        pool.map([Request(d, start=naca_record), Request(bad), Request(d)],
                 on_record=lambda i, r: seen.append(i))
    assert seen == [0]
    assert pool.map([Request(d, start=naca_record)])[0].ok     # the pool is still usable


def test_cli_has_workers_option():
    a = cli.build_parser().parse_args(["run", "--strategy", "fixed", "--task", "perching",
                                       "--out", "x", "--workers", "2"])
    assert a.workers == 2
    assert cli.build_parser().parse_args(["run", "--strategy", "fixed", "--task", "perching",
                                          "--out", "x"]).workers == 1


def _workers() -> set[int]:
    """Live child processes, except multiprocessing's resource tracker (one per process)."""
    return {p.pid for p in psutil.Process().children(recursive=True)
            if "resource_tracker" not in " ".join(p.cmdline())}


@pytest.mark.slow  # end to end (two worker processes, a whole run); test_two_workers_match_serial stays
def test_runner_with_two_workers_same_trace(tmp_path, short_evaluator):
    """A population strategy run through 2 workers writes the same trace as in-process."""
    opts = dict(popsize=4, generations=2)
    r1 = runner.run("cmaes", "perching", 200.0, 5, tmp_path / "w1", evaluator=short_evaluator, **opts)
    before = _workers()
    r2 = runner.run("cmaes", "perching", 200.0, 5, tmp_path / "w2", evaluator=short_evaluator,
                    workers=2, **opts)
    after = _workers()
    rows = {}
    for k in ("w1", "w2"):
        with open(tmp_path / k / "trace.csv", newline="") as fh:
            rows[k] = list(csv.DictReader(fh))
    assert r1.n_evaluations == r2.n_evaluations == len(rows["w2"]) == 9
    for a, b in zip(rows["w1"], rows["w2"]):
        assert a["design"] == b["design"] and a["mode"] == b["mode"]
        assert float(a["phi"]) == pytest.approx(float(b["phi"]), abs=1e-9)
    cpu = [float(r["cpu_s"]) for r in rows["w2"]]
    assert all(b >= a for a, b in zip(cpu, cpu[1:]))
    # the clock saw the workers' evaluations (row 1, NACA 4412, is a batch of one, evaluated
    # in process, and a cache hit of the shared evaluator: its eval_cpu_s was spent earlier)
    assert r2.cpu_used_s >= 0.8 * sum(float(r["eval_cpu_s"]) for r in rows["w2"][1:])
    payload = json.loads((tmp_path / "w2" / "result.json").read_text())
    assert payload["workers"] == 2 and payload["phi"] == pytest.approx(r1.final.cost, abs=1e-9)
    assert after <= before                            # the run's workers are gone
