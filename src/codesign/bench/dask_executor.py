"""DaskExecutor: evaluate a batch of requests on an existing Dask cluster; `map_tasks`: the
bench's runs, pooled scores and validations as tasks of one (issue #38, at the end).

    with DaskExecutor(task, "tcp://127.0.0.1:8786") as ex:
        records = ex.map(requests, should_stop=None, on_record=None)

`map` keeps the contract of `codesign.bench.executor` exactly: the first request of a batch always
runs; before each further request is *submitted*, `should_stop()` is asked (and `budget_left()`,
whose 1 / workers share is the request's CPU allowance); at most `workers`
requests are in flight at once; the records returned are those of the started prefix, in
request order; `on_record(i, record)` is called in request order as soon as record i and every
record before it are done; an exception raised in a remote evaluation (the earliest failing
request's) is re-raised in the caller once the requests in flight have finished.

Cluster. The executor connects a `distributed.Client` to a running scheduler and never
starts, scales or closes the cluster (`close()` closes the client only). Each worker process
keeps one Evaluator per task (module dict keyed by `task.fingerprint()`), built by the
constructor on every worker present, so that setup stays out of a budget clock started
afterwards (`info`: per worker address, host, pid, nthreads, setup_cpu_s, compile_cpu_s,
reused, env = WORKER_ENV's variables in the worker's start-up environment). A worker that joins
later builds its Evaluator on its first request, and that CPU counts (`remote_cpu_s`). Requests
submitted while no worker is connected wait for one (there is no evaluation timeout).

Workers must be single-threaded numerically, as ProcessExecutor's are: start them with
`codesign.bench.executor.worker_env()` in their environment (OMP/OpenBLAS/MKL = 1 thread, XLA
single-threaded) and one thread each, e.g.

    env $(python -c "from codesign.bench.executor import worker_env as w; \
print(' '.join(f'{k}={v}' for k, v in w().items()))") dask worker ADDRESS --nthreads 1 --nworkers 2

Importing `codesign` sets these variables only where unset, which is effective only if numpy
(for OpenBLAS) and jax were not imported before; a dask worker imports numpy at start-up, so
its environment must already hold them (the constructor warns if a worker's does not; a
nanny sets OMP/MKL/OpenBLAS but not the rest). A worker with more than one thread holds one
Evaluator per process and runs its evaluations one at a time (warned too).

CPU accounting, in CPU seconds. `remote_cpu_s` is the sum, over this executor's finished
evaluations (successful or raising), of `time.process_time()` deltas measured in the worker
around the evaluation (plus a lazy Evaluator build). It excludes: (de)serialisation of requests
and records on the worker, imports triggered by unpickling the first task in a fresh worker,
the worker's and nanny's idle/communication CPU outside an evaluation, and evaluations lost
with a dying worker or cancelled while running. It includes the worker process's other threads
during the evaluation (event loop, heartbeats; small). A cold-cache hit costs ~0 s here while
its record's `cpu_s` is that of the original evaluation. The client side (pickling requests,
the client's event-loop thread) runs in the caller's process, so it is in the caller's own CPU
time. Count the caller's own CPU plus `remote_cpu_s`, not the caller's children: the workers of
a LocalCluster started in the caller's process are its children and would count twice.
"""

from __future__ import annotations

import asyncio
import os
import pickle
import socket
import threading
import time
import traceback
import warnings
from typing import TYPE_CHECKING, Any, Callable, Sequence

from .executor import WORKER_ENV, BudgetLeft, Executor, OnRecord, ShouldStop, WorkerError, _evaluate, allowance

if TYPE_CHECKING:
    from ..evaluator import EvaluationRecord, Evaluator
    from ..strategies import Request
    from ..task import Task

__all__ = ["DaskExecutor", "map_tasks"]

# ------------------------------------------------------------------------- worker side
#: Evaluators of this (worker) process, by task fingerprint, and one lock per Evaluator.
_EVALUATORS: dict[str, "Evaluator"] = {}
_EVAL_LOCKS: dict[str, threading.Lock] = {}
_BUILD_LOCK = threading.Lock()


