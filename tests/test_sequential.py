"""The sequential baseline (baselines/sequential.py): operating points of the reference
mission, the mission proxies against NeuralFoil itself, stage 1's SLSQP, the strategy's
protocol (NACA 4412 first, then one design), its fallback and its determinism / resume.

The proxy optimisations run on an 8 x 8 envelope grid (the constraints' nodes; the full 32 x 32
one costs ~70 CPU s a run and is the slow tests' job); OCPs only on the short perching task."""

from __future__ import annotations

import csv
import dataclasses
import json
import shutil

import numpy as np
import pytest

from baselines import sequential as seq
from codesign.aero import constraints as cons
from codesign import geometry
from codesign.bench import journal, runner
from codesign.aero import neuralfoil_jax
from codesign.inner import verify
from codesign import strategies as strat
from codesign.inner.ocp import RADAU, OCPSolution, interval_points
from codesign.task import load_task

from conftest import short_perching

SMALL_ENVELOPE = dict(n_alpha=8, n_re=8)


def fake(record, design, cost):
    """A record like `record` for another design and cost (no OCP solved)."""
    return dataclasses.replace(record, design=list(map(float, design)), cost=float(cost))


def synthetic_solution(alpha_deg: np.ndarray, speed: np.ndarray, h: float = 0.05) -> OCPSolution:
    """A solution whose wing flies alpha_deg (2M+1,) at speed (2M+1,) (time-ordered, nodes at
    even indices): level flight (vz = 0, omega = 0) with theta = alpha, so wing_inputs gives
    alpha back exactly and Re = rho v c / mu."""
    n = len(alpha_deg)
    M = (n - 1) // 2
    X = np.zeros((n, 7))
    X[:, 2] = np.deg2rad(alpha_deg)
    X[:, 4] = speed
    z = np.zeros(0)
    return OCPSolution("Solve_Succeeded", True, 0, 0.0, 0.0, 0.0, X[0::2], np.zeros(M + 1), X[1::2],
                       np.zeros(M), np.full(M, h), z, z, z, X[0])


def neuralfoil_at(design, points: seq.OperatingPoints, model_size: str) -> dict[str, np.ndarray]:
    """Independent reference: the `neuralfoil` package (numpy) at the operating points."""
    import neuralfoil as nf

    return nf.get_aero_from_kulfan_parameters(geometry.to_kulfan_dict(design), points.alpha_deg, points.re,
                                              model_size=model_size)


def numpy_envelope(design, task) -> dict[str, float]:
    """Independent check: the `neuralfoil` package on the envelope's nodes (means)."""
    import neuralfoil as nf

    alpha, re = task.envelope.node_grid()
    a = nf.get_aero_from_kulfan_parameters(geometry.to_kulfan_dict(design), alpha.ravel(), re.ravel(),
                                           model_size=task.surrogate.model_size)
    return {"ld": float(np.mean(a["CL"] / a["CD"])), "cd": float(np.mean(a["CD"])),
            "conf": float(np.mean(a["analysis_confidence"]))}


def check_upper_constraints(x, task) -> None:
    """g(psi) <= 0 checked with the numpy NeuralFoil and the geometry, and the design box."""
    ref, c = numpy_envelope(x, task), task.constraints
    assert ref["conf"] >= c.confidence_min
    assert ref["ld"] >= c.lift_to_drag_min
    assert np.all(x[:8] - x[8:16] >= c.thickness_min - 1e-12)
    assert x[17] >= 0.0
    task.check_design(x)


@pytest.fixture(scope="module")
def landing_task():
    return load_task("landing").with_overrides(**SMALL_ENVELOPE)


