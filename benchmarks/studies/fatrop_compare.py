"""fatrop (CasADi's structured interior-point solver) against IPOPT on the same inner OCP.

    .venv/bin/python -P benchmarks/studies/fatrop_compare.py [--task perching] [--state 1] [--reps 3]

fatrop needs stages with explicit dynamics s_j+1 = F(s_j, e_j); Hermite-Simpson's end point is
implicit. `LiftedOCP` lifts it: stage j (one collocation interval) has the state
s_j = (node j's point: x 7, u 1, z 2, c 3; the step h) and the control e_j = (the midpoint's
point, a copy of node j+1's point), and the dynamics are the copy s_j+1 = (e_j's node part, h).
The stage constraints are GliderOCP's: the lifting at node j and the midpoint, hs_mid and
hs_end, the ground constraint; the bounds and the costs are GliderOCP's too. It is the same
NLP in other variables: GliderOCP's optimum mapped into it has the same objective and zero
constraint violation (printed first).

Then, side by side in one process, CPU s (min / median over `--reps`) and iterations:
- warm: from a tight (tol 1e-11) IPOPT optimum for NACA 4412, the solve after a 2 % design
  step (IPOPT with its warm-start options, primal and multipliers; fatrop from the mapped
  primal under three option sets: CasADi's fatrop interface passes no multipliers);
- cold as the Evaluator does it: IPOPT solves the coarse mesh levels from the glide, then the
  task's mesh is solved from the refined primal by each solver.
"dX" is max |X - X_ref| over the node states against a tight solve of the same design.
"""

from __future__ import annotations

import argparse
import time
from typing import Any, Callable

import casadi as ca
import numpy as np

from codesign.aero import aerodynamics
from codesign import geometry
from codesign.inner import glider as gl
from codesign.inner.ocp import CASADI, N_POINT, GliderOCP, compiled_point_aero, refine_primal
from codesign.task import load_task

NX, NU = N_POINT + 1, 2 * N_POINT  # stage state (node point, h) and control (midpoint, next node)
STAGE = NX + NU
#: fatrop option sets for the warm solve (the interface has no warm_start_init_point).
FATROP_WARM = {"default": {}, "mu1e-4": {"mu_init": 1e-4, "bound_push": 1e-6, "bound_frac": 1e-6},
               "mu1e-3": {"mu_init": 1e-3, "bound_push": 1e-4, "bound_frac": 1e-4}}


