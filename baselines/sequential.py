"""Sequential ("design first, then control"): the paper's decoupled baseline, designed for the
operating points of a reference mission.

Stage 0, the reference mission: one cold evaluation of NACA 4412 (the Fixed baseline's
airfoil, the same Request), whose 4 optimal trajectories say where the wing actually flies.
Stage 1, no OCP: optimise the airfoil for an aerodynamic proxy measured at those points,

    perching ("mission_lift_to_drag"):  maximise  sum_j w_j CL/CD(alpha_j, Re_j)
                                        subject to g(psi) <= 0  and  sum_j w_j conf_j >= 0.6
    landing  ("mission_drag"):          maximise  sum_j w_j CD(alpha_j, Re_j)  over the flare
                                        subject to g(psi) <= 0,  sum_j w_j conf_j >= 0.6  and
                                        L/D_cruise(psi) = mean_s CL/CD(alpha_s, Re_s) >= 2.5

where conf_j is NeuralFoil's analysis confidence at the point (the upper level's threshold,
`[constraints] confidence_min`, read at the points the proxy is measured at: without it SLSQP
drives the time-weighted confidence at the mission points to 0.37 (perching) and 0.05
(landing), where NeuralFoil's L/D of 36 and CD are not to be trusted; a designer trusts a
model only where it is confident), and g is the same 11-vector every strategy is held to (mean NeuralFoil confidence >= 0.6 and
mean L/D >= 2.5 over the envelope's 32 x 32 nodes, upper_i - lower_i >= 0.05, TE thickness
>= 0), inside the task's design box (the geometry sanity box with TE thickness in the task
file's [design] bounds, [0, 0.01]; SLSQP's `bounds`). Stage 2: one cold Request for the found
airfoil; the runner then scores it by the scoring rule like every strategy's best design.

Why (the source): the project's issue, item 6 -- the former proxy, the mean L/D over the whole
envelope (alpha -20..20 deg, negative angles included, Re 1e3..1e5), produced for perching a
thick slab with a blunt trailing edge that scores worse than NACA 4412; "an engineer designing
for the mission would maximise L/D at the conditions the glider actually flies". That is the
standard practice of airfoil design for a reference mission: optimise at the operating points
(flight conditions weighted by the time spent there) of a reference vehicle's mission, then
fly the new airfoil (weighted multi-point airfoil design, e.g. M. Drela, "Pros and cons of
airfoil optimization", 1998). The reference vehicle here is the glider with NACA 4412 and its
mission is its own optimal trajectories (on the real perching task 80-85 % of each one's time
is inside the envelope).

Operating points (`collocation_points`, `mission_points`): the wing's (alpha, Re)
(`codesign.inner.glider.wing_conditions`: alpha in rad from the pitch angle and the wing's velocity,
Re from its airspeed) at every collocation point of each converged NACA 4412 solution, nodes
and interior collocation points (Hermite-Simpson's midpoints, Radau's interior points), each
weighted by its time weight (s; `OCPSolution.time_weights`, the quadrature the OCP's
transcription integrates with). Only the points
inside the task's envelope are kept (alpha_min_deg..alpha_max_deg, re_min..re_max; beyond it
the trajectory surrogate hands over to the flat plate and the airfoil does not matter). Each
state's kept weights are normalised to 1 / (number of states with kept points), so the 4
initial states count equally, whatever their durations, and the weights sum to 1.

The flare (landing's objective points, `flare_mask`): every collocation point from the
instant of the trajectory's maximum centre-of-mass speed |(xdot, zdot)| to touchdown. NACA
4412's landings nose down to a (near) vertical dive that gains speed, then pull up and shed
it before touchdown; the drag that matters for a short, soft landing is the drag of that
deceleration, while the dive before it is where height is lost, not where the glider brakes. The maximum
speed marks the change unambiguously (in NACA 4412's four landings it lies 0.05, 0.18, 1.33
and 0.11 s before touchdown, and the flare's in-envelope points carry 9-14 % of each landing's
time; a state that only accelerates contributes its last point); the pitch angle, the other
candidate, sits on its |theta| <= pi/2 bound through the dive, so its extremum does not.
The cruise (landing's L/D >= 2.5 point): the task's initial states, the steady glide the
landing begins from (level, theta = 0, 6 m/s: alpha 0, Re 4.9e4 on the landing task), each
state weighted equally, those outside the envelope dropped; the constraint is on the mean of
their L/D (the upper level's L/D >= 2.5, read at cruise as the issue asks). The envelope's
mean L/D >= 2.5 row of g stays as well.

Named variants (option `proxy`): "lift_to_drag" and "drag", the former envelope-mean proxies
(mean CL/CD, resp. mean CD, over exactly the envelope nodes and aggregate the upper-level
constraints use); they need no reference mission and skip stage 0 (one Request in all, the
former strategy exactly). They are also the fallback: if NACA 4412's evaluation yields no
converged solution (or no collocation point inside the envelope, or no flare / cruise point),
the mission proxy falls back to its envelope variant ("mission_lift_to_drag" -> "lift_to_drag",
"mission_drag" -> "drag"), and the strategy says so in its `trace_info` (strategy_log.jsonl).
The strategy's result (`best()`) is its designed airfoil alone (stage 2's record): NACA 4412
is the reference mission, the Fixed baseline's answer, not a candidate of this one. (The
runner's trace column best_phi counts every row, NACA 4412's included.) When the budget ends
before stage 2's record comes back (its request never started, or the runner cut its
evaluation where the budget ended: charged, never told), the result is still the stage-1
airfoil, if it satisfies g <= 0: the design is complete once stage 1 ends (stage 2 only solves
its OCPs, which the runner's scoring rule solves again, off the clock, for every strategy's
final design).

Method: gradient-based, SLSQP (scipy) on the JAX NeuralFoil (`codesign.aero.neuralfoil_jax`: the
envelope through `codesign.aero.constraints.envelope_aero` / `constraint_vector`, the mission
points through `mission_aero`), exact gradients by JAX autodiff, from NACA 4412. The
constraints are imposed with a margin of 1e-6 (so that the Evaluator, which calls g <= 0
feasible with no tolerance, agrees); if SLSQP stops at an infeasible point the best feasible
iterate is used (NACA 4412 at worst); when no iterate improves feasibly on the start, SLSQP is
restarted from it once with a 10x smaller objective scale, i.e. a 10x shorter first step
(`OBJECTIVE_SCALES`). This stage is pure JAX, never an OCP, and runs inside `ask()`, so its
CPU time is inside the run's budget; it stops early when only the `reserve` share of the
budget is left, keeping that for stage 2 (polled once per SLSQP iteration, about 1 CPU s on
the 32 x 32 envelope). At the bench's 300 CPU s that happens on landing:
the 2026-12-17 bench's stage 1 was stopped by the budget after 157 SLSQP iterations and 181
CPU s. The reserve is a share, not an estimate of stage 2: the 2026-12-17 bench's cold stage-2
evaluations took 185 CPU s (landing, 3.4x NACA 4412's 54 s; 61 s were left) and 174 CPU s
(perching, 2.3x its 75 s; 131 s left), and, run to completion, took the runs to 1.41 and 1.14x
their budget. The runner now cuts an evaluation where the budget ends (no OCP solve started
after it), and the airfoil is reported all the same (above).

Deterministic and resumable: the seed is unused (there is nothing random); stage 1 depends
only on NACA 4412's record, whose solutions the runner's journal saves and replays exactly,
and on the budget answers it polls, which the runner journals and gives again on resume
(`runner.BudgetAnswers`), so a replayed run asks the same two designs in the same order even
when the budget cut stage 1 short.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from scipy.optimize import minimize

from codesign import geometry
from codesign.aero import constraints as cons
from codesign.aero import neuralfoil_jax
from codesign.evaluator import EvaluationRecord, OCPSolution  # a solution's type, read only
from codesign.inner import glider
from codesign.strategies import Request, Strategy
from codesign.strategies.penalty import repair
from codesign.task import Envelope, GliderParams, Task

#: The proxy each task's design-first stage maximises by default (issue, item 6).
PROXY_BY_TASK = {"perching": "mission_lift_to_drag", "landing": "mission_drag"}
#: Mission proxies (need the reference trajectories) and the envelope variant each falls back to.
ENVELOPE_FALLBACK = {"mission_lift_to_drag": "lift_to_drag", "mission_drag": "drag"}
MISSION_PROXIES = tuple(ENVELOPE_FALLBACK)
ENVELOPE_PROXIES = ("lift_to_drag", "drag")
PROXIES = MISSION_PROXIES + ENVELOPE_PROXIES
#: Constraints are imposed as g + MARGIN <= 0 in stage 1.
MARGIN = 1e-6
#: Objective scales tried in turn, times 1/|proxy(start)|. SLSQP's first step, with an identity
#: Hessian, is as long as the scaled gradient; when it lands on NeuralFoil's zero-confidence
#: plateau (no gradient leads back to feasibility) no iterate improves on the start, and SLSQP
#: is restarted from the start with a 10x shorter first step. (Seen with the [0, 0.01] TE box
#: on perching's 8 x 8 test envelope; the 32 x 32 envelope converges at the first scale.)
OBJECTIVE_SCALES = (1.0, 0.1)


# ------------------------------------------------------------------ operating points
class TrajectoryPoints(NamedTuple):
    """Every collocation point of one OCP solution in time order, shape (M (q + 1) + 1,) each
    (q interior points per interval: Hermite-Simpson's midpoint, q = 1, node k at index 2k;
    Radau of degree d, q = d - 1). t (s), alpha (rad) and Re of the wing, speed (m/s) of the
    centre of mass, weight (s): the transcription's quadrature weights, summing to the duration."""

    t: np.ndarray
    alpha: np.ndarray
    re: np.ndarray
    speed: np.ndarray
    weight: np.ndarray


