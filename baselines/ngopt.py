"""NGOpt: nevergrad's algorithm selector, out of the box, as a plug-in strategy.

The worked example of "a strategy from another library" (README, "Adding a strategy"): the
library's own ask/tell loop, wrapped in `ask` and `tell`; the Evaluator, the runner and the
clock are untouched. NGOpt picks its algorithm from the problem's description (dimension 18,
a box, the evaluation budget, how many candidates are evaluated at once); we tell it that
description and nothing else (no algorithm, no hyper-parameter).

* Parametrization: an 18-vector inside the task's design box (`Strategy.lower` / `upper`,
  clipped by nevergrad), from NACA 4412, with the initial spread of the CMA-ES baseline
  (`geometry.SEARCH_SPREAD`: 0.02 per CST weight and the LE weight, 0.002 chord for the TE
  thickness).
* Budget: NGOpt needs a number of evaluations; `evaluations` (default 100: the bench's 300
  CPU s bought the population methods 27-82 evaluations on the last bench, so 100 is what the
  clock can allow, not a cut) is told to it, and the runner's CPU budget stops the run as it
  stops every strategy.
* Batches: `num_workers` (default 2, this machine's cores) candidates per ask, evaluated as one
  batch (in parallel under `codesign run --workers 2`). With these numbers NGOpt 1.0.12 picks
  MetaModel (CMA-ES with a quadratic surrogate model). With num_workers = 1 it would pick
  COBYLA, which nevergrad runs in a thread of its own that blocks until told; a batch of 2
  keeps everything in the caller's thread.
* Constraints: by the shared penalty (`penalty.fitness`: Phi + 1e4 sum max(0, g)^2, a failed
  evaluation at 1e6), as for the evolutionary and CMA-ES baselines.
* Warm starts: every candidate warm-starts from the incumbent (the best penalised record so
  far), as in the CMA-ES baseline; the runner scores the final design by the common rule.
* Randomness: nevergrad draws from the parametrization's `random_state`, a
  `numpy.random.RandomState(seed)` of the run's seed; nothing global is touched, so the same
  seed gives the same trace (and a resumed run replays its journal). Importing nevergrad
  draws from numpy's global RNG (some of its module-level optimiser definitions are random);
  this module puts that state back, so loading the plug-in moves nothing either.
"""

from __future__ import annotations

from typing import Any

import numpy as np

_GLOBAL_RNG = np.random.get_state()
import nevergrad as ng  # noqa: E402 - its import draws from numpy's global RNG (module-level
np.random.set_state(_GLOBAL_RNG)  # optimiser definitions): put the state back, nothing global moves

from codesign import geometry  # noqa: E402
from codesign.evaluator import EvaluationRecord  # noqa: E402
from codesign.strategies import Request, Strategy  # noqa: E402
from codesign.strategies.penalty import fitness as penalised_fitness  # noqa: E402
from codesign.strategies.penalty import repair  # noqa: E402


class NGOptStrategy(Strategy):
    """nevergrad's NGOpt on the penalised Phi, from NACA 4412, in the task's design box.

    Options: evaluations (100, NGOpt's budget), num_workers (2, candidates per batch)."""

    def __init__(self, task, seed: int = 0, evaluations: int = 100, num_workers: int = 2, **options: Any):
        super().__init__(task, seed=seed, **options)
        self.evaluations, self.num_workers = int(evaluations), int(num_workers)
        if self.evaluations < 1 or self.num_workers < 1:
            raise ValueError(f"ngopt: evaluations and num_workers must be >= 1, got {evaluations}, {num_workers}")
        param = ng.p.Array(init=self.start.copy(), lower=self.lower, upper=self.upper)
        param.set_mutation(sigma=geometry.SEARCH_SPREAD.copy())
        param.random_state = np.random.RandomState(seed)
        self.optimizer = ng.optimizers.NGOpt(parametrization=param, budget=self.evaluations,
                                             num_workers=self.num_workers)
        #: the algorithm NGOpt chose, by name (known once the first candidate is asked)
        self.algorithm: str | None = None
        self.incumbent: EvaluationRecord | None = None
        self._incumbent_fitness = np.inf
        self._asked: list[Any] = []

    def ask(self) -> list[Request] | None:
        left = self.evaluations - self.optimizer.num_ask
        if left <= 0:
            return None
        self._asked = [self.optimizer.ask() for _ in range(min(self.num_workers, left))]
        if self.algorithm is None:
            self.algorithm = chosen_algorithm(self.optimizer)
        return [Request(repair(c.value, self.lower, self.upper), start=self.incumbent) for c in self._asked]

    def tell(self, requests: list[Request], records: list[EvaluationRecord]) -> None:
        self.observe(records)
        for candidate, rec in zip(self._asked, records):
            f = penalised_fitness(rec)
            if f < self._incumbent_fitness:
                self.incumbent, self._incumbent_fitness = rec, f
            self.optimizer.tell(candidate, f)
        self._asked = []


def chosen_algorithm(optimizer: Any) -> str:
    """The name of the algorithm an NGOpt instance delegated to (e.g. 'MetaModel')."""
    inner = getattr(optimizer, "optim", None)
    return str(getattr(inner, "name", type(inner).__name__))
