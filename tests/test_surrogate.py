"""Tests of codesign.aero.surrogate (Chebyshev fit of NeuralFoil) against independent references:
the `neuralfoil` package itself, numpy.polynomial.chebyshev, dense least squares, the
flat-plate formulas written out, central finite differences, and the OCP's CasADi copy."""

from __future__ import annotations

from dataclasses import replace

import jax
import numpy as np
import pytest
from numpy.polynomial import chebyshev as npc

from codesign import geometry
from codesign.aero import neuralfoil_jax as nfj
from codesign.aero import surrogate as sg
from codesign.aero.backend import JAX, NUMPY
from codesign.task import load_task

N_HELD_OUT = 300
# Thresholds of the degree study (tasks/*.toml, reports/surrogate_fit.md).
RMS_CL, RMS_REL_CD, RMS_CM = 0.03, 0.10, 0.01
NO_GATE = 1e9  # gate slope that makes the gate exactly 1 strictly inside the alpha range


def _prewarm_models(*sizes: str) -> None:
    """Load NeuralFoil weights outside any jit trace (see test_fit_survives_new_spec...)."""
    for size in sizes:
        leaves = jax.tree_util.tree_leaves(nfj.load_model(size))
        if any(isinstance(leaf, jax.core.Tracer) for leaf in leaves):   # leaked earlier
            nfj.load_model.cache_clear()
            return _prewarm_models(*sizes)


#: perching with the envelope fit (the task file's until issue #25 switched on the fit over the gate's
#: range): these tests compare the fit with NeuralFoil and numpy on the envelope's own grid
ENVELOPE_FIT = dict(fit_alpha_deg=0.0, fit_n_alpha=0, degree_alpha=20)


@pytest.fixture(scope="module")
def task():
    _prewarm_models("xxxlarge", "xsmall")
    return load_task("perching").with_overrides(**ENVELOPE_FIT)


@pytest.fixture(scope="module")
def W(task) -> np.ndarray:
    W = np.asarray(sg.fit(geometry.NACA4412, task.envelope, task.surrogate))
    assert W.shape == (3, task.surrogate.degree_alpha + 1, task.surrogate.degree_re + 1)
    assert np.all(np.isfinite(W))
    return W


@pytest.fixture(scope="module")
def held_out(task):
    """Seeded random points inside the envelope and the real NeuralFoil's answers there."""
    import neuralfoil

    env = task.envelope
    rng = np.random.default_rng(4412)
    alpha_deg = rng.uniform(env.alpha_min_deg, env.alpha_max_deg, N_HELD_OUT)
    re = 10.0 ** rng.uniform(env.log_re_min, env.log_re_max, N_HELD_OUT)
    ref = neuralfoil.get_aero_from_kulfan_parameters(
        geometry.to_kulfan_dict(geometry.NACA4412), alpha=alpha_deg, Re=re,
        model_size=task.surrogate.model_size)
    return alpha_deg, re, {k: np.asarray(ref[k], dtype=float) for k in sg.COEFFICIENTS}


def _errors(pred: tuple, ref: dict, mask: np.ndarray | None = None) -> tuple[float, float, float]:
    m = slice(None) if mask is None else mask
    cl, cd, cm = (np.asarray(c)[m] for c in pred)
    rms = lambda e: float(np.sqrt(np.mean(e ** 2)))  # noqa: E731
    return (rms(cl - ref["CL"][m]), rms((cd - ref["CD"][m]) / ref["CD"][m]),
            rms(cm - ref["CM"][m]))


# ------------------------------------------------------------- accuracy at NACA 4412
def test_polynomial_matches_neuralfoil_on_held_out_points(task, W, held_out) -> None:
    alpha_deg, re, ref = held_out
    spec = replace(task.surrogate, gate_slope=NO_GATE)
    e_cl, e_cd, e_cm = _errors(sg.evaluate(W, np.deg2rad(alpha_deg), re, task.envelope, spec), ref)
    assert e_cl <= RMS_CL, e_cl
    assert e_cd <= RMS_REL_CD, e_cd
    assert e_cm <= RMS_CM, e_cm
    # The fit is not trivially good: a much lower degree is measurably worse.
    low = replace(spec, degree_alpha=6, degree_re=3)
    W_low = np.asarray(sg.fit(geometry.NACA4412, task.envelope, low))
    e_low = _errors(sg.evaluate(W_low, np.deg2rad(alpha_deg), re, task.envelope, low), ref)
    assert e_low[0] > 1.5 * e_cl


