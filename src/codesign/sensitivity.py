"""Implicit differentiation of an OCP solution: dPhi/dw from IPOPT's KKT point.

At a solution (v*, lambda*) the KKT residual F(v, lambda; w) = [grad_v L; g_A] = 0, with L the
Lagrangian and g_A the active constraints: every equality, the inequalities and variable
bounds whose multiplier is nonzero (strictly active), inactive ones dropped. Then

    dPhi/dw = -s^T dF/dw,    K s = [grad_v Phi; 0],    K = [[H, A^T], [A, 0]]  (symmetric),

a single adjoint (vector-Jacobian) solve: the sensitivity matrix dv/dw is never formed.
Active means clearly active (`strictly_active`: multiplier/distance > 1e4), inactive means
the inverse; a weakly active bound in between keeps the barrier's curvature lam/distance
(`barrier_weights`), i.e. we differentiate the interior-point solution IPOPT returns.
Three linear solvers for the same K:

- ``banded`` (the method): K permuted by reverse Cuthill-McKee, which recovers the stage-wise
  chain of the horizon, is banded with a bandwidth set by one collocation interval,
  independent of N; LAPACK's banded LU then costs O(N b^2): linear in the horizon, the same
  complexity as the structure-exploiting recursion of Xu et al. 2023 (IDOC);
- ``sparse``: a general sparse LU (SuperLU) of K, the second path to compare with;
- ``dense``: a dense LU, the O(N^3) baseline.

Only the lifting constraints c = A(z; w) depend on w, so dF/dw is cheap and sparse.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import casadi as ca
import numpy as np
import scipy.linalg
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from scipy.sparse.csgraph import reverse_cuthill_mckee

from .ocp import GliderOCP, OCPSolution



DUAL_REGULARISATION = 1e-10


CLEAR_RATIO = 1e4  # multiplier/distance above this: active; below its inverse: inactive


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


class _SparseOutputs:
    """A CasADi Function returning sparse matrices as one dense vector of their nonzeros,
    with each matrix's (row, col) pattern computed once: converting CasADi's sparse outputs
    entry by entry costs more than evaluating them."""

    def __init__(self, name: str, inputs: list, outputs: list):
        self.patterns = []
        nzs = []
        for m in outputs:
            rows, cols = m.sparsity().get_triplet()
            self.patterns.append((np.asarray(rows), np.asarray(cols), m.shape))
            nzs.append(ca.vertcat(*m.nonzeros()) if m.nnz() else ca.SX(0, 1))
        self.sizes = np.cumsum([0] + [int(n.numel()) for n in nzs])
        self.fn = ca.Function(name, inputs, [ca.vertcat(*nzs)])
        self._buf, self._eval = self.fn.buffer()  # zero-copy evaluation on numpy arrays
        self._out = np.zeros(int(self.sizes[-1]))
        self._buf.set_res(0, memoryview(self._out))

    def __call__(self, *args: np.ndarray) -> list[sp.csc_matrix]:
        keep = [np.ascontiguousarray(a, dtype=float) for a in args]
        for i, a in enumerate(keep):
            self._buf.set_arg(i, memoryview(a))
        self._eval()
        vals = self._out.copy()
        return [sp.csc_matrix((vals[a:b], (r, c)), shape=shape)
                for (r, c, shape), a, b in zip(self.patterns, self.sizes[:-1], self.sizes[1:])]


@dataclass
class Sensitivity:
    """dPhi/dw of one OCP solution and how long the solve took."""

    grad_w: np.ndarray
    cpu_s: float
    n_active_bounds: int
    kkt_size: int
    method: str


class OCPSensitivity:
    """Builds, once per GliderOCP, the CasADi functions the KKT system needs."""

    def __init__(self, ocp: GliderOCP):
        self.ocp = ocp
        v, p, f, g = ocp.nlp["x"], ocp.nlp["p"], ocp.nlp["f"], ocp.nlp["g"]
        lam = ca.SX.sym("lam", g.shape[0])
        w = p[: ocp.n_w]
        lag = f + ca.dot(lam, g)
        grad_l = ca.gradient(lag, v)
        H = ca.hessian(lag, v)[0]
        J = ca.jacobian(g, v)
        self._kkt = _SparseOutputs("kkt", [v, p, lam], [H, J, ca.densify(ca.gradient(ocp.terminal, v))])
        self._cross = _SparseOutputs("cross", [v, p, lam], [ca.jacobian(grad_l, w), ca.jacobian(g, w)])

    # ------------------------------------------------------------------ system
    def _system(self, sol: OCPSolution, w: np.ndarray) -> tuple[sp.csc_matrix, np.ndarray, sp.csc_matrix, np.ndarray]:
        """K, the adjoint right-hand side, dF/dw and the active bounds at a solution."""
        o = self.ocp
        p = np.concatenate([w, o.target(sol.x0)])
        H, J, gphi = self._kkt(sol.primal, p, sol.lam_g)
        gphi = gphi.toarray()
        eq = np.isclose(o.lbg, o.ubg)
        g_val = np.asarray(o.constraint_fn(sol.primal, p)).ravel()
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
        E = sp.csc_matrix((np.ones(rows_x.size), (np.arange(rows_x.size), rows_x)), shape=(rows_x.size, o.n_x))
        A = sp.vstack([J[rows_g], E]).tocsc()
        # -delta on the dual block, as IPOPT regularises its own KKT systems: it keeps K
        # nonsingular when the active constraints are linearly dependent (e.g. phi at its
        # bound at both ends and the midpoint of an interval with both u's at theirs), and
        # changes a well-posed gradient only at the 1e-10 level.
        reg = -DUAL_REGULARISATION * sp.identity(A.shape[0], format="csc")
        K = sp.bmat([[H, A.T], [A, reg]]).tocsc()
        rhs = np.concatenate([np.asarray(gphi).ravel(), np.zeros(A.shape[0])])
        dgl_dw, dg_dw = self._cross(sol.primal, p, sol.lam_g)
        dF = sp.vstack([dgl_dw, dg_dw[rows_g], sp.csc_matrix((rows_x.size, o.n_w))]).tocsc()
        return K, rhs, dF, rows_x

    # ------------------------------------------------------------------- solve
    def gradient(self, sol: OCPSolution, w: np.ndarray, method: str = "banded") -> Sensitivity:
        """dPhi/dw (n_w,) of the terminal cost at the solution `sol` for coefficients w."""
        if not sol.success:
            raise ValueError(f"no sensitivity of a failed solve ({sol.status})")
        t0 = time.process_time()
        K, rhs, dF, rows_x = self._system(sol, np.asarray(w, dtype=float).ravel())
        if method == "dense":
            s = scipy.linalg.solve(K.toarray(), rhs, assume_a="sym")
        elif method == "sparse":
            s = spla.splu(K, permc_spec="COLAMD").solve(rhs)
        elif method == "banded":
            s = banded_solve(K, rhs)
        else:
            raise ValueError(f"unknown method {method!r}: banded, sparse or dense")
        grad = -(dF.T @ s)
        return Sensitivity(np.asarray(grad).ravel(), time.process_time() - t0, int(rows_x.size),
                           int(K.shape[0]), method)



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