class LiftedOCP:
    """GliderOCP's NLP in fatrop's stage layout [s_0, e_0, s_1, e_1, ..., s_M] (uniform steps)."""

    def __init__(self, ocp: GliderOCP, point_aero: Callable[[Any, Any], Any]):
        if not (ocp.task.ocp.uniform_steps or ocp.N == 1):
            raise ValueError("the lifted layout carries one h: uniform steps only")
        self.ocp, self.task, self.M, self.m = ocp, ocp.task, ocp.M, ocp.segments
        self.n_x = STAGE * self.M + NX
        self.V, self.W, self.xt = ca.SX.sym("v", self.n_x), ca.SX.sym("w", ocp.n_w), ca.SX.sym("xt", 7)
        self._build(point_aero)

    def node(self, j: int) -> int:
        return STAGE * j

    def step(self, j: int) -> int:
        return STAGE * j + N_POINT

    def mid(self, j: int) -> int:
        return STAGE * j + NX

    def next_node(self, j: int) -> int:
        return STAGE * j + NX + N_POINT

    def _build(self, point_aero: Callable[[Any, Any], Any]) -> None:
        p, o = self.task.glider, self.task.ocp
        V, W, xt, M, m = self.V, self.W, self.xt, self.M, self.m
        Qd = ca.diag(ca.DM(o.Q))
        g, lbg, ubg, self.ng = [], [], [], []

        def add(expr: Any, lo: float, hi: float) -> int:
            g.append(expr)
            lbg.extend([lo] * expr.shape[0])
            ubg.extend([hi] * expr.shape[0])
            return expr.shape[0]

        def lifting(i0: int) -> int:
            x, zv, c = V[i0:i0 + 7], V[i0 + 8:i0 + 10], V[i0 + 10:i0 + 13]
            w = gl.wing_flow(p, x, CASADI)
            n = add(zv - ca.vertcat(w.alpha, ca.log10(gl.reynolds(p, w.speed, p.c_w))), 0.0, 0.0)
            n += add(c - point_aero(zv, W), 0.0, 0.0)
            if o.ground:
                n += add(x[1] - p.arm_hinge * ca.sin(x[2]), 0.0, ca.inf)
            return n

        def f(i0: int) -> Any:
            c = V[i0 + 10:i0 + 13]
            return ca.vertcat(*gl.dynamics(p, V[i0:i0 + 7], V[i0 + 7], (c[0], c[1], c[2]), CASADI))

        def run_cost(i0: int) -> Any:
            e = V[i0:i0 + 7] - xt
            return ca.bilin(Qd, e, e) + o.R * V[i0 + 7] ** 2

        J = 0
        for j in range(M):
            a, mi, b, hj = self.node(j), self.mid(j), self.next_node(j), self.step(j)
            nxt = self.node(j + 1)
            add(V[nxt:nxt + NX] - ca.vertcat(V[b:b + N_POINT], V[hj]), 0.0, 0.0)  # dynamics rows first
            n = lifting(a) + lifting(mi)
            h = V[hj] / m
            xa, xb, xm = V[a:a + 7], V[b:b + 7], V[mi:mi + 7]
            fa, fb, fm = f(a), f(b), f(mi)
            n += add(xm - (0.5 * (xa + xb) + h / 8.0 * (fa - fb)), 0.0, 0.0)
            n += add(xb - xa - h / 6.0 * (fa + 4.0 * fm + fb), 0.0, 0.0)
            self.ng.append(n)
            J += h / 6.0 * (run_cost(a) + 4.0 * run_cost(mi) + run_cost(b)) + o.S / m ** 2 * V[hj] ** 2
        self.ng.append(lifting(self.node(M)))
        eN = V[self.node(M):self.node(M) + 7] - xt
        J += ca.bilin(Qd, eN, eN)
        self.lbg, self.ubg = np.array(lbg), np.array(ubg)
        self.nlp = {"x": V, "p": ca.vertcat(W, xt), "f": J, "g": ca.vertcat(*g)}

    def structure(self) -> dict[str, Any]:
        return {"N": self.M, "nx": [NX] * (self.M + 1), "nu": [NU] * self.M + [0], "ng": self.ng}

    def bounds(self, x0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """GliderOCP's bounds in this layout, on each variable once: the copies (h after stage 0,
        the next node in each control) are left free, the dynamics carry the bounds to them."""
        lb, ub = (self.from_glider(b) for b in self.ocp.bounds(x0))
        copies = [self.step(j) for j in range(1, self.M + 1)] + \
            [i for j in range(self.M) for i in range(self.next_node(j), self.next_node(j) + N_POINT)]
        lb[copies], ub[copies] = -np.inf, np.inf
        return lb, ub

    def from_glider(self, v: np.ndarray) -> np.ndarray:
        """A GliderOCP primal vector in this layout."""
        ocp, out = self.ocp, np.zeros(self.n_x)
        for j in range(self.M + 1):
            out[self.node(j):self.node(j) + N_POINT] = v[ocp.node0[j]:ocp.node0[j] + N_POINT]
            out[self.step(j)] = v[ocp.h_idx[ocp.step_of[min(j, self.M - 1)]]]
            if j < self.M:
                out[self.mid(j):self.mid(j) + N_POINT] = v[ocp.mid0[j]:ocp.mid0[j] + N_POINT]
                out[self.next_node(j):self.next_node(j) + N_POINT] = v[ocp.node0[j + 1]:ocp.node0[j + 1] + N_POINT]
        return out

    def nodes(self, v: np.ndarray) -> np.ndarray:
        """Node states, shape (M+1, 7)."""
        return np.stack([v[self.node(j):self.node(j) + 7] for j in range(self.M + 1)])


def row(name: str, runs: list[dict[str, Any]], X_ref: np.ndarray) -> None:
    cpu, r = [x["cpu"] for x in runs], runs[0]
    print(f"{name:28s} ok={all(x['ok'] for x in runs)!s:5} it={r['it']:4d}  CPU s min {min(cpu):5.2f} "
          f"med {np.median(cpu):5.2f}  ms/it {1e3 * min(cpu) / max(1, r['it']):5.1f}  "
          f"objective {r['obj']:.6f}  dX {np.max(np.abs(r['X'] - X_ref)):.1e}", flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--task", default="perching")
    ap.add_argument("--state", type=int, default=1, help="index of the task's initial state (default 1)")
    ap.add_argument("--reps", type=int, default=3)
    a = ap.parse_args()
    task = load_task(a.task)
    o = task.ocp
    ocp = GliderOCP(task)
    ocp.prepare(True)
    x0 = np.asarray(o.initial_states[a.state], dtype=float)
    design2 = geometry.NACA4412 + 0.02 * np.abs(geometry.NACA4412) * np.random.default_rng(0).standard_normal(18)
    design2[17] = geometry.NACA4412[17]
    W, W2 = (np.asarray(aerodynamics.task_maps(task.check_design(d), task)[0]).ravel()
             for d in (geometry.NACA4412, design2))
    point = compiled_point_aero(ocp.aero_fn) or ocp.aero_fn
    L = LiftedOCP(ocp, point)
    lb, ub = L.bounds(x0)
    par = lambda w: np.concatenate([w, ocp.target(x0)])  # noqa: E731

    def fatrop(options: dict[str, Any]) -> Any:
        return ca.nlpsol("fatrop", "fatrop", L.nlp, {
            "structure_detection": "manual", **L.structure(), "print_time": False, "error_on_fail": False,
            "fatrop": {"print_level": 0, "max_iter": o.max_iter, "tolerance": o.tol, **options}})

    def solve_fatrop(S: Any, w: np.ndarray, v0: np.ndarray) -> dict[str, Any]:
        t = time.process_time()
        r = S(x0=np.clip(v0, lb, ub), p=par(w), lbx=lb, ubx=ub, lbg=L.lbg, ubg=L.ubg)
        cpu = time.process_time() - t
        return {"ok": S.stats()["return_status"] == 0, "it": S.stats()["iter_count"], "cpu": cpu,
                "obj": float(r["f"]), "X": L.nodes(np.asarray(r["x"]).ravel())}

    def solve_ipopt(w: np.ndarray, start: Any, warm: bool) -> dict[str, Any]:
        s = ocp.solve(w, x0, start, warm=warm)
        return {"ok": s.success, "it": s.iterations, "cpu": s.cpu_s, "obj": s.objective, "X": s.X}

    ref, ref2 = ocp.solve(W, x0, None, tol=1e-11), ocp.solve(W2, x0, None, tol=1e-11)
    lifted_ref = L.from_glider(ref.primal)
    fg = ca.Function("fg", [L.V, L.nlp["p"]], [L.nlp["f"], L.nlp["g"]])
    f_l, g_l = (np.asarray(v).ravel() for v in fg(lifted_ref, par(W)))
    f_l = float(f_l[0])
    viol = np.max(np.maximum(0, np.maximum(L.lbg - g_l, g_l - L.ubg)))
    print(f"{a.task} state {a.state}, {ocp.M} intervals; lifted NLP {L.n_x} variables, {L.lbg.size} constraints "
          f"(GliderOCP {ocp.n_x}, {ocp.lbg.size})")
    print(f"GliderOCP's optimum (tol 1e-11) in the lifted NLP: objective {f_l:.10f} vs {ref.objective:.10f}, "
          f"max constraint violation {viol:.1e}")
    print("\nwarm, after a 2 % design step, from the tight NACA 4412 optimum:")
    row("IPOPT warm (primal + mult.)", [solve_ipopt(W2, ref, True) for _ in range(a.reps)], ref2.X)
    for name, options in FATROP_WARM.items():
        S = fatrop(options)
        row(f"fatrop {name}", [solve_fatrop(S, W2, lifted_ref) for _ in range(a.reps)], ref2.X)
    print("\ncold as the Evaluator does it: IPOPT on the coarse levels, then the task's mesh by each solver:")
    ladder = [GliderOCP(task.with_overrides(segments=o.segments >> (o.cold_levels - 1 - lv), cold_levels=1))
              for lv in range(o.cold_levels - 1)] + [ocp]
    sol = ladder[0].solve(W, x0, None)
    for coarse, fine in zip(ladder[:-2], ladder[1:-1]):
        sol = fine.solve(W, x0, fine.fill_lifted(refine_primal(coarse, fine, sol.primal), W))
    v_fine = ocp.fill_lifted(refine_primal(ladder[-2], ocp, sol.primal), W)
    row("IPOPT", [solve_ipopt(W, v_fine, False) for _ in range(a.reps)], ref.X)
    S = fatrop({})
    row("fatrop", [solve_fatrop(S, W, L.from_glider(v_fine)) for _ in range(a.reps)], ref.X)


if __name__ == "__main__":
    main()
