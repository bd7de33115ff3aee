"""The runner: owns the clock and the budget, records every evaluation, scores the best.

CPU time is this process's (all threads, `time.process_time`) plus its child processes'
(live ones through psutil, finished ones through `resource.getrusage`), plus, with the Dask
executor, what the cluster's workers report (they are not our children). The budget is
checked before each request is started, and a request that starts inside the budget is given
what is left of it as its CPU allowance (a pool's requests in flight 1 / workers of it each):
the Evaluator starts no OCP solve past the allowance (`EvaluationRecord.budget_cut`). A cut
evaluation is charged, never journaled or told to the strategy (its record would be a failure
that says nothing of its design): the batch ends before it and the run with it, and
result.json's `budget_cut` says what it was. The allowance reaches inside IPOPT (each OCP's
iteration callback, `GliderOCP.set_deadline`), so the overshoot is bounded by about one IPOPT
iteration per worker plus the strategy's bookkeeping, and it is recorded (`overshoot_s`). A strategy's
own work inside `ask` that polls `budget_left()` stops on it (the sequential baseline's SLSQP).

A run lives in one directory (a *cell*: strategy x task x seed) and is resumable:

* `evaluations.jsonl` - the journal, one line per evaluation (its full record and trace
  row), appended with one write call as soon as the evaluation is done: the source of truth.
* `trace.csv` - the same rows as CSV (rebuilt from the journal when a run resumes).
* `solutions/<eval>.npz` - each evaluation's OCP solutions (written before its journal
  line), so a replayed record warm-starts later requests exactly as the original did.
* `strategy_log.jsonl` - the strategy's per-iteration entries (if it keeps `trace_info`).
* `clock.json` - the CPU clock's reading, rewritten every HEARTBEAT_S wall seconds.
* `budget_answers.jsonl` - every answer the strategy got from `budget_left()`, in order (only
  strategies whose own work stops on the clock ask: the sequential baseline's stage 1).
* `run.json` - the configuration; `result.json` (the best design's score by the scoring
  rule, `codesign.bench.scoring`), `best_design.json` and `final_solutions.npz` - written at the end.

A run killed at any point (even SIGKILL) and started again replays the journal into a fresh
strategy with the same seed (asks are checked against the saved designs, so nothing is
evaluated twice; the saved budget answers are given again, so work that stopped on the clock
stops where it did; the clock stands still during the replay, whose work was charged when it
was first done), then continues with the clock at the later of the last saved row and the
last heartbeat (so the work after the last row is charged). A cell with a
`result.json` for the same configuration is returned as it is. One process at a time holds a
cell (an flock, released by the kernel when its holder dies).
"""

from __future__ import annotations

import csv
import dataclasses
import fcntl
import io
import json
import math
import os
import platform
import resource
import shutil
import threading
import time
from collections import deque
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterator, Sequence

import numpy as np
import psutil

from .. import __version__, geometry
from .. import strategies as strat
from ..evaluator import EvaluationRecord, Evaluator
from ..inner.verify import Verifier
from ..task import load_task
from . import journal
from .scoring import Scorer
from .store import SolveStore

TRACE_COLUMNS = ["strategy", "task", "seed", "eval", "cpu_s", "phi", "best_phi", "objective", "feasible", "ok",
                 "status", "error", "max_violation", "n_converged", "eval_cpu_s", "mode", "design"]


class CpuClock:
    """CPU seconds used since construction by this process (and, if `children`, its child
    processes), plus `offset` (CPU already spent by a resumed run) and `extra()` (CPU that
    remote workers report, read at each call).

    Finding the live children scans every process on the machine (`psutil`), one file read
    each; a thread doing that while the main thread computes in Python waits for the GIL at
    every read (seconds in all). `elapsed(scan=False)` (the heartbeat's reading) therefore
    reads only the children found by the last scan, which every plain `elapsed()` repeats."""

    def __init__(self, offset: float = 0.0, children: bool = True,
                 extra: Callable[[], float] | None = None) -> None:
        self.children = children
        self.offset = float(offset)
        self.extra = extra
        self._known: list[psutil.Process] = []
        self._t0 = self._now(scan=True)
        self._held_at: float | None = None

    def _now(self, scan: bool) -> float:
        own = time.process_time()
        if not self.children:
            return own
        dead = resource.getrusage(resource.RUSAGE_CHILDREN)
        if scan:
            self._known = psutil.Process().children(recursive=True)
        live = 0.0
        for child in list(self._known):
            try:
                t = child.cpu_times()
                live += t.user + t.system
            except psutil.Error:
                pass
        return own + dead.ru_utime + dead.ru_stime + live

    def elapsed(self, scan: bool = True) -> float:
        """CPU seconds so far; `scan=False` counts only the live children the last scan found."""
        now = self._now(scan) if self._held_at is None else self._held_at
        return now - self._t0 + self.offset + (self.extra() if self.extra else 0.0)

    def hold(self) -> None:
        """Stop counting until `release()`: a resumed run replays work its saved attempt was
        already charged for (the strategy's asks and tells up to the last saved evaluation)."""
        if self._held_at is None:
            self._held_at = self._now(scan=True)

    def release(self) -> None:
        """Count again from here; what passed while held is not charged."""
        if self._held_at is not None:
            self._t0 += self._now(scan=True) - self._held_at
            self._held_at = None