@dataclass(frozen=True)
class OperatingPoints:
    """Weighted wing operating points: alpha_deg (n,) in degrees, re (n,) Reynolds numbers,
    weight (n,) >= 0 summing to 1 (n >= 1)."""

    alpha_deg: np.ndarray
    re: np.ndarray
    weight: np.ndarray

    def __post_init__(self) -> None:
        n = len(self.weight)
        if n < 1 or self.alpha_deg.shape != (n,) or self.re.shape != (n,):
            raise ValueError(f"operating points need matching non-empty 1-d arrays, got shapes "
                             f"{self.alpha_deg.shape}, {self.re.shape}, {self.weight.shape}")
        if not (np.all(self.weight >= 0) and abs(float(np.sum(self.weight)) - 1.0) < 1e-9):
            raise ValueError("operating-point weights must be >= 0 and sum to 1")

    @property
    def n(self) -> int:
        return len(self.weight)

    def arrays(self) -> tuple[jnp.ndarray, jnp.ndarray, jnp.ndarray]:
        """(alpha_deg, re, weight) as float64 JAX arrays, for `mission_aero` / `weighted_mean`."""
        return tuple(jnp.asarray(a, jnp.float64) for a in (self.alpha_deg, self.re, self.weight))


@dataclass(frozen=True)
class Mission:
    """What the mission proxies read from the reference trajectories: the objective's points
    (perching: the whole in-envelope flight; landing: the flare) and, for landing, the cruise
    points of the L/D >= LD_min constraint (None otherwise). `states` lists the initial
    states whose solution contributed points."""

    points: OperatingPoints
    cruise: OperatingPoints | None = None
    states: tuple[int, ...] = ()


