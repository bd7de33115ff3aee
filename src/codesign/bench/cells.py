"""The bench: every strategy on every task, each run under the same CPU budget, then the report.

Runs (cells: task x strategy x seed) are independent, so `jobs` of them run at a time, each
in its own spawned worker process with one numerical thread (on this 2-core machine, two
runs side by side use both cores without the inter-process traffic of a parallel
population; the budget is CPU time, so it does not depend on how cells are packed). Each
worker builds one Evaluator per task and reuses it across the cells it runs, clearing its
record cache before each, so no strategy gets another's evaluations for free. Cells that
use their whole budget are started first and the short ones (which stop on their own)
fill the tail.

Everything a cell produces is appended as it happens (see `runner`), so a bench that is
killed and started again skips finished cells and resumes unfinished ones. A cell that
fails is recorded with its error; the others go on. The worker processes die with the
bench (Linux parent-death signal), so a killed bench leaves no cell running.

After the runs: the pooled score of every final design (`codesign.bench.rescore`), then every final
design on its task's validation states (`codesign.bench.validation`), then the report. The runs' final
scores, the pooled scores and the validation solve through one store of candidate solves,
`<out>/store` (`codesign.bench.store`), so a solve is made once, and a finished run or an up-to-date
score is not dispatched again: adding a strategy to a scored bench costs its own runs and the
solves its cells bring to the others. With `executor="dask"` the runs, the pooled scores and the
validations are tasks of a Dask cluster instead of the process pool.

Output: `<out>/runs/<task>/<strategy>/seed<k>/...`, `<out>/bench.json` (budget, machine,
wall and CPU time, every cell's status), `<out>/bench.log` (the progress lines, appended),
and the report (`codesign.report.page.make_report`, handed in by the command line).
"""

from __future__ import annotations

import json
import multiprocessing as mp
import os
import time
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path
from typing import Any, Callable, Sequence

from .. import strategies as strat
from ..inner import interrupt
from ..task import load_task
from . import journal, rescore, runner, validation
from .store import STORE_DIR
from .trace import read_trace

#: The smoke version (`--quick`): a short horizon and a small budget, a few minutes in all.
#: The quick smoke bench's mesh: 8 steps x the task's 4 segments (32 intervals), each step up to
#: 0.4 s, so the manoeuvre fits. With h_max 0.1 s the 0.8 s horizon stopped NACA 4412's perching
#: 4.3-5.7 m short of the perch (Phi 303) and landing's state 4 at cost 122; with 0.4 s it ends
#: 0.35-0.56 m from the perch in 1.9-2.3 s (Phi 18.05; 19.6 at the verified mesh) and landing
#: at Phi 19.56 (one cold evaluation each, throwaway script, issue #12's closing note).
QUICK_OVERRIDES: dict[str, Any] = {"horizon": 8, "h_max": 0.4, "duration_guess": 2.0}
QUICK_BUDGET_CPU_S = 20.0
#: Strategies that stop on their own long before any sensible budget (started last).
FINISH_EARLY = {"fixed", "sequential"}

Log = Callable[[str], None]


def cell_dir(out: Path, task: str, strategy: str, seed: int) -> Path:
    return Path(out) / "runs" / task / strategy / f"seed{seed}"


def plan(tasks: list[str], strategies: list[str], seeds: list[int]) -> list[tuple[str, str, int]]:
    """(task, strategy, seed) cells: a deterministic strategy (`Strategy.deterministic`) on
    the first seed only, every other on each seed; whole-budget strategies first (longest
    processing time first)."""
    registered = strat.available()
    cells = [(t, s, k) for s in strategies for k in (seeds[:1] if registered[s].deterministic else seeds)
             for t in tasks]
    return sorted(cells, key=lambda c: c[1] in FINISH_EARLY)


# ------------------------------------------------------------------------------ worker side
_EVALUATORS: dict[str, Any] = {}


