"""Executors: evaluate a batch of requests, in this process or in a pool of worker processes.

Both executors have one interface,

    records = executor.map(requests, should_stop=None, on_record=None, budget_left=None)

with the runner's budget rule: the first request of a batch always runs; before each further
request is *started*, `should_stop()` is asked and, if it says yes, no more requests are
started. The records returned are those of the requests started, in request order (a prefix
of the batch); `on_record(i, record)` is called for each as soon as it and every record
before it are done, so trace rows keep request order. `budget_left()` (CPU s left of the
run's budget), asked as each request is started, gives it a CPU allowance
(`Evaluator.evaluate(max_cpu_s=)`: no OCP solve is started past it): all of it in this
process, 1 / workers of it in a pool, whose requests in flight share what is left.

* `SerialExecutor(evaluator)`: in-process, one request after the other.
* `ProcessExecutor(task, workers=2)`: `workers` processes, each holding its own Evaluator
  for the task, started with the *spawn* method (no fork of a process that has JAX/XLA
  threads running) and with OMP/OpenBLAS/MKL and XLA held to one thread in the worker's
  environment *before* it imports numpy, jax or casadi (WORKER_ENV). A request travels
  to a worker as (design, start record, gradient flag): EvaluationRecord, its StateResults
  and OCPSolutions are plain dataclasses of numpy arrays and pickle, so warm starts in a
  worker use the parent's record itself. Requests are handed to whichever worker is idle,
  so which worker evaluates what depends on timing; results do not (an evaluation depends
  only on its design and start record; each worker's cache only returns what that worker
  would compute again).

CPU time: the workers are child processes of the runner, so `runner.CpuClock` counts them
(live children through psutil). A ProcessExecutor waits for every worker's Evaluator to be
built in its constructor, so a runner that creates it before starting its clock keeps the
workers' one-off setup out of the budget, as it does for its own Evaluator.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import pickle
import signal
import time
from collections import deque
from contextlib import contextmanager
from multiprocessing.connection import Connection, wait
from typing import TYPE_CHECKING, Any, Callable, Iterator, Sequence

from ..inner import interrupt

if TYPE_CHECKING:  # imported lazily: a worker must set its environment first
    from ..evaluator import EvaluationRecord, Evaluator
    from ..strategies import Request
    from ..task import Task

#: Environment of every worker, set before it imports anything numerical (as in the Makefile).
WORKER_ENV: dict[str, str] = {
    "OMP_NUM_THREADS": "1",
    "OPENBLAS_NUM_THREADS": "1",
    "MKL_NUM_THREADS": "1",
    "NUMEXPR_NUM_THREADS": "1",
    "VECLIB_MAXIMUM_THREADS": "1",
    "XLA_FLAGS": "--xla_cpu_multi_thread_eigen=false",
}

ShouldStop = Callable[[], bool] | None
OnRecord = Callable[[int, "EvaluationRecord"], None] | None
BudgetLeft = Callable[[], float] | None


def allowance(budget_left: BudgetLeft, share: int = 1) -> float | None:
    """A request's CPU allowance: `budget_left()` / `share` (never negative), None without a budget."""
    return None if budget_left is None else max(float(budget_left()), 0.0) / max(share, 1)


def _evaluate(ev: "Evaluator", req: "Request", max_cpu_s: float | None = None) -> "EvaluationRecord":
    kwargs: dict[str, Any] = {"gradient": True} if getattr(req, "gradient", False) else {}
    if max_cpu_s is not None:
        kwargs["max_cpu_s"] = max_cpu_s
    if getattr(req, "warm_stop", None) is not None:
        kwargs["warm_stop"] = req.warm_stop
    if getattr(req, "joint", None) is not None:
        kwargs["joint"] = req.joint
    return ev.evaluate(req.design, start=req.start, **kwargs)


