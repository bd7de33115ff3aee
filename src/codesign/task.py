"""Task definitions: `tasks/*.toml` read into one validated, immutable `Task`.

A task file names its platform file (relative to itself), the flight envelope, the
surrogate's degrees, the OCP (horizon, weights, bounds, initial states), the upper-level
constraint thresholds and the design search's box bound (`[design]`). Every error names the
file and the key.
"""

from __future__ import annotations

import hashlib
import json
import tomllib
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from . import geometry
from .glider import N_STATES, GliderParams
from .surrogate import Envelope, SurrogateSpec

TASKS_DIR = Path(__file__).resolve().parents[2] / "tasks"


class TaskError(ValueError):
    """A task file is missing, malformed or inconsistent."""


@dataclass(frozen=True)
class OCPSpec:
    """The inner optimal-control problem of one task (SI units, angles in rad)."""

    horizon: int
    segments: int
    uniform_steps: bool
    cold_levels: int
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
class VerifySpec:
    """Acceptance thresholds of `codesign verify` (the task file's `[verify]` section).

    local_error_max: largest one-interval gap, scaled per state component by
    max(1, max_t |x_i|); refinement_change_max: relative change of Phi under 2x refinement;
    replay_change_max: relative change of a terminal cost when the controls are flown open
    loop; cl_rms_max / cd_rel_rms_max / cm_rms_max: the surrogate against NeuralFoil along
    the path (CD relative); rtol / atol: the adaptive integrator's tolerances."""

    local_error_max: float = 1e-3
    refinement_change_max: float = 0.01
    replay_change_max: float = 0.05
    cl_rms_max: float = 0.03
    cd_rel_rms_max: float = 0.10
    cm_rms_max: float = 0.01
    rtol: float = 1e-10
    atol: float = 1e-10

    @classmethod
    def from_mapping(cls, d: Mapping[str, Any], where: str) -> "VerifySpec":
        """Every key is required (thresholds are decided in the task file, before any result)."""
        values = {}
        for key in cls.__dataclass_fields__:
            v = _number(d, key, f"{where} [verify]")
            if not v > 0:
                raise TaskError(f"{where} [verify]: '{key}' must be a positive number, got {v!r}")
            values[key] = v
        unknown = sorted(set(d) - set(cls.__dataclass_fields__))
        if unknown:
            raise TaskError(f"{where} [verify]: unknown key(s) {unknown}")
        return cls(**values)


@dataclass(frozen=True)
class ScoreSpec:
    """The scoring rule's two numbers (the task file's `[score]` section; `codesign.scoring`).

    homotopy_steps: K, warm steps on the straight line in psi from NACA 4412 to the design
    (0: no homotopy start); verify_candidates: how many of a state's converged candidates,
    lowest objective first, are audited before the lowest objective counts unverified."""

    homotopy_steps: int = 8
    verify_candidates: int = 3

    @classmethod
    def from_mapping(cls, d: Mapping[str, Any], where: str) -> "ScoreSpec":
        """Every key is required (the rule is decided in the task file, before any result)."""
        unknown = sorted(set(d) - set(cls.__dataclass_fields__))
        if unknown:
            raise TaskError(f"{where} [score]: unknown key(s) {unknown}")
        values = {}
        for key, least in (("homotopy_steps", 0), ("verify_candidates", 1)):
            v = _number(d, key, f"{where} [score]")
            if v != int(v) or v < least:
                raise TaskError(f"{where} [score]: '{key}' must be an integer >= {least}, got {d[key]!r}")
            values[key] = int(v)
        return cls(**values)


#: The task file's section and keys of the design box, by design-vector index.
DESIGN_SECTION = "design"
DESIGN_KEYS: dict[int, tuple[str, str]] = {geometry.TE_INDEX: ("te_thickness_min", "te_thickness_max")}


@dataclass(frozen=True)
class DesignSpec:
    """The box bound of the design search (chord units): the geometry sanity box
    (`geometry.LOWER_BOUNDS` / `UPPER_BOUNDS`) with the trailing-edge thickness narrowed to
    [te_thickness_min, te_thickness_max]. Every strategy searches inside it and the Evaluator
    refuses a design outside it."""

    te_thickness_min: float
    te_thickness_max: float

    def box(self) -> tuple[np.ndarray, np.ndarray]:
        """(lower (18,), upper (18,)), float64 copies, chord units."""
        lower, upper = geometry.LOWER_BOUNDS.copy(), geometry.UPPER_BOUNDS.copy()
        lower[geometry.TE_INDEX] = self.te_thickness_min
        upper[geometry.TE_INDEX] = self.te_thickness_max
        return lower, upper