class NoMission(ValueError):
    """The reference mission has no operating points to design for (no converged NACA 4412
    solution, none inside the envelope or its flare, no cruise point): the one condition under
    which the strategy falls back to the envelope proxy. Any other error is raised: a bug must
    not pass for the fallback (under Radau, a layout error once did, issue #25's bench)."""


def collocation_points(p: GliderParams, sol: OCPSolution) -> TrajectoryPoints:
    """The wing's operating points at every collocation point of `sol` in time order: each
    interval's start node, then its q interior points (`OCPSolution.Xm`; Hermite-Simpson: the
    midpoint, Radau of degree d: its d - 1 interior Radau points), the last node closing;
    M (q + 1) + 1 points, weighted by the transcription's quadrature (`time_weights`)."""
    M, q = len(sol.h), len(sol.tau) - 2
    h, t_nodes = np.asarray(sol.h, dtype=float), sol.times()
    X_nodes = np.asarray(sol.X, dtype=float)
    X_inner = np.asarray(sol.Xm, dtype=float).reshape(M, q, X_nodes.shape[1])
    X = np.concatenate([np.concatenate([X_nodes[:-1, None, :], X_inner], axis=1).reshape(M * (q + 1), -1),
                        X_nodes[-1:]])
    t_inner = t_nodes[:-1, None] + h[:, None] * np.asarray(sol.tau, dtype=float)[None, 1:-1]
    t = np.concatenate([np.column_stack([t_nodes[:-1], t_inner]).ravel(), t_nodes[-1:]])
    wn, wm = sol.time_weights()
    w = np.concatenate([np.column_stack([wn[:-1], wm.reshape(M, q)]).ravel(), wn[-1:]])
    alpha, re = glider.wing_conditions(p, X)
    return TrajectoryPoints(t, alpha, re, np.hypot(X[:, 4], X[:, 5]), w)