@pytest.fixture(scope="module")
def landing_solutions():
    """Two synthetic landings: a dive that gains speed, then a flare that sheds it at rising
    alpha (some points beyond the envelope's 20 deg, one beyond it in the dive too)."""
    a1 = np.array([0, -4, -8, -12, -25, -6, -1, 2, 6, 10, 14, 18, 24, 30, 12.0])
    v1 = np.array([6, 6.2, 6.5, 6.9, 7.3, 7.6, 7.8, 8.0, 7.5, 6.8, 6.0, 5.2, 4.4, 3.9, 3.5])
    a2 = np.array([0, -3, -6, -5, -2, 4, 8, 12, 16, 21, 9.0])
    v2 = np.array([6, 6.3, 6.7, 7.1, 7.4, 7.2, 6.6, 5.9, 5.1, 4.2, 3.9])
    return [synthetic_solution(a1, v1), None, synthetic_solution(a2, v2, h=0.08)]


# ------------------------------------------------------------------ operating points
def test_collocation_points_are_time_ordered_simpson_points(naca_record, short_task):
    sol = naca_record.solutions[0]
    tp = seq.collocation_points(short_task.glider, sol)
    M = len(sol.h)
    assert tp.t.shape == tp.alpha.shape == tp.re.shape == tp.speed.shape == tp.weight.shape == (2 * M + 1,)
    assert np.all(np.diff(tp.t) > 0) and tp.t[0] == 0.0
    assert tp.t[-1] == pytest.approx(sol.duration, rel=1e-12)
    assert tp.weight.sum() == pytest.approx(sol.duration, rel=1e-12)
    a, r = verify.wing_inputs(short_task.glider, sol.X)  # the verifier's own kinematics
    np.testing.assert_allclose(tp.alpha[0::2], a, rtol=0, atol=1e-12)
    np.testing.assert_allclose(tp.re[0::2], r, rtol=1e-8)
    np.testing.assert_allclose(tp.speed[1::2], np.hypot(sol.Xm[:, 4], sol.Xm[:, 5]), rtol=1e-15)
    # Simpson: a quadratic in time is integrated exactly
    assert np.sum(tp.weight * tp.t ** 2) == pytest.approx(sol.duration ** 3 / 3, rel=1e-12)


def radau_solution(alpha_deg, speed, h: np.ndarray, degree: int = 5) -> OCPSolution:
    """A Radau solution (M intervals of lengths h, `degree` points each) whose wing flies
    alpha_deg(t) at speed(t) (functions of time; level flight with theta = alpha, as above)."""
    tau = interval_points(RADAU, degree)
    M, h = len(h), np.asarray(h, dtype=float)
    t_nodes = np.concatenate([[0.0], np.cumsum(h)])
    t_inner = (t_nodes[:-1, None] + h[:, None] * tau[None, 1:-1]).ravel()

    def states(t):
        X = np.zeros((len(t), 7))
        X[:, 2], X[:, 4] = np.deg2rad(alpha_deg(t)), speed(t)
        return X

    X, Xm = states(t_nodes), states(t_inner)
    z = np.zeros(0)
    return OCPSolution("Solve_Succeeded", True, 0, 0.0, 0.0, 0.0, X, np.zeros(M + 1), Xm,
                       np.zeros(len(t_inner)), h, z, z, z, X[0], transcription=RADAU, tau=tau)


def test_collocation_points_of_a_radau_solution_are_in_time_order():
    """Radau 5 (the tasks' transcription since issue #25): each interval's node, then its 4
    interior points, the last node closing; Radau's weights integrate a degree-8 polynomial
    exactly. (Its layout once broke the old two-point interleave, and the fallback hid it.)"""
    h = np.array([0.05, 0.08, 0.03, 0.1])
    sol = radau_solution(lambda t: 2.0 + 10 * t, lambda t: 6.0 + t, h)
    tp = seq.collocation_points(load_task("landing").glider, sol)
    assert tp.t.shape == tp.weight.shape == (len(h) * 5 + 1,)
    assert np.all(np.diff(tp.t) > 0) and tp.t[0] == 0.0 and tp.t[-1] == pytest.approx(sol.duration, rel=1e-12)
    np.testing.assert_allclose(tp.speed, 6.0 + tp.t, rtol=0, atol=1e-12)       # the state at its own time
    np.testing.assert_allclose(tp.alpha, np.deg2rad(2.0 + 10 * tp.t), rtol=0, atol=1e-12)
    assert tp.weight[0] == 0.0                                                 # Radau: nothing on the first node
    assert np.sum(tp.weight * tp.t ** 8) == pytest.approx(sol.duration ** 9 / 9, rel=1e-12)


