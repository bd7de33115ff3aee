"""The scoring rule (codesign.bench.scoring) on the short task (the bench's pooled score: test_pooled_score.py)."""

from __future__ import annotations

import numpy as np
import pytest

from codesign import geometry
from codesign.bench import journal
from codesign.bench.scoring import COLD, STANDALONE, Scorer, homotopy_designs


@pytest.fixture(scope="module")
def scorer(short_task):
    """The rule with its refined candidates on (issue #25; the short task leaves them off) and the
    reference stage's settings (`SHORT_REFERENCE`'s screening fit, NeuralFoil's smallest network,
    one NeuralFoil solve per state; `score(reference=False)` leaves the stage out). No store:
    the tests that replace a solve or an audit by a stand-in use it."""
    from conftest import SHORT_REFERENCE

    from codesign.evaluator import Evaluator

    return Scorer(Evaluator(short_task.with_overrides(refined_candidates=True, **SHORT_REFERENCE,
                                                      model_size="xxsmall", reference_solves=1)))


@pytest.fixture(scope="module")
def stored(scorer, tmp_path_factory):
    """`scorer` solving through a store of candidate solves (`codesign.bench.store`): the reference
    stage's test scores the far design again and gets its task stage from the store (a score
    through the store is the score without it: test_store.py)."""
    from codesign.bench.store import SolveStore

    return Scorer(scorer.ev, scorer.verifier, store=SolveStore(tmp_path_factory.mktemp("store")))


@pytest.fixture(scope="module")
def far_design():
    """A design well away from NACA 4412 (inside the box), so cold and homotopy starts differ."""
    d = geometry.NACA4412.copy()
    d[:8] *= 1.25
    d[8:16] *= 0.8
    return geometry.validate_design(d)


def test_homotopy_designs_walk_the_straight_line():
    a, b = geometry.NACA4412, geometry.NACA4412 + 0.01
    path = homotopy_designs(a, b, 4)
    assert len(path) == 4 and np.array_equal(path[-1], b)
    np.testing.assert_allclose(path[1], a + 0.5 * (b - a), rtol=0, atol=1e-15)
    assert homotopy_designs(a, b, 0) == []


def _check_rule(state, verify_candidates):
    """The rule's invariants on one state's candidates (issue #37: refined to tolerance, audited in
    turn, one per local solution; the first resolved wins, else no winner)."""
    good = sorted((c for c in state.candidates if c.solution.success), key=lambda c: c.solution.objective)
    audited = [c for c in good if c.audited]
    firsts = [c for c in good if c.same_as is None]
    assert audited == firsts[: len(audited)] and len(audited) <= verify_candidates  # lowest objective first
    assert all(c.resolution is not None and c.resolved is not None for c in audited)
    if state.verified:
        w = state.candidates[state.winner]
        assert w.passed and state.solution is w.resolved and all(not c.passed for c in audited if c is not w)
        assert audited[-1] is w  # auditing stopped at the first pass
        assert w.resolution["local_error_max"] <= 1e-3 and w.resolution["resolved"]
    else:
        assert state.winner is None and state.solution is None and state.reason.startswith(f"state {state.index + 1}")
        assert all(c.passed is False for c in audited) and len(audited) == min(verify_candidates, len(firsts))


@pytest.fixture(scope="module")
def far_progress() -> list[str]:
    """The progress lines the far design's score printed (`far_score`)."""
    return []


@pytest.fixture(scope="module")
def far_score(stored, far_design, far_progress):
    """The far design scored by the rule on the short task (no reference stage), its progress
    lines kept in `far_progress`."""
    stored.progress = far_progress.append
    try:
        return stored.score(far_design, reference=False)
    finally:
        stored.progress = None