def peak_rss_mb() -> dict[str, float]:
    """Peak resident memory so far (MB): of this process (which, in a bench worker, may have
    run other cells before) and of its largest finished child process."""
    return {"process": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0, 1),
            "children": round(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024.0, 1)}


def machine_info() -> dict[str, Any]:
    """Where a result was produced: kept with every result."""
    import importlib.metadata as md

    versions = {}
    for pkg in ("casadi", "jax", "neuralfoil", "numpy", "scipy", "deap", "cma", "optax"):
        try:
            versions[pkg] = md.version(pkg)
        except md.PackageNotFoundError:  # pragma: no cover - all are dependencies
            versions[pkg] = None
    return {"codesign": __version__, "python": platform.python_version(), "machine": platform.machine(),
            "processor": platform.processor() or platform.machine(), "cpus": psutil.cpu_count(),
            "memory_gb": round(psutil.virtual_memory().total / 2**30, 1), **versions,
            "date": time.strftime("%Y-%m-%d %H:%M:%S %Z")}


def status_of(rec: EvaluationRecord) -> str:
    if rec.error:
        return "error"
    if not rec.ok:
        return "failed"
    return "ok" if rec.feasible else "infeasible"


@dataclass
class RunResult:
    strategy: str
    task: str
    seed: int
    budget_cpu_s: float
    cpu_used_s: float
    n_evaluations: int
    stop_reason: str
    final: EvaluationRecord | None
    final_cpu_s: float
    out: Path
    resumed: str = "new"  # "new", "resumed" (continued a killed run) or "done" (loaded, not rerun)

    @classmethod
    def load(cls, out: Path, resumed: str = "done") -> "RunResult":
        """A finished run from its result.json (the final record without OCP solutions)."""
        d = json.loads((Path(out) / RESULT).read_text())
        fr = d.get("final_record")
        final = None
        if fr is not None:
            final = journal.record_from_json(fr)
        return cls(d["strategy"], d["task"], d["seed"], d["budget_cpu_s"], d["cpu_used_s"],
                   d["n_evaluations"], d["stop_reason"], final, d["final_cpu_s"], Path(out), resumed)

    @property
    def overshoot_s(self) -> float:
        return max(0.0, self.cpu_used_s - self.budget_cpu_s)

    def summary(self) -> dict[str, Any]:
        f = self.final
        return {"strategy": self.strategy, "task": self.task, "seed": self.seed,
                "budget_cpu_s": self.budget_cpu_s, "cpu_used_s": round(self.cpu_used_s, 3),
                "overshoot_s": round(self.overshoot_s, 3), "n_evaluations": self.n_evaluations,
                "stop_reason": self.stop_reason,
                "phi": None if f is None or not f.ok else f.cost,
                "phi_cold": None if f is None or not np.isfinite(f.cold_cost) else f.cold_cost,
                "feasible": None if f is None else f.feasible,
                "final_cpu_s": round(self.final_cpu_s, 3),
                "cpu_ratio": round(self.cpu_used_s / self.budget_cpu_s, 4) if self.budget_cpu_s > 0 else None,
                "resumed": self.resumed}


class RunLocked(RuntimeError):
    """Another live process is running the same cell (same output directory)."""


class ResumeError(RuntimeError):
    """A saved run cannot be continued (its journal disagrees with what the strategy asks)."""


#: The files of one run (one cell: strategy x task x seed), all inside its output directory.
JOURNAL, TRACE, LOG, META, RESULT, BEST, LOCK = ("evaluations.jsonl", "trace.csv", "strategy_log.jsonl",
                                                  "run.json", "result.json", "best_design.json", ".lock")
HEARTBEAT = "clock.json"  # the search's CPU clock reading, rewritten every HEARTBEAT_S s of wall time
BUDGET_ANSWERS = "budget_answers.jsonl"  # what Strategy.budget_left() returned, in order
#: wall seconds between heartbeats: a killed run leaves at most this much wall time of work
#: uncharged (at most HEARTBEAT_S x the CPUs it used, in CPU s), stated in result.json
HEARTBEAT_S = 2.0
SOLUTIONS = "solutions"  # one .npz of OCP solutions per evaluation (warm starts after a resume)
FINAL_SOLUTIONS = "final_solutions.npz"  # the final score's winning OCP solutions (the bench's pool)
FINAL_REFERENCE = "final_reference_solutions.npz"  # its reference stage's winners (under NeuralFoil)
FINAL_LOG = "final_score.log"  # the final score's progress lines (stage, state, CPU so far), appended
#: How much of the scoring rule a run's final score applies (`run(final_score=)`), and what result.json says of it.
FINAL_SCORES = {"rule": "the scoring rule: task stage, NeuralFoil stage, audit",
                "task": "the scoring rule's task stage only (no NeuralFoil stage, no audit)",
                "none": "no final score (the search's trace and best design only)"}


