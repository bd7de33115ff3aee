"""Verification: is an OCP solution a solution of the continuous problem?

Audits the solutions of one evaluation against physics they do not share code with. It
reads solutions and never changes a cost. Four checks per initial state:

1. **Local error.** Each collocation interval is integrated from its start node by an
   adaptive high-order integrator (SciPy's DOP853) under the transcription's own control
   interpolant. The rigid-body equations are re-derived here from the platform data, in
   vector form (`rigid_body_rhs`), not taken from `glider.dynamics`. The gap to the next
   node, per state component, is divided by max(1, max_t |x_i(t)|) over the trajectory.
2. **Open-loop replay.** The whole control history is flown from x0 with the same
   integrator. The replayed terminal cost is compared with the solver's.
3. **Mesh convergence.** The same OCP (same free steps, same cost) is re-solved on the
   solution's own mesh with every interval halved (`mesh.doubled`), continuing the same local
   solution: warm from its interpolation in time (`Verifier.refined_solve`,
   `ocp.transfer_start`), under the model it was solved under (NeuralFoil too, since issue
   #37). A Radau mesh can instead be raised from degree d to d + 2 on the same intervals
   (p-refinement, `Verifier(refinement="degree")`, task mesh only, measured beside it, not a
   rule). The relative changes of each terminal cost, each objective and of Phi are reported,
   and a state passes when its terminal cost moves by at most `refinement_change_max`. (Until
   issue #25 the refined solve started cold from the interpolated primal and left the solution
   for other optima of a flat valley; those optima are now the scoring rule's candidates.)
4. **Surrogate along the path.** At every collocation point where the wing is inside the
   envelope, the surrogate's (CL, CD, CM) are compared with the `neuralfoil` package itself
   (direct, not the fit, not our JAX port). Also reported: the lowest NeuralFoil confidence
   there, the share of flight time beyond the fitted alpha range (flat-plate regime), and the
   share where the gate gives NeuralFoil more than half the weight and its confidence is below
   the task's constraint (`low_confidence_time_fraction`: where a cost rests on NeuralFoil's
   extrapolation; reported, not a check).

Two aerodynamic checks (`reference=True`), against the reference model of
`codesign.aero.aerodynamics` (NeuralFoil itself, with the surrogate's flat-plate gate):

5. **Phi under the reference model.** Each state re-solved under NeuralFoil (through the
   screening fit, as the scoring rule's final solves are) from its solution; Phi beside the
   solutions' own. Pass/fail: |Phi_reference / Phi - 1| <= `reference_change_max`.
6. **Open-loop replay under NeuralFoil.** The controls flown with NeuralFoil as the wing.
   Reported, not a check: an open-loop replay of an unstable manoeuvre amplifies any model
   error, which is why the re-solve (5) is the check.

A solution solved under the reference model itself (`model="reference"`) is audited with
NeuralFoil as the integrator's wing, and its lifted coefficients are compared with the
`neuralfoil` package in place of the surrogate check.

Thresholds are the task file's `[verify]` section. A state passes when every check
passes. A design passes when every state passes and Phi moves by at most the refinement
tolerance (and, with the reference checks, by at most `reference_change_max` under NeuralFoil).

The scoring rule (issue #37) asks more of a candidate before it may win: `Verifier.resolve`
first refines it to tolerance (`codesign.inner.refinement`: the intervals over `local_error_max`
split, the solution continued on the new mesh, until every interval passes or the cap), then
audits it on its final mesh; `StateAudit.resolved` is the verdict it reads (the solution's
checks 1-3; check 4 is the task surrogate's, not the solution's). Every audit works on the
solution's own mesh, whatever its intervals (`mesh.mesh_of`).
"""

from __future__ import annotations

import functools
import math
import time
from dataclasses import asdict, dataclass, field
from typing import Any, Callable, Sequence

import numpy as np
from scipy.integrate import solve_ivp

from .. import geometry
from ..aero import surrogate as sg
from ..task import Task, VerifySpec
from . import mesh as meshes
from .glider import STATE_NAMES, GliderParams
from .ocp import GliderOCP, OCPSolution, solution_layout, transfer_start
from .refinement import Refinement, RefinementRule, refine_to_tolerance

SCALING = "gap / max(1, max_t |x_i(t)|) per state component i, over the solver's trajectory"

Rhs = Callable[[np.ndarray, float], np.ndarray]


# ------------------------------------------------------------------ independent physics
def _plate(alpha: float) -> tuple[float, float, float]:
    """Flat-plate section written out again: CL = sin 2a, CD = 1 - cos 2a, CM = -CL / 4."""
    cl = math.sin(2.0 * alpha)
    return cl, 1.0 - math.cos(2.0 * alpha), -0.25 * cl


def _cross(r: tuple[float, float], f: tuple[float, float]) -> float:
    """z-component of r x f for planar vectors (x, z)."""
    return r[0] * f[1] - r[1] * f[0]


