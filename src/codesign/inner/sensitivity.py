"""Implicit differentiation of an OCP solution: dPhi/dw from IPOPT's KKT point.

At a solution (v*, lambda*) the KKT residual F(v, lambda; w) = [grad_v L; g_A] = 0, with L the
Lagrangian and g_A the active constraints: every equality, the inequalities and variable
bounds whose multiplier is nonzero (strictly active), inactive ones dropped. Then

    dPhi/dw = -s^T dF/dw,    K s = [grad_v Phi; 0],    K = [[H, A^T], [A, 0]]  (symmetric),

a single adjoint (vector-Jacobian) solve: the sensitivity matrix dv/dw is never formed.
Active means clearly active (`strictly_active`: multiplier/distance > CLEAR_RATIO = 1e6),
inactive means the inverse; a weakly active bound in between keeps the barrier's curvature lam/distance
(`barrier_weights`), i.e. we differentiate the interior-point solution IPOPT returns.
Three linear solvers for the same K:

- ``sparse`` (the default): a general sparse LU (SuperLU, COLAMD ordering) of K;
- ``banded``: K permuted by reverse Cuthill-McKee, which recovers the stage-wise chain of the
  horizon, is banded with a bandwidth set by one collocation interval, independent of N;
  LAPACK's banded LU then costs O(N b^2): linear in the horizon, the same complexity as the
  structure-exploiting recursion of Xu et al. 2023 (IDOC);
- ``dense``: a dense LU, the O(N^3) baseline.

At the task files' 200 intervals (K of 10,150 rows, bandwidth 194 after the permutation)
the sparse LU takes 0.07 CPU s per state against the banded LU's 0.22 s (measured side by
side on perching, NACA 4412), so it is the default; both agree to 1e-10.

Only the lifting constraints c = A(z; w) depend on w; s^T dF/dw is one reverse-mode product.

The same K, at new coefficients, gives the **tracker** of an inexact nested method
(`OCPSensitivity.newton_step` / `track`, issue #23): proximal Newton steps of F from the last
KKT point towards the new design's, kept once the point is feasible, instead of an IPOPT
re-solve (which, restarted from a point the design change made infeasible, needs tens of
iterations to regain feasibility on two of perching's states).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace

import casadi as ca
import numpy as np
import scipy.linalg
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from scipy.sparse.csgraph import reverse_cuthill_mckee

from .ocp import GliderOCP, OCPSolution



DUAL_REGULARISATION = 1e-10


#: multiplier/distance above this: a bound is active (an equality); below its inverse: inactive;
#: in between it keeps the barrier's curvature. At IPOPT's solutions the ratio is about
#: lam^2/mu, and NACA 4412's solutions hold 1 to 180 bounds per state between 1e4 and 1e6:
#: fixing those as equalities differentiated a problem IPOPT did not solve. Per-state
#: directional derivatives in w space against central differences of precise solves (NACA
#: 4412, both tasks' meshes, reports/NOTES.md "Active-set threshold"): at 1e4 the worst state
#: was off by 3.0e-4 (perching) and 1.1e-3 (landing) at tol 1e-10, and by 0.13 and 6.7e-3 at
#: the task tol 1e-6; at 1e6 by 3.3e-5 and 1.6e-4 (1e-10), and by 2.2e-2 (perching's state 2,
#: the same at every threshold from 1e5: the tol's own error) and 2.2e-4 (1e-6). Above 1e6
#: the barrier's curvature (up to 1e10) spoils the conditioning: landing's worst state grows
#: to 3.9e-4 at 1e8 and 4.0e-4 at 1e10.
CLEAR_RATIO = 1e6


def complementarity_ratio(lam: np.ndarray, value: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """|multiplier| / distance to the nearer bound, and that distance. At IPOPT's solution
    |lam| * distance ~ mu, so the ratio is huge for active bounds and tiny for inactive ones."""
    dist = np.minimum(np.abs(value - lo), np.abs(hi - value))
    return np.abs(lam) / np.maximum(dist, 1e-300), dist


def strictly_active(lam: np.ndarray, value: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Bounds that are clearly active (ratio above CLEAR_RATIO): treated as equalities."""
    return complementarity_ratio(lam, value, lo, hi)[0] > CLEAR_RATIO