def _get_evaluator(task: "Task", fp: str) -> tuple["Evaluator", threading.Lock, float, bool]:
    """(evaluator, its lock, CPU s spent building it here, built now?) for `task` in this process."""
    with _BUILD_LOCK:
        ev = _EVALUATORS.get(fp)
        if ev is not None:
            return ev, _EVAL_LOCKS[fp], 0.0, False
        t0 = time.process_time()
        from ..evaluator import Evaluator
        ev = Evaluator(task)
        _EVALUATORS[fp] = ev
        _EVAL_LOCKS[fp] = threading.Lock()
        return ev, _EVAL_LOCKS[fp], time.process_time() - t0, True


def _worker_address() -> str | None:
    try:
        from distributed import get_worker
        return get_worker().address
    except Exception:  # pragma: no cover - not inside a worker
        return None


def _start_env() -> dict[str, str | None]:
    """WORKER_ENV's variables as this process was started with them (Linux: /proc), which is
    what numpy's BLAS saw; os.environ if that cannot be read (codesign may have set them)."""
    try:
        import psutil
        env = psutil.Process().environ()
    except Exception:  # pragma: no cover - platform without it
        env = dict(os.environ)
    return {k: env.get(k) for k in WORKER_ENV}


def _env_problems(env: dict[str, str | None]) -> list[str]:
    want = WORKER_ENV
    bad = [k for k in want if k != "XLA_FLAGS" and env.get(k) != want[k]]
    if want["XLA_FLAGS"] not in (env.get("XLA_FLAGS") or ""):
        bad.append("XLA_FLAGS")
    return bad


def _setup(task: "Task", fp: str) -> dict[str, Any]:
    """Build (or reuse) this worker process's Evaluator for `task`, its record cache
    emptied (each DaskExecutor is one run: no run gets an earlier run's cold evaluations
    for free); report how it went."""
    ev, lock, cpu, built = _get_evaluator(task, fp)
    with lock:
        ev.clear_cache()
    try:
        from distributed import get_worker
        nthreads = int(get_worker().state.nthreads)
    except Exception:  # pragma: no cover
        nthreads = 1
    return {"address": _worker_address(), "host": socket.gethostname(), "pid": os.getpid(),
            "nthreads": nthreads, "setup_cpu_s": cpu, "compile_cpu_s": ev.compile_cpu_s,
            "reused": not built, "cache_cleared": True, "env": _start_env()}


def _remote_evaluate(task: "Task", fp: str, req: "Request", max_cpu_s: float | None = None) -> tuple[str, Any, float]:
    """("ok", record, cpu_s) or ("exc", exception, cpu_s); cpu_s is this process's CPU time
    for the evaluation (and a lazy Evaluator build), measured under the Evaluator's lock;
    `max_cpu_s` is the evaluation's CPU allowance (`Evaluator.evaluate`)."""
    cpu = 0.0
    try:
        ev, lock, cpu, _ = _get_evaluator(task, fp)
        with lock:
            t0 = time.process_time()
            try:
                rec = _evaluate(ev, req, max_cpu_s)
            finally:
                cpu += time.process_time() - t0
        return "ok", rec, cpu
    except Exception as exc:
        note = f"remote traceback (dask worker {_worker_address()}, pid {os.getpid()}):\n" \
               + traceback.format_exc()
        try:
            exc.add_note(note)
            pickle.dumps(exc)
        except Exception:
            exc = RuntimeError(f"{exc!r}\n{note}")
        return "exc", exc, cpu