def test_blended_surrogate_matches_neuralfoil_over_whole_envelope(task, W, held_out) -> None:
    # What the OCP sees: surrogate.evaluate, the gated blend with the flat plate.
    alpha_deg, re, ref = held_out
    e_cl, e_cd, e_cm = _errors(sg.evaluate(W, np.deg2rad(alpha_deg), re, task.envelope,
                                           task.surrogate), ref)
    assert e_cl <= RMS_CL, e_cl
    assert e_cd <= RMS_REL_CD, e_cd
    assert e_cm <= RMS_CM, e_cm


def test_blend_costs_no_accuracy_inside_envelope(task, W, held_out) -> None:
    # The gate is ~1 over the envelope, so against NeuralFoil the blend is as good as the
    # bare polynomial (with the gate's 0.5 points on the envelope's edges, as in the paper
    # code, RMS CL rose from 0.027 to 0.042 and RMS CM from 0.0044 to 0.013).
    alpha_deg, re, ref = held_out
    env, spec = task.envelope, task.surrogate
    a = np.deg2rad(alpha_deg)
    blended = _errors(sg.evaluate(W, a, re, env, spec), ref)
    poly = _errors(sg.evaluate(W, a, re, env, replace(spec, gate_slope=NO_GATE)), ref)
    for b, q, limit in zip(blended, poly, (RMS_CL, RMS_REL_CD, RMS_CM)):
        assert b <= 1.02 * q + 0.02 * limit, (blended, poly)
    # Can fail: the paper code's gate (margin 0) does cost accuracy at the alpha edges.
    edge = _errors(sg.evaluate(W, a, re, env, replace(spec, gate_margin_deg=0.0)), ref)
    assert edge[0] > 1.2 * poly[0] and edge[2] > 1.5 * poly[2]


def test_fit_interpolates_neuralfoil_jax_at_nodes_consistently(task, W) -> None:
    # On the nodes themselves the residual of a least-squares fit is small but nonzero
    # (273 coefficients for 1024 samples); the JAX NeuralFoil there is what was fitted.
    env = task.envelope
    a, r = env.node_grid()
    out = nfj.aero_numpy(geometry.NACA4412, a, r, model_size=task.surrogate.model_size)
    spec = replace(task.surrogate, gate_slope=NO_GATE)
    cl, cd, cm = sg.evaluate(W, np.deg2rad(a), r, env, spec)
    assert np.sqrt(np.mean((cl - out["CL"]) ** 2)) < RMS_CL
    assert np.sqrt(np.mean((cm - out["CM"]) ** 2)) < RMS_CM


# ------------------------------------------------------------------ least squares
def _scaled_node_coordinates(env: sg.Envelope) -> tuple[np.ndarray, np.ndarray]:
    """Map the node grid back to [-1, 1]^2 by hand (independent of scaled_inputs)."""
    a, r = env.node_grid()
    sa = (a - 0.5 * (env.alpha_min_deg + env.alpha_max_deg)) / (0.5 * (env.alpha_max_deg - env.alpha_min_deg))
    lr = np.log10(r)
    lo, hi = np.log10(env.re_min), np.log10(env.re_max)
    sr = (lr - 0.5 * (lo + hi)) / (0.5 * (hi - lo))
    return sa, sr


