"""The all-at-once (simultaneous) NLP of one outer iteration: the design step and every
state's trajectory as the decision variables of one IPOPT solve.

At the current design psi_k the surrogate coefficients and the upper constraints are
linearised (their values and Jacobians come from `codesign.aero.aerodynamics.design_linearisation`):

    W(psi_k + d) ~ W_k + J_k d,        g(psi_k + d) ~ g_k + G_k d,

and the NLP over (d (18), s (n_g), V_1 .. V_S) is

    min   1/S sum_i f_i(V_i; W_k + J_k d) + rho sum_j s_j
    s.t.  c_i(V_i; W_k + J_k d) = 0 (each state's collocation, lifting and path constraints),
          g_k + G_k d <= s,  s >= 0            (the elastic linearised upper constraints),
          |d_j| <= r spread_j,  lower <= psi_k + d <= upper   (trust region and design box),

where f_i and c_i are `GliderOCP`'s objective and constraints for state i (the same graph the
inner solves use, `GliderOCP.graph`). The surrogate A is affine in its coefficients, so at a
collocation point with flow z

    A(z; W_k + J_k d) = A(z; W_k) + B(z) d,    B(z)[:, j] = A(z; J_k[:, j]) - A(z; 0)  (3 x n_d),

exactly. A(z; W_k) is the task's compiled point surrogate (`GliderOCP.point_aero`); the
design-step basis B is taken at the start trajectory's flow z_k at that point, B(z) ~ B(z_k)
(computed numerically before each solve, `step_basis_function`), and the step's change of
(CL, CD, CM) there is lifted as 3 variables q = B(z_k) d, so that d enters the NLP linearly,
in those rows only: the Hessian is the S separate OCPs' and only MUMPS pays for the coupling.
The neglected term, (B(z) - B(z_k)) d, is of order |z - z_k| |d|; the strategy's trust-region
ratio measures it with everything else. Measured at NACA 4412 (`benchmarks/studies/joint_nlp.py`,
reports/joint_nlp.md): perching, radius 0.25 / 1, 24.2 / 36.3 CPU s a joint solve, actual
decrease 1.71 / 4.39 (ratios 0.63 / 0.52), against `first_order=True` (B expanded to first
order about z_k: bilinear in z and d) 47.0 / 44.0 s, 1.52 / 1.22 (0.37 / 0.06), its Hessian
5x the cost; landing, 29.1 / 32.8 s, 5.31 / 6.01 against 48.9 / 54.3 s, 5.31 / 7.80. Writing
A(z; W_k + J_k d) inline at each point (819 coefficients a point, each a function of d) took
11 GB and minutes to build the perching NLP's Hessian; lifting B(z) itself (54 variables a
point) made the constraint Jacobian 5x slower per iteration (short task, 135 against 16 ms).
The elastic slacks s keep the NLP feasible when psi_k violates a linearised
constraint (Fletcher's S-l1-QP, here on the full NLP); rho is the l1 merit's weight. At d = 0
(r = 0) the NLP splits into the S separate OCPs at W_k.

The NLP is built once per task (its parameters are W_k, g_k, G_k, the targets, each state's B
at its start's flow, and rho); nothing here knows about designs, NeuralFoil, the Evaluator or
the clock.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any, Sequence

import casadi as ca
import numpy as np

from ..aero import surrogate as sg
from . import interrupt
from .ocp import CASADI, IPOPT_WARM, SUCCESS, Deadline, GliderOCP, OCPSolution, call_solver


def step_basis_function(ocp: GliderOCP, n_design: int) -> ca.Function:
    """(z (2,), J (n_w n_d,) column-major) -> vec(B(z)) (3 n_d,): the surrogate's change per unit
    design step at the point z, B(z)[:, j] = A(z; J_j) - A(z; 0), exact because the surrogate
    A (the Chebyshev polynomial blended to the flat plate) is affine in its coefficients:
    B(z)[k, :] = gate(alpha) phi(z)^T J[block k], phi = the tensor Chebyshev basis in W's layout.
    Built in MX: dense products with J, evaluated numerically (`JointNLP.parameters`)."""
    env, spec = ocp.fit_env, ocp.spec
    ka, kr = spec.shape
    zs = ca.SX.sym("z", 2)
    sa, sr = sg.scaled_inputs(zs[0], zs[1], env, CASADI)
    ta = ca.vertcat(*sg.alpha_basis(sa, spec.degree_alpha, CASADI))
    tr = ca.vertcat(*sg.chebyshev_vector(sr, spec.degree_re))
    gate = sg.gate(zs[0], env, spec.gate_slope, CASADI, spec.gate_margin_deg)
    bases = ca.Function("aero_step_bases", [zs], [ta, tr, gate])
    z, Jf = ca.MX.sym("z", 2), ca.MX.sym("J", ocp.n_w * n_design)
    ta_z, tr_z, gate_z = bases(z)
    phi = ca.vec(ca.mtimes(tr_z, ta_z.T))  # index a kr + r, as W's blocks are laid out
    Jm = ca.reshape(Jf, ocp.n_w, n_design)
    n = ka * kr
    rows = [gate_z * ca.mtimes(phi.T, Jm[k * n:(k + 1) * n, :]) for k in range(3)]
    return ca.Function("aero_step_basis", [z, Jf], [ca.vec(ca.vertcat(*rows))])


@dataclass(frozen=True)
class JointStep:
    """A simultaneous strategy's request for one joint solve (`Evaluator.evaluate(...,
    joint=)`): the trust region's radius `radius` in units of `geometry.SEARCH_SPREAD` (the
    step d obeys |d_j| <= radius x spread_j, and the design box) and the l1 merit's weight
    `rho` (objective units per unit of constraint violation); `max_cpu_s` caps the CPU seconds
    of the linearisation and the joint solve together (a strategy passes what is left of its
    budget: a solve cut there is a failed step, never a longer run; only the step's warm
    evaluation can run past it; None: the task's `max_cpu_time` per state); `g_shift` (n_g,)
    is added to the linearised upper constraints, g_k + g_shift + G_k d <= s (a second-order
    correction: the linearisation's error observed at a rejected step)."""

    radius: float
    rho: float = 1e4
    max_cpu_s: float | None = None
    g_shift: tuple[float, ...] | None = None

    def __post_init__(self) -> None:
        if not (np.isfinite(self.radius) and self.radius >= 0 and np.isfinite(self.rho) and self.rho >= 0):
            raise ValueError(f"JointStep: radius and rho must be finite and non-negative ({self})")
        if self.max_cpu_s is not None and not self.max_cpu_s > 0:
            raise ValueError(f"JointStep: max_cpu_s must be positive or None ({self})")


@dataclass
class JointSolution:
    """One solve of the joint NLP. `d` (n_d,) is the design step, `slack` (n_g,) the elastic
    slacks, `objectives` (S,) each state's OCP objective under the linearised surrogate
    W_k + J_k d, `model` their mean (the step's predicted mean OCP objective), `solutions` the
    S trajectories (with their multipliers, as `OCPSolution`s of the task's OCP),
    `lam_upper` (n_g,) the linearised upper constraints' multipliers."""

    status: str
    success: bool
    iterations: int
    cpu_s: float
    d: np.ndarray
    slack: np.ndarray
    objectives: np.ndarray
    model: float
    solutions: list[OCPSolution] = field(repr=False)
    lam_upper: np.ndarray = field(repr=False)


class JointNLP:
    """The joint NLP over a design step and `n_states` trajectories of `ocp`'s task.

    `n_design` design parameters, `n_upper` upper constraints. Build once; `solve` per outer
    iteration. `lift_step`: the step's change of (CL, CD, CM) at each point as 3 variables
    (default) or written into the point's lifting constraint; `first_order`: the step basis
    expanded to first order in the flow about the start's (bilinear in z and d) instead of taken
    at the start's flow (default; the module docstring gives the figures)."""

    def __init__(self, ocp: GliderOCP, n_states: int, n_design: int, n_upper: int, lift_step: bool = True,
                 first_order: bool = False):
        self.ocp, self.S, self.n_d, self.n_g = ocp, int(n_states), int(n_design), int(n_upper)
        self.lift_step, self.first_order = lift_step, first_order
        n_w, S, n_d = ocp.n_w, self.S, self.n_d
        #: the collocation points in the order the transcription visits them (`GliderOCP.graph`)
        self.points = np.array(sorted(int(i) for i in np.concatenate([ocp.node0, ocp.mid0])))
        n_pts = len(self.points)
        #: per point: B(z_k) (3 n_d), then with `first_order` z_k (2) and dB/dz(z_k) (3 n_d x 2),
        #: column-major
        self.n_expansion = 3 * n_d + (2 + 6 * n_d if first_order else 0)
        B = step_basis_function(ocp, n_d)
        z, Jf = ca.MX.sym("z", 2), ca.MX.sym("J", n_w * n_d)
        b = B(z, Jf)
        parts = [b, z, ca.vec(ca.jacobian(b, z))] if first_order else [b]
        self._expansion = ca.Function("step_basis_expansion", [z, Jf], [ca.vertcat(*parts)]).map(n_pts)
        d = ca.SX.sym("d", n_d)
        s = ca.SX.sym("s", self.n_g)
        Wk = ca.SX.sym("w", n_w)
        gk, Gk = ca.SX.sym("g", self.n_g), ca.SX.sym("G", self.n_g, n_d)
        xts = [ca.SX.sym(f"xt{i}", 7) for i in range(S)]
        Es = [ca.SX.sym(f"e{i}", self.n_expansion, n_pts) for i in range(S)]
        rho = ca.SX.sym("rho")
        xs, fs, gs, lbg, ubg = [d, s], [], [], [], []
        for i, (xt, E) in enumerate(zip(xts, Es)):
            V = ca.SX.sym(f"v{i}", ocp.n_x)
            seen = [0]
            steps: list[tuple[Any, Any]] = []

            def aero(zv: Any) -> Any:
                # A(z; W_k + J_k d) = A(z; W_k) + B(z) d (the surrogate is affine in W), with the
                # design-step basis B expanded to first order about the start's flow z_k at this point
                e = E[:, seen[0]]
                seen[0] += 1
                Bz = e[:3 * n_d]
                if self.first_order:
                    dz = zv - e[3 * n_d:3 * n_d + 2]
                    Bz = Bz + e[3 * n_d + 2:6 * n_d + 2] * dz[0] + e[6 * n_d + 2:] * dz[1]
                change = ca.mtimes(ca.reshape(Bz, 3, n_d), d)
                if not self.lift_step:
                    return ocp.point_aero(zv, Wk) + change
                q = ca.SX.sym(f"q{i}_{len(steps)}", 3)  # the step's change of (CL, CD, CM) here, lifted
                steps.append((q, change))
                return ocp.point_aero(zv, Wk) + q

            f_i, g_i, lo, hi, _ = ocp.graph(V, Wk, xt, aero)
            if seen[0] != n_pts:
                raise RuntimeError(f"joint NLP: the transcription visited {seen[0]} points, expected {n_pts}")
            xs.append(V)
            fs.append(f_i)
            gs.append(g_i)
            lbg.append(lo)
            ubg.append(hi)
            if self.lift_step:
                Q = ca.vertcat(*[q for q, _ in steps])
                xs.append(Q)
                gs.append(Q - ca.vertcat(*[c for _, c in steps]))
                lbg.append(np.zeros(Q.shape[0]))
                ubg.append(np.zeros(Q.shape[0]))
        gs.append(gk + ca.mtimes(Gk, d) - s)
        lbg.append(np.full(self.n_g, -np.inf))
        ubg.append(np.zeros(self.n_g))
        x = ca.vertcat(*xs)
        p = ca.vertcat(Wk, gk, ca.vec(Gk), *xts, *[ca.vec(E) for E in Es], rho)
        self.nlp = {"x": x, "p": p, "f": sum(fs) / S + rho * ca.sum1(s), "g": ca.vertcat(*gs)}
        self.lbg, self.ubg = np.concatenate(lbg), np.concatenate(ubg)
        self.parts_fn = ca.Function("joint_parts", [x, p], [ca.vertcat(*fs)])
        n_c = len(ocp.lbg)
        self.n_q = 3 * n_pts if self.lift_step else 0
        #: offsets of each state's variables in x (V_i, then its lifted changes), and of its rows in g
        self.x_off = n_d + self.n_g + np.arange(S) * (ocp.n_x + self.n_q)
        self.g_off = np.arange(S) * (n_c + self.n_q)
        self._solvers: dict[float | None, Any] = {}
        self._deadline = Deadline(x.shape[0], len(self.lbg), p.shape[0], "joint_deadline")

    def prepare(self) -> None:
        """Build the IPOPT instance now (it generates the joint NLP's derivatives)."""
        self._ipopt(None)

    def _ipopt(self, tol: float | None) -> Any:
        if tol not in self._solvers:
            o = self.ocp.task.ocp
            ipopt = {"print_level": 0, "sb": "yes", "max_iter": o.max_iter, "tol": tol or o.tol,
                     "max_cpu_time": self.S * o.max_cpu_time, **IPOPT_WARM}
            if tol is not None:  # a precise solve (tests): tight acceptance too
                ipopt.update({"acceptable_tol": tol, "acceptable_iter": 0})
            self._solvers[tol] = ca.nlpsol("joint", "ipopt", self.nlp,
                                           {"ipopt": ipopt, "print_time": False, "error_on_fail": False,
                                            "iteration_callback": self._deadline})
        return self._solvers[tol]

    def parameters(self, W: np.ndarray, J: np.ndarray, g: np.ndarray, G: np.ndarray,
                   starts: Sequence[OCPSolution], rho: float) -> np.ndarray:
        """The parameter vector: W_k (n_w,), g_k (n_g,), G_k (n_g, n_d), the states' targets
        (from their initial states), each state's expansion of the design-step basis about its
        start's flow (from J_k (n_w, n_d) and the start's lifted z), and rho."""
        W, J = np.asarray(W, dtype=float).ravel(), np.asarray(J, dtype=float)
        g, G = np.asarray(g, dtype=float).ravel(), np.asarray(G, dtype=float)
        if J.shape != (self.ocp.n_w, self.n_d) or G.shape != (self.n_g, self.n_d) or len(starts) != self.S:
            raise ValueError(f"joint NLP: J must be ({self.ocp.n_w}, {self.n_d}), G ({self.n_g}, {self.n_d}), "
                             f"and {self.S} starts; got {J.shape}, {G.shape}, {len(starts)}")
        J_flat = J.ravel(order="F")
        expansions = [np.asarray(self._expansion(np.stack([s.primal[self.points + 8], s.primal[self.points + 9]]),
                                                 J_flat)).ravel(order="F") for s in starts]
        return np.concatenate([W, g, G.ravel(order="F"),
                               *[self.ocp.target(np.asarray(s.x0, dtype=float)) for s in starts],
                               *expansions, [float(rho)]])

    def solve(self, W: np.ndarray, J: np.ndarray, g: np.ndarray, G: np.ndarray,
              starts: Sequence[OCPSolution], d_lower: np.ndarray, d_upper: np.ndarray,
              rho: float, tol: float | None = None, max_cpu_s: float | None = None) -> JointSolution:
        """Solve from `starts` (one converged OCP solution per state at W_k: primal and
        multipliers, IPOPT's warm-start options), the design step bounded by d_lower <= d <=
        d_upper (the trust region intersected with the design box; both (n_d,)). A solver
        failure is returned (success False), never raised. `tol` overrides the task's IPOPT
        tolerance (tests); `max_cpu_s` stops the solve after that many CPU s (a failure,
        "User_Requested_Stop")."""
        solver = self._ipopt(tol)
        x0s = [s.x0 for s in starts]
        p = self.parameters(W, J, g, G, starts, rho)
        # the step and the slacks first: d from 0 (the trust region's centre), s from the violation
        lb = [np.asarray(d_lower, dtype=float), np.zeros(self.n_g)]
        ub = [np.asarray(d_upper, dtype=float), np.full(self.n_g, np.inf)]
        v0 = [np.zeros(self.n_d), np.maximum(np.asarray(g, dtype=float), 0.0)]
        lam_g0, lam_x0 = [], [np.zeros(self.n_d + self.n_g)]
        q0 = np.zeros(self.n_q)  # d = 0 at the start: no change
        for sol in starts:
            lo, hi = self.ocp.bounds(sol.x0)
            lb += [lo, q0 - np.inf]
            ub += [hi, q0 + np.inf]
            v0 += [sol.primal, q0]
            lam_g0 += [sol.lam_g, q0]
            lam_x0 += [sol.lam_x, q0]
        lam_g0.append(np.zeros(self.n_g))
        args = {"x0": np.concatenate(v0), "p": p, "lbx": np.concatenate(lb), "ubx": np.concatenate(ub),
                "lbg": self.lbg, "ubg": self.ubg, "lam_g0": np.concatenate(lam_g0),
                "lam_x0": np.concatenate(lam_x0)}
        with interrupt.surfaced():
            self._deadline.deadline = time.process_time() + (np.inf if max_cpu_s is None else float(max_cpu_s))
            res, stats, status, cpu = call_solver(solver, args)
        if res is None or not np.all(np.isfinite(np.asarray(res["x"]))):
            nan = np.full(self.S, np.nan)
            return JointSolution(status if res is None else f"{status} (non-finite solution)", False,
                                 int(stats.get("iter_count", -1)), cpu, np.zeros(self.n_d), np.zeros(self.n_g),
                                 nan, float("nan"), [], np.zeros(self.n_g))
        x = np.asarray(res["x"]).ravel()
        lam_g, lam_x = np.asarray(res["lam_g"]).ravel(), np.asarray(res["lam_x"]).ravel()
        success = status in SUCCESS
        d, slack = x[:self.n_d], x[self.n_d:self.n_d + self.n_g]
        objectives = np.asarray(self.parts_fn(x, p)).ravel()
        n_x, n_c = self.ocp.n_x, len(self.ocp.lbg)
        sols = [self.ocp.solution_of(x[a:a + n_x], float(objectives[i]), lam_g[b:b + n_c],
                                     lam_x[a:a + n_x], x0s[i], status, success, int(stats.get("iter_count", -1)),
                                     cpu / self.S)
                for i, (a, b) in enumerate(zip(self.x_off, self.g_off))]
        return JointSolution(status, success, int(stats.get("iter_count", -1)), cpu, d, slack, objectives,
                             float(np.mean(objectives)), sols, lam_g[self.S * (n_c + self.n_q):])