def run_cell(task_name: str, strategy: str, overrides: dict[str, Any], budget_cpu_s: float,
             seed: int, out: str, workers: int, executor: str, scheduler: str | None,
             fresh: bool, plugins: Sequence[str] = (), store_root: str | None = None) -> dict[str, Any]:
    """One cell, in a bench worker (a spawned process or a Dask worker: it loads the command
    line's `plugins` itself); its final score is the rule's task stage, through the bench's
    store (`store_root`), not audited here (the bench audits the pooled score, `codesign.bench.rescore`)."""
    from ..evaluator import Evaluator

    t0 = time.time()
    cell = {"task": task_name, "strategy": strategy, "seed": seed, "dir": out}
    if interrupt.requested():  # queued before the user's Ctrl-C reached this worker: not started
        return {**cell, "status": "interrupted", "wall_s": 0.0, "error": "interrupted before it started"}
    try:
        strat.load_plugins(plugins)
        task = load_task(task_name)
        if overrides:
            task = task.with_overrides(**overrides)
        key = task.fingerprint()
        if key not in _EVALUATORS:
            _EVALUATORS[key] = Evaluator(task)
        ev = _EVALUATORS[key]
        ev.clear_cache()
        res = runner.run(strategy, ev.task, budget_cpu_s, seed, out, evaluator=ev, workers=workers,
                         executor=executor, scheduler=scheduler, fresh=fresh, audit_final=False,
                         store=store_root)
        status = {"new": "done", "resumed": "resumed", "done": "skipped"}[res.resumed]
        return {**cell, **res.summary(), "status": status, "wall_s": round(time.time() - t0, 1),
                "error": None}
    except KeyboardInterrupt:  # the journal holds every finished evaluation; the same command resumes
        return {**cell, "status": "interrupted", "wall_s": round(time.time() - t0, 1), "error": "interrupted"}
    except Exception as exc:  # noqa: BLE001 - recorded, the bench goes on
        return {**cell, "status": "failed", "wall_s": round(time.time() - t0, 1),
                "error": f"{type(exc).__name__}: {exc}"}


# ------------------------------------------------------------------------------ bench side
def _last_line(path: Path) -> str:
    """The last line of a small text file ('' if there is none)."""
    try:
        lines = path.read_text().strip().splitlines()
    except OSError:
        return ""
    return lines[-1] if lines else ""


def _progress_line(out: Path, cells: list[tuple[str, str, int]], budget: float) -> str:
    parts = []
    for t, s, seed in cells:
        d = cell_dir(out, t, s, seed)
        if not runner.is_running(d):
            continue
        rows = read_trace(d / runner.TRACE)
        final = _last_line(d / runner.FINAL_LOG)
        if final:  # the search is over: its final score is under way
            parts.append(f"{t}/{s}/seed{seed}: {final.split(' ', 1)[-1]}")
        elif not rows:
            parts.append(f"{t}/{s}/seed{seed}: running, no evaluation yet")
        else:
            last = rows[-1]
            parts.append(f"{t}/{s}/seed{seed}: {last['eval']} evals, {float(last['cpu_s']):.0f}/{budget:g} CPU s, "
                         f"best {last['best_phi'] or 'n/a'}")
    return " | ".join(parts) or "starting workers"


