"""The design -> aerodynamics map's two models against independent references: the reference
model against the `neuralfoil` package itself, the scan-based surrogate against the array
one, the screening fit against NeuralFoil to the convergence study's tolerance, and the batched
point models' derivatives against finite differences."""

from __future__ import annotations

import numpy as np
import pytest

from codesign.aero import aerodynamics as aero
from codesign import geometry
from codesign.aero import surrogate as sg
from codesign.aero.backend import NUMPY
from codesign.inner.glider import flat_plate
from codesign.task import load_task

from conftest import perturbed_designs


#: perching with the envelope fit (the task file's until issue #25 switched on the fit over the gate's
#: range): these tests compare the fit with NeuralFoil and numpy on the envelope's own grid
ENVELOPE_FIT = dict(fit_alpha_deg=0.0, fit_n_alpha=0, degree_alpha=20)


@pytest.fixture(scope="module")
def task():
    return load_task("perching").with_overrides(**ENVELOPE_FIT)


def _random_points(task, n, seed, alpha_deg=None):
    rng = np.random.default_rng(seed)
    env = task.envelope
    lo, hi = (env.alpha_min_deg, env.alpha_max_deg) if alpha_deg is None else alpha_deg
    return np.stack([np.deg2rad(rng.uniform(lo, hi, n)), rng.uniform(env.log_re_min, env.log_re_max, n)], 1)


def _package(task, design, Z):
    """gate NF + (1 - gate) plate with NF from the neuralfoil package (not our port)."""
    import neuralfoil

    env, spec = task.envelope, task.surrogate
    nf = neuralfoil.get_aero_from_kulfan_parameters(geometry.to_kulfan_dict(design), alpha=np.rad2deg(Z[:, 0]),
                                                    Re=10.0 ** Z[:, 1], model_size=spec.model_size)
    g = sg.gate(Z[:, 0], env, spec.gate_slope, NUMPY, spec.gate_margin_deg)
    plate = np.stack(flat_plate(Z[:, 0]), 1)
    return np.stack([g * nf[k] + (1 - g) * plate[:, i] for i, k in enumerate(("CL", "CD", "CM"))], 1)


@pytest.mark.parametrize("which", ["naca", "perturbed"])
def test_reference_model_is_neuralfoil_itself(task, which):
    design = geometry.NACA4412 if which == "naca" else perturbed_designs(3, 1)[0]
    for lo_hi, seed in (((-20.0, 20.0), 0), ((20.0, 27.0), 1), ((-27.0, -20.0), 2)):  # envelope, gate bands
        Z = _random_points(task, 200, seed, lo_hi)
        got = aero.reference_model(design, task).values(Z)
        np.testing.assert_allclose(got, _package(task, design, Z), rtol=1e-9, atol=1e-10)


def test_reference_model_clamps_re_like_the_surrogate(task):
    Z = np.array([[0.1, 2.0], [0.1, task.envelope.log_re_min], [0.1, 6.0], [0.1, task.envelope.log_re_max]])
    v = aero.reference_model(geometry.NACA4412, task).values(Z)
    np.testing.assert_array_equal(v[0], v[1])
    np.testing.assert_array_equal(v[2], v[3])


def test_point_jax_is_the_surrogate(task):
    """The loop-based surrogate (any degree) against `surrogate.evaluate`, inside and far outside
    the envelope (the linear continuation, the gate, the Re clamp)."""
    W = np.asarray(sg.fit(geometry.NACA4412, task.envelope, task.surrogate))
    Z = _random_points(task, 300, 4, (-70.0, 70.0))
    Z[:, 1] = np.random.default_rng(5).uniform(2.0, 6.0, len(Z))
    model = aero.surrogate_model(W, task.envelope, task.surrogate)
    ref = np.stack(sg.evaluate(W, Z[:, 0], 10.0 ** Z[:, 1], task.envelope, task.surrogate), 1)
    np.testing.assert_allclose(model.values(Z), ref, rtol=1e-12, atol=1e-12)


# under `make test-slow` (issue #25 kept the default suite under 5 minutes): NeuralFoil's point derivatives against finite differences (19 s); the model OCP's tests check its solves
@pytest.mark.slow
def test_point_model_derivatives_match_finite_differences(task):
    design = perturbed_designs(7, 1)[0]
    Z = _random_points(task, 6, 8, (-26.0, 26.0))
    lam = np.random.default_rng(9).standard_normal((len(Z), 3))
    for model in (aero.reference_model(design, task), aero.screening_model(design, task)):
        v, J = model.jacobians(Z)
        np.testing.assert_allclose(v, model.values(Z), rtol=1e-13)
        H = model.hessians(Z, lam)
        eps = 1e-6
        for k in range(2):
            e = np.zeros(2)
            e[k] = eps
            jfd = (model.values(Z + e) - model.values(Z - e)) / (2 * eps)
            np.testing.assert_allclose(J[:, :, k], jfd, rtol=1e-5, atol=1e-6)
            gp, gm = (np.einsum("pi,pij->pj", lam, model.jacobians(Z + s * e)[1]) for s in (1, -1))
            np.testing.assert_allclose(H[:, :, k], (gp - gm) / (2 * eps), rtol=1e-4, atol=1e-5)
        np.testing.assert_allclose(H, np.swapaxes(H, 1, 2), atol=1e-8)