@contextmanager
def _cell_lock(out: Path) -> Iterator[None]:
    """Hold an exclusive lock on the cell for the run's lifetime (released by the kernel when
    the process dies, even by SIGKILL), so two processes never append to the same journal."""
    fh = open(out / LOCK, "a+")
    try:
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            fh.seek(0)
            raise RunLocked(f"{out} is being run by another process ({fh.read().strip() or 'pid unknown'})") from None
        fh.seek(0)
        fh.truncate()
        fh.write(f"pid {os.getpid()}\n")
        fh.flush()
        yield
    finally:
        fh.close()


def is_running(out: str | Path) -> bool:
    """True while some process holds the cell's lock."""
    path = Path(out) / LOCK
    if not path.is_file():
        return False
    with open(path, "a") as fh:
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            return True
        fcntl.flock(fh, fcntl.LOCK_UN)
    return False


class Heartbeat:
    """Writes `clock.elapsed()` to `path` (JSON, atomically) every `period_s` wall seconds
    from a daemon thread between `start()` and `stop()`, and once at the stop, so a run
    killed between two journal rows is charged, on resume, for the work after its last row
    (work that is lost and done again: the run is never charged less than it used)."""

    def __init__(self, path: Path, clock: CpuClock, period_s: float = HEARTBEAT_S):
        self.path, self.clock, self.period_s = path, clock, period_s
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._beat, daemon=True)

    def write(self) -> None:
        journal.write_atomic(self.path, json.dumps({"cpu_s": self.clock.elapsed(scan=False), "pid": os.getpid(),
                                                    "time": time.time()}))

    def _beat(self) -> None:
        while not self._stop.wait(self.period_s):
            self.write()

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        self._thread.join()
        self.write()


def last_heartbeat(path: Path) -> float:
    """The CPU seconds a heartbeat file last recorded (0 when missing or unreadable)."""
    try:
        return float(json.loads(path.read_text())["cpu_s"])
    except (OSError, ValueError, KeyError, TypeError):
        return 0.0


def _discard(out: Path) -> None:
    for name in (JOURNAL, TRACE, LOG, META, RESULT, BEST, HEARTBEAT, BUDGET_ANSWERS, FINAL_LOG):
        (out / name).unlink(missing_ok=True)
    shutil.rmtree(out / SOLUTIONS, ignore_errors=True)


def run(strategy: str, task: str | Any, budget_cpu_s: float, seed: int, out: str | Path,
        evaluator: Evaluator | None = None, workers: int = 1, executor: str = "process",
        scheduler: str | None = None, fresh: bool = False,
        log: Callable[[str], None] | None = None, audit_final: bool = True,
        search_degree: tuple[int, int] | None = None, store: str | Path | None = None,
        final_score: str | None = None, **options: Any) -> RunResult:
    """Run one strategy on one task under a CPU budget, or continue / return a saved run.

    `out` holds one cell. If it has a finished run with the same strategy, task fingerprint,
    seed, budget and options, that result is returned without recomputing (`fresh=True`
    recomputes; a different configuration is recomputed and says so through `log`). If it
    has an unfinished one (killed), the journal is replayed into a new strategy instance and
    the run continues from its last row with the CPU clock at that row's reading.

    `workers` > 1 evaluates batches of more than one request in that many worker processes
    (started before the clock); `executor="dask"` sends every request to the Dask cluster at
    `scheduler` instead (its workers' CPU is reported by the executor and added to the clock).
    `search_degree` = (degree_alpha, degree_re): the strategy searches with a finer task
    surrogate of those degrees (on the task's envelope nodes, so its constraints are the task's),
    each evaluation charged to the budget at what the finer fit costs; the final score, like
    every run's, uses the task file's surrogate and reference model (result.json records both).
    `log` receives one progress line per evaluation. `audit_final=False` leaves out the
    final score's audit (`result.json["verify"]` is then null) and its reference stage (no
    `phi_reference`): the bench audits its pooled score, and scores it under NeuralFoil, instead
    (`codesign.bench.rescore`).

    `final_score` (default: "rule" with `audit_final`, else "task") says how much of the rule
    scores the best design: "rule" (all of it: the task stage, the NeuralFoil stage, the audit),
    "task" (the task stage only: what a bench cell does, the bench's pooled score makes the
    NeuralFoil stage) or "none" (no final score: the search's trace and best design only; such a
    cell has no final solutions, and the bench refuses to pool it). result.json names it.
    `store`: the store of candidate solves (`codesign.bench.store`) the final score solves through
    (the bench's, `<bench>/store`, shared with its pooled score; None: none)."""

    final_score = final_score or ("rule" if audit_final else "task")
    if final_score not in FINAL_SCORES:
        raise ValueError(f"final_score must be one of {', '.join(FINAL_SCORES)}, got {final_score!r}")
    check_run_arguments(strategy, budget_cpu_s, workers, executor, scheduler)
    if isinstance(task, str) and evaluator is None:
        task = load_task(task)  # a bad task file is refused before anything is written
    if search_degree is not None:
        check_search_degree(search_degree, evaluator.task if evaluator is not None else task)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    with _cell_lock(out):
        if evaluator is not None and (evaluator.task.name == task if isinstance(task, str)
                                      else evaluator.task.fingerprint() == task.fingerprint()):
            ev = evaluator  # its cache is the caller's business (the bench clears it per cell)
        else:
            if log:
                log(f"{out}: building the Evaluator for task {getattr(task, 'name', task)} (solvers, NeuralFoil and fit maps; "
                    "one-off, off the clock)")
            ev = Evaluator(task)
            if log:
                log(f"{out}: Evaluator ready ({ev.compile_cpu_s:.0f} CPU s); starting {strategy}")
        meta = run_meta(strategy, ev.task, seed, budget_cpu_s, options, search_degree)
        if fresh or not (out / META).is_file():  # no run.json: nothing resumable here
            _discard(out)
        elif json.loads((out / META).read_text()) != meta:
            if log:
                log(f"{out}: saved run has a different configuration; recomputing")
            _discard(out)
        if (out / RESULT).is_file():  # (a result without its run.json was discarded above)
            return RunResult.load(out, resumed="done")
        journal.write_atomic(out / META, json.dumps(meta, indent=1))
        search_ev = None
        if search_degree is not None:
            if log:
                log(f"{out}: building the search's Evaluator (surrogate {search_degree[0]} x {search_degree[1]}; off the clock)")
            search_ev = Evaluator(ev.task.with_overrides(degree_alpha=int(search_degree[0]),
                                                         degree_re=int(search_degree[1])))
        return _run(strategy, ev, budget_cpu_s, seed, out, workers, executor, scheduler, log, options,
                    final_score, search_ev, store)


