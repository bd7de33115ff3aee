"""Issue #23, lever 1: the un-lifted NLP (c = A(Z(x)) composed at every collocation point)
against the task's lifted one (z and c decision variables tied by equality constraints).

    .venv/bin/python -P benchmarks/studies/unlifted_nlp.py [--tasks perching landing] [--step 0.25]
        [--out reports]

For each task, both NLPs are built from the same task file (the same transcription, mesh,
costs, bounds and compiled point surrogate; only the lifting differs) and solve, state by
state, for NACA 4412: a cold solve from the task's simulated glide, then a warm re-solve
(IPOPT's warm-start options, primal and multipliers) for a design one search step away
(psi + `--step` x geometry.SEARCH_SPREAD x a fixed unit-normal draw), the unit of a nested
upper iteration. Each solve's CPU is split by IPOPT's own counters into the derivative calls
(Hessian of the Lagrangian, constraint Jacobian, g, f and its gradient) and the rest (IPOPT's
linear algebra, MUMPS above all). The two NLPs of one task alternate solve by solve in one
process, so their ratios are measured side by side (the machine is shared).

The un-lifted NLP lives here only (the decision it backs: keep the lifting; NOTES "Evaluations
cheaper (issue #23)").
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from codesign.inner import compiled
from codesign import geometry
from codesign.inner import glider as gl
from codesign.inner import ocp as O
from codesign.aero.aerodynamics import task_maps
from codesign.task import load_task

#: variables per collocation point without the lifting: x (7), u (1)
N_POINT = 8
DERIVATIVES = ("nlp_hess_l", "nlp_jac_g", "nlp_g", "nlp_f", "nlp_grad_f")


class UnliftedOCP(O.GliderOCP):
    """The task's OCP with the wing's coefficients composed, c = A(Z(x); W), at every point:
    the same layout as `GliderOCP` with the z and c slots removed (8 variables a point)."""

    n_point = N_POINT

    def _graph(self, V: Any, W: Any, xt: Any, aero: Any) -> tuple[Any, Any, np.ndarray, np.ndarray, Any]:
        p, o = self.task.glider, self.task.ocp
        g, lbg, ubg = [], [], []

        def add(expr: Any, lo: float, hi: float) -> None:
            g.append(expr)
            lbg.extend([lo] * expr.shape[0])
            ubg.extend([hi] * expr.shape[0])

        f_at = {}
        for i0 in sorted(int(i) for i in np.concatenate([self.node0, self.mid0])):
            x, u = V[i0:i0 + 7], V[i0 + 7]
            if hasattr(self, "_point_dynamics"):
                f_at[i0] = self._dynamics_at(x, u, W)
            else:
                w = gl.wing_flow(p, x, O.CASADI)
                c = aero(ca.vertcat(w.alpha, ca.log10(gl.reynolds(p, w.speed, p.c_w))))
                f_at[i0] = ca.vertcat(*gl.dynamics(p, x, u, (c[0], c[1], c[2]), O.CASADI))
            if o.ground:
                add(x[1] - p.arm_hinge * ca.sin(x[2]), 0.0, ca.inf)
        Qd = ca.diag(ca.DM(o.Q))

        def run_cost(i0: int) -> Any:
            e = V[i0:i0 + 7] - xt
            return ca.bilin(Qd, e, e) + o.R * V[i0 + 7] ** 2

        J = 0
        for j in range(self.M):
            a, b, m = int(self.node0[j]), int(self.node0[j + 1]), int(self.mid0[j])
            h = V[int(self.h_idx[self.step_of[j]])] / self.segments
            xa, xb, xm = V[a:a + 7], V[b:b + 7], V[m:m + 7]
            add(xm - (0.5 * (xa + xb) + h / 8.0 * (f_at[a] - f_at[b])), 0.0, 0.0)
            add(xb - xa - h / 6.0 * (f_at[a] + 4.0 * f_at[m] + f_at[b]), 0.0, 0.0)
            J += h / 6.0 * (run_cost(a) + 4.0 * run_cost(m) + run_cost(b))
        J += o.S / self.segments * ca.sumsqr(V[self.h_idx])
        if o.uniform_steps and self.N > 1:
            hs, r = V[self.h_idx], self.ratios
            add(r[:-1] * hs[1:] - r[1:] * hs[:-1], 0.0, 0.0)
        eN = V[int(self.node0[-1]):int(self.node0[-1]) + 7] - xt
        terminal = ca.bilin(Qd, eN, eN)
        self.rows = {}
        return J + terminal, ca.vertcat(*g), np.array(lbg), np.array(ubg), terminal

    def fill_lifted(self, v: np.ndarray, w: np.ndarray) -> np.ndarray:
        return v.copy()  # nothing lifted


    def _solution(self, v: np.ndarray, res: Any, status: str, stats: dict, cpu: float,
                  x0: np.ndarray, warm: bool, accept: bool = False) -> O.OCPSolution:
        return O.OCPSolution(
            status=status, success=accept or status in O.SUCCESS, iterations=int(stats.get("iter_count", -1)),
            cpu_s=cpu, objective=float(res["f"]), terminal_cost=float(self.terminal_fn(v, self.target(x0))),
            X=np.stack([v[i:i + 7] for i in self.node0]), U=v[self.node0 + 7],
            Xm=np.stack([v[i:i + 7] for i in self.mid0]), Um=v[self.mid0 + 7],
            h=v[self.h_idx][self.step_of] / self.segments, primal=v, lam_g=np.asarray(res["lam_g"]).ravel(),
            lam_x=np.asarray(res["lam_x"]).ravel(), x0=x0, warm=warm)


class UnliftedCompiledOCP(UnliftedOCP):
    """The un-lifted NLP with the whole point model compiled: F(x, u; W) = f(x, u, A(Z(x); W))
    as one C function with its forward, reverse and forward-over-reverse derivatives, called
    once per collocation point (the composite call node the issue proposes), instead of A
    alone compiled and Z, f interpreted in CasADi's SX graph."""

    def _graph(self, V: Any, W: Any, xt: Any, aero: Any) -> tuple[Any, Any, np.ndarray, np.ndarray, Any]:
        p = self.task.glider
        xu, Ws = ca.SX.sym("xu", N_POINT), ca.SX.sym("w", self.n_w)
        fl = gl.wing_flow(p, xu[:7], O.CASADI)
        c = self.aero_fn(ca.vertcat(fl.alpha, ca.log10(gl.reynolds(p, fl.speed, p.c_w))), Ws)
        f = ca.vertcat(*gl.dynamics(p, xu[:7], xu[7], (c[0], c[1], c[2]), O.CASADI))
        diff = {"is_diff_in": [True, False]}
        point = ca.Function("glider_point", [xu, Ws], [f], diff)
        adjoint = point.reverse(1)
        F = compiled.compiled(point, [point.forward(1), adjoint, adjoint.forward(1)], diff)
        self._point_dynamics = F
        return super()._graph(V, W, xt, aero)

    def _dynamics_at(self, x: Any, u: Any, W: Any) -> Any:
        return self._point_dynamics(ca.vertcat(x, u), W)


