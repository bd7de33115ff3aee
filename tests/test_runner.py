"""The runner's journal and resume: a killed run continues without losing or duplicating a row."""

from __future__ import annotations

import csv
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from codesign import geometry
from codesign.bench import journal, runner
from codesign import strategies as strat
from codesign.inner.ocp import WarmStop

from conftest import SHORT, write_short_task_file

CMAES = dict(popsize=4)
#: the resume tests check the search's rows, journal and clock, not the final score: they leave it
#: out (`final_score="none"`, what the default rule's NeuralFoil stage and audits cost is most of
#: such a run's time); the final score's own tests are test_a_runs_final_score_* and test_strategies
NO_SCORE = "none"
#: CPU s of the resume tests' CMA-ES run: at least 6 evaluations of the short task, with a margin
#: for a loaded machine (6 s gave 6 on a quiet run of the suite here and 5 on a loaded one)
RESUME_BUDGET = 8.0
#: CPU s a run may spend outside its evaluations between a budget check and the next row.
BOOKKEEPING_S = 0.5


def trace_rows(out: Path) -> list[dict[str, str]]:
    with open(out / "trace.csv", newline="") as fh:
        return list(csv.DictReader(fh))


def assert_clean_rows(rows: list[dict[str, str]]) -> None:
    """Rows numbered 1..n in order, with no evaluation written twice."""
    assert [int(r["eval"]) for r in rows] == list(range(1, len(rows) + 1))
    cpu = [float(r["cpu_s"]) for r in rows]
    assert cpu == sorted(cpu)


# ------------------------------------------------------------------------------ journal
def test_solutions_round_trip(tmp_path, naca_record):
    p = tmp_path / "s.npz"
    sols = [*naca_record.solutions, None]
    journal.save_solutions(p, sols)
    back = journal.load_solutions(p)
    assert len(back) == len(sols) and back[-1] is None
    for a, b in zip(back, naca_record.solutions):
        for k in ("X", "U", "h", "primal", "lam_g", "lam_x", "x0"):
            np.testing.assert_array_equal(getattr(a, k), getattr(b, k))
        assert (a.status, a.success, a.iterations, a.terminal_cost) == (b.status, b.success, b.iterations, b.terminal_cost)
    assert journal.load_solutions(tmp_path / "missing.npz") == []


def test_record_round_trips_through_json(short_evaluator, perturbed_design):
    rec = short_evaluator.evaluate(perturbed_design, gradient=True)
    assert rec.grad is not None and rec.g_jac is not None
    text = json.dumps(journal.record_to_json(rec), allow_nan=False)
    back = journal.record_from_json(json.loads(text))
    assert back.design == rec.design and back.cost == rec.cost and back.g == rec.g
    assert back.states == rec.states and back.constraints == rec.constraints
    assert back.feasible == rec.feasible and back.ok == rec.ok and back.mode == rec.mode
    np.testing.assert_array_equal(back.grad, rec.grad)
    np.testing.assert_array_equal(back.g_jac, rec.g_jac)
    assert back.solutions == [] and back.W is None  # replayed records cannot warm-start


def test_failed_record_round_trips_with_nan(short_evaluator, perturbed_design):
    rec = short_evaluator.evaluate(perturbed_design)
    d = journal.record_to_json(rec)
    d["cost"] = None
    d["states"][0].update(cost=None, converged=False, status="Maximum_CpuTime_Exceeded")
    back = journal.record_from_json(json.loads(json.dumps(d, allow_nan=False)))
    assert np.isnan(back.cost) and not back.ok and np.isnan(back.states[0].cost)


def test_partial_last_line_is_dropped_and_repaired(tmp_path):
    p = tmp_path / "j.jsonl"
    journal.append_json(p, {"a": 1})
    journal.append_json(p, {"a": float("nan")})
    with open(p, "ab") as fh:
        fh.write(b'{"a": 3, "trunc')  # what SIGKILL in the middle of a write could leave
    assert journal.read_json_lines(p) == [{"a": 1}, {"a": None}]
    assert journal.repair(p) > 0 and p.read_bytes().endswith(b"\n")
    journal.append_json(p, {"a": 4})
    assert journal.read_json_lines(p) == [{"a": 1}, {"a": None}, {"a": 4}]


