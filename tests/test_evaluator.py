"""Tests of codesign.evaluator on a short perching task (N = 12, two initial states)."""

from __future__ import annotations

import json
import time

import numpy as np
import pytest

from codesign import geometry
from codesign.aero import surrogate as sg
from codesign.evaluator import BUDGET_CUT, Evaluator
from codesign.inner.ocp import SUCCESS, GliderOCP, WarmStop, refine_primal
from codesign.bench.runner import status_of

from conftest import PERCHING_STATES, short_perching

CONSTRAINT_KEYS = {"confidence_mean", "confidence_min", "lift_to_drag_mean", "lift_to_drag_min",
                   "thickness_margin_min", "te_thickness", "max_violation"}


@pytest.fixture(scope="module")
def failing_evaluator():
    """Every IPOPT solve stops after one iteration."""
    return Evaluator(short_perching(max_iter=1))


@pytest.fixture(scope="module")
def failed_record(failing_evaluator):
    return failing_evaluator.evaluate(geometry.NACA4412)


def envelope_nodes_by_hand(env) -> tuple[np.ndarray, np.ndarray]:
    """Chebyshev-Gauss tensor grid: alpha linear in degrees, Re linear in log10 Re."""
    ca = np.cos((2 * np.arange(env.n_alpha) + 1) * np.pi / (2 * env.n_alpha))
    cr = np.cos((2 * np.arange(env.n_re) + 1) * np.pi / (2 * env.n_re))
    alpha = 0.5 * (env.alpha_min_deg + env.alpha_max_deg) + 0.5 * (env.alpha_max_deg - env.alpha_min_deg) * ca
    lo, hi = np.log10(env.re_min), np.log10(env.re_max)
    re = 10.0 ** (0.5 * (lo + hi) + 0.5 * (hi - lo) * cr)
    A, R = np.meshgrid(alpha, re, indexing="ij")
    return A.ravel(), R.ravel()


# ------------------------------------------------------------------------------ records
def test_record_fields(naca_record, short_task):
    r = naca_record
    assert r.task == "perching" and r.fingerprint == short_task.fingerprint()
    assert r.design == geometry.NACA4412.tolist()
    assert r.mode == "cold" and r.error is None
    assert len(r.states) == len(r.costs) == len(r.converged) == len(PERCHING_STATES)
    assert [s.index for s in r.states] == list(range(len(PERCHING_STATES)))
    assert all(r.converged) and bool(r.ok) is True and r.feasible is True
    assert all(s.status in SUCCESS for s in r.states)
    assert all(s.path in ("glide", "continuation") for s in r.states)
    assert np.all(np.isfinite(r.costs))
    assert r.cost == pytest.approx(float(np.mean(r.costs)), rel=1e-13)
    assert set(r.constraints) == CONSTRAINT_KEYS
    assert len(r.g) == 11 and r.constraints["max_violation"] == 0.0
    assert r.W.shape == (short_task.surrogate.n_coefficients,)
    assert 0 < r.cpu_fit_s <= r.cpu_s
    Q, xt = np.asarray(short_task.ocp.Q), np.asarray(short_task.ocp.x_target)
    for s, sol, x0 in zip(r.states, r.solutions, PERCHING_STATES):
        assert sol.success and s.converged
        np.testing.assert_array_equal(sol.X[0], x0)
        # each state's cost is the terminal cost ||X_N - x_target||^2_Q of its trajectory
        assert s.cost == pytest.approx(float(np.sum(Q * (sol.X[-1] - xt) ** 2)), rel=1e-10)
        assert s.duration == pytest.approx(sol.duration) and s.iterations == sol.iterations
        assert s.objective >= s.cost


def test_cold_path_is_best_of_glide_and_continuation(short_evaluator, naca_record, short_task):
    """Re-derive the cold rule with the OCPs directly: each start (the glide; the flat-plate
    solution, design-free) solved on the coarse mesh, then from its interpolation on the
    task's mesh (mesh sequencing); the record keeps the lower terminal cost."""
    o = short_task.ocp
    coarse = GliderOCP(short_task.with_overrides(segments=o.segments // 2, cold_levels=1,
                                                 duration_guess=o.duration_guess))
    fine = short_evaluator.ocp
    W = naca_record.W
    W_fp = sg.fit_flat_plate(short_task.envelope, short_task.surrogate).ravel()

    def sequenced(start):
        first = coarse.solve(W, x0, start)
        assert first.success
        return fine.solve(W, x0, fine.fill_lifted(refine_primal(coarse, fine, first.primal), W))

    for s, x0 in zip(naca_record.states, PERCHING_STATES):
        x0 = np.array(x0)
        cands = {"glide": sequenced(None)}
        fp = coarse.solve(W_fp, x0, None)
        if fp.success:
            cands["continuation"] = sequenced(fp.primal)
        good = {k: v.terminal_cost for k, v in cands.items() if v.success}
        assert good, "no cold start converged"
        best = min(good, key=good.get)
        assert s.path == best
        assert s.cost == pytest.approx(good[best], rel=1e-9)