def test_node_grid_is_chebyshev_gauss(task) -> None:
    env = task.envelope
    sa, sr = _scaled_node_coordinates(env)
    k = np.arange(env.n_alpha)
    np.testing.assert_allclose(sa[:, 0], np.cos((2 * k + 1) * np.pi / (2 * env.n_alpha)), atol=1e-13)
    k = np.arange(env.n_re)
    np.testing.assert_allclose(sr[0, :], np.cos((2 * k + 1) * np.pi / (2 * env.n_re)), atol=1e-13)
    # numpy's Chebyshev points of the first kind are the same set.
    np.testing.assert_allclose(np.sort(sa[:, 0]), npc.chebpts1(env.n_alpha), atol=1e-13)
    a, r = env.node_grid()
    assert a.min() > env.alpha_min_deg and a.max() < env.alpha_max_deg
    assert r.min() > env.re_min and r.max() < env.re_max


@pytest.mark.parametrize("degrees", [(20, 12), (8, 4), (25, 25)])
def test_fit_samples_is_exact_for_representable_polynomials(task, degrees) -> None:
    env = task.envelope
    spec = replace(task.surrogate, degree_alpha=degrees[0], degree_re=degrees[1])
    rng = np.random.default_rng(sum(degrees))
    C = rng.standard_normal((3,) + spec.shape)
    sa, sr = _scaled_node_coordinates(env)
    samples = {c: npc.chebval2d(sa, sr, C[i]) for i, c in enumerate(sg.COEFFICIENTS)}
    W = np.asarray(sg.fit_samples(samples, env, spec))
    np.testing.assert_allclose(W, C, rtol=0, atol=1e-10)
    # A polynomial of lower degree: the extra coefficients come out zero.
    C_low = np.zeros_like(C)
    C_low[:, :4, :3] = rng.standard_normal((3, 4, 3))
    samples = {c: npc.chebval2d(sa, sr, C_low[i]) for i, c in enumerate(sg.COEFFICIENTS)}
    np.testing.assert_allclose(np.asarray(sg.fit_samples(samples, env, spec)), C_low, rtol=0, atol=1e-10)


def test_fit_samples_is_the_least_squares_solution(task) -> None:
    # Arbitrary (non-polynomial) data: compare with a dense lstsq on the Kronecker system.
    env = task.envelope
    spec = replace(task.surrogate, degree_alpha=10, degree_re=6)
    sa, sr = _scaled_node_coordinates(env)
    rng = np.random.default_rng(1)
    samples = {c: rng.standard_normal(sa.shape) for c in sg.COEFFICIENTS}
    W = np.asarray(sg.fit_samples(samples, env, spec))
    A = npc.chebvander2d(sa.ravel(), sr.ravel(), [spec.degree_alpha, spec.degree_re])
    for i, c in enumerate(sg.COEFFICIENTS):
        w_ref = np.linalg.lstsq(A, samples[c].ravel(), rcond=None)[0].reshape(spec.shape)
        np.testing.assert_allclose(W[i], w_ref, rtol=0, atol=1e-12)


def test_fit_rejects_degree_above_node_count(task) -> None:
    spec = replace(task.surrogate, degree_alpha=task.envelope.n_alpha)
    with pytest.raises(ValueError, match="degree too high"):
        sg.fit_samples({c: np.zeros((task.envelope.n_alpha, task.envelope.n_re))
                        for c in sg.COEFFICIENTS}, task.envelope, spec)


def test_evaluate_polynomial_part_matches_numpy_chebval(task) -> None:
    env = task.envelope
    spec = replace(task.surrogate, gate_slope=NO_GATE)
    rng = np.random.default_rng(5)
    C = rng.standard_normal((3,) + spec.shape)
    alpha_deg = rng.uniform(env.alpha_min_deg + 0.1, env.alpha_max_deg - 0.1, 200)
    log_re = rng.uniform(env.log_re_min, env.log_re_max, 200)
    sa = (alpha_deg - 0.5 * (env.alpha_min_deg + env.alpha_max_deg)) / (0.5 * (env.alpha_max_deg - env.alpha_min_deg))
    sr = (log_re - 0.5 * (env.log_re_min + env.log_re_max)) / (0.5 * (env.log_re_max - env.log_re_min))
    got = sg.evaluate(C, np.deg2rad(alpha_deg), 10.0 ** log_re, env, spec)
    got_jax = sg.evaluate(C, np.deg2rad(alpha_deg), 10.0 ** log_re, env, spec, JAX)
    for i in range(3):
        ref = npc.chebval2d(sa, sr, C[i])
        np.testing.assert_allclose(got[i], ref, rtol=1e-11, atol=1e-11 * np.abs(C[i]).sum())
        np.testing.assert_allclose(np.asarray(got_jax[i]), got[i], rtol=1e-12, atol=1e-12)