def test_damaged_complete_line_is_an_error(tmp_path):
    p = tmp_path / "j.jsonl"
    p.write_text('{"a": 1}\nnot json\n{"a": 2}\n')
    with pytest.raises(ValueError, match="line 2"):
        journal.read_json_lines(p)


# ------------------------------------------------------------------------------ resume
@pytest.fixture(scope="module")
def complete_run(tmp_path_factory, short_evaluator):
    out = tmp_path_factory.mktemp("complete") / "cmaes"
    res = runner.run("cmaes", "perching", RESUME_BUDGET, 1, out, evaluator=short_evaluator, **CMAES, final_score=NO_SCORE)
    assert res.n_evaluations >= 6, "budget too small for the resume tests"
    return out, res


def _killed_copy(src: Path, dst: Path, keep: int) -> None:
    """What a run killed after `keep` evaluations leaves: the journal's first lines, a partial
    line, trace rows possibly behind the journal, no result."""
    dst.mkdir(parents=True)
    shutil.copy(src / "run.json", dst / "run.json")
    (dst / "solutions").mkdir()
    for k in range(1, keep + 2):  # solutions are written before their journal line
        shutil.copy(src / "solutions" / f"{k:05d}.npz", dst / "solutions")
    lines = (src / "evaluations.jsonl").read_text().splitlines(keepends=True)
    (dst / "evaluations.jsonl").write_text("".join(lines[:keep]) + lines[keep][: len(lines[keep]) // 2])
    rows = (src / "trace.csv").read_text().splitlines(keepends=True)
    (dst / "trace.csv").write_text("".join(rows[: keep]))  # header + keep-1 rows: one row behind


def test_resume_replays_then_continues_the_same_run(tmp_path, complete_run, short_evaluator):
    src, full = complete_run
    keep = 5
    dst = tmp_path / "killed"
    _killed_copy(src, dst, keep)
    n_before = len(journal.read_json_lines(dst / "evaluations.jsonl"))
    res = runner.run("cmaes", "perching", RESUME_BUDGET, 1, dst, evaluator=short_evaluator, **CMAES, final_score=NO_SCORE)
    assert res.resumed == "resumed"
    a, b = trace_rows(src), trace_rows(dst)
    assert_clean_rows(b)
    assert n_before == keep and len(b) > keep
    assert b[:keep] == a[:keep]  # the saved rows are kept as they were
    # a seeded strategy, and replayed records warm-start exactly like the originals: the
    # continued run asks for the same designs and gets the same answers
    m = min(len(a), len(b))
    # a CPU budget: how many rows beyond `keep` depends on the machine's speed and load (both runs
    # had 6 rows on a loaded run of the suite here): at least one continued row is compared
    assert m >= keep + 1
    assert [(r["design"], r["phi"], r["mode"]) for r in b[:m]] == [(r["design"], r["phi"], r["mode"]) for r in a[:m]]
    assert len(journal.read_json_lines(dst / "evaluations.jsonl")) == len(b)
    assert json.loads((dst / "result.json").read_text())["replayed_evaluations"] == keep


def test_finished_cell_is_not_recomputed(complete_run, short_evaluator):
    src, full = complete_run
    before = (src / "evaluations.jsonl").read_bytes()
    n = short_evaluator.n_evaluations
    res = runner.run("cmaes", "perching", RESUME_BUDGET, 1, src, evaluator=short_evaluator, **CMAES, final_score=NO_SCORE)
    assert res.resumed == "done" and res.n_evaluations == full.n_evaluations
    assert res.summary()["phi"] == full.summary()["phi"]
    assert short_evaluator.n_evaluations == n and (src / "evaluations.jsonl").read_bytes() == before


@pytest.mark.slow  # tens of CPU s: `make test-slow` (README, "Tests")
def test_changed_configuration_or_fresh_recomputes(tmp_path, short_evaluator):
    out = tmp_path / "fixed"
    runner.run("fixed", "perching", 5.0, 0, out, evaluator=short_evaluator)
    logs: list[str] = []
    res = runner.run("fixed", "perching", 6.0, 0, out, evaluator=short_evaluator, log=logs.append)
    assert res.resumed == "new" and any("different configuration" in m for m in logs)
    res = runner.run("fixed", "perching", 6.0, 0, out, evaluator=short_evaluator, fresh=True)
    assert res.resumed == "new" and len(trace_rows(out)) == 1


def test_resume_refuses_a_journal_that_disagrees(tmp_path, complete_run, short_evaluator):
    src, _ = complete_run
    dst = tmp_path / "tampered"
    _killed_copy(src, dst, 3)
    lines = (dst / "evaluations.jsonl").read_text().splitlines()
    e = json.loads(lines[1])
    e["record"]["design"][0] += 1e-3
    lines[1] = json.dumps(e)
    (dst / "evaluations.jsonl").write_text("\n".join(lines[:3]) + "\n")
    before = (dst / "evaluations.jsonl").read_bytes()
    with pytest.raises(runner.ResumeError, match="--fresh"):
        runner.run("cmaes", "perching", RESUME_BUDGET, 1, dst, evaluator=short_evaluator, **CMAES, final_score=NO_SCORE)
    assert (dst / "evaluations.jsonl").read_bytes() == before  # nothing lost


def test_resume_refuses_a_saved_row_solved_with_another_warm_stop(complete_run):
    """A saved evaluation answers a request only if it was solved the same way: the same
    design asked with an early-stopped inner solve (`Request.warm_stop`) is refused."""
    src, _ = complete_run
    entry = journal.read_json_lines(src / "evaluations.jsonl")[0]
    design = np.asarray(entry["record"]["design"])
    assert runner._replayed(entry, strat.Request(design), src).design == entry["record"]["design"]
    with pytest.raises(runner.ResumeError, match="different"):
        runner._replayed(entry, strat.Request(design, warm_stop=WarmStop(max_iter=5)), src)


def test_a_running_cell_is_locked(tmp_path, short_evaluator):
    import fcntl

    out = tmp_path / "cell"
    out.mkdir()
    with open(out / runner.LOCK, "a") as fh:  # flock: another open file description conflicts
        fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        assert runner.is_running(out)
        with pytest.raises(runner.RunLocked):
            runner.run("fixed", "perching", 5.0, 0, out, evaluator=short_evaluator)
    assert not runner.is_running(out)


def _codesign(*args: str) -> list[str]:
    return [sys.executable, "-m", "codesign.cli", *args]


# under `make test-slow` (issue #25 kept the default suite under 5 minutes): SIGKILL of a subprocess run (25 s); the killed-run resume is in the conformance suite and benchmarks/resume_check.py
@pytest.mark.slow
def test_sigkill_and_restart_loses_and_duplicates_nothing(tmp_path):
    """The issue's check, with a real process: SIGKILL mid-run, start it again, compare rows."""
    task = write_short_task_file(tmp_path / "short.toml")
    out = tmp_path / "run"
    args = _codesign("run", "--strategy", "cmaes", "--task", str(task), "--budget-cpu", "6",
                     "--seed", "2", "--out", str(out))
    proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True)
    deadline = time.time() + 600
    try:
        while time.time() < deadline and len(journal.read_json_lines(out / "evaluations.jsonl")) < 3:
            assert proc.poll() is None, proc.stderr.read().decode()[-2000:]
            time.sleep(0.2)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    assert proc.returncode == -signal.SIGKILL
    before = journal.read_json_lines(out / "evaluations.jsonl")
    assert len(before) >= 3 and not (out / "result.json").exists()
    done = subprocess.run(args, capture_output=True, text=True, timeout=900)
    assert done.returncode == 0, done.stderr[-3000:]
    summary = json.loads(done.stdout.strip().splitlines()[-1])
    assert summary["resumed"] == "resumed"
    after = journal.read_json_lines(out / "evaluations.jsonl")
    rows = trace_rows(out)
    assert_clean_rows(rows)
    assert after[: len(before)] == before and len(after) > len(before)
    assert [r["design"] for r in rows] == [e["row"]["design"] for e in after]
    assert summary["n_evaluations"] == len(after) == len(rows)


def test_resume_refuses_saved_rows_the_strategy_no_longer_asks_for(tmp_path, short_evaluator):
    out = tmp_path / "fixed"
    runner.run("fixed", "perching", 5.0, 0, out, evaluator=short_evaluator, final_score=NO_SCORE)
    line = (out / runner.JOURNAL).read_text()
    (out / runner.JOURNAL).write_text(line + line.replace('"eval":1', '"eval":2'))
    (out / runner.RESULT).unlink()
    with pytest.raises(runner.ResumeError, match="not replayed"):
        runner.run("fixed", "perching", 5.0, 0, out, evaluator=short_evaluator, final_score=NO_SCORE)
    assert len(journal.read_json_lines(out / runner.JOURNAL)) == 2


class ClockStopped(strat.Strategy):
    """The sequential baseline's shape: its own work inside `ask` runs until the clock has
    moved CLOCK_WORK_S, and the design it then asks for depends on how many times it polled
    `budget_left()` (a count no two live attempts share)."""

    deterministic = True

    def __init__(self, task, seed=0, **options):
        super().__init__(task, seed=seed, **options)
        self.step, self.polls = 0, 0

    def ask(self):
        self.step += 1
        if self.step == 1:
            return [strat.Request(self.start.copy())]
        if self.step > 2:
            return None
        left0 = self.budget_left()
        while self.budget_left() > left0 - CLOCK_WORK_S:
            self.polls += 1
            np.linalg.svd(np.ones((200, 200)))  # CPU between polls: most of the loop's, replayed or not
        design = self.start.copy()
        design[0] += 1e-7 * self.polls
        return [strat.Request(design)]

    def tell(self, requests, records):
        self.observe(records)


CLOCK_WORK_S = 0.3


def test_work_stopped_by_the_clock_replays_the_same_designs_on_resume(tmp_path, short_evaluator, monkeypatch):
    """A run killed after its last evaluation resumes: the strategy's own clock-stopped work is
    given the saved budget answers, stops where it did, and asks for the saved design (with
    live answers the resumed clock starts where the run ended, the loop polls another number
    of times and the resume fails with ResumeError). The replay's work is not charged again:
    the clock stands still until the saved evaluations are replayed."""
    monkeypatch.setitem(strat._REGISTRY, "clock-stopped-test", ClockStopped)
    out = tmp_path / "clock"
    runner.run("clock-stopped-test", "perching", 60.0, 0, out, evaluator=short_evaluator, final_score=NO_SCORE)
    entries = journal.read_json_lines(out / runner.JOURNAL)
    answers = journal.read_json_lines(out / runner.BUDGET_ANSWERS)
    assert len(entries) == 2 and len(answers) > 2
    polls = round((entries[1]["record"]["design"][0] - geometry.NACA4412[0]) / 1e-7)
    assert polls == len(answers) - 2  # left0, the polls that went on, the one that stopped
    (out / runner.RESULT).unlink()  # killed after its last evaluation, before the result
    res = runner.run("clock-stopped-test", "perching", 60.0, 0, out, evaluator=short_evaluator, final_score=NO_SCORE)
    assert res.resumed == "resumed"
    assert journal.read_json_lines(out / runner.JOURNAL) == entries  # replayed, nothing evaluated again
    assert journal.read_json_lines(out / runner.BUDGET_ANSWERS) == answers
    # charged from the last saved row on, without the replayed CLOCK_WORK_S of the strategy's work
    assert res.cpu_used_s - float(entries[-1]["cpu_s"]) < CLOCK_WORK_S / 2, (res.cpu_used_s, entries[-1]["cpu_s"])


def test_overshoot_is_bounded_by_the_last_started_request(complete_run):
    """The budget is checked before each request: a run overshoots by at most the one request
    it started inside the budget (plus the strategy's bookkeeping after it).

    A row's start is read back as its clock reading minus the evaluation's own CPU, which also
    counts the CPU between the budget check and the evaluation's own clock (saving the previous
    row, the heartbeat thread): BOOKKEEPING_S of it is allowed, so a request started inside the
    budget is never mistaken for one started after it (seen once under load)."""
    src, res = complete_run
    rows = trace_rows(src)
    assert res.stop_reason == "budget" and res.cpu_used_s >= res.budget_cpu_s
    started_inside = [r for r in rows
                      if float(r["cpu_s"]) - float(r["eval_cpu_s"]) < res.budget_cpu_s + BOOKKEEPING_S]
    assert started_inside == rows  # nothing was started after the budget was spent
    # the last request: the last row, or one the budget cut (charged, no row: result.json's budget_cut)
    cut = json.loads((src / runner.RESULT).read_text())["budget_cut"]
    last = float(rows[-1]["eval_cpu_s"]) if cut is None else cut["cpu_s"]
    assert res.overshoot_s <= last + BOOKKEEPING_S, (res.overshoot_s, last)


def _no_final_score(monkeypatch) -> list:
    """Stub the runner's final score (tested elsewhere): the designs it is handed, in order."""
    scored: list = []
    monkeypatch.setattr(runner, "_final", lambda ev_, best, *a, **k: (scored.append(best), (None, 0.0, None, None))[1])
    return scored


def test_a_request_running_when_the_budget_ends_is_cut_and_fixed_still_reports(tmp_path, short_task, monkeypatch):
    """A started request gets what is left of the budget as its CPU allowance: here none (the
    runner's `left` patched to 0, as if the budget ended as it started), so Fixed's one
    evaluation is cut before its OCP solves: charged, never journaled nor told (result.json's
    `budget_cut` says what it was), and Fixed still hands NACA 4412 to the final score."""
    from codesign.evaluator import BUDGET_CUT, Evaluator

    ev = Evaluator(short_task)  # fresh: NACA 4412 in no cache
    monkeypatch.setattr(runner.Search, "left", lambda self: 0.0)
    scored = _no_final_score(monkeypatch)
    out = tmp_path / "fixed"
    res = runner.run("fixed", short_task, 60.0, 0, out, evaluator=ev, audit_final=False)
    assert res.stop_reason == "budget" and res.n_evaluations == 0 and ev.n_evaluations == 1
    assert journal.read_json_lines(out / runner.JOURNAL) == [] and trace_rows(out) == []
    cut = json.loads((out / runner.RESULT).read_text())["budget_cut"]
    assert cut["design"] == geometry.NACA4412.tolist() and cut["statuses"] == [BUDGET_CUT] * 2
    assert len(scored) == 1
    np.testing.assert_array_equal(scored[0], geometry.NACA4412)


def _cut_after(n: int):
    """A `Search.left` that answers the real budget left for the first `n` requests, then 0."""
    real, calls = runner.Search.left, []

    def left(search) -> float:
        calls.append(1)
        return real(search) if len(calls) <= n else 0.0
    return left


def test_a_generation_cut_by_the_budget_tells_the_records_before_the_cut(tmp_path, short_evaluator, monkeypatch):
    """Evolutionary (the 2026-12-17 bench's landing seed 2 let a 78-s evaluation started with
    36 s left finish): the budget is made to end as the 4th request starts (generation 0's 3rd),
    which is cut: the strategy is told the 3 records before it, the trace has those 3 rows (none
    failed), and the cut one is charged and named in result.json."""
    monkeypatch.setattr(runner.Search, "left", _cut_after(3))
    _no_final_score(monkeypatch)
    out = tmp_path / "evo"
    res = runner.run("evolutionary", short_evaluator.task, 60.0, 0, out, evaluator=short_evaluator,
                     audit_final=False, population=5, generations=1)
    rows = trace_rows(out)
    assert res.stop_reason == "budget" and len(rows) == res.n_evaluations == 3
    assert all(r["status"] in ("ok", "infeasible") for r in rows)
    cut = json.loads((out / runner.RESULT).read_text())["budget_cut"]
    assert cut is not None and cut["design"] not in [json.loads(r["design"]) for r in rows]


def test_resume_charges_the_work_after_the_last_row(tmp_path, complete_run, short_evaluator):
    """A heartbeat newer than the journal's last row is charged on resume, and said so."""
    src, _ = complete_run
    dst = tmp_path / "killed"
    _killed_copy(src, dst, 3)
    last = float(journal.read_json_lines(dst / runner.JOURNAL)[-1]["cpu_s"])
    (dst / runner.HEARTBEAT).write_text(json.dumps({"cpu_s": last + 1.5}))
    runner.run("cmaes", "perching", RESUME_BUDGET, 1, dst, evaluator=short_evaluator, **CMAES, final_score=NO_SCORE)
    result = json.loads((dst / runner.RESULT).read_text())
    assert result["charged_after_last_row_s"] == pytest.approx(1.5, abs=1e-6)
    rows = trace_rows(dst)
    assert float(rows[3]["cpu_s"]) >= last + 1.5  # the first new row is charged from the heartbeat on
    assert runner.last_heartbeat(dst / runner.HEARTBEAT) >= result["cpu_used_s"] - 1e-6


def test_heartbeat_writes_the_clock_while_running(tmp_path):
    clock = runner.CpuClock(offset=7.0)
    beat = runner.Heartbeat(tmp_path / "clock.json", clock, period_s=0.05)
    beat.start()
    t0 = time.time()  # a loaded machine may hold the beating thread back: wait up to 30 s for a beat
    while runner.last_heartbeat(tmp_path / "clock.json") == 0.0 and time.time() - t0 < 30.0:
        sum(i * i for i in range(10000))  # burn some CPU
    assert runner.last_heartbeat(tmp_path / "clock.json") >= 7.0
    beat.stop()
    assert runner.last_heartbeat(tmp_path / "clock.json") == pytest.approx(clock.elapsed(), abs=0.05)
    assert runner.last_heartbeat(tmp_path / "missing.json") == 0.0


@pytest.mark.slow  # end to end, tens of CPU s: `make test-slow` (README, "Tests")
def test_gradient_machinery_is_built_before_the_clock(tmp_path, short_task):
    """The nested method's one-off gradient build (like the solvers' build) is not charged to its budget."""
    from codesign.evaluator import Evaluator

    ev = Evaluator(short_task)  # fresh: nothing built yet
    runner.run("nested", short_task, 6.0, 0, tmp_path / "nested", evaluator=ev, audit_final=False, iterations=2)
    result = json.loads((tmp_path / "nested" / runner.RESULT).read_text())
    first = trace_rows(tmp_path / "nested")[0]
    assert result["gradient_setup_cpu_s"] > 0.0
    assert float(first["cpu_s"]) <= float(first["eval_cpu_s"]) + 0.5  # the build is not in the clock
    again = runner.run("nested", short_task, 6.0, 1, tmp_path / "again", evaluator=ev, audit_final=False, iterations=2)
    assert json.loads((again.out / runner.RESULT).read_text())["gradient_setup_cpu_s"] == 0.0  # built once


def test_result_records_peak_memory(tmp_path, short_evaluator):
    """Every result.json carries the peak RSS so far (MB), the process's at least this run's own arrays."""
    import resource

    runner.run("fixed", short_evaluator.task, 5.0, 0, tmp_path / "fixed", evaluator=short_evaluator, final_score=NO_SCORE)
    peak = json.loads((tmp_path / "fixed" / runner.RESULT).read_text())["peak_rss_mb"]
    assert set(peak) == {"process", "children"}
    assert 50.0 < peak["process"] <= resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0 + 0.05  # rounded to 0.1 MB


@pytest.mark.parametrize("budget", [0.0, -1.0, float("nan"), float("inf"), "300"])
def test_run_refuses_a_senseless_budget_before_writing(tmp_path, budget):
    """0, negative, NaN, infinite or non-numeric budgets: ValueError, and no file or lock written."""
    out = tmp_path / "cell"
    with pytest.raises(ValueError, match="CPU budget must be a finite number of seconds > 0"):
        runner.run("fixed", "perching", budget, 0, out)
    assert not out.exists()


def test_run_refuses_an_unknown_strategy_before_building(tmp_path):
    """An unknown name is a KeyError listing the registered strategies, raised before the
    Evaluator is built or anything is written."""
    out = tmp_path / "cell"
    with pytest.raises(KeyError, match=r"unknown strategy 'nestd'; registered: .*nested"):
        runner.run("nestd", "perching", 10.0, 0, out)
    assert not out.exists()


@pytest.mark.slow  # end to end, tens of CPU s: `make test-slow` (README, "Tests")
def test_a_strategy_may_search_with_a_finer_surrogate(tmp_path, short_evaluator, naca_record):
    """`search_degree`: the search's evaluations use the finer fit (their fingerprint is the
    finer task's), the final score the task file's surrogate like every run's (the same Phi as a
    plain run's), and result.json says which surrogate the search used."""
    out = tmp_path / "fine"
    res = runner.run("fixed", short_evaluator.task, 20.0, 0, out, evaluator=short_evaluator, search_degree=(24, 14))
    d = json.loads((out / runner.RESULT).read_text())
    fine = short_evaluator.task.with_overrides(degree_alpha=24, degree_re=14)
    assert d["search_surrogate"]["degree_alpha"] == 24 and d["search_surrogate"]["fingerprint"] == fine.fingerprint()
    assert d["task_fingerprint"] == short_evaluator.task.fingerprint() != fine.fingerprint()
    entries = journal.read_json_lines(out / runner.JOURNAL)
    assert entries and all(e["record"]["fingerprint"] == fine.fingerprint() for e in entries)
    # scored under the task's own surrogate: its cold starts are a plain cold evaluation's, and the
    # search's own (finer-fit) trajectories are one more start for the rule, re-solved at the task's fit
    assert d["score"]["phi_cold"] == pytest.approx(naca_record.cost, rel=1e-9)
    assert res.final.cost <= d["score"]["phi_cold"] + 1e-9
    assert "own" in {c["source"] for s in d["score"]["states"] for c in s["candidates"]}
    assert json.loads((out / runner.META).read_text())["search_degree"] == [24, 14]
    with pytest.raises(ValueError, match="n_alpha = 32"):
        runner.run("fixed", short_evaluator.task, 20.0, 0, tmp_path / "bad", evaluator=short_evaluator,
                   search_degree=(40, 12))
    assert not (tmp_path / "bad").exists()


def test_a_runs_final_score_shows_its_progress_and_can_be_left_out(tmp_path, short_evaluator):
    """Issue #38, item 5: the final score prints a line per stage and state with the CPU so far,
    solves through the store it is given, and `final_score="none"` leaves it out: result.json
    says so and the bench refuses to pool such a run, naming it."""
    from codesign.bench import rescore

    logs: list[str] = []
    out = tmp_path / "runs" / "perching" / "fixed" / "seed0"
    runner.run("fixed", "perching", 5.0, 0, out, evaluator=short_evaluator, log=logs.append, final_score="task",
               store=tmp_path / "store")
    d = json.loads((out / runner.RESULT).read_text())
    assert d["final_score"] == "task" and d["phi_reference"] is None and d["verify"] is None
    steps = [m for m in logs if "final score:" in m]
    assert any("state 1/2" in m and "CPU s so far" in m for m in steps), logs
    assert any("final score done, Phi" in m for m in logs)
    assert "final score: state 1/2" in (out / runner.FINAL_LOG).read_text()
    assert list((tmp_path / "store" / "perching").rglob("*.json"))
    bare = tmp_path / "runs" / "perching" / "cmaes" / "seed0"
    runner.run("fixed", "perching", 5.0, 0, bare, evaluator=short_evaluator, final_score="none")
    d = json.loads((bare / runner.RESULT).read_text())
    assert d["final_score"] == "none" and d["final_record"] is None and not (bare / runner.FINAL_SOLUTIONS).exists()
    assert (bare / runner.BEST).is_file()
    with pytest.raises(ValueError, match="cmaes/seed0.*--final-score none"):
        rescore.rescore_bench(tmp_path, overrides=SHORT, log=None)
    with pytest.raises(ValueError, match="final_score must be one of"):
        runner.run("fixed", "perching", 5.0, 0, tmp_path / "x", evaluator=short_evaluator, final_score="half")