def in_envelope(alpha: np.ndarray, re: np.ndarray, env: Envelope) -> np.ndarray:
    """Boolean mask of the points with alpha (rad) in [alpha_min, alpha_max] and Re in
    [re_min, re_max] (the closed envelope: where the surrogate is the fit, not the flat plate)."""
    alpha, re = np.asarray(alpha), np.asarray(re)
    return (alpha >= env.alpha_min) & (alpha <= env.alpha_max) & (re >= env.re_min) & (re <= env.re_max)


def flare_mask(speed: np.ndarray) -> np.ndarray:
    """The flare of a landing, as a boolean mask over its time-ordered points (n,): True from
    the (first) point of maximum speed (m/s) to the end -- the final deceleration to touchdown."""
    speed = np.asarray(speed, dtype=float)
    mask = np.zeros(speed.shape, dtype=bool)
    mask[int(np.argmax(speed)):] = True
    return mask


def pooled(groups: list[tuple[np.ndarray, np.ndarray, np.ndarray]]) -> OperatingPoints:
    """Pool groups of (alpha_deg, re, weight) (one per initial state; weights in s or any
    unit) into one OperatingPoints: each group with a positive total weight is normalised to
    1 / (number of such groups), the others are dropped. Raises ValueError if none is left."""
    kept = [(np.asarray(a, float), np.asarray(r, float), np.asarray(w, float))
            for a, r, w in groups if len(w) and float(np.sum(w)) > 0]
    if not kept:
        raise NoMission("no operating point with a positive time weight")
    n = len(kept)
    return OperatingPoints(np.concatenate([a for a, _, _ in kept]), np.concatenate([r for _, r, _ in kept]),
                           np.concatenate([w / (n * np.sum(w)) for _, _, w in kept]))


def cruise_points(task: Task) -> OperatingPoints:
    """The cruise: the task's initial states (their wing alpha and Re), equally weighted, those
    outside the envelope dropped. Raises ValueError if none is inside."""
    X0 = np.asarray(task.ocp.initial_states, dtype=float)
    alpha, re = glider.wing_conditions(task.glider, X0)
    keep = in_envelope(alpha, re, task.envelope)
    if not keep.any():
        raise NoMission("no initial state (cruise point) inside the envelope")
    return pooled([(np.rad2deg(alpha[keep]), re[keep], np.ones(int(keep.sum())))])