def run_meta(strategy: str, task: Any, seed: int, budget_cpu_s: float, options: dict[str, Any] | None = None,
             search_degree: tuple[int, int] | None = None) -> dict[str, Any]:
    """run.json's contents: what a finished run in a directory must match to be reused."""
    meta = {"strategy": strategy, "task": task.name, "task_fingerprint": task.fingerprint(),
            "seed": seed, "budget_cpu_s": float(budget_cpu_s), "options": journal.json_safe(options or {})}
    if search_degree is not None:  # (absent otherwise: a plain run's run.json is as before)
        meta["search_degree"] = [int(d) for d in search_degree]
    return meta


def is_finished(out: str | Path, meta: dict[str, Any]) -> bool:
    """Whether `out` holds a finished run of exactly `meta` (`run_meta`): `run` would return it
    as it is (the bench skips it without dispatching it)."""
    out = Path(out)
    try:
        return (out / RESULT).is_file() and json.loads((out / META).read_text()) == meta
    except (OSError, ValueError):
        return False


def check_budget(budget_cpu_s: Any) -> float:
    """A CPU budget as float: ValueError unless it is a finite number > 0 (0, -1, NaN and
    infinity would run nothing, run forever or write invalid JSON)."""
    ok = isinstance(budget_cpu_s, (int, float, np.integer, np.floating)) and not isinstance(budget_cpu_s, bool)
    if not (ok and math.isfinite(budget_cpu_s) and budget_cpu_s > 0):
        raise ValueError(f"the CPU budget must be a finite number of seconds > 0, got {budget_cpu_s!r}")
    return float(budget_cpu_s)


def check_count(name: str, value: Any) -> int:
    """A count (workers, seeds, jobs) as int: ValueError unless it is an integer >= 1."""
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise ValueError(f"{name} must be an integer >= 1, got {value!r}")
    return value


def check_search_degree(degrees: Any, task: Any) -> tuple[int, int]:
    """A search surrogate's (degree_alpha, degree_re): ValueError unless two integers >= 1, each
    below the task's envelope node count on its axis (a least-squares fit on those nodes)."""
    if not (isinstance(degrees, (tuple, list)) and len(degrees) == 2
            and all(isinstance(d, (int, np.integer)) and not isinstance(d, bool) and d >= 1 for d in degrees)):
        raise ValueError(f"the search surrogate's degrees must be two integers >= 1 (alpha, log Re), got {degrees!r}")
    env = task.envelope
    if degrees[0] >= env.n_alpha or degrees[1] >= env.n_re:
        raise ValueError(f"{task.path} [envelope]: a search surrogate of degree {degrees[0]} x {degrees[1]} needs more "
                         f"than that many nodes per axis; the task has n_alpha = {env.n_alpha}, n_re = {env.n_re}")
    return int(degrees[0]), int(degrees[1])


def check_run_arguments(strategy: str, budget_cpu_s: Any, workers: int = 1, executor: str = "process",
                        scheduler: str | None = None) -> None:
    """Refuse a run's arguments before any work or file: the budget (`check_budget`), the
    strategy's name (`strategies.check_name`: KeyError / ImportError), the workers and the
    executor (ValueError)."""
    check_budget(budget_cpu_s)
    strat.check_name(strategy)
    check_count("workers", workers)
    if executor not in ("process", "dask"):
        raise ValueError(f"executor must be 'process' or 'dask', got {executor!r}")
    if executor == "dask" and not scheduler:
        raise ValueError("executor 'dask' needs a scheduler address")