def test_score_follows_the_rule(far_score, far_design, scorer):
    sc = far_score
    k = scorer.task.score.verify_candidates
    assert [c.source for c in sc.states[0].candidates][:2] == list(COLD)
    assert any(c.source == "homotopy" for c in sc.states[0].candidates)
    for s in sc.states:
        _check_rule(s, k)
    assert sc.phi == pytest.approx(np.mean([s.solution.terminal_cost for s in sc.states]), rel=1e-12)
    # the cold-only value is the Evaluator's own cold evaluation (same starts, same pick)
    cold = scorer.ev.evaluate(far_design, use_cache=False)
    assert sc.phi_of(COLD) == pytest.approx(cold.cost, rel=1e-9)
    d = sc.to_dict()
    assert d["phi_standalone"] == pytest.approx(sc.phi_of(STANDALONE)) and d["phi_own"] is None
    rec = sc.record()
    assert rec.mode == "score" and rec.cost == sc.phi and [s.path for s in rec.states] == \
        [s.candidates[s.winner].source for s in sc.states]
    assert d["unverified"] == [] and d["verified"]
    assert journal.record_from_json(journal.record_to_json(rec)).cold_cost == pytest.approx(sc.phi_of(COLD))


def test_an_optimum_the_fine_mesh_finds_is_a_candidate_never_a_failure(far_score, scorer, far_design, monkeypatch):
    """Issue #25, item 2: every state's winner was continued on the 2x mesh and brought back
    (recorded); a coarsened point that is a new local solution joins the candidates as
    "refined" and wins when its objective is lower; the same solution is not added twice.
    (The coarsened solves are stand-ins here: the winner's trajectory with another objective.)"""
    import dataclasses
    from codesign.bench.scoring import StateScore
    for st in far_score.states:
        assert st.refined is not None and st.refined["fine"]["converged"]
        added = [c for c in st.candidates if c.source == "refined"]
        assert len(added) == int(st.refined["added"])  # on this coarse mesh the fine one may find another optimum
    d = far_score.to_dict()
    assert d["states"][0]["refined"]["coarsened"]["converged"] and d["phi_band"]["n"] >= 1
    assert d["phi_band"]["low"] <= d["phi"] <= d["phi_band"]["high"]
    base = far_score.states[0]
    w = base.candidates[base.winner].solution  # the winner on the task mesh, where a coarsened solve lands

    def refined_with(sol):
        monkeypatch.setattr(scorer.verifier, "coarsened_solve", lambda W, fine: sol)
        return scorer._refined(0, far_design, far_score.W, StateScore(0, list(base.candidates), base.winner, base.verified))

    lower = refined_with(dataclasses.replace(w, objective=w.objective * (1 - 1e-3), terminal_cost=0.9 * w.terminal_cost))
    assert lower.refined["added"] and lower.candidates[-1].source == "refined"
    # it wins, and counts by its own refinement and audit (issue #37): its refined solution is the state's
    assert lower.candidates[lower.winner].source == "refined" and lower.verified
    assert lower.solution is lower.candidates[lower.winner].resolved
    higher = refined_with(dataclasses.replace(w, objective=w.objective * (1 + 1e-3), terminal_cost=1.1 * w.terminal_cost))
    assert higher.refined["added"] and higher.solution is base.solution
    same = refined_with(w)
    assert not same.refined["added"] and len(same.candidates) == len(base.candidates)


def test_the_homotopy_reaches_the_design_from_naca(scorer, far_design):
    starts = scorer.homotopy(far_design)
    W, _, _ = scorer.ev.design_maps(far_design)
    for s in starts:
        assert s is not None and s.success
        again = scorer.ev.ocp.solve(W, s.x0, s, warm=True)  # already a solution at the design
        assert again.success and again.objective == pytest.approx(s.objective, rel=1e-6)


def test_own_and_pool_candidates_are_resolved_at_the_design(scorer, far_design, naca_record):
    sc = scorer.score(far_design, own=naca_record.solutions, cold=False, homotopy=False,
                      pool=[("pool:x", naca_record.solutions)], reference=False)
    for s in sc.states:
        assert [c.source for c in s.candidates][:2] == ["own", "pool:x"]
        assert {c.source for c in s.candidates[2:]} <= {"refined"}  # an optimum the 2x mesh found (issue #25)
        for c in s.candidates[:2]:  # warm from NACA 4412's solution, re-solved for this design
            assert c.solution.success and c.solution.objective != pytest.approx(
                naca_record.states[s.index].objective, rel=1e-6)


