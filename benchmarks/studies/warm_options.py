"""IPOPT options for the nested method's warm solves: iterations and CPU over real design steps.

    .venv/bin/python -P benchmarks/studies/warm_options.py [--task perching] [--steps 6] [--substeps 1]
        [--variants base mu1e-3 monotone ...] [--ipopt-log DIR]

Replays the first `--steps` upper iterations of the committed nested run
(reports/runs/<task>/nested/seed0/evaluations.jsonl): for each initial state, a cold solve
at the first design, then warm solves from design k to k+1, each from the last converged
solution (`--substeps m`: the same path in m times smaller design steps), under the task
file's IPOPT options changed by one variant. Prints per state the
warm iteration counts and terminal costs (a "~" marks a capped solve whose last iterate was
kept, "N" a Newton-tracked one), then the total warm CPU, iterations, ms per iteration and the last terminal costs.
Variants run one per process (`--variants` runs them one after the other). The `stall*` and
`cap*` variants end the warm solves early (`STOPS`, issue #23), as `nested-inexact` does.

`--ipopt-log DIR` also writes IPOPT's iteration log of every warm solve (DIR/<variant>.txt, in
solve order) and prints, per solve, where its iterations went: the iteration after which the
objective stays within 1e-4 (relative) of its final value, and how many iterations needed an
inertia correction (a Hessian regularisation, lg(rg) in IPOPT's log: the step's curvature was
not positive on the constraints' null space).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np

from codesign.inner.ocp import WarmStop

ROOT = Path(__file__).resolve().parents[2]   # the repository (this file is in benchmarks/studies/)

#: Each variant: IPOPT options over the warm solver's (and, for the linear-solver options,
#: the cold solver's too, so both solves of a state see the same factorisation).
VARIANTS: dict[str, dict[str, Any]] = {
    "base": {},
    "mu1e-3": {"mu_init": 1e-3},
    "monotone": {"mu_strategy": "monotone"},
    "monotone1e-4": {"mu_strategy": "monotone", "mu_init": 1e-4},
    "probing": {"mu_oracle": "probing"},
    "push1e-3": {"warm_start_bound_push": 1e-3, "warm_start_mult_bound_push": 1e-3,
                 "warm_start_slack_bound_push": 1e-3},
    "loqo": {"mu_oracle": "loqo"},
    "mehrotra": {"mehrotra_algorithm": "yes"},
    "nowatchdog": {"watchdog_shortened_iter_trigger": 0},
    "tau0.9999": {"tau_min": 0.9999},
    "pivot_amd": {"mumps_pivot_order": 0},
    "pivot_metis": {"mumps_pivot_order": 5},
    "fill": {},  # no option: the lifted z, c are recomputed for the new design first
    "primal": {},  # no option: the previous primal only, solved with the cold options (no multipliers)
}
LINEAR_SOLVER = ("pivot_amd", "pivot_metis")
#: Issue #23, levers 3 and 4: warm solves ended early (`codesign.inner.ocp.WarmStop`, passed to each
#: solve as the inexact strategy does). "stall<level>": once the objective's relative change per
#: iteration stays below the level for 3 iterations on a point feasible to 1e-6; "stall-loose":
#: the same at 1e-5 feasibility and 1e-3 complementarity; "cap<k>": after k iterations, the last
#: iterate kept when feasible to 1e-6, and the replay goes on from a capped iterate whether
#: feasible or not, printing its constraint violation (does tracking close the gap?);
#: "newton<k>": k proximal Newton steps of the KKT system first ("N": they reached a point
#: feasible to 1e-5, each step counted as an iteration), then IPOPT capped at 8, then, as the
#: Evaluator's "warm+" path, on to convergence ("8 failed+k").
STOPS: dict[str, WarmStop] = {
    **{f"stall{lvl}": WarmStop(obj_change=float(lvl)) for lvl in ("1e-4", "1e-6")},
    "stall-loose": WarmStop(obj_change=1e-5, constr_viol=1e-5, compl=1e-3),
    **{f"cap{k}": WarmStop(max_iter=k) for k in (4, 8, 16)},
    # Newton steps of the KKT system first (the tracker nested-inexact uses), then IPOPT capped at 8
    **{f"newton{k}": WarmStop(max_iter=8, newton=k, constr_viol=1e-5) for k in (2, 4)},
}
VARIANTS.update({name: {} for name in STOPS})


#: A solve's objective is "settled" once it stays within this relative distance of its final value.
SETTLED = 1e-4


def log_summary(path: Path) -> list[dict[str, int]]:
    """Per solve in an IPOPT output file (print level 5): its iteration count, the first
    iteration after which the objective stays within SETTLED of the final one, and the number
    of iterations with a Hessian regularisation (lg(rg) other than '-')."""
    solves: list[list[tuple[float, bool]]] = []
    for line in path.read_text().splitlines():
        parts = line.split()
        if len(parts) < 10 or not parts[0].rstrip("r").isdigit():
            continue
        k = int(parts[0].rstrip("r"))
        if k == 0:
            solves.append([])
        try:
            solves[-1].append((float(parts[1]), parts[6] != "-"))
        except ValueError:
            continue
    out = []
    for rows in solves:
        final = rows[-1][0]
        far = [k for k, (f, _) in enumerate(rows) if abs(f - final) > SETTLED * abs(final)]
        out.append({"iterations": len(rows) - 1, "settled": (far[-1] + 1) if far else 0,
                    "regularised": sum(r for _, r in rows)})
    return out


def replay(task_name: str, variant: str, steps: int, log_dir: Path | None = None, substeps: int = 1) -> None:
    from codesign.aero import aerodynamics
    from codesign.inner import ocp as ocpmod
    from codesign.inner.ocp import GliderOCP
    from codesign.task import load_task

    task = load_task(task_name)
    path = ROOT / "reports" / "runs" / task_name / "nested" / "seed0" / "evaluations.jsonl"
    rows = [json.loads(line) for line in path.read_text().splitlines()]
    if len(rows) <= steps:
        raise SystemExit(f"error: {path} has {len(rows)} evaluations, fewer than --steps + 1 = {steps + 1}")
    designs = [np.array(json.loads(r["row"]["design"])) for r in rows[:steps + 1]]
    if substeps > 1:  # the same path in smaller steps: each upper step split into `substeps` equal parts
        designs = [designs[0]] + [a + (b - a) * j / substeps for a, b in zip(designs, designs[1:])
                                  for j in range(1, substeps + 1)]
        steps *= substeps
    Ws = [np.asarray(aerodynamics.task_maps(d, task)[0]).ravel() for d in designs]
    ocpmod.IPOPT_WARM = {**ocpmod.IPOPT_WARM, **VARIANTS[variant]}
    if log_dir is not None:
        log_dir.mkdir(parents=True, exist_ok=True)
        log = log_dir / f"{variant}.txt"
        log.unlink(missing_ok=True)
        ocpmod.IPOPT_WARM.update({"output_file": str(log), "file_print_level": 5})
    if variant in LINEAR_SOLVER:
        ocpmod.IPOPT_COLD = {**ocpmod.IPOPT_COLD, **VARIANTS[variant]}
    ocp = GliderOCP(task)
    sens = None
    if variant in STOPS and STOPS[variant].newton:
        from codesign.inner.sensitivity import OCPSensitivity
        sens = OCPSensitivity(ocp)
    iterations, cpu, last = 0, 0.0, []
    for i, x0 in enumerate(task.ocp.initial_states):
        sol = ocp.solve(Ws[0], x0)
        counts, costs, viol = [], [], []
        for k in range(1, steps + 1):
            start = dataclasses.replace(sol, primal=ocp.fill_lifted(sol.primal, Ws[k])) if variant == "fill" else sol
            stop = STOPS.get(variant)
            tracked = (sens.track(start, Ws[k], stop.newton, stop.prox, stop.constr_viol)[0]
                       if stop is not None and stop.newton else None)
            new = tracked or ocp.solve(Ws[k], x0, start, warm=variant != "primal", stop=stop)
            tracked = "N" if new.extras.get("newton") else "~" if new.extras.get("capped") else ""
            counts.append(f"{new.iterations}{tracked}" if new.success else f"{new.iterations} failed")
            costs.append(round(new.terminal_cost, 4) if new.success else None)
            iterations += new.iterations
            cpu += new.cpu_s
            if variant.startswith("newton") and not new.success:
                # as the Evaluator does ("warm+"): an infeasible capped solve goes on to convergence
                more = ocp.solve(Ws[k], x0, new if new.status == ocpmod.CAPPED else start, warm=True)
                counts[-1] += f"+{more.iterations}"
                iterations += more.iterations
                cpu += more.cpu_s
                new = more
                costs[-1] = round(new.terminal_cost, 4) if new.success else None
            if variant.startswith("cap") and new.status == ocpmod.CAPPED:
                # tracking: the next step goes on from the capped iterate, feasible or not
                viol.append(float(f"{ocp.violation(new.primal, np.concatenate([Ws[k], ocp.target(x0)]), *ocp.bounds(x0)):.1e}"))
                sol = dataclasses.replace(new, success=True)
            else:
                sol = new if new.success else sol
        last.append(round(sol.terminal_cost, 3))
        print(f"{variant}: state {i + 1} warm iterations {counts}, terminal costs {costs}"
              + (f", capped iterates' constraint violation {viol}" if viol else ""), flush=True)
    print(f"{task_name} {variant}: warm solves {cpu:.2f} CPU s, {iterations} iterations, "
          f"{1000 * cpu / max(iterations, 1):.1f} ms / iteration, last terminal costs {last}", flush=True)
    if log_dir is not None:
        rows = log_summary(log_dir / f"{variant}.txt")
        print(f"{variant}: per warm solve (state, step): iterations / objective settled after / regularised")
        for i in range(len(task.ocp.initial_states)):
            cells = [f"{r['iterations']}/{r['settled']}/{r['regularised']}" for r in rows[i * steps:(i + 1) * steps]]
            print(f"{variant}: state {i + 1} {' '.join(cells)}")
        total = {k: sum(r[k] for r in rows) for k in ("iterations", "settled", "regularised")}
        print(f"{variant}: all warm solves {total['iterations']} iterations, {total['settled']} before the "
              f"objective settled to {SETTLED:g}, {total['regularised']} regularised", flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--task", default="perching")
    ap.add_argument("--steps", type=int, default=6)
    ap.add_argument("--substeps", type=int, default=1,
                    help="split each of the run's upper steps into this many equal design steps (issue #23)")
    ap.add_argument("--variants", nargs="+", default=["base"], choices=sorted(VARIANTS))
    ap.add_argument("--ipopt-log", type=Path, default=None, metavar="DIR",
                    help="write the warm solves' IPOPT logs here and summarise where their iterations went")
    ap.add_argument("--one", default=None, help=argparse.SUPPRESS)  # a child process's variant
    a = ap.parse_args()
    if a.ipopt_log is not None and "primal" in a.variants:
        ap.error("--ipopt-log logs the warm solver's solves; the 'primal' variant solves with the cold one")
    if a.one:
        replay(a.task, a.one, a.steps, a.ipopt_log, a.substeps)
        return
    log = ["--ipopt-log", str(a.ipopt_log)] if a.ipopt_log is not None else []
    for v in a.variants:  # one process each: the module-level option tables stay clean
        subprocess.run([sys.executable, "-P", __file__, "--task", a.task, "--steps", str(a.steps),
                        "--substeps", str(a.substeps), "--one", v, *log],
                       check=True)


if __name__ == "__main__":
    main()