class Executor:
    """Common interface (see the module docstring)."""

    workers: int = 1

    def map(self, requests: Sequence["Request"], should_stop: ShouldStop = None,
            on_record: OnRecord = None, budget_left: BudgetLeft = None) -> list["EvaluationRecord"]:
        raise NotImplementedError

    def close(self) -> None:
        pass

    def __enter__(self) -> "Executor":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


class SerialExecutor(Executor):
    """Evaluate requests one after the other with `evaluator`, in this process."""

    workers = 1

    def __init__(self, evaluator: "Evaluator"):
        self.evaluator = evaluator

    def map(self, requests: Sequence["Request"], should_stop: ShouldStop = None,
            on_record: OnRecord = None, budget_left: BudgetLeft = None) -> list["EvaluationRecord"]:
        records: list[EvaluationRecord] = []
        for i, req in enumerate(requests):
            if records and should_stop is not None and should_stop():
                break
            rec = _evaluate(self.evaluator, req, allowance(budget_left))
            records.append(rec)
            if on_record is not None:
                on_record(i, rec)
        return records


# ------------------------------------------------------------------------------ workers
def die_with_parent() -> None:
    """A worker's initializer: die with the bench (ask Linux for SIGKILL when the parent goes;
    no-op elsewhere) and stop on Ctrl-C (`interrupt.install`: a terminal's SIGINT reaches the
    whole process group, workers included)."""
    interrupt.install()
    try:
        import ctypes

        libc = ctypes.CDLL("libc.so.6", use_errno=True)
        libc.prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):  # pragma: no cover - not Linux
        pass


def stop_children(grace_s: float = 20.0) -> None:
    """SIGINT to every child of this process (and theirs), so that each stops as on Ctrl-C
    (journal consistent, lock released; a child that already had it only keeps its flag set);
    SIGKILL to any still alive after `grace_s` seconds."""
    import psutil

    kids = psutil.Process().children(recursive=True)
    for k in kids:
        try:
            k.send_signal(signal.SIGINT)
        except psutil.Error:
            pass
    _, alive = psutil.wait_procs(kids, timeout=grace_s)
    for k in alive:
        try:
            k.kill()
        except psutil.Error:
            pass


def worker_env(base: dict[str, str] | None = None) -> dict[str, str]:
    """The environment variables a worker is started with (XLA flags added to any present)."""
    env = dict(WORKER_ENV)
    xla = (base if base is not None else os.environ).get("XLA_FLAGS", "")
    extra = [f for f in xla.split() if f.split("=")[0] not in
             {w.split("=")[0] for w in WORKER_ENV["XLA_FLAGS"].split()}]
    env["XLA_FLAGS"] = " ".join([WORKER_ENV["XLA_FLAGS"], *extra])
    return env


@contextmanager
def environ_set(values: dict[str, str]) -> Iterator[None]:
    """Temporarily set environment variables (a spawned child inherits them at start)."""
    saved = {k: os.environ.get(k) for k in values}
    os.environ.update(values)
    try:
        yield
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def _worker_main(conn: Connection, task: "Task") -> None:
    """Worker loop: build an Evaluator, then answer (index, request, CPU allowance) messages until None."""
    try:
        from ..evaluator import Evaluator
        ev = Evaluator(task)
        # process_time counts from the worker's start: imports and the Evaluator build
        conn.send(("ready", {"pid": os.getpid(), "setup_cpu_s": time.process_time(),
                             "compile_cpu_s": ev.compile_cpu_s,
                             "env": {k: os.environ.get(k) for k in WORKER_ENV}}))
    except BaseException as exc:  # pragma: no cover - reported to the parent
        conn.send(("init-error", repr(exc)))
        return
    while True:
        try:
            msg = conn.recv()
        except (EOFError, OSError):
            return
        if msg is None:
            return
        i, req, max_cpu_s = msg
        try:
            conn.send(("ok", i, _evaluate(ev, req, max_cpu_s)))
        except BaseException as exc:
            try:
                pickle.dumps(exc)
            except Exception:
                exc = RuntimeError(repr(exc))
            conn.send(("exc", i, exc))