# ------------------------------------------------------------------------- client side
class DaskExecutor(Executor):
    """Evaluate requests for `task` on the Dask cluster whose scheduler is at `scheduler`
    (e.g. "tcp://10.0.0.5:8786"); see the module docstring for the contract.

    The constructor connects (`connect_timeout_s`, else ConnectionError naming the address),
    waits up to `start_timeout_s` for at least one worker and for every present worker's
    Evaluator (else WorkerError). `workers` is the cluster's total worker threads (>= 1),
    refreshed at the start of each `map`. `remote_cpu_s` is the workers' CPU seconds spent on
    this executor's evaluations so far."""

    remote = True

    def __init__(self, task: "Task", scheduler: str, start_timeout_s: float = 600.0,
                 connect_timeout_s: float = 10.0):
        from distributed import Client, as_completed

        self.task = task
        self.scheduler = scheduler
        self.info: list[dict[str, Any]] = []
        self._fp = task.fingerprint()
        self._remote_cpu_s = 0.0
        try:
            self.client = Client(scheduler, timeout=connect_timeout_s, set_as_default=False)
        except OSError as exc:
            raise ConnectionError(f"cannot connect to the dask scheduler at {scheduler!r} "
                                  f"within {connect_timeout_s:g} s: {exc}") from exc
        try:
            try:
                self.client.wait_for_workers(1, timeout=start_timeout_s)
            except TimeoutError as exc:
                raise WorkerError(f"no dask worker joined the scheduler at {scheduler!r} "
                                  f"within {start_timeout_s:g} s") from exc
            nthreads = self.client.nthreads()
            futs = {addr: self.client.submit(_setup, task, self._fp, workers=[addr],
                                             allow_other_workers=False, pure=False)
                    for addr in nthreads}
            try:
                for _ in as_completed(list(futs.values()), loop=self.client.loop,
                                      timeout=start_timeout_s):
                    pass
            except TimeoutError:
                late = [a for a, f in futs.items() if not f.done()]
                raise WorkerError(f"dask worker(s) {late} did not build an Evaluator within "
                                  f"{start_timeout_s:g} s")
            for addr, f in futs.items():
                try:
                    self.info.append(f.result())
                except Exception as exc:
                    raise WorkerError(f"dask worker {addr} failed to build an Evaluator: "
                                      f"{exc!r}") from exc
            multi = [i["address"] for i in self.info if i["nthreads"] > 1]
            if multi:
                warnings.warn(f"dask worker(s) {multi} have more than one thread: each "
                              "process evaluates one request at a time; start workers with "
                              "--nthreads 1", RuntimeWarning, stacklevel=2)
            unset = {i["address"]: _env_problems(i["env"]) for i in self.info}
            unset = {a: v for a, v in unset.items() if v}
            if unset:
                warnings.warn(f"dask worker(s) not started with codesign.bench.executor.worker_env() "
                              f"(variables not as required: {unset}); numerical libraries may "
                              "use several threads", RuntimeWarning, stacklevel=2)
            self.workers = max(1, sum(nthreads.values()))
        except BaseException:
            self.close()
            raise

    # ---------------------------------------------------------------- accounting
    @property
    def remote_cpu_s(self) -> float:
        """CPU seconds the workers spent on this executor's evaluations so far."""
        return self._remote_cpu_s

    @property
    def setup_cpu_s(self) -> float:
        """CPU seconds the workers spent building Evaluators in the constructor."""
        return float(sum(i["setup_cpu_s"] for i in self.info))

    @property
    def pids(self) -> list[int]:
        """Worker process ids seen by the constructor (they may be on other hosts)."""
        return [i["pid"] for i in self.info]

    # ---------------------------------------------------------------------- map
    def map(self, requests: Sequence["Request"], should_stop: ShouldStop = None,
            on_record: OnRecord = None, budget_left: BudgetLeft = None) -> list["EvaluationRecord"]:
        from distributed import as_completed

        if self.client is None:
            raise WorkerError("the executor is closed")
        n = len(requests)
        if n == 0:
            return []
        self.workers = max(1, sum(self.client.nthreads().values()))
        results: list[Any] = [None] * n
        done_flags = [False] * n
        pending: dict[Any, int] = {}              # future -> request index
        finished = as_completed(loop=self.client.loop)
        started, emitted = 0, 0
        stop, error = False, None
        try:
            while True:
                while len(pending) < self.workers and started < n and not stop and error is None:
                    if started and should_stop is not None and should_stop():
                        stop = True
                        break
                    fut = self.client.submit(_remote_evaluate, self.task, self._fp, requests[started],
                                             allowance(budget_left, self.workers), pure=False)
                    pending[fut] = started
                    finished.add(fut)
                    started += 1
                if not pending:
                    break
                fut = next(finished)
                i = pending.pop(fut)
                try:
                    kind, payload, cpu = fut.result()
                except (Exception, asyncio.CancelledError) as exc:   # lost worker, cancelled
                    kind, payload, cpu = "exc", exc, 0.0
                self._remote_cpu_s += cpu
                if kind == "ok":
                    results[i] = payload
                    done_flags[i] = True
                elif error is None or i < error[0]:
                    error = (i, payload)
                limit = started if error is None else error[0]
                while emitted < limit and done_flags[emitted]:
                    if on_record is not None:
                        on_record(emitted, results[emitted])
                    emitted += 1
        except BaseException:
            if pending and self.client is not None:
                try:
                    self.client.cancel(list(pending))
                except Exception:
                    pass
            raise
        if error is not None:
            raise error[1]
        return results[:started]

    def close(self) -> None:
        """Close the client (the cluster and its workers' Evaluators stay)."""
        client, self.client = getattr(self, "client", None), None
        if client is not None:
            client.close()