def _surface(p: GliderParams, v: tuple[float, float], surface_angle: float, area: float, chord: float,
             coeffs: Callable[[float, float], tuple[float, float, float]]
             ) -> tuple[tuple[float, float], float, float, float]:
    """Force (N, world frame (x, z)), moment (N m, nose-up), alpha (rad) and Re of one surface
    moving at velocity v (m/s); `coeffs(alpha, Re)` gives its section coefficients. Plain
    floats: the adaptive integrator calls this twice per right-hand side, ~10^4 times per
    audited trajectory, where NumPy's per-call overhead on 2-vectors would dominate."""
    speed = math.hypot(v[0], v[1])
    alpha = surface_angle - math.atan2(v[1], v[0])
    re = p.rho * speed * chord / p.mu
    cl, cd, cm = coeffs(alpha, re)
    q = 0.5 * p.rho * speed * speed * area
    s = max(speed, 1e-12)
    drag = (-v[0] / s, -v[1] / s)
    lift = (drag[1], -drag[0])  # drag direction turned clockwise by 90 deg
    return (q * (cl * lift[0] + cd * drag[0]), q * (cl * lift[1] + cd * drag[1])), q * chord * cm, alpha, re


def centre_of_mass_offsets(p: GliderParams) -> tuple[float, float, float, float]:
    """(total mass (kg), pitch inertia about the centre of mass (kg m^2), wing and hinge
    distances aft of the centre of mass (m)), from the platform's point masses."""
    m = p.m_f + p.m_w + p.m_e
    positions = np.array([p.l_f, p.l_w, p.l + p.l_e])
    masses = np.array([p.m_f, p.m_w, p.m_e])
    cm = float(masses @ positions) / m
    inertia = float(masses @ (positions - cm) ** 2)
    return m, inertia, p.l_w - cm, p.l - cm


def rigid_body_rhs(p: GliderParams, wing: Callable[[float, float], tuple[float, float, float]]) -> Rhs:
    """dx/dt of the planar glider, Newton-Euler in vector form, for state x (7,) and control
    u = phidot (rad/s). `wing(alpha, Re)` gives the wing's (CL, CD, CM); the elevator is a
    flat plate. Written independently of `glider.dynamics` (checked against it in the tests)."""
    mass, inertia, a_w, a_h = centre_of_mass_offsets(p)

    def f(x: np.ndarray, u: float) -> np.ndarray:
        theta, phi, vx, vz, omega = float(x[2]), float(x[3]), float(x[4]), float(x[5]), float(x[6])
        nose = (math.cos(theta), math.sin(theta))
        tail = (math.cos(theta + phi), math.sin(theta + phi))

        def spin(rate: float, r: tuple[float, float]) -> tuple[float, float]:  # omega x r in the plane
            return -rate * r[1], rate * r[0]

        r_w = (-a_w * nose[0], -a_w * nose[1])
        r_hinge = (-a_h * nose[0], -a_h * nose[1])
        r_tail = (-p.l_e * tail[0], -p.l_e * tail[1])  # hinge to elevator
        r_e = (r_hinge[0] + r_tail[0], r_hinge[1] + r_tail[1])
        s_w, s_h, s_t = spin(omega, r_w), spin(omega, r_hinge), spin(omega + u, r_tail)
        v_w = (vx + s_w[0], vz + s_w[1])
        v_e = (vx + s_h[0] + s_t[0], vz + s_h[1] + s_t[1])
        f_w, m_w, _, _ = _surface(p, v_w, theta, p.S_w, p.c_w, wing)
        f_e, m_e, _, _ = _surface(p, v_e, theta + phi, p.S_e, p.c_e, lambda a, r: _plate(a))
        ax = (f_w[0] + f_e[0]) / mass
        az = (f_w[1] + f_e[1]) / mass - p.g
        torque = _cross(r_w, f_w) + _cross(r_e, f_e) + p.moment_sign * (m_w + m_e)
        return np.array([vx, vz, omega, u, ax, az, torque / inertia])

    return f