def bench(out: str | Path, budget_cpu_s: float = 300.0, seed: int = 0, seeds: int = 3,
          tasks: list[str] | None = None, strategies: list[str] | None = None, quick: bool = False,
          jobs: int | None = None, workers: int = 1, executor: str = "process",
          scheduler: str | None = None, fresh: bool = False, progress_s: float = 30.0,
          log: Log | None = print, refine: bool = True, plugins: Sequence[str] = (),
          report: Callable[[Path], Path] | None = None) -> dict[str, Any]:
    """Run every (task, strategy, seed) cell under `budget_cpu_s` CPU seconds each (seeds
    `seed` .. `seed + seeds - 1` for stochastic strategies, `seed` for deterministic ones),
    then the pooled score of every final design (`codesign.bench.rescore`; `refine=False` audits
    the winners without the 2x-mesh re-solve), then `report(out)` if given (the command line
    passes `codesign.report.page.make_report`: the bench never imports the layer above it). `plugins` (files or modules,
    `strategies.load_plugins`) are loaded here and in every cell's worker process. Every
    solve of the scoring goes through the store `<out>/store` (`codesign.bench.store`), the runs'
    final scores and the pooled score alike; a finished run and an up-to-date score are not
    dispatched again.

    `executor="process"` (default): `jobs` spawned worker processes, each cell's designs
    evaluated in `workers` processes. `executor="dask"`: the cells, the pooled scores and the
    validations are tasks of the Dask cluster at `scheduler` (its workers single-threaded and on
    this filesystem, `dask_executor.map_tasks`), each cell evaluating its designs in its own
    worker (`workers` must be 1); each run's CPU clock is its worker process's, as in a process
    of the pool.

    Returns the bench summary (also written to `<out>/bench.json`)."""
    runner.check_budget(budget_cpu_s)
    for name, v in (("seeds", seeds), ("jobs", 1 if jobs is None else jobs), ("workers", workers)):
        runner.check_count(name, v)
    if executor not in ("process", "dask"):
        raise ValueError(f"executor must be 'process' or 'dask', got {executor!r}")
    if executor == "dask" and not scheduler:
        raise ValueError("executor 'dask' needs a scheduler address (--scheduler ADDRESS)")
    if executor == "dask" and workers != 1:
        raise ValueError("with --executor dask each cell is one task of the cluster: --workers must be 1")
    plugins = list(plugins)
    if executor == "dask":
        from .dask_executor import check_scheduler
        check_scheduler(scheduler)  # an unreachable cluster is refused before anything is written
    strat.load_plugins(plugins)  # a missing or empty plug-in is refused before any cell starts
    tasks, names = _checked(tasks, strategies)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)

    def say(line: str) -> None:  # to the caller, and appended to <out>/bench.log
        if log:
            log(line)
        journal.append_line(out / "bench.log", f"{time.strftime('%H:%M:%S')} {line}")
    budget = min(budget_cpu_s, QUICK_BUDGET_CPU_S) if quick else float(budget_cpu_s)
    overrides = dict(QUICK_OVERRIDES) if quick else {}
    seed_list = list(range(seed, seed + max(1, int(seeds))))
    cells = plan(tasks, names, seed_list)
    jobs = max(1, min(jobs or os.cpu_count() or 1, len(cells)))
    started, t_wall, clock = time.strftime("%Y-%m-%d %H:%M:%S %Z"), time.time(), runner.CpuClock()
    say(f"[bench] {len(cells)} runs ({', '.join(tasks)} x {', '.join(names)}, seeds {seed_list} for "
        f"stochastic strategies), {budget:g} CPU s each, "
        f"{jobs} at a time{', quick' if quick else ''} -> {out}")
    results = _finished_cells(out, cells, overrides, budget, fresh, say)
    todo = [c for c in cells if c not in results]
    if executor == "dask":
        results.update(_run_cells_dask(out, todo, overrides, budget, scheduler, fresh, progress_s, say, t_wall,
                                       plugins))
    elif todo:
        results.update(_run_cells(out, todo, overrides, budget, jobs, workers, executor, scheduler, fresh,
                                  progress_s, say, t_wall, plugins))
    say("[bench] pooled score of every final design (codesign rescore)")
    t_score, c_score = time.time(), clock.elapsed()
    scores = rescore.rescore_bench(out, jobs=jobs, log=say, fresh=fresh, overrides=overrides, refine=refine,
                                   executor=executor, scheduler=scheduler)
    parts = {"runs": {"wall_s": round(t_score - t_wall, 1), "cpu_s": round(c_score, 1)}}
    parts["scoring"] = {"wall_s": round(time.time() - t_score, 1), "cpu_s": round(clock.elapsed() - c_score, 1)}
    if any(load_task(t).validation_states for t in tasks):
        say("[bench] every final design on the validation states (codesign validate)")
        t_val, c_val = time.time(), clock.elapsed()
        validation.validate_bench(out, jobs=jobs, log=say, fresh=fresh, overrides=overrides,
                                  executor=executor, scheduler=scheduler)
        parts["validation"] = {"wall_s": round(time.time() - t_val, 1), "cpu_s": round(clock.elapsed() - c_val, 1)}
    summary = {
        "budget_cpu_s": budget, "seed": seed, "seeds": seed_list, "quick": quick, "overrides": overrides,
        "jobs": jobs, "workers": workers, "executor": executor, "tasks": tasks, "strategies": names,
        "started": started, "finished": time.strftime("%Y-%m-%d %H:%M:%S %Z"),
        "wall_s": round(time.time() - t_wall, 1), "cpu_s": round(clock.elapsed(), 1), "parts": parts,
        "machine": runner.machine_info(), "refined_audits": refine,
        "command": "codesign bench " + _argline(budget, seed, seeds, quick, jobs) + ("" if refine else " --no-refine")
                   + ("" if executor == "process" else f" --executor {executor} --scheduler {scheduler}")
                   + "".join(f" --plugin {p}" for p in plugins),
        "cells": [_with_score(results[c], scores) for c in cells],
    }
    summary.update(_totals(out / "bench.json", summary))
    journal.write_atomic(out / "bench.json", json.dumps(journal.json_safe(summary), indent=1))
    if report is not None:
        try:
            path = report(out)
            say(f"[bench] wrote {path}")
        except FileNotFoundError as exc:
            say(f"[bench] no report: {exc}")
    say(f"[bench] {_hms(summary['wall_s'])} wall, {summary['cpu_s']:.0f} CPU s in all "
        f"({summary['total_wall_s']:.0f} s wall over {summary['invocations']} invocation(s))")
    return summary