# ------------------------------------------------------------------------- the bench's tasks
def map_tasks(fn: Callable[..., dict[str, Any]], todo: Sequence[tuple[Any, ...]], scheduler: str | None,
              log: Callable[[str], None] | None = None, line: Callable[[dict[str, Any]], str] | None = None,
              failed: Callable[[tuple[Any, ...], BaseException], dict[str, Any]] | None = None,
              progress: Callable[[int, int], str | None] | None = None, progress_s: float = 30.0,
              connect_timeout_s: float = 10.0) -> list[dict[str, Any]]:
    """fn(*args) for every args tuple of `todo` as one task each on the Dask cluster at
    `scheduler` (the bench's cells, pooled scores and validations: `bench`, `rescore`,
    `validation`), the results in `todo`'s order; each is logged as `line(result)` as it
    arrives, and `progress(done, total)`'s line every `progress_s` s of waiting. `fn` records
    its own failures in its result; a task lost with its worker (or raising anyway) becomes
    `failed(args, exc)` (default: {"cell": args[0], "error": ...}). The workers write their
    files themselves: the cluster must share this filesystem (a LocalCluster, or workers on a
    shared disk). On Ctrl-C the tasks are cancelled and KeyboardInterrupt raised; every task
    finished by then has written its files, so the same command resumes."""
    from distributed import Client

    if not scheduler:
        raise ValueError("the dask executor needs a scheduler address (--scheduler ADDRESS)")
    try:
        client = Client(scheduler, timeout=connect_timeout_s, set_as_default=False)
    except OSError as exc:
        raise ConnectionError(f"cannot connect to the dask scheduler at {scheduler!r} "
                              f"within {connect_timeout_s:g} s: {exc}") from exc
    failed = failed or (lambda args, exc: {"cell": str(args[0]), "error": f"{type(exc).__name__}: {exc}"})
    futures = [client.submit(fn, *args, pure=False) for args in todo]
    results: list[dict[str, Any] | None] = [None] * len(todo)
    pending = dict(enumerate(futures))
    try:
        last = time.time()
        while pending:
            done = [i for i, f in pending.items() if f.done()]
            for i in done:
                f = pending.pop(i)
                try:
                    results[i] = f.result()
                except Exception as exc:  # noqa: BLE001 - recorded, the other tasks go on
                    results[i] = failed(todo[i], exc)
                if log and line:
                    log(line(results[i]))
            if not done:
                time.sleep(0.2)
            if pending and progress and log and time.time() - last >= progress_s:
                msg = progress(len(todo) - len(pending), len(todo))
                if msg:
                    log(msg)
                last = time.time()
    except KeyboardInterrupt:
        client.cancel(list(pending.values()))
        raise
    finally:
        client.close()
    return [r for r in results if r is not None]


def check_scheduler(scheduler: str, connect_timeout_s: float = 10.0) -> None:
    """Refuse an unreachable scheduler before any work: ConnectionError naming the address."""
    from distributed import Client

    try:
        Client(scheduler, timeout=connect_timeout_s, set_as_default=False).close()
    except OSError as exc:
        raise ConnectionError(f"cannot connect to the dask scheduler at {scheduler!r} "
                              f"within {connect_timeout_s:g} s: {exc}") from exc
