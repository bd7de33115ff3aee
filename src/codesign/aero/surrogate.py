"""The local aerodynamic surrogate: a bivariate Chebyshev polynomial in (alpha, log10 Re).

For one design psi, NeuralFoil is sampled on a tensor grid of Chebyshev (Gauss) nodes over
the flight envelope and each coefficient (CL, CD, CM) is least-squares fitted:

    C(alpha, Re) ~ T(s_a)^T W_C T(s_r),   s_a, s_r in [-1, 1] the scaled alpha and log10 Re,

with ``W_C`` of shape ``(degree_alpha + 1, degree_re + 1)``. On a tensor grid the
least-squares problem separates, ``W = pinv(V_a) F pinv(V_r)^T``, so the fit is a linear,
differentiable map of the NeuralFoil samples: d(W)/d(psi) comes from JAX autodiff.

Outside the fitted alpha range a tanh gate blends the polynomial (continued linearly past
the envelope's alpha edges, see `alpha_basis`) into the flat plate, so post-stall manoeuvres
stay physical (paper code: slope 20 per radian, centred on the envelope's edges). We widen
the gate by `gate_margin_deg` on each side so that it is ~1 over the whole envelope and the
blend does not spoil the fit there. Re outside the envelope is clamped likewise.
"""

from __future__ import annotations

import math
from functools import lru_cache
from typing import Any, Mapping

import jax
import jax.numpy as jnp
import numpy as np

from .flat_plate import flat_plate
from ..task import Envelope, SurrogateSpec, chebyshev_nodes  # noqa: F401  (the task's sections)
from .backend import JAX, MATH, NUMPY, Ops

COEFFICIENTS = ("CL", "CD", "CM")


def chebyshev_vector(s: Any, degree: int) -> list[Any]:
    """[T_0(s), ..., T_degree(s)] by the three-term recurrence (any backend)."""
    t = [s * 0 + 1.0, s]
    for _ in range(2, degree + 1):
        t.append(2.0 * s * t[-1] - t[-2])
    return t[: degree + 1]


def chebyshev_derivative_vector(s: Any, degree: int) -> list[Any]:
    """[T_0'(s), ..., T_degree'(s)] with T_k' = k U_{k-1} (U: Chebyshev of the second kind)."""
    u = [s * 0 + 1.0, 2.0 * s]
    for _ in range(2, degree):
        u.append(2.0 * s * u[-1] - u[-2])
    return [s * 0.0] + [k * u[k - 1] for k in range(1, degree + 1)]


def alpha_basis(s: Any, degree: int, ops: Ops) -> list[Any]:
    """Chebyshev basis in scaled alpha, continued linearly beyond [-1, 1].

    Inside, T_k(s). Outside, T_k(c) + T_k'(c) (s - c) with c the clamped s: the polynomial
    keeps its edge slope instead of freezing, so the surrogate is C1 across the envelope's
    alpha edges (a frozen polynomial would put a slope jump where the gate is still ~1).
    The result stays linear in the coefficients W."""
    c = ops.fmax(-1.0, ops.fmin(1.0, s))
    t = chebyshev_vector(c, degree)
    dt = chebyshev_derivative_vector(c, degree)
    return [ti + di * (s - c) for ti, di in zip(t, dt)]


def vandermonde(s: np.ndarray, degree: int) -> np.ndarray:
    """Chebyshev Vandermonde matrix, shape s.shape + (degree + 1,)."""
    return np.stack(chebyshev_vector(np.asarray(s, dtype=float), degree), axis=-1)


@lru_cache(maxsize=32)
def _projectors(env: Envelope, spec: SurrogateSpec) -> tuple[np.ndarray, np.ndarray]:
    va = vandermonde(chebyshev_nodes(env.n_alpha), spec.degree_alpha)
    vr = vandermonde(chebyshev_nodes(env.n_re), spec.degree_re)
    if va.shape[0] <= spec.degree_alpha or vr.shape[0] <= spec.degree_re:
        raise ValueError(f"degree too high for the node count: {spec} on {env}")
    return np.linalg.pinv(va), np.linalg.pinv(vr)


def fit_samples(samples: Mapping[str, Any], env: Envelope, spec: SurrogateSpec) -> jnp.ndarray:
    """Least-squares coefficients from samples on `env.node_grid()`.

    `samples[C]` has shape (n_alpha, n_re). Returns W of shape (3, degree_alpha+1, degree_re+1)
    in the order CL, CD, CM. Linear in the samples, so it differentiates through JAX.
    """
    pa, pr = _projectors(env, spec)
    return jnp.stack([pa @ jnp.asarray(samples[c]) @ pr.T for c in COEFFICIENTS])


def fit(design: Any, env: Envelope, spec: SurrogateSpec) -> jnp.ndarray:
    """Fit the surrogate for one design (18,) to NeuralFoil. Returns W (3, ka+1, kr+1)."""
    from . import neuralfoil_jax

    model = neuralfoil_jax.load_model(spec.model_size)  # outside jit: the cache holds arrays
    return _fit_jit(jnp.asarray(design, dtype=jnp.float64), model, env, spec)


def _fit_impl(design: jnp.ndarray, model: Any, env: Envelope, spec: SurrogateSpec) -> jnp.ndarray:
    from . import neuralfoil_jax

    alpha_deg, re = env.node_grid()
    out = neuralfoil_jax.aero(model, design, jnp.asarray(alpha_deg), jnp.asarray(re))
    return fit_samples(out, env, spec)


_fit_jit = jax.jit(_fit_impl, static_argnums=(2, 3))


def fit_flat_plate(env: Envelope, spec: SurrogateSpec) -> np.ndarray:
    """Coefficients of the flat plate fitted on the envelope: a design-free reference model."""
    alpha_deg, _ = env.node_grid()
    cl, cd, cm = flat_plate(np.deg2rad(alpha_deg))
    return np.asarray(fit_samples({"CL": cl, "CD": cd, "CM": cm}, env, spec))


