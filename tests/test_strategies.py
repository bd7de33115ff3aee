"""The strategy registry, and a conformance suite run for EVERY registered strategy through
runner.run on the short perching task (fixed only stops on its own; the others are cut
by a small CPU budget)."""

from __future__ import annotations

import csv
import dataclasses
import importlib.metadata
import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from codesign import geometry
from codesign.bench import runner
from codesign import strategies as strat
from codesign.evaluator import Evaluator
from codesign.bench.runner import TRACE_COLUMNS
from codesign.strategies import Request, Strategy

#: The conformance suite runs in the default suite for one deterministic strategy (fixed) and
#: one stochastic one (cmaes: seeded, batched asks); every other registered strategy runs it
#: under `make test-slow` (about 80 s each on 2 cores). It runs at SEED 0, where the nested
#: family's seeded start is NACA 4412 itself; that another seed gives its own start, the same
#: every time, is checked without a run (test_seeded_start_is_the_first_request).
DEFAULT_CONFORMANCE = ("fixed", "cmaes")
STRATEGIES = [name if name in DEFAULT_CONFORMANCE else pytest.param(name, marks=pytest.mark.slow)
              for name in sorted(strat.available())]
#: The conformance runs that make no final score (`runner.run(final_score="none")`; result.json is
#: checked for saying so): the default suite's stochastic one, whose final score and its re-check
#: took 155 + 179 s under load after an 8 CPU s search, and are the same code as fixed's. Every other
#: run makes the whole rule's final score (what `codesign run` does), checked against the Scorer's
#: score of its best design through the run's store (test_run_completes_and_writes_result_json).
NO_FINAL_SCORE = ("cmaes",)


def final_score_of(name: str) -> str:
    return "none" if name in NO_FINAL_SCORE else "rule"


#: CPU s per conformance run: several CMA-ES generations on the short task (about 0.2 s per
#: evaluation). Sequential finishes on its own (two evaluations) but needs a budget far above
#: its SLSQP stage's ~20 s: a stage cut by the budget is not replayable, and a resumed run
#: re-runs the stage on a clock that starts at the saved CPU (baselines/sequential.py). At
#: 20 s its replay tests skipped (stage cut); at 60 s the resumed stage was cut (ResumeError).
BUDGET_CPU_S = {"sequential": 120.0}
DEFAULT_BUDGET_CPU_S = 8.0


def budget_for(name: str) -> float:
    return BUDGET_CPU_S.get(name, DEFAULT_BUDGET_CPU_S)
SEED = 0



# ----------------------------------------------------------------------------- registry
class _Minimal(Strategy):
    def ask(self):
        return None

    def tell(self, requests, records):
        self.observe(records)


def test_available_contains_fixed_from_entry_point():
    from baselines.fixed import FixedStrategy

    eps = {ep.name: ep.value for ep in importlib.metadata.entry_points(group=strat.ENTRY_POINT_GROUP)}
    assert eps.get("fixed") == "baselines.fixed:FixedStrategy"
    av = strat.available()
    assert "fixed" in av and av["fixed"] is FixedStrategy and FixedStrategy.name == "fixed"
    assert list(av) == sorted(av)
    assert all(isinstance(c, type) and issubclass(c, Strategy) for c in av.values())


def test_register_refuses_duplicate_names(monkeypatch):
    monkeypatch.setattr(strat, "_REGISTRY", dict(strat._REGISTRY))

    class A(_Minimal):
        pass

    class B(_Minimal):
        pass

    assert strat.register("dup-test")(A) is A
    assert strat.register("dup-test")(A) is A  # re-registering the same class is harmless
    with pytest.raises(ValueError, match="already registered"):
        strat.register("dup-test")(B)
    with pytest.raises(ValueError, match="already registered"):
        strat.register("fixed")(B)
    av = strat.available()
    assert av["dup-test"] is A and av["fixed"].__name__ == "FixedStrategy"
    assert A.name == "dup-test"


def test_entry_point_must_be_a_strategy(monkeypatch):
    monkeypatch.setattr(strat, "_REGISTRY", {})
    monkeypatch.setattr(strat, "_entry_points_loaded", False)
    fake = [importlib.metadata.EntryPoint(name="bogus", value="builtins:dict", group=strat.ENTRY_POINT_GROUP)]
    monkeypatch.setattr(importlib.metadata, "entry_points", lambda group=None: fake)
    # a broken plug-in is set aside with its reason (the others still load) ...
    assert "bogus" not in strat.available()
    monkeypatch.setattr(strat, "_LOAD_ERRORS", {})
    monkeypatch.setattr(strat, "_entry_points_loaded", False)
    assert "not a Strategy subclass" in strat.load_errors()["bogus"]
    # ... and asking for it by name says why
    with pytest.raises(ImportError, match="bogus"):
        strat.create("bogus", None)


