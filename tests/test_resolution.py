"""Bands and ranks with ties (`codesign.bench.resolution`, issue #25) on synthetic candidates whose
answers are known by hand."""

from __future__ import annotations

import math

import pandas as pd
import pytest

from codesign.bench import resolution as rs


def test_a_state_band_takes_the_candidates_within_epsilon_of_the_winner():
    # winner J = 1000, Phi 20; 1000.05 is within 1e-4 (0.05 <= 0.1), 1000.2 is not; NaN is skipped
    cands = [(1000.0, 20.0), (1000.05, 18.5), (1000.2, 25.0), (999.95, 21.0), (float("nan"), 1.0)]
    b = rs.state_band(cands, (1000.0, 20.0), 1e-4)
    assert (b.low, b.high, b.n) == (18.5, 21.0, 3)
    # epsilon 0: the winner alone (and an exact tie in objective)
    assert rs.state_band(cands, (1000.0, 20.0), 0.0) == rs.Band(20.0, 20.0, 1)


def test_a_state_with_one_candidate_has_a_band_of_width_zero():
    b = rs.state_band([(500.0, 17.25)], (500.0, 17.25), 1e-3)
    assert (b.low, b.high, b.n, b.width) == (17.25, 17.25, 1, 0.0)


def test_no_winner_no_band_and_a_cell_band_is_the_mean_of_the_states():
    assert rs.state_band([(1.0, 2.0)], None, 1e-3).n == 0
    with pytest.raises(ValueError, match="non-negative"):
        rs.state_band([], (1.0, 2.0), -1.0)
    cell = rs.cell_band([rs.Band(10.0, 12.0, 2), rs.Band(20.0, 20.0, 1)])
    assert (cell.low, cell.high, cell.n) == (15.0, 16.0, 1)
    assert math.isnan(rs.cell_band([rs.Band(10.0, 12.0, 2), rs.NO_BAND]).low)
    assert rs.cell_band([]).to_dict() == {"low": None, "high": None, "n": 0}


def test_a_band_from_a_score_dict_reads_the_winner_and_the_converged_candidates():
    state = {"objective": 100.0, "terminal_cost": 10.0, "candidates": [
        {"converged": True, "objective": 100.0, "terminal_cost": 10.0},
        {"converged": True, "objective": 100.005, "terminal_cost": 12.0},
        {"converged": False, "objective": None, "terminal_cost": None},
        {"converged": True, "objective": 101.0, "terminal_cost": 5.0}]}
    assert rs.score_state_band(state, 1e-4) == rs.Band(10.0, 12.0, 2)
    assert rs.score_band([state, state], 1e-4) == rs.Band(10.0, 12.0, 2)
    assert rs.score_state_band({"objective": None, "terminal_cost": None}, 1e-4).n == 0


def _frame(rows):
    return pd.DataFrame(rows, columns=["strategy", "seed", "low", "high"])


def test_a_strict_order_ranks_one_two_three():
    t = rs.rank_table(_frame([("a", 0, 1.0, 2.0), ("b", 0, 3.0, 4.0), ("b", 1, 2.5, 3.5), ("c", 0, 5.0, 6.0)]))
    assert list(t.index) == ["a", "b", "c"] and list(t["rank"]) == [1, 2, 3]
    assert t.at["a", "above"] == ["b", "c"] and t.at["b", "tied"] == []
    # b's band over seeds: its best seed's low, its worst seed's high
    assert (t.at["b", "low"], t.at["b", "high"]) == (2.5, 4.0)
    resolved, tied = rs.resolved_pairs(t)
    assert resolved == [("a", "b"), ("a", "c"), ("b", "c")] and tied == []


def test_overlapping_bands_tie_and_share_a_rank_and_ties_need_not_be_transitive():
    # a [1, 2] and b [1.8, 3] overlap: tied; c [2.5, 4] is below a but overlaps b
    t = rs.rank_table(_frame([("a", 0, 1.0, 2.0), ("b", 0, 1.8, 3.0), ("c", 0, 2.5, 4.0)]))
    assert dict(t["rank"]) == {"a": 1, "b": 1, "c": 2}
    assert t.at["a", "tied"] == ["b"] and t.at["b", "tied"] == ["a", "c"] and t.at["a", "above"] == ["c"]
    resolved, tied = rs.resolved_pairs(t)
    assert resolved == [("a", "c")] and sorted(tied) == [("a", "b"), ("b", "c")]


def test_touching_bands_tie_and_a_seed_without_a_band_is_left_out():
    t = rs.rank_table(_frame([("a", 0, 1.0, 2.0), ("b", 0, 2.0, 3.0), ("b", 1, float("nan"), float("nan"))]))
    assert dict(t["rank"]) == {"a": 1, "b": 1}
    # one seed of b much worse: a's worst high 2 is below b's best low 2.5 only without the overlap
    t = rs.rank_table(_frame([("a", 0, 1.0, 2.0), ("a", 1, 1.5, 2.6), ("b", 0, 2.5, 3.0)]))
    assert dict(t["rank"]) == {"a": 1, "b": 1}