def test_screening_fit_is_neuralfoil_to_the_studys_tolerance(task):
    """The screening fit against NeuralFoil over the envelope and the gate band, to the
    convergence study's figures for 120 x 72 (reports/reference_fit.md: RMS CL 0.0050 in the
    envelope and 0.0011 in the gate band, medians over the 14 designs; NACA 4412 here 0.0056):
    bounded at 8e-3 and 3e-3 (CM at 1.5e-3), and at least half the task surrogate's error."""
    design = geometry.NACA4412
    W = np.asarray(sg.fit(design, task.envelope, task.surrogate))
    task_model = aero.surrogate_model(W, task.envelope, task.surrogate)
    screen, ref = aero.screening_model(design, task), aero.reference_model(design, task)
    for lo_hi, cl_max in (((-20.0, 20.0), 8e-3), ((20.0, 27.0), 3e-3)):
        Z = _random_points(task, 2000, 11, lo_hi)
        r = ref.values(Z)
        e_screen, e_task = screen.values(Z) - r, task_model.values(Z) - r
        rms = lambda e: np.sqrt(np.mean(e ** 2, axis=0))  # noqa: E731
        assert rms(e_screen)[0] <= cl_max and rms(e_screen)[2] <= 1.5e-3, (lo_hi, rms(e_screen))
        assert rms(e_screen)[0] < 0.5 * rms(e_task)[0], (lo_hi, rms(e_screen), rms(e_task))


def test_screening_grid_keeps_the_gate(task):
    grid, spec = aero.screening_grid(task)
    a = np.deg2rad(np.linspace(-60, 60, 241))
    np.testing.assert_allclose(sg.gate(a, grid, spec.gate_slope, NUMPY, spec.gate_margin_deg),
                               sg.gate(a, task.envelope, task.surrogate.gate_slope, NUMPY,
                                       task.surrogate.gate_margin_deg), atol=1e-14)
    assert (grid.alpha_min_deg, grid.alpha_max_deg) == (-task.score.screen_alpha_deg, task.score.screen_alpha_deg)
    assert spec.shape == (task.score.screen_degree_alpha + 1, task.score.screen_degree_re + 1)


def test_a_fit_over_the_gates_range_keeps_the_constraints_and_the_gate(task):
    """[surrogate] fit_alpha_deg: the polynomial is fitted over +-35 deg on its own nodes, the
    gate is the same function, the upper constraints are the envelope's (the same numbers), and in
    the gate band the fit is NeuralFoil's where the envelope fit's linear continuation is not."""
    wide = task.with_overrides(fit_alpha_deg=35.0, fit_n_alpha=56, degree_alpha=28)
    grid, spec = wide.fit_grid()
    assert (grid.alpha_min_deg, grid.alpha_max_deg, grid.n_alpha, grid.n_re) == (-35.0, 35.0, 56, task.envelope.n_re)
    a = np.deg2rad(np.linspace(-60, 60, 121))
    np.testing.assert_allclose(sg.gate(a, grid, spec.gate_slope, NUMPY, spec.gate_margin_deg),
                               sg.gate(a, task.envelope, task.surrogate.gate_slope, NUMPY,
                                       task.surrogate.gate_margin_deg), atol=1e-14)
    W0, g0, s0 = aero.task_maps(geometry.NACA4412, task)
    W1, g1, s1 = aero.task_maps(geometry.NACA4412, wide)
    assert np.asarray(W1).shape == (3, 29, 13)
    np.testing.assert_array_equal(np.asarray(g1), np.asarray(g0))
    assert float(s1["lift_to_drag_mean"]) == float(s0["lift_to_drag_mean"])
    assert wide.fingerprint() != task.fingerprint() and task.fit_grid() == (task.envelope, task.surrogate)
    Z = _random_points(task, 500, 21, (20.0, 27.0))
    ref = aero.reference_model(geometry.NACA4412, task).values(Z)
    err = lambda W, g, s: np.sqrt(np.mean((aero.surrogate_model(W, g, s).values(Z) - ref)[:, 0] ** 2))  # noqa: E731
    assert err(W1, grid, spec) < 0.1 * err(W0, task.envelope, task.surrogate)