def test_constraints_against_neuralfoil(naca_record, short_task):
    """The constraint report against the real `neuralfoil` package on the envelope nodes."""
    import neuralfoil as nf

    d = geometry.NACA4412
    kulfan = {"upper_weights": d[:8], "lower_weights": d[8:16],
              "leading_edge_weight": float(d[16]), "TE_thickness": float(d[17])}
    alpha, re = envelope_nodes_by_hand(short_task.envelope)
    out = nf.get_aero_from_kulfan_parameters(kulfan, alpha, re, model_size=short_task.surrogate.model_size)
    conf = np.asarray(out["analysis_confidence"])
    ld = np.asarray(out["CL"]) / np.asarray(out["CD"])
    c, cs = naca_record.constraints, short_task.constraints
    assert c["confidence_mean"] == pytest.approx(conf.mean(), abs=1e-8)
    assert c["lift_to_drag_mean"] == pytest.approx(ld.mean(), abs=1e-8)
    assert c["confidence_min"] == pytest.approx(conf.min(), abs=1e-8)
    assert c["lift_to_drag_min"] == pytest.approx(ld.min(), abs=1e-8)
    margin = d[:8] - d[8:16] - cs.thickness_min
    assert c["thickness_margin_min"] == pytest.approx(margin.min(), abs=1e-12)
    assert c["te_thickness"] == d[17]
    g = np.concatenate([[cs.confidence_min - conf.mean(), cs.lift_to_drag_min - ld.mean()], -margin, [-d[17]]])
    np.testing.assert_allclose(naca_record.g, g, atol=1e-8)
    assert naca_record.feasible == bool(np.all(g <= 0)) is True


# -------------------------------------------------------------------------- cache, warm
def test_cache_returns_same_record(short_evaluator, naca_record):
    n = short_evaluator.n_evaluations
    t0 = time.process_time()
    again = short_evaluator.evaluate(geometry.NACA4412)
    as_list = short_evaluator.evaluate(geometry.NACA4412.tolist())
    as_kulfan = short_evaluator.evaluate(geometry.to_kulfan_dict(geometry.NACA4412))
    assert time.process_time() - t0 < 0.05
    assert again is naca_record and as_list is naca_record and as_kulfan is naca_record
    assert short_evaluator.n_evaluations == n


def test_uncached_cold_evaluation_is_deterministic(short_evaluator, naca_record):
    fresh = short_evaluator.evaluate(geometry.NACA4412, use_cache=False)
    assert fresh is not naca_record
    assert fresh.costs == naca_record.costs
    assert [s.path for s in fresh.states] == [s.path for s in naca_record.states]
    assert short_evaluator.evaluate(geometry.NACA4412) is naca_record  # cache untouched


def test_cpu_allowance_cuts_the_evaluation_before_its_solves(short_evaluator, naca_record, perturbed_design):
    """`max_cpu_s` (the runner's budget left): no OCP solve starts once it is used. With none
    left, the fit and g are computed and every state is recorded unsolved (BUDGET_CUT): a
    failure, never a cost, not cached; a warm request is cut the same way. An allowance that is
    never reached changes nothing."""
    cut = short_evaluator.evaluate(perturbed_design, use_cache=False, max_cpu_s=0.0)
    assert cut.budget_cut and not cut.ok and np.isnan(cut.cost) and cut.solutions == [None, None]
    assert [s.status for s in cut.states] == [BUDGET_CUT] * len(PERCHING_STATES)
    assert status_of(cut) == "failed"
    full = short_evaluator.evaluate(perturbed_design)  # the cut record was not cached
    assert full.ok and not full.budget_cut and full.g == cut.g and full.feasible == cut.feasible
    assert short_evaluator.evaluate(perturbed_design, max_cpu_s=0.0) is full  # a cache hit costs nothing
    warm = short_evaluator.evaluate(perturbed_design, start=naca_record, max_cpu_s=0.0)
    assert warm.budget_cut and [s.path for s in warm.states] == ["cut"] * len(PERCHING_STATES)
    roomy = short_evaluator.evaluate(perturbed_design, use_cache=False, max_cpu_s=1e6)
    assert roomy.ok and roomy.costs == full.costs and not roomy.budget_cut
    assert short_evaluator._deadline == np.inf  # the allowance ends with its call