def test_a_design_outside_the_box_is_refused_before_any_solve(scorer):
    d = geometry.NACA4412.copy()
    d[geometry.TE_INDEX] = 0.02
    with pytest.raises(geometry.DesignError, match="te_thickness_max"):
        scorer.score(d)


def test_progress_lines_name_each_state_as_it_is_decided(far_score, far_progress, short_evaluator):
    """`Scorer(progress=...)` (what `codesign evaluate` shows on a terminal): one line after
    the homotopy, then one per state in order with its cost, source and audit."""
    lines, score = far_progress, far_score
    n = short_evaluator.task.n_states
    assert lines[0].startswith("design homotopy from NACA 4412: ") and len(lines) == 1 + n
    for i, (line, s) in enumerate(zip(lines[1:], score.states)):
        assert line.startswith(f"state {i + 1}/{n}: terminal cost {s.solution.terminal_cost:.2f}")
        assert f"from {s.candidates[s.winner].source}" in line


# ------------------------------------------------------------------ the reference stage
def test_distinct_keeps_the_first_of_each_local_solution(naca_record):
    from codesign.bench.scoring import Candidate, distinct

    a, b = naca_record.solutions
    same = type(a)(**{**a.__dict__, "objective": a.objective * (1 + 1e-12), "extras": {}})
    out = distinct([Candidate("x", a), Candidate("y", same), Candidate("z", b)])
    assert [c.source for c in out] == ["x", "z"]


def test_the_reference_stage_scores_under_neuralfoil(stored, far_design, far_score):
    """The reference stage (module docstring of codesign.bench.scoring): every distinct converged task
    candidate screened, the best `reference_solves` solved under NeuralFoil, the lowest audited
    objective wins; Phi_reference is the mean terminal cost of those winners, with the gap.
    NeuralFoil's smallest network here (the rule is the same at any size; each of its solves is
    refined to tolerance under it, issue #37): 85 against 263 CPU s for xxxlarge and 2 solves.
    The task stage is `far_score`'s, served by the store."""
    from codesign.bench.scoring import distinct

    ev = stored.ev
    sc = stored.score(far_design)
    assert sc.phi == far_score.phi and [s.winner for s in sc.states] == [s.winner for s in far_score.states]
    assert sc.reference_states is not None and len(sc.reference_states) == len(sc.states)
    for task_state, ref_state in zip(sc.states, sc.reference_states):
        starts = distinct([c for c in task_state.candidates if c.solution.success])
        assert len(ref_state.screened) == len(starts)
        assert [s["source"] for s in ref_state.screened] == [c.source for c in starts]
        assert len(ref_state.candidates) == 1
        screened = sorted((s for s in ref_state.screened if s["converged"]), key=lambda s: s["objective"])
        assert ref_state.candidates[0].screened["objective"] == pytest.approx(screened[0]["objective"], rel=1e-12)
        for c in ref_state.candidates:
            assert c.solution.extras["model"] == "reference"
            assert ev.model_ocp.mismatch(ev.wing_models(far_design)["reference"], c.solution) < 1e-6
        _check_rule(ref_state, ev.task.score.verify_candidates)
    assert sc.phi_reference == pytest.approx(np.mean([s.solution.terminal_cost for s in sc.reference_states]))
    assert sc.reference_gap == pytest.approx(sc.phi_reference / sc.phi - 1)
    d = sc.to_dict()
    assert d["phi_reference"] == pytest.approx(sc.phi_reference) and "rule" in d["reference"]
    assert d["reference"]["screen"]["degree"] == [40, 12] and len(d["reference"]["states"]) == 2
    # without the stage (the short task's default) there is no reference number
    plain = far_score
    assert plain.reference_states is None and "phi_reference" not in plain.to_dict()


