"""Check the implicit gradient dPhi/dpsi against central finite differences of the pipeline.

Each finite difference re-evaluates Phi(psi +- delta_i e_i) with every OCP warm-started from
the base solution and solved to a tight tolerance, so both sides stay on the base point's
local optimum. Steps: delta_i = rel_step * max(|psi_i|, 0.01), halved until psi +- delta_i
stays strictly inside the task's design box (`Task.design_box()`, whose TE lower bound keeps
TE thickness >= 0; a step that crosses a bound would difference two different problems, and
the Evaluator refuses a design outside the box).
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from . import geometry
from .evaluator import Evaluator

PRECISE_TOL = 1e-10


def fd_steps(psi: np.ndarray, rel_step: float, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """Central-difference steps (18,) for psi, each less than half its room to the box
    [lower, upper] (chord units; the task's design box)."""
    steps = rel_step * np.maximum(np.abs(psi), 0.01)
    room = np.minimum(psi - lower, upper - psi)
    on_bound = np.flatnonzero(room <= 0)
    if on_bound.size:  # no central difference fits (and the halving below would never end)
        names = ", ".join(f"{geometry.PARAM_NAMES[i]} = {float(psi[i])!r}" for i in on_bound)
        raise geometry.DesignError(f"cannot central-difference a design on its box bound: {names}")
    while np.any(steps >= 0.5 * room):
        steps = np.where(steps >= 0.5 * room, steps / 2, steps)
    return steps


def _precise_phi(ev: Evaluator, psi: np.ndarray, base: Any) -> float:
    W = np.asarray(ev.design_maps(psi)[0])
    costs = []
    for i, x0 in enumerate(ev.task.ocp.initial_states):
        s = ev.ocp.solve(W, np.asarray(x0), base[i], warm=True, tol=PRECISE_TOL)
        if not s.success:
            raise RuntimeError(f"finite-difference solve failed for state {i + 1}: {s.status}")
        costs.append(s.terminal_cost)
    return float(np.mean(costs))


def gradcheck(ev: Evaluator, design: Any = None, rel_step: float = 1e-6) -> dict[str, Any]:
    """Implicit gradient and central differences for all 18 parameters, with relative errors."""
    psi = ev.task.check_design(geometry.NACA4412 if design is None else design)
    t0 = time.process_time()
    rec = ev.evaluate(psi, use_cache=False)
    # re-solve the base point precisely, then differentiate there
    W = rec.W
    base = []
    for i, x0 in enumerate(ev.task.ocp.initial_states):
        s = ev.ocp.solve(W, np.asarray(x0), rec.solutions[i], warm=True, tol=PRECISE_TOL)
        if not s.success:
            raise RuntimeError(f"precise base solve failed for state {i + 1}: {s.status}")
        base.append(s)
    rec.solutions = base
    tg = time.process_time()
    ev.attach_gradient(rec, psi)
    grad_cpu = time.process_time() - tg
    phi0 = float(np.mean([s.terminal_cost for s in base]))
    steps = fd_steps(psi, rel_step, *ev.task.design_box())
    fd = np.zeros(18)
    for j in range(18):
        e = np.zeros(18)
        e[j] = steps[j]
        fd[j] = (_precise_phi(ev, psi + e, base) - _precise_phi(ev, psi - e, base)) / (2 * steps[j])
    grad = np.asarray(rec.grad)
    scale = np.max(np.abs(fd))
    rel = np.abs(grad - fd) / np.maximum(np.abs(fd), 1e-300)
    significant = np.abs(fd) > 0.01 * scale
    return {"task": ev.task.name, "design": psi.tolist(), "phi": phi0, "grad": grad.tolist(),
            "fd": fd.tolist(), "rel_err": rel.tolist(), "steps": steps.tolist(),
            "significant": significant.tolist(),
            "max_rel_err": float(np.max(rel[significant])) if significant.any() else 0.0,
            "max_rel_err_all": float(np.max(rel)), "grad_cpu_s": grad_cpu,
            "cpu_s": time.process_time() - t0, "names": list(geometry.PARAM_NAMES)}
