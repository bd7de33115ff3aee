"""Command line: codesign evaluate | verify | run | gradcheck | bench | report | rescore | validate | strategies."""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path
from typing import Sequence

from . import geometry


#: exit codes (README "Exit codes"); every command: 2 bad input, refused before any work is
#: done or any file written; 130 interrupted (Ctrl-C; a run or bench resumes where it stopped)
EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT, EXIT_INFEASIBLE, EXIT_INTERRUPTED = 0, 1, 2, 3, 130
_EXIT_COMMON = "2 bad input, refused before any work; 130 interrupted (Ctrl-C)"
EXIT_HELP = {
    "evaluate": "exit codes: 0 feasible, every OCP converged; 1 an OCP did not converge; 3 the design is "
                "infeasible (refused at once for the thickness rule, or solved and violating a constraint); "
                + _EXIT_COMMON,
    "verify": "exit codes: 0 every check passed; 1 a check failed; " + _EXIT_COMMON,
    "run": "exit codes: 0 the run finished (result.json written); " + _EXIT_COMMON + ", resumable",
    "bench": "exit codes: 0 every cell finished; 1 a cell failed; " + _EXIT_COMMON + ", resumable",
}


def cpu_budget(text: str) -> float:
    """argparse type of --budget-cpu: a finite number of CPU seconds > 0."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a finite number of CPU seconds > 0, got {text!r}") from None
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"must be a finite number of CPU seconds > 0, got {text!r}")
    return value


def degree_pair(text: str) -> tuple[int, int]:
    """'30x20' -> (30, 20): the degrees in alpha and log10 Re of a surrogate."""
    try:
        a, r = (int(p) for p in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected two integers as DAxDR (e.g. 30x20), got {text!r}") from None
    if a < 1 or r < 1:
        raise argparse.ArgumentTypeError(f"degrees must be >= 1, got {text!r}")
    return a, r


def at_least_one(text: str) -> int:
    """argparse type of counts (--seeds, --jobs, --workers): an integer >= 1."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer >= 1, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be an integer >= 1, got {text!r}")
    return value


def strategy_names() -> list[str]:
    """The registered strategies' names as their entry points declare them, nothing imported
    (cheap enough for --help; `codesign strategies` loads them and says which fail)."""
    import importlib.metadata

    from . import STRATEGY_ENTRY_POINTS
    return sorted({ep.name for ep in importlib.metadata.entry_points(group=STRATEGY_ENTRY_POINTS)})