@dataclass
class Restored:
    """What a previous (killed) attempt of a cell left: journal entries, their trace rows,
    how many strategy-log lines were written, and the clock at the last row / heartbeat."""

    entries: list[dict[str, Any]]
    rows: list[dict[str, Any]]
    logged: int
    last_row: float
    offset: float


def restore(out: Path) -> Restored:
    """Repair torn journal tails, rebuild trace.csv from the journal and read where the clock
    stood (the later of the last row and the last heartbeat; 0 for a new cell)."""
    for name in (JOURNAL, LOG, BUDGET_ANSWERS):
        journal.repair(out / name)
    (out / SOLUTIONS).mkdir(exist_ok=True)
    entries = journal.read_json_lines(out / JOURNAL)
    rows = [e["row"] for e in entries]
    journal.write_atomic(out / TRACE, _csv_text(rows, header=True))
    last_row = float(entries[-1]["cpu_s"]) if entries else 0.0
    offset = max(last_row, last_heartbeat(out / HEARTBEAT)) if entries else 0.0
    return Restored(entries, rows, len(journal.read_json_lines(out / LOG)), last_row, offset)


class BudgetAnswers:
    """`Strategy.budget_left` for a run: the CPU s left of the budget, each answer journaled.

    On resume the saved answers are given first, in order, then live ones. A strategy's own
    work in `ask` that stops on the clock (the sequential baseline's stage 1 polls this once
    per SLSQP iteration) then stops at the same point as in the killed attempt, so the replay
    asks for the saved designs; with live answers it would stop elsewhere, the clock having
    moved on (the resume's clock starts where the saved run ended)."""

    def __init__(self, path: Path, budget_cpu_s: float, clock: CpuClock):
        self.path, self.budget, self.clock = path, budget_cpu_s, clock
        self.saved = deque(float(e["left"]) for e in journal.read_json_lines(path))

    def __call__(self) -> float:
        if self.saved:
            return self.saved.popleft()
        left = self.budget - self.clock.elapsed()
        journal.append_line(self.path, json.dumps({"left": left}))
        return left


class Search:
    """One cell's ask / evaluate / tell loop: replays the saved evaluations, then evaluates
    live ones (the budget checked before each is started), appending each to the journal
    and the trace as it is done."""

    def __init__(self, s: strat.Strategy, ev: Evaluator, out: Path, strategy: str, seed: int,
                 budget_cpu_s: float, clock: CpuClock, saved: Restored,
                 log: Callable[[str], None] | None):
        self.s, self.ev, self.out, self.strategy, self.seed = s, ev, out, strategy, seed
        self.budget, self.clock, self.log = budget_cpu_s, clock, log
        self.n, self.logged = len(saved.entries), saved.logged
        self.best_phi = min([float(r["best_phi"]) for r in saved.rows if r["best_phi"]] or [np.inf])
        self.replay = deque(saved.entries)
        self.label = f"{ev.task.name}/{strategy}"
        #: the first evaluation the budget cut (charged; not journaled, not told): result.json's `budget_cut`
        self.cut: EvaluationRecord | None = None

    def spent(self) -> bool:
        return self.clock.elapsed() >= self.budget

    def left(self) -> float:
        """CPU s left of the budget: a live request's allowance (`Evaluator.evaluate(max_cpu_s=)`).
        Not journaled: an evaluation it cuts is charged and dropped, so a resume has none to replay."""
        return self.budget - self.clock.elapsed()

    def emit(self, rec: EvaluationRecord, req: strat.Request) -> None:
        """One journal line (the source of truth), then one trace row, as soon as it is done."""
        self.n += 1
        if rec.ok and rec.feasible:
            self.best_phi = min(self.best_phi, rec.cost)
        cpu = self.clock.elapsed()
        row = _row(self.strategy, self.ev.task.name, self.seed, self.n, cpu, rec, self.best_phi)
        journal.save_solutions(_solutions_path(self.out, self.n), rec.solutions)  # before its journal line
        entry = {"eval": self.n, "cpu_s": cpu, "gradient": bool(req.gradient)}
        if req.warm_stop is not None:
            entry["warm_stop"] = dataclasses.asdict(req.warm_stop)
        if req.joint is not None:
            entry["joint"] = journal.json_safe(dataclasses.asdict(req.joint))
        journal.append_json(self.out / JOURNAL, {**entry, "row": row, "record": journal.record_to_json(rec)})
        journal.append_line(self.out / TRACE, _csv_text([row], header=False))
        if self.log:
            self.log(f"[{self.label}] eval {self.n:4d}  cpu {cpu:7.1f}/{self.budget:g} s  "
                     f"phi {row['phi'] or 'n/a':>12}  best {row['best_phi'] or 'n/a':>12}  {row['status']}")

    def batch(self, requests: list[strat.Request], live_executor: Callable[[int], Any]) -> tuple[list, bool]:
        """Records answering `requests`: saved ones first, then live ones; True when the
        budget stopped the batch."""
        records: list[EvaluationRecord] = []
        while self.replay and len(records) < len(requests):
            records.append(_replayed(self.replay.popleft(), requests[len(records)], self.out))
        if not self.replay:
            self.clock.release()  # the saved attempt is replayed: from here the work is new
        if len(records) == len(requests):
            return records, False
        live = requests[len(records):]
        if records and self.spent():
            return records, True  # the saved attempt stopped inside this batch
        kept: list[EvaluationRecord] = []

        def on_record(i: int, rec: EvaluationRecord) -> None:  # in request order
            if self.cut is None and rec.budget_cut:
                self.cut = rec
                if self.log:
                    self.log(f"[{self.label}] evaluation cut by the budget after {rec.cpu_s:.1f} CPU s "
                             f"(charged, not recorded): cpu {self.clock.elapsed():.1f}/{self.budget:g} s")
            if self.cut is None:
                kept.append(rec)
                self.emit(rec, live[i])

        live_executor(len(live)).map(live, should_stop=self.spent, budget_left=self.left, on_record=on_record)
        return records + kept, len(kept) < len(live)

    def loop(self, live_executor: Callable[[int], Any]) -> str:
        """Ask, evaluate, tell until the strategy stops ("finished") or the budget does
        ("budget"). `live_executor(k)` is the executor for a batch of k live requests."""
        if self.replay:
            self.clock.hold()  # replaying: the saved attempt was charged for this work
        while True:
            if not self.replay and self.spent():
                return "budget"
            requests = self.s.ask()
            if not requests:
                break
            if not self.replay and self.spent():
                # spent inside ask (a strategy's own work): start nothing; keep what it logged
                self.logged = _append_strategy_log(self.out / LOG, self.s, self.logged, self.clock.elapsed())
                return "budget"
            records, stopped = self.batch(requests, live_executor)
            if records:  # none when the budget cut the batch's first request: the run ends untold
                self.s.tell(requests[: len(records)], records)
            self.logged = _append_strategy_log(self.out / LOG, self.s, self.logged, self.clock.elapsed())
            if stopped:
                return "budget"
        if self.replay:
            raise ResumeError(f"{self.out}: cannot resume: the strategy stopped asking with {len(self.replay)} "
                              f"saved evaluations not replayed. The saved rows are kept; rerun with --fresh.")
        return "finished"