# ------------------------------------------------------------------- gate / blend
def test_point_evaluation_is_the_array_evaluation(task, W) -> None:
    """`evaluate_point` (plain floats, what the verifier's integrator calls) gives `evaluate`'s
    numbers inside the envelope, beyond its alpha edges (linear continuation, flat-plate blend)
    and beyond its Re edges (clamped)."""
    env, spec = task.envelope, task.surrogate
    rng = np.random.default_rng(3)
    alpha = np.deg2rad(rng.uniform(env.alpha_min_deg - 30, env.alpha_max_deg + 30, 300))
    re = 10.0 ** rng.uniform(env.log_re_min - 0.5, env.log_re_max + 0.5, 300)
    outside = (alpha < np.deg2rad(env.alpha_min_deg)) | (alpha > np.deg2rad(env.alpha_max_deg))
    assert outside.any() and not outside.all()  # both regimes are drawn
    ref = np.stack(sg.evaluate(W, alpha, re, env, spec), axis=1)
    got = [sg.evaluate_point(W, float(a), float(r), env, spec) for a, r in zip(alpha, re)]
    assert all(type(v) is float for v in got[0])
    np.testing.assert_allclose(np.array(got), ref, rtol=1e-12, atol=1e-12)


def test_far_outside_alpha_range_is_flat_plate(task, W) -> None:
    env, spec = task.envelope, task.surrogate
    for deg in (80.0, -80.0, 60.0, -135.0):
        a = np.full(3, np.deg2rad(deg))
        re = np.array([1e3, 3e4, 1e5])
        cl, cd, cm = sg.evaluate(W, a, re, env, spec)
        s, c = np.sin(a), np.cos(a)
        np.testing.assert_allclose(cl, 2 * s * c, rtol=0, atol=1e-6)
        np.testing.assert_allclose(cd, 2 * s ** 2, rtol=0, atol=1e-6)
        np.testing.assert_allclose(cm, -0.5 * s * c, rtol=0, atol=1e-6)


def _gate_by_hand(alpha_deg: float, env: sg.Envelope, slope: float, margin_deg: float) -> float:
    lo, hi = np.deg2rad(env.alpha_min_deg - margin_deg), np.deg2rad(env.alpha_max_deg + margin_deg)
    a = np.deg2rad(alpha_deg)
    return float(0.5 * (np.tanh(slope * (a - lo)) - np.tanh(slope * (a - hi))))


def test_gate_values(task) -> None:
    env, spec = task.envelope, task.surrogate
    slope, margin = spec.gate_slope, spec.gate_margin_deg

    def gate(a_deg: float, m: float = margin, ops=NUMPY) -> float:
        return float(sg.gate(np.deg2rad(a_deg), env, slope, ops, m))

    for a_deg in (-90.0, -27.0, -20.0, -5.0, 0.0, 13.0, 20.0, 24.0, 60.0):
        for m in (0.0, margin):
            assert gate(a_deg, m) == pytest.approx(_gate_by_hand(a_deg, env, slope, m), rel=1e-13, abs=1e-14)
            assert gate(a_deg, m, JAX) == pytest.approx(gate(a_deg, m), rel=1e-13, abs=1e-14)
    # Mid envelope ~1; exactly 1/2 (up to the far tanh) at the widened edges; ~0 far outside.
    assert abs(gate(0.0) - 1.0) < 1e-5
    for edge in (env.alpha_min_deg - margin, env.alpha_max_deg + margin):
        assert gate(edge) == pytest.approx(0.5, abs=1e-6)
    assert gate(80.0) < 1e-12 and gate(-80.0) < 1e-12
    # The task's claim (tasks/perching.toml): gate >= 0.99 on the whole envelope.
    a = np.linspace(env.alpha_min_deg, env.alpha_max_deg, 401)
    assert np.min(sg.gate(np.deg2rad(a), env, slope, NUMPY, margin)) >= 0.99
    # Margin 0 (the paper code) puts the 0.5 points on the envelope's edges.
    assert gate(20.0, 0.0) == pytest.approx(0.5, abs=1e-6)