def test_a_radau_reference_gives_the_mission_not_the_fallback():
    """The landing proxy's points from a Radau reference: the flare's in-envelope points."""
    task = load_task("landing").with_overrides(**SMALL_ENVELOPE)
    h = np.full(6, 0.1)
    sol = radau_solution(lambda t: 14.0 * t, lambda t: 6.0 + 4 * t - 8 * t ** 2, h)
    mission = seq.mission_points(task, [sol], "mission_drag")
    tp = seq.collocation_points(task.glider, sol)
    assert mission.states == (0,) and mission.points.n == int(seq.flare_mask(tp.speed).sum())
    assert mission.points.weight.sum() == pytest.approx(1.0, abs=1e-12)


def test_an_error_that_is_not_a_missing_mission_is_raised(naca_record, monkeypatch):
    """Only a missing mission (NoMission) falls back to the envelope proxy; any other error
    in the mission's computation is a bug and is raised, never recorded as the fallback."""
    def broken(*_):
        raise ValueError("could not broadcast input array")
    monkeypatch.setattr(seq, "collocation_points", broken)
    s = strat.create("sequential", short_perching(**SMALL_ENVELOPE), seed=0)
    with pytest.raises(ValueError, match="broadcast"):
        s.tell(s.ask(), [naca_record])


def test_mission_points_weights_sum_to_one_inside_the_envelope(naca_record, short_task):
    env = short_task.envelope
    mission = seq.mission_points(short_task, naca_record.solutions, "mission_lift_to_drag")
    P = mission.points
    assert mission.cruise is None and mission.states == (0, 1)
    assert P.weight.sum() == pytest.approx(1.0, abs=1e-12) and np.all(P.weight > 0)
    assert np.all((P.alpha_deg >= env.alpha_min_deg) & (P.alpha_deg <= env.alpha_max_deg))
    assert np.all((P.re >= env.re_min) & (P.re <= env.re_max))
    # the start's -26.6 deg (v = (6, 3) m/s, theta = 0) is beyond the envelope: left out
    n_all = sum(2 * len(s.h) + 1 for s in naca_record.solutions)
    assert 0 < P.n < n_all
    # each state counts 1/2, its points in proportion to their time weights
    tp = seq.collocation_points(short_task.glider, naca_record.solutions[0])
    keep = seq.in_envelope(tp.alpha, tp.re, env)
    n0 = int(keep.sum())
    assert P.weight[:n0].sum() == pytest.approx(0.5, abs=1e-12)
    np.testing.assert_allclose(P.weight[:n0], 0.5 * tp.weight[keep] / tp.weight[keep].sum(), rtol=1e-12)
    # no converged solution: nothing to design for
    with pytest.raises(ValueError, match="no converged solution"):
        seq.mission_points(short_task, [None, None], "mission_lift_to_drag")


def test_flare_is_from_the_speed_maximum_to_the_end():
    speed = np.array([6.0, 6.5, 7.0, 8.0, 7.9, 8.0, 6.0, 4.0])
    np.testing.assert_array_equal(seq.flare_mask(speed), [0, 0, 0, 1, 1, 1, 1, 1])
    np.testing.assert_array_equal(seq.flare_mask(np.array([3.0, 2.0, 1.0])), [1, 1, 1])  # perching-like
    np.testing.assert_array_equal(seq.flare_mask(np.array([1.0, 2.0, 3.0])), [0, 0, 1])  # no deceleration


