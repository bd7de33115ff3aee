"""The design -> aerodynamics map, for the task's two aerodynamic models.

**The task surrogate** (`task_maps`, `design_gradients`): what every strategy searches with,
and what the paper scores with. For one design psi, NeuralFoil on the envelope's node grid
gives the Chebyshev coefficients W (`codesign.aero.surrogate`) and, from the same pass, the upper
constraints g(psi) (`codesign.aero.constraints`); the chain rule through both gives dPhi/dpsi and
dg/dpsi.

**The reference model** (`reference_point`, `reference_model`): what a final design is
scored with (`codesign.bench.scoring`). NeuralFoil itself, blended into the flat plate by the task
surrogate's own gate:

    R(alpha, Re; psi) = gate(alpha) NF(psi; alpha, Re_c) + (1 - gate(alpha)) plate(alpha),

Re_c being Re clamped to the envelope as the surrogate clamps it. Inside the envelope the task
surrogate is a fit of the first term; beyond the envelope's alpha edges (where the gate
still weighs the polynomial, up to 0.5 at `gate_margin_deg` outside) the surrogate continues
its polynomial linearly with the fit's own edge slope, while R keeps NeuralFoil's values:
that extrapolation is part of the surrogate's error, and the convergence study behind this
choice (`benchmarks/studies/reference_fit.py`, NOTES "Reference aerodynamics") shows the strategies
fly there (perching's flare crosses 20-27 deg).

**The screening fit** (`screening_fit`, `screening_model`): a Chebyshev fit of NeuralFoil
over the gate's range (+-`[score] screen_alpha_deg`, the gate unchanged), of the degree the
convergence study chose. The scoring rule ranks a state's candidates with it (a solve costs
about what a task-surrogate solve does) before the final solves under R (about 1.6 CPU s per
IPOPT iteration: NeuralFoil's value, Jacobian and Hessian at every collocation point).

The upper constraints are the task's, on the task's envelope nodes, whatever the model.
Pure functions and cached jitted maps; nothing here knows about the solver.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from functools import lru_cache, partial
from typing import Any, Callable

import jax
import jax.numpy as jnp
import numpy as np

from ..task import ConstraintSpec, Task
from . import neuralfoil_jax
from . import surrogate as sg
from .backend import JAX
from .constraints import constraint_vector, envelope_aero
from .flat_plate import flat_plate
from .surrogate import Envelope, SurrogateSpec

#: Names of the aerodynamic models a solution can be solved under (`OCPSolution.extras["model"]`).
TASK, SCREEN, REFERENCE = "task", "screen", "reference"


# ------------------------------------------------------------------ the task surrogate
@partial(jax.jit, static_argnums=(2, 3, 4, 5, 6))
def _task_maps(design: jnp.ndarray, model: neuralfoil_jax.NeuralFoilModel, env: Envelope,
               spec: SurrogateSpec, c: ConstraintSpec, fit_env: Envelope,
               fit_spec: SurrogateSpec) -> tuple[jnp.ndarray, jnp.ndarray, dict[str, jnp.ndarray]]:
    samples = envelope_aero(design, env, model)
    # the polynomial on its own grid when the task fits it over a wider alpha range (`Task.fit_grid`)
    W = sg.fit_samples(samples if fit_env == env else envelope_aero(design, fit_env, model), fit_env, fit_spec)
    g = constraint_vector(samples, design, c)
    ld = samples["CL"] / samples["CD"]
    conf = samples["analysis_confidence"]
    summary = {"confidence_mean": jnp.mean(conf), "confidence_min": jnp.min(conf),
               "lift_to_drag_mean": jnp.mean(ld), "lift_to_drag_min": jnp.min(ld)}
    return W, g, summary


def task_maps(design: Any, task: Task) -> tuple[jnp.ndarray, jnp.ndarray, dict[str, jnp.ndarray]]:
    """psi (18,) -> (task surrogate coefficients W (3, ka+1, kr+1), g (11,), summary scalars:
    the envelope means and minima of confidence and L/D). Jitted; one NeuralFoil pass over the
    envelope's nodes (and one over the fit's own grid when the task has one, `Task.fit_grid`)."""
    model = neuralfoil_jax.load_model(task.surrogate.model_size)
    return _task_maps(jnp.asarray(design, dtype=jnp.float64), model, task.envelope, task.surrogate,
                      task.constraints, *task.fit_grid())


@partial(jax.jit, static_argnums=(3, 4, 5, 6, 7))
def _design_pullback(design: jnp.ndarray, cot_W: jnp.ndarray, model: neuralfoil_jax.NeuralFoilModel,
                     env: Envelope, spec: SurrogateSpec, c: ConstraintSpec, fit_env: Envelope,
                     fit_spec: SurrogateSpec) -> tuple[jnp.ndarray, jnp.ndarray, jnp.ndarray]:
    def w_and_g(d: jnp.ndarray) -> tuple[jnp.ndarray, jnp.ndarray]:
        W, g, _ = _task_maps(d, model, env, spec, c, fit_env, fit_spec)
        return W, g

    (W, g), pull = jax.vjp(w_and_g, design)
    # Three pullbacks share one forward pass: the objective and the two envelope rows
    # (confidence, L/D). The geometric rows do not involve NeuralFoil: forward mode on
    # constraint_vector with the samples held fixed gives them exactly and cheaply.
    eye = jnp.eye(g.shape[0])
    cots_W = jnp.stack([cot_W, jnp.zeros_like(W), jnp.zeros_like(W)])
    cots_g = jnp.stack([jnp.zeros_like(g), eye[0], eye[1]])
    rows = jax.vmap(lambda a, b: pull((a, b))[0])(cots_W, cots_g)
    samples = jax.lax.stop_gradient(envelope_aero(design, env, model))
    geometric = jax.jacfwd(lambda d: constraint_vector(samples, d, c))(design)
    g_jac = jnp.concatenate([rows[1:], geometric[2:]])
    return rows[0], g, g_jac


#: Arithmetic of the chain rule's network passes. float32 costs about 0.7x the CPU of float64
#: (0.74 against 1.08 s per design, side by side on the 32 x 32 envelope, on a loaded machine)
#: and moves dPhi/dpsi and dg/dpsi by 4e-6 to 8e-6 relative (tests/test_sensitivity.py bounds
#: it at 1e-4; the 18-parameter finite-difference check still passes at 1e-3). W and g, what
#: the OCPs and the constraints use, stay float64 (`task_maps`).
PULLBACK_PRECISION = "float32"


def design_gradients(design: Any, task: Task, dphi_dW: Any,
                     precision: str = PULLBACK_PRECISION) -> tuple[jnp.ndarray, jnp.ndarray, jnp.ndarray]:
    """Chain rule through the fit: (dPhi/dpsi (18,), g (11,), dg/dpsi (11, 18)), the network
    run in `precision` ("float32" or "float64"; g is then that precision's value too).

    `dphi_dW` is dPhi/dW, shape (3, ka+1, kr+1) (or flat); one forward pass of NeuralFoil over
    the envelope serves the objective's vector-Jacobian product and the 11 constraint rows."""
    model = neuralfoil_jax.load_model(task.surrogate.model_size, precision)
    fit_env, fit_spec = task.fit_grid()
    cot = jnp.asarray(dphi_dW, dtype=jnp.float64).reshape((3,) + fit_spec.shape)
    return _design_pullback(jnp.asarray(design, dtype=jnp.float64), cot, model, task.envelope,
                            task.surrogate, task.constraints, fit_env, fit_spec)


@partial(jax.jit, static_argnums=(2, 3, 4, 5, 6))
def _design_linearisation(design: jnp.ndarray, model: neuralfoil_jax.NeuralFoilModel, env: Envelope,
                          spec: SurrogateSpec, c: ConstraintSpec, fit_env: Envelope,
                          fit_spec: SurrogateSpec) -> tuple[jnp.ndarray, ...]:
    def w_and_g(d: jnp.ndarray) -> tuple[jnp.ndarray, jnp.ndarray]:
        W, g, _ = _task_maps(d, model, env, spec, c, fit_env, fit_spec)
        return W.ravel(), g

    (W, g), lin = jax.linearize(w_and_g, design)
    J, G = jax.vmap(lin, out_axes=1)(jnp.eye(design.shape[0], dtype=design.dtype))
    return W, J, g, G


def design_linearisation(design: Any, task: Task) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The design -> (task surrogate, upper constraints) map and its Jacobians at one design:
    (W (n_w,) flat as `task_maps` ravels it, dW/dpsi (n_w, 18), g (11,), dg/dpsi (11, 18)),
    in float64 (forward mode: one NeuralFoil pass over the envelope with 18 tangents). The
    simultaneous strategy's joint NLP is linear in the design step through these."""
    model = neuralfoil_jax.load_model(task.surrogate.model_size)
    out = _design_linearisation(jnp.asarray(design, dtype=jnp.float64), model, task.envelope, task.surrogate,
                                task.constraints, *task.fit_grid())
    return tuple(np.asarray(a, dtype=float) for a in out)  # type: ignore[return-value]


# ------------------------------------------------------------------ the reference model
def reference_point(model: neuralfoil_jax.NeuralFoilModel, design: jnp.ndarray, z: jnp.ndarray,
                    env: Envelope, spec: SurrogateSpec) -> jnp.ndarray:
    """R at one point z = (alpha rad, log10 Re): (CL, CD, CM), the module docstring's formula.
    Pure JAX (differentiable in z and psi)."""
    alpha = z[0]
    log_re = jnp.clip(z[1], env.log_re_min, env.log_re_max)
    nf = neuralfoil_jax.aero(model, design, jnp.rad2deg(alpha), 10.0 ** log_re)
    g = sg.gate(alpha, env, spec.gate_slope, JAX, spec.gate_margin_deg)
    plate = jnp.stack(flat_plate(alpha, JAX))
    return g * jnp.stack([nf["CL"], nf["CD"], nf["CM"]]) + (1.0 - g) * plate


def screening_grid(task: Task) -> tuple[Envelope, SurrogateSpec]:
    """The screening fit's node grid and polynomial: the envelope's Re range, alpha over
    +-`screen_alpha_deg`, the `[score]` degrees and node counts, and the task surrogate's gate
    (its margin shifted so that the gate is the same function of alpha)."""
    s, env, spec = task.score, task.envelope, task.surrogate
    half = s.screen_alpha_deg
    grid = Envelope(-half, half, env.re_min, env.re_max, s.screen_n_alpha, s.screen_n_re)
    margin = spec.gate_margin_deg + (env.alpha_max_deg - half)  # same 0.5 points: alpha_max + margin
    if env.alpha_min_deg != -env.alpha_max_deg:
        raise ValueError(f"{task.path}: the screening fit assumes a symmetric envelope in alpha")
    return grid, replace(spec, degree_alpha=s.screen_degree_alpha, degree_re=s.screen_degree_re, gate_margin_deg=margin)


def screening_fit(design: Any, task: Task) -> jnp.ndarray:
    """The screening fit's coefficients for one design, shape (3, ka+1, kr+1)."""
    grid, spec = screening_grid(task)
    return sg.fit(jnp.asarray(design, dtype=jnp.float64), grid, spec)


# ------------------------------------------------------------------ batched point models
@dataclass(frozen=True)
class PointModel:
    """A wing model as batched functions of the collocation points' inputs Z (P, 2) = (alpha
    rad, log10 Re) per row: what `codesign.inner.model_ocp.ModelOCP` solves the OCP under.

    `values(Z)` -> (P, 3) (CL, CD, CM); `jacobians(Z)` -> ((P, 3), (P, 3, 2)): values and
    d(CL, CD, CM)/dz; `hessians(Z, lam)` -> (P, 2, 2): the Hessian in z of lam_i . c(z_i) per
    point; `second_order(Z)` -> ((P, 3), (P, 3, 2), (P, 3, 2, 2)): values, Jacobians and each
    coefficient's Hessian in z from one forward-over-forward pass (the model OCP's iterate)."""

    name: str
    values: Callable[[np.ndarray], np.ndarray]
    jacobians: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]
    hessians: Callable[[np.ndarray, np.ndarray], np.ndarray]
    second_order: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray, np.ndarray]] | None = None


