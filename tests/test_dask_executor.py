"""DaskExecutor on a real loopback LocalCluster (2 single-threaded worker processes), short task."""

from __future__ import annotations

import csv
import json
import time
import warnings

import numpy as np
import pytest

distributed = pytest.importorskip("distributed")

from codesign import geometry  # noqa: E402
from codesign.bench.dask_executor import DaskExecutor, _env_problems  # noqa: E402
from codesign.bench.executor import WORKER_ENV, SerialExecutor, WorkerError, environ_set, worker_env  # noqa: E402
from codesign.geometry import DesignError  # noqa: E402
from codesign.strategies import Request  # noqa: E402

from conftest import perturbed_designs as designs  # noqa: E402




def _forget_evaluators() -> None:
    """Run on a worker: drop its Evaluators, as in a worker that joined after the constructor."""
    from codesign.bench import dask_executor as m
    m._EVALUATORS.clear()
    m._EVAL_LOCKS.clear()


def _compile_cpu_s(fp: str) -> float | None:
    from codesign.bench import dask_executor as m
    ev = m._EVALUATORS.get(fp)
    return None if ev is None else ev.compile_cpu_s


@pytest.fixture(scope="module")
def cluster():
    with environ_set(worker_env()):
        cl = distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                      host="127.0.0.1", dashboard_address=None)
    yield cl
    cl.close()


@pytest.fixture(scope="module")
def dex(cluster, short_task):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        ex = DaskExecutor(short_task, cluster.scheduler_address)
    ex.test_warnings = [str(w.message) for w in caught if "dask worker" in str(w.message)]
    yield ex
    ex.close()


def _same(p, s):
    assert p.design == s.design and p.mode == s.mode and p.ok == s.ok
    assert p.cost == pytest.approx(s.cost, rel=1e-9, abs=1e-12)
    np.testing.assert_allclose(p.costs, s.costs, rtol=1e-9, atol=1e-12)
    assert [x.status for x in p.states] == [x.status for x in s.states]
    np.testing.assert_allclose(p.g, s.g, atol=1e-12)
    assert p.feasible == s.feasible


def test_setup_on_every_worker(dex, cluster):
    assert DaskExecutor.remote is True and dex.remote is True
    assert dex.workers == 2 and len(dex.info) == 2 and len(set(dex.pids)) == 2
    for info in dex.info:
        assert info["nthreads"] == 1 and not info["reused"]
        assert info["setup_cpu_s"] > 0 and info["compile_cpu_s"] > 0
        assert info["env"]["OMP_NUM_THREADS"] == info["env"]["OPENBLAS_NUM_THREADS"] == "1"
        assert WORKER_ENV["XLA_FLAGS"] in info["env"]["XLA_FLAGS"]
    assert dex.setup_cpu_s == pytest.approx(sum(i["setup_cpu_s"] for i in dex.info))
    assert dex.remote_cpu_s == 0.0          # setup is not an evaluation
    assert dex.test_warnings == []          # started with worker_env(), one thread each


def test_env_check():
    assert _env_problems(worker_env()) == []
    assert set(_env_problems({"OMP_NUM_THREADS": "1"})) == set(WORKER_ENV) - {"OMP_NUM_THREADS"}
    assert _env_problems({**worker_env(), "OPENBLAS_NUM_THREADS": "4"}) == ["OPENBLAS_NUM_THREADS"]


def test_matches_serial_in_order(dex, short_evaluator):
    d = designs(3, 3)
    serial = SerialExecutor(short_evaluator)
    s01 = serial.map([Request(d[0]), Request(d[1])])
    reqs = [Request(d[0]), Request(d[1]), Request(d[2], start=s01[0])]   # a warm start travels
    s = s01 + serial.map(reqs[2:])
    seen = []
    recs = dex.map(reqs, on_record=lambda i, r: seen.append(i))
    assert seen == [0, 1, 2] and len(recs) == 3
    assert [r.mode for r in recs] == ["cold", "cold", "warm"]
    for p, q in zip(recs, s):
        _same(p, q)


