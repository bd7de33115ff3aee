"""The task's OCP under a wing model given as batched functions: NeuralFoil itself, or a fit.

`GliderOCP` holds the wing's surrogate as a CasADi graph (a compiled call node per collocation
point). A model that is not a CasADi graph, NeuralFoil's network above all, enters here
instead: the same lifted NLP (same variables, constraints, bounds and costs, so any
`OCPSolution` of the task's OCP is a warm start, primal and multipliers), with the lifting
constraint c_i = A(z_i) replaced by c_i = R(z_i), R evaluated for all P collocation points
at once by a `PointModel` (`codesign.aero.aerodynamics`: batched JAX).

IPOPT needs, besides g, the Jacobian of g and the Hessian of the Lagrangian. The NLP is split
into the part without the wing model (the task's expressions with A = 0, differentiated by
CasADi once) and the model's part, which only touches the lifting rows and the z columns:

    g      = g_0(v)      - S R(Z(v))                       S: the lifting rows
    dg/dv  = dg_0/dv     - S dR/dZ                         3 x 2 blocks, one per point
    H      = H_0(v, lam) - sum_i d2(lam_c,i . R(z_i))/dz2   2 x 2 blocks, one per point

and the three model terms come from CasADi callbacks into the PointModel, with their sparsity
declared (the blocks), so IPOPT's KKT system has the task OCP's pattern. The Hessian must be
the model's own: with the screening fit's curvature in place of NeuralFoil's (the fixed point is
the same KKT point), IPOPT did not converge in 650-770 iterations on perching state 1 of the
committed nested-sqp design, where the exact Hessian takes 53 (NOTES, "Reference aerodynamics").

Nothing here knows about designs, NeuralFoil or the clock: the model is an argument of `solve`.
"""

from __future__ import annotations

import time
from typing import Any, Protocol

import casadi as ca
import numpy as np

from . import interrupt
from .ocp import IPOPT_WARM, GliderOCP, OCPSolution


class BatchedModel(Protocol):
    """What `ModelOCP.solve` needs of a wing model (`codesign.aero.aerodynamics.PointModel`)."""

    name: str

    def values(self, Z: np.ndarray) -> np.ndarray: ...
    def jacobians(self, Z: np.ndarray) -> tuple[np.ndarray, np.ndarray]: ...
    def hessians(self, Z: np.ndarray, lam: np.ndarray) -> np.ndarray: ...
    #: optional: (values (P, 3), Jacobians (P, 3, 2), Hessians (P, 3, 2, 2)) in one pass, or None
    second_order: Any


def _ccs(nrow: int, ncol: int, rows: np.ndarray, cols: np.ndarray) -> tuple[ca.Sparsity, np.ndarray]:
    """The sparsity of the (row, col) entries and the permutation putting values given in
    that entry order into CasADi's column-major nonzero order."""
    rows, cols = np.asarray(rows).ravel(), np.asarray(cols).ravel()
    order = np.lexsort((rows, cols))
    return ca.Sparsity.triplet(nrow, ncol, rows[order].tolist(), cols[order].tolist()), order


class _ModelTerm(ca.Callback):
    """One of the three model terms (value, Jacobian, Hessian) as a CasADi function of the
    NLP's variables v (and the constraint multipliers, for the Hessian)."""

    def __init__(self, owner: "ModelOCP", kind: str):
        ca.Callback.__init__(self)
        self.owner, self.kind = owner, kind
        self.construct(f"wing_model_{kind}", {"enable_fd": False})

    def get_n_in(self) -> int:
        return 2 if self.kind == "hessian" else 1

    def get_n_out(self) -> int:
        return 1

    def get_sparsity_in(self, i: int) -> ca.Sparsity:
        return ca.Sparsity.dense(self.owner.ocp.n_x if i == 0 else self.owner.n_g, 1)

    def get_sparsity_out(self, i: int) -> ca.Sparsity:
        return self.owner.sparsity[self.kind]

    def has_jacobian(self) -> bool:
        return self.kind == "value"  # CasADi builds a gradient of g at set-up; IPOPT gets ours

    def get_jacobian(self, name: str, inames: list[str], onames: list[str], opts: dict) -> ca.Function:
        v = ca.MX.sym("v", self.owner.ocp.n_x)
        out = ca.MX.sym("out", self.owner.sparsity["value"])
        return ca.Function(name, [v, out], [self.owner.terms["jacobian"](v)], inames, onames, opts)

    def eval(self, args: list[ca.DM]) -> list[ca.DM]:
        return [self.owner.evaluate(self.kind, np.asarray(args[0]).ravel(),
                                    None if len(args) < 2 else np.asarray(args[1]).ravel())]


