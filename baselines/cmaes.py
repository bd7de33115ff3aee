"""CMA-ES (the `cma` package) on the Evaluator's penalised Phi: the strongest derivative-free
baseline. It is absent from the paper; it is here so that the gradient-based method is not
compared against a weak opponent only.

* Start: mean NACA 4412, sigma0 = 0.02 (option `sigma0`), per-coordinate multipliers 1 for
  the 16 CST weights and the LE weight and 0.1 for the TE thickness (`CMA_stds`): a TE
  spread of 0.002 chord, a fifth of the task's 0.01-wide TE box [0, 0.01] (pycma's rule of
  thumb: the optimum within x0 +- 3 sigma), so the initial spread matches the evolutionary
  baseline's mutation.
* Population: pycma's default 4 + 3 ln 18 = 12 (option `popsize`), evaluated as one batch
  (in parallel when the runner has workers).
* Box: the task's design box (`Strategy.lower` / `upper`: the geometry sanity box with TE
  thickness in the task file's [design] bounds) through pycma's `bounds` (BoundTransform,
  so every asked solution is inside it; `penalty.repair` clips as a safeguard). Thickness
  and TE >= 0 are constraints, penalised like every strategy's: fitness = `penalty.fitness`
  (Phi + RHO * sum(max(0, g)^2), failures at PHI_FAILED).
* Stops on pycma's own termination criteria, after `generations` generations if given, or
  when the runner's budget ends; a generation cut by the budget is not told to pycma (the
  run is over), its records still count for the best feasible design.
* Warm starts: NACA 4412 is evaluated first (cold, and it is the first incumbent); every
  candidate of a generation warm-starts from the incumbent, the best penalised record so
  far (the evaluated design nearest the distribution mean, in practice). The runner
  re-scores the final design cold.
* Randomness: pycma samples through its `randn` option, here the strategy's numpy Generator
  (seeded by the run's seed), and its own seeding of numpy's global RNG is switched off
  (`seed=nan`), so the same seed gives the same trace and nothing global is touched.
"""

from __future__ import annotations

from typing import Any

import cma
import numpy as np

from codesign import geometry
from codesign.evaluator import EvaluationRecord
from codesign.strategies import Request, Strategy
from codesign.strategies.penalty import fitness as penalised_fitness
from codesign.strategies.penalty import repair

#: sigma0 and its multipliers per coordinate: the design search's spread (`geometry.SEARCH_SPREAD`,
#: 0.02, and 0.002 chord for the TE thickness: multiplier 0.1)
SIGMA0 = float(geometry.SEARCH_SPREAD[0])
CMA_STDS = (geometry.SEARCH_SPREAD / SIGMA0).tolist()


class CMAESStrategy(Strategy):
    """CMA-ES (pycma) on the penalised Phi, from NACA 4412 (sigma0 0.02, popsize 12).

    Options: sigma0 (0.02), popsize (pycma default, 12 for 18 parameters), generations
    (None: pycma's termination criteria only)."""

    def __init__(self, task, seed: int = 0, sigma0: float = SIGMA0, popsize: int | None = None,
                 generations: int | None = None, **options: Any):
        super().__init__(task, seed=seed, **options)
        self.sigma0 = float(sigma0)
        self.generations = None if generations is None else int(generations)
        opts = {
            "seed": np.nan,                       # do not touch numpy's global RNG
            "randn": self._randn,                 # sample from the strategy's own Generator
            "bounds": [self.lower.tolist(), self.upper.tolist()],   # the task's design box
            "CMA_stds": CMA_STDS,
            "verbose": -9, "verb_log": 0, "verb_disp": 0,
        }
        if popsize is not None:
            opts["popsize"] = int(popsize)
        self.es = cma.CMAEvolutionStrategy(self.start.copy(), self.sigma0, opts)
        self.popsize = int(self.es.popsize)
        self.generation = 0
        self.incumbent: EvaluationRecord | None = None
        self._incumbent_fitness = np.inf
        self._asked: list[np.ndarray] | None = None
        self._seeded = False
        self.history: list[dict[str, float]] = []

    def _randn(self, *shape: int) -> np.ndarray:
        return self.rng.standard_normal(shape)

    # ----------------------------------------------------------------- protocol
    def ask(self) -> list[Request] | None:
        if not self._seeded:
            self._seeded = True
            self._asked = None
            return [Request(self.start.copy())]
        if self.generations is not None and self.generation >= self.generations:
            return None
        if self.es.stop():
            return None
        self._asked = self.es.ask()
        return [Request(repair(x, self.lower, self.upper), start=self.incumbent) for x in self._asked]

    def tell(self, requests: list[Request], records: list[EvaluationRecord]) -> None:
        self.observe(records)
        fits = [penalised_fitness(r) for r in records]
        for r, f in zip(records, fits):
            if f < self._incumbent_fitness:
                self.incumbent, self._incumbent_fitness = r, f
        if self._asked is None:       # the NACA 4412 seed evaluation
            return
        if len(records) == len(self._asked):
            self.es.tell(self._asked, fits)
            self.generation += 1
            self.history.append({"generation": self.generation, "best": float(min(fits)),
                                 "median": float(np.median(fits)), "sigma": float(self.es.sigma)})
        self._asked = None