def _checked(tasks: list[str] | None, strategies: list[str] | None) -> tuple[list[str], list[str]]:
    """The bench's tasks and strategy names, checked before anything starts (an unknown
    strategy is a KeyError, a malformed task file a TaskError)."""

    tasks = list(tasks or ["perching", "landing"])
    registered = strat.available()
    names = list(strategies or registered)
    unknown = [n for n in names if n not in registered]
    if unknown:
        raise KeyError(f"unknown strategy {unknown}; registered: {', '.join(registered)}")
    for t in tasks:
        load_task(t)
    return tasks, names


def _argline(budget: float, seed: int, seeds: int, quick: bool, jobs: int) -> str:
    return f"--budget-cpu {budget:g} --seed {seed} --seeds {seeds} --jobs {jobs}" + (" --quick" if quick else "")


def _with_score(cell: dict[str, Any], scores: list[dict[str, Any]]) -> dict[str, Any]:
    """A cell's summary with its pooled score (`phi`) and the run's own (`phi_run`)."""
    label = f"{cell['task']}/{cell['strategy']}/seed{cell['seed']}"
    s = next((x for x in scores if x["cell"] == label), None)
    if s is None:
        return {**cell, "phi_run": cell.get("phi"), "phi": None, "score_error": "not scored"}
    return {**cell, "phi_run": cell.get("phi"), "phi": s["phi"], "score_error": s["error"]}


def _run_cells(out: Path, cells: list[tuple[str, str, int]], overrides: dict[str, Any], budget: float,
               jobs: int, workers: int, executor: str, scheduler: str | None, fresh: bool,
               progress_s: float, say: Log, t_wall: float,
               plugins: Sequence[str] = ()) -> dict[tuple[str, str, int], dict[str, Any]]:
    """Every cell in `jobs` spawned worker processes; one summary dict per cell (a failure
    is a summary with its error), with a progress line every `progress_s` seconds."""
    from .executor import die_with_parent, environ_set, stop_children, worker_env

    results: dict[tuple[str, str, int], dict[str, Any]] = {}
    ctx = mp.get_context("spawn")
    with environ_set(worker_env()), ProcessPoolExecutor(jobs, mp_context=ctx, initializer=die_with_parent) as pool:
        futures = {pool.submit(run_cell, t, s, overrides, budget, k, str(cell_dir(out, t, s, k)),
                               workers, executor, scheduler, fresh, list(plugins), str(out / STORE_DIR)): (t, s, k)
                   for t, s, k in cells}
        pending = set(futures)
        try:
            _collect(futures, pending, results, cells, out, budget, progress_s, say, t_wall)
        except KeyboardInterrupt:
            say("[bench] interrupted (Ctrl-C): stopping the running cells (every finished evaluation is "
                "saved; the same command resumes)")
            stop_children()
            pool.shutdown(wait=True, cancel_futures=True)  # the queued cells are cancelled, not run
            raise
    return results


def _finished_cells(out: Path, cells: list[tuple[str, str, int]], overrides: dict[str, Any], budget: float,
                    fresh: bool, say: Log) -> dict[tuple[str, str, int], dict[str, Any]]:
    """The cells whose directory holds this very run finished (`runner.is_finished`): their
    summaries (status "skipped"), not dispatched to any worker. None with `fresh`."""
    if fresh:
        return {}
    done = {}
    for t, s, k in cells:
        d = cell_dir(out, t, s, k)
        if runner.is_finished(d, runner.run_meta(s, rescore.task_for(t, overrides), k, budget)):
            res = runner.RunResult.load(d)
            done[(t, s, k)] = {"task": t, "strategy": s, "seed": k, "dir": str(d), **res.summary(),
                               "status": "skipped", "wall_s": 0.0, "error": None}
            say(_cell_line(done[(t, s, k)], budget))
    if done:
        say(f"[bench] {len(done)} run(s) finished already with this budget and task: kept, not dispatched")
    return done


