"""CPU time of one upper iteration, the paper's own code against ours, side by side (issue #11).

    .venv/bin/python -P benchmarks/paper_speed.py --paper-code /tmp/aerocod \\
        --paper-python /tmp/aerocod/.venv/bin/python --iterations 3 --out DIR

The paper's code (cvlab-epfl/AEROCOD, a checkout with its own venv, outside this repository)
runs as a child process under its own python (this file again, with --child): its `Runner`'s
blocks, built from its conf/test.yaml set to the paper's 2D perching (`paper_config`), driven
for --iterations upper iterations exactly as `Runner.run` drives them (forward then backward
through every block). The child times each iteration itself: CPU of its own process
(time.process_time, every thread) plus CPU of its reaped children (resource.getrusage
(RUSAGE_CHILDREN): the multiprocessing pool that solves the OCPs, closed at the end of each
forward). It saves its last iteration's trajectories, its Chebyshev coefficients and its own
continuous dynamics (the CasADi function its RK4 steps call) for the accuracy check.

Then our nested strategy runs for the same number of upper iterations in this process, driven
by `benchmarks/iteration_profile.py`'s `nested_iterations` (time.process_time per iteration).

CPU s per upper iteration are the median and range over the warm iterations 1.. of each code
(iteration 0 starts cold in both and is reported apart). Equal accuracy is checked with one
measure: the one-interval local error of the last iteration's trajectories, |x(t_k+1; X_k) -
X_k+1| from an independent DOP853 integration (rtol = atol = 1e-10) of each code's own
dynamics under its own control (ours: `codesign.inner.verify`, quadratic control on each
Hermite-Simpson interval; the paper's: the RK4 step's control held constant, its dt), divided
per state component by max(1, max_t |x_i|). Writes DIR/speed.md and DIR/speed.json.

Options: --paper-workers N (its OCP pool size, default 1 so that one heavy process runs at a
time; 0 = its own min(CPUs, 4)); --paper-timeout S (wall s; the child writes its results after
every iteration, and a run stopped by the timeout is reported with the iterations it finished).
"""

from __future__ import annotations

import argparse
import copy
import json
import os
import platform
import resource
import shlex
import subprocess
import sys
import time
from pathlib import Path
from statistics import median
from typing import Any, Callable, Sequence

import numpy as np

#: Issue #11: one upper iteration at least this many times faster than the paper's code.
TARGET_RATIO = 20.0
#: The paper's perching states 1-4 (x, z, theta, phi, xdot, zdot, thetadot; tasks/perching.toml).
PAPER_PERCHING_STATES = [[-8.5, 1.0, 0.0, 0.0, 6.0, 3.0, 0.0], [-8.5, 0.0, 0.0, 0.0, 6.0, 3.0, 0.0],
                         [-10.0, 1.0, 0.0, 0.0, 6.0, 3.0, 0.0], [-10.0, 0.0, 0.0, 0.0, 6.0, 3.0, 0.0]]
PAPER_MASS = 0.065          # kg, paper's platform table
PAPER_R = 0.001             # control weight R, paper's table
PAPER_DT_GUESS = 0.01       # s, the paper code's own initial dt (its configs' 8th state entry)
RTOL = ATOL = 1e-10         # DOP853, as `codesign verify`
N_STATES = 7                # physical states; the paper code's 8th is its free dt
THREAD_ENV = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1",
              "WANDB_MODE": "disabled", "WANDB_SILENT": "true"}
Rhs = Callable[[np.ndarray, float], np.ndarray]


# ------------------------------------------------------------------ pure maths


def spread(values: Sequence[float]) -> dict[str, float]:
    """Median, min and max of a non-empty sequence."""
    return {"median": float(median(values)), "min": float(min(values)), "max": float(max(values))}


def warm(rows: Sequence[dict[str, Any]], key: str = "cpu") -> list[float]:
    """`key` of iterations 1.. (warm), or of iteration 0 when it is the only one."""
    return [float(r[key]) for r in (rows[1:] or rows)]


def state_scale(X: np.ndarray) -> np.ndarray:
    """Per-component scale max(1, max_t |x_i|) of node states X (n, N_STATES)."""
    return np.maximum(1.0, np.max(np.abs(X), axis=0))