def test_landing_mission_points_are_the_flare_and_the_cruise(landing_task, landing_solutions):
    mission = seq.mission_points(landing_task, landing_solutions, "mission_drag")
    assert mission.states == (0, 2)
    P = mission.points
    # state 0: flare from index 7 (8.0 m/s), inside: 2..18 deg (24, 30 out); state 2: from 4
    np.testing.assert_allclose(P.alpha_deg, [2, 6, 10, 14, 18, 12, -2, 4, 8, 12, 16, 9], atol=1e-12)
    assert P.weight.sum() == pytest.approx(1.0, abs=1e-12)
    assert P.weight[:6].sum() == pytest.approx(0.5, abs=1e-12)
    p = landing_task.glider
    # the OCP's speed, sqrt(v^2 + SPEED_EPS): 1e-9 relative at these speeds
    np.testing.assert_allclose(P.re[:6], p.rho * np.array([8.0, 7.5, 6.8, 6.0, 5.2, 3.5]) * p.c_w / p.mu,
                               rtol=1e-8)
    # cruise: the 4 initial states, level at 6 m/s: alpha 0, Re = rho 6 c / mu, weights 1/4
    C = mission.cruise
    assert C.n == 4
    np.testing.assert_allclose(C.alpha_deg, 0.0, atol=1e-12)
    np.testing.assert_allclose(C.re, p.rho * 6.0 * p.c_w / p.mu, rtol=1e-8)
    np.testing.assert_allclose(C.weight, 0.25)
    # perching's initial states climb at 26.6 deg beyond the envelope: no cruise point
    with pytest.raises(ValueError, match="cruise"):
        seq.cruise_points(load_task("perching"))


def test_operating_points_validate():
    with pytest.raises(ValueError):
        seq.OperatingPoints(np.zeros(2), np.ones(2), np.array([0.5, 0.4]))
    with pytest.raises(ValueError):
        seq.OperatingPoints(np.zeros(0), np.zeros(0), np.zeros(0))
    with pytest.raises(ValueError):
        seq.pooled([(np.zeros(1), np.ones(1), np.zeros(1))])


# ------------------------------------------------------------------ proxies vs NeuralFoil
def test_mission_proxies_equal_neuralfoil_weighted_means(naca_record, landing_task, landing_solutions,
                                                         perturbed_design):
    task = short_perching(**SMALL_ENVELOPE)
    mission = seq.mission_points(task, naca_record.solutions, "mission_lift_to_drag")
    landing = seq.mission_points(landing_task, landing_solutions, "mission_drag")
    size = task.surrogate.model_size
    for d in (geometry.NACA4412, perturbed_design):
        nf = neuralfoil_at(d, mission.points, size)
        ref = float(np.sum(mission.points.weight * nf["CL"] / nf["CD"]))
        assert seq.proxy_value(d, task, "mission_lift_to_drag", mission) == pytest.approx(ref, rel=1e-6)
        nf = neuralfoil_at(d, landing.points, size)
        ref = float(np.sum(landing.points.weight * nf["CD"]))
        v, g = seq.proxy_and_constraints(d, landing_task, "mission_drag", landing)
        assert v == pytest.approx(ref, rel=1e-6)
        nfc = neuralfoil_at(d, landing.cruise, size)
        ld_cruise = float(np.sum(landing.cruise.weight * nfc["CL"] / nfc["CD"]))
        conf = float(np.sum(landing.points.weight * nf["analysis_confidence"]))
        assert g.shape == (13,)
        assert landing_task.constraints.confidence_min - g[11] == pytest.approx(conf, rel=1e-6)
        assert landing_task.constraints.lift_to_drag_min - g[12] == pytest.approx(ld_cruise, rel=1e-6)
        # the first 11 rows are the task's own g
        model = neuralfoil_jax.load_model(size)
        g_task = cons.constraint_vector(cons.envelope_aero(d, landing_task.envelope, model), d,
                                        landing_task.constraints)
        np.testing.assert_allclose(g[:11], np.asarray(g_task), rtol=1e-9, atol=1e-12)
    with pytest.raises(ValueError, match="needs a Mission"):
        seq.proxy_value(geometry.NACA4412, task, "mission_lift_to_drag")