class WorkerError(RuntimeError):
    """A worker process died or could not start."""


class ProcessExecutor(Executor):
    """A pool of `workers` processes, each with its own Evaluator for `task`."""

    def __init__(self, task: "Task", workers: int = 2, start_timeout_s: float = 600.0):
        if workers < 1:
            raise ValueError(f"workers must be >= 1, got {workers}")
        self.task = task
        self.workers = workers
        self.info: list[dict[str, Any]] = []
        self._procs: list[Any] = []
        self._conns: list[Connection] = []
        ctx = mp.get_context("spawn")
        try:
            with environ_set(worker_env()):
                for k in range(workers):
                    parent, child = ctx.Pipe(duplex=True)
                    p = ctx.Process(target=_worker_main, args=(child, task), daemon=True,
                                    name=f"codesign-worker-{k}")
                    p.start()
                    child.close()
                    self._procs.append(p)
                    self._conns.append(parent)
            for p, c in zip(self._procs, self._conns):
                if not c.poll(start_timeout_s):
                    raise WorkerError(f"worker {p.pid} did not start within {start_timeout_s:g} s")
                kind, payload = c.recv()
                if kind != "ready":
                    raise WorkerError(f"worker {p.pid} failed to start: {payload}")
                self.info.append(payload)
        except BaseException:
            self.close()
            raise

    @property
    def pids(self) -> list[int]:
        return [p.pid for p in self._procs]

    @property
    def setup_cpu_s(self) -> float:
        """CPU seconds the workers spent starting (imports and Evaluator builds)."""
        return float(sum(i["setup_cpu_s"] for i in self.info))

    def map(self, requests: Sequence["Request"], should_stop: ShouldStop = None,
            on_record: OnRecord = None, budget_left: BudgetLeft = None) -> list["EvaluationRecord"]:
        if not self._conns:
            raise WorkerError("the executor is closed")
        n = len(requests)
        results: list[Any] = [None] * n
        idle = deque(range(len(self._conns)))
        busy: dict[int, int] = {}            # worker -> request index
        started, emitted = 0, 0
        stop, error = False, None
        while True:
            while idle and started < n and not stop and error is None:
                if started and should_stop is not None and should_stop():
                    stop = True
                    break
                w = idle.popleft()
                self._conns[w].send((started, requests[started], allowance(budget_left, self.workers)))
                busy[w] = started
                started += 1
            if not busy:
                break
            for conn in wait([self._conns[w] for w in busy]):
                w = self._conns.index(conn)
                try:
                    kind, i, payload = conn.recv()
                except (EOFError, OSError) as exc:
                    p = self._procs[w]
                    p.join(1.0)
                    self.close()
                    raise WorkerError(f"worker {p.pid} died (exit code {p.exitcode}) while "
                                      f"evaluating request {busy[w]}") from exc
                del busy[w]
                idle.append(w)
                if kind == "ok":
                    results[i] = payload
                elif error is None or i < error[0]:
                    error = (i, payload)
            limit = started if error is None else error[0]
            while emitted < limit and results[emitted] is not None:
                if on_record is not None:
                    on_record(emitted, results[emitted])
                emitted += 1
        if error is not None:
            raise error[1]
        return results[:started]

    def close(self) -> None:
        """Stop the workers (politely, then by terminate) and reap them."""
        for c in self._conns:
            try:
                c.send(None)
            except (OSError, ValueError):
                pass
        for p in self._procs:
            p.join(5.0)
            if p.is_alive():
                p.terminate()
                p.join(5.0)
        for c in self._conns:
            c.close()
        self._conns, self._procs = [], []

    def __del__(self) -> None:  # pragma: no cover - best effort
        try:
            self.close()
        except Exception:
            pass


def make_executor(evaluator: "Evaluator", workers: int = 1) -> Executor:
    """SerialExecutor for workers <= 1, else a ProcessExecutor on the evaluator's task."""
    return SerialExecutor(evaluator) if workers <= 1 else ProcessExecutor(evaluator.task, workers)