def zoh_local_errors(rhs: Rhs, X: np.ndarray, U: np.ndarray, h: np.ndarray,
                     rtol: float = RTOL, atol: float = ATOL) -> np.ndarray:
    """Unscaled one-step gaps |x(t_k + h_k; X_k) - X_k+1|, shape (M, n), for node states X
    (M+1, n), controls U (M,) held constant over each step and step lengths h (M,), by DOP853."""
    from scipy.integrate import solve_ivp
    out = np.empty((len(h), X.shape[1]))
    for k, hk in enumerate(h):
        u = float(U[k])
        sol = solve_ivp(lambda t, y: rhs(y, u), (0.0, float(hk)), np.asarray(X[k], dtype=float),
                        method="DOP853", rtol=rtol, atol=atol)
        if not sol.success:
            raise RuntimeError(f"DOP853 failed on step {k}: {sol.message}")
        out[k] = np.abs(sol.y[:, -1] - X[k + 1])
    return out


def scaled_max(gaps: np.ndarray, X: np.ndarray) -> float:
    """max over steps and components of gaps / state_scale(X)."""
    return float(np.max(gaps / state_scale(X)))


def paper_breakdown(row: dict[str, Any]) -> dict[str, float]:
    """CPU s of one paper-code iteration by part: its pool's solves summed over states (the rest
    of the pool: problem builds, pickling), and its main process's blocks."""
    parts = {k: sum(p.get(k, 0.0) for p in row.get("solve_parts", [])) for k in ("diff_cpmp", "solve", "aux_sys")}
    parts["pool_rest"] = row["cpu_children"] - sum(parts.values())
    b = row.get("blocks", {})
    parts["neuralfoil"] = b.get("NeuralFoilSampling.forward", 0.0) + b.get("NeuralFoilSampling.backward", 0.0)
    parts["fit"] = b.get("ReducedModel.forward", 0.0) + b.get("ReducedModel.backward", 0.0)
    parts["idoc"] = b.get("OCP.backward", 0.0)
    parts["main_rest"] = row["cpu_self"] - parts["neuralfoil"] - parts["fit"] - parts["idoc"]
    return parts


def all_converged_estimate(rows: Sequence[dict[str, Any]]) -> dict[str, float]:
    """What one paper-code iteration would cost had every solve converged: its states times the
    mean CPU s of its converged solves (PMP derivatives + NLP + IPOPT + sensitivity blocks), plus
    the mean of the rest of an iteration (everything but the solves)."""
    cost = lambda p: p.get("diff_cpmp", 0.0) + p.get("solve", 0.0) + p.get("aux_sys", 0.0)
    ok = [cost(p) for r in rows for i, p in zip(r.get("ipopt", []), r.get("solve_parts", []))
          if i.get("status") == "Solve_Succeeded"]
    rest = [r["cpu"] - sum(cost(p) for p in r.get("solve_parts", [])) for r in rows]
    n = max((len(r["success"]) for r in rows), default=0)
    if not ok:
        return {"solves": 0.0, "solve_mean": float("nan"), "iteration": float("nan")}
    return {"solves": float(len(ok)), "solve_mean": float(np.mean(ok)),
            "iteration": n * float(np.mean(ok)) + float(np.mean(rest))}


def paper_config(base: dict[str, Any], checkpoint_dir: str) -> dict[str, Any]:
    """The paper code's conf/test.yaml (its 3D perching) set to the paper's 2D perching.

    2D: `neuralFoilSampling.use_3d_llt: false`, and `plane.wing` (its 3D planform) dropped, so its
    dynamics take their 2D fallback chord |l_w_f - l_w_i| = 0.01 m (with the planform kept the
    chord would be S_w / span = 0.12 m). Paper's table: `plane.dyn.mass` 0.065 kg,
    `ocp.stage_control_weight` R = 0.001, `ocp.initial_states_perching` the 4 states (its dt guess
    0.01 s appended). wandb off, no per-iteration plots after the first (`io.log_every`,
    `io.static_plot_every`). Everything else (envelope, 32 x 32 nodes, xxxlarge, degree 25, Q,
    its 111 RK4 steps and initial airfoil) is the file's / the code's own."""
    c = copy.deepcopy(base)
    c["evaluation"] = {"mode": "Perching"}
    c["neuralFoilSampling"]["use_3d_llt"] = False
    c.setdefault("ocp", {})["initial_states_perching"] = [list(s) + [PAPER_DT_GUESS] for s in PAPER_PERCHING_STATES]
    c["ocp"]["stage_control_weight"] = PAPER_R
    c["plane"].pop("wing", None)
    c["plane"]["dyn"]["mass"] = PAPER_MASS
    c["io"].update({"checkpoint_dir": checkpoint_dir, "log_every": 10**9, "static_plot_every": 10**9})
    c["io"]["wandb"] = {"enabled": False}
    return c


