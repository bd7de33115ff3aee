"""JAX port of NeuralFoil 0.3.3's ``get_aero_from_kulfan_parameters`` (CL, CD, CM, confidence).

The network weights are read at run time from the installed ``neuralfoil`` package
(they are not part of this repository). Only the four integral outputs are computed,
so the last (linear) layer is cut to its first four rows; boundary-layer outputs are
not ported. Everything is float64 (``codesign`` enables ``jax_enable_x64``).

Algorithm (as in neuralfoil/main.py): build 25 scaled inputs, evaluate the swish MLP on
the airfoil and on its mirror image (upper/lower weights swapped and negated, LE weight
and sin(2 alpha) negated, xtr_upper/xtr_lower swapped), subtract the squared Mahalanobis distance / (2 * 25) from
each raw confidence logit, un-flip (negate CL, CM) and average, then unscale.
"""

from __future__ import annotations

import functools
import importlib.util
from pathlib import Path
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .. import geometry
from ..task import MODEL_SIZES

# ``import codesign`` is meant to enable float64, but if the package is resolved as a
# namespace package (stale editable install made before src/codesign/__init__.py existed)
# that never runs. The 1e-10 agreement with NeuralFoil needs float64, so make sure here.
if not jax.config.jax_enable_x64:
    jax.config.update("jax_enable_x64", True)

N_INPUTS: int = 25
OUTPUT_KEYS: tuple[str, ...] = ("analysis_confidence", "CL", "CD", "CM")

# Same overflow guard as neuralfoil.main._sigmoid: 10 / finfo(float64).max.
_LN_EPS: float = float(np.log(10 / np.finfo(np.float64).max))

# Mirror-image map of the 25 inputs: x_flipped = x[_FLIP_PERM] * _FLIP_SIGN.
_FLIP_PERM: np.ndarray = np.array(
    [*range(8, 16), *range(0, 8), 16, 17, 18, 19, 20, 21, 22, 24, 23]
)
_FLIP_SIGN: np.ndarray = np.array([-1.0] * 16 + [-1.0, 1.0, -1.0] + [1.0] * 6)
# Un-flip the 4 outputs: confidence and CD unchanged, CL and CM negated.
_UNFLIP_SIGN: np.ndarray = np.array([1.0, -1.0, 1.0, -1.0])


class NeuralFoilModel(NamedTuple):
    """NeuralFoil network as a pytree of float64 (or float32: ``load_model``) arrays.

    weights[k]: (n_out_k, n_in_k); biases[k]: (n_out_k,); the last layer is cut to 4
    outputs. mean_inputs: (25,) and inv_cov_inputs: (25, 25) describe the training
    distribution in the scaled-input space.
    """

    weights: tuple[jax.Array, ...]
    biases: tuple[jax.Array, ...]
    mean_inputs: jax.Array
    inv_cov_inputs: jax.Array


def _weights_dir() -> Path:
    """Directory of NeuralFoil's .npz files, found without importing neuralfoil."""
    spec = importlib.util.find_spec("neuralfoil")
    if spec is None or not spec.submodule_search_locations:
        raise ImportError("the 'neuralfoil' package is not installed")
    return Path(list(spec.submodule_search_locations)[0]) / "nn_weights_and_biases"


@functools.lru_cache(maxsize=None)
def load_model(model_size: str = "xxxlarge", precision: str = "float64") -> NeuralFoilModel:
    """Load (and cache) one NeuralFoil network size as a ``NeuralFoilModel`` whose arrays
    are float64 (the default, NeuralFoil's own arithmetic) or `precision` = "float32":
    ``aero`` then runs the network in float32 (about twice as fast on a CPU)."""
    if precision not in ("float64", "float32"):
        raise ValueError(f"precision must be 'float64' or 'float32', got {precision!r}")
    if model_size not in MODEL_SIZES:
        raise ValueError(f"Unknown model_size {model_size!r}; valid sizes: {list(MODEL_SIZES)}")
    folder = _weights_dir()
    with np.load(folder / f"nn-{model_size}.npz") as npz:
        params = {k: np.asarray(npz[k]) for k in npz.files}
    with np.load(folder / "scaled_input_distribution.npz") as npz:
        mean = np.asarray(npz["mean_inputs_scaled"])
        inv_cov = np.asarray(npz["inv_cov_inputs_scaled"])
    layers = sorted({int(k.split(".")[1]) for k in params})
    weights = [np.asarray(params[f"net.{i}.weight"], np.float64) for i in layers]
    biases = [np.asarray(params[f"net.{i}.bias"], np.float64) for i in layers]
    weights[-1], biases[-1] = weights[-1][: len(OUTPUT_KEYS)], biases[-1][: len(OUTPUT_KEYS)]
    dtype = jnp.dtype(precision)
    return NeuralFoilModel(
        weights=tuple(jnp.asarray(w, dtype) for w in weights),
        biases=tuple(jnp.asarray(b, dtype) for b in biases),
        mean_inputs=jnp.asarray(mean, dtype),
        inv_cov_inputs=jnp.asarray(inv_cov, dtype),
    )


