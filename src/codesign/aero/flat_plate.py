"""The flat-plate section: the elevator's aerodynamics, and the wing's past stall.

The surrogate and the reference model blend the wing's coefficients to it outside the fitted
range (`surrogate.evaluate`, `aerodynamics`); the glider's elevator is a flat plate throughout
(`inner.glider`). Written once against an `Ops` namespace (NumPy, JAX or CasADi alike).
"""

from __future__ import annotations

from typing import Any

from .backend import NUMPY, Ops


def flat_plate(alpha: Any, ops: Ops = NUMPY) -> tuple[Any, Any, Any]:
    """Flat-plate section (alpha in rad): CL = sin 2a, CD = 2 sin^2 a, CM = -CL/4 (paper code)."""
    s = ops.sin(alpha)
    cl = 2.0 * s * ops.cos(alpha)
    return cl, 2.0 * s * s, -0.25 * cl