def _evaluate(a: argparse.Namespace) -> int:
    from .evaluator import Evaluator
    from .task import TaskError, load_task

    try:
        design = geometry.load_design(a.design) if a.design else geometry.NACA4412
        task = load_task(a.task)
        task.check_design(design)
    except (geometry.DesignError, TaskError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    broken = task.thickness_violations(design)
    if broken and not a.allow_infeasible:
        print(f"error: {a.design or 'NACA 4412'} violates the thickness rule ({task.path} [constraints] "
              f"thickness_min = {task.constraints.thickness_min:g}): {'; '.join(broken)}. It is infeasible "
              f"whatever its trajectories; --allow-infeasible solves it anyway", file=sys.stderr)
        return EXIT_INFEASIBLE
    say = _log if sys.stderr.isatty() else None  # progress on a terminal only; stdout stays the result
    if say:
        say(f"task {task.name}: building the Evaluator (solvers, NeuralFoil and fit maps; one-off)")
    t0 = time.process_time()
    ev = Evaluator(task)
    setup = time.process_time() - t0
    if say:
        say(f"ready ({setup:.0f} CPU s); solving {task.n_states} initial states "
            + ("(cold starts only)" if a.cold_only else "by the scoring rule (cold starts, design homotopy, audit"
               + ("" if a.no_reference or not task.score.uses_reference else "; then under NeuralFoil itself") + ")"))
    if a.cold_only:
        rec, score = ev.evaluate(design), None
    else:
        from .bench.scoring import Scorer
        score = Scorer(ev, progress=say).score(design, reference=False if a.no_reference else None)
        rec = score.record()
    d = rec.to_dict(trajectories=a.trajectories)
    d["setup_cpu_s"] = setup
    if score is not None:
        d["score"] = score.to_dict()
        if score.reference_states is not None:  # Phi under NeuralFoil itself beside the task surrogate's
            d["phi_reference"] = d["score"]["phi_reference"]
            d["costs_reference"] = [None if s.solution is None else float(s.solution.terminal_cost)
                                    for s in score.reference_states]
            d["reference_gap"] = d["score"]["reference_gap"]
    if a.json:
        print(json.dumps(d))
    else:
        print(_evaluate_text(rec, score, ev, "NACA 4412" if not a.design else a.design, setup))
    return EXIT_FAILED if not rec.ok else EXIT_INFEASIBLE if not rec.feasible else EXIT_OK


def _evaluate_text(rec, score, ev, label: str, setup: float) -> str:
    """`codesign evaluate`'s human-readable lines."""
    rule = "cold starts only (--cold-only)" if score is None else \
        (f"scoring rule: cold starts + {score.homotopy_steps}-step homotopy from NACA 4412, lowest objective among "
         "those refined to tolerance and audited")
    lines = [f"task {rec.task}  design {label}  ({rule})"]
    for s in rec.states:
        st = None if score is None else score.states[s.index]
        if st is not None and st.solution is None:
            lines.append(f"  state {s.index + 1}: NOT VERIFIED: {st.reason}")
            continue
        verified = "" if st is None else f"  verified on {len(st.solution.h)} intervals"
        lines.append(f"  state {s.index + 1}: cost {s.cost:9.4f}  {s.status:<28} iters {s.iterations:4d}  "
                     f"cpu {s.cpu_s:6.2f} s  T {s.duration:5.2f} s  ({s.path}){verified}")
    if score is not None and score.unverified():
        lines.append(f"  Phi (mean terminal cost): none, {len(score.unverified())} state(s) without a verified winner")
    else:
        lines.append(f"  Phi (mean terminal cost) = {rec.cost:.4f}   all converged: {rec.ok}")
    if score is not None:
        cold = score.phi_of(("glide", "continuation"))
        lines.append(f"  cold starts alone: Phi = {cold:.4f}")
    if score is not None and score.reference_states is not None:
        for s in score.reference_states:
            sol = s.solution
            lines.append(f"  state {s.index + 1} under NeuralFoil: "
                         + (f"NOT VERIFIED: {s.reason}" if sol is None else
                            f"cost {sol.terminal_cost:9.4f}  {sol.status:<28} iters {sol.iterations:4d}  "
                            f"({s.candidates[s.winner].source})  verified on {len(sol.h)} intervals"))
        t = ev.task.verify.reference_change_max
        gap = score.reference_gap
        if score.unverified(reference=True):
            lines.append(f"  Phi under NeuralFoil itself (the reference model): none, "
                         f"{len(score.unverified(reference=True))} state(s) without a verified winner")
        else:
            lines.append(f"  Phi under NeuralFoil itself (the reference model) = {score.phi_reference:.4f}   "
                         f"{gap:+.2%} from the task surrogate's"
                         + (f"  MARKED: more than {t:.0%} ([verify] reference_change_max)"
                            if math.isfinite(gap) and abs(gap) > t else f"  (within {t:.0%})"))
    c = rec.constraints
    lines.append(f"  constraints: mean confidence {c['confidence_mean']:.3f} (>= {ev.task.constraints.confidence_min}), "
                 f"mean L/D {c['lift_to_drag_mean']:.3f} (>= {ev.task.constraints.lift_to_drag_min}), "
                 f"thickness margin {c['thickness_margin_min']:.4f} (>= 0), TE {c['te_thickness']:.5f} -> "
                 f"{'feasible' if rec.feasible else 'INFEASIBLE'}")
    lines.append(f"  cpu {rec.cpu_s:.2f} s (fit {rec.cpu_fit_s:.2f} s), setup {setup:.2f} s")
    return "\n".join(lines)


def _verify(a: argparse.Namespace) -> int:
    from .aero import aerodynamics as aero
    from .bench import runner
    from .evaluator import Evaluator
    from .task import TaskError, load_task
    from .inner.verify import Verifier, refined_task

    try:
        if a.run:
            # the run's saved solutions: only the fit (W) is recomputed, no OCP is solved. A bench
            # cell's pooled score (score.json) is what the table reports: audited when present.
            from .bench import rescore
            pooled = (Path(a.run) / rescore.SCORE).is_file()
            design, solutions, task_name, fingerprint = (rescore.scored_solutions if pooled
                                                         else runner.final_solutions)(a.run)
            task = load_task(a.task or task_name)
            if task.fingerprint() != fingerprint:
                raise TaskError(f"{a.run} was run on another definition of task '{task_name}' than "
                                f"{task.path} (fingerprints {fingerprint} and {task.fingerprint()}): "
                                f"pass that run's task file with --task")
            refined_task(task, a.refinement)  # a refinement the task cannot take: refused before any work
            W, ocp = aero.task_maps(task.check_design(design), task)[0], None
            label = f"{a.run} (the final design; " + (f"the bench's pooled score, {rescore.SCORED_SOLUTIONS})"
                                                      if pooled else f"the run's own score, {runner.FINAL_SOLUTIONS})")
        else:
            if not a.task:
                raise TaskError("--task is needed unless --run names a run")
            design = geometry.load_design(a.design) if a.design else geometry.NACA4412
            from .bench.scoring import Scorer
            task = load_task(a.task)
            refined_task(task, a.refinement)
            ev = Evaluator(task)
            rec = Scorer(ev).score(design, reference=False).record()  # what `codesign evaluate` reports (its task stage)
            task, W, solutions, ocp = ev.task, rec.W, rec.solutions, ev.ocp
            label = (a.design or "NACA 4412") + " (scored by the scoring rule)"
    except (geometry.DesignError, TaskError, FileNotFoundError, ValueError, KeyError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    report = Verifier(task, ocp, refinement=a.refinement).audit(design, W, solutions, refine=not a.no_refine,
                                       reference=not a.no_reference and task.score.uses_reference)
    if a.json:
        print(json.dumps(report.to_dict()))
    else:
        print(_verify_text(report, label))
    return 0 if report.passed else 1


def _verify_text(r, label: str) -> str:
    """The human-readable verify report."""
    from .report.page import mesh_text
    t, fmt = r.thresholds, lambda v, f=".3g": "n/a" if v is None else format(v, f)
    lines = [f"task {r.task}  design {label}", f"  mesh: {mesh_text(r.mesh)}",
             f"  local error scaling: {r.scaling}"]
    for s in r.states:
        if s.error and s.local_error_max is None:
            lines.append(f"  state {s.index + 1}: FAILED ({s.status}): {s.error}")
            continue
        worst = max(s.local_error_by_state, key=s.local_error_by_state.get) if s.local_error_by_state else "?"
        se = s.surrogate_errors
        lines += [
            f"  state {s.index + 1}: {'passed' if s.passed else 'FAILED ' + ', '.join(k for k, ok in s.checks.items() if not ok)}"
            f" (on {s.intervals} intervals)",
            f"    local error max {fmt(s.local_error_max)} (<= {t['local_error_max']:g}; worst in {worst}, "
            f"interval {s.local_error_worst_interval}, h {fmt(s.local_error_worst_h, '.4f')} s)",
            f"    terminal cost {fmt(s.terminal_cost, '.4f')}; open-loop replay {fmt(s.replay_terminal_cost, '.4f')} "
            f"({fmt(s.replay_change, '+.2%')}, |.| <= {t['replay_change_max']:.0%}); refined "
            f"{fmt(s.refined_terminal_cost, '.4f')} ({fmt(s.refined_change, '+.2%')}, {s.refined_status})",
            f"    surrogate vs NeuralFoil at {se.get('n_points')} of {se.get('n_collocation_points')} points: "
            f"RMS CL {fmt(se.get('cl_rms'))} (<= {t['cl_rms_max']:g}), CD {fmt(se.get('cd_rel_rms'))} rel "
            f"(<= {t['cd_rel_rms_max']:g}), CM {fmt(se.get('cm_rms'))} (<= {t['cm_rms_max']:g}); "
            f"max CL {fmt(se.get('cl_max'))}, CD {fmt(se.get('cd_rel_max'))}, CM {fmt(se.get('cm_max'))}",
            f"    lowest NeuralFoil confidence visited {fmt(s.min_confidence_visited)}; "
            f"post-stall time fraction {fmt(s.post_stall_time_fraction, '.1%')}"]
        if r.reference_checked:
            lines.append(f"    under NeuralFoil itself: re-solved {fmt(s.reference_terminal_cost, '.4f')} "
                         f"({fmt(s.reference_change, '+.2%')}, {s.reference_status}); open-loop replay "
                         f"{fmt(s.neuralfoil_replay_terminal_cost, '.4f')} ({fmt(s.neuralfoil_replay_change, '+.2%')}, reported)")
    lines.append(f"  Phi {fmt(r.phi, '.4f')}  refined {fmt(r.phi_refined, '.4f')} ({fmt(r.phi_change, '+.2%')}, "
                 f"|.| <= {t['refinement_change_max']:.0%})  replayed {fmt(r.phi_replay, '.4f')}")
    if r.reference_checked:
        lines.append(f"  Phi under NeuralFoil itself {fmt(r.phi_reference, '.4f')} ({fmt(r.phi_reference_change, '+.2%')}, "
                     f"|.| <= {t['reference_change_max']:.0%}); open-loop replay under NeuralFoil "
                     f"{fmt(r.phi_neuralfoil_replay, '.4f')} (reported, not a check)")
    lines.append(f"  {'PASSED' if r.passed else 'FAILED'}  ({r.cpu_s:.1f} CPU s)")
    return "\n".join(lines)


def _log(line: str) -> None:
    print(line, file=sys.stderr, flush=True)


def _plugin_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument("--plugin", action="append", default=[], metavar="PATH_OR_MODULE",
                   help="a .py file or an importable module whose @register strategies join the registry "
                        "(repeatable); refused when it does not exist, does not import or registers nothing")


def _run(a: argparse.Namespace) -> int:
    from .bench import runner
    from . import strategies
    from .task import TaskError

    try:
        strategies.load_plugins(a.plugin)  # before the name is checked: a plug-in's strategy is then registered
        res = runner.run(a.strategy, a.task, a.budget_cpu, a.seed, a.out, workers=a.workers,
                         executor=a.executor, scheduler=a.scheduler, fresh=a.fresh,
                         log=None if a.quiet else _log, search_degree=a.search_degree,
                         final_score=a.final_score, store=a.store)
    except (TaskError, KeyError, ImportError, ValueError, runner.RunLocked, runner.ResumeError,
            ConnectionError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(json.dumps(res.summary()))
    return 0


def _bench(a: argparse.Namespace) -> int:
    from .bench import cells as bench
    from .report.page import make_report

    if a.executor == "dask" and not a.scheduler:
        print("error: --executor dask needs --scheduler ADDRESS", file=sys.stderr)
        return 2
    try:
        summary = bench.bench(a.out, budget_cpu_s=a.budget_cpu, seed=a.seed, seeds=a.seeds, tasks=a.tasks,
                              strategies=a.strategies, quick=a.quick, jobs=a.jobs, workers=a.workers,
                              executor=a.executor, scheduler=a.scheduler, fresh=a.fresh,
                              progress_s=a.progress_s, log=_log, refine=not a.no_refine, plugins=a.plugin,
                              report=make_report)
    except (KeyError, ValueError, ConnectionError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0 if all(c["status"] != "failed" for c in summary["cells"]) else 1


def _gradcheck(a: argparse.Namespace) -> int:
    from .evaluator import Evaluator
    from .gradcheck import gradcheck
    from .task import TaskError

    try:
        design = geometry.load_design(a.design) if a.design else None
        ev = Evaluator(a.task)
        r = gradcheck(ev, design, rel_step=a.rel_step)
    except (geometry.DesignError, TaskError, RuntimeError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if a.json:
        print(json.dumps(r))
    else:
        print(f"task {r['task']}  Phi {r['phi']:.6f}  (implicit gradient {r['grad_cpu_s']:.2f} CPU s)")
        print(f"  {'parameter':<22}{'implicit':>14}{'finite diff':>14}{'rel err':>10}  step")
        for n, g, f, e, h, sig in zip(r["names"], r["grad"], r["fd"], r["rel_err"], r["steps"], r["significant"]):
            print(f"  {n:<22}{g:14.6f}{f:14.6f}{e:10.2e}  {h:.1e}{'' if sig else '  (below 1% of max)'}")
        print(f"  max relative error over components above 1% of the largest: {r['max_rel_err']:.2e}")
    return 0 if r["max_rel_err"] <= a.max_rel_err else 1


def _report(a: argparse.Namespace) -> int:
    from .report import page as report

    try:
        print(report.make_report(a.out))
    except FileNotFoundError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0


def _rescore(a: argparse.Namespace) -> int:
    from .report import page as report
    from .bench import rescore, runner

    try:
        if a.executor == "dask" and not a.scheduler:
            raise ValueError("--executor dask needs --scheduler ADDRESS")
        lines = rescore.rescore_bench(a.out, jobs=a.jobs or 1, log=_log, fresh=a.fresh, refine=not a.no_refine,
                                      only=a.cell, executor=a.executor, scheduler=a.scheduler)
    except (runner.RunLocked, runner.ResumeError, OSError, ValueError, KeyError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    failed = [r for r in lines if r["error"]]
    try:
        print(report.make_report(a.out))
    except FileNotFoundError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 1 if failed else 0


def _validate(a: argparse.Namespace) -> int:
    from .report import page as report
    from .bench import runner, validation

    try:
        if a.executor == "dask" and not a.scheduler:
            raise ValueError("--executor dask needs --scheduler ADDRESS")
        lines = validation.validate_bench(a.out, jobs=a.jobs or 1, log=_log, fresh=a.fresh,
                                          executor=a.executor, scheduler=a.scheduler)
    except (runner.RunLocked, runner.ResumeError, OSError, ValueError, KeyError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if not lines:
        print(f"error: {a.out}: no scored cell of a task with [validation] states (run `codesign rescore` first)",
              file=sys.stderr)
        return 2
    try:
        print(report.make_report(a.out))
    except FileNotFoundError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 1 if any(r["error"] for r in lines) else 0


def _strategies(a: argparse.Namespace) -> int:
    from . import strategies as strat

    for name, cls in strat.available().items():
        doc = (cls.__doc__ or "").strip().splitlines()
        print(f"{name:<14} {cls.__module__}.{cls.__qualname__}  {doc[0] if doc else ''}")
    for name, err in strat.load_errors().items():
        print(f"{name:<14} FAILED TO LOAD: {err}", file=sys.stderr)
    return 0


def runner_final_scores() -> tuple[str, ...]:
    from .bench.runner import FINAL_SCORES
    return tuple(FINAL_SCORES)


def _executor_args(p: argparse.ArgumentParser, what: str = "evaluations") -> None:
    p.add_argument("--executor", choices=["process", "dask"], default="process",
                   help=f"where {what} run: this machine's processes (default) or a Dask cluster")
    p.add_argument("--scheduler", help="Dask scheduler address, e.g. tcp://127.0.0.1:8786")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="codesign", description=__doc__)
    sub = p.add_subparsers(dest="command", required=True)
    e = sub.add_parser("evaluate", epilog=EXIT_HELP["evaluate"], help="score one design on one task by the scoring rule (README): cold starts "
                                        "and the design homotopy from NACA 4412, 4 OCPs")
    e.add_argument("--task", required=True, help="task name (tasks/<name>.toml) or path")
    e.add_argument("--design", help="JSON file: 18 numbers, a Kulfan dict, or {'design': ...}")
    e.add_argument("--json", action="store_true", help="print one JSON object")
    e.add_argument("--trajectories", action="store_true", help="include trajectories in --json")
    e.add_argument("--no-reference", action="store_true",
                   help="leave out the scoring rule's reference stage (Phi under NeuralFoil itself; several CPU minutes)")
    e.add_argument("--cold-only", action="store_true",
                   help="the Evaluator's plain cold evaluation (what a strategy's first request gets), no homotopy or audit")
    e.add_argument("--allow-infeasible", action="store_true",
                   help="solve a design that violates the thickness rule (refused at once otherwise, exit 3)")
    e.set_defaults(func=_evaluate)
    v = sub.add_parser("verify", epilog=EXIT_HELP["verify"], help="audit a design's OCP solutions against an adaptive integrator, "
                                      "a refined mesh and NeuralFoil")
    v.add_argument("--task", help="task name or path (may be omitted with --run)")
    src = v.add_mutually_exclusive_group()
    src.add_argument("--design", help="JSON design file (default NACA 4412), evaluated as `evaluate` does")
    src.add_argument("--run", help="a run directory: audit its final design's saved solutions")
    v.add_argument("--json", action="store_true", help="print one JSON object")
    v.add_argument("--no-refine", action="store_true", help="skip the mesh-refinement re-solve")
    v.add_argument("--refinement", choices=("segments", "degree"), default="segments",
                   help="the refinement re-solve: twice the segments per step (default, the check's rule) or, "
                        "for a Radau task, its degree + 2 on the same intervals (p-refinement)")
    v.add_argument("--no-reference", action="store_true",
                   help="skip the two aerodynamic checks (the re-solve under NeuralFoil itself, the replay under it)")
    v.set_defaults(func=_verify)
    r = sub.add_parser("run", epilog=EXIT_HELP["run"], help="run one strategy on one task under a CPU budget")
    r.add_argument("--strategy", required=True, help=f"a registered strategy: {', '.join(strategy_names())} "
                                                     "(`codesign strategies` lists them)")
    r.add_argument("--task", required=True)
    r.add_argument("--budget-cpu", type=cpu_budget, default=900.0, help="CPU seconds > 0 (default 900)")
    r.add_argument("--seed", type=int, default=0)
    r.add_argument("--out", required=True, help="output directory")
    r.add_argument("--workers", type=at_least_one, default=1,
                   help="worker processes for batches of designs (default 1: in-process)")
    _executor_args(r)
    r.add_argument("--fresh", action="store_true",
                   help="discard a saved run in --out and start again (default: resume or reuse it)")
    r.add_argument("--quiet", action="store_true", help="no per-evaluation progress on stderr")
    r.add_argument("--search-degree", type=degree_pair, default=None, metavar="DAxDR",
                   help="search with a finer task surrogate of these degrees (e.g. 30x20, on the task's envelope "
                        "nodes), charged to the budget; the final score uses the task file's models as for every run")
    r.add_argument("--final-score", choices=list(runner_final_scores()), default="rule",
                   help="how much of the scoring rule scores the best design: 'rule' (default: task stage, "
                        "NeuralFoil stage and audit; several times a small budget's CPU), 'task' (the task stage "
                        "only, what a bench cell does), 'none' (the search's trace and best design only; the "
                        "bench refuses to pool such a run)")
    r.add_argument("--store", default=None, metavar="DIR",
                   help="the store of candidate solves the final score solves through and adds to "
                        "(e.g. reports/store; default: none)")
    _plugin_arg(r)
    r.set_defaults(func=_run)
    b = sub.add_parser("bench", epilog=EXIT_HELP["bench"], help="run every strategy on every task, then write the report")
    b.add_argument("--budget-cpu", type=cpu_budget, default=300.0, help="CPU seconds per run > 0 (default 300)")
    b.add_argument("--seed", type=int, default=0, help="first seed (default 0)")
    b.add_argument("--seeds", type=at_least_one, default=3,
                   help="seeds per stochastic strategy, --seed onwards (default 3; deterministic ones run once)")
    b.add_argument("--out", default="reports")
    b.add_argument("--tasks", nargs="+", default=["perching", "landing"])
    b.add_argument("--strategies", nargs="+", help="default: every registered strategy")
    b.add_argument("--quick", action="store_true",
                   help="smoke version: 8 steps (32 intervals), 20 CPU s per run, a few minutes in all")
    b.add_argument("--jobs", type=at_least_one, default=None,
                   help="runs at a time, each in its own process (default: the number of CPUs)")
    b.add_argument("--workers", type=at_least_one, default=1, help="worker processes per run (default 1)")
    _executor_args(b, "the runs, the pooled scores and the validations (dask: one task each on the cluster)")
    b.add_argument("--fresh", action="store_true", help="recompute finished runs too")
    b.add_argument("--progress-s", type=float, default=30.0, help="seconds between progress lines")
    b.add_argument("--no-refine", action="store_true",
                   help="audit the pooled winners without the 2x-mesh re-solve (about 40 %% of the scoring's CPU)")
    _plugin_arg(b)
    b.set_defaults(func=_bench)
    gc = sub.add_parser("gradcheck", help="implicit gradient vs central finite differences")
    gc.add_argument("--task", required=True)
    gc.add_argument("--design", help="JSON design file (default NACA 4412)")
    gc.add_argument("--json", action="store_true")
    gc.add_argument("--rel-step", type=float, default=1e-6, help="FD step relative to max(|psi_i|, 0.01)")
    gc.add_argument("--max-rel-err", type=float, default=1e-3, help="exit 1 above this")
    gc.set_defaults(func=_gradcheck)
    rp = sub.add_parser("report", help="redraw tables and figures from saved data")
    rp.add_argument("--out", default="reports")
    rp.set_defaults(func=_report)
    rs = sub.add_parser("rescore", help="the bench's pooled score of every finished run's final design "
                                        "(codesign.bench.rescore, from committed data), then the report")
    rs.add_argument("--out", default="reports")
    rs.add_argument("--jobs", type=at_least_one, default=None, help="worker processes (default 1)")
    rs.add_argument("--fresh", action="store_true",
                    help="re-score cells whose score.json is up to date too, every solve made again (the store's "
                         "records replaced)")
    rs.add_argument("--no-refine", action="store_true",
                    help="audit the winners without the 2x-mesh re-solve (the report names that check as not run)")
    rs.add_argument("--cell", action="append", default=None, metavar="TASK/STRATEGY[/seedK]",
                    help="score only these cells (repeatable; the pool is still every finished cell, so a "
                         "cell's score is the one a whole re-score gives); the report covers every cell")
    _executor_args(rs, "the cells' scores")
    rs.set_defaults(func=_rescore)
    va = sub.add_parser("validate", help="score every scored cell's final design on its task's [validation] "
                                         "states (codesign.bench.validation), then the report")
    va.add_argument("--out", default="reports")
    va.add_argument("--jobs", type=at_least_one, default=None, help="worker processes (default 1)")
    va.add_argument("--fresh", action="store_true", help="re-score cells whose validation.json is up to date too")
    _executor_args(va, "the cells' validations")
    va.set_defaults(func=_validate)
    s = sub.add_parser("strategies", help="list registered strategies")
    s.set_defaults(func=_strategies)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    from .inner import interrupt

    a = build_parser().parse_args(argv)
    interrupt.install()
    try:
        return int(a.func(a))
    except KeyboardInterrupt:
        resumable = a.command in ("run", "bench", "rescore", "validate")
        print("interrupted (Ctrl-C)" + ("; every finished evaluation is saved and the same command resumes"
                                        if resumable else ""), file=sys.stderr)
        return EXIT_INTERRUPTED


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
