"""Task definitions: `tasks/*.toml` read into one validated, immutable `Task`.

A task file names its platform file (relative to itself), the flight envelope, the
surrogate's degrees, the OCP (horizon, weights, bounds, initial states) and the upper-level
constraint thresholds. Every error names the file and the key.
"""

from __future__ import annotations

import hashlib
import json
import tomllib
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from .glider import N_STATES, GliderParams
from .surrogate import Envelope, SurrogateSpec

TASKS_DIR = Path(__file__).resolve().parents[2] / "tasks"


class TaskError(ValueError):
    """A task file is missing, malformed or inconsistent."""


@dataclass(frozen=True)
class OCPSpec:
    """The inner optimal-control problem of one task (SI units, angles in rad)."""

    horizon: int
    Q: tuple[float, ...]
    R: float
    S: float
    x_target: tuple[float, ...]
    initial_states: tuple[tuple[float, ...], ...]
    phi_min: float
    phi_max: float
    u_max: float
    h_min: float
    h_max: float
    duration_guess: float
    ground: bool = False
    touchdown: bool = False
    theta_max: float = float("inf")
    target_x_is_start: bool = False
    max_iter: int = 1000
    tol: float = 1e-6
    max_cpu_time: float = 60.0


@dataclass(frozen=True)
class ConstraintSpec:
    """Upper-level constraints on the design, evaluated over the envelope."""

    confidence_min: float = 0.6
    lift_to_drag_min: float = 2.5
    thickness_min: float = 0.05
    aggregate: str = "mean"


@dataclass(frozen=True)
class Task:
    name: str
    path: str
    glider: GliderParams
    envelope: Envelope
    surrogate: SurrogateSpec
    ocp: OCPSpec
    constraints: ConstraintSpec
    paper: Mapping[str, float] = field(default_factory=dict)

    @property
    def n_states(self) -> int:
        return len(self.ocp.initial_states)

    def fingerprint(self) -> str:
        """Hash of everything that changes a cost: cache keys and result provenance use it."""
        d = asdict(self)
        d.pop("path")
        d.pop("paper")
        return hashlib.sha256(json.dumps(d, sort_keys=True, default=str).encode()).hexdigest()[:16]

    def with_overrides(self, **ocp_or_surrogate: Any) -> "Task":
        """A copy with some OCP / surrogate / envelope fields replaced, validated like a file.
        Changing the horizon alone keeps the guess's time step (duration_guess scales)."""
        ocp_keys = {k: v for k, v in ocp_or_surrogate.items() if k in OCPSpec.__dataclass_fields__}
        sur_keys = {k: v for k, v in ocp_or_surrogate.items() if k in SurrogateSpec.__dataclass_fields__}
        env_keys = {k: v for k, v in ocp_or_surrogate.items() if k in Envelope.__dataclass_fields__}
        unknown = set(ocp_or_surrogate) - set(ocp_keys) - set(sur_keys) - set(env_keys)
        if unknown:
            raise TaskError(f"unknown override(s): {sorted(unknown)}")
        from dataclasses import replace
        if "horizon" in ocp_keys and "duration_guess" not in ocp_keys:
            # keep the guess's time step: the cold guess integrates one step per interval
            ocp_keys["duration_guess"] = self.ocp.duration_guess * int(ocp_keys["horizon"]) / self.ocp.horizon
        ocp = replace(self.ocp, **ocp_keys)
        if "initial_states" in ocp_keys:
            ocp = replace(ocp, initial_states=tuple(tuple(map(float, s)) for s in ocp.initial_states))
        try:
            out = replace(self, ocp=ocp, surrogate=replace(self.surrogate, **sur_keys),
                          envelope=replace(self.envelope, **env_keys))
        except ValueError as exc:
            raise TaskError(f"{self.path}: bad override: {exc}") from exc
        _check(out.ocp, out.constraints, f"{self.path} (with overrides {sorted(ocp_or_surrogate)})")
        return out


def _need(d: Mapping[str, Any], key: str, where: str) -> Any:
    if key not in d:
        raise TaskError(f"{where}: missing key '{key}'")
    return d[key]


def _vector(d: Mapping[str, Any], key: str, where: str, n: int = N_STATES) -> tuple[float, ...]:
    v = _need(d, key, where)
    try:
        arr = np.asarray(v, dtype=float)
    except (TypeError, ValueError) as exc:
        raise TaskError(f"{where}: '{key}' must be a list of numbers") from exc
    if arr.shape != (n,) or not np.all(np.isfinite(arr)):
        raise TaskError(f"{where}: '{key}' must be {n} finite numbers, got {v!r}")
    return tuple(float(a) for a in arr)