def barrier_weights(lam: np.ndarray, value: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Curvature lam / distance that the interior-point barrier adds for bounds neither
    clearly active nor clearly inactive (weakly active, degenerate); 0 elsewhere. Keeping it
    differentiates the barrier problem's solution, which is what IPOPT returns, where a hard
    active/inactive choice would pick one side of a kink."""
    ratio, _ = complementarity_ratio(lam, value, lo, hi)
    return np.where((ratio <= CLEAR_RATIO) & (ratio >= 1.0 / CLEAR_RATIO), ratio, 0.0)


class SparseFunction:
    """A CasADi Function evaluated on numpy arrays into scipy sparse matrices, each output's
    (row, col) pattern computed once: converting CasADi's sparse outputs entry by entry
    costs more than evaluating them."""

    def __init__(self, fn: ca.Function):
        self.fn = fn  # kept alive: the buffer below evaluates it
        self.patterns = []
        for i in range(fn.n_out()):
            sp_i = fn.sparsity_out(i)
            rows, cols = sp_i.get_triplet()
            self.patterns.append((np.asarray(rows), np.asarray(cols), sp_i.shape))
        self._buf, self._eval = fn.buffer()  # zero-copy evaluation on numpy arrays
        self._out = [np.zeros(fn.nnz_out(i)) for i in range(fn.n_out())]
        for i, o in enumerate(self._out):
            self._buf.set_res(i, memoryview(o))

    def __call__(self, *args: np.ndarray | float) -> list[sp.csc_matrix]:
        keep = [np.ascontiguousarray(np.atleast_1d(a), dtype=float) for a in args]
        for i, a in enumerate(keep):
            self._buf.set_arg(i, memoryview(a))
        self._eval()
        return [sp.csc_matrix((o.copy(), (r, c)), shape=shape) for (r, c, shape), o in zip(self.patterns, self._out)]


@dataclass
class Sensitivity:
    """dPhi/dw of one OCP solution and how long the solve took."""

    grad_w: np.ndarray
    cpu_s: float
    n_active_bounds: int
    kkt_size: int
    method: str


class OCPSensitivity:
    """The functions the KKT system needs, once per GliderOCP: IPOPT's own Hessian of the
    Lagrangian and constraint Jacobian (already built with the warm solver), the terminal
    cost's gradient, and one vector-Jacobian product for the w-derivative of the KKT
    residual, s^T dF/dw = d/dw (a^T grad_v L + b^T g) with (a, b) the adjoint's blocks. The
    full Jacobian dF/dw (n_v x n_w, 0.6 M nonzeros on the task meshes) is never built: that
    build alone cost 193 CPU s and 6 GB at 200 intervals, and its evaluation 0.2 s per state."""

    def __init__(self, ocp: GliderOCP):
        self.ocp = ocp
        nlp = ocp.nlp_inline  # the surrogate inlined: IPOPT's graph does not differentiate in W
        v, p, f, g = nlp["x"], nlp["p"], nlp["f"], nlp["g"]
        self._hess = SparseFunction(ocp.nlp_function("nlp_hess_l"))  # (v, p, lam_f, lam_g) -> triu(H)
        self._jac_g = SparseFunction(ocp.nlp_function("nlp_jac_g"))  # (v, p) -> (g, dg/dv)
        self._grad_f = SparseFunction(ocp.nlp_function("nlp_grad_f"))  # (v, p) -> (f, df/dv)
        #: (g, dg/dv, active bound indices) of the last `_system`: the Newton step's residual reuses them
        self._last: tuple[np.ndarray, sp.csc_matrix, np.ndarray] | None = None
        self._terminal_grad = ca.Function("terminal_grad", [v, p], [ca.densify(ca.gradient(ocp.terminal, v))])
        lam = ca.SX.sym("lam", g.shape[0])
        a, b = ca.SX.sym("a", v.shape[0]), ca.SX.sym("b", g.shape[0])
        residual = ca.dot(a, ca.gradient(f + ca.dot(lam, g), v)) + ca.dot(b, g)
        self._residual_vjp = ca.Function("residual_vjp", [v, p, lam, a, b],
                                         [ca.densify(ca.gradient(residual, p[: ocp.n_w]))])

    # ------------------------------------------------------------------ system
    def _system(self, sol: OCPSolution, p: np.ndarray) -> tuple[sp.csc_matrix, np.ndarray, np.ndarray]:
        """K, the adjoint right-hand side and the active constraint rows at a solution."""
        o = self.ocp
        triu = self._hess(sol.primal, p, 1.0, sol.lam_g)[0]
        H = triu + sp.triu(triu, k=1).T
        g_val, J = self._jac_g(sol.primal, p)
        g_val = g_val.toarray().ravel()
        gphi = np.asarray(self._terminal_grad(sol.primal, p)).ravel()
        eq = np.isclose(o.lbg, o.ubg)
        active_g = eq | strictly_active(sol.lam_g, g_val, o.lbg, o.ubg)
        lb, ub = o.bounds(sol.x0)
        fixed = np.isclose(lb, ub)
        active_x = fixed | strictly_active(sol.lam_x, sol.primal, lb, ub)
        sigma_x = np.where(active_x, 0.0, barrier_weights(sol.lam_x, sol.primal, lb, ub))
        sigma_g = np.where(active_g, 0.0, barrier_weights(sol.lam_g, g_val, o.lbg, o.ubg))
        H = H + sp.diags(sigma_x)
        if np.any(sigma_g):
            H = H + (J.T @ sp.diags(sigma_g) @ J)
        H = H.tocsc()
        rows_g = np.flatnonzero(active_g)
        rows_x = np.flatnonzero(active_x)
        self._last = (g_val, J, rows_x)
        E = sp.csc_matrix((np.ones(rows_x.size), (np.arange(rows_x.size), rows_x)), shape=(rows_x.size, o.n_x))
        A = sp.vstack([J[rows_g], E]).tocsc()
        # -delta on the dual block, as IPOPT regularises its own KKT systems: it keeps K
        # nonsingular when the active constraints are linearly dependent (e.g. phi at its
        # bound at both ends and the midpoint of an interval with both u's at theirs), and
        # changes a well-posed gradient only at the 1e-10 level.
        reg = -DUAL_REGULARISATION * sp.identity(A.shape[0], format="csc")
        K = sp.bmat([[H, A.T], [A, reg]]).tocsc()
        rhs = np.concatenate([gphi, np.zeros(A.shape[0])])
        return K, rhs, rows_g

    # ------------------------------------------------------------------- solve
    def gradient(self, sol: OCPSolution, w: np.ndarray, method: str = "sparse") -> Sensitivity:
        """dPhi/dw (n_w,) of the terminal cost at the solution `sol` for coefficients w."""
        if not sol.success:
            raise ValueError(f"no sensitivity of a failed solve ({sol.status})")
        t0 = time.process_time()
        o = self.ocp
        p = np.concatenate([np.asarray(w, dtype=float).ravel(), o.target(sol.x0)])
        K, rhs, rows_g = self._system(sol, p)
        if method == "dense":
            s = scipy.linalg.solve(K.toarray(), rhs, assume_a="sym")
        elif method == "sparse":
            s = spla.splu(K, permc_spec="COLAMD").solve(rhs)
        elif method == "banded":
            s = banded_solve(K, rhs)
        else:
            raise ValueError(f"unknown method {method!r}: banded, sparse or dense")
        # dF/dw = [d(grad_v L)/dw; dg_A/dw; 0] (bounds do not depend on w): -s^T dF/dw is one
        # vector-Jacobian product with s's primal block and its active-constraint block
        b = np.zeros(o.lbg.size)
        b[rows_g] = s[o.n_x:o.n_x + rows_g.size]
        grad = -np.asarray(self._residual_vjp(sol.primal, p, sol.lam_g, s[:o.n_x], b)).ravel()
        return Sensitivity(grad, time.process_time() - t0, int(K.shape[0] - o.n_x - rows_g.size),
                           int(K.shape[0]), method)

    # ------------------------------------------------------------------ tracking
    def newton_step(self, sol: OCPSolution, w: np.ndarray, prox: float = 0.0,
                    feasible_to: float | None = None) -> OCPSolution:
        """One Newton step of the KKT system from the KKT point `sol` (of other coefficients)
        towards the solution for coefficients w (n_w,), on `sol`'s active set: the tracker of
        an inexact nested method (issue #23), the predictor-corrector of parametric NLP
        path-following (one real-time iteration). With r = [grad_v L; g_A - b_A] at (v, lambda;
        w), L = f + lam_g^T g + lam_x^T v, the same K as the adjoint's (H with the weak
        bounds' barrier curvature, A the active constraints' and bounds' rows):

            K [dv; dlambda_A] = -r,   v <- v + dv,  lambda_A <- lambda_A + dlambda_A,

        then v clipped into the bounds. `prox` > 0 adds prox I to H (a proximal step: along
        the objective's flat valley, where K is nearly singular, a plain Newton step jumps by
        metres and diverges; measured in NOTES "Evaluations cheaper (issue #23)"). The
        returned solution (status "Newton_Step") has success True when every constraint and
        bound holds to `feasible_to` (default: the task's `tol`) at the new point
        (`GliderOCP.violation`), so a caller knows whether it tracks; its objective and
        terminal cost are the new point's. Raises ValueError from a failed `sol`."""
        if not sol.success:
            raise ValueError(f"no Newton step from a failed solve ({sol.status})")
        t0 = time.process_time()
        o = self.ocp
        w = np.asarray(w, dtype=float).ravel()
        p = np.concatenate([w, o.target(sol.x0)])
        v = sol.primal
        K, _, rows_g = self._system(sol, p)
        if prox:  # a proximal term on the primal block: short steps along the objective's flat valley
            K = (K + sp.diags(np.concatenate([np.full(o.n_x, prox), np.zeros(K.shape[0] - o.n_x)]))).tocsc()
        g_val, J, rows_x = self._last  # at (v, p), evaluated by `_system`
        grad_f = self._grad_f(v, p)[1].toarray().ravel()
        lb, ub = o.bounds(sol.x0)
        # each active row's target: its bound (an equality's lbg = ubg; an active inequality's nearer side)
        b_g = np.where(np.abs(g_val - o.lbg) <= np.abs(o.ubg - g_val), o.lbg, o.ubg)[rows_g]
        b_x = np.where(np.abs(v - lb) <= np.abs(ub - v), lb, ub)[rows_x]
        r = np.concatenate([grad_f + J.T @ sol.lam_g + sol.lam_x, g_val[rows_g] - b_g, v[rows_x] - b_x])
        step = spla.splu(K, permc_spec="COLAMD").solve(-r)
        v_step = v + step[:o.n_x]
        v_new = np.clip(v_step, lb, ub)
        lam_g, lam_x = sol.lam_g.copy(), sol.lam_x.copy()
        lam_g[rows_g] += step[o.n_x:o.n_x + rows_g.size]
        lam_x[rows_x] += step[o.n_x + rows_g.size:]
        # a bound the step crossed joins the active set of the next step (a tiny multiplier of
        # the blocking side's sign, as the KKT conditions give it: grad f + ... + lam_x = 0)
        crossed = (v_step < lb) & (np.abs(lam_x) < 1e-8)
        lam_x[crossed] = -1e-8
        crossed = (v_step > ub) & (np.abs(lam_x) < 1e-8)
        lam_x[crossed] = 1e-8
        f_new = float(self._grad_f(v_new, p)[0].toarray().ravel()[0])
        res = {"f": f_new, "lam_g": lam_g, "lam_x": lam_x}
        feasible = o.violation(v_new, p, lb, ub) <= (o.task.ocp.tol if feasible_to is None else feasible_to)
        out = o._solution(v_new, res, "Newton_Step", {"iter_count": 1}, time.process_time() - t0, sol.x0,
                          True, accept=feasible)
        out.extras["newton"] = True
        return out

    def track(self, sol: OCPSolution, w: np.ndarray, steps: int, prox: float = 1.0,
              feasible_to: float | None = None) -> tuple[OCPSolution | None, float]:
        """Up to `steps` Newton steps (`newton_step`, proximal weight `prox`) from `sol` towards
        coefficients w, each from the last; the first point feasible to `feasible_to`, or None
        (the steps diverge or run out), and the CPU s spent either way."""
        cpu, cur = 0.0, sol
        for k in range(steps):
            nxt = self.newton_step(cur if cur.success else replace(cur, success=True), w, prox, feasible_to)
            cpu += nxt.cpu_s
            if nxt.success:
                nxt.cpu_s, nxt.iterations = cpu, k + 1
                return nxt, cpu
            if not np.all(np.isfinite(nxt.primal)):
                break
            cur = nxt
        return None, cpu


def banded_solve(K: sp.csc_matrix, rhs: np.ndarray) -> np.ndarray:
    """Solve K x = rhs for a symmetric-pattern K with a banded LU after reverse Cuthill-McKee.

    For a stage-wise OCP the ordering recovers the horizon's chain structure: the bandwidth b
    is set by one collocation interval, not by N, so the cost is O(N b^2)."""
    perm = reverse_cuthill_mckee(K, symmetric_mode=True)
    Kp = K[perm][:, perm].tocoo()
    d = Kp.col - Kp.row
    lo, up = int(max(0, -d.min())), int(max(0, d.max()))
    ab = np.zeros((lo + up + 1, K.shape[0]))
    ab[up + Kp.row - Kp.col, Kp.col] = Kp.data
    x = scipy.linalg.solve_banded((lo, up), ab, rhs[perm], check_finite=False)
    out = np.empty_like(x)
    out[perm] = x
    return out