def _synthetic_state(scorer, monkeypatch, naca_record, passes: dict[str, bool]):
    """One state's pick over synthetic candidates (objectives 10, 11, 12, ..., in `passes`' order;
    a twin of the first at the same objective) whose audits after refinement resolve as `passes`
    says: the rule alone, without solves."""
    import dataclasses

    from codesign.inner.refinement import Refinement
    from codesign.bench.scoring import Candidate
    from codesign.inner.verify import StateAudit

    base = naca_record.solutions[0]
    sols = {src: dataclasses.replace(base, objective=10.0 + k, terminal_cost=100.0 + k) for k, src in enumerate(passes)}
    cands = [Candidate(src, s) for src, s in sols.items()]
    first = next(iter(sols))
    cands.append(Candidate("twin", dataclasses.replace(sols[first])))
    seen = []

    def resolve(index, design, W, sol, rule, model="task"):
        src = next(s for s, v in sols.items() if v is sol)
        seen.append(src)
        refined = dataclasses.replace(sol, terminal_cost=sol.terminal_cost + 0.5)  # what the refined mesh gives
        a = StateAudit(index, "Solve_Succeeded", refined.terminal_cost, local_error_max=5e-4 if passes[src] else 2e-2,
                       local_error_worst_time=0.04, replay_change=0.0, refined_change=0.0, resolved=passes[src],
                       refinement={"resolved": passes[src], "reason": None if passes[src] else
                                   "local error 0.02 > 0.001 at t = 0.040 s (thetadot) after 4 refinement passes (the cap)"})
        return Refinement(refined, np.ones(3), passes[src], a.refinement["reason"]), a

    monkeypatch.setattr(scorer.verifier, "resolve", resolve)
    return scorer._pick(0, geometry.NACA4412, naca_record.W, cands), seen


def test_a_lower_objective_unverified_candidate_loses_to_a_verified_one(scorer, monkeypatch, naca_record):
    state, seen = _synthetic_state(scorer, monkeypatch, naca_record, {"a": False, "b": True, "c": True})
    assert seen == ["a", "b"]  # lowest objective first, the twin of "a" not audited again, stopped at the first pass
    assert state.verified and state.candidates[state.winner].source == "b"
    assert state.solution.terminal_cost == 101.5  # the refined solution's, not the candidate's own 101
    twin = next(c for c in state.candidates if c.source == "twin")
    assert twin.same_as == "a" and not twin.audited
    d = state.to_dict()
    assert d["winner"] == 1 and d["candidate_objective"] == 11.0 and d["terminal_cost"] == 101.5


def test_a_state_without_a_verified_candidate_has_no_winner_and_the_design_no_phi(scorer, monkeypatch, naca_record):
    from codesign.bench.scoring import Score

    state, seen = _synthetic_state(scorer, monkeypatch, naca_record, {"a": False, "b": False, "c": False, "d": True})
    assert seen == ["a", "b", "c"]  # verify_candidates = 3: "d" is never audited, so it cannot win
    assert state.winner is None and not state.verified and state.solution is None
    # the lowest-objective candidate's reason
    assert state.reason == "state 1: local error 0.02 > 0.001 at t = 0.040 s (thetadot) after 4 refinement passes (the cap)"
    score = Score("perching", "x", geometry.NACA4412, naca_record.W, np.zeros(2), {}, [state], 1.0, 8, 3)
    assert np.isnan(score.phi) and score.unverified() == [state.reason]
    assert score.solutions[0] is state.best.solution  # an unverified start for the pool, never a cost
    rec = score.record()
    assert not rec.ok and np.isnan(rec.cost) and rec.states[0].status == f"unverified: {state.reason}"
    d = score.to_dict()
    assert d["phi"] is None and not d["verified"] and d["unverified"] == [state.reason]


def test_a_start_on_another_mesh_is_mapped_onto_the_task_mesh(scorer, far_score, far_design):
    """Issue #37, item 4: a refined winner (on its own mesh) as a start of another design's
    candidate: interpolated in time onto the task mesh (`ocp.transfer_start`) and re-solved."""
    refined = far_score.states[0].solution
    assert len(refined.h) != scorer.ev.ocp.M  # the winner lives on a refined mesh
    got = scorer._warm(far_score.design, far_score.W, refined.x0, refined)
    assert got.success and len(got.h) == scorer.ev.ocp.M
    same = far_score.states[0].candidates[far_score.states[0].winner].solution  # its own task-mesh candidate
    assert got.objective == pytest.approx(same.objective, rel=1e-3)
