"""The runner: owns the clock and the budget, records every evaluation, re-scores the best.

CPU time is this process's (all threads, `time.process_time`) plus its child processes'
(live ones through psutil, finished ones through `resource.getrusage`). The budget is
checked before each request; a request that starts inside the budget runs to completion,
and each IPOPT solve is capped by the task's `max_cpu_time`, so the overshoot is bounded
and recorded. Rows are appended to `trace.csv` (and flushed) as they are produced.
"""

from __future__ import annotations

import csv
import json
import platform
import resource
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import psutil

from . import __version__, geometry
from . import strategies as strat
from .evaluator import EvaluationRecord, Evaluator

TRACE_COLUMNS = ["strategy", "task", "seed", "eval", "cpu_s", "phi", "best_phi", "feasible", "ok",
                 "status", "error", "max_violation", "n_converged", "eval_cpu_s", "mode", "design"]


class CpuClock:
    """CPU seconds used since construction by this process and its children."""

    def __init__(self) -> None:
        self._t0 = self._now()

    @staticmethod
    def _now() -> float:
        own = time.process_time()
        dead = resource.getrusage(resource.RUSAGE_CHILDREN)
        live = 0.0
        for child in psutil.Process().children(recursive=True):
            try:
                t = child.cpu_times()
                live += t.user + t.system
            except psutil.Error:
                pass
        return own + dead.ru_utime + dead.ru_stime + live

    def elapsed(self) -> float:
        return self._now() - self._t0


def machine_info() -> dict[str, Any]:
    """Where a result was produced: kept with every result."""
    try:
        import casadi
        import jax
        versions = {"casadi": casadi.__version__, "jax": jax.__version__}
    except Exception:  # pragma: no cover - both are dependencies
        versions = {}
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
                "feasible": None if f is None else f.feasible,
                "final_cpu_s": round(self.final_cpu_s, 3)}


def run(strategy: str, task: str, budget_cpu_s: float, seed: int, out: str | Path,
        evaluator: Evaluator | None = None, workers: int = 1, **options: Any) -> RunResult:
    """Run one strategy on one task under a CPU budget; write trace, best design and result.

    `workers` > 1 evaluates batches of more than one request in that many worker processes
    (`codesign.executor.ProcessExecutor`, started before the clock, like the Evaluator);
    batches of one request, and every batch when workers == 1, are evaluated in this process."""
    from .executor import ProcessExecutor, SerialExecutor

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    ev = evaluator if evaluator is not None and evaluator.task.name == task else Evaluator(task)
    s = strat.create(strategy, ev.task, seed=seed, **options)
    serial = SerialExecutor(ev)
    pool = ProcessExecutor(ev.task, workers) if workers > 1 else None
    clock = CpuClock()
    n, best_phi, reason, logged = 0, np.inf, "finished", 0
    (out / "strategy_log.jsonl").unlink(missing_ok=True)
    try:
        with open(out / "trace.csv", "w", newline="") as fh:
            writer = csv.DictWriter(fh, TRACE_COLUMNS)
            writer.writeheader()

            def emit(i: int, rec: EvaluationRecord) -> None:
                # one row per evaluation, in request order, as soon as it is done
                nonlocal n, best_phi
                n += 1
                if rec.ok and rec.feasible:
                    best_phi = min(best_phi, rec.cost)
                writer.writerow(_row(strategy, ev.task.name, seed, n, clock.elapsed(), rec, best_phi))
                fh.flush()

            while True:
                if clock.elapsed() >= budget_cpu_s:
                    reason = "budget"
                    break
                requests = s.ask()
                if not requests:
                    break
                # the budget is checked before each request is started; started ones finish
                ex = pool if pool is not None and len(requests) > 1 else serial
                records = ex.map(requests, should_stop=lambda: clock.elapsed() >= budget_cpu_s,
                                 on_record=emit)
                if len(records) < len(requests):
                    reason = "budget"
                s.tell(requests[: len(records)], records)
                logged = _append_strategy_log(out / "strategy_log.jsonl", s, logged, clock.elapsed())
                if reason == "budget":
                    break
        used = clock.elapsed()
    finally:
        if pool is not None:
            pool.close()
    best = s.best()
    final, final_cpu = None, 0.0
    if best is not None:
        t0 = time.process_time()
        final = ev.evaluate(best)  # the runner's own cold evaluation, the same for everyone
        final_cpu = time.process_time() - t0
        geometry.save_design(out / "best_design.json", best, task=ev.task.name, strategy=strategy,
                             seed=seed, phi=final.cost if final.ok else None)
    result = RunResult(strategy, ev.task.name, seed, budget_cpu_s, used, n, reason, final, final_cpu, out)
    payload = {**result.summary(), "machine": machine_info(), "task_fingerprint": ev.task.fingerprint(),
               "compile_cpu_s": ev.compile_cpu_s, "workers": workers,
               "final_record": None if final is None else final.to_dict(trajectories=True)}
    (out / "result.json").write_text(json.dumps(payload, indent=1))
    return result


def _append_strategy_log(path: Path, s: strat.Strategy, logged: int, cpu_s: float) -> int:
    """Append the strategy's new per-iteration entries (its `trace_info` list, if it keeps one:
    e.g. the nested method's Lagrangian, multipliers and step size) as JSON lines."""
    info = getattr(s, "trace_info", None)
    if not info or len(info) <= logged:
        return logged
    with open(path, "a") as fh:
        for entry in info[logged:]:
            fh.write(json.dumps({"cpu_s": round(cpu_s, 4), **entry}) + "\n")
    return len(info)


def _row(strategy: str, task: str, seed: int, n: int, cpu: float, rec: EvaluationRecord,
         best_phi: float) -> dict[str, Any]:
    return {"strategy": strategy, "task": task, "seed": seed, "eval": n, "cpu_s": f"{cpu:.4f}",
            "phi": "" if not rec.ok else f"{rec.cost:.10g}",
            "best_phi": "" if not np.isfinite(best_phi) else f"{best_phi:.10g}",
            "feasible": int(rec.feasible), "ok": int(rec.ok), "status": status_of(rec),
            "error": rec.error or ";".join(s.status for s in rec.states if not s.converged),
            "max_violation": f"{rec.constraints.get('max_violation', float('nan')):.6g}",
            "n_converged": sum(rec.converged), "eval_cpu_s": f"{rec.cpu_s:.4f}", "mode": rec.mode,
            "design": json.dumps([round(v, 10) for v in rec.design])}