@lru_cache(maxsize=None)
def _batched(point: Callable[[Any, jnp.ndarray], jnp.ndarray]) -> tuple[Callable, Callable, Callable, Callable]:
    """Jitted batched value, (value, Jacobian), lambda-weighted Hessian and (value, Jacobian,
    Hessian tensor) of point(params, z)."""
    value = jax.jit(jax.vmap(point, in_axes=(None, 0)))
    jac = jax.jit(jax.vmap(lambda p, z: (point(p, z), jax.jacfwd(lambda zz: point(p, zz))(z)), in_axes=(None, 0)))
    hess = jax.jit(jax.vmap(lambda p, z, lam: jax.hessian(lambda zz: lam @ point(p, zz))(z), in_axes=(None, 0, 0)))

    def second(p: Any, z: jnp.ndarray) -> tuple[jnp.ndarray, jnp.ndarray, jnp.ndarray]:
        def first(zz: jnp.ndarray) -> tuple[jnp.ndarray, tuple[jnp.ndarray, jnp.ndarray]]:
            J = jax.jacfwd(lambda y: point(p, y))(zz)
            return J, (point(p, zz), J)
        H, (v, J) = jax.jacfwd(first, has_aux=True)(z)
        return v, J, H

    return value, jac, hess, jax.jit(jax.vmap(second, in_axes=(None, 0)))