def mission_points(task: Task, solutions: list[OCPSolution | None], proxy: str) -> Mission:
    """The operating points of a mission proxy from the reference's OCP solutions (one per
    initial state; None or unconverged ones are skipped): the in-envelope collocation points,
    for "mission_drag" only the flare's, time-weighted and pooled (`pooled`); for
    "mission_drag" also the cruise points. Raises NoMission when there are none."""
    if proxy not in MISSION_PROXIES:
        raise ValueError(f"{proxy!r} is not a mission proxy; known: {MISSION_PROXIES}")
    groups, states = [], []
    for i, sol in enumerate(solutions):
        if sol is None or not sol.success:
            continue
        tp = collocation_points(task.glider, sol)
        keep = in_envelope(tp.alpha, tp.re, task.envelope)
        if proxy == "mission_drag":
            keep &= flare_mask(tp.speed)
        if keep.any() and tp.weight[keep].sum() > 0:
            groups.append((np.rad2deg(tp.alpha[keep]), tp.re[keep], tp.weight[keep]))
            states.append(i)
    if not groups:
        raise NoMission("the reference has no converged solution with a collocation point "
                         f"inside the envelope{' in its flare' if proxy == 'mission_drag' else ''}")
    cruise = cruise_points(task) if proxy == "mission_drag" else None
    return Mission(pooled(groups), cruise, tuple(states))


# ------------------------------------------------------------------ aerodynamics at points
def mission_aero(model: neuralfoil_jax.NeuralFoilModel, design: Any, alpha_deg: Any,
                 re: Any) -> dict[str, jnp.ndarray]:
    """NeuralFoil (JAX) at arbitrary operating points: CL, CD, CM, analysis_confidence, each
    of the points' shape (n,); alpha_deg in degrees, re Reynolds numbers, design (18,)."""
    return neuralfoil_jax.aero(model, design, jnp.asarray(alpha_deg), jnp.asarray(re))


def weighted_mean(x: jnp.ndarray, weight: jnp.ndarray) -> jnp.ndarray:
    """sum_j w_j x_j for weights summing to 1 (scalar)."""
    return jnp.sum(weight * x)


_EMPTY = np.zeros(0)


def _mission_arrays(mission: Mission | None) -> tuple[jnp.ndarray, ...]:
    """The 6 arrays the jitted proxy functions take: points' then cruise's (alpha_deg, re,
    weight); empty where absent."""
    pts = mission.points.arrays() if mission is not None else (jnp.asarray(_EMPTY),) * 3
    cr = mission.cruise.arrays() if mission is not None and mission.cruise is not None \
        else (jnp.asarray(_EMPTY),) * 3
    return (*pts, *cr)


@dataclass
class ProxyResult:
    """What stage 1 produced: the design, its proxy value, the start's, and SLSQP's report.
    `g` is the task's 11-vector, plus for the mission proxies a 12th row conf_min - (time-weighted
    mean NeuralFoil confidence at the mission points) and for "mission_drag" a 13th row
    LD_min - L/D_cruise."""

    proxy: str
    design: np.ndarray
    value: float
    start_value: float
    g: np.ndarray
    iterations: int
    evaluations: int
    success: bool
    message: str
    cpu_s: float
    history: list[float] = field(default_factory=list, repr=False)
    stopped_by_budget: bool = False
    restarts: int = 0

    @property
    def feasible(self) -> bool:
        return bool(np.all(self.g <= 0.0))


