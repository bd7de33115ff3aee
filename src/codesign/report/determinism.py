"""The Determinism section of results.md: which of the strategies run here are deterministic (each runs
once, seed 0), and a link to the check that repeated runs agree.

Reads the strategies of the runs (`rundata.strategies_in`, `rundata.DETERMINISTIC`) and whether
`<out>/determinism.md` exists.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from .rundata import DETERMINISTIC, strategies_in


def determinism_lines(out: Path, runs: list[dict[str, Any]]) -> list[str]:
    """One line: which of the strategies run here are deterministic, and the determinism check if there is one."""
    present = set(strategies_in(runs))
    det = [s for s in DETERMINISTIC if s in present]
    names = (", ".join(det[:-1]) + f" and {det[-1]}" if len(det) > 1 else "".join(det)).capitalize()
    check = out / "determinism.md"
    link = f" The check that repeated runs agree: [{check.name}]({check.name})." if check.is_file() else ""
    what = (f"{names} {'are' if len(det) > 1 else 'is'} deterministic (the seed is unused): each runs once, seed 0; "
            "the others run several seeds (the stochastic ones; the nested family from a seeded start, NACA 4412 "
            "perturbed by 1e-3 of the search spread, seed 0 NACA 4412 itself)." if det else "Every strategy here "
            "runs several seeds.")
    return ["## Determinism", "", what + link, ""]