def _run(strategy: str, ev: Evaluator, budget_cpu_s: float, seed: int, out: Path, workers: int,
         executor: str, scheduler: str | None, log: Callable[[str], None] | None,
         options: dict[str, Any], final_score: str = "rule", search_ev: Evaluator | None = None,
         store: str | Path | None = None) -> RunResult:
    """The run proper: the strategy searches with `search_ev` (default: the task's own `ev`);
    the final score always uses `ev`."""
    from .executor import ProcessExecutor, SerialExecutor

    scoring_ev, ev = ev, search_ev or ev
    saved = restore(out)
    if saved.entries and log:
        log(f"{out}: resuming after {len(saved.entries)} evaluations at {saved.offset:.1f} CPU s "
            f"({saved.offset - saved.last_row:.1f} s of it after the last saved row)")
    s = strat.create(strategy, ev.task, seed=seed, **options)
    # one-off builds stay off the clock for every strategy alike (the solvers: Evaluator._warmup)
    gradient_setup = ev.prepare_gradient() if type(s).uses_gradient else 0.0
    joint_setup = ev.prepare_joint() if type(s).uses_joint else 0.0
    serial = SerialExecutor(ev)
    remote = None
    if executor == "dask":
        from .dask_executor import DaskExecutor
        remote = DaskExecutor(ev.task, scheduler)
    pool = ProcessExecutor(ev.task, workers) if workers > 1 and remote is None else None
    clock = CpuClock(offset=saved.offset, children=remote is None,
                     extra=(lambda: remote.remote_cpu_s) if remote is not None else None)
    s.budget_left = BudgetAnswers(out / BUDGET_ANSWERS, budget_cpu_s, clock)
    search = Search(s, ev, out, strategy, seed, budget_cpu_s, clock, saved, log)
    beat = Heartbeat(out / HEARTBEAT, clock)
    try:
        beat.start()
        reason = search.loop(lambda k: remote or (pool if pool is not None and k > 1 else serial))
        used = clock.elapsed()
    finally:
        beat.stop()
        for ex in (pool, remote):
            if ex is not None:
                ex.close()
    best = s.best()
    own = s.best_record if best is not None and s.best_record is not None and \
        np.array_equal(np.asarray(s.best_record.design), np.asarray(best)) else None
    final, final_cpu, scored, verified = _final(scoring_ev, best, own, out, strategy, seed, final_score, store, log)
    result = RunResult(strategy, ev.task.name, seed, budget_cpu_s, used, search.n, reason, final, final_cpu, out,
                       resumed="resumed" if saved.entries else "new")
    searched = None if ev is scoring_ev else {
        "degree_alpha": ev.task.surrogate.degree_alpha, "degree_re": ev.task.surrogate.degree_re,
        "fingerprint": ev.task.fingerprint(), "compile_cpu_s": ev.compile_cpu_s}
    payload = {**result.summary(), "machine": machine_info(), "task_fingerprint": scoring_ev.task.fingerprint(),
               **({"search_surrogate": searched} if searched else {}),
               "compile_cpu_s": scoring_ev.compile_cpu_s, "gradient_setup_cpu_s": round(gradient_setup, 3),
               **({"joint_setup_cpu_s": round(joint_setup, 3)} if type(s).uses_joint else {}),
               "workers": workers, "executor": executor, "replayed_evaluations": len(saved.entries),
               "charged_after_last_row_s": round(saved.offset - saved.last_row, 3),
               "budget_cut": None if search.cut is None else {
                   "design": search.cut.design, "cpu_s": round(search.cut.cpu_s, 3),
                   "statuses": [st.status for st in search.cut.states]},
               "uncharged_bound": f"a kill loses at most {HEARTBEAT_S:g} s of wall time of work (the heartbeat "
                                  f"period) times the CPUs in use, in CPU s",
               "peak_rss_mb": peak_rss_mb(),
               "final_record": None if final is None else final.to_dict(trajectories=True),
               "phi_reference": None if scored is None else scored.get("phi_reference"),
               "score": scored, "verify": verified, "final_score": final_score,
               "final_score_means": FINAL_SCORES[final_score]}
    journal.write_atomic(out / RESULT, json.dumps(payload, indent=1))
    return result


