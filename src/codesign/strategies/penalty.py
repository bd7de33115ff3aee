"""The one penalised fitness every strategy that needs a scalar per design uses.

    fitness(record) = Phi + RHO * sum_i max(0, g_i)^2          (every OCP converged)
                    = PHI_FAILED + RHO * sum_i max(0, g_i)^2   (Phi is NaN: some OCP failed)
                    = PHI_BROKEN                                (g itself is not finite)

Lower is better. `g` is the Evaluator's constraint vector (11 values, <= 0 feasible:
confidence, L/D, 8 thickness margins, TE thickness), so a feasible design pays nothing and
an infeasible one pays quadratically in its violation. Constants (fixed, the same for every
strategy and task):

* RHO = 1e4: a violation of 0.01 in any constraint (e.g. mean confidence 0.59 instead of
  0.6, or a thickness margin of -0.01 chord) costs 1.0, the size of the Phi differences the
  strategies compete on (Phi ~ 13-20 on perching); a violation of 0.05 costs 25, more than
  Phi itself, so the population is pushed back into the feasible set quickly.
* PHI_FAILED = 1e6 replaces the NaN Phi of a failed evaluation (an OCP did not converge, or
  the surrogate fit was not finite). It ranks a failure below every converged design whose
  penalty is < 1e6 - Phi, i.e. whose summed squared violation is < ~100 (every constraint
  violated by less than ~3), which covers every design in the design box that NeuralFoil
  gives finite numbers for; between two failures the less infeasible ranks first.
* PHI_BROKEN = 1e7 for a record whose g is not finite (nothing to rank it by).

The fitness is only for ranking inside a strategy; what a strategy reports is its best
*feasible, converged* record (Strategy.observe), scored by the runner (`codesign.bench.scoring`).

`repair` is the shared handling of the task's design box (`Task.design_box()`, held by every
strategy as `Strategy.lower` / `upper`: the geometry sanity box with the TE thickness narrowed
to the task file's [design] bounds, [0, 0.01] chord): designs are clipped into it before they
are requested (the Evaluator refuses anything outside). The thickness rule and TE >= 0 are
constraints (in g) as well; TE >= 0 is also the box's lower TE bound.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .. import geometry

RHO: float = 1.0e4
PHI_FAILED: float = 1.0e6
PHI_BROKEN: float = 1.0e7


def violation(g: Any) -> float:
    """sum_i max(0, g_i)^2; inf if any g_i is not finite."""
    g = np.asarray(g, dtype=float).ravel()
    if g.size == 0 or not np.all(np.isfinite(g)):
        return float("inf")
    return float(np.sum(np.maximum(g, 0.0) ** 2))


def penalised(phi: float, g: Any, ok: bool = True, rho: float = RHO) -> float:
    """The penalised fitness of a (Phi, g) pair; `ok` False (or Phi not finite) is a failure."""
    v = violation(g)
    if not np.isfinite(v):
        return PHI_BROKEN
    base = float(phi) if ok and np.isfinite(phi) else PHI_FAILED
    return base + rho * v


def fitness(record: Any, rho: float = RHO) -> float:
    """Penalised fitness of an EvaluationRecord (lower is better)."""
    return penalised(record.cost, record.g, bool(record.ok), rho)


def repair(design: Any, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """Clip a design into the box [lower, upper] (each (18,), chord units; a strategy passes
    its task's design box, `Strategy.lower` / `upper`). Non-finite entries are replaced by
    NACA 4412's first. Returns a float64 copy, shape (18,)."""
    x = np.asarray(design, dtype=np.float64).reshape(geometry.N_PARAMS)
    x = np.where(np.isfinite(x), x, geometry.NACA4412)
    return np.clip(x, lower, upper)
