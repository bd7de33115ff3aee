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
from .tables import Key, TableError, optional, read_table, read_value, unknown_key_message

TASKS_DIR = Path(__file__).resolve().parents[2] / "tasks"


class TaskError(TableError):
    """A task file is missing, malformed or inconsistent (the message names file, section and key)."""


#: the glider's state x (`inner.glider`: m, m, rad, rad, m/s, m/s, rad/s)
STATE_NAMES = ("x", "z", "theta", "phi", "xdot", "zdot", "thetadot")
N_STATES = 7


@dataclass(frozen=True)
class GliderParams:
    """Platform parameters (SI units). Read from `tasks/glider.toml` by `codesign.task`."""

    m_f: float
    m_w: float
    m_e: float
    l: float
    l_e: float
    l_f: float
    l_w: float
    S_w: float
    S_e: float
    c_w: float
    c_e: float
    rho: float = 1.225
    mu: float = 1.789e-5
    g: float = 9.81
    moment_sign: float = 1.0  # +1: physics (nose-up moment raises theta); -1: the paper code's

    @property
    def mass(self) -> float:
        return self.m_f + self.m_w + self.m_e

    @property
    def l_cm(self) -> float:
        """Centre of mass, aft of the origin (m); the elevator mass sits at l + l_e."""
        return (self.m_f * self.l_f + self.m_w * self.l_w + self.m_e * (self.l + self.l_e)) / self.mass

    @property
    def arm_wing(self) -> float:
        """Wing aerodynamic centre, aft of the centre of mass (m)."""
        return self.l_w - self.l_cm

    @property
    def arm_hinge(self) -> float:
        """Elevator hinge, aft of the centre of mass (m)."""
        return self.l - self.l_cm

    @property
    def inertia(self) -> float:
        """Pitch inertia about the centre of mass from the three point masses (kg m^2)."""
        c = self.l_cm
        return (self.m_f * (self.l_f - c) ** 2 + self.m_w * (self.l_w - c) ** 2
                + self.m_e * (self.l + self.l_e - c) ** 2)


#: NeuralFoil's model sizes, smallest first (the `[surrogate] model_size` a task may name)
MODEL_SIZES: tuple[str, ...] = (
    "xxsmall", "xsmall", "small", "medium", "large", "xlarge", "xxlarge", "xxxlarge",
)


@dataclass(frozen=True)
class Envelope:
    """Flight envelope E: alpha in degrees, Re dimensionless (nodes are log10-spaced)."""

    alpha_min_deg: float
    alpha_max_deg: float
    re_min: float
    re_max: float
    n_alpha: int = 32
    n_re: int = 32

    def __post_init__(self) -> None:
        if not (self.alpha_min_deg < self.alpha_max_deg and 0 < self.re_min < self.re_max):
            raise ValueError(f"empty or invalid envelope: {self}")
        if self.n_alpha < 2 or self.n_re < 2:
            raise ValueError(f"envelope needs at least 2 nodes per axis: {self}")

    @property
    def alpha_min(self) -> float:
        return float(np.deg2rad(self.alpha_min_deg))

    @property
    def alpha_max(self) -> float:
        return float(np.deg2rad(self.alpha_max_deg))

    @property
    def log_re_min(self) -> float:
        return float(np.log10(self.re_min))

    @property
    def log_re_max(self) -> float:
        return float(np.log10(self.re_max))

    def node_grid(self) -> tuple[np.ndarray, np.ndarray]:
        """Tensor grid of nodes: (alpha_deg, Re), each of shape (n_alpha, n_re)."""
        sa, sr = chebyshev_nodes(self.n_alpha), chebyshev_nodes(self.n_re)
        alpha = 0.5 * (self.alpha_min_deg + self.alpha_max_deg) + 0.5 * (self.alpha_max_deg - self.alpha_min_deg) * sa
        log_re = 0.5 * (self.log_re_min + self.log_re_max) + 0.5 * (self.log_re_max - self.log_re_min) * sr
        a, r = np.meshgrid(alpha, 10.0 ** log_re, indexing="ij")
        return a, r