def _final(ev: Evaluator, best: np.ndarray | None, own: EvaluationRecord | None, out: Path,
           strategy: str, seed: int, final_score: str = "rule", store: str | Path | None = None,
           log: Callable[[str], None] | None = None
           ) -> tuple[EvaluationRecord | None, float, dict[str, Any] | None, dict[str, Any] | None]:
    """The runner's score of a strategy's best design, by the one rule for everyone
    (`codesign.bench.scoring`): cold starts, the design homotopy from NACA 4412 and the strategy's
    own solution for the design (if it kept one), the lowest objective among the verified
    converged solutions counting. Its solutions are saved (`final_solutions.npz`, the bench's
    pool) and, with `final_score` "rule", scored under NeuralFoil too and audited by
    `codesign.inner.verify` with refinement ("task": neither; "none": no score at all, the best
    design saved alone). `log` gets one line per stage and state (stage, state, CPU so far).
    Returns the score's record, its CPU seconds, the score's dict and the audit (None without
    a design or without the audit)."""
    if best is None:
        return None, 0.0, None, None
    if final_score == "none":
        geometry.save_design(out / BEST, best, task=ev.task.name, strategy=strategy, seed=seed, phi=None)
        if log:
            log(f"{out}: no final score (--final-score none): the best design is saved unscored")
        return None, 0.0, None, None
    full = final_score == "rule"
    t0 = time.process_time()
    sc = scorer_for(ev, store)
    head = (f"final score of the best design by the rule ({FINAL_SCORES[final_score]}); it costs several times "
            f"a search's evaluation (README, \"What a run's final score costs\")")

    def note(line: str) -> None:  # to the caller and to <out>/final_score.log (the bench's progress lines read it)
        journal.append_line(out / FINAL_LOG, f"{time.strftime('%H:%M:%S')} {line}")
        if log:
            log(f"{out}: {line}")
    note(head)
    sc.progress = lambda line: note(f"final score: {line}")
    try:
        score = sc.score(best, own=None if own is None else own.solutions, reference=None if full else False)
    finally:
        sc.progress = None
    cpu = time.process_time() - t0
    final = score.record()
    journal.save_solutions(out / FINAL_SOLUTIONS, final.solutions)
    if score.reference_states is not None:
        journal.save_solutions(out / FINAL_REFERENCE, score.reference_solutions)
    geometry.save_design(out / BEST, best, task=ev.task.name, strategy=strategy,
                         seed=seed, phi=final.cost if final.ok else None)
    verified = audit(ev, final, known=score.winner_audits()) if full else None
    note(f"final score done, Phi {final.cost:.4f} ({time.process_time() - t0:.0f} CPU s)" if final.ok else
         f"final score done, no Phi ({'; '.join(score.unverified()) or 'no converged state'}, "
         f"{time.process_time() - t0:.0f} CPU s)")
    return final, cpu, score.to_dict(), verified


_SCORERS: dict[int, Scorer] = {}


def scorer_for(ev: Evaluator, store: str | Path | None = None, read: bool = True) -> Scorer:
    """One Scorer (with its Verifier and NACA 4412's cold solutions) per Evaluator of this
    process, its solves through the store at `store` (`codesign.bench.store`; None: no store;
    `read=False`: every solve made again and recorded over the store's)."""
    sc = _SCORERS.get(id(ev))
    if sc is None or sc.ev is not ev:
        sc = _SCORERS[id(ev)] = Scorer(ev, verifier_for(ev))
    sc.store = SolveStore(store, read=read)
    sc.progress = None
    return sc


_VERIFIERS: dict[int, Verifier] = {}