def scaled_inputs(
    design: Any,
    alpha_deg: Any,
    Re: Any,
    n_crit: Any = 9.0,
    xtr_upper: Any = 1.0,
    xtr_lower: Any = 1.0,
) -> jax.Array:
    """NeuralFoil's 25 scaled network inputs, shape broadcast(...) + (25,).

    design (..., 18); alpha in degrees; Re dimensionless; n_crit; xtr as x/c.
    """
    design = jnp.asarray(design, jnp.float64)
    a = jnp.deg2rad(jnp.asarray(alpha_deg, jnp.float64))
    cos_a = jnp.cos(a)
    scalars = [
        design[..., 16],
        design[..., 17] * 50,
        jnp.sin(2 * a),
        cos_a,
        1 - cos_a**2,
        (jnp.log(jnp.asarray(Re, jnp.float64)) - 12.5) / 3.5,
        (jnp.asarray(n_crit, jnp.float64) - 9) / 4.5,
        jnp.asarray(xtr_upper, jnp.float64),
        jnp.asarray(xtr_lower, jnp.float64),
    ]
    shape = jnp.broadcast_shapes(design.shape[:-1], *(jnp.shape(s) for s in scalars))
    weights = jnp.broadcast_to(design[..., :16], shape + (16,))
    columns = jnp.stack([jnp.broadcast_to(s, shape) for s in scalars], axis=-1)
    return jnp.concatenate([weights, columns], axis=-1)


def _net(model: NeuralFoilModel, x: jax.Array) -> jax.Array:
    """Raw MLP with swish activations: (..., 25) -> (..., 4) latent outputs."""
    n_layers = len(model.weights)
    for k, (w, b) in enumerate(zip(model.weights, model.biases)):
        x = x @ w.T + b
        if k < n_layers - 1:
            x = x * jax.nn.sigmoid(x)  # swish, x / (1 + exp(-x)), overflow-safe
    return x


def _net_with_confidence_penalty(model: NeuralFoilModel, x: jax.Array) -> jax.Array:
    """MLP outputs with squared Mahalanobis distance / (2 * 25) taken off the confidence logit."""
    y = _net(model, x)
    dx = x - model.mean_inputs
    d2 = jnp.sum((dx @ model.inv_cov_inputs) * dx, axis=-1)
    return y.at[..., 0].add(-d2 / (2 * N_INPUTS))


def aero(
    model: NeuralFoilModel,
    design: Any,
    alpha_deg: Any,
    Re: Any,
    n_crit: Any = 9.0,
    xtr_upper: Any = 1.0,
    xtr_lower: Any = 1.0,
) -> dict[str, jax.Array]:
    """NeuralFoil CL, CD, CM and analysis_confidence (all dimensionless).

    design: (18,) Kulfan vector (see ``codesign.geometry``), or (..., 18);
    alpha_deg: angle of attack in DEGREES; Re: Reynolds number (> 0); n_crit: e^N
    amplification; xtr_upper / xtr_lower: forced transition x/c (1 = free). All
    broadcast together; every output has the broadcast shape. Pure and
    jit/vmap/grad-compatible.
    """
    # the network runs in the model's precision (float64 unless loaded as float32)
    x = scaled_inputs(design, alpha_deg, Re, n_crit, xtr_upper, xtr_lower).astype(model.weights[0].dtype)
    y = _net_with_confidence_penalty(model, x)
    y_flipped = _net_with_confidence_penalty(model, x[..., _FLIP_PERM] * _FLIP_SIGN)
    y_fused = (y + y_flipped * _UNFLIP_SIGN) / 2
    return {
        "analysis_confidence": jax.nn.sigmoid(jnp.clip(y_fused[..., 0], _LN_EPS, -_LN_EPS)),
        "CL": y_fused[..., 1] / 2,
        "CD": jnp.exp((y_fused[..., 2] - 2) * 2),
        "CM": y_fused[..., 3] / 20,
    }


def design_jacobian(
    model: NeuralFoilModel,
    design: Any,
    alpha_deg: Any,
    Re: Any,
    n_crit: Any = 9.0,
    xtr_upper: Any = 1.0,
    xtr_lower: Any = 1.0,
) -> dict[str, jax.Array]:
    """d(output)/d(design) for every case: each value has shape broadcast(...) + (18,).

    Same arguments as ``aero``. Every case depends only on its own copy of the design,
    so one VJP per output (4 in all) gives the full Jacobian; on 1024 points this is
    about 4x cheaper than ``jax.jacfwd`` over the 18 parameters.
    """
    design = jnp.asarray(design, jnp.float64)
    shape = jnp.broadcast_shapes(
        design.shape[:-1], *(jnp.shape(v) for v in (alpha_deg, Re, n_crit, xtr_upper, xtr_lower))
    )
    per_case = jnp.broadcast_to(design, shape + (geometry.N_PARAMS,))
    out, pullback = jax.vjp(
        lambda d: aero(model, d, alpha_deg, Re, n_crit, xtr_upper, xtr_lower), per_case
    )
    zeros = {k: jnp.zeros_like(v) for k, v in out.items()}
    return {k: pullback({**zeros, k: jnp.ones_like(out[k])})[0] for k in OUTPUT_KEYS}


_aero_jit = jax.jit(aero)


def aero_numpy(
    design: Any,
    alpha_deg: Any,
    Re: Any,
    n_crit: Any = 9.0,
    xtr_upper: Any = 1.0,
    xtr_lower: Any = 1.0,
    model_size: str = "xxxlarge",
) -> dict[str, np.ndarray]:
    """Convenience wrapper: validated design (18,), jitted ``aero``, numpy outputs."""
    vec = geometry.validate_design(design)
    out = _aero_jit(load_model(model_size), vec, alpha_deg, Re, n_crit, xtr_upper, xtr_lower)
    return {k: np.asarray(v) for k, v in out.items()}
