"""Ctrl-C (SIGINT): a solve interrupted inside IPOPT raises instead of being recorded as a
failure (CasADi swallows the KeyboardInterrupt, `codesign.inner.interrupt` does not let it), and
`codesign run` stops within seconds with exit 130, its journal whole and its lock released,
and resumes with the same command."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from codesign.aero import aerodynamics as aero
from codesign import geometry
from codesign.inner import interrupt
from codesign.bench import runner
from codesign.inner.ocp import GliderOCP
from codesign.task import load_task

from conftest import write_short_task_file
from test_cli import CODESIGN


@pytest.fixture(autouse=True)
def _fresh_flag():
    interrupt.clear()
    yield
    interrupt.clear()


# under `make test-slow` (issue #25 kept the default suite under 5 minutes): a full-mesh solve (26 s); Ctrl-C in a C call, a run and a bench stay in the default suite
@pytest.mark.slow
def test_sigint_inside_ipopt_raises_instead_of_failing_the_solve():
    """SIGINT 0.3 s into a cold solve of the full perching mesh (about 1.5 CPU s): the solve
    raises Interrupted well before it would have finished, and the flag says why."""
    task = load_task("perching")
    assert interrupt.install()
    ocp = GliderOCP(task)
    ocp.prepare(warm=False)
    W = np.asarray(aero.task_maps(geometry.NACA4412, task)[0])
    x0 = np.array(task.ocp.initial_states[1])
    full = ocp.solve(W, x0, warm=False)
    assert full.success and full.iterations > 20  # the solve being interrupted is a long one
    timer = threading.Timer(0.3, lambda: os.kill(os.getpid(), signal.SIGINT))
    t0 = time.process_time()
    timer.start()
    with pytest.raises(interrupt.Interrupted):
        ocp.solve(W, x0, warm=False)
    assert interrupt.requested() and time.process_time() - t0 < 0.8 * full.cpu_s + 0.3


def test_second_sigint_while_stopping_does_not_raise_again():
    assert interrupt.install()
    with pytest.raises(interrupt.Interrupted):
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(1.0)  # the handler runs here
    os.kill(os.getpid(), signal.SIGINT)  # already stopping: only the flag
    time.sleep(0.2)
    with pytest.raises(interrupt.Interrupted):
        interrupt.check()


def _rows(path: Path) -> list[dict]:
    return [json.loads(line) for line in path.read_text().splitlines()] if path.is_file() else []


@pytest.mark.slow  # end to end, tens of CPU s: `make test-slow` (README, "Tests")
def test_run_stops_on_sigint_with_exit_130_and_resumes(tmp_path):
    """SIGINT once a few evaluations are saved: exit 130 within 30 s, every journal line
    whole, the lock free, no result.json; the same command then finishes the run with the
    saved evaluations first."""
    task = write_short_task_file(tmp_path / "short.toml")
    out = tmp_path / "run"
    cmd = [*CODESIGN, "run", "--strategy", "cmaes", "--task", str(task), "--budget-cpu", "6", "--out", str(out)]
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 600
    while len(_rows(out / "evaluations.jsonl")) < 3 and p.poll() is None and time.time() < deadline:
        time.sleep(0.2)
    assert p.poll() is None, p.communicate()
    p.send_signal(signal.SIGINT)
    t0 = time.time()
    _, err = p.communicate(timeout=60)
    assert p.returncode == 130, err
    assert time.time() - t0 < 30, time.time() - t0
    assert "interrupted (Ctrl-C)" in err and "Traceback" not in err
    saved = _rows(out / "evaluations.jsonl")  # json.loads of every line: none torn
    assert len(saved) >= 3
    assert not runner.is_running(out) and not (out / "result.json").exists()
    again = subprocess.run(cmd, capture_output=True, text=True, timeout=900)
    assert again.returncode == 0, again.stderr
    assert "resuming after" in again.stderr
    final = _rows(out / "evaluations.jsonl")
    assert final[:len(saved)] == saved and (out / "result.json").is_file()


@pytest.mark.slow
def test_bench_stops_on_sigint_with_exit_130_and_resumes(tmp_path):
    """The quick bench, SIGINT once a cell has saved evaluations: exit 130 within 60 s (every
    cell's worker stops as on Ctrl-C), no cell locked, no pooled score written; the same
    command then completes the bench, each interrupted cell resumed from its journal."""
    out = tmp_path / "bench"
    cmd = [*CODESIGN, "bench", "--quick", "--tasks", "perching", "--strategies", "fixed", "cmaes",
           "--seeds", "1", "--jobs", "2", "--out", str(out)]
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    journals = lambda: list(out.glob("runs/*/*/seed*/evaluations.jsonl"))  # noqa: E731
    deadline = time.time() + 900
    while not any(len(_rows(j)) >= 2 for j in journals()) and p.poll() is None and time.time() < deadline:
        time.sleep(0.2)
    assert p.poll() is None, p.communicate()
    p.send_signal(signal.SIGINT)  # the parent only: it passes the request to its workers
    t0 = time.time()
    _, err = p.communicate(timeout=120)
    assert p.returncode == 130, err
    assert time.time() - t0 < 60 and "interrupted (Ctrl-C)" in err
    cells = [j.parent for j in journals()]
    assert cells and not any(runner.is_running(c) for c in cells)
    assert not list(out.glob("runs/*/*/seed*/score.json"))
    for j in journals():
        _rows(j)  # every line whole
    again = subprocess.run(cmd, capture_output=True, text=True, timeout=1800)
    assert again.returncode == 0, again.stderr
    assert all((c / "result.json").is_file() and (c / "score.json").is_file() for c in cells)


def test_a_sigint_inside_a_c_call_surfaces_as_interrupted():
    """A C extension that sees SIGINT's exception reports SystemError (what CasADi's wrappers did
    when Ctrl-C came while a cold guess was being built); `surfaced` turns it into Interrupted,
    and leaves a SystemError without a request alone."""
    with pytest.raises(SystemError):
        with interrupt.surfaced():
            raise SystemError("not ours")
    interrupt._requested.set()
    with pytest.raises(interrupt.Interrupted) as info:
        with interrupt.surfaced():
            raise SystemError("<function DM.__array__> returned a result with an exception set")
    assert isinstance(info.value.__cause__, SystemError)