def nlp_size(ocp: O.GliderOCP) -> dict[str, int]:
    """Variables, constraints and the nonzeros of the constraint Jacobian and Hessian (upper triangle)."""
    s = ocp._solver(False)
    return {"variables": ocp.n_x, "constraints": len(ocp.lbg),
            "jac_nnz": s.get_function("nlp_jac_g").sparsity_out(1).nnz(),
            "hess_nnz": s.get_function("nlp_hess_l").sparsity_out(0).nnz()}


def split(ocp: O.GliderOCP, warm: bool, total: float) -> dict[str, float]:
    """CPU s of the last solve (`total`, the solve's process time) by CasADi's counters: the
    derivative calls, and the rest (IPOPT's own work: its linear algebra, MUMPS above all)."""
    st = ocp._solver(warm).stats()
    deriv = sum(float(st.get(f"t_proc_{k}", 0.0)) for k in DERIVATIVES)
    hess = float(st.get("t_proc_nlp_hess_l", 0.0))
    return {"hess": hess, "other_derivatives": deriv - hess, "linear_algebra": total - deriv}


def row(label: str, state: int, kind: str, sol: O.OCPSolution, parts: dict[str, float]) -> str:
    per = 1e3 * sol.cpu_s / max(sol.iterations, 1)
    return (f"| {label} | {state} | {kind} | {sol.status[:18]} | {sol.iterations} | {sol.cpu_s:.2f} | {per:.0f} | "
            f"{parts['hess']:.2f} | {parts['other_derivatives']:.2f} | {parts['linear_algebra']:.2f} | "
            f"{sol.terminal_cost:.5f} |")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--tasks", nargs="+", default=["perching", "landing"])
    ap.add_argument("--step", type=float, default=0.25, help="design step, in units of SEARCH_SPREAD")
    ap.add_argument("--states", nargs="+", type=int, default=None, help="initial states (1-based; default all)")
    ap.add_argument("--out", default="reports")
    a = ap.parse_args()
    rng = np.random.default_rng(0)
    lines = ["# Lifted against un-lifted NLP (issue #23, lever 1)", "",
             f"Command: `.venv/bin/python -P benchmarks/studies/unlifted_nlp.py --tasks {' '.join(a.tasks)} --step {a.step}"
             + (f" --states {' '.join(map(str, a.states))}" if a.states else "") + "`"
             f" ({time.strftime('%Y-%m-%d %H:%M %Z')}). NACA 4412 cold, then a warm re-solve one search step away "
             f"({a.step} x SEARCH_SPREAD). CPU s; ms/it = CPU per IPOPT iteration; hess / other derivatives / "
             "linear algebra by IPOPT's counters; Phi = terminal cost.", ""]
    for name in a.tasks:
        task = load_task(f"tasks/{name}.toml")
        psi0 = geometry.NACA4412
        psi1 = psi0 + a.step * geometry.SEARCH_SPREAD * rng.standard_normal(psi0.shape)
        W0, W1 = (np.asarray(task_maps(psi, task)[0]).ravel() for psi in (psi0, psi1))
        ocps = {"lifted": O.GliderOCP(task), "un-lifted": UnliftedOCP(task),
                "un-lifted, compiled point": UnliftedCompiledOCP(task)}
        for o in ocps.values():
            o.prepare()
        lines += [f"## {name}", "", "| NLP | variables | constraints | Jacobian nnz | Hessian nnz |",
                  "| --- | ---: | ---: | ---: | ---: |"]
        lines += [f"| {k} | {s['variables']} | {s['constraints']} | {s['jac_nnz']} | {s['hess_nnz']} |"
                  for k, s in ((k, nlp_size(o)) for k, o in ocps.items())]
        lines += ["", "| NLP | state | solve | status | iterations | CPU s | ms/it | hess | other deriv. | "
                  "linear algebra | Phi |", "| --- | ---: | --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
        totals = {k: [0.0, 0] for k in ocps}
        for i, x0 in enumerate(task.ocp.initial_states, 1):
            if a.states and i not in a.states:
                continue
            x0 = np.asarray(x0, dtype=float)
            for label, o in ocps.items():
                cold = o.solve(W0, x0, None)
                lines.append(row(label, i, "cold", cold, split(o, False, cold.cpu_s)))
                if cold.success:
                    warm = o.solve(W1, x0, cold, warm=True)
                    lines.append(row(label, i, "warm", warm, split(o, True, warm.cpu_s)))
                    totals[label][0] += warm.cpu_s
                    totals[label][1] += warm.iterations
                print(lines[-1], flush=True)
        lines += ["", "Warm re-solves, all states: " + "; ".join(
            f"{k} {c:.2f} CPU s in {n} iterations ({1e3 * c / max(n, 1):.0f} ms/it)" for k, (c, n) in totals.items()), ""]
    text = "\n".join(lines) + "\n"
    print(text)
    Path(a.out).mkdir(parents=True, exist_ok=True)
    (Path(a.out) / "unlifted_nlp.md").write_text(text)


if __name__ == "__main__":
    main()