def _point_model(name: str, point: Callable[[Any, jnp.ndarray], jnp.ndarray], params: Any) -> PointModel:
    """The point model of `point` at `params`. Each new number of points compiles its maps once
    (XLA: about 0.5 CPU s for the values and 2-10 s for the second-order pass of NeuralFoil, against
    30-100 CPU s of a solve under it); padding every call to fixed blocks of 128 points instead cost
    1.25-2x the CPU per call (301 and 356 points, side by side)."""
    value, jac, hess, second = _batched(point)

    def jacobians(Z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        v, j = jac(params, jnp.asarray(Z))
        return np.asarray(v), np.asarray(j)

    def second_order(Z: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        v, j, h = second(params, jnp.asarray(Z))
        return np.asarray(v), np.asarray(j), np.asarray(h)

    return PointModel(name, lambda Z: np.asarray(value(params, jnp.asarray(Z))), jacobians,
                      lambda Z, lam: np.asarray(hess(params, jnp.asarray(Z), jnp.asarray(lam))), second_order)


@lru_cache(maxsize=None)
def _reference_point_fn(model_size: str, env: Envelope, spec: SurrogateSpec) -> Callable[[Any, jnp.ndarray], jnp.ndarray]:
    model = neuralfoil_jax.load_model(model_size)
    return lambda design, z: reference_point(model, design, z, env, spec)


@lru_cache(maxsize=None)
def _surrogate_point_fn(env: Envelope, spec: SurrogateSpec) -> Callable[[Any, jnp.ndarray], jnp.ndarray]:
    return lambda W, z: sg.point_jax(W, z, env, spec)


def reference_model(design: Any, task: Task) -> PointModel:
    """R for one design (NeuralFoil in float64, the task's model size, envelope and gate)."""
    fn = _reference_point_fn(task.surrogate.model_size, task.envelope, task.surrogate)
    return _point_model(REFERENCE, fn, jnp.asarray(design, dtype=jnp.float64))


def screening_model(design: Any, task: Task) -> PointModel:
    """The screening fit of one design as a point model."""
    grid, spec = screening_grid(task)
    return _point_model(SCREEN, _surrogate_point_fn(grid, spec), screening_fit(design, task))


def surrogate_model(W: Any, env: Envelope, spec: SurrogateSpec, name: str = TASK) -> PointModel:
    """Any Chebyshev fit of coefficients W on (env, spec) as a point model (the task surrogate
    itself: `surrogate_model(W, task.envelope, task.surrogate)`; the convergence study's fits)."""
    W3 = jnp.asarray(W, dtype=jnp.float64).reshape((3,) + spec.shape)
    return _point_model(name, _surrogate_point_fn(env, spec), W3)