def test_mission_proxy_gradient_matches_finite_differences(landing_task, landing_solutions):
    """The Jacobians SLSQP is given (network rows by VJP, geometric rows with samples fixed)."""
    mission = seq.mission_points(landing_task, landing_solutions, "mission_drag")
    d = geometry.NACA4412
    v, g, dv, dg = seq.proxy_gradients(d, landing_task, "mission_drag", mission)
    assert dv.shape == (18,) and dg.shape == (13, 18)
    eps = 1e-6
    for i in (0, 7, 12, 16, 17):
        e = np.zeros(18)
        e[i] = eps
        vp, gp = seq.proxy_and_constraints(d + e, landing_task, "mission_drag", mission)
        vm, gm = seq.proxy_and_constraints(d - e, landing_task, "mission_drag", mission)
        assert dv[i] == pytest.approx((vp - vm) / (2 * eps), rel=1e-5, abs=1e-8)
        np.testing.assert_allclose(dg[:, i], (gp - gm) / (2 * eps), rtol=1e-5, atol=1e-7)


# ------------------------------------------------------------------ stage 1
@pytest.mark.slow  # tens of CPU s: `make test-slow` (README, "Tests")
def test_mission_lift_to_drag_improves_and_is_feasible(naca_record):
    task = short_perching(**SMALL_ENVELOPE)
    mission = seq.mission_points(task, naca_record.solutions, "mission_lift_to_drag")
    res = seq.optimise_proxy(task, proxy="mission_lift_to_drag", mission=mission)
    x = res.design
    assert res.proxy == "mission_lift_to_drag" and res.feasible and np.all(res.g <= 0)
    nf, nf0 = neuralfoil_at(x, mission.points, "xxxlarge"), neuralfoil_at(geometry.NACA4412, mission.points, "xxxlarge")
    # trusted where it is used: NeuralFoil's confidence at the mission points (independent check)
    assert float(np.sum(mission.points.weight * nf["analysis_confidence"])) >= task.constraints.confidence_min - 1e-6
    value = float(np.sum(mission.points.weight * nf["CL"] / nf["CD"]))
    assert value == pytest.approx(res.value, rel=1e-6)
    assert float(np.sum(mission.points.weight * nf0["CL"] / nf0["CD"])) == pytest.approx(res.start_value, rel=1e-6)
    assert res.value > 1.05 * res.start_value
    check_upper_constraints(x, task)


def test_mission_drag_improves_and_holds_cruise_lift_to_drag(landing_task, landing_solutions):
    mission = seq.mission_points(landing_task, landing_solutions, "mission_drag")
    res = seq.optimise_proxy(landing_task, proxy="mission_drag", mission=mission)
    x = res.design
    assert res.feasible and res.g.shape == (13,)
    nf = neuralfoil_at(x, mission.points, "xxxlarge")
    assert float(np.sum(mission.points.weight * nf["analysis_confidence"])) >= landing_task.constraints.confidence_min - 1e-6
    assert float(np.sum(mission.points.weight * nf["CD"])) == pytest.approx(res.value, rel=1e-6)
    assert res.value > 1.05 * res.start_value
    nfc = neuralfoil_at(x, mission.cruise, "xxxlarge")
    assert float(np.sum(mission.cruise.weight * nfc["CL"] / nfc["CD"])) >= landing_task.constraints.lift_to_drag_min
    check_upper_constraints(x, landing_task)


@pytest.fixture(scope="module")
def perching_envelope_stage():
    """Stage 1 with perching's envelope proxy (L/D) on the small envelope from NACA 4412, solved
    once: test_envelope_proxies_improve_and_are_feasible checks it against the `neuralfoil`
    package; the strategy's tests below are handed it (`given_envelope_stage`) instead of
    running the same SLSQP stage again (about 18 CPU s each)."""
    task = short_perching(**SMALL_ENVELOPE)
    return task, seq.optimise_proxy(task, proxy="lift_to_drag")


