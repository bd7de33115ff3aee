"""Evolutionary: the paper's DEAP genetic algorithm on the Evaluator's penalised Phi.

DEAP's `eaSimple` generation loop, driven through ask/tell (the runner evaluates):

* population 10 (option `population`; the paper's 50 x 100 generations is 5000
  evaluations, and the bench's budget of 300 CPU s buys about 90 warm perching evaluations
  (3.2 s each at the verified mesh) and about 25 landing ones (12 s): with 10 the run sees
  about 9 perching and 2-3 landing generations, with 50 it would not finish generation 0 on
  landing); generation 0 is NACA 4412 plus 9 Gaussian perturbations of it (sigma = 0.02 per Kulfan weight, 0.002 for the TE thickness, a fifth
  of the task's TE box [0, 0.01]), clipped into the task's design box (`Strategy.lower` /
  `upper`: the geometry sanity box with TE thickness in the task file's [design] bounds);
* selection: tournament of 3 (`tools.selTournament`, DEAP's usual choice; the paper gives no size);
* variation as `algorithms.varAnd`: consecutive pairs are mated by single-point crossover
  (`tools.cxOnePoint`) with probability cxpb = 0.9, then each child is mutated with
  probability mutpb = 0.2 (DEAP's examples' value; the paper's 0.06 leaves a 10-member
  population almost without mutation over a few generations) by `tools.mutGaussian` (mu 0, the sigmas above, indpb = 0.2,
  i.e. about 4 of the 18 genes), then clipped into the design box (`penalty.repair`);
* generational replacement (offspring replace the population, no elitism, as eaSimple;
  the best feasible design ever seen is kept by `Strategy.observe`);
* 100 generations (option `generations`) or until the runner's budget ends. A generation is
  one batch of requests: the runner starts none of them once the budget is spent and cuts the
  one in flight where it ends (charged, never told: the records before it are). The
  generation's own bookkeeping (selection, variation) is negligible (about a second in a whole
  300-s run). The 2026-12-17 bench's landing seed 2 ran to 1.14x its budget because its 27th
  evaluation, started with 36 CPU s left, took 78 s (a failed warm solve falling back to the
  cold starts) and the runner then let an evaluation in flight finish.

Fitness: `codesign.strategies.penalty.fitness` -- Phi plus RHO * sum(max(0, g)^2), failed
evaluations at PHI_FAILED -- the function every strategy shares.

Warm starts: NACA 4412 is evaluated first (cold) and the other individuals of generation 0,
its perturbations, warm-start from its record; afterwards each child's Request.start is the
record of its better parent (a child that was not mated, of the parent it was cloned from).
Children identical to a design already evaluated reuse that record and are not requested
again (DEAP would re-evaluate them; this saves budget and keeps results independent of any
cache). The runner re-scores the final design cold.

Randomness: generation 0 is drawn from the strategy's numpy Generator (`self.rng`, seeded by
the run's seed). DEAP's operators draw from Python's global `random` module; the strategy
keeps a private `random.Random(seed)` state and swaps it in only while DEAP operators run
(`_deap_random`), restoring the global state afterwards, so the same seed gives the same
trace whatever else uses `random`.
"""

from __future__ import annotations

import random
from contextlib import contextmanager
from typing import Any, Iterator

import numpy as np
from deap import base, tools

from codesign import geometry
from codesign.evaluator import EvaluationRecord
from codesign.strategies import Request, Strategy
from codesign.strategies.penalty import fitness as penalised_fitness
from codesign.strategies.penalty import repair

#: Mutation / initial-spread sigma per gene: the design search's spread (`geometry.SEARCH_SPREAD`)
SIGMA = geometry.SEARCH_SPREAD


class FitnessMin(base.Fitness):
    """One objective, minimised (penalised Phi)."""

    weights = (-1.0,)


class Individual(list):
    """18 genes (a design) with a DEAP fitness, its record once evaluated, and the record
    of the parent it warm-starts from."""

    def __init__(self, genes: Any = ()):
        super().__init__(float(v) for v in genes)
        self.fitness = FitnessMin()
        self.record: EvaluationRecord | None = None
        self.parent: EvaluationRecord | None = None

    def design(self) -> np.ndarray:
        return np.asarray(self, dtype=np.float64)

    def key(self) -> bytes:
        return self.design().tobytes()


def _clone(ind: Individual) -> Individual:
    """Copy genes and fitness; share (do not deep-copy) the records."""
    c = Individual(ind)
    if ind.fitness.valid:
        c.fitness.values = ind.fitness.values
    c.record, c.parent = ind.record, ind.parent
    return c


