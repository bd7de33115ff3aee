"""Upper-level constraints of the co-design problem, as JAX functions of the design.

g(psi) <= 0 componentwise is feasible:

    g = [c_min - conf(psi),  LD_min - LD(psi),  -(upper_i - lower_i - t_min) (8),  -TE]

(the thickness rows are `geometry.thickness_margin` with the task's t_min = thickness_min)

where conf and LD aggregate NeuralFoil's confidence and CL/CD over the envelope's nodes
(the task file says "mean" or "min"; we use the mean, as the paper code does, because a
pointwise L/D >= 2.5 is impossible at low Re for any airfoil). The same NeuralFoil pass
over the envelope feeds the surrogate fit, so `design_maps` returns both.
"""

from __future__ import annotations

from functools import partial
from typing import Any

import jax
import jax.numpy as jnp

from . import geometry, neuralfoil_jax, surrogate
from .surrogate import Envelope, SurrogateSpec
from .task import ConstraintSpec, Task

CONSTRAINT_NAMES = (["confidence", "lift_to_drag"] + [f"thickness_{i}" for i in range(8)]
                    + ["te_thickness"])


def envelope_aero(design: Any, env: Envelope,
                  model: neuralfoil_jax.NeuralFoilModel) -> dict[str, jnp.ndarray]:
    """NeuralFoil on the envelope's node grid: CL, CD, CM, analysis_confidence, (n_alpha, n_re)."""
    alpha_deg, re = env.node_grid()
    return neuralfoil_jax.aero(model, design, jnp.asarray(alpha_deg), jnp.asarray(re))


def _aggregate(x: jnp.ndarray, how: str) -> jnp.ndarray:
    return jnp.mean(x) if how == "mean" else jnp.min(x)


def constraint_vector(samples: dict[str, jnp.ndarray], design: Any, c: ConstraintSpec) -> jnp.ndarray:
    """g(psi), shape (11,), from the envelope samples and the design (<= 0 is feasible)."""
    conf = _aggregate(samples["analysis_confidence"], c.aggregate)
    ld = _aggregate(samples["CL"] / samples["CD"], c.aggregate)
    design = jnp.asarray(design)
    margin = geometry.thickness_margin(design, c.thickness_min)
    return jnp.concatenate([jnp.stack([c.confidence_min - conf, c.lift_to_drag_min - ld]),
                            -margin, -design[17:18]])


@partial(jax.jit, static_argnums=(2, 3, 4))
def _design_maps(design: jnp.ndarray, model: neuralfoil_jax.NeuralFoilModel, env: Envelope,
                 spec: SurrogateSpec, c: ConstraintSpec) -> tuple[jnp.ndarray, jnp.ndarray, dict[str, jnp.ndarray]]:
    samples = envelope_aero(design, env, model)
    W = surrogate.fit_samples(samples, env, spec)
    g = constraint_vector(samples, design, c)
    ld = samples["CL"] / samples["CD"]
    conf = samples["analysis_confidence"]
    summary = {"confidence_mean": jnp.mean(conf), "confidence_min": jnp.min(conf),
               "lift_to_drag_mean": jnp.mean(ld), "lift_to_drag_min": jnp.min(ld)}
    return W, g, summary


def design_maps(design: Any, task: Task) -> tuple[jnp.ndarray, jnp.ndarray, dict[str, jnp.ndarray]]:
    """psi -> (surrogate coefficients W (3, ka+1, kr+1), g (11,), summary scalars). Jitted."""
    model = neuralfoil_jax.load_model(task.surrogate.model_size)
    return _design_maps(jnp.asarray(design, dtype=jnp.float64), model, task.envelope,
                        task.surrogate, task.constraints)


def constraint_report(g: Any, summary: dict[str, Any], design: Any) -> dict[str, float]:
    """Plain-float constraint values for records and tables."""
    design = jnp.asarray(design)
    return {
        "confidence_mean": float(summary["confidence_mean"]),
        "confidence_min": float(summary["confidence_min"]),
        "lift_to_drag_mean": float(summary["lift_to_drag_mean"]),
        "lift_to_drag_min": float(summary["lift_to_drag_min"]),
        "thickness_margin_min": float(jnp.min(-jnp.asarray(g)[2:10])),
        "te_thickness": float(design[17]),
        "max_violation": float(jnp.max(jnp.maximum(jnp.asarray(g), 0.0))),
    }






@partial(jax.jit, static_argnums=(3, 4, 5))
def _design_pullback(design: jnp.ndarray, cot_W: jnp.ndarray, model: neuralfoil_jax.NeuralFoilModel,
                     env: Envelope, spec: SurrogateSpec, c: ConstraintSpec) -> tuple[jnp.ndarray, jnp.ndarray, jnp.ndarray]:
    def w_and_g(d: jnp.ndarray) -> tuple[jnp.ndarray, jnp.ndarray]:
        W, g, _ = _design_maps(d, model, env, spec, c)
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
#: the OCPs and the constraints use, stay float64 (`design_maps`).
PULLBACK_PRECISION = "float32"


def design_gradients(design: Any, task: Task, dphi_dW: Any,
                     precision: str = PULLBACK_PRECISION) -> tuple[jnp.ndarray, jnp.ndarray, jnp.ndarray]:
    """Chain rule through the fit: (dPhi/dpsi (18,), g (11,), dg/dpsi (11, 18)), the network
    run in `precision` ("float32" or "float64"; g is then that precision's value too).

    `dphi_dW` is dPhi/dW, shape (3, ka+1, kr+1) (or flat); one forward pass of NeuralFoil over
    the envelope serves the objective's vector-Jacobian product and the 11 constraint rows."""
    model = neuralfoil_jax.load_model(task.surrogate.model_size, precision)
    cot = jnp.asarray(dphi_dW, dtype=jnp.float64).reshape((3,) + task.surrogate.shape)
    return _design_pullback(jnp.asarray(design, dtype=jnp.float64), cot, model, task.envelope,
                            task.surrogate, task.constraints)