@lru_cache(maxsize=None)
def _proxy_functions(proxy: str, env: Any, c: Any, model_size: str):
    """Jitted `values(d, m) -> (proxy, g)` and `jacobians(d, m) -> (proxy, g, dproxy, dg)`,
    m the 6 arrays of `_mission_arrays` (unused by the envelope proxies).

    One NeuralFoil pass over the envelope (and one over the mission points) feeds all; the
    Jacobian pulls back only the outputs that go through the network (proxy, confidence, L/D
    and landing's cruise L/D: 3 or 4 reverse passes) and differentiates the geometric rows of g
    (thickness, TE) with the samples held fixed."""
    if proxy not in PROXIES:
        raise ValueError(f"unknown proxy {proxy!r}; known: {PROXIES}")
    model = neuralfoil_jax.load_model(model_size)

    def parts(d, m):
        s = cons.envelope_aero(d, env, model)
        extra = []
        if proxy == "lift_to_drag":
            p = jnp.mean(s["CL"] / s["CD"])
        elif proxy == "drag":
            p = jnp.mean(s["CD"])
        else:
            a = mission_aero(model, d, m[0], m[1])
            p = weighted_mean(a["CL"] / a["CD"] if proxy == "mission_lift_to_drag" else a["CD"], m[2])
            # trusted where it is used: the upper level's confidence threshold at the mission points
            extra = [c.confidence_min - weighted_mean(a["analysis_confidence"], m[2])]
            if proxy == "mission_drag":
                cr = mission_aero(model, d, m[3], m[4])
                extra.append(c.lift_to_drag_min - weighted_mean(cr["CL"] / cr["CD"], m[5]))
        g = cons.constraint_vector(s, d, c)
        return jnp.concatenate([p[None], g, jnp.stack(extra) if extra else jnp.zeros(0)]), s

    network_rows = (0, 1, 2) + ((12,) if proxy in MISSION_PROXIES else ()) + ((13,) if proxy == "mission_drag" else ())

    def values(d, m):
        out, _ = parts(d, m)
        return out[0], out[1:]

    def jacobians(d, m):
        out, pull, s = jax.vjp(lambda dd: parts(dd, m), d, has_aux=True)
        rows = [pull(jnp.zeros_like(out).at[k].set(1.0))[0] for k in network_rows]
        geo = jax.jacrev(lambda dd: cons.constraint_vector(s, dd, c))(d)   # samples fixed
        dg = jnp.concatenate([geo.at[0].set(rows[1]).at[1].set(rows[2]), jnp.stack(rows[3:])
                              if len(rows) > 3 else jnp.zeros((0, d.shape[0]))])
        return out[0], out[1:], rows[0], dg

    return jax.jit(values), jax.jit(jacobians)


def proxy_for(task: Task) -> str:
    """The task's default proxy (PROXY_BY_TASK; "mission_lift_to_drag" for other tasks)."""
    return PROXY_BY_TASK.get(task.name, "mission_lift_to_drag")


def _check_mission(proxy: str, mission: Mission | None) -> None:
    if proxy not in PROXIES:
        raise ValueError(f"unknown proxy {proxy!r}; known: {PROXIES}")
    if proxy in MISSION_PROXIES and (mission is None or (proxy == "mission_drag" and mission.cruise is None)):
        raise ValueError(f"proxy {proxy!r} needs a Mission with {'cruise ' if proxy == 'mission_drag' else ''}"
                         f"points (`mission_points`)")


def proxy_and_constraints(design: Any, task: Task, proxy: str | None = None,
                          mission: Mission | None = None) -> tuple[float, np.ndarray]:
    """(proxy to maximise, g) at a design, with the JAX NeuralFoil; g (11,) or, for
    "mission_drag", (12,) with the cruise row LD_min - L/D_cruise last."""
    proxy = proxy or proxy_for(task)
    _check_mission(proxy, mission)
    values, _ = _proxy_functions(proxy, task.envelope, task.constraints, task.surrogate.model_size)
    v, g = values(jnp.asarray(design, jnp.float64), _mission_arrays(mission))
    return float(v), np.asarray(g)


def proxy_gradients(design: Any, task: Task, proxy: str | None = None,
                    mission: Mission | None = None) -> tuple[float, np.ndarray, np.ndarray, np.ndarray]:
    """(proxy, g, dproxy/dpsi (18,), dg/dpsi (len(g), 18)) at a design: what SLSQP is given."""
    proxy = proxy or proxy_for(task)
    _check_mission(proxy, mission)
    _, jacobians = _proxy_functions(proxy, task.envelope, task.constraints, task.surrogate.model_size)
    v, g, dv, dg = jacobians(jnp.asarray(design, jnp.float64), _mission_arrays(mission))
    return float(v), np.asarray(g), np.asarray(dv), np.asarray(dg)


def proxy_value(design: Any, task: Task, proxy: str | None = None, mission: Mission | None = None) -> float:
    """The proxy (to maximise) at a design, with the JAX NeuralFoil."""
    return proxy_and_constraints(design, task, proxy, mission)[0]