def scaled_inputs(alpha: Any, log10_re: Any, env: Envelope, ops: Ops) -> tuple[Any, Any]:
    """Map alpha (rad) and log10 Re to [-1, 1] over the envelope. Scaled alpha is returned
    unclamped (see `alpha_basis`); scaled log10 Re is clamped at the envelope's edges."""
    sa = (2.0 * alpha - (env.alpha_min + env.alpha_max)) / (env.alpha_max - env.alpha_min)
    sr = (2.0 * log10_re - (env.log_re_min + env.log_re_max)) / (env.log_re_max - env.log_re_min)
    return sa, ops.fmax(-1.0, ops.fmin(1.0, sr))


def gate(alpha: Any, env: Envelope, slope: float, ops: Ops, margin_deg: float = 0.0) -> Any:
    """Smooth indicator of the fitted alpha range widened by `margin_deg` on each side:
    ~1 inside, 0.5 at the widened edges, ~0 beyond (alpha in rad, slope in 1/rad)."""
    m = float(np.deg2rad(margin_deg))
    return 0.5 * (ops.tanh(slope * (alpha - env.alpha_min + m)) - ops.tanh(slope * (alpha - env.alpha_max - m)))


def blend(polynomial: tuple[Any, Any, Any], alpha: Any, env: Envelope, spec: SurrogateSpec,
          ops: Ops) -> tuple[Any, Any, Any]:
    """gate * polynomial + (1 - gate) * flat plate, per coefficient."""
    g = gate(alpha, env, spec.gate_slope, ops, spec.gate_margin_deg)
    plate = flat_plate(alpha, ops)
    return tuple(g * p + (1.0 - g) * f for p, f in zip(polynomial, plate))  # type: ignore[return-value]


def evaluate(W: Any, alpha: Any, re: Any, env: Envelope, spec: SurrogateSpec,
             ops: Ops = NUMPY) -> tuple[Any, Any, Any]:
    """Blended surrogate (CL, CD, CM) at arrays alpha (rad) and Re of one shape (NumPy or JAX)."""
    xp = jnp if ops is JAX else np
    sa, sr = scaled_inputs(alpha, ops.log10(re), env, ops)
    ta = xp.stack(alpha_basis(sa, spec.degree_alpha, ops), axis=-1)
    tr = xp.stack(chebyshev_vector(sr, spec.degree_re), axis=-1)
    poly = tuple(xp.einsum("...i,ij,...j->...", ta, W[k], tr) for k in range(3))
    return blend(poly, alpha, env, spec, ops)


def _chebyshev_scan(s: jnp.ndarray, first: jnp.ndarray, n: int) -> jnp.ndarray:
    """n terms of the three-term recurrence x_{k+1} = 2 s x_k - x_{k-1} from (1, first), as a
    `lax.scan` (one loop in the compiled graph, where the unrolled recurrence of a degree-100
    basis makes XLA compile for minutes)."""
    def step(carry: tuple[jnp.ndarray, jnp.ndarray], _: None) -> tuple[tuple[jnp.ndarray, jnp.ndarray], jnp.ndarray]:
        a, b = carry
        return (b, 2.0 * s * b - a), a
    return jax.lax.scan(step, (jnp.ones_like(s), first), None, length=n)[1]


def point_jax(W: jnp.ndarray, z: jnp.ndarray, env: Envelope, spec: SurrogateSpec) -> jnp.ndarray:
    """`evaluate` at one point z = (alpha rad, log10 Re) in JAX, W (3, ka+1, kr+1): the same
    model (basis continued linearly past the alpha edges, Re clamped, the flat-plate blend),
    with the Chebyshev recurrences as loops, so that a high-degree fit compiles in seconds and
    its derivatives in z (value, Jacobian, Hessian) come from JAX. Returns (CL, CD, CM)."""
    alpha = z[0]
    sa, sr = scaled_inputs(alpha, z[1], env, JAX)
    c = jnp.clip(sa, -1.0, 1.0)
    ka = spec.degree_alpha
    t = _chebyshev_scan(c, c, ka + 1)
    dt = jnp.concatenate([jnp.zeros(1), jnp.arange(1, ka + 1) * _chebyshev_scan(c, 2.0 * c, ka)])  # T_k' = k U_{k-1}
    ta = t + dt * (sa - c)
    tr = _chebyshev_scan(sr, sr, spec.degree_re + 1)
    poly = jnp.einsum("i,kij,j->k", ta, W, tr)
    g = gate(alpha, env, spec.gate_slope, JAX, spec.gate_margin_deg)
    return g * poly + (1.0 - g) * jnp.stack(flat_plate(alpha, JAX))


def evaluate_point(W: np.ndarray, alpha: float, re: float, env: Envelope,
                   spec: SurrogateSpec) -> tuple[float, float, float]:
    """`evaluate` at one point in plain floats, W (3, ka+1, kr+1): the same formula (the same
    basis and blend functions, with `MATH` ops), several times faster per call than the array
    path, for callers that evaluate one point at a time (the adaptive integrator of
    `codesign.inner.verify`, ~10^4 calls per audited trajectory)."""
    sa, sr = scaled_inputs(alpha, math.log10(re), env, MATH)
    ta = np.array(alpha_basis(sa, spec.degree_alpha, MATH))
    tr = np.array(chebyshev_vector(sr, spec.degree_re))
    cl, cd, cm = (ta @ W) @ tr  # W (3, ka+1, kr+1) -> (3, kr+1) -> (3,)
    return blend((float(cl), float(cd), float(cm)), alpha, env, spec, MATH)