# ------------------------------------------------------------------ the child (the paper code's python)


def _children_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def instrument(pdp: Any, blocks: dict[str, Any]) -> dict[str, float]:
    """Timing-only wrappers (behaviour unchanged): per OCP solve (in the pool worker) the CPU s of
    COCsys.diffCPMP (its symbolic PMP derivatives), COCsys.ocSolver (NLP build + IPOPT) and
    COCsys.getAuxSys (the sensitivity blocks), IPOPT's iteration count and status, added to the
    solve's result dict; per block of the main process, its forward / backward CPU s (returned
    dict, accumulated)."""
    last: dict[str, Any] = {}
    real_nlpsol = pdp.nlpsol

    class Solver:
        def __init__(self, solver: Any):
            self.solver = solver

        def __call__(self, **kw: Any) -> Any:
            out = self.solver(**kw)
            st = self.solver.stats()
            last.update(iterations=int(st.get("iter_count", -1)), status=str(st.get("return_status")))
            return out

        def stats(self) -> Any:
            return self.solver.stats()

    pdp.nlpsol = lambda *args, **kw: Solver(real_nlpsol(*args, **kw))
    diff, solve, aux = pdp.COCsys.diffCPMP, pdp.COCsys.ocSolver, pdp.COCsys.getAuxSys

    def diff_cpmp(self: Any, *args: Any, **kw: Any) -> Any:
        t0 = time.process_time()
        out = diff(self, *args, **kw)
        self._cpu_diff = time.process_time() - t0
        return out

    def oc_solver(self: Any, *args: Any, **kw: Any) -> Any:
        t0 = time.process_time()
        res = solve(self, *args, **kw)
        res["cpu_parts"] = {"diff_cpmp": getattr(self, "_cpu_diff", 0.0), "solve": time.process_time() - t0}
        res["ipopt"] = dict(last)
        return res

    def get_aux_sys(self: Any, opt_sol: Any, *args: Any, **kw: Any) -> Any:
        t0 = time.process_time()
        try:
            return aux(self, opt_sol, *args, **kw)
        finally:
            opt_sol.setdefault("cpu_parts", {})["aux_sys"] = time.process_time() - t0

    pdp.COCsys.diffCPMP, pdp.COCsys.ocSolver, pdp.COCsys.getAuxSys = diff_cpmp, oc_solver, get_aux_sys
    spent: dict[str, float] = {}

    def timed(fn: Callable[[Any], Any], key: str) -> Callable[[Any], Any]:
        def run(data: Any) -> Any:
            t0 = time.process_time()
            try:
                return fn(data)
            finally:
                spent[key] = spent.get(key, 0.0) + time.process_time() - t0
        return run

    for name, b in blocks.items():
        b.forward, b.backward = timed(b.forward, f"{name}.forward"), timed(b.backward, f"{name}.backward")
    return spent