def test_budget_left_is_each_request_s_cpu_allowance(dex):
    """As in the process pool: with nothing left of the budget a submitted request is cut
    before its OCP solves (`EvaluationRecord.budget_cut`); with room it is not."""
    reqs = [Request(x) for x in designs(21, 2)]            # in no worker's cache
    cut = dex.map(reqs, budget_left=lambda: 0.0)
    assert [r.budget_cut for r in cut] == [True, True] and not any(r.ok for r in cut)
    assert all(r.ok and not r.budget_cut for r in dex.map(reqs, budget_left=lambda: 1e6))


def test_should_stop(dex):
    reqs = [Request(x) for x in designs(3, 3)]              # in the workers' caches: cheap
    seen, asked = [], []
    recs = dex.map(reqs, should_stop=lambda: True, on_record=lambda i, r: seen.append(i))
    assert len(recs) == 1 and seen == [0] and recs[0].design == reqs[0].design.tolist()

    def no() -> bool:
        asked.append(len(seen))
        return False

    seen.clear()
    recs = dex.map(reqs + reqs[:1], should_stop=no, on_record=lambda i, r: seen.append(i))
    assert seen == [0, 1, 2, 3] and len(asked) == 3          # asked before each further request
    assert [r.design for r in recs] == [q.design.tolist() for q in reqs + reqs[:1]]
    assert dex.map([]) == []


def test_remote_cpu_counts_evaluations(dex):
    reqs = [Request(x) for x in designs(11, 2)]             # new to the workers' caches
    cpu0, own0 = dex.remote_cpu_s, time.process_time()
    recs = dex.map(reqs)
    delta, own = dex.remote_cpu_s - cpu0, time.process_time() - own0
    work = sum(r.cpu_s for r in recs)
    assert all(r.ok for r in recs) and work > 0.05
    assert work <= delta <= 2.0 * work + 0.5, (delta, work)
    assert own < 0.5 * work + 0.2, (own, work)           # the CPU is the workers', not ours
    again = dex.remote_cpu_s
    dex.map(reqs)                                         # cache hits cost (almost) nothing
    assert dex.remote_cpu_s - again < 0.25 * work + 0.05


def test_remote_error_propagates(dex):
    good = designs(3, 2)
    bad = np.full(geometry.N_PARAMS, np.nan)              # bypasses validation until the worker
    seen = []
    with pytest.raises(DesignError) as info:
        dex.map([Request(good[0]), Request(bad), Request(good[1])],
                on_record=lambda i, r: seen.append(i))
    assert seen == [0]
    assert any("remote traceback" in n for n in getattr(info.value, "__notes__", []))
    assert dex.map([Request(good[0])])[0].ok              # still usable


def test_second_executor_reuses_and_close(cluster, short_task, dex):
    d = designs(4, 1)[0]
    first = dex.map([Request(d)])[0]
    with DaskExecutor(short_task, cluster.scheduler_address) as ex2:
        assert all(i["reused"] and i["setup_cpu_s"] == 0.0 and i["cache_cleared"] for i in ex2.info)
        again = ex2.map([Request(d)])[0]                  # a new run: solved again, not the cached record
        assert again.ok and again.cpu_s != first.cpu_s and again.cost == pytest.approx(first.cost, rel=1e-9)
    with pytest.raises(WorkerError, match="closed"):
        ex2.map([Request(geometry.NACA4412)])
    assert dex.map([Request(designs(3, 1)[0])])[0].ok    # the cluster outlives the client


def test_lazy_build_counts(dex, short_task):
    dex.client.run(_forget_evaluators)
    cpu0 = dex.remote_cpu_s
    rec = dex.map([Request(designs(13, 1)[0])])[0]
    built = [c for c in dex.client.run(_compile_cpu_s, short_task.fingerprint()).values() if c]
    assert rec.ok and len(built) == 1                     # only the worker that got the request
    assert dex.remote_cpu_s - cpu0 >= rec.cpu_s + built[0]


