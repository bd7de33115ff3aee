"""The store of candidate solves (codesign.bench.store): keys that follow exactly what a solve depends
on, records served instead of solves, arrays re-solved from their recipe and checked, and the
scoring rule through a store giving the score it gives without one."""

from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import short_perching

from codesign import geometry
from codesign.bench import store
from codesign.bench.scoring import Scorer
from codesign.bench.store import SolveStore, StoredSolution, StoreMismatch, content, rule_key, solve_key


def test_rule_key_follows_what_changes_a_solve():
    base = short_perching()
    key = rule_key(base)
    # a value of the OCP, of the refinement or of the audit changes every solve's key
    from dataclasses import replace
    for change in (dict(h_max=base.ocp.h_max * 1.01), dict(mesh_max_intervals=base.score.mesh_max_intervals + 8)):
        assert rule_key(base.with_overrides(**change)) != key, change
    assert rule_key(replace(base, verify=replace(base.verify, local_error_max=2 * base.verify.local_error_max))) != key
    # the initial states (each solve's x0 is in its own key) and the keys that only choose among
    # solves do not
    assert rule_key(base.with_overrides(initial_states=[list(base.ocp.initial_states[0])])) == key
    assert rule_key(base.with_overrides(verify_candidates=1, reference_solves=1, homotopy_steps=2)) == key


def test_solve_key_depends_on_each_input():
    psi, x0 = np.asarray(geometry.NACA4412, float), np.arange(7.0)
    k = solve_key("warm", "r", "task", psi, x0, "s")
    others = [solve_key("cold", "r", "task", psi, x0, "s"), solve_key("warm", "r2", "task", psi, x0, "s"),
              solve_key("warm", "r", "reference", psi, x0, "s"), solve_key("warm", "r", "task", psi + 1e-15, x0, "s"),
              solve_key("warm", "r", "task", psi, x0 + 1e-12, "s"), solve_key("warm", "r", "task", psi, x0, "t")]
    assert len({k, *others}) == 7
    assert solve_key("warm", "r", "task", psi.copy(), x0.copy(), "s") == k


class _Counted:
    """A stand-in for one real solve (the store's contract is about calls, not physics): a
    solution of the short task's OCP with a chosen objective, counting its calls."""

    def __init__(self, sol, objective):
        self.sol, self.objective, self.calls = sol, objective, 0

    def __call__(self):
        from dataclasses import replace
        self.calls += 1
        return replace(self.sol, objective=self.objective, extras={})


@pytest.fixture(scope="module")
def one_solution(short_evaluator):
    W, _, _ = short_evaluator.design_maps(geometry.NACA4412)
    x0 = np.asarray(short_evaluator.task.ocp.initial_states[0], float)
    return short_evaluator.cold_candidates(W, x0)[0][0]


def test_a_stored_solve_is_served_and_its_arrays_resolved_from_the_recipe(tmp_path, one_solution):
    s = SolveStore(tmp_path)
    fn = _Counted(one_solution, 12.5)
    first = s.solve("perching", "k1", fn)
    assert fn.calls == 1 and first.extras[store.KEY] == "k1" and s.misses == 1
    again = SolveStore(tmp_path).solve("perching", "k1", fn)
    assert fn.calls == 1 and isinstance(again, StoredSolution)  # served: no solve
    assert (again.objective, again.terminal_cost, again.status) == (12.5, first.terminal_cost, first.status)
    assert np.array_equal(again.primal, one_solution.primal) and fn.calls == 2  # arrays: the recipe once
    assert np.array_equal(again.X, one_solution.X) and fn.calls == 2
    # a recipe that no longer gives its record is refused, naming the key
    changed = SolveStore(tmp_path).solve("perching", "k1", _Counted(one_solution, 13.0))
    with pytest.raises(StoreMismatch, match="store key k1"):
        changed.primal
    # kept arrays are loaded, not solved
    kept = _Counted(one_solution, 7.0)
    SolveStore(tmp_path).solve("perching", "k2", kept, keep=True)
    loaded = SolveStore(tmp_path).solve("perching", "k2", kept)
    assert np.array_equal(loaded.lam_g, one_solution.lam_g) and kept.calls == 1
    assert sorted(p.name for p in (tmp_path / "perching").rglob("*")
                  if p.is_file()) == ["k1.json", "k2.json", "k2.npz"]


def test_without_a_root_or_with_fresh_nothing_is_served(tmp_path, one_solution):
    fn = _Counted(one_solution, 1.0)
    none = SolveStore(None)
    none.solve("perching", "k", fn), none.solve("perching", "k", fn)
    assert fn.calls == 2 and none.misses == 2
    SolveStore(tmp_path).solve("perching", "k", fn)
    SolveStore(tmp_path, read=False).solve("perching", "k", _Counted(one_solution, 2.0))  # --fresh: replaced
    assert SolveStore(tmp_path).get("perching", "k")["solution"]["objective"] == 2.0


def test_content_leaves_out_times_only():
    a = {"scored": "today", "cpu_s": 1.0, "phi": 3.0, "states": [{"refined_cpu_s": 2.0, "objective": 5.0}],
         "store_counts": {"hits": 1}}
    b = {"scored": "tomorrow", "cpu_s": 9.0, "phi": 3.0, "states": [{"refined_cpu_s": 7.0, "objective": 5.0}],
         "store_counts": {"hits": 9}}
    assert content(a) == content(b) == {"phi": 3.0, "states": [{"objective": 5.0}]}
    assert content(a) != content({**b, "phi": 3.0000001})


def test_a_score_through_the_store_is_the_score_without_it(tmp_path, short_evaluator, perturbed_design):
    """The rule solved into an empty store (every call a solve: the rule as without a store),
    then from that store alone (no solve at all): the same score, apart from times (the cold
    starts and their audits; the homotopy's warm chain, the pooled candidates and the NeuralFoil
    stage go the same way, tests/test_pooled_score.py)."""
    kw = dict(reference=False, homotopy=False)
    filling = SolveStore(tmp_path)
    plain = Scorer(short_evaluator, store=filling).score(perturbed_design, **kw)
    assert filling.hits == 0 and filling.misses > 0
    served = SolveStore(tmp_path)
    again = Scorer(short_evaluator, store=served).score(perturbed_design, **kw)
    assert served.misses == 0 and served.hits == filling.misses
    dicts = [json.loads(json.dumps(content(s.to_dict()), default=float)) for s in (plain, again)]
    assert dicts[0] == dicts[1]
    assert [s.terminal_cost for s in again.solutions] == [s.terminal_cost for s in plain.solutions]
    # every file is a record of one key; winners keep their arrays
    files = list((tmp_path / short_evaluator.task.name).rglob("*.json"))
    assert files and all(json.loads(f.read_text())["key"] == f.stem for f in files)
    assert len(list((tmp_path / short_evaluator.task.name).rglob("*.npz"))) >= sum(
        s.winner is not None for s in plain.states)
