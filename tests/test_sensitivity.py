"""Implicit gradients through the OCP against finite differences (short horizons)."""

from __future__ import annotations

import numpy as np
import pytest

from codesign.aero import aerodynamics as aero
from codesign import geometry
from codesign.evaluator import Evaluator
from codesign.gradcheck import fd_steps, gradcheck
from codesign.inner.ocp import GliderOCP
from codesign.inner.sensitivity import OCPSensitivity, banded_solve, barrier_weights, strictly_active
from codesign.task import load_task

from conftest import PLAIN

STATE = [-8.5, 0.0, 0.0, 0.0, 6.0, 3.0, 0.0]


@pytest.fixture(scope="module")
def short_task():
    return load_task("perching").with_overrides(horizon=16, initial_states=[STATE], **PLAIN)


@pytest.fixture(scope="module")
def solved(short_task):
    ocp = GliderOCP(short_task)
    W = np.asarray(aero.task_maps(geometry.NACA4412, short_task)[0]).ravel()
    sol = ocp.solve(W, np.array(STATE), tol=1e-10)
    assert sol.success, sol.status
    return ocp, W, sol


def test_three_adjoint_solvers_agree(solved):
    ocp, W, sol = solved
    sens = OCPSensitivity(ocp)
    g = {m: sens.gradient(sol, W, m).grad_w for m in ("banded", "sparse", "dense")}
    scale = np.max(np.abs(g["dense"]))
    assert scale > 0
    for m in ("banded", "sparse"):
        assert np.max(np.abs(g[m] - g["dense"])) <= 1e-8 * scale


def test_dphi_dw_matches_finite_differences_along_random_directions(solved):
    """Directional derivative in w space, central differences with precise warm solves."""
    ocp, W, sol = solved
    grad = OCPSensitivity(ocp).gradient(sol, W).grad_w
    rng = np.random.default_rng(3)
    for _ in range(3):
        d = rng.standard_normal(W.size)
        d /= np.linalg.norm(d)
        eps = 1e-5
        hi = ocp.solve(W + eps * d, np.array(STATE), sol, warm=True, tol=1e-10)
        lo = ocp.solve(W - eps * d, np.array(STATE), sol, warm=True, tol=1e-10)
        assert hi.success and lo.success
        fd = (hi.terminal_cost - lo.terminal_cost) / (2 * eps)
        assert grad @ d == pytest.approx(fd, rel=1e-3, abs=1e-6)


@pytest.mark.slow  # tens of CPU s: `make test-slow` (README, "Tests")
def test_gradcheck_all_18_parameters_short_horizon(short_task):
    r = gradcheck(Evaluator(short_task))
    assert len(r["grad"]) == len(r["fd"]) == len(r["rel_err"]) == 18
    assert sum(r["significant"]) >= 10
    assert r["max_rel_err"] <= 1e-3, r


def test_fd_steps_never_cross_a_bound(short_task):
    lower, upper = short_task.design_box()
    psi = geometry.NACA4412.copy()
    psi[17] = 1e-7  # TE thickness almost zero
    steps = fd_steps(psi, 1e-4, lower, upper)
    assert np.all(steps > 0)
    assert np.all(psi - steps > lower) and np.all(psi + steps < upper)
    assert psi[17] - steps[17] > 0
    psi[17] = upper[17] - 1e-7  # just under the task's TE bound 0.01 (the sanity box's is 0.05)
    steps = fd_steps(psi, 1e-4, lower, upper)
    assert psi[17] + steps[17] < upper[17] == 0.01
    psi[17] = upper[17]         # on the bound: no central difference fits
    with pytest.raises(geometry.DesignError, match="TE_thickness = 0.01"):
        fd_steps(psi, 1e-4, lower, upper)