def test_unreachable_scheduler_fails_fast(short_task):
    t0 = time.perf_counter()
    with pytest.raises(ConnectionError, match="tcp://127.0.0.1:1"):
        DaskExecutor(short_task, "tcp://127.0.0.1:1", connect_timeout_s=2.0)
    assert time.perf_counter() - t0 < 15.0


@pytest.mark.slow  # end to end, tens of CPU s: `make test-slow` (README, "Tests")
def test_runner_sends_every_evaluation_to_the_cluster(cluster, short_evaluator, tmp_path):
    """`run --executor dask`: the runner's clock counts the cluster's CPU, not its own children."""
    from codesign.bench import runner

    res = runner.run("cmaes", "perching", 100.0, 4, tmp_path / "dask", evaluator=short_evaluator,
                     executor="dask", scheduler=cluster.scheduler_address, popsize=2, generations=2)
    local = runner.run("cmaes", "perching", 100.0, 4, tmp_path / "local", evaluator=short_evaluator,
                       popsize=2, generations=2)
    assert res.n_evaluations == local.n_evaluations == 5  # seed + 2 generations of 2
    d = json.loads((tmp_path / "dask" / "result.json").read_text())
    assert d["executor"] == "dask" and d["phi"] == pytest.approx(local.summary()["phi"], rel=1e-9)
    eval_cpu = sum(float(r["eval_cpu_s"]) for r in csv.DictReader(open(tmp_path / "dask" / "trace.csv")))
    assert 0.8 * eval_cpu <= res.cpu_used_s <= 2.0 * eval_cpu + 1.0


@pytest.mark.slow
def test_bench_on_the_cluster_scores_as_the_process_pool(cluster, tmp_path, monkeypatch):
    """Issue #38, item 3: `bench --executor dask` sends the runs, the pooled scores and the
    validations to the cluster; the same runs scored from scratch by the process pool give the
    same score.json and validation.json files apart from times; run again, nothing is dispatched
    and the progress lines say so."""
    import shutil

    from conftest import SHORT

    from codesign.bench import cells as bench, rescore, store, validation

    monkeypatch.setattr(bench, "QUICK_OVERRIDES", dict(SHORT))
    kw = dict(budget_cpu_s=4.0, tasks=["perching"], strategies=["fixed", "cmaes"], quick=True, seeds=1,
              executor="dask", scheduler=cluster.scheduler_address)
    logs: list[str] = []
    s = bench.bench(tmp_path / "dask", log=logs.append, **kw)
    assert [c["status"] for c in s["cells"]] == ["done", "done"], s["cells"]
    assert any("sent to the Dask cluster" in m for m in logs) and set(s["parts"]) == {"runs", "scoring", "validation"}
    local = tmp_path / "local"
    shutil.copytree(tmp_path / "dask" / "runs", local / "runs",
                    ignore=shutil.ignore_patterns("score.json", "scored_*.npz", "validation.json"))
    rescore.rescore_bench(local, jobs=2, overrides=SHORT, log=None)
    validation.validate_bench(local, jobs=2, overrides=SHORT, log=None)
    for cell in ("fixed", "cmaes"):
        for name in ("score.json", "validation.json"):
            a, b = (json.loads((d / "runs" / "perching" / cell / "seed0" / name).read_text())
                    for d in (tmp_path / "dask", local))
            assert store.content(a) == store.content(b), (cell, name)
    again: list[str] = []
    s2 = bench.bench(tmp_path / "dask", log=again.append, **kw)
    assert [c["status"] for c in s2["cells"]] == ["skipped", "skipped"]
    assert any("not dispatched" in m and "[bench]" in m for m in again)
    assert any("not dispatched" in m and "[rescore]" in m for m in again)
    assert not any("sent to the Dask cluster" in m for m in again)