@dataclass(frozen=True)
class Task:
    name: str
    path: str
    glider: GliderParams
    envelope: Envelope
    surrogate: SurrogateSpec
    ocp: OCPSpec
    constraints: ConstraintSpec
    design: DesignSpec
    paper: Mapping[str, float] = field(default_factory=dict)
    verify: VerifySpec = field(default_factory=VerifySpec)
    score: ScoreSpec = field(default_factory=ScoreSpec)

    @property
    def n_states(self) -> int:
        return len(self.ocp.initial_states)

    def design_box(self) -> tuple[np.ndarray, np.ndarray]:
        """The design search's box (lower (18,), upper (18,)), chord units: see DesignSpec."""
        return self.design.box()

    def design_bound_sources(self) -> list[tuple[str, str]]:
        """Where each parameter's (lower, upper) design bound comes from, for error messages:
        the task file's [design] key, or the geometry sanity box."""
        sanity = ("geometry.LOWER_BOUNDS", "geometry.UPPER_BOUNDS")
        keys = {i: tuple(f"{self.path} [{DESIGN_SECTION}] {k}" for k in ks) for i, ks in DESIGN_KEYS.items()}
        return [keys.get(i, sanity) for i in range(geometry.N_PARAMS)]

    def check_design(self, design: Any) -> np.ndarray:
        """A design (18,) inside the sanity box and the task's design box, as float64; raises
        geometry.DesignError naming the parameter, its value, the bound and its task file key."""
        psi = geometry.validate_design(design)
        return geometry.check_in_box(psi, *self.design_box(), self.design_bound_sources())

    def fingerprint(self) -> str:
        """Hash of everything that changes a cost: cache keys and result provenance use it."""
        d = asdict(self)
        d.pop("path")
        d.pop("paper")
        d.pop("verify")  # audit thresholds change no cost
        d.pop("score")   # the final scoring rule changes no evaluation (result.json records it)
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
            # keep the guess's step length (more steps, a longer guessed manoeuvre); more
            # segments per step keep the guessed duration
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


def _number(d: Mapping[str, Any], key: str, where: str) -> float:
    v = _need(d, key, where)
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v):
        raise TaskError(f"{where}: '{key}' must be a finite number, got {v!r}")
    return float(v)


def _design(raw: Mapping[str, Any], where: str) -> DesignSpec:
    """The [design] section: the TE thickness bounds, inside the sanity box, min < max."""
    if DESIGN_SECTION not in raw:
        raise TaskError(f"{where}: missing section [{DESIGN_SECTION}] (the design search's box bound: "
                        f"te_thickness_min, te_thickness_max, chord units)")
    d = raw[DESIGN_SECTION]
    w = f"{where} [{DESIGN_SECTION}]"
    if not isinstance(d, Mapping):
        raise TaskError(f"{w}: must be a table")
    known = {k for ks in DESIGN_KEYS.values() for k in ks}
    unknown = sorted(set(d) - known)
    if unknown:
        raise TaskError(f"{w}: unknown key(s) {unknown}; known: {sorted(known)}")
    spec = DesignSpec(_number(d, "te_thickness_min", w), _number(d, "te_thickness_max", w))
    i = geometry.TE_INDEX
    lo, hi = float(geometry.LOWER_BOUNDS[i]), float(geometry.UPPER_BOUNDS[i])
    for key, v in (("te_thickness_min", spec.te_thickness_min), ("te_thickness_max", spec.te_thickness_max)):
        if not lo <= v <= hi:
            raise TaskError(f"{w}: '{key}' = {v!r} is outside the geometry sanity box [{lo!r}, {hi!r}]")
    if not spec.te_thickness_min < spec.te_thickness_max:
        raise TaskError(f"{w}: need te_thickness_min < te_thickness_max, got "
                        f"{spec.te_thickness_min!r} >= {spec.te_thickness_max!r}")
    return spec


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
            horizon=int(_need(o, "horizon", w)), segments=int(_need(o, "segments", w)),
            uniform_steps=_flag(o, "uniform_steps", w), cold_levels=int(_need(o, "cold_levels", w)),
            Q=_vector(o, "Q", w), R=float(_need(o, "R", w)),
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
        design = _design(raw, where)
    except TaskError:
        raise
    except (KeyError, TypeError, ValueError) as exc:
        raise TaskError(f"{where}: {exc}") from exc
    _check(ocp, constraints, where)
    return Task(name=str(raw.get("name", path.stem)), path=str(path), glider=glider, envelope=envelope,
                surrogate=surrogate, ocp=ocp, constraints=constraints, design=design,
                paper=dict(raw.get("paper", {})),
                verify=VerifySpec.from_mapping(_need(raw, "verify", where), where),
                score=ScoreSpec.from_mapping(_need(raw, "score", where), where))


def _check(o: OCPSpec, c: ConstraintSpec, where: str) -> None:
    if o.horizon < 1 or o.segments < 1 or o.horizon * o.segments < 2:
        raise TaskError(f"{where} [ocp]: need horizon >= 1, segments >= 1 and at least 2 intervals "
                        f"(horizon x segments), got {o.horizon} x {o.segments}")
    if o.cold_levels < 1 or o.segments % 2 ** (o.cold_levels - 1):
        raise TaskError(f"{where} [ocp]: cold_levels must be >= 1 and 2^(cold_levels - 1) must divide "
                        f"segments, got cold_levels {o.cold_levels}, segments {o.segments}")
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
