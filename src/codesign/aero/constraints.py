"""Upper-level constraints of the co-design problem, as JAX functions of the design.

g(psi) <= 0 componentwise is feasible:

    g = [c_min - conf(psi),  LD_min - LD(psi),  -(upper_i - lower_i - t_min) (8),  -TE]

(the thickness rows are `geometry.thickness_margin` with the task's t_min = thickness_min)

where conf and LD aggregate NeuralFoil's confidence and CL/CD over the envelope's nodes
(the task file says "mean" or "min"; we use the mean, as the paper code does, because a
pointwise L/D >= 2.5 is impossible at low Re for any airfoil). The same NeuralFoil pass
over the envelope feeds the surrogate fit: `codesign.aero.aerodynamics.task_maps` returns both.
"""

from __future__ import annotations

from typing import Any

import jax.numpy as jnp

from .. import geometry
from ..task import ConstraintSpec
from . import neuralfoil_jax
from .surrogate import Envelope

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