def test_create_unknown_strategy(short_task):
    with pytest.raises(KeyError, match="unknown strategy 'no-such-strategy'"):
        strat.create("no-such-strategy", short_task)
    s = strat.create("fixed", short_task, seed=3)
    assert s.seed == 3 and s.task is short_task and s.name == "fixed"


def test_fixed_protocol(short_task, naca_record):
    s = strat.create("fixed", short_task)
    reqs = s.ask()
    assert len(reqs) == 1 and isinstance(reqs[0], Request) and reqs[0].start is None
    np.testing.assert_array_equal(reqs[0].design, geometry.NACA4412)
    reqs[0].design[0] = 0.9  # the request is a copy
    np.testing.assert_array_equal(s.start, geometry.NACA4412)
    # asked, not told: NACA 4412 all the same (if the budget cuts its evaluation, the run ends untold)
    np.testing.assert_array_equal(s.best(), geometry.NACA4412)
    s.tell(reqs, [naca_record])
    assert s.ask() is None
    np.testing.assert_array_equal(s.best(), geometry.NACA4412)


#: The rounding-sensitive gradient methods: the seed perturbs their start (issue #25).
SEEDED_START = ("nested", "nested-sqp", "nested-inexact", "simultaneous")


def test_which_strategies_take_a_seeded_start():
    av = strat.available()
    for name in SEEDED_START:
        assert av[name].perturbed_start and not av[name].deterministic, name
    for name in ("fixed", "sequential", "cmaes", "evolutionary"):
        assert not av[name].perturbed_start, name
    assert not Strategy.perturbed_start


@pytest.mark.parametrize("name", SEEDED_START)
def test_seeded_start_is_the_first_request(name, short_task):
    """The first design asked for is `geometry.seeded_start(seed, box)`: NACA 4412 bit for bit on
    seed 0, the same start for the same seed, another for another seed (no evaluation)."""
    def first(seed):
        s = strat.create(name, short_task, seed=seed)
        np.testing.assert_array_equal(s.start, geometry.seeded_start(seed, s.lower, s.upper))
        reqs = s.ask()
        assert len(reqs) == 1 and reqs[0].start is None   # the first evaluation is cold
        return np.asarray(reqs[0].design)

    zero, one, one_again, two = first(0), first(1), first(1), first(2)
    assert np.array_equal(zero, geometry.NACA4412)
    assert np.array_equal(one, one_again) and not np.array_equal(one, two)
    delta = one - geometry.NACA4412
    assert np.all(delta != 0) and np.all(np.abs(delta) <= 6e-3 * geometry.SEARCH_SPREAD)
    short_task.check_design(one)


def test_a_strategy_without_a_seeded_start_starts_at_naca4412_on_every_seed(short_task):
    for seed in (0, 5):
        assert np.array_equal(strat.create("fixed", short_task, seed=seed).start, geometry.NACA4412)
        assert np.array_equal(_Minimal(short_task, seed=seed).start, geometry.NACA4412)


def test_observe_keeps_best_feasible_converged(short_task, naca_record, perturbed_design):
    rep = dataclasses.replace
    good = rep(naca_record, cost=5.0, design=perturbed_design.tolist())
    records = [rep(naca_record, cost=9.0),
               rep(naca_record, cost=1.0, feasible=False),     # infeasible
               rep(naca_record, cost=float("nan")),           # not a cost
               rep(naca_record, cost=0.5, error="boom"),      # errored
               good,
               rep(naca_record, cost=7.0)]
    s = _Minimal(short_task)
    s.observe(records)
    assert s.best_record is good
    np.testing.assert_array_equal(s.best(), perturbed_design)


# -------------------------------------------------------------------------- conformance
@dataclasses.dataclass
class RunOutput:
    name: str
    out: Path
    result: Any
    error: BaseException | None
    strategy: Strategy
    rows: list[dict[str, str]]
    header: list[str]


def run_strategy(name: str, out: Path, evaluator: Evaluator, seed: int = SEED,
                 final_score: str | None = None, store: Path | None = None) -> RunOutput:
    """runner.run, keeping the strategy instance (spied on at creation) and any exception,
    so that each file the runner wrote can be checked separately. `final_score="none"`: a run
    whose rows, not its final score, are compared (the final score is most of a short run's time;
    test_run_completes_and_writes_result_json checks it on the fixture's run). `store`: the
    store of candidate solves the final score solves through."""
    created: list[Strategy] = []
    real_create = strat.create

    def spy(*args, **kwargs):
        created.append(real_create(*args, **kwargs))
        return created[-1]

    result, error = None, None
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(strat, "create", spy)
        try:
            result = runner.run(name, evaluator.task.name, budget_for(name), seed, out, evaluator=evaluator,
                                final_score=final_score, store=store)
        except Exception as exc:  # checked by test_run_completes_and_writes_result_json
            error = exc
    assert len(created) == 1, "runner.run must create exactly one strategy"
    with open(out / "trace.csv", newline="") as fh:
        reader = csv.DictReader(fh)
        rows = list(reader)
        header = list(reader.fieldnames or [])
    return RunOutput(name, out, result, error, created[0], rows, header)