def wing_inputs(p: GliderParams, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Wing angle of attack (rad) and Reynolds number at states X (n, 7)."""
    _, _, a_w, _ = centre_of_mass_offsets(p)
    theta, omega = X[:, 2], X[:, 6]
    vx = X[:, 4] + a_w * omega * np.sin(theta)
    vz = X[:, 5] - a_w * omega * np.cos(theta)
    return theta - np.arctan2(vz, vx), p.rho * np.hypot(vx, vz) * p.c_w / p.mu


def neuralfoil_wing(task: Task, design: np.ndarray) -> Callable[[float, float], tuple[float, float, float]]:
    """The reference model (NeuralFoil with the surrogate's gate, `codesign.aero.aerodynamics`) as
    wing(alpha, Re), one jitted point at a time (about 0.5 ms a call; z goes in as a NumPy array,
    which halves the call against building it with jnp.array: 0.9 against 1.96 ms side by side on
    a loaded machine, the same numbers): what the integrator flies
    when the wing is NeuralFoil. Where a solution is the reference model's own, its collocation
    points' coefficients are also checked against the `neuralfoil` package itself (`model_audit`)."""
    import jax.numpy as jnp

    point = _reference_point(task.surrogate.model_size, task.envelope, task.surrogate)
    d = jnp.asarray(design, dtype=jnp.float64)

    def wing(alpha: float, re: float) -> tuple[float, float, float]:
        c = np.asarray(point(d, np.array([alpha, math.log10(re)])))
        return float(c[0]), float(c[1]), float(c[2])

    return wing


@functools.lru_cache(maxsize=None)
def _reference_point(model_size: str, env: Any, spec: Any) -> Callable[[Any, Any], Any]:
    import jax

    from ..aero import aerodynamics, neuralfoil_jax
    model = neuralfoil_jax.load_model(model_size)
    return jax.jit(lambda d, z: aerodynamics.reference_point(model, d, z, env, spec))


def surrogate_wing(task: Task, W: np.ndarray) -> Callable[[float, float], tuple[float, float, float]]:
    """The blended surrogate of coefficients W (flat, as in the OCP) as wing(alpha, Re)."""
    env, spec = task.fit_grid()
    W3 = np.asarray(W, dtype=float).reshape((3,) + spec.shape)

    def wing(alpha: float, re: float) -> tuple[float, float, float]:
        return sg.evaluate_point(W3, float(alpha), float(re), env, spec)

    return wing


# ------------------------------------------------------------------ transcription checks
def polynomial_control(s_points: np.ndarray, values: np.ndarray) -> Callable[[float], float]:
    """The control interpolant on one interval: the polynomial through (s_i, values_i), in
    Newton's divided-difference form (written here, not the transcription's Lagrange basis),
    as a function of s = (t - t_k) / h in [0, 1]. Hermite-Simpson's control is the one
    through (0, 1/2, 1): the quadratic through node, midpoint and node."""
    s_pts = [float(x) for x in s_points]
    coef = [float(x) for x in values]
    n = len(s_pts)
    for j in range(1, n):
        for i in range(n - 1, j - 1, -1):
            coef[i] = (coef[i] - coef[i - 1]) / (s_pts[i] - s_pts[i - j])

    def u(s: float) -> float:
        out = coef[-1]
        for i in range(n - 2, -1, -1):
            out = out * (s - s_pts[i]) + coef[i]
        return out
    return u


Controls = tuple[np.ndarray, np.ndarray]  # (positions s (c,) in [0, 1], values (M, c)): `OCPSolution.control_points`


def integrate_interval(rhs: Rhs, x: np.ndarray, h: float, u: Callable[[float], float],
                       rtol: float, atol: float) -> np.ndarray:
    """State after one interval of length h (s) from x under control u(s), by DOP853."""
    sol = solve_ivp(lambda t, y: rhs(y, u(t / h)), (0.0, h), np.asarray(x, dtype=float),
                    method="DOP853", rtol=rtol, atol=atol)
    if not sol.success:
        raise RuntimeError(f"integrator failed: {sol.message}")
    return sol.y[:, -1]


def state_scale(X: np.ndarray) -> np.ndarray:
    """Per-component scale max(1, max_t |x_i|) of a trajectory X (n, 7)."""
    return np.maximum(1.0, np.max(np.abs(X), axis=0))


def local_errors(rhs: Rhs, X: np.ndarray, controls: Controls, h: np.ndarray,
                 rtol: float = 1e-10, atol: float = 1e-10) -> np.ndarray:
    """Unscaled one-interval gaps |x(t_k+1; X_k) - X_k+1|, shape (M, n), for node states X
    (M+1, n), each interval's control polynomial through `controls` = (s (c,), values (M, c))
    and interval lengths h (M,)."""
    s_pts, values = controls
    out = np.empty((len(h), X.shape[1]))
    for k, hk in enumerate(h):
        end = integrate_interval(rhs, X[k], float(hk), polynomial_control(s_pts, values[k]), rtol, atol)
        out[k] = np.abs(end - X[k + 1])
    return out


def replay(rhs: Rhs, x0: np.ndarray, controls: Controls, h: np.ndarray,
           rtol: float = 1e-10, atol: float = 1e-10) -> np.ndarray:
    """Open-loop flight of the whole control history from x0: node states (M+1, n)."""
    s_pts, values = controls
    xs = [np.asarray(x0, dtype=float)]
    for k, hk in enumerate(h):
        xs.append(integrate_interval(rhs, xs[-1], float(hk), polynomial_control(s_pts, values[k]), rtol, atol))
    return np.array(xs)


# ------------------------------------------------------------------ surrogate audit
def surrogate_audit(task: Task, design: np.ndarray, W: np.ndarray, sol: OCPSolution) -> dict[str, Any]:
    """The surrogate beside NeuralFoil direct at the collocation points inside the envelope."""
    import neuralfoil  # the package itself: the independent reference

    env, spec = task.envelope, task.surrogate
    X = np.concatenate([sol.X, sol.Xm])
    wn, wm = sol.time_weights()
    weights = np.concatenate([wn, wm])
    alpha, re = wing_inputs(task.glider, X)
    beyond = (alpha < env.alpha_min) | (alpha > env.alpha_max)
    inside = ~beyond & (re >= env.re_min) & (re <= env.re_max)
    out: dict[str, Any] = {"n_points": int(inside.sum()), "n_collocation_points": int(len(X)),
                           "post_stall_time_fraction": float(weights[beyond].sum() / weights.sum())}
    if not inside.any():
        out.update(cl_max=None, cl_rms=None, cd_rel_max=None, cd_rel_rms=None, cm_max=None, cm_rms=None,
                   min_confidence_visited=None)
        return out
    fit_env, fit_spec = task.fit_grid()
    W3 = np.asarray(W, dtype=float).reshape((3,) + fit_spec.shape)
    cl, cd, cm = (np.asarray(c) for c in sg.evaluate(W3, alpha[inside], re[inside], fit_env, fit_spec))
    nf = neuralfoil.get_aero_from_kulfan_parameters(
        geometry.to_kulfan_dict(design), alpha=np.rad2deg(alpha[inside]), Re=re[inside],
        model_size=spec.model_size)
    out.update(coefficient_errors(np.stack([cl, cd, cm], axis=1), nf))
    return out


def coefficient_errors(got: np.ndarray, ref: dict[str, Any]) -> dict[str, float]:
    """Max and RMS errors of coefficients `got` (n, 3: CL, CD, CM) against `ref`'s "CL", "CD",
    "CM" (CD relative), and the lowest of ref's "analysis_confidence"."""
    e_cl, e_cm = np.abs(got[:, 0] - ref["CL"]), np.abs(got[:, 2] - ref["CM"])
    e_cd = np.abs(got[:, 1] - ref["CD"]) / np.abs(ref["CD"])
    rms = lambda e: float(np.sqrt(np.mean(e ** 2)))  # noqa: E731
    return {"cl_max": float(e_cl.max()), "cl_rms": rms(e_cl), "cd_rel_max": float(e_cd.max()),
            "cd_rel_rms": rms(e_cd), "cm_max": float(e_cm.max()), "cm_rms": rms(e_cm),
            "min_confidence_visited": float(np.min(ref["analysis_confidence"]))}


def _package_reference(task: Task, design: np.ndarray, alpha: np.ndarray, re: np.ndarray) -> dict[str, np.ndarray]:
    """The reference model from the `neuralfoil` package itself: gate NF(alpha, Re clamped to
    the envelope) + (1 - gate) plate, with NeuralFoil's confidence."""
    import neuralfoil

    env, spec = task.envelope, task.surrogate
    nf = neuralfoil.get_aero_from_kulfan_parameters(
        geometry.to_kulfan_dict(design), alpha=np.rad2deg(alpha), Re=np.clip(re, env.re_min, env.re_max),
        model_size=spec.model_size)
    g = np.asarray(sg.gate(alpha, env, spec.gate_slope, sg.NUMPY, spec.gate_margin_deg))
    plate = np.array([_plate(float(a)) for a in alpha]).reshape(-1, 3)
    out = {k: g * np.asarray(nf[k]) + (1 - g) * plate[:, i] for i, k in enumerate(("CL", "CD", "CM"))}
    out["analysis_confidence"] = np.asarray(nf["analysis_confidence"])
    return out


def low_confidence_time_fraction(task: Task, design: np.ndarray, sol: OCPSolution) -> float:
    """The share of the flight time (s/s, time-weighted over the collocation points: nodes and
    interior points, `OCPSolution.time_weights`) where the gate gives NeuralFoil more than half the
    wing's weight and NeuralFoil's own confidence (the `neuralfoil` package, Re clamped to the
    envelope) is below the task's confidence constraint (`[constraints] confidence_min`): the part
    of a flight whose cost rests on NeuralFoil's extrapolation. The paper's constraint (the mean
    confidence over the envelope's nodes) allows it; the results page shows it (issue #40)."""
    import neuralfoil

    env, spec = task.envelope, task.surrogate
    X = np.concatenate([sol.X, sol.Xm])
    wn, wm = sol.time_weights()
    weights = np.concatenate([wn, wm])
    alpha, re = wing_inputs(task.glider, X)
    g = np.asarray(sg.gate(alpha, env, spec.gate_slope, sg.NUMPY, spec.gate_margin_deg))
    nf_side = g > 0.5
    if not nf_side.any():
        return 0.0
    nf = neuralfoil.get_aero_from_kulfan_parameters(
        geometry.to_kulfan_dict(design), alpha=np.rad2deg(alpha[nf_side]),
        Re=np.clip(re[nf_side], env.re_min, env.re_max), model_size=spec.model_size)
    low = np.asarray(nf["analysis_confidence"], dtype=float) < task.constraints.confidence_min
    return float(weights[nf_side][low].sum() / weights.sum())


def model_audit(task: Task, design: np.ndarray, coefficients: np.ndarray, sol: OCPSolution) -> dict[str, Any]:
    """For a solution solved under the reference model: its lifted coefficients (M+1 nodes then
    the M q interior points, (M+1+Mq, 3)) beside the reference model computed from the `neuralfoil` package,
    at the collocation points inside the envelope's Re range and the gate's alpha range (where
    NeuralFoil, not the plate, dominates). Same keys as `surrogate_audit`."""
    env, spec = task.envelope, task.surrogate
    X = np.concatenate([sol.X, sol.Xm])
    wn, wm = sol.time_weights()
    weights = np.concatenate([wn, wm])
    alpha, re = wing_inputs(task.glider, X)
    edge = np.deg2rad(max(abs(env.alpha_min_deg), env.alpha_max_deg) + spec.gate_margin_deg)
    beyond = (alpha < env.alpha_min) | (alpha > env.alpha_max)
    inside = (np.abs(alpha) <= edge) & (re >= env.re_min) & (re <= env.re_max)
    out: dict[str, Any] = {"n_points": int(inside.sum()), "n_collocation_points": int(len(X)),
                           "post_stall_time_fraction": float(weights[beyond].sum() / weights.sum()),
                           "compared_with": "the reference model from the neuralfoil package"}
    if not inside.any():
        out.update(cl_max=None, cl_rms=None, cd_rel_max=None, cd_rel_rms=None, cm_max=None, cm_rms=None,
                   min_confidence_visited=None)
        return out
    out.update(coefficient_errors(coefficients[inside], _package_reference(task, design, alpha[inside], re[inside])))
    return out


# ------------------------------------------------------------------ the report
@dataclass
class StateAudit:
    """The audit of one initial state's OCP solution."""

    index: int
    status: str
    terminal_cost: float | None
    local_error_max: float | None = None
    local_error_by_state: dict[str, float] = field(default_factory=dict)
    local_error_worst_interval: int | None = None
    local_error_worst_h: float | None = None
    local_error_worst_time: float | None = None  # s, the start of the worst interval
    intervals: int = 0
    mesh: dict[str, Any] = field(default_factory=dict)  # intervals, smallest and largest step (s)
    scale: dict[str, float] = field(default_factory=dict)
    replay_terminal_cost: float | None = None
    replay_change: float | None = None
    refined_terminal_cost: float | None = None
    refined_change: float | None = None
    refined_status: str | None = None
    refined_iterations: int | None = None
    refined_objective_change: float | None = None
    refined_cpu_s: float | None = None
    surrogate_errors: dict[str, Any] = field(default_factory=dict)
    min_confidence_visited: float | None = None
    post_stall_time_fraction: float | None = None
    #: `low_confidence_time_fraction`: where the flight rests on NeuralFoil's extrapolation
    low_confidence_time_fraction: float | None = None
    flight_time_s: float | None = None  # s, the solution's duration (what the fraction is of)
    model: str = "task"
    reference_terminal_cost: float | None = None
    reference_change: float | None = None
    reference_status: str | None = None
    reference_iterations: int | None = None
    neuralfoil_replay_terminal_cost: float | None = None
    neuralfoil_replay_change: float | None = None
    checks: dict[str, bool] = field(default_factory=dict)
    passed: bool = False
    #: the solution checks the scoring rule asks of a winner (`Verifier.audit_state`)
    resolved: bool = False
    #: the refinement to tolerance before the audit (`Verifier.resolve`; `Refinement.to_dict`), None without
    refinement: dict[str, Any] | None = None
    error: str | None = None


@dataclass
class VerifyReport:
    """The audit of one design's evaluation on one task (see the module docstring).
    `phi_reference`: Phi of the solutions re-solved under the reference model (None when
    that check was not run, `reference_checked`); `phi_neuralfoil_replay`: the controls
    flown with NeuralFoil as the wing (reported only)."""

    task: str
    design: list[float]
    states: list[StateAudit]
    phi: float | None
    phi_refined: float | None
    phi_change: float | None
    phi_replay: float | None
    thresholds: dict[str, float]
    mesh: dict[str, Any]
    passed: bool
    cpu_s: float
    scaling: str = SCALING
    model: str = "task"
    reference_checked: bool = False
    phi_reference: float | None = None
    phi_reference_change: float | None = None
    phi_neuralfoil_replay: float | None = None

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


#: The refinement kinds of the mesh-convergence check: "segments" (2x, the rule), "degree" (Radau, + 2).
REFINEMENTS = ("segments", "degree")
#: The p-refinement's degree step (Radau collocation on the same mesh).
RADAU_REFINED_DEGREE_STEP = 2


def refined_task(task: Task, refinement: str = "segments") -> Task:
    """The task of the mesh-convergence check (3): twice the segments per step ("segments"),
    or, for Radau of degree d, degree d + `RADAU_REFINED_DEGREE_STEP` on the same intervals
    ("degree"). Either way the refined NLP is larger: twice the CPU cap."""
    if refinement not in REFINEMENTS:
        raise ValueError(f"refinement must be one of {REFINEMENTS}, got {refinement!r}")
    o = task.ocp
    common = {"duration_guess": o.duration_guess, "max_cpu_time": 2 * o.max_cpu_time}
    if refinement == "degree":
        if o.transcription != "radau":
            raise ValueError(f"a degree refinement needs transcription = \"radau\", got {o.transcription!r}")
        return task.with_overrides(degree=o.degree + RADAU_REFINED_DEGREE_STEP, cold_degree=0, **common)
    # the refinement's cap is the task's own (its check's mesh is never refined to tolerance itself)
    cap = max(task.score.mesh_max_intervals, 2 * o.horizon * o.segments)
    return task.with_overrides(segments=2 * o.segments, mesh_max_intervals=cap, **common)


def refined_mesh(task: Task, refinement: str = "segments") -> dict[str, Any]:
    """The audit's mesh record (VerifyReport.mesh): the task's mesh and its refinement.
    Hermite-Simpson's keys are those of every earlier audit; Radau adds its degrees."""
    o, f = task.ocp, refined_task(task, refinement).ocp
    mesh = {"horizon": o.horizon, "segments": o.segments, "intervals": o.horizon * o.segments,
            "refined_segments": f.segments, "h_min": o.h_min, "h_max": o.h_max,
            "start_steps": list(o.start_steps)}
    if o.transcription == "radau":
        mesh.update({"transcription": o.transcription, "degree": o.degree, "refined_degree": f.degree})
    return mesh


def _num(x: float) -> float | None:
    return float(x) if x is not None and np.isfinite(x) else None


def _rel(a: float, b: float) -> float:
    return (a - b) / abs(b) if b != 0 else float("inf")


def _mean_or_none(values: Sequence[float | None]) -> float | None:
    return float(np.mean(values)) if values and all(v is not None for v in values) else None


#: Wing models a solution can have been solved under (`codesign.aero.aerodynamics` names them too).
TASK_MODEL, REFERENCE_MODEL = "task", "reference"


class Verifier:
    """Audits solutions of one task. Builds the refined OCP and the OCP under NeuralFoil once
    (on first use; `model_ocp` may be given, or a function returning it: an Evaluator's)."""

    def __init__(self, task: Task, ocp: GliderOCP | None = None, model_ocp: Any = None,
                 refinement: str = "segments"):
        refined_task(task, refinement)  # a refinement the task cannot take is refused here, before any solve
        self.task = task
        self.refinement = refinement
        self.spec: VerifySpec = task.verify
        self.ocp = ocp if ocp is not None else GliderOCP(task)
        self._fine: GliderOCP | None = None
        #: the last refined solves, by (id of the solution, W): the scoring rule's solve reused by the audit
        self._refined: dict[tuple[int, bytes], tuple[OCPSolution, OCPSolution]] = {}
        self._model_ocp = model_ocp
        #: the NLPs of other meshes than the task's (refined solves, the 2x check; `codesign.inner.mesh`)
        self.meshes = meshes.MeshOCPs(task, self.ocp, base_model=lambda: self.model_ocp)
        self._wing_models: dict[bytes, Any] = {}

    @property
    def fine(self) -> GliderOCP:
        if self._fine is None:
            self._fine = GliderOCP(refined_task(self.task, self.refinement))
        return self._fine

    @property
    def model_ocp(self) -> Any:
        if callable(self._model_ocp):  # a provider (an Evaluator's lazily built one)
            self._model_ocp = self._model_ocp()
        if self._model_ocp is None:
            from .model_ocp import ModelOCP
            self._model_ocp = ModelOCP(self.ocp, max_cpu_time=self.task.score.reference_max_cpu_time)
        return self._model_ocp

    def terminal_cost(self, x: np.ndarray, x0: np.ndarray) -> float:
        e = np.asarray(x) - self.ocp.target(x0)
        return float(e @ np.diag(self.task.ocp.Q) @ e)

    def coefficients(self, sol: OCPSolution) -> np.ndarray:
        """A solution's lifted wing coefficients, nodes then interior points (M+1+Mq, 3), on its own mesh."""
        v = sol.primal
        node0, mid0, _ = solution_layout(sol)
        return np.concatenate([np.stack([v[node0 + 10 + k] for k in range(3)], 1),
                               np.stack([v[mid0 + 10 + k] for k in range(3)], 1)])

    # ------------------------------------------------------------------ wings and meshes
    def reference_wing_model(self, design: np.ndarray) -> Any:
        """The reference model of one design as a batched point model (`aerodynamics.reference_model`):
        what the refined solves under NeuralFoil are solved with (the last few designs' kept)."""
        key = np.asarray(design, dtype=float).tobytes()
        if key not in self._wing_models:
            from ..aero import aerodynamics
            self._wing_models = {**dict(list(self._wing_models.items())[-3:]),
                                 key: aerodynamics.reference_model(np.asarray(design, dtype=float), self.task)}
        return self._wing_models[key]

    def rhs(self, model: str, design: np.ndarray, W: np.ndarray | None) -> Rhs:
        """The independent rigid-body equations with the wing the solution was solved under:
        NeuralFoil with the gate (`model` "reference") or the surrogate of coefficients W ("task")."""
        wing = neuralfoil_wing(self.task, design) if model == REFERENCE_MODEL else surrogate_wing(self.task, W)
        return rigid_body_rhs(self.task.glider, wing)

    def scaled_local_errors(self, rhs: Rhs, sol: OCPSolution) -> np.ndarray:
        """Check 1's one-interval gaps of `sol` (M, 7), each divided by its component's
        max(1, max_t |x_i|) (`SCALING`). Raises RuntimeError when the integrator fails."""
        vs = self.spec
        return local_errors(rhs, sol.X, sol.control_points(), sol.h, vs.rtol, vs.atol) / state_scale(sol.X)

    def solve_on(self, ratios: np.ndarray, start: OCPSolution, model: str, design: np.ndarray,
                 W: np.ndarray | None) -> OCPSolution:
        """`start` continued on the mesh `ratios` under `model` ("task": the surrogate of
        coefficients W; "reference": NeuralFoil), warm from its interpolation in time
        (`ocp.transfer_start`): one step of the refinement to tolerance (`codesign.inner.refinement`)."""
        if model == REFERENCE_MODEL:
            mo, mesh_arg = self.meshes.model_ocp(ratios)
            target = mo.ocp if mesh_arg is None else mo.ocp.on(mesh_arg)
            w0 = np.zeros(target.n_w)
            return mo.solve(self.reference_wing_model(design), start.x0, transfer_start(target, start, w0), mesh=mesh_arg)
        target = self.meshes.ocp(ratios)
        return target.solve(W, start.x0, transfer_start(target, start, W), warm=True)

    def refined_solve(self, W: np.ndarray | None, sol: OCPSolution, model: str = TASK_MODEL,
                      design: np.ndarray | None = None) -> OCPSolution:
        """Check 3's solve: `sol` continued on its mesh with every interval halved (`mesh.doubled`;
        `refinement="degree"`: degree + 2 on the task mesh, `refined_task`), warm from its
        interpolation (`ocp.transfer_start`), so that the check compares the same local solution on
        two meshes, under the model it was solved under (`design` for "reference"). A cold solve
        from the same primal leaves it for other optima of the flat valley: 5-27 % apart in terminal
        cost, 0.1-0.5 % in objective (issue #25; reports/NOTES.md "The refinement check continues
        the solution")."""
        key = (id(sol), model, np.asarray(W if W is not None else design, dtype=float).tobytes())
        kept = self._refined.get(key)
        if kept is not None and kept[0] is sol:  # the scoring rule refined this solution already
            return kept[1]
        if self.refinement == "degree" or not self.task.ocp.uniform_steps:
            if model == REFERENCE_MODEL or len(sol.primal) != self.ocp.n_x:
                raise ValueError("the degree refinement (and a task without uniform_steps) checks task-surrogate "
                                 "solutions on the task mesh only")
            fine = self.fine.solve(W, sol.x0, transfer_start(self.fine, sol, W), warm=True)
        else:
            fine = self.solve_on(meshes.doubled(meshes.mesh_of(sol, self.task)), sol, model, design, W)
        self._refined = {**dict(list(self._refined.items())[-15:]), key: (sol, fine)}
        return fine

    def coarsened_solve(self, W: np.ndarray, fine_sol: OCPSolution) -> OCPSolution:
        """A refined-mesh solution brought back to the task mesh and re-converged there (warm,
        `ocp.transfer_start`): the scoring rule's "refined" candidate (issue #25, item 2)."""
        return self.ocp.solve(W, fine_sol.x0, transfer_start(self.ocp, fine_sol, W), warm=True)

    def reference_solve(self, design: np.ndarray, sol: OCPSolution, models: dict[str, Any]) -> OCPSolution:
        """The state re-solved under the reference model from `sol`, through the screening fit
        (the scoring rule's path to its final solves); a failed screening solve leaves the
        reference solve to start from `sol` itself."""
        from ..aero.aerodynamics import REFERENCE, SCREEN
        if len(sol.primal) != self.ocp.n_x:
            sol = transfer_start(self.ocp, sol, np.zeros(self.ocp.n_w))
        screened = self.model_ocp.solve(models[SCREEN], sol.x0, sol)
        return self.model_ocp.solve(models[REFERENCE], sol.x0, screened if screened.success else sol)

    def resolve(self, index: int, design: np.ndarray, W: np.ndarray | None, sol: OCPSolution,
                rule: RefinementRule, model: str = TASK_MODEL) -> tuple[Refinement, StateAudit]:
        """The scoring rule's audit of one candidate (issue #37): `sol` refined to tolerance
        under `model` (`refinement.refine_to_tolerance`: the intervals over `local_error_max`
        split and the solution continued until every interval passes or the cap), then audited
        on its final mesh with the continued 2x check (`audit_state`, the refinement's last
        local errors reused). The audit's `resolved` says whether it may win."""
        rhs = self.rhs(model, design, W)
        ref = refine_to_tolerance(sol, meshes.mesh_of(sol, self.task), lambda s: self.scaled_local_errors(rhs, s),
                                  lambda r, s: self.solve_on(r, s, model, design, W), rule)
        a = self.audit_state(index, design, W, ref.solution, refine=True, model=model, errors=ref.errors)
        a.refinement = ref.to_dict()
        if not ref.resolved:
            a.resolved = False
        return ref, a

    def audit_state(self, index: int, design: np.ndarray, W: np.ndarray | None,
                    sol: OCPSolution | None, refine: bool = True, model: str = TASK_MODEL,
                    reference: dict[str, Any] | None = None, errors: np.ndarray | None = None) -> StateAudit:
        """The checks on one state's solution (a failed solve is a failed audit), on the
        solution's own mesh. `model`: what the solution was solved under, "task" (the surrogate
        of coefficients W) or "reference" (NeuralFoil: W is not used, the lifted coefficients
        are checked against the package, the refinement is solved under NeuralFoil).
        `reference`: the design's wing models (`aerodynamics` screening and reference models), to
        re-solve the state under NeuralFoil and replay its controls with NeuralFoil as the wing
        (task-model solutions only). `errors`: the solution's scaled local errors (M, 7) when
        already measured (`resolve`).

        `resolved` (what the scoring rule lets win): converged, local error, replay and, with
        `refine`, the continued 2x check (converged, |terminal cost change| <=
        `refinement_change_max`); under the reference model also the lifted coefficients'
        agreement with the package. The surrogate's fit along the path (task model) is a check
        of the model, not of the solution: in `checks` and `passed`, not in `resolved`."""
        if sol is None or not sol.success:
            return StateAudit(index, "no solution" if sol is None else sol.status, None, model=model,
                              checks={"converged": False}, error="the OCP did not converge")
        vs, p = self.spec, self.task.glider
        under_reference = model == REFERENCE_MODEL
        rhs = self.rhs(model, design, W)
        a = StateAudit(index, sol.status, float(sol.terminal_cost), intervals=len(sol.h), model=model,
                       mesh=meshes.summary(meshes.mesh_of(sol, self.task), sol.h))
        try:
            gaps = errors if errors is not None else self.scaled_local_errors(rhs, sol)
            k, i = np.unravel_index(int(gaps.argmax()), gaps.shape)
            a.local_error_max = float(gaps.max())
            a.local_error_by_state = dict(zip(STATE_NAMES, gaps.max(axis=0).tolist()))
            a.local_error_worst_interval, a.local_error_worst_h = int(k), float(sol.h[k])
            a.local_error_worst_time = float(np.sum(sol.h[:k]))
            a.scale = dict(zip(STATE_NAMES, state_scale(sol.X).tolist()))
            xs = replay(rhs, sol.x0, sol.control_points(), sol.h, vs.rtol, vs.atol)
            a.replay_terminal_cost = self.terminal_cost(xs[-1], sol.x0)
            a.replay_change = _rel(a.replay_terminal_cost, sol.terminal_cost)
        except RuntimeError as exc:
            a.error = f"integration: {exc}"
        if refine:
            ref = self.refined_solve(W, sol, model, design)
            a.refined_status, a.refined_iterations = ref.status, ref.iterations
            a.refined_cpu_s = float(ref.cpu_s)
            if ref.success:
                a.refined_terminal_cost = float(ref.terminal_cost)
                a.refined_change = _rel(ref.terminal_cost, sol.terminal_cost)
                a.refined_objective_change = _rel(ref.objective, sol.objective)
        if reference is not None and not under_reference:
            rs = self.reference_solve(design, sol, reference)
            a.reference_status, a.reference_iterations = rs.status, rs.iterations
            if rs.success:
                a.reference_terminal_cost = float(rs.terminal_cost)
                a.reference_change = _rel(rs.terminal_cost, sol.terminal_cost)
            try:
                xs = replay(rigid_body_rhs(p, neuralfoil_wing(self.task, design)), sol.x0, sol.control_points(), sol.h,
                            vs.rtol, vs.atol)
                a.neuralfoil_replay_terminal_cost = self.terminal_cost(xs[-1], sol.x0)
                a.neuralfoil_replay_change = _rel(a.neuralfoil_replay_terminal_cost, sol.terminal_cost)
            except RuntimeError as exc:
                a.error = (a.error + "; " if a.error else "") + f"replay under NeuralFoil: {exc}"
        sur = (model_audit(self.task, design, self.coefficients(sol), sol) if under_reference
               else surrogate_audit(self.task, design, W, sol))
        a.min_confidence_visited = sur.pop("min_confidence_visited")
        a.post_stall_time_fraction = sur.pop("post_stall_time_fraction")
        a.low_confidence_time_fraction = low_confidence_time_fraction(self.task, design, sol)
        a.flight_time_s = float(np.sum(sol.h))
        a.surrogate_errors = sur
        a.checks = {
            "converged": True,
            "local_error": a.local_error_max is not None and a.local_error_max <= vs.local_error_max,
            "replay": a.replay_change is not None and abs(a.replay_change) <= vs.replay_change_max,
            "surrogate": sur["n_points"] == 0 or (sur["cl_rms"] <= vs.cl_rms_max and sur["cd_rel_rms"] <= vs.cd_rel_rms_max
                                                 and sur["cm_rms"] <= vs.cm_rms_max),
        }
        if refine:
            a.checks["refined_converged"] = a.refined_terminal_cost is not None
            a.checks["refinement"] = (a.refined_change is not None
                                      and abs(a.refined_change) <= vs.refinement_change_max)
        if reference is not None and not under_reference:
            a.checks["reference_converged"] = a.reference_terminal_cost is not None
        a.passed = all(a.checks.values())
        solution_checks = [k for k in a.checks if k not in ("surrogate", "reference_converged")]
        a.resolved = all(a.checks[k] for k in solution_checks) and (not under_reference or a.checks["surrogate"])
        return a

    def audit(self, design: Any, W: np.ndarray | None, solutions: Sequence[OCPSolution | None],
              refine: bool = True, model: str = TASK_MODEL, reference: bool = False,
              known: Sequence[StateAudit | None] = ()) -> VerifyReport:
        """Audit one evaluation's solutions (one per initial state) of design psi (18,), solved
        under `model` ("task": the surrogate of coefficients W; "reference": NeuralFoil).
        `reference=True` adds the two aerodynamic checks (task-model solutions). `known[i]`, when
        given and not None, is state i's audit already made of this very solution with these
        options (the scoring rule's `resolve` of its winner): taken as it is, not made again."""
        t0 = time.process_time()
        psi = np.asarray(design, dtype=float)
        W = None if W is None else np.asarray(W, dtype=float).ravel()
        check_reference = reference and model == TASK_MODEL
        models = None
        if check_reference:
            from ..aero import aerodynamics
            models = {aerodynamics.SCREEN: aerodynamics.screening_model(psi, self.task),
                      aerodynamics.REFERENCE: aerodynamics.reference_model(psi, self.task)}
        states = [known[i] if i < len(known) and known[i] is not None and not check_reference
                  else self.audit_state(i, psi, W, s, refine, model, models) for i, s in enumerate(solutions)]
        phi = _mean_or_none([s.terminal_cost for s in states])
        phi_ref = _mean_or_none([s.refined_terminal_cost for s in states]) if refine else None
        phi_replay = _mean_or_none([s.replay_terminal_cost for s in states])
        change = _rel(phi_ref, phi) if phi is not None and phi_ref is not None else None
        vs = self.spec
        phi_ok = change is not None and abs(change) <= vs.refinement_change_max
        phi_aero = _mean_or_none([s.reference_terminal_cost for s in states]) if check_reference else None
        aero_change = _rel(phi_aero, phi) if phi is not None and phi_aero is not None else None
        aero_ok = aero_change is not None and abs(aero_change) <= vs.reference_change_max
        return VerifyReport(self.task.name, psi.tolist(), states, _num(phi), _num(phi_ref), _num(change),
                            _num(phi_replay), asdict(vs), refined_mesh(self.task, self.refinement),
                            bool(states and all(s.passed for s in states) and (phi_ok or not refine)
                                 and (aero_ok or not check_reference)),
                            time.process_time() - t0, model=model, reference_checked=check_reference,
                            phi_reference=_num(phi_aero), phi_reference_change=_num(aero_change),
                            phi_neuralfoil_replay=_num(_mean_or_none([s.neuralfoil_replay_terminal_cost for s in states])))