def optimise_proxy(task: Task, start: Any = geometry.NACA4412, proxy: str | None = None,
                   maxiter: int = 200, ftol: float = 1e-9,
                   should_stop: Callable[[], bool] | None = None,
                   mission: Mission | None = None) -> ProxyResult:
    """Stage 1: maximise the proxy subject to g <= 0 (and landing's cruise L/D row) inside the
    task's design box (`Task.design_box()`, SLSQP bounds; `start` is clipped into it, and so is
    the result). Mission proxies need `mission` (`mission_points`). `should_stop()`, asked once
    per SLSQP iteration, ends it early (the best feasible iterate so far is returned). A run
    that finds no feasible improvement on the start is restarted with the next of
    OBJECTIVE_SCALES."""
    proxy = proxy or proxy_for(task)
    _check_mission(proxy, mission)
    t0 = time.process_time()
    values, jacobians = _proxy_functions(proxy, task.envelope, task.constraints,
                                         task.surrogate.model_size)
    m = _mission_arrays(mission)
    cache: dict[tuple[str, bytes], Any] = {}

    def val(x):  # (proxy, g) at x, cached
        key = ("v", np.asarray(x, np.float64).tobytes())
        if key not in cache:
            v, g = values(jnp.asarray(x, jnp.float64), m)
            cache[key] = (float(v), np.asarray(g))
        return cache[key]

    def jac(x):  # (dproxy, dg) at x, cached
        key = ("j", np.asarray(x, np.float64).tobytes())
        if key not in cache:
            v, g, dv, dg = jacobians(jnp.asarray(x, jnp.float64), m)
            cache[key] = (np.asarray(dv), np.asarray(dg))
            cache[("v", key[1])] = (float(v), np.asarray(g))
        return cache[key]

    lower, upper = task.design_box()
    x0 = repair(geometry.validate_design(start), lower, upper)
    v0, g0 = val(x0)
    best = {"x": x0.copy(), "v": v0 if np.all(g0 <= 0) else -np.inf, "stopped": False}
    history: list[float] = []

    def track(x):  # SLSQP calls this once per iteration, at a point it has evaluated
        x = np.asarray(x, np.float64)
        v, g = val(x)
        history.append(v)
        if np.all(g <= 0.0) and v > best["v"] and np.array_equal(repair(x, lower, upper), x):
            best.update(x=x.copy(), v=v)
        if should_stop is not None and should_stop():
            best["stopped"] = True
            raise StopIteration  # SciPy ends the minimisation and returns the current point

    nit = nfev = restarts = 0
    for restarts, factor in enumerate(OBJECTIVE_SCALES):
        scale = factor / max(abs(v0), 1e-12)
        res = minimize(lambda x: -val(x)[0] * scale, x0, jac=lambda x: -jac(x)[0] * scale,
                       method="SLSQP", bounds=list(zip(lower, upper)),
                       constraints=[{"type": "ineq", "fun": lambda x: -(val(x)[1] + MARGIN),
                                     "jac": lambda x: -jac(x)[1]}],
                       options={"maxiter": maxiter, "ftol": ftol}, callback=track)
        nit, nfev = nit + int(res.get("nit", 0)), nfev + int(res.get("nfev", 0))
        x = repair(res.x, lower, upper)
        v, g = val(x)
        if np.all(g <= 0.0) and v >= best["v"]:  # else it ended infeasible: best feasible iterate
            best.update(x=x, v=v)
        if best["stopped"] or best["v"] > v0:
            break
    x = best["x"]
    v, g = val(x)
    message = str(res.message) + (f" (restart {restarts}, objective scale x{factor:g})" if restarts else "")
    return ProxyResult(proxy, x, v, v0, g, nit, nfev, bool(res.success), message,
                       time.process_time() - t0, history, best["stopped"], restarts)