def child_main(a: argparse.Namespace) -> None:
    """Run the paper code's upper iterations in this (its) python; write child.json, last.npz, dynamics.casadi."""
    sys.path.insert(0, str(Path(a.paper_code).resolve()))
    import multiprocessing as mp

    import yaml
    from glider_optimization.config import Config
    from glider_optimization.logger import setup_logging
    from glider_optimization.runner import Runner
    from glider_optimization.utils import go_safe_pdp

    out = Path(a.out)
    base = yaml.safe_load((Path(a.paper_code) / "conf" / "test.yaml").read_text())
    raw = paper_config(base, str(out / "paper_run"))
    (out / "paper_config.yaml").write_text(yaml.safe_dump(raw, sort_keys=False))
    cfg = Config(**raw)
    setup_logging(cfg.io)
    if a.paper_workers:  # its OCP block opens a pool of min(mp.cpu_count(), 4) solver processes
        mp.cpu_count = lambda: a.paper_workers  # type: ignore[assignment]
    t0, k0 = time.process_time(), _children_cpu()
    runner = Runner(cfg)
    setup = {"cpu": time.process_time() - t0 + _children_cpu() - k0}
    ocp, weights = runner.blocks["OCP"], np.asarray(cfg.ocp.terminal_state_weight[:N_STATES])
    spent = instrument(go_safe_pdp, runner.blocks)
    rows = []
    for it in range(a.iterations):  # Runner.run's loop body
        spent.clear()
        t0, k0, w0 = time.process_time(), _children_cpu(), time.perf_counter()
        runner._forward_pass(it)
        trajs = list(ocp.last_trajs)  # this forward's solutions (the backward then moves the airfoil)
        runner._backward_pass(it)
        cpu_self, cpu_kids = time.process_time() - t0, _children_cpu() - k0
        ends = [np.asarray(t["state_traj_opt"])[-1, :N_STATES] for t in trajs]
        rows.append({"iteration": it, "cpu": cpu_self + cpu_kids, "cpu_self": cpu_self, "cpu_children": cpu_kids,
                     "wall": time.perf_counter() - w0, "success": [bool(t["success"]) for t in trajs],
                     "objective_mean": float(np.mean([float(t["cost"][0][0]) for t in trajs])),
                     "terminal_costs": [float(e @ (weights * e)) for e in ends],
                     "ipopt": [t.get("ipopt", {}) for t in trajs], "solve_parts": [t.get("cpu_parts", {}) for t in trajs],
                     "blocks": dict(spent)})
        print(f"paper code iteration {it}: {rows[-1]['cpu']:.1f} CPU s ({cpu_kids:.1f} in its solver pool), "
              f"success {rows[-1]['success']}", flush=True)
        save_child(out, cfg, ocp, trajs, {"setup": setup, "rows": rows, "workers": a.paper_workers})


def save_child(out: Path, cfg: Any, ocp: Any, trajs: list[dict[str, Any]], result: dict[str, Any]) -> None:
    """After each iteration (so a run cut short keeps its finished iterations): child.json, and the
    latest trajectories, Chebyshev coefficients and dynamics for the accuracy check."""
    from casadi import Function
    from glider_optimization.utils.glider_jinenv import GliderPerching
    env = GliderPerching(cfg, wing_reference_geometry=getattr(ocp, "_wing_reference_geometry", None))
    env.initDyn()  # what solve_worker builds: the RK4 step's f(X, U, P)
    Function("f", [env.X, env.U, env.dyn_auxvar], [env.f]).save(str(out / "dynamics.casadi"))
    np.savez(out / "last.npz", auxvar=np.asarray(ocp._auxvar_vector, dtype=float).ravel(),
             success=np.array([bool(t["success"]) for t in trajs]),
             **{f"X{i}": np.asarray(t["state_traj_opt"], dtype=float) for i, t in enumerate(trajs)},
             **{f"U{i}": np.asarray(t["control_traj_opt"], dtype=float).ravel() for i, t in enumerate(trajs)})
    (out / "child.json").write_text(json.dumps(result, indent=1))


# ------------------------------------------------------------------ the parent (ours)


def git_commit(path: Path) -> str:
    """HEAD of the git work tree at path, with '+ uncommitted changes' when it is dirty."""
    head = subprocess.run(["git", "-C", str(path), "rev-parse", "HEAD"], capture_output=True, text=True).stdout.strip()
    dirty = subprocess.run(["git", "-C", str(path), "status", "--porcelain", "--untracked-files=no"],
                           capture_output=True, text=True).stdout.strip()
    return (head or "unknown") + (" + uncommitted changes" if dirty else "")


def machine() -> str:
    """Platform, CPU model and count, memory."""
    model, mem = "unknown CPU", 0.0
    try:
        model = next(l.split(":", 1)[1].strip() for l in Path("/proc/cpuinfo").read_text().splitlines()
                     if l.startswith("model name"))
        mem = int(next(l.split()[1] for l in Path("/proc/meminfo").read_text().splitlines()
                       if l.startswith("MemTotal"))) / 2**20
    except (OSError, StopIteration):
        pass
    return f"{platform.platform()}, Python {platform.python_version()}, {model}, {os.cpu_count()} CPUs, {mem:.1f} GiB"