def test_an_allowance_ending_inside_a_solve_stops_ipopt_there(short_evaluator, naca_record, perturbed_design):
    """The inner OCP's deadline (`GliderOCP.set_deadline`, IPOPT's iteration callback): a solve
    started with its deadline passed stops after its first iteration ("User_Requested_Stop"), a
    later one with no deadline converges; in an evaluation such a stop is a cut state
    (BUDGET_CUT), never a failed solve whose fallback depends on where the clock stopped it."""
    ocp, x0 = short_evaluator.ocp, np.asarray(PERCHING_STATES[0], dtype=float)
    W, _, _ = short_evaluator.design_maps(perturbed_design)
    ocp.set_deadline(time.process_time())
    try:
        stopped = ocp.solve(W, x0, naca_record.solutions[0], warm=True)
    finally:
        ocp.set_deadline(np.inf)
    assert not stopped.success and stopped.status == "User_Requested_Stop" and stopped.iterations <= 1
    assert ocp.solve(W, x0, naca_record.solutions[0], warm=True).success
    # an allowance smaller than one warm solve: the state is cut (before its solve or inside it)
    slow = [ocp.solve(W, x0, naca_record.solutions[0], warm=True).cpu_s for _ in range(2)]
    cut = short_evaluator.evaluate(perturbed_design, start=naca_record, use_cache=False, max_cpu_s=min(slow) / 20)
    assert cut.budget_cut and cut.states[0].status == BUDGET_CUT and short_evaluator._deadline == np.inf


def test_warm_path_same_design(short_evaluator, naca_record):
    warm = short_evaluator.evaluate(geometry.NACA4412, start=naca_record)
    assert warm is not naca_record
    assert warm.mode == "warm" and warm.ok
    assert [s.path for s in warm.states] == ["warm"] * len(PERCHING_STATES)
    assert all(sol.warm for sol in warm.solutions)
    assert warm.cost == pytest.approx(naca_record.cost, rel=1e-5)
    assert sum(s.iterations for s in warm.states) < sum(s.iterations for s in naca_record.states)
    # warm records are not cached (they depend on their start); the same start repeats them
    again = short_evaluator.evaluate(geometry.NACA4412, start=naca_record)
    assert again is not warm and again.cost == warm.cost


def test_warm_path_other_design(short_evaluator, naca_record, perturbed_design):
    warm = short_evaluator.evaluate(perturbed_design, start=naca_record)
    assert warm.mode == "warm" and warm.ok, [s.status for s in warm.states]
    assert all(s.path.startswith("warm") for s in warm.states)
    assert warm.design == perturbed_design.tolist()
    assert warm.cost == pytest.approx(float(np.mean(warm.costs)))


def test_warm_stop_makes_an_inexact_record(short_evaluator, naca_record, perturbed_design):
    """Warm solves capped at 1 iteration: a record in mode "inexact", each state tracked (warm,
    one iteration, its last iterate feasible) or, not yet feasible, continued at the task's
    tolerance ("warm+", converged to the uncapped solve's optimum); the same request without
    the stop takes more than one iteration somewhere, so the cap acted."""
    rec = short_evaluator.evaluate(perturbed_design, start=naca_record, warm_stop=WarmStop(max_iter=1))
    full = short_evaluator.evaluate(perturbed_design, start=naca_record)
    assert rec.mode == "inexact" and full.mode == "warm" and rec.ok
    assert max(s.iterations for s in full.states) > 1 and all(s.path == "warm" for s in full.states)
    for s, sol, ref in zip(rec.states, rec.solutions, full.solutions):
        assert s.path in ("warm", "warm+"), s.path
        if s.path == "warm":
            assert s.iterations == 1 and sol.extras["capped"] and sol.success
        else:
            assert sol.success and sol.objective == pytest.approx(ref.objective, rel=1e-6)


def test_start_without_converged_solutions_is_cold(short_evaluator, naca_record, failed_record):
    assert short_evaluator.evaluate(geometry.NACA4412, start=failed_record) is naca_record