@pytest.fixture(scope="module", params=STRATEGIES)
def run_output(request, short_evaluator, tmp_path_factory) -> RunOutput:
    out = tmp_path_factory.mktemp(f"run-{request.param}")
    return run_strategy(request.param, out, short_evaluator, final_score=final_score_of(request.param),
                        store=out / "store")


def test_run_completes_and_writes_result_json(run_output, short_evaluator, short_task):
    """Regression: runner.run used to raise while writing result.json (numpy.bool `ok`)."""
    assert run_output.error is None, repr(run_output.error)
    res = run_output.result
    payload = json.loads((run_output.out / "result.json").read_text())
    assert payload["strategy"] == run_output.name and payload["task"] == "perching"
    assert payload["seed"] == SEED and payload["budget_cpu_s"] == budget_for(run_output.name)
    assert payload["n_evaluations"] == len(run_output.rows) == res.n_evaluations
    assert payload["stop_reason"] in ("finished", "budget")
    assert payload["task_fingerprint"] == short_task.fingerprint()
    best = run_output.strategy.best()
    final_score = final_score_of(run_output.name)
    assert payload["final_score"] == final_score and payload["final_score_means"] == runner.FINAL_SCORES[final_score]
    if best is None or final_score == "none":
        assert payload["phi"] is None and payload["final_record"] is None and payload["score"] is None
        assert not (run_output.out / runner.FINAL_SOLUTIONS).exists()
        return
    # the runner's score of the strategy's best design by the scoring rule (cold starts, homotopy
    # from NACA 4412, a re-solve from the strategy's own record), asked of the Scorer again through
    # the run's store (a score through the store is the score without it: test_store.py)
    from codesign.bench.scoring import COLD
    cold = short_evaluator.evaluate(best)
    own = run_output.strategy.best_record
    again = runner.scorer_for(short_evaluator, run_output.out / "store").score(
        best, own=None if own is None else own.solutions)
    assert res.final is not None and res.final.design == best.tolist()
    assert payload["phi"] == pytest.approx(again.phi, rel=1e-9)
    assert payload["phi"] == pytest.approx(res.final.cost, rel=1e-12)
    assert payload["phi_cold"] == pytest.approx(cold.cost, rel=1e-9) == again.phi_of(COLD)
    assert payload["score"]["phi_standalone"] == pytest.approx(again.to_dict()["phi_standalone"], rel=1e-9)
    assert payload["final_record"]["design"] == best.tolist()
    assert payload["final_record"]["mode"] == "score"


def test_trace_csv(run_output):
    assert run_output.header == TRACE_COLUMNS
    rows = run_output.rows
    assert len(rows) >= 1
    assert [int(r["eval"]) for r in rows] == list(range(1, len(rows) + 1))
    assert all(r["strategy"] == run_output.name and r["task"] == "perching" and r["seed"] == str(SEED)
               for r in rows)
    cpu = [float(r["cpu_s"]) for r in rows]
    assert all(b >= a for a, b in zip(cpu, cpu[1:])) and cpu[0] >= 0
    best, running = [r["best_phi"] for r in rows], np.inf
    for r, b in zip(rows, best):
        if r["ok"] == "1" and r["feasible"] == "1":
            running = min(running, float(r["phi"]))
        if np.isfinite(running):
            assert b != "" and float(b) == pytest.approx(running, rel=1e-9)
        else:
            assert b == ""
    vals = [float(b) for b in best if b != ""]
    assert all(b <= a for a, b in zip(vals, vals[1:]))
    for r in rows:
        assert r["status"] in ("ok", "infeasible", "failed", "error")
        assert len(json.loads(r["design"])) == geometry.N_PARAMS
        assert (r["phi"] != "") == (r["ok"] == "1")


def test_requests_stay_inside_the_task_box(run_output, short_task):
    """Every design a strategy asked for lies in the task's design box (the sanity box with
    TE thickness in [0, 0.01], tasks/*.toml [design]); the Evaluator refuses anything else,
    which would have ended the run with an error."""
    lower, upper = short_task.design_box()
    s = run_output.strategy
    np.testing.assert_array_equal(s.lower, lower)
    np.testing.assert_array_equal(s.upper, upper)
    assert not isinstance(run_output.error, geometry.DesignError), repr(run_output.error)
    for r in run_output.rows:
        d = np.asarray(json.loads(r["design"]))
        assert np.all(d >= lower) and np.all(d <= upper), (r["eval"], d)
        short_task.check_design(d)