@pytest.fixture
def given_envelope_stage(perching_envelope_stage, monkeypatch):
    """`seq.optimise_proxy` answering the strategy's call for perching's envelope stage with the
    module's solved stage; any other call (another proxy, start or problem) fails the test."""
    stage_task, result = perching_envelope_stage

    def given(task, start=geometry.NACA4412, proxy=None, maxiter=200, ftol=1e-9, should_stop=None, mission=None):
        assert proxy == "lift_to_drag" and mission is None and np.array_equal(start, geometry.NACA4412)
        assert (maxiter, ftol) == (200, 1e-9)  # optimise_proxy's defaults, which the module's stage used
        assert (task.envelope, task.constraints, task.surrogate) == (stage_task.envelope, stage_task.constraints,
                                                                     stage_task.surrogate)
        assert np.array_equal(task.design_box(), stage_task.design_box())
        return result

    monkeypatch.setattr(seq, "optimise_proxy", given)
    return result


# landing's envelope proxy runs under `make test-slow` (the same code path on the other task's file)
@pytest.mark.parametrize("name, proxy", [("perching", "lift_to_drag"),
                                         pytest.param("landing", "drag", marks=pytest.mark.slow)])
def test_envelope_proxies_improve_and_are_feasible(name, proxy, request):
    """The named envelope-mean variants (moved from test_baselines, explicit proxy)."""
    task = load_task(name).with_overrides(**SMALL_ENVELOPE)
    if name == "perching":  # the stage the strategy's tests are handed, on the same envelope
        stage_task, res = request.getfixturevalue("perching_envelope_stage")
        assert (stage_task.envelope, stage_task.constraints) == (task.envelope, task.constraints)
    else:
        res = seq.optimise_proxy(task, proxy=proxy)
    x = res.design
    geometry.validate_design(x)
    ref, ref0 = numpy_envelope(x, task), numpy_envelope(geometry.NACA4412, task)
    key = {"lift_to_drag": "ld", "drag": "cd"}[proxy]
    assert res.proxy == proxy
    assert ref[key] == pytest.approx(res.value, rel=1e-8)       # JAX port agrees with numpy
    assert ref0[key] == pytest.approx(res.start_value, rel=1e-8)
    assert ref[key] > 1.05 * ref0[key]                           # the proxy improved
    check_upper_constraints(x, task)
    assert res.feasible and np.all(res.g <= 0)


# ------------------------------------------------------------------ the strategy
def test_defaults_by_task():
    assert seq.proxy_for(load_task("perching")) == "mission_lift_to_drag"
    assert seq.proxy_for(load_task("landing")) == "mission_drag"
    with pytest.raises(ValueError, match="unknown proxy"):
        seq.SequentialStrategy(load_task("perching"), proxy="nope")


@pytest.mark.slow  # end to end, tens of CPU s: `make test-slow` (README, "Tests")
def test_asks_naca4412_then_one_design_deterministically(naca_record):
    task = short_perching(**SMALL_ENVELOPE)
    asked = []
    for seed in (0, 7):
        s = strat.create("sequential", task, seed=seed)
        first = s.ask()
        assert len(first) == 1 and first[0].start is None and not first[0].gradient
        np.testing.assert_array_equal(first[0].design, geometry.NACA4412)
        assert s.proxy_result is None                     # no stage 1 before the mission is known
        s.tell(first, [naca_record])
        assert s.proxy_used == "mission_lift_to_drag" and s.mission is not None
        second = s.ask()
        assert len(second) == 1 and second[0].start is None
        task.check_design(second[0].design)
        np.testing.assert_array_equal(second[0].design, s.proxy_result.design)
        assert s.proxy_result.value > s.proxy_result.start_value
        # the stage-1 airfoil before its record comes back (NACA 4412 is the reference, not a candidate)
        np.testing.assert_array_equal(s.best(), second[0].design)
        s.tell(second, [fake(naca_record, second[0].design, 1.0)])
        assert s.ask() is None
        np.testing.assert_array_equal(s.best(), second[0].design)
        assert [e["stage"] for e in s.trace_info] == ["reference", "proxy"]
        assert s.trace_info[0]["fallback"] is None and s.trace_info[0]["n_points"] == s.mission.points.n
        asked.append((first[0].design, second[0].design))
    for a, b in zip(*asked):                              # another seed: the same asks
        np.testing.assert_array_equal(a, b)


