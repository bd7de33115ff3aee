"""The planar glider of Moore et al. 2014 (Drake's glider), with the paper's platform.

State ``x = [x, z, theta, phi, xdot, zdot, thetadot]`` (m, m, rad, rad, m/s, m/s, rad/s):
centre-of-mass position, pitch (counter-clockwise from +x, nose along
``(cos theta, sin theta)``), elevator angle relative to the fuselage, and their rates.
Control ``u = phidot`` (rad/s). Lengths ``l_*`` are measured from the glider origin towards
the tail. Aerodynamic forces act on the wing and the elevator only:

    F = 1/2 rho |v| S (CL (-v_z, v_x) - CD (v_x, v_z)),   M = 1/2 rho |v|^2 S c CM,

lift perpendicular to the surface's velocity (upward for level flight), drag against it,
and the moment positive nose-up (NeuralFoil's convention, about the quarter chord).

No solver in here: every function takes an `Ops` namespace and works on NumPy arrays,
JAX arrays or CasADi symbols alike. The platform's parameters (`GliderParams`) and the state's
names are the task's platform section, defined in `codesign.task` (every layer reads the task).
"""

from __future__ import annotations

from typing import Any, NamedTuple

from ..aero.backend import NUMPY, Ops
from ..aero.flat_plate import flat_plate
from ..task import N_STATES, STATE_NAMES, GliderParams  # noqa: F401  (the task's platform section)

SPEED_EPS = 1e-8  # m^2/s^2, keeps |v| differentiable at rest (as the paper's code)


class SurfaceFlow(NamedTuple):
    """Flow seen by one lifting surface: velocity of its aerodynamic centre (m/s), |v|, alpha (rad)."""

    vx: Any
    vz: Any
    speed: Any
    alpha: Any


def wing_flow(p: GliderParams, x: Any, ops: Ops = NUMPY) -> SurfaceFlow:
    """Velocity and angle of attack of the wing's aerodynamic centre."""
    theta, xdot, zdot, thetadot = x[2], x[4], x[5], x[6]
    a = p.arm_wing
    vx = xdot + a * thetadot * ops.sin(theta)
    vz = zdot - a * thetadot * ops.cos(theta)
    speed = ops.sqrt(vx * vx + vz * vz + SPEED_EPS)
    return SurfaceFlow(vx, vz, speed, theta - ops.atan2(vz, vx))


def elevator_flow(p: GliderParams, x: Any, u: Any, ops: Ops = NUMPY) -> SurfaceFlow:
    """Velocity and angle of attack of the elevator's aerodynamic centre (depends on u = phidot)."""
    theta, phi, xdot, zdot, thetadot = x[2], x[3], x[4], x[5], x[6]
    a, le = p.arm_hinge, p.l_e
    vx = xdot + a * thetadot * ops.sin(theta) + le * (thetadot + u) * ops.sin(theta + phi)
    vz = zdot - a * thetadot * ops.cos(theta) - le * (thetadot + u) * ops.cos(theta + phi)
    speed = ops.sqrt(vx * vx + vz * vz + SPEED_EPS)
    return SurfaceFlow(vx, vz, speed, theta + phi - ops.atan2(vz, vx))


def reynolds(p: GliderParams, speed: Any, chord: float) -> Any:
    """Chord Reynolds number rho |v| c / mu."""
    return p.rho * speed * chord / p.mu


def wing_conditions(p: GliderParams, X: Any) -> tuple[Any, Any]:
    """The wing's flight conditions along a trajectory: angle of attack (rad) and Reynolds
    number at the states X (n, 7) (NumPy), each `wing_flow` and `reynolds` as the OCP sees them."""
    import numpy as np

    w = wing_flow(p, np.asarray(X, dtype=float).T)
    return np.asarray(w.alpha), np.asarray(reynolds(p, w.speed, p.c_w))


def surface_load(p: GliderParams, flow: SurfaceFlow, area: float, chord: float,
                 cl: Any, cd: Any, cm: Any) -> tuple[Any, Any, Any]:
    """Aerodynamic force (N, world frame) and pitching moment (N m, nose-up) on one surface."""
    k = 0.5 * p.rho * flow.speed * area
    fx = k * (-cl * flow.vz - cd * flow.vx)
    fz = k * (cl * flow.vx - cd * flow.vz)
    return fx, fz, k * flow.speed * chord * cm


def dynamics(p: GliderParams, x: Any, u: Any, wing_coeffs: tuple[Any, Any, Any],
             ops: Ops = NUMPY) -> list[Any]:
    """Time derivative of the state, given the wing's (CL, CD, CM) at its current flow.

    The wing coefficients are an input so that the caller chooses the aerodynamic model
    (surrogate, NeuralFoil, flat plate) and evaluates it at `wing_flow(p, x)`. The elevator
    is always the flat plate. Returns a list of 7 expressions.
    """
    theta, phi, thetadot = x[2], x[3], x[6]
    w = wing_flow(p, x, ops)
    fxw, fzw, mw = surface_load(p, w, p.S_w, p.c_w, *wing_coeffs)
    e = elevator_flow(p, x, u, ops)
    fxe, fze, me = surface_load(p, e, p.S_e, p.c_e, *flat_plate(e.alpha, ops))
    ct, st = ops.cos(theta), ops.sin(theta)
    cte, ste = ops.cos(theta + phi), ops.sin(theta + phi)
    # r x F about the centre of mass; a surface at distance a aft sits at -a (cos, sin).
    rwx, rwz = -p.arm_wing * ct, -p.arm_wing * st
    rex, rez = -p.arm_hinge * ct - p.l_e * cte, -p.arm_hinge * st - p.l_e * ste
    torque = (rwx * fzw - rwz * fxw) + (rex * fze - rez * fxe) + p.moment_sign * (mw + me)
    return [
        x[4], x[5], thetadot, u,
        (fxw + fxe) / p.mass,
        (fzw + fze) / p.mass - p.g,
        torque / p.inertia,
    ]


def dynamics_flat_plate(p: GliderParams, x: Any, u: Any, ops: Ops = NUMPY) -> list[Any]:
    """Dynamics with a flat-plate wing too (Moore et al.'s original model)."""
    return dynamics(p, x, u, flat_plate(wing_flow(p, x, ops).alpha, ops), ops)


def mechanical_energy(p: GliderParams, x: Any) -> Any:
    """Kinetic (translation + pitch) plus potential energy (J) of the rigid glider."""
    return (0.5 * p.mass * (x[4] ** 2 + x[5] ** 2) + 0.5 * p.inertia * x[6] ** 2
            + p.mass * p.g * x[1])