def test_best_design_json(run_output):
    best = run_output.strategy.best()
    path = run_output.out / "best_design.json"
    if best is None:
        assert not path.exists()
        return
    np.testing.assert_array_equal(geometry.load_design(path), best)
    meta = json.loads(path.read_text())
    assert meta["strategy"] == run_output.name and meta["task"] == "perching" and meta["seed"] == SEED
    # the best design is one the trace recorded as ok and feasible
    feasible = [json.loads(r["design"]) for r in run_output.rows if r["ok"] == "1" and r["feasible"] == "1"]
    assert any(np.allclose(d, best, rtol=0, atol=1e-9) for d in feasible)
    if run_output.name == "fixed":
        np.testing.assert_array_equal(best, geometry.NACA4412)


def test_same_seed_same_trace(run_output, short_task, tmp_path):
    """A second run with the same seed on a FRESH evaluator (no shared cache) proposes the
    same designs and gets the same costs (compared over the common prefix: the CPU budget
    may cut the two runs at different points)."""
    if run_output.name == "sequential" and getattr(run_output.strategy.proxy_result, "stopped_by_budget", True):
        # where the budget stops SLSQP depends on CPU time (the first run also pays the JIT
        # compile): the same reason a budget-cut stage 1 is not replayable (documented)
        pytest.skip("sequential's stage 1 was cut by its budget: its last iterate depends on CPU time")
    again = run_strategy(run_output.name, tmp_path, Evaluator(short_task), final_score="none")
    n = min(len(again.rows), len(run_output.rows))
    assert n >= 1
    for a, b in zip(run_output.rows[:n], again.rows[:n]):
        assert a["phi"] == b["phi"] and a["design"] == b["design"] and a["mode"] == b["mode"]
    assert type(again.error) is type(run_output.error)


def test_a_deterministic_strategy_ignores_its_seed(run_output, short_task, tmp_path):
    """A strategy marked `deterministic` (the bench then runs it on one seed only) gives the
    same designs and costs on another seed (common prefix, as above)."""
    if not type(run_output.strategy).deterministic:
        pytest.skip(f"{run_output.name} is stochastic: one run per seed")
    if run_output.name == "sequential" and getattr(run_output.strategy.proxy_result, "stopped_by_budget", True):
        pytest.skip("sequential's stage 1 was cut by its budget: its last iterate depends on CPU time")
    other = run_strategy(run_output.name, tmp_path, Evaluator(short_task), seed=SEED + 17, final_score="none")
    n = min(len(other.rows), len(run_output.rows))
    assert n >= 1
    assert [(r["phi"], r["design"]) for r in other.rows[:n]] == [(r["phi"], r["design"]) for r in run_output.rows[:n]]


def test_a_killed_run_resumes_from_its_journal(run_output, short_evaluator, tmp_path):
    """Every strategy must ask for the same designs when its journal is replayed (seeded,
    deterministic given the records it is told): a run killed after a few evaluations and
    started again keeps its rows and asks nothing twice."""
    import shutil

    from codesign.bench import journal

    src = run_output.out
    if run_output.name == "sequential" and getattr(run_output.strategy.proxy_result, "stopped_by_budget", True):
        pytest.skip("sequential's stage 1 was cut by its budget: not replayable (documented)")
    lines = (src / runner.JOURNAL).read_text().splitlines(keepends=True)
    keep = min(3, len(lines))
    dst = tmp_path / "killed"
    dst.mkdir()
    shutil.copy(src / runner.META, dst / runner.META)
    shutil.copytree(src / runner.SOLUTIONS, dst / runner.SOLUTIONS)
    (dst / runner.JOURNAL).write_text("".join(lines[:keep]))
    if (src / runner.BUDGET_ANSWERS).is_file():
        # a kill leaves the budget answers the strategy was given (one per joint step for
        # simultaneous): the replay gives them again, so its asks are the saved ones
        shutil.copy(src / runner.BUDGET_ANSWERS, dst / runner.BUDGET_ANSWERS)
    res = runner.run(run_output.name, "perching", budget_for(run_output.name), SEED, dst, evaluator=short_evaluator,
                     final_score="none")
    assert res.resumed == "resumed"
    rows = list(csv.DictReader(open(dst / "trace.csv", newline="")))
    assert [int(r["eval"]) for r in rows] == list(range(1, len(rows) + 1))
    assert rows[:keep] == run_output.rows[:keep]
    assert len(journal.read_json_lines(dst / runner.JOURNAL)) == len(rows) >= keep