def _flag(d: Mapping[str, Any], key: str, where: str) -> bool:
    v = d.get(key, False)
    if not isinstance(v, bool):
        raise TaskError(f"{where}: '{key}' must be true or false, got {v!r}")
    return v


def load_task(name_or_path: str | Path) -> Task:
    """Load `tasks/<name>.toml` (a bare name) or a path to a task file."""
    path = Path(name_or_path)
    if path.suffix != ".toml":
        path = TASKS_DIR / f"{name_or_path}.toml"
    if not path.is_file():
        known = sorted(p.stem for p in TASKS_DIR.glob("*.toml") if p.stem != "glider")
        raise TaskError(f"no task file {path} (known tasks: {', '.join(known)})")
    where = str(path)
    try:
        raw = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise TaskError(f"{where}: not valid TOML: {exc}") from exc
    try:
        platform_path = path.parent / str(_need(raw, "platform", where))
        try:
            platform = tomllib.loads(platform_path.read_text())
        except (OSError, tomllib.TOMLDecodeError) as exc:
            raise TaskError(f"{where}: cannot read platform file {platform_path}: {exc}") from exc
        glider = GliderParams.from_mapping(platform)
        envelope = Envelope.from_mapping(_need(raw, "envelope", where))
        surrogate = SurrogateSpec.from_mapping(_need(raw, "surrogate", where))
        o = _need(raw, "ocp", where)
        w = f"{where} [ocp]"
        states = _need(o, "initial_states", w)
        if not isinstance(states, list) or not states:
            raise TaskError(f"{w}: 'initial_states' must be a non-empty list of states")
        initial = tuple(_vector({"s": s}, "s", f"{w} initial_states[{i}]") for i, s in enumerate(states))
        ocp = OCPSpec(
            horizon=int(_need(o, "horizon", w)), Q=_vector(o, "Q", w), R=float(_need(o, "R", w)),
            S=float(_need(o, "S", w)), x_target=_vector(o, "x_target", w), initial_states=initial,
            phi_min=float(_need(o, "phi_min", w)), phi_max=float(_need(o, "phi_max", w)),
            u_max=float(_need(o, "u_max", w)), h_min=float(_need(o, "h_min", w)),
            h_max=float(_need(o, "h_max", w)), duration_guess=float(_need(o, "duration_guess", w)),
            ground=_flag(o, "ground", w), touchdown=_flag(o, "touchdown", w),
            theta_max=float(o.get("theta_max", float("inf"))),
            target_x_is_start=_flag(o, "target_x_is_start", w),
            max_iter=int(o.get("max_iter", 1000)), tol=float(o.get("tol", 1e-6)),
            max_cpu_time=float(o.get("max_cpu_time", 60.0)),
        )
        c = raw.get("constraints", {})
        constraints = ConstraintSpec(float(c.get("confidence_min", 0.6)), float(c.get("lift_to_drag_min", 2.5)),
                                     float(c.get("thickness_min", 0.05)), str(c.get("aggregate", "mean")))
    except TaskError:
        raise
    except (KeyError, TypeError, ValueError) as exc:
        raise TaskError(f"{where}: {exc}") from exc
    _check(ocp, constraints, where)
    return Task(str(raw.get("name", path.stem)), str(path), glider, envelope, surrogate, ocp,
                constraints, dict(raw.get("paper", {})))


def _check(o: OCPSpec, c: ConstraintSpec, where: str) -> None:
    if o.horizon < 2:
        raise TaskError(f"{where}: horizon must be >= 2, got {o.horizon}")
    if min(o.Q) < 0 or o.R < 0 or o.S < 0:
        raise TaskError(f"{where}: Q, R, S must be >= 0")
    if not (o.phi_min < o.phi_max and o.u_max > 0 and 0 < o.h_min < o.h_max):
        raise TaskError(f"{where}: need phi_min < phi_max, u_max > 0, 0 < h_min < h_max")
    if not (o.h_min * o.horizon <= o.duration_guess <= o.h_max * o.horizon):
        raise TaskError(f"{where}: duration_guess must lie in [N h_min, N h_max]")
    for i, s in enumerate(o.initial_states):
        if not (o.phi_min <= s[3] <= o.phi_max):
            raise TaskError(f"{where}: initial_states[{i}] has phi outside [phi_min, phi_max]")
    if c.aggregate not in ("mean", "min"):
        raise TaskError(f"{where}: constraints.aggregate must be 'mean' or 'min'")