def verifier_for(ev: Evaluator) -> Verifier:
    """One Verifier (with its refined OCP) per Evaluator of this process."""
    v = _VERIFIERS.get(id(ev))
    if v is None or v.ocp is not ev.ocp:
        v = _VERIFIERS[id(ev)] = Verifier(ev.task, ev.ocp, model_ocp=lambda: ev.model_ocp)
    return v


def audit(ev: Evaluator, rec: EvaluationRecord, refine: bool = True,
          known: Sequence[Any] = ()) -> dict[str, Any]:
    """`codesign.inner.verify`'s report on a record's solutions (JSON-ready dict); `refine=False`
    leaves out the 2x-mesh re-solve (the report then names that check as not run). `known`:
    per state, the audit the scoring rule already made of that solution (`Score.winner_audits`,
    with the 2x check: used only with `refine`)."""
    return verifier_for(ev).audit(rec.design, rec.W, rec.solutions, refine=refine,
                                  known=known if refine else ()).to_dict()


def final_solutions(out: str | Path) -> tuple[np.ndarray, list[Any], str, str]:
    """(final design (18,), its saved OCP solutions, task name, task fingerprint) of a
    finished run. Raises FileNotFoundError naming the missing file, ValueError if the run has
    no final design."""
    out = Path(out)
    for name in (RESULT, FINAL_SOLUTIONS):
        if not (out / name).is_file():
            raise FileNotFoundError(f"{out / name} is missing: is {out} a finished run "
                                    f"(made by this version of `codesign run`)?")
    d = json.loads((out / RESULT).read_text())
    fr = d.get("final_record")
    if fr is None:
        raise ValueError(f"{out / RESULT}: the run has no final design (no feasible design was found)")
    return (np.asarray(fr["design"], dtype=float), journal.load_solutions(out / FINAL_SOLUTIONS), d["task"],
            d["task_fingerprint"])


def _solutions_path(out: Path, n: int) -> Path:
    return out / SOLUTIONS / f"{n:05d}.npz"


def _replayed(entry: dict[str, Any], req: strat.Request, out: Path) -> EvaluationRecord:
    """The saved record answering `req` (with its OCP solutions, for later warm starts), after
    checking it is the design the strategy asks for."""
    rec = journal.record_from_json(entry["record"])
    rec.solutions = journal.load_solutions(_solutions_path(out, int(entry["eval"])))
    asked = geometry.validate_design(req.design)
    stop = None if req.warm_stop is None else dataclasses.asdict(req.warm_stop)
    joint = None if req.joint is None else journal.json_safe(dataclasses.asdict(req.joint))
    # a joint step's record is of the design it reached; the request names where it started
    answered = rec.joint["origin"] if joint is not None and rec.joint is not None else rec.design
    if (not np.array_equal(asked, np.asarray(answered)) or bool(req.gradient) != bool(entry["gradient"])
            or stop != entry.get("warm_stop") or joint != entry.get("joint")):
        raise ResumeError(
            f"{out}: cannot resume: evaluation {entry['eval']} of the saved run was of a different "
            f"design than the strategy asks for now (is the strategy deterministic given its seed?). "
            f"The saved rows are kept; rerun with --fresh to start the cell again.")
    return rec


def _append_strategy_log(path: Path, s: strat.Strategy, logged: int, cpu_s: float) -> int:
    """Append the strategy's new per-iteration entries (its `trace_info` list, if it keeps one:
    e.g. the nested method's Lagrangian, multipliers and step size) as JSON lines."""
    info = getattr(s, "trace_info", None)
    if not info or len(info) <= logged:
        return logged
    for entry in info[logged:]:
        journal.append_line(path, json.dumps({"cpu_s": round(cpu_s, 4), **entry}))
    return len(info)


def _csv_text(rows: list[dict[str, Any]], header: bool) -> str:
    buf = io.StringIO()
    w = csv.DictWriter(buf, TRACE_COLUMNS, lineterminator="\n")
    if header:
        w.writeheader()
    w.writerows(rows)
    return buf.getvalue()


def _row(strategy: str, task: str, seed: int, n: int, cpu: float, rec: EvaluationRecord,
         best_phi: float) -> dict[str, Any]:
    return {"strategy": strategy, "task": task, "seed": seed, "eval": n, "cpu_s": f"{cpu:.4f}",
            "phi": "" if not rec.ok else f"{rec.cost:.10g}",
            "best_phi": "" if not np.isfinite(best_phi) else f"{best_phi:.10g}",
            # the mean OCP objective (what the planner minimises; the simultaneous strategy's own objective)
            "objective": "" if not rec.ok else f"{rec.objective:.10g}",
            "feasible": int(rec.feasible), "ok": int(rec.ok), "status": status_of(rec),
            "error": rec.error or ";".join(s.status for s in rec.states if not s.converged),
            "max_violation": f"{rec.constraints.get('max_violation', float('nan')):.6g}",
            "n_converged": sum(rec.converged), "eval_cpu_s": f"{rec.cpu_s:.4f}", "mode": rec.mode,
            "design": json.dumps([round(v, 10) for v in rec.design])}
