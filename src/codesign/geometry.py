"""Airfoil design vector: 18 Kulfan (CST) parameters in NeuralFoil's order.

Layout of a design ``x`` (shape ``(18,)``, all chord-normalised, dimensionless):

* ``x[0:8]``   upper-surface CST weights, leading edge to trailing edge
* ``x[8:16]``  lower-surface CST weights, leading edge to trailing edge
* ``x[16]``    leading-edge-modification (LEM) weight
* ``x[17]``    trailing-edge thickness, y/c

This module only depends on numpy (and the standard library).
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

N_WEIGHTS_PER_SIDE: int = 8
N_PARAMS: int = 2 * N_WEIGHTS_PER_SIDE + 2

PARAM_NAMES: list[str] = [
    *(f"upper_{i}" for i in range(N_WEIGHTS_PER_SIDE)),
    *(f"lower_{i}" for i in range(N_WEIGHTS_PER_SIDE)),
    "leading_edge_weight",
    "TE_thickness",
]

KULFAN_KEYS: tuple[str, ...] = (
    "upper_weights",
    "lower_weights",
    "leading_edge_weight",
    "TE_thickness",
)

#: NACA 4412 as fitted by AeroSandbox 4.2.10
#: (``asb.Airfoil("naca4412").to_kulfan_airfoil(n_weights_per_side=8)``), rounded.
NACA4412: np.ndarray = np.array(
    [
        *[0.18109497, 0.21268419, 0.28098503, 0.24864887,
          0.2402814, 0.27262843, 0.25776474, 0.27817638],
        *[-0.16965146, -0.09364138, -0.06345896, -0.0067966,
          -0.0902447, 0.02081845, -0.03575216, -0.00223623],
        0.10647,
        0.00257,
    ],
    dtype=np.float64,
)

#: Sanity box every design must lie in (inclusive). This rejects garbage input
#: (typos, wrong units, diverged optimisers); it is NOT the optimisation's design box
#: (that is the task's, `Task.design_box()`: this box with the TE thickness narrowed by
#: the task file's ``[design]`` section) and says nothing about where NeuralFoil is
#: accurate (see ``analysis_confidence``).
LOWER_BOUNDS: np.ndarray = np.array(
    [-0.3] * N_WEIGHTS_PER_SIDE + [-1.0] * N_WEIGHTS_PER_SIDE + [-1.0, 0.0],
    dtype=np.float64,
)
UPPER_BOUNDS: np.ndarray = np.array(
    [1.0] * N_WEIGHTS_PER_SIDE + [0.5] * N_WEIGHTS_PER_SIDE + [1.5, 0.05],
    dtype=np.float64,
)

#: Index of the trailing-edge thickness in a design vector.
TE_INDEX: int = N_PARAMS - 1

#: The design search's scale per parameter (chord units), shared by every search that needs
#: one (the evolutionary and CMA-ES baselines' initial spread, NGOpt's, nested-sqp's scaling):
#: 0.02 for the 16 CST weights and the LE weight (NACA 4412's are 0.002..0.28), 0.002 for the
#: TE thickness (NACA 4412: 0.00257; the tasks' TE box is [0, 0.01], so a fifth of its width).
SEARCH_SPREAD: np.ndarray = np.array([0.02] * (N_PARAMS - 1) + [0.002])
SEARCH_SPREAD.setflags(write=False)

#: The seeded start's standard deviation per parameter, as a fraction of `SEARCH_SPREAD`
#: (`seeded_start`): 2e-5 chord per CST weight and the LE weight, 2e-6 chord for the TE thickness.
SEEDED_START_SCALE: float = 1e-3


class DesignError(ValueError):
    """A design vector, Kulfan dict or design file is malformed or out of bounds."""


def _as_vector(x: Any) -> np.ndarray:
    """Convert to a finite float64 array of shape (18,); no bounds check."""
    if isinstance(x, Mapping):
        return from_kulfan_dict(x)
    try:
        raw = np.asarray(x)
    except (TypeError, ValueError) as exc:
        raise DesignError(f"design is not a numeric array: {exc}") from exc
    if raw.dtype.kind not in "iuf":
        raise DesignError(
            f"design must be numeric (int/float), got dtype {raw.dtype}"
        )
    if raw.shape != (N_PARAMS,):
        raise DesignError(
            f"design must have shape ({N_PARAMS},) (8 upper, 8 lower, LE weight, "
            f"TE thickness), got shape {raw.shape}"
        )
    vec = raw.astype(np.float64)
    bad = np.flatnonzero(~np.isfinite(vec))
    if bad.size:
        names = ", ".join(f"{PARAM_NAMES[i]}={float(vec[i])}" for i in bad)
        raise DesignError(f"design has non-finite entries: {names}")
    return vec


def validate_design(x: Any) -> np.ndarray:
    """Check a design and return it as a float64 array of shape (18,).

    Accepts a sequence/array of 18 numbers or a NeuralFoil Kulfan dict. Raises
    ``DesignError`` for wrong length, non-numeric or non-finite entries, bad dict
    keys, or entries outside ``[LOWER_BOUNDS, UPPER_BOUNDS]``.
    """
    vec = _as_vector(x)
    bounds = zip(vec.tolist(), LOWER_BOUNDS.tolist(), UPPER_BOUNDS.tolist())
    for i, (v, lo, hi) in enumerate(bounds):
        if v < lo:
            raise DesignError(
                f"{PARAM_NAMES[i]} = {v!r} is below its lower bound {lo!r}"
            )
        if v > hi:
            raise DesignError(
                f"{PARAM_NAMES[i]} = {v!r} is above its upper bound {hi!r}"
            )
    return vec


def check_in_box(x: Any, lower: np.ndarray, upper: np.ndarray,
                 where: Sequence[tuple[str, str]]) -> np.ndarray:
    """Check a design against the box ``[lower, upper]`` (inclusive, chord units, shape (18,)).

    ``where[i]`` names where parameter i's (lower, upper) bound comes from (a task file's
    section and key, say), quoted in the ``DesignError`` raised for the first entry outside.
    Returns the design as a float64 array of shape (18,); no sanity-box check (call
    ``validate_design`` first).
    """
    vec = _as_vector(x)
    for i, (v, lo, hi) in enumerate(zip(vec.tolist(), np.asarray(lower, dtype=np.float64).tolist(),
                                        np.asarray(upper, dtype=np.float64).tolist())):
        if v < lo:
            raise DesignError(f"{PARAM_NAMES[i]} = {v!r} is below the task's design bound {lo!r} "
                              f"({where[i][0]})")
        if v > hi:
            raise DesignError(f"{PARAM_NAMES[i]} = {v!r} is above the task's design bound {hi!r} "
                              f"({where[i][1]})")
    return vec


def seeded_start(seed: int, lower: np.ndarray | None = None, upper: np.ndarray | None = None,
                 scale: float = SEEDED_START_SCALE) -> np.ndarray:
    """The starting design (18,) of seed `seed`: NACA 4412, perturbed unless the seed is 0.

        x = clip(NACA4412 + scale * SEARCH_SPREAD * z, lower, upper),
        z ~ N(0, I_18) drawn by ``numpy.random.default_rng(seed).standard_normal(18)``,

    so parameter i moves by a Gaussian of standard deviation ``scale * SEARCH_SPREAD[i]``
    (default 1e-3: 2e-5 chord per weight, 2e-6 chord for the TE thickness). **Seed 0 is NACA
    4412 itself, bit for bit** (no draw, no clip). The same seed gives the same start; the
    draw uses a generator of its own, so a strategy's `rng` is not advanced. Rounding-sensitive
    strategies (the nested family) start here, so the bench's seeds sample their path
    (reports/NOTES.md, "The nested path is sensitive to rounding").

    `lower`, `upper` (18,) are the design box (chord units; a strategy passes its task's,
    `Task.design_box()`), default the sanity box. Returns a float64 copy inside the sanity box
    and ``[lower, upper]``; raises ``DesignError`` when NACA 4412 (seed 0) lies outside them.
    """
    lower = LOWER_BOUNDS if lower is None else np.asarray(lower, dtype=np.float64)
    upper = UPPER_BOUNDS if upper is None else np.asarray(upper, dtype=np.float64)
    where = [("the design box's lower bound", "the design box's upper bound")] * N_PARAMS
    if seed == 0:
        x = NACA4412.copy()
    else:
        z = np.random.default_rng(seed).standard_normal(N_PARAMS)
        x = np.clip(NACA4412 + scale * SEARCH_SPREAD * z, lower, upper)
    return check_in_box(validate_design(x), lower, upper, where)


def from_kulfan_dict(d: Mapping[str, Any]) -> np.ndarray:
    """Kulfan dict (NeuralFoil keys) -> design array (18,), float64; no bounds check."""
    keys = set(d.keys())
    missing = [k for k in KULFAN_KEYS if k not in keys]
    extra = sorted(str(k) for k in keys - set(KULFAN_KEYS))
    if missing or extra:
        raise DesignError(
            f"Kulfan dict must have exactly the keys {list(KULFAN_KEYS)}; "
            f"missing {missing}, unexpected {extra}"
        )
    parts: list[np.ndarray] = []
    for key, size in zip(KULFAN_KEYS, (N_WEIGHTS_PER_SIDE, N_WEIGHTS_PER_SIDE, 1, 1)):
        try:
            arr = np.asarray(d[key])
        except (TypeError, ValueError) as exc:
            raise DesignError(f"Kulfan entry {key!r} is not numeric: {exc}") from exc
        if arr.dtype.kind not in "iuf":
            raise DesignError(f"Kulfan entry {key!r} must be numeric, got dtype {arr.dtype}")
        if arr.size != size or arr.ndim > 1:
            raise DesignError(
                f"Kulfan entry {key!r} must hold {size} number(s), got shape {arr.shape}"
            )
        parts.append(arr.reshape(-1).astype(np.float64))
    return _as_vector(np.concatenate(parts))


def to_kulfan_dict(x: Any) -> dict[str, Any]:
    """Design -> the Kulfan dict NeuralFoil's ``get_aero_from_kulfan_parameters`` takes.

    ``x`` of shape (18,) gives weights of shape (8,) and float LE weight / TE thickness.
    ``x`` of shape (N, 18) gives NeuralFoil's vectorised layout: weights (8, N),
    LE weight and TE thickness (N,). No bounds check.
    """
    arr = np.asarray(x, dtype=np.float64)
    if arr.ndim == 2 and arr.shape[1] == N_PARAMS:
        if not np.all(np.isfinite(arr)):
            raise DesignError("batched design has non-finite entries")
        return {
            "upper_weights": arr[:, :8].T.copy(),
            "lower_weights": arr[:, 8:16].T.copy(),
            "leading_edge_weight": arr[:, 16].copy(),
            "TE_thickness": arr[:, 17].copy(),
        }
    vec = _as_vector(x)
    return {
        "upper_weights": vec[:8].copy(),
        "lower_weights": vec[8:16].copy(),
        "leading_edge_weight": float(vec[16]),
        "TE_thickness": float(vec[17]),
    }


def load_design(path: str | Path) -> np.ndarray:
    """Read a validated design (18,) from JSON.

    The file holds a list of 18 numbers, a Kulfan dict, or an object whose
    ``"design"`` key holds either. Errors raise ``DesignError`` naming the file.
    """
    path = Path(path)
    try:
        content = json.loads(path.read_text())
    except OSError as exc:
        raise DesignError(f"{path}: cannot read design file: {exc}") from exc
    except json.JSONDecodeError as exc:
        raise DesignError(f"{path}: not valid JSON: {exc}") from exc
    if isinstance(content, dict) and "design" in content:
        content = content["design"]
    try:
        return validate_design(content)
    except DesignError as exc:
        raise DesignError(f"{path}: {exc}") from exc


def save_design(path: str | Path, x: Any, **metadata: Any) -> None:
    """Write ``{"design": [18 floats], "kulfan": {...}, **metadata}`` as JSON.

    The design is validated first; metadata must be JSON-serialisable and must not
    use the keys "design" or "kulfan".
    """
    path = Path(path)
    vec = validate_design(x)
    clash = {"design", "kulfan"} & set(metadata)
    if clash:
        raise DesignError(f"{path}: metadata may not use reserved keys {sorted(clash)}")
    kulfan = to_kulfan_dict(vec)
    payload = {
        "design": vec.tolist(),
        "kulfan": {k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in kulfan.items()},
        **metadata,
    }
    try:
        text = json.dumps(payload, indent=2)
    except (TypeError, ValueError) as exc:
        raise DesignError(f"{path}: metadata is not JSON-serialisable: {exc}") from exc
    try:
        path.write_text(text + "\n")
    except OSError as exc:
        raise DesignError(f"{path}: cannot write design file: {exc}") from exc


def thickness_margin(x: Any, t_min: float) -> Any:
    """The thickness rule: ``upper_i - lower_i - t_min`` for i = 0..7; shape (..., 8).

    ``t_min`` (chord units) is the task's ``[constraints] thickness_min`` (the paper's
    "5 % chord", read on the CST weights as in the paper's code). Feasible when all entries
    are >= 0. Pure array arithmetic, so it works on numpy and jax arrays of shape
    (..., 18) and is differentiable.
    """
    return x[..., :8] - x[..., 8:16] - t_min


def te_margin(x: Any) -> Any:
    """Trailing-edge thickness (must be >= 0); shape (...,) for x of shape (..., 18)."""
    return x[..., 17]


def _cosspace(n: int) -> np.ndarray:
    """n cosine-spaced points on [0, 1] (same as ``aerosandbox.numpy.cosspace``)."""
    x = 0.5 + 0.5 * np.cos(np.linspace(np.pi, 0.0, n))
    x[0], x[-1] = 0.0, 1.0
    return x


def _surfaces(vec: np.ndarray, n_points_per_side: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """x/c (n,), y_upper/c (n,), y_lower/c (n,) from LE to TE on cosine spacing."""
    if n_points_per_side < 2:
        raise ValueError(f"n_points_per_side must be >= 2, got {n_points_per_side}")
    xc = _cosspace(n_points_per_side)
    n = N_WEIGHTS_PER_SIDE - 1  # Bernstein polynomial order
    k = np.arange(n + 1)
    binom = np.array([math.comb(n, int(i)) for i in k], dtype=np.float64)
    bernstein = binom[:, None] * xc[None, :] ** k[:, None] * (1 - xc[None, :]) ** (n - k)[:, None]
    class_fn = np.sqrt(xc) * (1 - xc)
    y_upper = class_fn * (vec[:8] @ bernstein)
    y_lower = class_fn * (vec[8:16] @ bernstein)
    # Trailing-edge thickness, split half/half.
    y_upper = y_upper + xc * vec[17] / 2
    y_lower = y_lower - xc * vec[17] / 2
    # Kulfan leading-edge modification, as in AeroSandbox 4.2.10's
    # get_kulfan_coordinates: LE_weight * x * (1 - x)^(n_weights + 0.5).
    lem = vec[16] * xc * (1 - xc) ** (N_WEIGHTS_PER_SIDE + 0.5)
    return xc, y_upper + lem, y_lower + lem


def coordinates(x: Any, n_points_per_side: int = 100) -> np.ndarray:
    """Airfoil coordinates (x/c, y/c), shape (2n-1, 2), Selig order.

    Upper surface from TE to LE, then lower surface from LE back to TE, on
    AeroSandbox's cosine spacing (the LE point is shared).
    """
    vec = _as_vector(x)
    xc, yu, yl = _surfaces(vec, n_points_per_side)
    xs = np.concatenate((xc[::-1], xc[1:]))
    ys = np.concatenate((yu[::-1], yl[1:]))
    return np.stack((xs, ys), axis=1)


def max_thickness(x: Any, n_points_per_side: int = 401) -> float:
    """Maximum of y_upper - y_lower over the chord, in units of chord (reporting only)."""
    _, yu, yl = _surfaces(_as_vector(x), n_points_per_side)
    return float(np.max(yu - yl))