def _run_cells_dask(out: Path, cells: list[tuple[str, str, int]], overrides: dict[str, Any], budget: float,
                    scheduler: str | None, fresh: bool, progress_s: float, say: Log, t_wall: float,
                    plugins: Sequence[str] = ()) -> dict[tuple[str, str, int], dict[str, Any]]:
    """Every cell as one task of the Dask cluster at `scheduler` (`dask_executor.map_tasks`),
    each evaluating its designs in its worker; one summary dict per cell, a failure (a lost
    worker among them) a summary with its error."""
    if not cells:
        return {}
    from .dask_executor import map_tasks

    todo = [(t, s, overrides, budget, k, str(cell_dir(out, t, s, k)), 1, "process", None, fresh, list(plugins),
             str(out / STORE_DIR)) for t, s, k in cells]

    def failed(args: tuple[Any, ...], exc: BaseException) -> dict[str, Any]:
        return {"task": args[0], "strategy": args[1], "seed": args[4], "status": "failed", "wall_s": None,
                "error": f"the cluster lost the task: {type(exc).__name__}: {exc}"}

    def progress(done: int, total: int) -> str:
        return f"[bench {_hms(time.time() - t_wall)}] {done}/{total} done on the cluster | " + \
            _progress_line(out, cells, budget)
    say(f"[bench] {len(cells)} run(s) sent to the Dask cluster at {scheduler}")
    lines = map_tasks(run_cell, todo, scheduler, say, lambda r: _cell_line(r, budget), failed, progress, progress_s)
    return {(r["task"], r["strategy"], r["seed"]): r for r in lines}


def _collect(futures: dict[Any, tuple[str, str, int]], pending: set[Any],
             results: dict[tuple[str, str, int], dict[str, Any]], cells: list[tuple[str, str, int]], out: Path,
             budget: float, progress_s: float, say: Log, t_wall: float) -> None:
    """Wait for the cells' futures, one line per finished cell and a progress line every
    `progress_s` seconds; `pending` is emptied as they finish."""
    while pending:
        done, rest = wait(pending, timeout=progress_s, return_when=FIRST_COMPLETED)
        pending.intersection_update(rest)
        for f in done:
            t, s, k = futures[f]
            try:
                r = f.result()
            except BrokenProcessPool as exc:  # a worker was killed: the rest of its cells too
                r = {"task": t, "strategy": s, "seed": k, "status": "failed", "wall_s": None,
                     "error": f"worker process died: {exc}"}
            results[(t, s, k)] = r
            say(_cell_line(r, budget))
        if pending and not done:
            say(f"[bench {_hms(time.time() - t_wall)}] {len(results)}/{len(cells)} done | "
                + _progress_line(out, cells, budget))


def _totals(previous: Path, now: dict[str, Any]) -> dict[str, Any]:
    """Wall and CPU time over every invocation of the same bench (a killed bench resumed)."""
    wall, cpu, k = now["wall_s"], now["cpu_s"], 1
    try:
        old = json.loads(previous.read_text())
    except (OSError, ValueError):
        old = None
    same = old and all(old.get(x) == now[x] for x in ("budget_cpu_s", "seeds", "quick", "tasks", "strategies"))
    if same and any(c["status"] in ("skipped", "resumed") for c in now["cells"]):
        wall += old.get("total_wall_s", old.get("wall_s", 0.0))
        cpu += old.get("total_cpu_s", old.get("cpu_s", 0.0))
        k += old.get("invocations", 1)
    return {"total_wall_s": round(wall, 1), "total_cpu_s": round(cpu, 1), "invocations": k}


def _cell_line(r: dict[str, Any], budget: float) -> str:
    head = f"[bench] {r['task']:<9} {r['strategy']:<13} seed{r['seed']}"
    if r["status"] == "failed":
        return f"{head} FAILED: {r['error']}"
    if r["status"] == "interrupted":
        return f"{head} interrupted ({r['error']}); resumes with the same command"
    phi = "n/a" if r.get("phi") is None else f"{r['phi']:.4f}"
    return (f"{head} {r['status']:<8} run's own score Phi {phi}  feasible {r['feasible']}  "
            f"{r['n_evaluations']} evals  {r['cpu_used_s']:.1f}/{budget:g} CPU s ({r['stop_reason']})  "
            f"{r['wall_s']:.0f} s wall")


def _hms(seconds: float) -> str:
    m, s = divmod(int(seconds), 60)
    return f"{m}m{s:02d}s"
