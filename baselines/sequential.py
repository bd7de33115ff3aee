"""Sequential ("design first, then control"): the paper's decoupled baseline.

Stage 1, no trajectories: optimise the airfoil for an aerodynamic proxy,

    perching:  maximise  mean L/D                      subject to g(psi) <= 0
    landing:   maximise  mean CD                       subject to g(psi) <= 0

where g is the same 11-vector every strategy is held to (mean NeuralFoil confidence >= 0.6,
mean L/D >= 2.5 -- for landing this is the issue's "CD subject to L/D >= 2.5" --,
upper_i - lower_i >= 0.05, TE thickness >= 0), inside the task's design box (the geometry
sanity box with TE thickness in the task file's [design] bounds, [0, 0.01]; SLSQP's `bounds`).

Operating points: the proxy is measured on the task's flight envelope, on exactly the nodes
and with exactly the aggregate (mean) the upper-level constraints use: the 32 x 32 Chebyshev
grid over alpha in [-20, 20] deg and Re in [1e3, 1e5] (log-spaced), which is also where the
trajectory surrogate is fitted. Why there: before any trajectory is solved nothing says where
in the envelope the wing will fly (perching sweeps from 6 m/s, Re ~ 5e4, down to a stall at
Re ~ 1e3; landing flares through large angles of attack), so the design-first stage can only
ask for "efficient (perching) / draggy (landing) over the whole envelope"; a single cruise
point would be a modelling choice the paper does not give, and using the constraints' own
nodes means the proxy and the constraints measure the same quantity -- for perching, the
proxy *is* the L/D constraint's aggregate.

Method: gradient-based, SLSQP (scipy) on the JAX NeuralFoil (`codesign.neuralfoil_jax`
through `codesign.constraints.envelope_aero` / `constraint_vector`), exact gradients by
JAX autodiff, from NACA 4412. The constraints are imposed with a margin of 1e-6 (so that the
Evaluator, which calls g <= 0 feasible with no tolerance, agrees); if SLSQP stops at an
infeasible point the best feasible iterate is used (NACA 4412 at worst); when no iterate
improves feasibly on the start, SLSQP is restarted from it once with a 10x smaller objective
scale, i.e. a 10x shorter first step (`OBJECTIVE_SCALES`). This stage is pure
JAX, never an OCP, and runs inside `ask()`, so its CPU time is inside the run's budget; it
stops early when only the `reserve` share of the budget is left, keeping that for stage 2.
(A run whose stage 1 was cut short that way cannot be resumed after a kill: the replayed
stage 1 would stop at another iteration; the runner then refuses with ResumeError. With the
bench's budgets, SLSQP converges in about a minute, far inside it, and resumes exactly.)

Stage 2: one Request for that airfoil, cold (the trajectories are solved once); the runner
then re-scores it cold like every strategy's best design. Deterministic: the seed is unused
(there is nothing random), so the same seed gives the same trace trivially.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Any, Callable

import jax
import jax.numpy as jnp
import numpy as np
from scipy.optimize import minimize

from codesign import constraints as cons
from codesign import geometry, neuralfoil_jax
from codesign.evaluator import EvaluationRecord
from codesign.strategies import Request, Strategy
from codesign.strategies.penalty import repair
from codesign.task import Task

#: The proxy each task's design-first stage maximises (issue text; the paper's sequential).
PROXY_BY_TASK = {"perching": "lift_to_drag", "landing": "drag"}
PROXIES = ("lift_to_drag", "drag")
#: Constraints are imposed as g + MARGIN <= 0 in stage 1.
MARGIN = 1e-6
#: Objective scales tried in turn, times 1/|proxy(start)|. SLSQP's first step, with an identity
#: Hessian, is as long as the scaled gradient; when it lands on NeuralFoil's zero-confidence
#: plateau (no gradient leads back to feasibility) no iterate improves on the start, and SLSQP
#: is restarted from the start with a 10x shorter first step. (Seen with the [0, 0.01] TE box
#: on perching's 8 x 8 test envelope; the 32 x 32 envelope converges at the first scale.)
OBJECTIVE_SCALES = (1.0, 0.1)


@dataclass
class ProxyResult:
    """What stage 1 produced: the design, its proxy value, the start's, and SLSQP's report."""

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
    """Jitted `values(d) -> (proxy, g)` and `jacobians(d) -> (proxy, g, dproxy, dg)`.

    One NeuralFoil pass over the envelope feeds both; the Jacobian pulls back only the three
    outputs that go through the network (proxy, confidence, L/D: 3 reverse passes) and
    differentiates the geometric rows of g (thickness, TE) with the samples held fixed."""
    if proxy not in PROXIES:
        raise ValueError(f"unknown proxy {proxy!r}; known: {PROXIES}")
    model = neuralfoil_jax.load_model(model_size)

    def parts(d):
        s = cons.envelope_aero(d, env, model)
        p = jnp.mean(s["CL"] / s["CD"]) if proxy == "lift_to_drag" else jnp.mean(s["CD"])
        return jnp.concatenate([p[None], cons.constraint_vector(s, d, c)]), s

    def values(d):
        out, _ = parts(d)
        return out[0], out[1:]

    def jacobians(d):
        out, pull, s = jax.vjp(parts, d, has_aux=True)
        rows = [pull(jnp.zeros_like(out).at[k].set(1.0))[0] for k in (0, 1, 2)]
        geo = jax.jacrev(lambda dd: cons.constraint_vector(s, dd, c))(d)   # samples fixed
        dg = geo.at[0].set(rows[1]).at[1].set(rows[2])
        return out[0], out[1:], rows[0], dg

    return jax.jit(values), jax.jit(jacobians)


def proxy_for(task: Task) -> str:
    return PROXY_BY_TASK.get(task.name, "lift_to_drag")


def proxy_value(design: Any, task: Task, proxy: str | None = None) -> float:
    """The proxy (to maximise) at a design, with the JAX NeuralFoil."""
    values, _ = _proxy_functions(proxy or proxy_for(task), task.envelope, task.constraints,
                                 task.surrogate.model_size)
    return float(values(jnp.asarray(design, jnp.float64))[0])


def optimise_proxy(task: Task, start: Any = geometry.NACA4412, proxy: str | None = None,
                   maxiter: int = 200, ftol: float = 1e-9,
                   should_stop: Callable[[], bool] | None = None) -> ProxyResult:
    """Stage 1: maximise the task's proxy subject to g <= 0 inside the task's design box
    (`Task.design_box()`, SLSQP bounds; `start` is clipped into it, and so is the result).
    `should_stop()`, asked once per SLSQP iteration, ends it early (the best feasible iterate
    so far is returned). A run that finds no feasible improvement on the start is restarted
    with the next of OBJECTIVE_SCALES."""
    proxy = proxy or proxy_for(task)
    t0 = time.process_time()
    values, jacobians = _proxy_functions(proxy, task.envelope, task.constraints,
                                         task.surrogate.model_size)
    cache: dict[tuple[str, bytes], Any] = {}

    def val(x):  # (proxy, g) at x, cached
        key = ("v", np.asarray(x, np.float64).tobytes())
        if key not in cache:
            v, g = values(jnp.asarray(x, jnp.float64))
            cache[key] = (float(v), np.asarray(g))
        return cache[key]

    def jac(x):  # (dproxy, dg) at x, cached
        key = ("j", np.asarray(x, np.float64).tobytes())
        if key not in cache:
            v, g, dv, dg = jacobians(jnp.asarray(x, jnp.float64))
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
    """Design first (airfoil for an aerodynamic proxy, no trajectories), then solve its OCPs once.

    Options: proxy ("lift_to_drag" | "drag"; default by task: perching L/D, landing CD),
    maxiter (SLSQP iterations, default 200), reserve (fraction of the CPU budget left at the
    start kept for the one evaluation: SLSQP stops when only that much remains; default 0.25)."""

    def __init__(self, task: Task, seed: int = 0, proxy: str | None = None, maxiter: int = 200,
                 reserve: float = 0.25, **options: Any):
        super().__init__(task, seed=seed, **options)
        self.reserve = float(reserve)
        self.proxy = proxy or proxy_for(task)
        if self.proxy not in PROXIES:
            raise ValueError(f"unknown proxy {self.proxy!r}; known: {PROXIES}")
        self.maxiter = int(maxiter)
        self.proxy_result: ProxyResult | None = None
        self.record: EvaluationRecord | None = None
        self._asked = False

    def ask(self) -> list[Request] | None:
        if self._asked:
            return None
        self._asked = True
        left = self.budget_left()
        keep = self.reserve * left if np.isfinite(left) else -np.inf
        self.proxy_result = optimise_proxy(self.task, self.start, self.proxy, self.maxiter,
                                           should_stop=lambda: self.budget_left() <= keep)
        # clipped into the task's design box before it is requested (already inside: a no-op)
        return [Request(repair(self.proxy_result.design, self.lower, self.upper))]

    def tell(self, requests: list[Request], records: list[EvaluationRecord]) -> None:
        if records:
            self.record = records[0]
        self.observe(records)
