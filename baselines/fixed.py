"""Fixed: the reference NACA 4412 wing, unmodified (the paper's lower bound).

Its one evaluation is cut like any other when the budget ends first (the runner's CPU
allowance: charged, never told); its design is NACA 4412 all the same, and `best()` reports it
(the runner's scoring rule solves its OCPs, off the clock, like every final design's)."""

from __future__ import annotations

import numpy as np

from codesign.evaluator import EvaluationRecord
from codesign.strategies import Request, Strategy


class FixedStrategy(Strategy):
    """Asks for the NACA 4412 design once, then stops."""

    deterministic = True

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self._asked = False
        self._told = False

    def ask(self) -> list[Request] | None:
        if self._asked:
            return None
        self._asked = True
        return [Request(self.start.copy())]

    def tell(self, requests: list[Request], records: list[EvaluationRecord]) -> None:
        self.observe(records)
        self._told = self._told or bool(records)

    def best(self) -> np.ndarray | None:
        """NACA 4412 when its evaluation is converged and feasible, or when the budget ended
        before its record came back (its design known all the same); else None."""
        if self.best_record is None and self._asked and not self._told:
            return self.start.copy()
        return super().best()
