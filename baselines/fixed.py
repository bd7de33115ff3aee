"""Fixed: the reference NACA 4412 wing, unmodified (the paper's lower bound)."""

from __future__ import annotations

from codesign.evaluator import EvaluationRecord
from codesign.strategies import Request, Strategy


class FixedStrategy(Strategy):
    """Asks for the NACA 4412 design once, then stops."""

    deterministic = True

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self._asked = False

    def ask(self) -> list[Request] | None:
        if self._asked:
            return None
        self._asked = True
        return [Request(self.start.copy())]

    def tell(self, requests: list[Request], records: list[EvaluationRecord]) -> None:
        self.observe(records)