def run_paper(a: argparse.Namespace, out: Path) -> dict[str, Any]:
    """The child run; its rows, plus the whole child's CPU (RUSAGE_CHILDREN around it). Past
    --paper-timeout wall seconds its process group (it and its pool) is killed and the
    iterations it finished are kept."""
    import signal
    cmd = [a.paper_python, str(Path(__file__).resolve()), "--child", "--paper-code", a.paper_code,
           "--iterations", str(a.iterations), "--paper-workers", str(a.paper_workers), "--out", str(out)]
    (out / "child.json").unlink(missing_ok=True)
    k0, timed_out = _children_cpu(), False
    with open(out / "paper_child.log", "w") as log:
        proc = subprocess.Popen(cmd, env={**os.environ, **THREAD_ENV}, stdout=log, stderr=subprocess.STDOUT,
                                start_new_session=True)
        try:
            proc.wait(timeout=a.paper_timeout)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
            timed_out = True
    if not (out / "child.json").is_file() or (proc.returncode != 0 and not timed_out):
        raise SystemExit(f"the paper code's run failed ({proc.returncode}): see {out / 'paper_child.log'}")
    res = json.loads((out / "child.json").read_text())
    res["cpu_total"], res["timed_out"] = _children_cpu() - k0, timed_out
    return res


def paper_accuracy(out: Path) -> list[dict[str, Any]]:
    """Scaled local error of each of the paper code's last trajectories, under its own dynamics."""
    import casadi
    f = casadi.Function.load(str(out / "dynamics.casadi"))
    d = np.load(out / "last.npz")
    P = casadi.DM(d["auxvar"])
    x, u = casadi.SX.sym("x", f.size1_in(0)), casadi.SX.sym("u", f.size1_in(1))
    g = casadi.Function("g", [x, u], [f(x, u, P)])  # its surrogate coefficients fixed
    rhs: Rhs = lambda y, uk: np.asarray(g(y, uk)).ravel()
    res = []
    for i, ok in enumerate(d["success"]):
        X, U = d[f"X{i}"], d[f"U{i}"]
        gaps = zoh_local_errors(rhs, X, U, X[:-1, -1])[:, :N_STATES]  # its dt is the state's last entry
        res.append({"state": i, "success": bool(ok), "local_error": scaled_max(gaps, X[:, :N_STATES]),
                    "steps": len(U), "duration": float(X[:-1, -1].sum())})
    return res


class Recorder:
    """Wraps Evaluator.evaluate to keep the records that `nested_iterations` does not return."""

    def __init__(self, evaluate: Callable[..., Any]):
        self.evaluate, self.records = evaluate, []

    def __call__(self, *args: Any, **kwargs: Any) -> Any:
        rec = self.evaluate(*args, **kwargs)
        self.records.append(rec)
        return rec


def run_ours(iterations: int) -> dict[str, Any]:
    """Our nested strategy on perching for `iterations` upper iterations, and its last local errors."""
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from iteration_profile import nested_iterations

    from codesign.evaluator import Evaluator
    from codesign.task import load_task
    from codesign.inner.verify import Verifier

    t0 = time.process_time()
    ev = Evaluator(load_task("perching"))
    setup = time.process_time() - t0 + ev.prepare_gradient()
    rec = Recorder(ev.evaluate)
    ev.evaluate = rec  # type: ignore[method-assign]
    k0 = _children_cpu()
    rows = nested_iterations(ev, iterations)
    kids = _children_cpu() - k0
    last = rec.records[-1]
    report = Verifier(ev.task, ev.ocp).audit(last.design, last.W, last.solutions, refine=False)
    o = ev.task.ocp
    return {"setup": setup, "rows": [{**r, "cpu": r["total"]} for r in rows], "children_cpu": kids,
            "mesh": f"Hermite-Simpson, {o.horizon} x {o.segments} = {o.horizon * o.segments} intervals, one free duration",
            "accuracy": [{"state": s.index, "success": s.status in ("Solve_Succeeded", "Solved_To_Acceptable_Level"),
                          "status": s.status, "local_error": s.local_error_max} for s in report.states]}


def capped_note(rows: Sequence[dict[str, Any]], ours_median: float) -> str:
    """How much of the paper code's time went to solves that did not converge, and the ratio had all converged."""
    est = all_converged_estimate(rows)
    solves = [i for r in rows for i in r.get("ipopt", [])]
    failed = sum(1 for i in solves if i.get("status") != "Solve_Succeeded")
    return (f"{failed} of the paper code's {len(solves)} solves did not converge (IPOPT status other than "
            f"Solve_Succeeded, e.g. its 1000-iteration cap) and dominate its time. Had every solve converged, "
            f"an iteration would cost about {est['iteration']:.1f} CPU s (4 x {est['solve_mean']:.1f} s, the mean of "
            f"its {est['solves']:.0f} converged solves, + the rest), a ratio of {est['iteration'] / ours_median:.1f}x "
            f"({'met' if est['iteration'] / ours_median >= TARGET_RATIO else 'not met'} on that basis).")