class ModelOCP:
    """The task's lifted OCP (`ocp`, same layout) with the wing's coefficients given by a
    batched model. Build once per task (about the cost of one of GliderOCP's solvers);
    `solve(model, x0, start)` per design, state and model."""

    def __init__(self, ocp: GliderOCP, max_cpu_time: float | None = None):
        self.ocp = ocp
        self.max_cpu_time = max_cpu_time or ocp.task.ocp.max_cpu_time
        self.points = np.array(sorted(np.concatenate([ocp.node0, ocp.mid0])))
        P = len(self.points)
        self.z_idx = self.points[:, None] + 8 + np.arange(2)[None]   # (P, 2): alpha, log10 Re
        self.c_idx = self.points[:, None] + 10 + np.arange(3)[None]  # (P, 3): CL, CD, CM
        self.c_rows = ocp.rows["lift_c"].reshape(P, 3)
        self.n_g = len(ocp.lbg)
        self.model: BatchedModel | None = None
        #: the model's last second-order pass: (Z's bytes, values, Jacobians, Hessian tensor)
        self._second: tuple[bytes, np.ndarray, np.ndarray, np.ndarray] | None = None
        self.calls: dict[str, int] = {}
        self.cpu: dict[str, float] = {}
        sp_v, self._ord_v = _ccs(self.n_g, 1, self.c_rows, np.zeros_like(self.c_rows))
        jr = np.repeat(self.c_rows[:, :, None], 2, axis=2)
        jc = np.repeat(self.z_idx[:, None, :], 3, axis=1)
        sp_j, self._ord_j = _ccs(self.n_g, ocp.n_x, jr, jc)
        a, r = self.z_idx[:, 0], self.z_idx[:, 1]
        sp_h, self._ord_h = _ccs(ocp.n_x, ocp.n_x, np.stack([a, a, r], 1), np.stack([a, r, r], 1))
        self.sparsity = {"value": sp_v, "jacobian": sp_j, "hessian": sp_h}
        self.terms: dict[str, _ModelTerm] = {}
        for kind in ("jacobian", "value", "hessian"):
            self.terms[kind] = _ModelTerm(self, kind)
        self._solver = self._build()

    # ------------------------------------------------------------------ the NLP
    def _build(self) -> Any:
        ocp = self.ocp
        V, W, xt = ocp._V, ocp._W, ocp._xt
        f0, g0, *_ = ocp._graph(V, W, xt, lambda zv: ca.SX.zeros(3))  # the wing model left out
        lam_f, lam_g = ca.SX.sym("lam_f"), ca.SX.sym("lam_g", self.n_g)
        # a parametric mesh's ratios follow x_target in p (`GliderOCP.parameters`)
        par = [xt, *ocp.mesh_symbols]
        F0 = ca.Function("f0", [V, *par], [f0])
        G0 = ca.Function("g0", [V, *par], [g0])
        J0 = ca.Function("jac_g0", [V, *par], [ca.jacobian(g0, V)])
        H0 = ca.Function("hess_l0", [V, *par, lam_f, lam_g],
                         [ca.triu(ca.hessian(lam_f * f0 + ca.dot(lam_g, g0), V)[0])])
        n_xt = len(ocp.task.ocp.x_target)
        n_r = ocp.mesh_symbols[0].shape[0] if ocp.mesh_symbols else 0
        v, p = ca.MX.sym("x", ocp.n_x), ca.MX.sym("p", ocp.n_w + n_xt + n_r)
        lf, lg = ca.MX.sym("lam_f"), ca.MX.sym("lam_g", self.n_g)
        args = [p[ocp.n_w:ocp.n_w + n_xt]] + ([p[ocp.n_w + n_xt:]] if n_r else [])
        g = G0(v, *args) - self.terms["value"](v)
        jac_g = ca.Function("nlp_jac_g", [v, p], [g, J0(v, *args) - self.terms["jacobian"](v)],
                            ["x", "p"], ["g", "jac_g_x"])
        hess = ca.Function("nlp_hess_l", [v, p, lf, lg], [H0(v, *args, lf, lg) - self.terms["hessian"](v, lg)],
                           ["x", "p", "lam_f", "lam_g"], ["hess_gamma_x_x"])
        o = ocp.task.ocp
        ipopt = {"print_level": 0, "sb": "yes", "max_iter": o.max_iter, "tol": o.tol,
                 "max_cpu_time": self.max_cpu_time, **IPOPT_WARM}
        # p carries the task OCP's [W, x_target (, ratios)] layout (W unused): the same parameter vector fits both
        return ca.nlpsol("model_ocp", "ipopt", {"x": v, "p": p, "f": F0(v, *args), "g": g},
                         {"ipopt": ipopt, "print_time": False, "error_on_fail": False, "show_eval_warnings": False,
                          "jac_g": jac_g, "hess_lag": hess, "calc_lam_p": False})

    def evaluate(self, kind: str, v: np.ndarray, lam_g: np.ndarray | None) -> ca.DM:
        """The model term `kind` at the NLP point v (the callbacks' work). IPOPT asks for the
        Jacobian and then the Hessian at each new iterate: with a model that gives both in one
        pass (`second_order`: values, Jacobians and the Hessian tensor), the Jacobian's call makes
        it and the Hessian at the same point contracts it with the multipliers (and the values
        there are its values), so the network runs once per iterate for its derivatives."""
        t0 = time.process_time()
        Z = v[self.z_idx]
        key = Z.tobytes()
        kept = self._second if self._second is not None and self._second[0] == key else None
        if kind == "value":
            nz, order = (kept[1] if kept is not None else self.model.values(Z)), self._ord_v
        elif kind == "jacobian":
            if kept is None and getattr(self.model, "second_order", None) is not None:
                kept = self._second = (key, *self.model.second_order(Z))
            nz, order = (kept[2] if kept is not None else self.model.jacobians(Z)[1]), self._ord_j
        else:
            lam = lam_g[self.c_rows]
            if kept is None and getattr(self.model, "second_order", None) is not None:
                kept = self._second = (key, *self.model.second_order(Z))
            H = np.einsum("pk,pkij->pij", lam, kept[3]) if kept is not None else self.model.hessians(Z, lam)
            nz, order = np.stack([H[:, 0, 0], H[:, 0, 1], H[:, 1, 1]], axis=1), self._ord_h
        self.calls[kind] = self.calls.get(kind, 0) + 1
        self.cpu[kind] = self.cpu.get(kind, 0.0) + time.process_time() - t0
        return ca.DM(self.sparsity[kind], np.asarray(nz, dtype=float).ravel()[order])

    # ------------------------------------------------------------------ solve
    def solve(self, model: BatchedModel, x0: np.ndarray, start: OCPSolution,
              mesh: np.ndarray | None = None) -> OCPSolution:
        """Solve from `start` (a converged solution of this task's OCP under any model, on this
        NLP's mesh: its primal, with c re-evaluated from `model` at its z, and its multipliers)
        for initial state x0 (7,). `mesh`: the interval ratios of a parametric-mesh OCP
        (`GliderOCP.on`). The solution's extras name the model and where the CPU went
        (`model_calls`, `model_cpu_s`). A failure is a recorded status, never raised."""
        x0 = np.asarray(x0, dtype=float).ravel()
        if not start.success:
            raise ValueError("a model solve starts from a converged solution")
        ocp = self.ocp if mesh is None else self.ocp.on(mesh)
        if len(start.primal) != ocp.n_x:
            raise ValueError(f"a start of {len(start.primal)} values is not on this NLP's mesh ({ocp.n_x}): "
                             f"transfer it first (ocp.transfer_start)")
        lb, ub = ocp.bounds(x0)
        v0 = np.clip(start.primal.copy(), lb, ub)
        v0[:7] = x0
        self.model, self.calls, self.cpu, self._second = model, {}, {}, None
        v0[self.c_idx] = model.values(v0[self.z_idx])
        p = ocp.parameters(np.zeros(ocp.n_w), x0)
        t0 = time.process_time()
        try:
            res = self._solver(x0=v0, lam_g0=start.lam_g, lam_x0=start.lam_x, p=p, lbx=lb, ubx=ub,
                               lbg=ocp.lbg, ubg=ocp.ubg)
            stats = self._solver.stats()
            status = str(stats.get("return_status", "unknown"))
        except RuntimeError as exc:
            interrupt.check()
            return ocp._failed(x0, f"exception: {exc}", time.process_time() - t0)
        finally:
            self.model, self._second = None, None
        interrupt.check()
        cpu = time.process_time() - t0
        v = np.asarray(res["x"]).ravel()
        if not np.all(np.isfinite(v)):
            return ocp._failed(x0, f"{status} (non-finite solution)", cpu)
        sol = ocp._solution(v, res, status, stats, cpu, x0, True)
        sol.extras.update(model=model.name, model_calls=dict(self.calls),
                          model_cpu_s={k: round(c, 3) for k, c in self.cpu.items()})
        return sol

    def mismatch(self, model: BatchedModel, sol: OCPSolution) -> float:
        """max_i |c_i - R(z_i)| of a solution: how exactly its lifted coefficients are the model's."""
        return float(np.max(np.abs(model.values(sol.primal[self.z_idx]) - sol.primal[self.c_idx])))