class SequentialStrategy(Strategy):
    """Design first (airfoil for an aerodynamic proxy at a reference mission's operating
    points, no OCP of its own), then solve its OCPs once.

    Asks, in order: NACA 4412 (the reference mission; skipped by the envelope proxies), then
    the stage-1 airfoil; then None. Options: proxy ("mission_lift_to_drag" | "mission_drag" |
    "lift_to_drag" | "drag"; default by task: perching mission L/D, landing flare CD),
    maxiter (SLSQP iterations, default 200), reserve (fraction of the CPU budget left at the
    start of stage 1 kept for the one evaluation: SLSQP stops when only that much remains;
    default 0.25). `proxy_used` is the proxy stage 1 optimised (the requested one, or its
    envelope fallback); `trace_info` records both stages."""

    deterministic = True

    def __init__(self, task: Task, seed: int = 0, proxy: str | None = None, maxiter: int = 200,
                 reserve: float = 0.25, **options: Any):
        super().__init__(task, seed=seed, **options)
        self.reserve = float(reserve)
        self.proxy = proxy or proxy_for(task)
        if self.proxy not in PROXIES:
            raise ValueError(f"unknown proxy {self.proxy!r}; known: {PROXIES}")
        self.maxiter = int(maxiter)
        self.proxy_used: str | None = None if self.proxy in MISSION_PROXIES else self.proxy
        self.mission: Mission | None = None
        self.reference_record: EvaluationRecord | None = None
        self.proxy_result: ProxyResult | None = None
        self.record: EvaluationRecord | None = None
        self.trace_info: list[dict[str, Any]] = []
        self.phase = "reference" if self.proxy in MISSION_PROXIES else "design"

    def ask(self) -> list[Request] | None:
        if self.phase == "reference":
            self.phase = "awaiting_reference"
            return [Request(repair(self.start, self.lower, self.upper))]
        if self.phase != "design":
            return None
        self.phase = "awaiting_design"
        left = self.budget_left()
        keep = self.reserve * left if np.isfinite(left) else -np.inf
        self.proxy_result = optimise_proxy(self.task, self.start, self.proxy_used, self.maxiter,
                                           should_stop=lambda: self.budget_left() <= keep,
                                           mission=self.mission)
        r = self.proxy_result
        self.trace_info.append({"stage": "proxy", "proxy": r.proxy, "value": r.value,
                                "start_value": r.start_value, "feasible": r.feasible,
                                "g_max": float(np.max(r.g)), "iterations": r.iterations,
                                "evaluations": r.evaluations, "success": r.success,
                                "message": r.message, "proxy_cpu_s": r.cpu_s,
                                "stopped_by_budget": r.stopped_by_budget, "restarts": r.restarts})
        # clipped into the task's design box before it is requested (already inside: a no-op)
        return [Request(repair(r.design, self.lower, self.upper))]

    def tell(self, requests: list[Request], records: list[EvaluationRecord]) -> None:
        if self.phase == "awaiting_reference":
            self.reference_record = records[0] if records else None
            self._set_mission()
            self.phase = "design"
        elif self.phase == "awaiting_design":
            if records:
                self.record = records[0]
            self.observe(records)
            self.phase = "done"

    def best(self) -> np.ndarray | None:
        """Stage 2's design when its record is converged and feasible; else, if the budget ended
        before stage 2's record came back, the stage-1 airfoil when it satisfies g <= 0; else None."""
        if self.best_record is not None:
            return super().best()
        r = self.proxy_result
        if r is None or self.record is not None or not r.feasible:
            return None
        return repair(r.design, self.lower, self.upper)

    def _set_mission(self) -> None:
        """The mission's operating points from the reference record, or the envelope fallback."""
        rec = self.reference_record
        info: dict[str, Any] = {"stage": "reference", "requested_proxy": self.proxy,
                                "reference_phi": None if rec is None or not rec.ok else float(rec.cost)}
        try:
            if rec is None:
                raise NoMission("the reference (NACA 4412) was not evaluated")
            sols = [sol if i < len(rec.states) and rec.states[i].converged else None
                    for i, sol in enumerate(rec.solutions)]
            self.mission = mission_points(self.task, sols, self.proxy)
            self.proxy_used = self.proxy
            info.update(fallback=None, states=list(self.mission.states), n_points=self.mission.points.n,
                        n_cruise_points=0 if self.mission.cruise is None else self.mission.cruise.n)
        except NoMission as exc:  # only the mission's data is missing; any other error is a bug, raised
            self.mission = None
            self.proxy_used = ENVELOPE_FALLBACK[self.proxy]
            info.update(fallback=f"{exc}: using the envelope proxy {self.proxy_used!r}")
        info["proxy"] = self.proxy_used
        self.trace_info.append(info)