def iteration_row(i: int, paper: list[dict[str, Any]], ours: list[dict[str, Any]]) -> str:
    """One line of the per-iteration table ('-' where a code has no iteration i)."""
    p = (f"{paper[i]['cpu']:.2f} | {paper[i]['cpu_self']:.2f} | {paper[i]['cpu_children']:.2f} | {paper[i]['wall']:.1f} | "
         f"{sum(paper[i]['success'])}/{len(paper[i]['success'])} | {np.mean(paper[i]['terminal_costs']):.3f}"
         if i < len(paper) else " | ".join("-" * 6))
    o = f"{ours[i]['cpu']:.2f} | {ours[i]['phi']:.3f}" if i < len(ours) else "- | -"
    return f"| {i} | {p} | {o} |"


def report(a: argparse.Namespace, command: str, paper: dict[str, Any], ours: dict[str, Any],
           paper_acc: list[dict[str, Any]]) -> list[str]:
    """The lines of speed.md."""
    p, o = spread(warm(paper["rows"])), spread(warm(ours["rows"]))
    partial = len(paper["rows"]) < 2  # no warm paper iteration: compare the cold iterations 0
    ratio = paper["rows"][0]["cpu"] / ours["rows"][0]["cpu"] if partial else p["median"] / o["median"]
    le_p = max(r["local_error"] for r in paper_acc if r["success"]) if any(r["success"] for r in paper_acc) else float("nan")
    le_o = max(r["local_error"] for r in ours["accuracy"] if r["local_error"] is not None)
    n_warm = len(warm(paper["rows"]))
    which = (f"{n_warm} warm iteration(s) (1..{len(paper['rows']) - 1})" if len(paper["rows"]) > 1
             else "iteration 0 only (cold: the paper code's run was stopped before iteration 1 ended)")
    cut = (f" (stopped by --paper-timeout after {len(paper['rows'])} of {a.iterations} iterations)"
           if paper.get("timed_out") else "")
    fmt = lambda s: f"{s['median']:.2f} ({s['min']:.2f}-{s['max']:.2f})"
    workers = f"{a.paper_workers} pool worker(s)" if a.paper_workers else "its default pool of min(CPUs, 4) workers"
    return [
        "# One upper iteration: the paper's code against ours (issue #11)", "",
        f"`{command}`, {time.strftime('%Y-%m-%d %H:%M %Z')}", "",
        f"- machine: {machine()}",
        f"- paper code: cvlab-epfl/AEROCOD at {git_commit(Path(a.paper_code))} ({a.paper_code}, its own venv "
        f"{a.paper_python}), 2D perching at the paper's settings (`paper_config`; effective config "
        f"`paper_config.yaml`): RK4, 111 steps of one free dt, {workers}",
        f"- ours: codesign-bench at {git_commit(Path(__file__).resolve().parent.parent)}, nested strategy on "
        f"tasks/perching.toml ({ours['mesh']})",
        "- CPU: the paper code's child times each iteration as time.process_time() of its process plus "
        "getrusage(RUSAGE_CHILDREN) of its reaped OCP pool; ours is time.process_time() of this process "
        f"(CPU of our own child processes over our iterations: {ours['children_cpu']:.2f} s, not counted)", "",
        f"- load average (1, 5, 15 min) at the end: {', '.join(f'{x:.1f}' for x in os.getloadavg())}: the machine "
        "is shared, so wall seconds are not comparable; CPU seconds are", "",
        f"CPU s per upper iteration, median (range); paper: {which}{cut}; ours: "
        f"{len(warm(ours['rows']))} warm iteration(s):", "",
        "| code | warm iteration | iteration 0 (cold) | one-off setup | local error (max over converged states) |",
        "| --- | ---: | ---: | ---: | ---: |",
        f"| paper (AEROCOD) | {fmt(p)} | {paper['rows'][0]['cpu']:.2f} | {paper['setup']['cpu']:.2f} | {le_p:.2e} |",
        f"| ours | {fmt(o)} | {ours['rows'][0]['cpu']:.2f} | {ours['setup']:.2f} | {le_o:.2e} |", "",
        f"**Ratio (paper / ours, {'iteration 0, cold against cold' if partial else 'warm medians'}): {ratio:.1f}x.** Target of issue #11: >= {TARGET_RATIO:.0f}x faster per "
        f"upper iteration: **{'met' if ratio >= TARGET_RATIO else 'not met'}**.", "",
        f"Caveat: {capped_note(paper['rows'], o['median'])}", "",
        f"Accuracy: the local error is the largest one-interval gap between each code's solved next state and "
        f"DOP853 (rtol = atol = {RTOL:g}) of its own dynamics from its own state and control, over the last "
        f"iteration's 4 trajectories, divided per state component by max(1, max_t |x_i|). The paper code's control "
        f"is held constant over each RK4 step (as its RK4 holds it) and its dynamics are its own CasADi f(X, U, P) "
        f"with its last Chebyshev fit P; ours are `codesign verify`'s (quadratic control on each interval).", "",
        "| state | paper: converged | paper: local error | paper: duration s | ours: status | ours: local error |",
        "| ---: | --- | ---: | ---: | --- | ---: |",
        *[f"| {pa['state'] + 1} | {pa['success']} | {pa['local_error']:.2e} | {pa['duration']:.3f} | {oa['status']} | "
          f"{oa['local_error'] if oa['local_error'] is None else format(oa['local_error'], '.2e')} |"
          for pa, oa in zip(paper_acc, ours["accuracy"])], "",
        "Per iteration (CPU s):", "",
        "| iteration | paper total | paper: own process | paper: solver pool | paper wall s | paper converged | "
        "paper mean terminal cost | ours total | ours Phi |",
        "| ---: | ---: | ---: | ---: | ---: | --- | ---: | ---: | ---: |",
        *[iteration_row(i, paper["rows"], ours["rows"]) for i in range(max(len(paper["rows"]), len(ours["rows"])))], "",
        "Where the paper code's CPU s go: its OCP pool (per solve, summed over the 4 states: COCsys.diffCPMP's "
        "symbolic PMP derivatives, ocSolver's NLP build + IPOPT, getAuxSys's sensitivity blocks, the rest) and "
        "its main process (NeuralFoil forward + backward, the Chebyshev fit, the IDOC backward of the OCPs, the rest):", "",
        "| iteration | IPOPT iterations (status) per state | PMP derivatives | NLP + IPOPT | sensitivity blocks | "
        "pool rest | NeuralFoil | fit | IDOC | main rest |",
        "| ---: | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |",
        *[f"| {pr['iteration']} | " + ", ".join(f"{i.get('iterations', '?')} ({i.get('status', '?')})" for i in pr.get("ipopt", []))
          + " | " + " | ".join(f"{v:.1f}" for v in paper_breakdown(pr).values()) + " |" for pr in paper["rows"]], "",
        f"The paper code's whole child process (imports, setup, iterations, saving): {paper['cpu_total']:.1f} CPU s.", ""]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--paper-code", required=True, help="a checkout of cvlab-epfl/AEROCOD")
    ap.add_argument("--paper-python", default=None, help="its venv's python (default: <paper-code>/.venv/bin/python)")
    ap.add_argument("--iterations", type=int, default=3, help="upper iterations of each code (>= 2: 0 is cold)")
    ap.add_argument("--paper-workers", type=int, default=1,
                    help="OCP pool size of the paper code (0: its default min(CPUs, 4)); CPU s are summed either way")
    ap.add_argument("--paper-timeout", type=float, default=None,
                    help="wall s after which the paper code's run is stopped (its finished iterations are kept)")
    ap.add_argument("--out", required=True)
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    a = ap.parse_args()
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    if a.child:
        child_main(a)
        return
    a.paper_python = a.paper_python or str(Path(a.paper_code) / ".venv" / "bin" / "python")
    command = shlex.join([".venv/bin/python", "-P", "benchmarks/paper_speed.py", *sys.argv[1:]])
    paper = run_paper(a, out)
    paper_acc = paper_accuracy(out)
    ours = run_ours(a.iterations)
    lines = report(a, command, paper, ours, paper_acc)
    (out / "speed.md").write_text("\n".join(lines) + "\n")
    (out / "speed.json").write_text(json.dumps({"paper": paper, "paper_accuracy": paper_acc, "ours": ours},
                                               indent=1, default=str))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