def test_falls_back_to_the_envelope_proxy_without_a_converged_reference(naca_record, given_envelope_stage):
    task = short_perching(**SMALL_ENVELOPE)
    failed = dataclasses.replace(
        naca_record, cost=float("nan"), solutions=[None] * len(naca_record.states),
        states=[dataclasses.replace(st, converged=False, status="Maximum_Iterations_Exceeded")
                for st in naca_record.states])
    s = strat.create("sequential", task, seed=0)
    s.tell(s.ask(), [failed])
    assert s.proxy_used == "lift_to_drag" and s.mission is None
    assert "envelope proxy 'lift_to_drag'" in s.trace_info[0]["fallback"]
    reqs = s.ask()
    assert s.proxy_result is given_envelope_stage and s.proxy_result.proxy == "lift_to_drag" and s.proxy_result.feasible
    np.testing.assert_array_equal(reqs[0].design, s.proxy_result.design)


def test_envelope_variant_asks_one_design_only(naca_record, given_envelope_stage):
    """proxy="lift_to_drag": the former strategy, no reference evaluation."""
    task = short_perching(**SMALL_ENVELOPE)
    s = strat.create("sequential", task, seed=0, proxy="lift_to_drag")
    reqs = s.ask()
    assert len(reqs) == 1 and s.proxy_result is given_envelope_stage and s.proxy_result.proxy == "lift_to_drag"
    assert not np.array_equal(reqs[0].design, geometry.NACA4412)
    s.tell(reqs, [fake(naca_record, reqs[0].design, 1.0)])
    assert s.ask() is None
    np.testing.assert_array_equal(s.best(), reqs[0].design)


@pytest.mark.slow  # resume stays in the default suite: test_strategies::test_a_killed_run_resumes_from_its_journal
def test_a_killed_run_resumes_with_the_same_asks(tmp_path, short_task, short_evaluator):
    """Through the runner: NACA 4412 then the design; killed after the first row and run
    again, the replayed NACA 4412 record (its solutions from the journal) gives the same
    mission and so the same second design. (maxiter=3 keeps stage 1 on the 32 x 32
    envelope short; the budget never cuts it.)"""
    opts = dict(maxiter=3, audit_final=False)
    first = tmp_path / "first"
    runner.run("sequential", short_task, 1e4, 0, first, evaluator=short_evaluator, **opts)
    rows = list(csv.DictReader(open(first / "trace.csv", newline="")))
    assert len(rows) == 2
    np.testing.assert_array_equal(json.loads(rows[0]["design"]), geometry.NACA4412)
    assert json.loads(rows[1]["design"]) != json.loads(rows[0]["design"])
    log = [json.loads(line) for line in (first / runner.LOG).read_text().splitlines()]
    assert [e["stage"] for e in log] == ["reference", "proxy"] and log[0]["fallback"] is None
    killed = tmp_path / "killed"
    killed.mkdir()
    shutil.copy(first / runner.META, killed / runner.META)
    shutil.copytree(first / runner.SOLUTIONS, killed / runner.SOLUTIONS)
    lines = (first / runner.JOURNAL).read_text().splitlines(keepends=True)
    (killed / runner.JOURNAL).write_text(lines[0])
    res = runner.run("sequential", short_task, 1e4, 0, killed, evaluator=short_evaluator, **opts)
    assert res.resumed == "resumed"
    again = list(csv.DictReader(open(killed / "trace.csv", newline="")))
    assert [r["design"] for r in again] == [r["design"] for r in rows]


@pytest.mark.slow
def test_full_envelope_run(tmp_path, short_evaluator):
    """The real thing on the full 32 x 32 envelope (~70 CPU s of proxy), then the short OCPs."""
    res = runner.run("sequential", "perching", 1e4, 0, tmp_path, evaluator=short_evaluator)
    rows = list(csv.DictReader(open(tmp_path / "trace.csv", newline="")))
    assert len(rows) == 2 and res.stop_reason == "finished"
    np.testing.assert_array_equal(json.loads(rows[0]["design"]), geometry.NACA4412)
    d = np.array(json.loads(rows[1]["design"]))
    task = short_evaluator.task
    check_upper_constraints(d, task)
    assert float(rows[1]["cpu_s"]) - float(rows[0]["cpu_s"]) > 10.0   # the proxy stage is on the clock
    # the trace rounds designs to 10 decimals; the journal keeps the evaluated design exactly
    exact = journal.read_json_lines(tmp_path / runner.JOURNAL)[1]["record"]["design"]
    np.testing.assert_allclose(exact, d, rtol=0, atol=5e-11)
    np.testing.assert_array_equal(res.final.design, exact)