@dataclass(frozen=True)
class SurrogateSpec:
    """Polynomial degrees, NeuralFoil model size, blend-gate slope (1/rad) and margin (deg).

    `fit_alpha_deg` > 0 fits the polynomial over alpha in +-fit_alpha_deg on `fit_n_alpha`
    nodes (0: the envelope's own alpha range and node count) with the same gate: the task file
    says it (`Task.fit_grid` gives the grid and spec the polynomial is fitted and evaluated on)."""

    degree_alpha: int = 20
    degree_re: int = 12
    model_size: str = "xxxlarge"
    gate_slope: float = 20.0
    gate_margin_deg: float = 0.0
    fit_alpha_deg: float = 0.0
    fit_n_alpha: int = 0

    @property
    def shape(self) -> tuple[int, int]:
        return (self.degree_alpha + 1, self.degree_re + 1)

    @property
    def n_coefficients(self) -> int:
        """Length of the flat parameter vector w: 3 coefficient matrices."""
        return 3 * self.shape[0] * self.shape[1]


def chebyshev_nodes(n: int) -> np.ndarray:
    """Chebyshev-Gauss nodes cos((2k+1) pi / 2n), k = 0..n-1, on [-1, 1] (descending)."""
    k = np.arange(n)
    return np.cos((2 * k + 1) * np.pi / (2 * n))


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
    start_steps: tuple[float, ...] = ()
    #: "hermite-simpson" or "radau" (`ocp.TRANSCRIPTIONS`); `degree`: Radau's points per interval
    transcription: str = "hermite-simpson"
    degree: int = 3
    #: Radau only: the cold path first solves the coarsest mesh at this lower degree (0: no such level)
    cold_degree: int = 0

    def step_ratios(self) -> np.ndarray:
        """Each step's length relative to a regular step, shape (horizon,): `start_steps`
        for the first steps (a mesh graded finer where the manoeuvre starts), 1 for the rest.
        With `uniform_steps` the ratios are fixed and the duration is the one free quantity."""
        r = np.ones(self.horizon)
        r[:len(self.start_steps)] = self.start_steps
        return r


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
    max(1, max_t |x_i|); refinement_change_max: relative change of Phi under 2x refinement (`verify.refined_task`);
    replay_change_max: relative change of a terminal cost when the controls are flown open
    loop; cl_rms_max / cd_rel_rms_max / cm_rms_max: the surrogate against NeuralFoil along
    the path (CD relative); rtol / atol: the adaptive integrator's tolerances;
    reference_change_max: relative difference between Phi under the reference model and under
    the task surrogate above which a score is marked (`codesign.aero.aerodynamics`)."""

    local_error_max: float = 1e-3
    refinement_change_max: float = 0.01
    replay_change_max: float = 0.05
    cl_rms_max: float = 0.03
    cd_rel_rms_max: float = 0.10
    cm_rms_max: float = 0.01
    rtol: float = 1e-10
    atol: float = 1e-10
    reference_change_max: float = 0.02

    @classmethod
    def from_mapping(cls, d: Mapping[str, Any], where: str) -> "VerifySpec":
        """Every key is required (thresholds are decided in the task file, before any result)."""
        return cls(**read_table(d, VERIFY_KEYS, f"{where} [verify]"))


@dataclass(frozen=True)
class ScoreSpec:
    """The scoring rule's numbers (the task file's `[score]` section; `codesign.bench.scoring`).

    homotopy_steps: K, warm steps on the straight line in psi from NACA 4412 to the design
    (0: no homotopy start); verify_candidates: how many of a state's converged candidates,
    lowest objective first, are audited before the lowest objective counts unverified.

    The reference stage (`codesign.aero.aerodynamics`): reference "neuralfoil" (or "none": no
    reference stage, Phi under the task surrogate only); the screening fit (alpha over
    +-screen_alpha_deg, degrees screen_degree_alpha x screen_degree_re on screen_n_alpha x
    screen_n_re nodes) that ranks a state's candidates; reference_solves: how many of them,
    best screened objective first, are solved under NeuralFoil itself; reference_max_cpu_time:
    IPOPT's CPU cap per such solve (s).

    Issue #25: refined_candidates: each state's winner is continued on the 2x mesh and brought
    back (`verify.Verifier.refined_solve`, `coarsened_solve`), a new local solution entering the
    candidates as "refined"; band_objective_rtol: epsilon of the band (`codesign.bench.resolution`), the
    relative objective distance from the winner within which a candidate's terminal cost is
    in the state's band.

    Issue #37, mesh refinement to tolerance (`codesign.inner.refinement`, `codesign.inner.mesh`): every audited
    candidate is refined until each interval's local error is within `[verify] local_error_max`:
    at most mesh_passes refined meshes of at most mesh_max_intervals intervals, a failing interval
    split into up to mesh_max_split pieces by its error's assumed order mesh_order, neighbours
    within a length ratio of mesh_grading, the interval count rounded up to a multiple of
    mesh_interval_multiple. A candidate that does not resolve cannot win."""

    homotopy_steps: int = 8
    verify_candidates: int = 3
    reference: str = "neuralfoil"
    reference_solves: int = 3
    screen_alpha_deg: float = 35.0
    screen_degree_alpha: int = 120
    screen_degree_re: int = 72
    screen_n_alpha: int = 192
    screen_n_re: int = 112
    reference_max_cpu_time: float = 900.0
    refined_candidates: bool = True
    band_objective_rtol: float = 0.0
    mesh_passes: int = 4
    mesh_max_intervals: int = 180
    mesh_max_split: int = 12
    mesh_order: float = 2.5
    mesh_grading: float = 2.0
    mesh_interval_multiple: int = 8

    @property
    def uses_reference(self) -> bool:
        return self.reference != "none"

    @classmethod
    def from_mapping(cls, d: Mapping[str, Any], where: str) -> "ScoreSpec":
        """Every key is required (the rule is decided in the task file, before any result)."""
        return cls(**read_table(d, SCORE_KEYS, f"{where} [score]"))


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
    #: initial states near, not equal to, the design states (the task file's [validation]
    #: states): every final design is scored on them after the bench (`codesign.bench.validation`)
    validation_states: tuple[tuple[float, ...], ...] = ()

    @property
    def n_states(self) -> int:
        return len(self.ocp.initial_states)

    def fit_grid(self) -> tuple[Envelope, SurrogateSpec]:
        """The node grid and spec the task surrogate's polynomial is fitted and evaluated on: the
        envelope and [surrogate] themselves, or with [surrogate] `fit_alpha_deg` alpha over
        +-fit_alpha_deg on `fit_n_alpha` nodes (Re as the envelope's), the gate's margin shifted so
        that the gate is the same function of alpha. The upper constraints stay on the envelope."""
        from dataclasses import replace

        s, e = self.surrogate, self.envelope
        if not s.fit_alpha_deg:
            return e, s
        grid = Envelope(-s.fit_alpha_deg, s.fit_alpha_deg, e.re_min, e.re_max, s.fit_n_alpha or e.n_alpha, e.n_re)
        return grid, replace(s, gate_margin_deg=s.gate_margin_deg + e.alpha_max_deg - s.fit_alpha_deg)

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

    def thickness_violations(self, design: Any) -> list[str]:
        """Where a design breaks the thickness rule (`geometry.thickness_margin` with the
        task's [constraints] thickness_min), one line per CST station, e.g. 'upper_3 - lower_3
        = -0.02 < 0.05'; empty when it holds. Such a design is infeasible whatever its
        trajectories (an upper-level constraint), and with upper < lower self-intersecting."""
        psi = geometry.validate_design(design)
        margin = np.asarray(geometry.thickness_margin(psi, self.constraints.thickness_min))
        n = geometry.N_WEIGHTS_PER_SIDE
        return [f"upper_{i} - lower_{i} = {psi[i] - psi[n + i]:.4g} < {self.constraints.thickness_min:g}"
                for i in np.flatnonzero(margin < 0)]

    def fingerprint(self) -> str:
        """Hash of everything that changes a cost: cache keys and result provenance use it."""
        d = asdict(self)
        d.pop("path")
        d.pop("paper")
        d.pop("verify")  # audit thresholds change no cost
        d.pop("score")   # the final scoring rule changes no evaluation (result.json records it)
        d.pop("validation_states")  # scored after the runs, on a task of their own (validation_task)
        if not d["ocp"]["start_steps"]:  # an ungraded mesh hashes as before the key existed
            d["ocp"].pop("start_steps")
        if d["ocp"]["transcription"] == "hermite-simpson":  # hashes as before the keys existed
            d["ocp"].pop("transcription")
            d["ocp"].pop("degree")
        if not d["ocp"]["cold_degree"]:
            d["ocp"].pop("cold_degree")
        for key in ("fit_alpha_deg", "fit_n_alpha"):  # a fit over the envelope hashes as before the keys existed
            if not d["surrogate"][key]:
                d["surrogate"].pop(key)
        return hashlib.sha256(json.dumps(d, sort_keys=True, default=str).encode()).hexdigest()[:16]

    def validation_task(self) -> "Task":
        """This task with its validation states as the initial states (the OCPs, the rule and
        everything else unchanged); TaskError if the task file has none."""
        if not self.validation_states:
            raise TaskError(f"{self.path}: no [validation] states to score on")
        return self.with_overrides(initial_states=[list(s) for s in self.validation_states])

    def with_overrides(self, **ocp_or_surrogate: Any) -> "Task":
        """A copy with some [ocp] / [surrogate] / [envelope] / [score] values replaced, each
        checked by the same schema as the file's (kind, range; an unknown name with the closest
        known one), then for consistency. Changing the horizon alone keeps the guess's time step
        (duration_guess scales)."""
        from dataclasses import replace

        where = f"{self.path} (overrides)"
        parts: dict[str, dict[str, Any]] = {"ocp": {}, "surrogate": {}, "envelope": {}, "score": {}}
        for key, value in ocp_or_surrogate.items():
            section = next((n for n in parts if key in TASK_SECTIONS[n][0]), None)
            if section is None:
                known = [k for n in parts for k in TASK_SECTIONS[n][0]]
                raise TaskError(unknown_key_message(key, known, where).replace("unknown key", "unknown override", 1))
            try:
                parts[section][key] = read_value(value, TASK_SECTIONS[section][0][key], f"{where} [{section}]: '{key}'")
            except TableError as exc:
                raise TaskError(str(exc)) from exc
        ocp_keys = parts["ocp"]
        if "horizon" in ocp_keys and "duration_guess" not in ocp_keys:
            # keep the guess's step length (more steps, a longer guessed manoeuvre); more
            # segments per step keep the guessed duration
            ocp_keys["duration_guess"] = self.ocp.duration_guess * ocp_keys["horizon"] / self.ocp.horizon
        try:
            out = replace(self, ocp=replace(self.ocp, **ocp_keys), surrogate=replace(self.surrogate, **parts["surrogate"]),
                          envelope=replace(self.envelope, **parts["envelope"]), score=replace(self.score, **parts["score"]))
        except ValueError as exc:
            raise TaskError(f"{where}: {exc}") from exc
        _check(out.ocp, out.constraints, f"{self.path} (with overrides {sorted(ocp_or_surrogate)})")
        _check_screen(out.score, out.envelope, out.surrogate, f"{self.path} (with overrides {sorted(ocp_or_surrogate)})")
        _check_mesh_refinement(out.score, out.ocp, f"{self.path} (with overrides {sorted(ocp_or_surrogate)})")
        _check_fit_range(out.envelope, out.surrogate, f"{self.path} (with overrides {sorted(ocp_or_surrogate)})")
        return out


# ------------------------------------------------------------------ the files' schemas
_NUM, _POS = Key("number"), Key("number", positive=True)

#: the task file's top level: its two keys and its sections ([paper] is optional)
TOP_KEYS = {"name": optional("str", None), "platform": Key("str")}
ENVELOPE_KEYS = {"alpha_min_deg": _NUM, "alpha_max_deg": _NUM, "re_min": _POS, "re_max": _POS,
                 "n_alpha": optional("int", 32, least=2), "n_re": optional("int", 32, least=2)}
SURROGATE_KEYS = {"degree_alpha": Key("int", least=0), "degree_re": Key("int", least=0),
                  "model_size": optional("str", "xxxlarge", choices=MODEL_SIZES),
                  "gate_slope": optional("number", 20.0, positive=True), "gate_margin_deg": optional("number", 0.0),
                  "fit_alpha_deg": optional("number", 0.0, least=0), "fit_n_alpha": optional("int", 0, least=0)}
OCP_KEYS = {
    "horizon": Key("int", least=1), "segments": Key("int", least=1), "uniform_steps": optional("bool", False),
    "cold_levels": Key("int", least=1), "R": Key("number", least=0), "S": Key("number", least=0),
    "Q": Key("vector", length=N_STATES), "x_target": Key("vector", length=N_STATES),
    "initial_states": Key("states", length=N_STATES),
    "phi_min": _NUM, "phi_max": _NUM, "u_max": _POS, "h_min": _POS, "h_max": _POS, "duration_guess": _POS,
    "ground": optional("bool", False), "touchdown": optional("bool", False),
    "theta_max": optional("number", float("inf"), positive=True), "target_x_is_start": optional("bool", False),
    "max_iter": optional("int", 1000, least=1), "tol": optional("number", 1e-6, positive=True),
    "max_cpu_time": optional("number", 60.0, positive=True),
    "start_steps": optional("numbers", (), positive=True),
    "transcription": optional("str", "hermite-simpson", choices=("hermite-simpson", "radau")),
    "degree": optional("int", 3, least=1), "cold_degree": optional("int", 0, least=0)}
CONSTRAINT_KEYS = {"confidence_min": optional("number", 0.6), "lift_to_drag_min": optional("number", 2.5),
                   "thickness_min": optional("number", 0.05), "aggregate": optional("str", "mean", choices=("mean", "min"))}
DESIGN_BOX_KEYS = {k: Key("number") for ks in DESIGN_KEYS.values() for k in ks}
PAPER_KEYS = {k: optional("number", None) for k in ("fixed", "sequential", "evolutionary", "nested")}
VERIFY_KEYS = {k: _POS for k in VerifySpec.__dataclass_fields__}
SCORE_KEYS = {"homotopy_steps": Key("int", least=0), "verify_candidates": Key("int", least=1),
              "reference": Key("str", choices=("neuralfoil", "none")), "reference_solves": Key("int", least=1),
              "screen_alpha_deg": _POS, "screen_degree_alpha": Key("int", least=1), "screen_degree_re": Key("int", least=1),
              "screen_n_alpha": Key("int", least=2), "screen_n_re": Key("int", least=2),
              "reference_max_cpu_time": _POS, "refined_candidates": Key("bool"),
              "band_objective_rtol": Key("number", least=0),
              "mesh_passes": Key("int", least=0), "mesh_max_intervals": Key("int", least=2),
              "mesh_max_split": Key("int", least=2), "mesh_order": _POS, "mesh_grading": Key("number", least=1),
              "mesh_interval_multiple": Key("int", least=1)}
VALIDATION_KEYS = {"states": Key("states", length=N_STATES)}
#: every section of a task file: (schema, required)
TASK_SECTIONS: dict[str, tuple[dict[str, Key], bool]] = {
    "envelope": (ENVELOPE_KEYS, True), "surrogate": (SURROGATE_KEYS, True), "ocp": (OCP_KEYS, True),
    "constraints": (CONSTRAINT_KEYS, False), DESIGN_SECTION: (DESIGN_BOX_KEYS, True),
    "paper": (PAPER_KEYS, False), "verify": (VERIFY_KEYS, True), "score": (SCORE_KEYS, True),
    "validation": (VALIDATION_KEYS, False)}

#: the platform file's sections: {section: {key: GliderParams field}}, every key required;
#: [model] names the modelling choices the dynamics implement (only those values are accepted)
PLATFORM_FIELDS = {"mass": {"fuselage": "m_f", "wing": "m_w", "elevator": "m_e"},
                   "length": {"elevator_hinge": "l", "elevator_arm": "l_e", "fuselage": "l_f", "wing": "l_w"},
                   "area": {"wing": "S_w", "elevator": "S_e"}, "chord": {"wing": "c_w", "elevator": "c_e"},
                   "air": {"rho": "rho", "mu": "mu", "g": "g"}}
PLATFORM_MODEL_KEYS = {"inertia": optional("str", "point_masses", choices=("point_masses",)),
                       "elevator_section": optional("str", "flat_plate", choices=("flat_plate",))}


def read_toml(path: Path) -> dict[str, Any]:
    """A TOML file as a dict; TaskError naming the file when it cannot be read or parsed."""
    try:
        return tomllib.loads(path.read_text())
    except OSError as exc:
        raise TaskError(f"{path}: cannot read: {exc}") from exc
    except tomllib.TOMLDecodeError as exc:
        raise TaskError(f"{path}: not valid TOML: {exc}") from exc


def _sections(raw: Mapping[str, Any], sections: Mapping[str, tuple[Mapping[str, Key], bool]],
              top: Mapping[str, Key], where: str) -> tuple[dict[str, Any], dict[str, dict[str, Any]]]:
    """(top-level values, {section: values}) of a parsed file: unknown top-level keys and
    sections refused with the closest known name, each section read by its schema."""
    for key in raw:
        if key not in top and key not in sections:
            raise TaskError(unknown_key_message(key, [*top, *sections], where))
    values = read_table({k: v for k, v in raw.items() if k in top}, top, where)
    out = {}
    for name, (schema, required) in sections.items():
        if name not in raw and required:
            raise TaskError(f"{where}: missing section [{name}]")
        out[name] = read_table(raw.get(name, {}), schema, f"{where} [{name}]")
    return values, out


def _platform(path: Path, where: str) -> GliderParams:
    """The platform file named by a task file's `platform` key."""
    if not path.is_file():
        raise TaskError(f"names {path}, which is not a file")
    raw = read_toml(path)
    schema = {s: ({k: _POS if s != "length" else _NUM for k in keys}, True) for s, keys in PLATFORM_FIELDS.items()}
    schema["model"] = (PLATFORM_MODEL_KEYS, False)
    _, sec = _sections(raw, schema, {}, str(path))
    return GliderParams(**{field: sec[s][k] for s, keys in PLATFORM_FIELDS.items() for k, field in keys.items()})


def _design(values: Mapping[str, float], where: str) -> DesignSpec:
    """The [design] section's values: the TE thickness bounds, inside the sanity box, min < max."""
    w = f"{where} [{DESIGN_SECTION}]"
    spec = DesignSpec(values["te_thickness_min"], values["te_thickness_max"])
    i = geometry.TE_INDEX
    lo, hi = float(geometry.LOWER_BOUNDS[i]), float(geometry.UPPER_BOUNDS[i])
    for key, v in (("te_thickness_min", spec.te_thickness_min), ("te_thickness_max", spec.te_thickness_max)):
        if not lo <= v <= hi:
            raise TaskError(f"{w}: '{key}' = {v!r} is outside the geometry sanity box [{lo!r}, {hi!r}]")
    if not spec.te_thickness_min < spec.te_thickness_max:
        raise TaskError(f"{w}: need te_thickness_min < te_thickness_max, got "
                        f"{spec.te_thickness_min!r} >= {spec.te_thickness_max!r}")
    return spec


def task_path(name_or_path: str | Path) -> Path:
    """`tasks/<name>.toml` for a bare name, else the path itself; TaskError if there is no file."""
    path = Path(name_or_path)
    if path.suffix != ".toml":
        path = TASKS_DIR / f"{name_or_path}.toml"
    if not path.is_file():
        known = sorted(p.stem for p in TASKS_DIR.glob("*.toml") if p.stem != "glider")
        raise TaskError(f"no task file {path} (known tasks: {', '.join(known)})")
    return path


def load_task(name_or_path: str | Path) -> Task:
    """Load `tasks/<name>.toml` (a bare name) or a path to a task file. Every key of the task
    file and its platform file is checked (kind, range, unknown keys) before any work."""
    path = task_path(name_or_path)
    where = str(path)
    raw = read_toml(path)
    try:
        top, sec = _sections(raw, TASK_SECTIONS, TOP_KEYS, where)
    except TaskError:
        raise
    except TableError as exc:
        raise TaskError(str(exc)) from exc
    try:
        glider = _platform(path.parent / top["platform"], f"{where}: 'platform'")
    except TableError as exc:  # the platform file's own error, under the task file that names it
        raise TaskError(f"{where}: 'platform' -> {exc}") from exc
    try:
        envelope, surrogate = Envelope(**sec["envelope"]), SurrogateSpec(**sec["surrogate"])
    except ValueError as exc:
        raise TaskError(f"{where} [envelope]: {exc}") from exc
    ocp = OCPSpec(**sec["ocp"])
    constraints = ConstraintSpec(**sec["constraints"])
    _check(ocp, constraints, where)
    score = ScoreSpec(**sec["score"])
    _check_screen(score, envelope, surrogate, where)
    _check_mesh_refinement(score, ocp, where)
    _check_fit_range(envelope, surrogate, where)
    return Task(name=top["name"] or path.stem, path=str(path), glider=glider, envelope=envelope,
                surrogate=surrogate, ocp=ocp, constraints=constraints, design=_design(sec[DESIGN_SECTION], where),
                paper={k: v for k, v in sec["paper"].items() if v is not None},
                verify=VerifySpec(**sec["verify"]), score=score,
                validation_states=_validation_states(raw, sec["validation"], ocp, where))


def _validation_states(raw: Mapping[str, Any], values: Mapping[str, Any], o: OCPSpec,
                       where: str) -> tuple[tuple[float, ...], ...]:
    """The [validation] states (none without the section): each inside the elevator range and
    none equal to a design state (they test designs on states they were not made for)."""
    if "validation" not in raw:
        return ()
    states = values["states"]
    _check_elevator_range(states, o, f"{where} [validation]: 'states'", " [ocp]")
    for i, s in enumerate(states):
        if s in o.initial_states:
            raise TaskError(f"{where} [validation]: 'states'[{i}] = {list(s)} is a design state ([ocp] "
                            f"'initial_states'[{o.initial_states.index(s)}]); validation states must differ")
    return states


def _check_elevator_range(states: tuple[tuple[float, ...], ...], o: OCPSpec, what: str, section: str = "") -> None:
    """Every state's elevator angle phi (index 3) inside [phi_min, phi_max]; `what` names the
    list ("<file> [ocp]: 'initial_states'"), `section` where the bounds live if elsewhere."""
    for i, s in enumerate(states):
        if not (o.phi_min <= s[3] <= o.phi_max):
            raise TaskError(f"{what}[{i}] has phi = {s[3]!r} outside{section} ['phi_min', 'phi_max']")


def _check_fit_range(env: Envelope, spec: SurrogateSpec, where: str) -> None:
    """A [surrogate] fit over a wider alpha range covers the envelope (symmetric) and has more
    nodes than the polynomial's degree."""
    if not spec.fit_alpha_deg:
        return
    w = f"{where} [surrogate]"
    if env.alpha_min_deg != -env.alpha_max_deg or spec.fit_alpha_deg <= env.alpha_max_deg:
        raise TaskError(f"{w}: 'fit_alpha_deg' must exceed the envelope's alpha edge ({env.alpha_max_deg:g} deg, a "
                        f"symmetric envelope), got {spec.fit_alpha_deg!r}")
    if (spec.fit_n_alpha or env.n_alpha) <= spec.degree_alpha:
        raise TaskError(f"{w}: 'fit_n_alpha' must exceed 'degree_alpha' (a least-squares fit), got "
                        f"{spec.fit_n_alpha or env.n_alpha} <= {spec.degree_alpha}")


def _check_mesh_refinement(s: ScoreSpec, o: OCPSpec, where: str) -> None:
    """[score]'s mesh refinement against [ocp]: a refined mesh keeps the one free duration, and
    its cap is at least the task mesh."""
    if s.mesh_passes and not o.uniform_steps:
        raise TaskError(f"{where} [score]: 'mesh_passes' = {s.mesh_passes} needs [ocp] 'uniform_steps' = true "
                        f"(a refined mesh splits intervals of the one free duration); set mesh_passes = 0")
    if s.mesh_max_intervals < o.horizon * o.segments:
        raise TaskError(f"{where} [score]: 'mesh_max_intervals' must be at least the task mesh's "
                        f"{o.horizon * o.segments} intervals ([ocp] horizon x segments), got {s.mesh_max_intervals}")


def _check_screen(s: ScoreSpec, env: Envelope, spec: SurrogateSpec, where: str) -> None:
    """The screening fit covers the gate's 0.5 points (alpha_max + gate_margin_deg) and has
    more nodes than coefficients per axis (a least-squares fit)."""
    w = f"{where} [score]"
    edge = max(abs(env.alpha_min_deg), abs(env.alpha_max_deg)) + spec.gate_margin_deg
    if s.uses_reference and s.screen_alpha_deg <= edge:
        raise TaskError(f"{w}: 'screen_alpha_deg' must exceed the gate's 0.5 point, the envelope's alpha edge "
                        f"plus [surrogate] 'gate_margin_deg' ({edge:g} deg), got {s.screen_alpha_deg!r}")
    if env.alpha_min_deg != -env.alpha_max_deg and s.uses_reference:
        raise TaskError(f"{where} [envelope]: the reference stage's screening fit needs a symmetric alpha range "
                        f"(alpha_min_deg = -alpha_max_deg), got [{env.alpha_min_deg!r}, {env.alpha_max_deg!r}]")
    for deg, nodes in (("screen_degree_alpha", "screen_n_alpha"), ("screen_degree_re", "screen_n_re")):
        if getattr(s, nodes) <= getattr(s, deg):
            raise TaskError(f"{w}: '{nodes}' must exceed '{deg}' (a least-squares fit), got "
                            f"{getattr(s, nodes)} <= {getattr(s, deg)}")


def _check(o: OCPSpec, c: ConstraintSpec, where: str) -> None:
    """The [ocp] and [constraints] values' consistency with each other (each value's own kind
    and range is checked when it is read)."""
    w = f"{where} [ocp]"
    if o.horizon < 1 or o.segments < 1 or o.horizon * o.segments < 2:
        raise TaskError(f"{w}: need horizon >= 1, segments >= 1 and at least 2 intervals "
                        f"(horizon x segments), got {o.horizon} x {o.segments}")
    if o.cold_levels < 1 or o.segments % 2 ** (o.cold_levels - 1):
        raise TaskError(f"{w}: 'cold_levels' must be >= 1 and 2^(cold_levels - 1) must divide "
                        f"'segments', got cold_levels {o.cold_levels}, segments {o.segments}")
    if o.cold_degree and not (o.transcription == "radau" and o.cold_degree < o.degree):
        raise TaskError(f"{w}: 'cold_degree' needs 'transcription' = \"radau\" and a value below 'degree' "
                        f"({o.degree}), got {o.cold_degree} with 'transcription' = \"{o.transcription}\"")
    if min(o.Q) < 0 or o.R < 0 or o.S < 0:
        raise TaskError(f"{w}: 'Q', 'R', 'S' must be >= 0")
    if not o.phi_min < o.phi_max:
        raise TaskError(f"{w}: need 'phi_min' < 'phi_max', got {o.phi_min!r} >= {o.phi_max!r}")
    if not (o.u_max > 0 and 0 < o.h_min < o.h_max):
        raise TaskError(f"{w}: need 'u_max' > 0 and 0 < 'h_min' < 'h_max'")
    if o.start_steps and not (o.uniform_steps and len(o.start_steps) < o.horizon):
        raise TaskError(f"{w}: 'start_steps' needs 'uniform_steps' = true and fewer entries than "
                        f"'horizon' ({o.horizon}), got {len(o.start_steps)} with uniform_steps = "
                        f"{str(o.uniform_steps).lower()}")
    units = float(o.step_ratios().sum())  # the duration in regular steps
    if not (o.h_min * units <= o.duration_guess <= o.h_max * units):
        raise TaskError(f"{w}: 'duration_guess' must lie in [{units:g} h_min, {units:g} h_max] = "
                        f"[{o.h_min * units:g}, {o.h_max * units:g}] s (the steps' relative lengths "
                        f"sum to {units:g}), got {o.duration_guess!r}")
    _check_elevator_range(o.initial_states, o, f"{w}: 'initial_states'")
    if c.aggregate not in ("mean", "min"):
        raise TaskError(f"{where} [constraints]: 'aggregate' must be 'mean' or 'min'")
