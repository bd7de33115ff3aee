"""Elementary functions for the maths that several backends share.

The glider dynamics and the surrogate's flat-plate blend are written once, against an
`Ops` namespace, so the same formula runs in NumPy (tests, simulation), JAX (design
gradients) and CasADi (the OCP). The CasADi namespace lives with the solver in `ocp.py`,
so physics and aerodynamics never import the solver.
"""

from __future__ import annotations

import math
from typing import Any, Callable, NamedTuple

import jax.numpy as jnp
import numpy as np


class Ops(NamedTuple):
    sin: Callable[[Any], Any]
    cos: Callable[[Any], Any]
    tanh: Callable[[Any], Any]
    sqrt: Callable[[Any], Any]
    atan2: Callable[[Any, Any], Any]
    log10: Callable[[Any], Any]
    fmin: Callable[[Any, Any], Any]
    fmax: Callable[[Any, Any], Any]


NUMPY = Ops(np.sin, np.cos, np.tanh, np.sqrt, np.arctan2, np.log10, np.minimum, np.maximum)
#: Plain Python floats (one point at a time, where NumPy's per-call overhead dominates).
MATH = Ops(math.sin, math.cos, math.tanh, math.sqrt, math.atan2, math.log10, min, max)
JAX = Ops(jnp.sin, jnp.cos, jnp.tanh, jnp.sqrt, jnp.arctan2, jnp.log10, jnp.minimum, jnp.maximum)
