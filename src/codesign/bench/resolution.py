"""The table's resolution: every Phi with its band, and ranks that declare ties (issue #25).

The terminal cost is a poorly conditioned read-out of a flat objective valley: local optima
whose OCP objectives differ by less than the mesh resolves can differ by 5-27 % in terminal
cost. So a Phi carries the range of what its near-optimal solutions give:

* **state band** - the winning candidate and every converged candidate whose objective is
  within epsilon (relative) of the winner's: the range [low, high] of their terminal costs;
* **cell band** - the mean over the states of the lows and of the highs (a state without a
  winner makes the band NaN, as it makes Phi NaN);
* **ranks** - per task, strategy A is ranked above B only when A's worst seed's band high is
  below B's best seed's band low; otherwise they tie. A strategy's rank is 1 + the number of
  strategies ranked above it, so tied strategies can share a rank (and the relation need not
  be transitive: A above C while B ties with both).

epsilon is the task file's `[score] band_objective_rtol`, fixed from a NACA 4412 study before
any strategy's cell was re-scored (reports/NOTES.md "The table's resolution"). Pure functions
over plain numbers and pandas frames: the scoring rule and the report both call them.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Iterable, Sequence

import numpy as np
import pandas as pd


@dataclass(frozen=True)
class Band:
    """The range of terminal costs a state's (or a cell's) near-optimal solutions give; `n`
    is the number of candidates in it (a cell: the fewest of its states')."""

    low: float
    high: float
    n: int

    @property
    def width(self) -> float:
        return self.high - self.low

    def to_dict(self) -> dict[str, Any]:
        ok = np.isfinite(self.low) and np.isfinite(self.high)
        return {"low": float(self.low) if ok else None, "high": float(self.high) if ok else None, "n": int(self.n)}


NO_BAND = Band(float("nan"), float("nan"), 0)


def state_band(candidates: Iterable[tuple[float, float]], winner: tuple[float, float] | None,
               epsilon: float) -> Band:
    """The band of one state: `candidates` are the converged candidates' (objective, terminal
    cost), `winner` the rule's pick (objective, terminal cost), or None (no band). A candidate
    is near-optimal when |J - J_winner| <= epsilon |J_winner|; the winner always is."""
    if winner is None or not all(np.isfinite(winner)):
        return NO_BAND
    if epsilon < 0:
        raise ValueError(f"epsilon must be non-negative, got {epsilon}")
    j_w, phi_w = winner
    near = [(j, phi) for j, phi in candidates
            if np.isfinite(j) and np.isfinite(phi) and abs(j - j_w) <= epsilon * abs(j_w)]
    costs = [phi_w] + [phi for _, phi in near]
    n = len(near) + (0 if (j_w, phi_w) in near else 1)  # the winner is usually one of the candidates
    return Band(float(min(costs)), float(max(costs)), n)


def cell_band(states: Sequence[Band]) -> Band:
    """The cell's band: the means of the states' lows and highs (NaN unless every state has one)."""
    if not states or any(s.n == 0 for s in states):
        return NO_BAND
    return Band(float(np.mean([s.low for s in states])), float(np.mean([s.high for s in states])),
                min(s.n for s in states))


def score_state_band(state: dict[str, Any], epsilon: float) -> Band:
    """`state_band` of one state of a score's dict (`scoring.StateScore.to_dict`: its winner's
    objective and terminal cost, its candidates with theirs).

    Since issue #37 the winner's terminal cost is its refined solution's (on its own mesh) while
    the candidates are task-mesh solves: nearness is then measured on the task mesh, against the
    winning candidate's own objective there (``candidate_objective``), and the winning
    candidate's unrefined terminal cost is not in the band (its refined one is)."""
    j, phi = state.get("objective"), state.get("terminal_cost")
    if j is None or phi is None:
        return NO_BAND
    cands = [(c["objective"], c["terminal_cost"]) for k, c in enumerate(state.get("candidates") or [])
             if c.get("converged") and c.get("objective") is not None and c.get("terminal_cost") is not None
             and not (k == state.get("winner") and state.get("candidate_objective") is not None)]
    j_near = state.get("candidate_objective")
    return state_band(cands, (float(j if j_near is None else j_near), float(phi)), epsilon)


def score_band(states: Sequence[dict[str, Any]] | None, epsilon: float) -> Band:
    """The cell band of a score's states (dicts, as in score.json); NO_BAND without states."""
    return cell_band([score_state_band(s, epsilon) for s in states]) if states else NO_BAND


def rank_table(frame: pd.DataFrame) -> pd.DataFrame:
    """Ranks with ties over one task's seeds. `frame`: one row per (strategy, seed) with columns
    strategy, low, high (the seed's cell band); rows with a NaN band are left out. Returns one
    row per strategy (index), sorted by rank then best low: rank, low (its best seed's band
    low), high (its worst seed's band high), above (strategies ranked below it, sorted), tied
    (strategies it ties with, sorted)."""
    have = frame.dropna(subset=["low", "high"])
    g = have.groupby("strategy").agg(low=("low", "min"), high=("high", "max"))
    names = list(g.index)
    below = {a: sorted(b for b in names if b != a and g.at[a, "high"] < g.at[b, "low"]) for a in names}
    above_count = {b: sum(b in below[a] for a in names) for b in names}
    rows = [{"strategy": a, "rank": 1 + above_count[a], "low": g.at[a, "low"], "high": g.at[a, "high"],
             "above": below[a],
             "tied": sorted(b for b in names if b != a and b not in below[a] and a not in below[b])}
            for a in names]
    out = pd.DataFrame(rows, columns=["strategy", "rank", "low", "high", "above", "tied"])
    return out.sort_values(["rank", "low"]).set_index("strategy")


def resolved_pairs(ranks: pd.DataFrame) -> tuple[list[tuple[str, str]], list[tuple[str, str]]]:
    """(resolved, unresolved) pairs of a `rank_table`: (A, B) with A ranked above B, and the
    tied pairs (A, B) with A before B in the table's order."""
    order = list(ranks.index)
    resolved = [(a, b) for a in order for b in order if b in ranks.at[a, "above"]]
    tied = [(a, b) for i, a in enumerate(order) for b in order[i + 1:] if b in ranks.at[a, "tied"]]
    return resolved, tied