# ----------------------------------------------------------------------- bad / failing
@pytest.mark.parametrize("design", [
    geometry.NACA4412[:17],
    np.concatenate([geometry.NACA4412, [0.0]]),
    np.where(np.arange(18) == 3, np.nan, geometry.NACA4412),
    np.where(np.arange(18) == 17, -0.01, geometry.NACA4412),   # TE thickness < 0
    np.where(np.arange(18) == 0, 5.0, geometry.NACA4412),      # far outside the box
    ["a"] * 18,
    {"upper_weights": [0.1] * 8},
], ids=["short", "long", "nan", "negative-te", "out-of-box", "strings", "kulfan-missing-keys"])
def test_invalid_design_raises(short_evaluator, design):
    n = short_evaluator.n_evaluations
    with pytest.raises(geometry.DesignError):
        short_evaluator.evaluate(design)
    assert short_evaluator.n_evaluations == n


@pytest.mark.parametrize("method", ["evaluate", "design_maps"])
def test_design_outside_the_task_box_is_refused_before_any_work(short_evaluator, short_task, method):
    """TE thickness 0.03 is inside the geometry sanity box but above the task's design bound
    0.01 ([design] te_thickness_max): refused, naming the key, before NeuralFoil or any OCP."""
    d = geometry.NACA4412.copy()
    d[17] = 0.03
    n = short_evaluator.n_evaluations
    t0 = time.process_time()
    with pytest.raises(geometry.DesignError) as info:
        getattr(short_evaluator, method)(d)
    assert time.process_time() - t0 < 0.05
    msg = str(info.value)
    assert "TE_thickness = 0.03 is above the task's design bound 0.01" in msg, msg
    assert f"{short_task.path} [design] te_thickness_max" in msg and "perching.toml" in msg, msg
    assert short_evaluator.n_evaluations == n


def test_thickness_violation_is_infeasible(short_evaluator, short_task):
    d = geometry.NACA4412.copy()
    d[15] = 0.25  # lower_7: upper_7 - lower_7 = 0.028 < 0.05
    rec = short_evaluator.evaluate(d)  # evaluated, not raised
    assert rec.feasible is False
    margin = d[7] - d[15] - short_task.constraints.thickness_min
    assert margin < 0
    assert rec.g[2 + 7] == pytest.approx(-margin, abs=1e-12)
    assert rec.constraints["thickness_margin_min"] == pytest.approx(margin, abs=1e-12)
    assert rec.constraints["max_violation"] == pytest.approx(max(rec.g), abs=1e-12)
    assert rec.constraints["max_violation"] >= -margin - 1e-12
    assert len(rec.states) == len(PERCHING_STATES)
    assert status_of(rec) == ("infeasible" if rec.ok else "failed")


def test_failed_ocp_is_recorded_not_raised(failed_record):
    r = failed_record
    assert np.isnan(r.cost) and bool(r.ok) is False
    assert r.error is None and r.mode == "cold"
    assert r.converged == [False] * len(PERCHING_STATES)
    assert all(np.isnan(c) for c in r.costs)
    assert all("Maximum_Iterations_Exceeded" in s.status for s in r.states), [s.status for s in r.states]
    assert r.feasible is True  # the design is fine; only the OCPs failed
    assert status_of(r) == "failed"
    d = r.to_dict()
    assert d["cost"] is None and d["costs"] == [None] * len(PERCHING_STATES)
    assert d["statuses"] == [s.status for s in r.states]


# ------------------------------------------------------------------------------ to_dict


def test_to_dict_is_strict_json(naca_record):
    """Regression: `ok` used to be a numpy.bool (not JSON-serialisable)."""
    for traj in (False, True):
        d = json.loads(json.dumps(naca_record.to_dict(trajectories=traj), allow_nan=False))
        assert d["ok"] is True and d["cost"] == naca_record.cost
        assert d["costs"] == naca_record.costs and d["converged"] == [True] * len(PERCHING_STATES)
        assert set(d["constraints"]) == CONSTRAINT_KEYS
        if traj:
            assert len(d["trajectories"]) == len(PERCHING_STATES)
            assert np.asarray(d["trajectories"][0]["X"]).shape == naca_record.solutions[0].X.shape


def test_failed_record_to_dict_is_strict_json(failed_record):
    d = json.loads(json.dumps(failed_record.to_dict(trajectories=True), allow_nan=False))
    assert d["ok"] is False and d["cost"] is None
    assert d["trajectories"] == [None] * len(PERCHING_STATES)
