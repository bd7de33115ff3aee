"""The inner optimal-control problem: one parametric NLP per task, solved by IPOPT (CasADi).

Transcription (the task's `transcription`): Hermite-Simpson collocation in separated form
(states and controls at the nodes and interval midpoints are decision variables), or
Legendre-Gauss-Radau collocation of degree d (Radau IIA: states and controls at the d Radau
points of each interval, the last of them the next interval's node; the state a degree-d
polynomial through the interval's start node and its d points, the control the degree d-1
polynomial through the d points), with N free time steps h_k (the paper's h_t), each split
into `segments` equal collocation intervals (M = N x segments in all). Hermite-Simpson is
fourth-order accurate like the paper code's RK4, with the wing aerodynamics at 2M+1 points;
Radau of degree d is of order 2d - 1 at the nodes, with M d + 1 points. Refining the mesh (more segments) keeps the decision space of
the free steps: the same OCP, resolved more finely. With `uniform_steps` every step is equal
(h_k+1 = h_k), so the mesh is uniform and its one free quantity is the manoeuvre's duration
(the paper code's single free dt); without, each h_k is free (the paper's h_t). `start_steps`
grades a uniform mesh: the first steps are fixed fractions of a regular one (h_k = r_k h), finer
where the manoeuvre starts, the duration still the one free quantity.

Lifting (the speed-up): at every collocation point the wing's inputs z = (alpha_w, log10 Re_w)
and outputs c = (CL, CD, CM) are decision variables tied by equality constraints
``z = Z(x)`` and ``c = A(z; w)``. The Chebyshev surrogate A then depends on two variables
only, so the exact Hessian of the Lagrangian touches its ~10^3-term polynomial in 2
directions instead of one per coloured decision variable.

Cost: the paper's sum over mesh steps h of h (|x - x_target|_Q^2 + R u^2) + S h^2, with
the running term integrated by the transcription's quadrature on each collocation interval
(Simpson's rule on nodes and midpoint; Radau's weights on its d points), plus the terminal
cost |x_M - x_target|_Q^2.

Parameters p = [w (the three flattened coefficient matrices), x_target (7)]; the initial
state enters through the bounds of X_0. The NLP is built once per task; each design only
changes p. Nothing here knows about designs, NeuralFoil or the clock.
"""

from __future__ import annotations

import copy
import functools
import os
import time
from dataclasses import dataclass, field
from typing import Any, Callable

import casadi as ca
import numpy as np

from ..aero import surrogate as sg
from ..aero.backend import Ops
from ..task import Task
from . import compiled
from . import glider as gl
from . import interrupt

CASADI = Ops(ca.sin, ca.cos, ca.tanh, ca.sqrt, ca.atan2, ca.log10, ca.fmin, ca.fmax)

# Per collocation point: x (7), u (1), z (2), c (3).
N_POINT = 13
HERMITE_SIMPSON, RADAU = "hermite-simpson", "radau"
TRANSCRIPTIONS = (HERMITE_SIMPSON, RADAU)


def interval_points(transcription: str, degree: int = 3) -> np.ndarray:
    """Positions s = (t - t_j) / h_j in [0, 1] of one collocation interval's points, its start
    node first and its end node last: (0, 1/2, 1) for Hermite-Simpson, (0, s_1, ..., s_d = 1)
    with the d Legendre-Gauss-Radau points (Radau IIA's abscissae) for Radau."""
    if transcription == HERMITE_SIMPSON:
        return np.array([0.0, 0.5, 1.0])
    if transcription == RADAU:
        return np.concatenate([[0.0], np.asarray(ca.collocation_points(degree, "radau"), dtype=float)])
    raise ValueError(f"unknown transcription {transcription!r} (known: {', '.join(TRANSCRIPTIONS)})")