def test_mid_envelope_evaluate_is_polynomial(task, W) -> None:
    env, spec = task.envelope, task.surrogate
    a, re = np.array([0.0, np.deg2rad(5.0)]), np.array([1e4, 3e4])
    blended = sg.evaluate(W, a, re, env, spec)
    poly = sg.evaluate(W, a, re, env, replace(spec, gate_slope=NO_GATE))
    for b, q in zip(blended, poly):
        np.testing.assert_allclose(b, q, rtol=0, atol=1e-4)


def test_clamping_and_blend_formula_outside_envelope(task, W) -> None:
    env, spec = task.envelope, task.surrogate
    # Re outside: coefficients freeze at the edge (exact).
    a = np.deg2rad(np.array([-10.0, 3.0, 12.0]))
    for lo, edge in ((1e2, env.re_min), (1e7, env.re_max)):
        out = sg.evaluate(W, a, np.full(3, lo), env, spec)
        ref = sg.evaluate(W, a, np.full(3, edge), env, spec)
        for o, r in zip(out, ref):
            np.testing.assert_allclose(o, r, rtol=0, atol=1e-14)
    # Beyond the envelope: gate * (P(edge) + dP/ds(edge) (s - edge)) + (1 - gate) * flat plate,
    # the polynomial continued linearly in scaled alpha (numpy's chebder as the reference).
    sr = (2 * np.log10(2e4) - env.log_re_min - env.log_re_max) / (env.log_re_max - env.log_re_min)
    for a_deg, edge in ((24.0, 1.0), (30.0, 1.0), (-35.0, -1.0)):
        g = _gate_by_hand(a_deg, env, spec.gate_slope, spec.gate_margin_deg)
        assert 1e-3 < g < 1 - 1e-3
        a = np.deg2rad(a_deg)
        s_raw = (2 * a - env.alpha_min - env.alpha_max) / (env.alpha_max - env.alpha_min)
        raw = [npc.chebval2d(edge, sr, W[i]) + (s_raw - edge) * npc.chebval2d(edge, sr, npc.chebder(W[i], axis=0))
               for i in range(3)]
        plate = (np.sin(2 * a), 2 * np.sin(a) ** 2, -0.25 * np.sin(2 * a))
        got = sg.evaluate(W, np.array([a]), np.array([2e4]), env, spec)
        for i in range(3):
            assert float(got[i][0]) == pytest.approx(g * raw[i] + (1 - g) * plate[i], rel=1e-10, abs=1e-12)


def test_surrogate_is_c1_across_alpha_edges(task, W) -> None:
    """Value and alpha-slope are continuous at the envelope's alpha edges (finite differences)."""
    env, spec = task.envelope, replace(task.surrogate, gate_slope=NO_GATE)
    for edge in (env.alpha_min, env.alpha_max):
        for eps in (1e-6,):
            lo = sg.evaluate(W, np.array([edge - eps, edge - 2 * eps]), np.full(2, 2e4), env, spec)
            hi = sg.evaluate(W, np.array([edge + eps, edge + 2 * eps]), np.full(2, 2e4), env, spec)
            for l, h in zip(lo, hi):
                slope_lo = (l[0] - l[1]) / eps
                slope_hi = (h[1] - h[0]) / eps
                # the jump over 2 eps is what the slope explains; a frozen (clamped)
                # polynomial would make slope_hi 0 instead
                assert abs(h[0] - l[0]) <= 2 * eps * abs(slope_lo) * 1.01 + 1e-12
                assert slope_hi == pytest.approx(slope_lo, rel=5e-3, abs=1e-3)