class EvolutionaryStrategy(Strategy):
    """DEAP genetic algorithm (paper's operators): population 10, 1-point crossover 0.9, mutation 0.2.

    Options: population (10), generations (100), cxpb (0.9), mutpb (0.2), indpb (0.2),
    sigma (0.02; TE gene 0.1 x sigma), tournsize (3)."""

    def __init__(self, task, seed: int = 0, population: int = 10, generations: int = 100,
                 cxpb: float = 0.9, mutpb: float = 0.2, indpb: float = 0.2,
                 sigma: float = float(SIGMA[0]), tournsize: int = 3, **options: Any):
        super().__init__(task, seed=seed, **options)
        if population < 2:
            raise ValueError("population must be >= 2")
        self.population_size = int(population)
        self.generations = int(generations)
        self.cxpb, self.mutpb, self.indpb = float(cxpb), float(mutpb), float(indpb)
        self.sigma = SIGMA * (float(sigma) / SIGMA[0])
        self.tournsize = int(tournsize)
        self._random_state = random.Random(seed).getstate()
        self.generation = 0                       # generations completed after generation 0
        self.population: list[Individual] = []
        self.memo: dict[bytes, EvaluationRecord] = {}
        self._pending: list[Individual] = []
        self._dups: list[tuple[Individual, Individual]] = []
        self._phase = "seed"
        self.history: list[dict[str, float]] = []

    # ----------------------------------------------------------------- randomness
    @contextmanager
    def _deap_random(self) -> Iterator[None]:
        """Run DEAP operators on this strategy's private `random` state."""
        outer = random.getstate()
        random.setstate(self._random_state)
        try:
            yield
        finally:
            self._random_state = random.getstate()
            random.setstate(outer)

    # ----------------------------------------------------------------- protocol
    def ask(self) -> list[Request] | None:
        if self._phase == "seed":
            first = Individual(self.start)
            self.population = [first]
            self._pending = [first]
            return [Request(first.design())]
        if self._phase == "init":
            naca = self.population[0].record
            rest = [Individual(repair(self.start + self.sigma * self.rng.standard_normal(geometry.N_PARAMS),
                                      self.lower, self.upper))
                    for _ in range(self.population_size - 1)]
            for ind in rest:
                ind.parent = naca
            self.population += rest
            return self._requests(rest)
        while self.generation < self.generations:
            self.generation += 1
            self.population = self._offspring(self.population)
            todo = [ind for ind in self.population if not ind.fitness.valid]
            reqs = self._requests(todo)
            if reqs:
                return reqs
            self._log()
        return None

    def tell(self, requests: list[Request], records: list[EvaluationRecord]) -> None:
        for ind, rec in zip(self._pending, records):
            self.memo.setdefault(ind.key(), rec)
            self._assign(ind, rec)
        self.observe(records)
        if self._phase == "seed":
            self._phase = "init"
        elif self._phase == "init":
            self._phase = "generations"
            self._log()
        else:
            self._log()

    # ------------------------------------------------------------------ helpers
    def _assign(self, ind: Individual, rec: EvaluationRecord) -> None:
        ind.record = rec
        ind.fitness.values = (penalised_fitness(rec),)

    def _requests(self, todo: list[Individual]) -> list[Request]:
        """Requests for the individuals not evaluated yet (memoised designs reuse their record)."""
        self._pending = []
        for ind in todo:
            rec = self.memo.get(ind.key())
            if rec is not None:
                self._assign(ind, rec)
            else:
                self._pending.append(ind)
        # one request per distinct design (duplicates within a batch share its record)
        first: dict[bytes, Individual] = {}
        unique = []
        for ind in self._pending:
            if ind.key() not in first:
                first[ind.key()] = ind
                unique.append(ind)
        self._dups = [(ind, first[ind.key()]) for ind in self._pending if first[ind.key()] is not ind]
        self._pending = unique
        return [Request(ind.design(), start=ind.parent) for ind in unique]

    def _offspring(self, population: list[Individual]) -> list[Individual]:
        """eaSimple's selection + varAnd, with each child's warm-start parent recorded."""
        with self._deap_random():
            chosen = tools.selTournament(population, len(population), tournsize=self.tournsize)
            off = [_clone(ind) for ind in chosen]
            for ind, src in zip(off, chosen):
                ind.parent = src.record
            for i in range(1, len(off), 2):
                if random.random() < self.cxpb:
                    a, b = off[i - 1], off[i]
                    better = a.record if a.fitness.values <= b.fitness.values else b.record
                    tools.cxOnePoint(a, b)
                    for c in (a, b):
                        del c.fitness.values
                        c.parent, c.record = better, None
            for ind in off:
                if random.random() < self.mutpb:
                    tools.mutGaussian(ind, mu=0.0, sigma=self.sigma.tolist(), indpb=self.indpb)
                    del ind.fitness.values
                    ind.record = None
        for ind in off:
            ind[:] = repair(ind, self.lower, self.upper).tolist()
        return off

    def _log(self) -> None:
        for ind, src in self._dups:
            if src.record is not None and not ind.fitness.valid:
                self._assign(ind, src.record)
        self._dups = []
        fits = [ind.fitness.values[0] for ind in self.population if ind.fitness.valid]
        if fits:
            self.history.append({"generation": self.generation, "evaluated": len(fits),
                                 "best": float(min(fits)), "median": float(np.median(fits))})