def test_active_set_uses_complementarity():
    lam = np.array([1e-2, 1e-9, 4e-9, 0.0, 3e-6, 1e-3])
    val = np.array([1e-9, 1e-2, 7e-2, 0.5, 3e-6, 1e-8])
    lo, hi = np.zeros(6), np.ones(6)
    assert strictly_active(lam, val, lo, hi).tolist() == [True, False, False, False, False, False]
    w = barrier_weights(lam, val, lo, hi)
    # ratio 1e7 active, 1e-7 and 6e-8 inactive, 0 inactive; 1 and 1e5 keep the barrier's curvature
    assert w[:4].tolist() == [0.0, 0.0, 0.0, 0.0]
    assert w[4] == pytest.approx(1.0) and w[5] == pytest.approx(1e5)


def test_banded_solve_matches_dense_on_a_random_chain():
    """A random symmetric block-chain matrix, scrambled: RCM + banded LU recovers the solution."""
    import scipy.sparse as sp

    rng = np.random.default_rng(0)
    n, b = 300, 4
    A = sp.diags([rng.standard_normal(n - k) for k in range(b + 1)], list(range(b + 1)))
    K = (A + A.T + sp.identity(n) * 10).tocsc()
    p = rng.permutation(n)
    K = K[p][:, p].tocsc()
    x = rng.standard_normal(n)
    np.testing.assert_allclose(banded_solve(K, K @ x), x, rtol=1e-9, atol=1e-9)


# under `make test-slow` (issue #25 kept the default suite under 5 minutes): 13 s; the float64 chain rule
# against finite differences stays in the default suite
@pytest.mark.slow
def test_chain_rule_in_float32_matches_float64_and_finite_differences():
    """The chain rule's float32 network passes against float64 (1e-4 relative) and dg/dpsi
    against central differences of the float64 constraint map."""
    task = load_task("perching")
    psi = geometry.NACA4412.copy()
    cot = np.random.default_rng(0).standard_normal((3,) + task.surrogate.shape)
    g32, _, j32 = (np.asarray(x) for x in aero.design_gradients(psi, task, cot, "float32"))
    g64, _, j64 = (np.asarray(x) for x in aero.design_gradients(psi, task, cot, "float64"))
    assert np.max(np.abs(g32 - g64)) <= 1e-4 * np.max(np.abs(g64))
    assert np.max(np.abs(j32 - j64)) <= 1e-4 * np.max(np.abs(j64))
    for i in (0, 9, 16):  # an upper weight, a lower weight, the LE weight
        e = np.zeros(18)
        e[i] = 1e-5
        fd = (np.asarray(aero.task_maps(psi + e, task)[1]) - np.asarray(aero.task_maps(psi - e, task)[1])) / 2e-5
        assert np.allclose(j32[:, i], fd, rtol=1e-3, atol=1e-6), (i, j32[:, i], fd)


@pytest.mark.slow
def test_dphi_dw_on_the_task_mesh_where_the_active_set_threshold_mattered():
    """Perching's full 60 x 4 graded mesh, state 3, solved precisely: the directional
    derivative along random w directions against central differences to 1e-4. With the old
    threshold CLEAR_RATIO = 1e4 (bounds with multiplier/distance 1e4-1e6 held as equalities)
    it was off by 3.0e-4 (benchmarks/studies/active_set_threshold.py)."""
    task = load_task("perching")
    ev = Evaluator(task)
    rec = ev.evaluate(geometry.NACA4412, use_cache=False)
    W = np.asarray(rec.W, float).ravel()
    x0 = np.asarray(task.ocp.initial_states[2], float)
    sol = ev.ocp.solve(W, x0, rec.solutions[2], warm=True, tol=1e-10)
    assert sol.success, sol.status
    grad = OCPSensitivity(ev.ocp).gradient(sol, W).grad_w
    rng = np.random.default_rng(0)
    for _ in range(2):
        d = rng.standard_normal(W.size) * np.maximum(np.abs(W), 1e-3 * np.abs(W).max())
        hi = ev.ocp.solve(W + 1e-6 * d, x0, sol, warm=True, tol=1e-10)
        lo = ev.ocp.solve(W - 1e-6 * d, x0, sol, warm=True, tol=1e-10)
        assert hi.success and lo.success
        fd = (hi.terminal_cost - lo.terminal_cost) / 2e-6
        assert grad @ d == pytest.approx(fd, rel=1e-4)