def test_fit_flat_plate_reproduces_flat_plate_inside(task) -> None:
    env, spec = task.envelope, replace(task.surrogate, gate_slope=NO_GATE)
    W = sg.fit_flat_plate(env, spec)
    a = np.deg2rad(np.linspace(-19.0, 19.0, 50))
    cl, cd, cm = sg.evaluate(W, a, np.full(50, 1e4), env, spec)
    np.testing.assert_allclose(cl, np.sin(2 * a), atol=1e-12)
    np.testing.assert_allclose(cd, 2 * np.sin(a) ** 2, atol=1e-12)
    np.testing.assert_allclose(cm, -0.25 * np.sin(2 * a), atol=1e-12)
    # No Re dependence: only the first Re column is nonzero.
    assert np.max(np.abs(W[:, :, 1:])) < 1e-12


# --------------------------------------------------------------- differentiability
def test_fit_jacobian_matches_finite_differences(task) -> None:
    env = task.envelope
    spec = replace(task.surrogate, model_size="xsmall")
    d0 = np.asarray(geometry.NACA4412, dtype=float)
    jac = np.asarray(jax.jacfwd(lambda d: sg.fit(d, env, spec))(d0))       # (3, ka, kr, 18)
    assert jac.shape == (3,) + spec.shape + (18,)
    h = 1e-6
    for j in (0, 4, 9, 16, 17):
        e = np.zeros(18)
        e[j] = h
        fd = (np.asarray(sg.fit(d0 + e, env, spec)) - np.asarray(sg.fit(d0 - e, env, spec))) / (2 * h)
        col = jac[..., j]
        scale = np.max(np.abs(col))
        assert scale > 1e-3, j                  # the design really moves the surrogate
        assert np.max(np.abs(col - fd)) / scale < 1e-5, j
        # The largest few coefficient sensitivities, entry by entry.
        for idx in np.argsort(np.abs(col).ravel())[-5:]:
            ref = fd.ravel()[idx]
            assert abs(col.ravel()[idx] - ref) <= 1e-5 * abs(ref), (j, idx)


def test_fit_survives_new_spec_without_prewarmed_model(task) -> None:
    env = task.envelope
    try:
        nfj.load_model.cache_clear()
        sg.fit(geometry.NACA4412, env, replace(task.surrogate, model_size="xxsmall",
                                                degree_alpha=5, degree_re=3))
        W = sg.fit(geometry.NACA4412, env, replace(task.surrogate, model_size="xxsmall",
                                                    degree_alpha=6, degree_re=3))
        assert np.all(np.isfinite(np.asarray(W)))
    finally:
        # Never leave tracers in the cache for other tests.
        nfj.load_model.cache_clear()
        _prewarm_models("xxxlarge", "xsmall", "xxsmall")


# ---------------------------------------------------------------- CasADi copy (OCP)
def test_ocp_aero_function_matches_numpy_evaluate(task, W) -> None:
    from codesign.inner.ocp import GliderOCP

    ocp = GliderOCP(task.with_overrides(horizon=6))
    w = np.asarray(W).ravel()
    assert w.size == ocp.n_w == task.surrogate.n_coefficients
    rng = np.random.default_rng(9)
    alpha = np.deg2rad(np.concatenate([rng.uniform(-20, 20, 60), rng.uniform(-90, 90, 60),
                                       [-20.0, 20.0, 0.0]]))
    log_re = np.concatenate([rng.uniform(3, 5, 60), rng.uniform(2, 6, 60), [1.5, 6.5, 4.0]])
    cl, cd, cm = sg.evaluate(W, alpha, 10.0 ** log_re, task.envelope, task.surrogate, NUMPY)
    for k in range(alpha.size):
        out = np.asarray(ocp.aero_fn([alpha[k], log_re[k]], w)).ravel()
        ref = np.array([cl[k], cd[k], cm[k]])
        np.testing.assert_allclose(out, ref, rtol=1e-12, atol=1e-12)