def lagrange_basis(tau: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Values of the Lagrange basis polynomials on the nodes tau (q,) at the positions s (n,):
    shape (n, q), so that B @ y interpolates values y (q, ...) given at tau."""
    tau, s = np.asarray(tau, dtype=float), np.atleast_1d(np.asarray(s, dtype=float))
    B = np.ones((len(s), len(tau)))
    for i, ti in enumerate(tau):
        for j, tj in enumerate(tau):
            if j != i:
                B[:, i] *= (s - tj) / (ti - tj)
    return B


def _lagrange_polynomial(nodes: np.ndarray, i: int) -> np.poly1d:
    """The Lagrange basis polynomial of node i on `nodes`: 1 there, 0 at the others."""
    c = np.poly1d([1.0])
    for j, tj in enumerate(nodes):
        if j != i:
            c *= np.poly1d([1.0, -tj]) / (nodes[i] - tj)
    return c


def radau_matrices(tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Radau collocation on one interval of unit length with points tau = (0, s_1, .., s_d):
    D (d, d+1), the derivative of the state polynomial through all d+1 points at s_1..s_d
    (so D @ X = h f(X_1..d) are the collocation equations), and w (d,), the quadrature weights
    of s_1..s_d (the integrals over [0, 1] of their Lagrange basis), which sum to 1."""
    tau = np.asarray(tau, dtype=float)
    d = len(tau) - 1
    D = np.column_stack([np.polyder(_lagrange_polynomial(tau, i))(tau[1:]) for i in range(d + 1)])
    w = np.array([np.polyint(_lagrange_polynomial(tau[1:], k))(1.0) for k in range(d)])
    return D, w


IPOPT_COLD = {"mu_strategy": "adaptive"}
IPOPT_WARM = {
    "warm_start_init_point": "yes",
    "mu_init": 1e-5,
    "warm_start_bound_push": 1e-6,
    "warm_start_mult_bound_push": 1e-6,
    "warm_start_slack_bound_push": 1e-6,
    "mu_strategy": "adaptive",
}
SUCCESS = ("Solve_Succeeded", "Solved_To_Acceptable_Level")
#: IPOPT's status when a solve ran out of iterations (a `WarmStop` may accept its last iterate)
CAPPED = "Maximum_Iterations_Exceeded"


@dataclass(frozen=True)
class WarmStop:
    """An early end for a strategy's warm solve (issue #23; never the scoring rule's solves,
    which keep the task's tolerance).

    IPOPT stops at a feasible point (constraint violation <= `constr_viol`, complementarity
    <= `compl`) once the objective's relative change per iteration has stayed below
    `obj_change` for `iterations` iterations running, whatever the dual infeasibility
    ("Solved_To_Acceptable_Level", a success); the task's `tol` still ends a solve that
    converges first. With `max_iter`, a solve also ends after that many iterations, and its
    last iterate is accepted when it is feasible to `constr_viol` (the solution's
    `extras["capped"]` says so): the inner solution is then tracked, not converged, which is
    what an inexact bilevel method asks for. With `newton` > 0 the Evaluator first tries that
    many Newton steps of the KKT system on the previous solution's active set (a real-time
    iteration), and solves with IPOPT only when they do not reach a feasible point."""

    obj_change: float = 1e-5
    iterations: int = 3
    constr_viol: float = 1e-6
    compl: float = 1e-4
    max_iter: int | None = None
    #: Newton steps of the KKT system tried before IPOPT (the Evaluator's tracker,
    #: `sensitivity.OCPSensitivity.track`, proximal weight `prox`); the first point feasible
    #: to `constr_viol` is kept
    newton: int = 0
    prox: float = 1.0

    def __post_init__(self) -> None:
        if not (self.obj_change > 0 and self.constr_viol > 0 and self.compl > 0 and self.prox >= 0):
            raise ValueError(f"WarmStop: tolerances must be positive, prox non-negative ({self})")
        if self.iterations < 1 or (self.max_iter is not None and self.max_iter < 1) or self.newton < 0:
            raise ValueError(f"WarmStop: iterations and max_iter must be at least 1, newton at least 0 ({self})")

    def ipopt(self) -> dict[str, Any]:
        """The IPOPT options over the warm solver's."""
        opts: dict[str, Any] = {"acceptable_obj_change_tol": self.obj_change, "acceptable_iter": self.iterations,
                                "acceptable_tol": 1e10, "acceptable_dual_inf_tol": 1e10,
                                "acceptable_constr_viol_tol": self.constr_viol,
                                "acceptable_compl_inf_tol": self.compl}
        if self.max_iter is not None:
            opts["max_iter"] = self.max_iter
        return opts


class Deadline(ca.Callback):
    """IPOPT's per-iteration callback: asks it to stop ("User_Requested_Stop", a failed solve)
    once this process's CPU time passes `deadline` (s, `time.process_time`; inf: never). The
    joint NLP's CPU cap, and the inner OCP's share of an evaluation's CPU allowance
    (`GliderOCP.set_deadline`, issue #25: a run's budget holds to within one IPOPT iteration)."""

    def __init__(self, n_x: int, n_g: int, n_p: int, name: str = "deadline"):
        ca.Callback.__init__(self)
        self.sizes = {"x": n_x, "f": 1, "g": n_g, "lam_x": n_x, "lam_g": n_g, "lam_p": n_p}
        self.deadline = float("inf")
        self.construct(name, {})

    def get_n_in(self) -> int:
        return ca.nlpsol_n_out()

    def get_n_out(self) -> int:
        return 1

    def get_name_in(self, i: int) -> str:
        return ca.nlpsol_out(i)

    def get_name_out(self, i: int) -> str:
        return "ret"

    def get_sparsity_in(self, i: int) -> Any:
        return ca.Sparsity.dense(self.sizes[ca.nlpsol_out(i)], 1)

    def eval(self, arg: Any) -> list[int]:
        return [1 if time.process_time() > self.deadline else 0]


#: Environment switch: CODESIGN_COMPILE=0 solves with the interpreted SX graph only.
COMPILE_ENV = "CODESIGN_COMPILE"


def compiled_point_aero(fn: ca.Function) -> ca.Function | None:
    """The point surrogate `fn` (z, W) -> (3,) compiled to C (gcc -O2) with the derivatives
    IPOPT's exact Hessian asks of it (forward, reverse, forward-over-reverse), not
    differentiated in W (a parameter for IPOPT), loaded from the on-disk cache of
    `codesign.inner.compiled`; None when no C compiler is found, `CODESIGN_COMPILE=0`, or the
    compilation fails.

    Inlined, the 21 x 13 Chebyshev surrogate's second derivatives at every collocation point
    are most of IPOPT's Hessian (3.7 M SX instructions at 200 intervals); as one compiled
    function called per point the same solve takes 0.65x the CPU: perching state 2, NACA
    4412, cold, 1.40 against 2.15 CPU s with the same 44 iterations and the same primal
    solution to 0.0 (measured side by side in one process). The implicit gradient, which
    needs d/dW, keeps the inlined graph (`GliderOCP.nlp_inline`). The library depends on the
    surrogate's degrees and envelope only, so one compilation serves every design and process."""
    if os.environ.get(COMPILE_ENV, "1") == "0":
        return None
    z, W = ca.SX.sym("z", 2), ca.SX.sym("w", fn.size1_in(1))
    diff = {"is_diff_in": [True, False]}
    point = ca.Function("aero_point", [z, W], [fn(z, W)], diff)
    adjoint = point.reverse(1)
    try:
        return compiled.compiled(point, [point.forward(1), adjoint, adjoint.forward(1)], diff)
    except compiled.CompileError:  # the interpreted graph gives the same numbers
        return None


def time_weights(transcription: str, tau: np.ndarray, h: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Time weights (s) of the nodes (M+1,) and the interior points (M q,) of a mesh of
    interval lengths h (M,): the quadrature the transcription integrates with (Simpson's
    rule; Radau's weights on its d points, nothing on an interval's start node)."""
    h = np.asarray(h, dtype=float)
    wn = np.zeros(len(h) + 1)
    if transcription == HERMITE_SIMPSON:
        wn[:-1] += h / 6.0
        wn[1:] += h / 6.0
        return wn, 4.0 * h / 6.0
    _, w = radau_matrices(tau)
    wn[1:] = h * w[-1]
    return wn, (h[:, None] * w[None, :-1]).ravel()


def point_layout(N: int, segments: int, q: int, n_point: int = N_POINT) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Offsets of the NLP vector's blocks for N free steps of `segments` intervals with q
    interior points each: (node starts (M+1,), interior points' starts (M q,), h_k (N,)).
    Step k's block is its first node, h_k, that interval's q interior points, then (node, q
    interior points) for its other intervals; the last node closes the vector."""
    block = 1 + n_point * segments * (q + 1)
    node0, mid0 = [], []
    for k in range(N):
        pos = k * block
        for s in range(segments):
            node0.append(pos)
            pos += n_point + (1 if s == 0 else 0)  # the step's h_k follows its first node
            for _ in range(q):
                mid0.append(pos)
                pos += n_point
    node0.append(N * block)
    return np.array(node0), np.array(mid0, dtype=int), np.arange(N) * block + n_point


def solution_layout(sol: "OCPSolution") -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """`point_layout` of the NLP a solution came from, read off its primal vector's length
    (n_x = N + 13 (M (q + 1) + 1) for N steps over M intervals)."""
    M, q = len(sol.h), len(sol.tau) - 2
    N = len(sol.primal) - N_POINT * (M * (q + 1) + 1)
    if N < 1 or M % N:
        raise ValueError(f"a primal vector of {len(sol.primal)} values is no layout of {M} intervals")
    return point_layout(N, M // N, q)


@dataclass
class OCPSolution:
    """One IPOPT solve. Arrays over the M = N x segments collocation intervals: X (M+1, 7)
    node states, U (M+1,) node controls, Xm (M q, 7) / Um (M q,) the q interior points of each
    interval in order (Hermite-Simpson: q = 1, the midpoints; Radau of degree d: q = d - 1),
    h (M,) interval lengths (s; each free step h_k split evenly over its segments). `primal`,
    `lam_g`, `lam_x` are the raw NLP vectors, kept for warm starts and implicit
    differentiation. `transcription` and `tau` (the interval's point positions,
    `interval_points`) say how the points make a trajectory (`control_points`)."""

    status: str
    success: bool
    iterations: int
    cpu_s: float
    objective: float
    terminal_cost: float
    X: np.ndarray
    U: np.ndarray
    Xm: np.ndarray
    Um: np.ndarray
    h: np.ndarray
    primal: np.ndarray
    lam_g: np.ndarray
    lam_x: np.ndarray
    x0: np.ndarray
    warm: bool = False
    extras: dict[str, Any] = field(default_factory=dict)
    transcription: str = HERMITE_SIMPSON
    tau: np.ndarray = field(default_factory=lambda: interval_points(HERMITE_SIMPSON))

    @property
    def duration(self) -> float:
        return float(np.sum(self.h))

    def times(self) -> np.ndarray:
        """Node times (s), shape (N+1,)."""
        return np.concatenate([[0.0], np.cumsum(self.h)])

    def time_weights(self) -> tuple[np.ndarray, np.ndarray]:
        """Time weights (s) of the nodes (M+1,) and the interior points (M q,): the quadrature
        the transcription integrates with (Simpson's rule; Radau's weights, nothing on the
        first node), summing to the duration (`time_weights`)."""
        return time_weights(self.transcription, self.tau, self.h)

    def control_points(self) -> tuple[np.ndarray, np.ndarray]:
        """The control interpolant of each interval as positions s (c,) in [0, 1] and values
        (M, c) at them: the polynomial through those points is the transcription's control.
        Hermite-Simpson: the quadratic through node, midpoint and node; Radau: the degree d-1
        polynomial through the d Radau points (the interval's start node is not one of them)."""
        M, q = len(self.h), len(self.tau) - 2
        inner = np.asarray(self.Um, dtype=float).reshape(M, q)
        U = np.asarray(self.U, dtype=float)
        if self.transcription == HERMITE_SIMPSON:
            return self.tau, np.column_stack([U[:-1], inner, U[1:]])
        return self.tau[1:], np.column_stack([inner, U[1:]])


class GliderOCP:
    """The parametric NLP of one task. Build once; call `solve(w, x0, ...)` per design/state."""

    #: variables per collocation point in the layout (`_index`): x, u, z, c
    n_point: int = N_POINT

    def __init__(self, task: Task, intervals: int | None = None):
        """The NLP of `task` on the task's mesh, or, with `intervals` = M, on M intervals
        whose relative lengths are NLP parameters (`on(ratios)` picks them per solve; one
        step of one interval each): the refined meshes of the scoring rule's final solves
        (`codesign.inner.mesh`), built once per interval count, whatever the ratios."""
        self.task = task
        #: the mesh's interval ratios are parameters of the NLP (`intervals` given), not constants
        self.parametric_mesh = intervals is not None
        if self.parametric_mesh and not task.ocp.uniform_steps:
            raise ValueError(f"{task.path} [ocp]: a mesh given by its interval ratios needs uniform_steps = true")
        self.N = int(intervals) if self.parametric_mesh else task.ocp.horizon
        self.segments = 1 if self.parametric_mesh else task.ocp.segments
        self.M = self.N * self.segments  # collocation intervals
        self.transcription = task.ocp.transcription
        #: one interval's point positions in [0, 1], start and end nodes included (`interval_points`)
        self.tau = interval_points(self.transcription, task.ocp.degree)
        #: interior points per interval (Hermite-Simpson 1, Radau d - 1)
        self.n_inner = len(self.tau) - 2
        #: each step's length relative to a regular one (N,): 1 but for the graded start (a
        #: parametric mesh: the ratios of `on`, 1 until then)
        self.ratios = np.ones(self.N) if self.parametric_mesh else task.ocp.step_ratios()
        #: the task surrogate's grid and spec (`Task.fit_grid`): what W is fitted on and evaluated with
        self.fit_env, self.spec = task.fit_grid()
        self.n_w = self.spec.n_coefficients
        #: IPOPT's CPU cap per solve (s): the task's, scaled with the intervals on a finer mesh
        self.max_cpu_time = task.ocp.max_cpu_time * max(1.0, self.M / (task.ocp.horizon * task.ocp.segments))
        self._build()
        self._solvers: dict[tuple[bool, float | None, WarmStop | None], Any] = {}

    def on(self, ratios: np.ndarray) -> "GliderOCP":
        """This parametric-mesh NLP on the mesh of interval ratios `ratios` (M,): a view that
        shares the built NLP and its solvers (no build), its bounds, guesses and solutions on
        that mesh. Interval j lasts ratios[j] regular steps h (the one free duration)."""
        if not self.parametric_mesh:
            raise ValueError("on(ratios) needs a parametric-mesh OCP (GliderOCP(task, intervals=M))")
        r = np.asarray(ratios, dtype=float).ravel()
        if r.shape != (self.N,) or not np.all(np.isfinite(r)) or np.any(r <= 0):
            raise ValueError(f"a mesh of {self.N} intervals needs {self.N} positive ratios, got shape {r.shape}")
        view = copy.copy(self)
        view.ratios = r
        return view

    def interval_ratios(self) -> np.ndarray:
        """Each collocation interval's length in regular steps (M,): the mesh (`codesign.inner.mesh`)."""
        return self.ratios[self.step_of] / self.segments

    def parameters(self, w: np.ndarray, x0: np.ndarray) -> np.ndarray:
        """The NLP parameter vector p for coefficients w and initial state x0: [w, x_target]
        (and the interval ratios, for a parametric mesh)."""
        parts = [np.asarray(w, dtype=float).ravel(), self.target(x0)]
        return np.concatenate(parts + ([self.ratios] if self.parametric_mesh else []))

    # ----------------------------------------------------------------- layout
    def _index(self) -> None:
        """Variable layout. Free step k (one h_k, the paper's h_t) spans `segments` = m
        collocation intervals of length h_k / m, each with q = `n_inner` interior points. Step
        k's block is: its first node (`n_point` = 13 variables), h_k (1), that interval's q
        interior points (13 each), then (node, q interior points) for the other m - 1
        intervals; the last node (13) closes the vector. Hermite-Simpson with m = 1 is the plain
        layout node, h, midpoint per interval."""
        N, m, n, q = self.N, self.segments, self.n_point, self.n_inner
        self.block = 1 + n * m * (q + 1)
        self.n_x = N * self.block + n
        #: node starts (M+1,), interior points' starts (M q,) interval by interval, and the h_k (N,)
        self.node0, self.mid0, self.h_idx = point_layout(N, m, q, n)
        #: free step of each collocation interval, shape (N m,)
        self.step_of = np.repeat(np.arange(N), m)

    def interval_starts(self, j: int) -> list[int]:
        """Variable offsets of collocation interval j's points, start node to end node (q + 2)."""
        q = self.n_inner
        return [int(self.node0[j])] + [int(i) for i in self.mid0[j * q:(j + 1) * q]] + [int(self.node0[j + 1])]

    # ------------------------------------------------------------------ build
    def _build(self) -> None:
        """The symbols and the NLP IPOPT solves: the surrogate as compiled call nodes when a C
        compiler is there (`compiled_point_aero`), else inlined (then `nlp` is `nlp_inline`)."""
        self._index()
        self._V = ca.SX.sym("v", self.n_x)
        self._W = ca.SX.sym("w", self.n_w)
        self._xt = ca.SX.sym("x_target", gl.N_STATES)
        #: the NLP's parameters after [W, x_target]: a parametric mesh's interval ratios, or none
        self.mesh_symbols = [ca.SX.sym("r", self.N)] if self.parametric_mesh else []
        V, W, xt = self._V, self._W, self._xt
        self.aero_fn = self._point_aero()
        compiled = compiled_point_aero(self.aero_fn)
        self.compiled_surrogate = compiled is not None
        #: the point surrogate (z, W) -> (3,) as the NLP calls it: compiled, or `aero_fn` inlined
        self.point_aero = compiled if compiled is not None else self.aero_fn
        point = (lambda zv: compiled(zv, W)) if compiled is not None else (lambda zv: self.aero_fn(zv, W))
        f, g, self.lbg, self.ubg, self.terminal = self._graph(V, W, xt, point)
        self.nlp = {"x": V, "p": ca.vertcat(W, xt, *self.mesh_symbols), "f": f, "g": g}
        if compiled is None:
            self.__dict__["nlp_inline"] = self.nlp
        self.terminal_fn = ca.Function("terminal", [V, xt], [self.terminal])
        self.constraint_fn = ca.Function("g", [V, self.nlp["p"]], [g])
        #: every solver's iteration callback: stops a solve past `set_deadline`'s CPU time
        self._deadline = Deadline(self.n_x, len(self.lbg), self.nlp["p"].shape[0], "ocp_deadline")

    def set_deadline(self, cpu_s: float) -> None:
        """Stop every later solve's IPOPT iterations once `time.process_time()` passes `cpu_s`
        (inf: never; the Evaluator's CPU allowance, `Evaluator.evaluate(max_cpu_s=)`). A solve
        stopped so fails with status "User_Requested_Stop"."""
        self._deadline.deadline = float(cpu_s)

    @functools.cached_property
    def nlp_inline(self) -> dict[str, Any]:
        """The same NLP with the surrogate inlined as SX, what the implicit gradient differentiates
        (also in W, which the compiled call node is not). Built on first use: only
        `sensitivity.OCPSensitivity` needs it, and it is half of the build."""
        V, W, xt = self._V, self._W, self._xt
        f, g, *_ = self._graph(V, W, xt, lambda zv: self.aero_fn(zv, W))
        return {"x": V, "p": ca.vertcat(W, xt, *self.mesh_symbols), "f": f, "g": g}

    def _point_aero(self) -> ca.Function:
        """The surrogate at one collocation point: (z = (alpha rad, log10 Re), W (n_w,)) -> (CL, CD, CM)."""
        env, spec = self.fit_env, self.spec
        z = ca.SX.sym("z", 2)
        W = ca.SX.sym("w", self.n_w)
        ka, kr = spec.shape
        Wm = [ca.reshape(W[i * ka * kr:(i + 1) * ka * kr], kr, ka).T for i in range(3)]
        sa, sr = sg.scaled_inputs(z[0], z[1], env, CASADI)
        ta = ca.vertcat(*sg.alpha_basis(sa, spec.degree_alpha, CASADI))
        tr = ca.vertcat(*sg.chebyshev_vector(sr, spec.degree_re))
        poly = tuple(ca.mtimes(ta.T, ca.mtimes(Wk, tr)) for Wk in Wm)
        return ca.Function("aero", [z, W], [ca.vertcat(*sg.blend(poly, z[0], env, spec, CASADI))])

    def graph(self, V: Any, W: Any, xt: Any,
              aero: Callable[[Any], Any]) -> tuple[Any, Any, np.ndarray, np.ndarray, Any]:
        """This task's transcription over other symbols: (objective, g, lbg, ubg, terminal cost)
        in the variables V (n_x), coefficients W (n_w, any expression) and target xt (7), the
        surrogate at a point given by `aero(z)` (3,). The joint NLP (`codesign.inner.joint_nlp`)
        builds one per state with W an expression of the design step."""
        return self._graph(V, W, xt, aero)

    def _graph(self, V: Any, W: Any, xt: Any,
               aero: Callable[[Any], Any]) -> tuple[Any, Any, np.ndarray, np.ndarray, Any]:
        """The transcription's expressions in the variables V, coefficients W and target xt,
        `aero(z)` giving the surrogate (3,) at a point: (objective, g, lbg, ubg, terminal cost)."""
        p, o = self.task.glider, self.task.ocp
        N = self.N

        def point(i0: int) -> tuple[Any, Any, Any, Any]:
            return V[i0:i0 + 7], V[i0 + 7], V[i0 + 8:i0 + 10], V[i0 + 10:i0 + 13]

        g, lbg, ubg = [], [], []
        rows: dict[str, list[int]] = {}

        def add(name: str, expr: Any, lo: Any, hi: Any) -> None:
            rows.setdefault(name, []).extend(range(len(lbg), len(lbg) + expr.shape[0]))
            g.append(expr)
            lbg.extend(np.broadcast_to(lo, expr.shape[0]).tolist())
            ubg.extend(np.broadcast_to(hi, expr.shape[0]).tolist())

        f_at: dict[int, Any] = {}
        starts = [int(i) for i in self.node0] + [int(i) for i in self.mid0]
        for i0 in sorted(starts):
            x, u, zv, c = point(i0)
            w = gl.wing_flow(p, x, CASADI)
            log_re = ca.log10(gl.reynolds(p, w.speed, p.c_w))
            add("lift_z", zv - ca.vertcat(w.alpha, log_re), 0.0, 0.0)
            add("lift_c", c - aero(zv), 0.0, 0.0)
            f_at[i0] = ca.vertcat(*gl.dynamics(p, x, u, (c[0], c[1], c[2]), CASADI))
            if o.ground:
                tail = x[1] - p.arm_hinge * ca.sin(x[2])
                add("ground_tail", tail, 0.0, ca.inf)
        J = 0
        Qd = ca.diag(ca.DM(o.Q))

        def run_cost(i0: int) -> Any:
            e = V[i0:i0 + 7] - xt
            return ca.bilin(Qd, e, e) + o.R * V[i0 + 7] ** 2

        if self.transcription == RADAU:
            D, wq = radau_matrices(self.tau)
        for j in range(self.M):
            h = V[int(self.h_idx[self.step_of[j]])] / self.segments
            if self.transcription == RADAU:
                P = self.interval_starts(j)
                Xs = [V[i:i + 7] for i in P]
                for k in range(1, len(P)):
                    # d/ds of the state polynomial at Radau point k = h f there
                    add("radau", sum(D[k - 1, i] * Xs[i] for i in range(len(P))) - h * f_at[P[k]], 0.0, 0.0)
                # running cost by Radau quadrature on the d points (the start node carries no weight)
                J += h * sum(wq[k - 1] * run_cost(P[k]) for k in range(1, len(P)))
                continue
            a, b, m = int(self.node0[j]), int(self.node0[j + 1]), int(self.mid0[j])
            xa, xb, xm = V[a:a + 7], V[b:b + 7], V[m:m + 7]
            fa, fb, fm = f_at[a], f_at[b], f_at[m]
            add("hs_mid", xm - (0.5 * (xa + xb) + h / 8.0 * (fa - fb)), 0.0, 0.0)
            add("hs_end", xb - xa - h / 6.0 * (fa + 4.0 * fm + fb), 0.0, 0.0)
            # running cost h (|x - x_t|_Q^2 + R u^2) integrated by Simpson's rule over the
            # interval (nodes and midpoint), the quadrature that matches the collocation, so
            # that no control (node or midpoint) escapes the effort penalty
            J += h / 6.0 * (run_cost(a) + 4.0 * run_cost(m) + run_cost(b))
        # the paper's S h_t^2 per step of the mesh, i.e. S (h_k / m)^2 per collocation interval;
        # S is tiny (its sum is below 1e-3 on every mesh here), so refining barely moves it
        J += o.S / self.segments * ca.sumsqr(V[self.h_idx])
        if o.uniform_steps and N > 1:
            # one free duration: every step a fixed multiple r_k of a regular step (r = 1 but for
            # `start_steps`); a chain r_k h_k+1 = r_k+1 h_k keeps the KKT matrix banded, where a
            # single shared h would couple every interval
            hs, r = V[self.h_idx], (self.mesh_symbols[0] if self.parametric_mesh else self.ratios)
            add("uniform_steps", r[:-1] * hs[1:] - r[1:] * hs[:-1], 0.0, 0.0)
        eN = V[int(self.node0[-1]):int(self.node0[-1]) + 7] - xt
        terminal = ca.bilin(Qd, eN, eN)
        J += terminal
        #: row indices of each block of constraints in g, by name (e.g. "lift_c": 3 per point, in point order)
        self.rows = {k: np.array(v) for k, v in rows.items()}
        return J, ca.vertcat(*g), np.array(lbg), np.array(ubg), terminal

    def prepare(self, warm: bool = True) -> None:
        """Build the cold (and warm) IPOPT instances now (each generates its derivatives)."""
        self._solver(False)
        if warm:
            self._solver(True)

    def nlp_function(self, name: str) -> ca.Function:
        """One of IPOPT's derivative functions of this NLP, as the warm solver built them
        (e.g. "nlp_hess_l": (v, p, lam_f, lam_g) -> triu(Hessian of the Lagrangian),
        "nlp_jac_g": (v, p) -> (g, dg/dv)): the implicit gradient reuses them."""
        return self._solver(True).get_function(name)

    def _solver(self, warm: bool, tol: float | None = None, stop: WarmStop | None = None) -> Any:
        key = (warm, tol, stop)
        if key not in self._solvers:
            o = self.task.ocp
            ipopt = {"print_level": 0, "sb": "yes", "max_iter": o.max_iter, "tol": tol or o.tol,
                     "max_cpu_time": self.max_cpu_time, **(IPOPT_WARM if warm else IPOPT_COLD)}
            if tol is not None:  # a precise solve (finite differences): tight acceptance too
                ipopt.update({"acceptable_tol": tol, "acceptable_iter": 0})
            if stop is not None:
                ipopt.update(stop.ipopt())
            self._solvers[key] = ca.nlpsol("ocp", "ipopt", self.nlp,
                                           {"ipopt": ipopt, "print_time": False, "error_on_fail": False,
                                            "iteration_callback": self._deadline})
        return self._solvers[key]

    # ----------------------------------------------------------------- bounds
    def bounds(self, x0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        o = self.task.ocp
        lb = np.full(self.n_x, -np.inf)
        ub = np.full(self.n_x, np.inf)
        pts = np.concatenate([self.node0, self.mid0])
        lb[pts + 3], ub[pts + 3] = o.phi_min, o.phi_max
        lb[pts + 7], ub[pts + 7] = -o.u_max, o.u_max
        if o.ground:
            lb[pts + 1] = 0.0
        if np.isfinite(o.theta_max):
            lb[pts + 2], ub[pts + 2] = -o.theta_max, o.theta_max
        lb[self.h_idx], ub[self.h_idx] = o.h_min * self.ratios, o.h_max * self.ratios
        lb[:7] = ub[:7] = x0
        if self.transcription == RADAU:
            # the first node's control enters nothing (Radau collocates at s_1..s_d): fixed, not free
            lb[7] = ub[7] = 0.0
        if o.touchdown:
            lb[self.node0[-1] + 1] = ub[self.node0[-1] + 1] = 0.0
        return lb, ub

    def target(self, x0: np.ndarray) -> np.ndarray:
        xt = np.array(self.task.ocp.x_target, dtype=float)
        if self.task.ocp.target_x_is_start:
            xt[0] = x0[0]
        return xt

    # ------------------------------------------------------------------ guess
    def simulated_guess(self, w: np.ndarray, x0: np.ndarray) -> np.ndarray:
        """Cold guess: an open-loop glide (u = 0, flat-plate wing) of `duration_guess` seconds,
        integrated by RK4 (sub-steps <= 5 ms) onto the collocation grid, with z and c filled
        consistently from the surrogate w."""
        o, p = self.task.ocp, self.task.glider
        steps = o.duration_guess * self.ratios / self.ratios.sum()  # (N,) s
        lb, ub = self.bounds(x0)

        def f(x: np.ndarray) -> np.ndarray:
            return np.array(gl.dynamics_flat_plate(p, x, 0.0), dtype=float)

        def rk4(x: np.ndarray, dt: float, n: int) -> np.ndarray:
            for _ in range(n):
                k1 = f(x); k2 = f(x + 0.5 * dt * k1); k3 = f(x + 0.5 * dt * k2); k4 = f(x + dt * k3)
                x = x + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
            return x

        v = np.zeros(self.n_x)
        x = np.array(x0, dtype=float)
        v[self.h_idx] = steps
        v[:7] = x
        for j in range(self.M):
            h = steps[self.step_of[j]] / self.segments
            for i0, ds in zip(self.interval_starts(j)[1:], np.diff(self.tau)):
                # sub-steps of at most 5 ms keep explicit RK4 stable whatever the interval length
                sub = max(1, int(np.ceil(h * ds / 0.005)))
                x = rk4(x, h * ds / sub, sub)
                v[i0:i0 + 7] = x
        return self.fill_lifted(np.clip(v, lb, ub), w)

    def fill_lifted(self, v: np.ndarray, w: np.ndarray) -> np.ndarray:
        """Set every point's z and c from its state, so the lifting constraints hold exactly."""
        p = self.task.glider
        v = v.copy()
        for i0 in np.concatenate([self.node0, self.mid0]):
            x = v[i0:i0 + 7]
            fl = gl.wing_flow(p, x)
            z = np.array([fl.alpha, np.log10(gl.reynolds(p, fl.speed, p.c_w))])
            v[i0 + 8:i0 + 10] = z
            v[i0 + 10:i0 + 13] = np.asarray(self.aero_fn(z, w)).ravel()
        return v

    # ------------------------------------------------------------------ solve
    def solve(self, w: np.ndarray, x0: np.ndarray, start: OCPSolution | np.ndarray | None = None,
              warm: bool = True, tol: float | None = None, stop: WarmStop | None = None) -> OCPSolution:
        """Solve for surrogate coefficients w (n_w,) from initial state x0 (7,).

        `start`: a previous solution (warm start: primal and multipliers, IPOPT's warm-start
        options), a primal vector (cold options), or None (the simulated glide). `tol`
        overrides the task's IPOPT tolerance (finite-difference checks). `stop` ends a warm
        solve early (`WarmStop`; ignored by a cold one)."""
        w = np.asarray(w, dtype=float).ravel()
        x0 = np.asarray(x0, dtype=float).ravel()
        if w.shape != (self.n_w,) or not np.all(np.isfinite(w)):
            raise ValueError(f"surrogate coefficients must be {self.n_w} finite numbers")
        if x0.shape != (7,) or not np.all(np.isfinite(x0)):
            raise ValueError("initial state must be 7 finite numbers")
        with interrupt.surfaced():  # Ctrl-C while the guess is built is the user's, not an error
            return self._solve(w, x0, start, warm, tol, stop)

    def _solve(self, w: np.ndarray, x0: np.ndarray, start: OCPSolution | np.ndarray | None, warm: bool,
               tol: float | None, stop: WarmStop | None = None) -> OCPSolution:
        lb, ub = self.bounds(x0)
        args: dict[str, Any] = {"p": self.parameters(w, x0), "lbx": lb, "ubx": ub,
                                "lbg": self.lbg, "ubg": self.ubg}
        use_warm = isinstance(start, OCPSolution) and warm
        if isinstance(start, OCPSolution):
            v0 = start.primal.copy()
            v0[:7] = x0
            args["x0"] = self.fill_lifted(np.clip(v0, lb, ub), w) if not use_warm else v0
            if use_warm:
                args["lam_g0"], args["lam_x0"] = start.lam_g, start.lam_x
        elif start is not None:
            args["x0"] = np.clip(np.asarray(start, dtype=float), lb, ub)
        else:
            args["x0"] = self.simulated_guess(w, x0)
        stop = stop if use_warm else None
        res, stats, status, cpu = call_solver(self._solver(use_warm, tol, stop), args)
        if res is None:
            return self._failed(x0, status, cpu)
        v = np.asarray(res["x"]).ravel()
        if not np.all(np.isfinite(v)):
            return self._failed(x0, f"{status} (non-finite solution)", cpu)
        capped = (stop is not None and stop.max_iter is not None and status == CAPPED
                  and self.violation(v, args["p"], lb, ub) <= stop.constr_viol)
        sol = self._solution(v, res, status, stats, cpu, x0, use_warm, accept=capped)
        if stop is not None:
            sol.extras["capped"] = capped
        return sol

    def violation(self, v: np.ndarray, p: np.ndarray, lb: np.ndarray, ub: np.ndarray) -> float:
        """The largest violation of a primal point v's constraints g and bounds (max norm, unscaled)."""
        g = np.asarray(self.constraint_fn(v, p)).ravel()
        return float(max(np.max(np.maximum(self.lbg - g, 0.0), initial=0.0),
                         np.max(np.maximum(g - self.ubg, 0.0), initial=0.0),
                         np.max(np.maximum(lb - v, 0.0), initial=0.0), np.max(np.maximum(v - ub, 0.0), initial=0.0)))

    def _solution(self, v: np.ndarray, res: Any, status: str, stats: dict, cpu: float,
                  x0: np.ndarray, warm: bool, accept: bool = False) -> OCPSolution:
        N = self.N
        X = np.stack([v[i:i + 7] for i in self.node0])
        Xm = np.stack([v[i:i + 7] for i in self.mid0])
        term = float(self.terminal_fn(v, self.target(x0)))
        return OCPSolution(
            status=status, success=accept or status in SUCCESS, iterations=int(stats.get("iter_count", -1)),
            cpu_s=cpu, objective=float(res["f"]), terminal_cost=term, X=X, U=v[self.node0 + 7],
            Xm=Xm, Um=v[self.mid0 + 7], h=v[self.h_idx][self.step_of] / self.segments, primal=v,
            lam_g=np.asarray(res["lam_g"]).ravel(), lam_x=np.asarray(res["lam_x"]).ravel(),
            x0=x0, warm=warm, transcription=self.transcription, tau=self.tau.copy(),
            extras={"z": np.stack([v[i + 8:i + 10] for i in self.node0]),
                    "c": np.stack([v[i + 10:i + 13] for i in self.node0]), "N": N,
                    "segments": self.segments},
        )

    def solution_of(self, v: np.ndarray, objective: float, lam_g: np.ndarray, lam_x: np.ndarray,
                    x0: np.ndarray, status: str, success: bool, iterations: int, cpu_s: float) -> OCPSolution:
        """An `OCPSolution` of this OCP from a primal point v (n_x,) and its multipliers found
        by another NLP that contains this one (the joint NLP, `codesign.inner.joint_nlp`)."""
        sol = self._solution(np.asarray(v, dtype=float), {"f": objective, "lam_g": lam_g, "lam_x": lam_x},
                             status, {"iter_count": iterations}, cpu_s, np.asarray(x0, dtype=float), True)
        sol.success = bool(success)
        return sol

    def _failed(self, x0: np.ndarray, status: str, cpu: float) -> OCPSolution:
        nan = np.full(1, np.nan)
        return OCPSolution(status=status, success=False, iterations=-1, cpu_s=cpu, objective=np.nan,
                           terminal_cost=np.nan, X=np.full((self.M + 1, 7), np.nan), U=nan, Xm=nan,
                           Um=nan, h=nan, primal=np.full(self.n_x, np.nan), lam_g=nan, lam_x=nan, x0=x0,
                           transcription=self.transcription, tau=self.tau.copy())


def call_solver(solver: Any, args: dict[str, Any]) -> tuple[Any, dict[str, Any], str, float]:
    """One call of a CasADi nlpsol: (result or None, stats, IPOPT's status, CPU s). CasADi's
    RuntimeError on an evaluation error (NaN, ...) is a failure ("exception: ..."), never raised;
    Ctrl-C, which CasADi turns into a stopped solve, is raised (`interrupt.check`): it is the
    user's, never a recorded failure."""
    t0 = time.process_time()
    try:
        res = solver(**args)
        stats = solver.stats()
        status = str(stats.get("return_status", "unknown"))
    except RuntimeError as exc:
        interrupt.check()
        return None, {}, f"exception: {exc}", time.process_time() - t0
    interrupt.check()
    return res, stats, status, time.process_time() - t0


def refine_primal(coarse: GliderOCP, fine: GliderOCP, primal: np.ndarray) -> np.ndarray:
    """Primal start for `fine` from a coarse primal vector, both with the same steps: `fine`
    has twice the segments of `coarse` (each coarse interval halved) or the same segments
    with other points (another degree or transcription). Each coarse interval's states and
    controls are interpolated by the polynomial through its points (start node to end node)
    at the fine points it contains. For Hermite-Simpson halved, the midpoint becomes a node and
    the new midpoints (s = 1/4, 3/4) take the quadratic through node, midpoint and node. The
    free steps are the same; lifted variables are left for `GliderOCP.fill_lifted`."""
    if fine.N != coarse.N or fine.segments not in (coarse.segments, 2 * coarse.segments):
        raise ValueError("the fine OCP must have the coarse one's steps and the same or twice its segments")
    r = fine.segments // coarse.segments
    if r == 1 and fine.transcription == coarse.transcription and np.array_equal(fine.tau, coarse.tau):
        raise ValueError("the fine OCP must have twice the coarse one's segments or other collocation points")
    v = np.zeros(fine.n_x)
    v[fine.h_idx] = primal[coarse.h_idx]
    # the fine points of the r intervals in one coarse interval, in the coarse interval's s
    inside = np.concatenate([[0.0]] + [(i + fine.tau[1:]) / r for i in range(r)])
    B = lagrange_basis(coarse.tau, inside)
    for j in range(coarse.M):
        values = _interval_values(coarse, primal, j)  # state and control
        starts = fine.interval_starts(r * j) + [i for k in range(1, r) for i in fine.interval_starts(r * j + k)[1:]]
        # the start node was written by the interval before, whose end point it is (with Radau its
        # control is that interval's, not this one's polynomial at s = 0: the control jumps at nodes)
        first = 0 if j == 0 else 1
        for i0, val in zip(starts[first:], (B @ values)[first:]):
            v[i0:i0 + 8] = val
    if fine.transcription == RADAU:
        v[7] = 0.0
    return v


def _interval_values(ocp: GliderOCP, primal: np.ndarray, j: int) -> np.ndarray:
    """State and control (q + 2, 8) at interval j's points, start node to end node; with Radau
    the start node's control is the interval's own control polynomial continued to s = 0 (the
    node's stored control is the interval before's: the control jumps at nodes)."""
    values = np.stack([primal[i:i + 8] for i in ocp.interval_starts(j)])
    if ocp.transcription == RADAU:
        values[0, 7] = lagrange_basis(ocp.tau[1:], [0.0])[0] @ values[1:, 7]
    return values


def coarsen_primal(fine: GliderOCP, coarse: GliderOCP, primal: np.ndarray) -> np.ndarray:
    """Primal start for `coarse` from a `fine` primal vector, `refine_primal`'s inverse map
    (issue #25: an optimum the refined mesh found, brought back to the task mesh as a scoring
    candidate). Both have the same steps; `fine` has the same or twice the segments. Each coarse
    point's state and control are the fine interval polynomial's values at its position (for
    Hermite-Simpson halved: the fine nodes themselves). The free steps are the same; lifted
    variables are left for `GliderOCP.fill_lifted`."""
    if fine.N != coarse.N or fine.segments not in (coarse.segments, 2 * coarse.segments):
        raise ValueError("the fine OCP must have the coarse one's steps and the same or twice its segments")
    r = fine.segments // coarse.segments
    v = np.zeros(coarse.n_x)
    v[coarse.h_idx] = primal[fine.h_idx]
    for j in range(coarse.M):
        fine_values = [_interval_values(fine, primal, r * j + k) for k in range(r)]
        starts = coarse.interval_starts(j)
        for p, (i0, s) in enumerate(zip(starts, coarse.tau)):
            if p == 0 and j > 0:
                continue  # written by the interval before, as its end node
            k = min(int(s * r), r - 1)
            v[i0:i0 + 8] = lagrange_basis(fine.tau, [s * r - k])[0] @ fine_values[k]
    if coarse.transcription == RADAU:
        v[7] = 0.0
    return v


def interval_lengths(ocp: GliderOCP, duration: float) -> np.ndarray:
    """The collocation intervals' lengths (s, (M,)) of `ocp`'s mesh for a manoeuvre of `duration` s."""
    r = ocp.interval_ratios()
    return r * (float(duration) / r.sum())


def transfer_start(target: GliderOCP, sol: OCPSolution, w: np.ndarray) -> OCPSolution:
    """A warm start for `target` that continues `sol`, a solution on any mesh of the same
    manoeuvre (any intervals, degree or transcription; issue #37, item 4): the same duration,
    each of target's points taking the state and control that sol's interval containing its
    time gives (the polynomials through that interval's points; an interval's end node takes
    the interval that ends there, since a Radau control jumps at nodes); the bound multipliers
    as time densities (multiplier / the point's quadrature weight, which is what they scale
    with), interpolated linearly in time and weighted again; the constraint multipliers zero;
    the lifted variables filled from the states. Where target's points are sol's own (an
    interval kept by a refinement) the values are sol's exactly. Solved with the warm options
    (small barrier, small bound push), it stays with the same local solution where a cold
    solve from the same primal leaves it for another point of the valley (issue #25: on
    perching Fixed state 1, -10.7 % against -0.03 % in Phi; reports/NOTES.md "The refinement
    check continues the solution")."""
    M, q = len(sol.h), len(sol.tau) - 2
    h = np.asarray(sol.h, dtype=float)
    t_nodes = np.concatenate([[0.0], np.cumsum(h)])
    T = float(t_nodes[-1])
    Xm = np.asarray(sol.Xm, dtype=float).reshape(M, q, -1)
    states = np.concatenate([sol.X[:-1, None], Xm, sol.X[1:, None]], axis=1)  # (M, q + 2, 7)
    s_ctrl, controls = sol.control_points()
    # target's points: (offset, time) of every point but the first node (x0's, fixed)
    th = interval_lengths(target, T)
    t_start = np.concatenate([[0.0], np.cumsum(th)])
    offsets, times = [], []
    for i in range(target.M):
        for p, (i0, s) in enumerate(zip(target.interval_starts(i), target.tau)):
            if p > 0:
                offsets.append(i0)
                times.append(t_start[i] + s * th[i])
    offsets, times = np.array(offsets), np.array(times)
    # the interval containing each time, an end node counting to the interval it ends
    j = np.clip(np.searchsorted(t_nodes, times - 1e-12 * T, side="left") - 1, 0, M - 1)
    s_in = (times - t_nodes[j]) / h[j]
    v = np.zeros(target.n_x)
    v[target.h_idx] = target.ratios * (T / target.ratios.sum())
    v[:7] = sol.x0
    for i0, jj, ss in zip(offsets, j, s_in):
        v[i0:i0 + 7] = lagrange_basis(sol.tau, [ss])[0] @ states[jj]
        v[i0 + 7] = lagrange_basis(s_ctrl, [ss])[0] @ controls[jj]
    # the first node's control: Radau's enters nothing; Hermite-Simpson's is the first interval's at s = 0
    v[7] = 0.0 if target.transcription == RADAU else lagrange_basis(s_ctrl, [0.0])[0] @ controls[0]
    lam_x = _transfer_bound_multipliers(sol, target, offsets, times, th)
    start = target._solution(target.fill_lifted(v, w), {"f": sol.objective, "lam_g": np.zeros(len(target.lbg)),
                                                       "lam_x": lam_x}, sol.status, {"iter_count": 0}, 0.0, sol.x0, True)
    start.success = sol.success  # a start: the arrays are the target mesh's, the objective the source's
    return start


def _transfer_bound_multipliers(sol: OCPSolution, target: GliderOCP, offsets: np.ndarray, times: np.ndarray,
                                th: np.ndarray) -> np.ndarray:
    """`transfer_start`'s bound multipliers of target's points (state and control, 8 each):
    sol's multiplier / quadrature weight at its points (those of positive weight), linear in
    time, times the target point's weight; the first node's (fixed) as sol's; the steps' zero."""
    node0, mid0, _ = solution_layout(sol)
    wn, wm = sol.time_weights()
    h = np.asarray(sol.h, dtype=float)
    t_nodes = np.concatenate([[0.0], np.cumsum(h)])
    q = len(sol.tau) - 2
    t_src = np.concatenate([t_nodes, (t_nodes[:-1, None] + np.outer(h, sol.tau[1:-1])).ravel() if q else []])
    at = np.concatenate([node0, mid0])
    weight = np.concatenate([wn, wm])
    keep = weight > 0
    order = np.argsort(t_src[keep], kind="stable")
    t_src, at, weight = t_src[keep][order], at[keep][order], weight[keep][order]
    density = sol.lam_x[at[:, None] + np.arange(8)[None]] / weight[:, None]
    twn, twm = time_weights(target.transcription, target.tau, th)
    target_weight = dict(zip(np.concatenate([target.node0, target.mid0]).tolist(), np.concatenate([twn, twm]).tolist()))
    lam = np.zeros(target.n_x)
    lam[:8] = sol.lam_x[:8]
    for i0, t in zip(offsets, times):
        lam[i0:i0 + 8] = [np.interp(t, t_src, density[:, k]) * target_weight[int(i0)] for k in range(8)]
    return lam