# ------------------------------------------------------------------ the budget (issue #25, item 6)
def countdown(left0: float, step: float = 1.0):
    """A `budget_left` that answers left0, then left0 - step, left0 - 2 step, ... (no clock)."""
    answers = iter(left0 - step * k for k in range(10**6))
    return lambda: next(answers)


def test_stage_one_stops_on_the_budget_answer_and_keeps_the_airfoil(naca_record):
    """Stage 1 polls `budget_left()` once per SLSQP iteration and stops at the first answer at or
    below the reserve (here 0.25 x 10: the 8th answer after the stage's first), without a clock:
    8 iterations (unstopped, it takes ~95 on this envelope). When the budget then ends before
    stage 2's record comes back (not started, or cut by the runner: never told), the stage-1
    airfoil is still the strategy's result; a stage 2 that failed on its own leaves none, as before."""
    task = short_perching(**SMALL_ENVELOPE)
    s = strat.create("sequential", task, seed=0)
    s.tell(s.ask(), [naca_record])
    s.budget_left = countdown(10.0)
    second = s.ask()
    r = s.proxy_result
    assert r.stopped_by_budget and len(r.history) == 8 and r.iterations == 8, (r.iterations, r.message)
    assert s.trace_info[-1]["stopped_by_budget"] and s.trace_info[-1]["iterations"] == 8
    design = second[0].design
    np.testing.assert_array_equal(s.best(), design)                    # stage 2 never told
    failed = dataclasses.replace(fake(naca_record, design, float("nan")), states=[
        dataclasses.replace(st, converged=False, status="Maximum_Iterations_Exceeded") for st in naca_record.states])
    s.tell(second, [failed])
    assert s.best() is None                                            # failed on its own: no result


@pytest.mark.slow  # ~40 s: a real clock through stage 1 on the 32 x 32 envelope (`make test-slow`)
def test_a_budget_that_ends_inside_stage_one_holds(tmp_path, short_evaluator, naca_record):
    """Through the runner, on its CPU clock: with reserve 0 the budget (30 CPU s; NACA 4412's
    record is the evaluator's cached one, so stage 1 gets all of it: its JIT compile, then 1-1.5 s
    an iteration, against ~80 s to converge) ends inside stage 1. The stage stops at
    the first journaled answer past the budget, stage 2 is never started, and the run's CPU is
    the budget plus at most one SLSQP iteration (the spacing of the last two answers) and the
    runner's bookkeeping: ALLOWANCE_S over 1.05 x budget."""
    budget, bookkeeping_s = 30.0, 0.5
    out = tmp_path / "seq"
    res = runner.run("sequential", short_evaluator.task, budget, 0, out, evaluator=short_evaluator,
                     audit_final=False, reserve=0.0)
    assert res.stop_reason == "budget" and res.n_evaluations == 1
    proxy = [json.loads(line) for line in (out / runner.LOG).read_text().splitlines()][-1]
    assert proxy["stage"] == "proxy" and proxy["stopped_by_budget"] and proxy["iterations"] < 200
    answers = [e["left"] for e in journal.read_json_lines(out / runner.BUDGET_ANSWERS)]
    assert answers[-1] <= 0.0 < min(answers[:-1])  # stopped by the first answer past the budget
    iteration_s = answers[-2] - answers[-1]
    allowance_s = iteration_s + bookkeeping_s
    assert res.cpu_used_s <= 1.05 * budget + allowance_s, (res.cpu_used_s, iteration_s)
    assert res.final is not None and (out / runner.BEST).is_file()  # the stage-1 airfoil, scored
