"""Tests for codesign.aero.neuralfoil_jax against the neuralfoil 0.3.3 package."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from codesign import geometry as g
from codesign.aero import neuralfoil_jax as nfj

N_CASES = 300


@pytest.fixture(scope="module")
def nf():
    """The reference numpy implementation (imports aerosandbox, so loaded lazily)."""
    import neuralfoil

    return neuralfoil


@pytest.fixture(scope="module")
def cases() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Designs (N, 18) near NACA 4412, alpha (N,) in deg over [-180, 180], Re (N,) in [1e2, 1e7]."""
    rng = np.random.default_rng(20240)
    designs = g.NACA4412 + 0.02 * rng.standard_normal((N_CASES, 18))
    designs[:, 17] = np.clip(designs[:, 17], 0.0, None)
    alpha = rng.uniform(-180.0, 180.0, N_CASES)
    Re = 10 ** rng.uniform(2.0, 7.0, N_CASES)
    return designs, alpha, Re


_batched_aero = jax.jit(jax.vmap(nfj.aero, in_axes=(None, 0, 0, 0, 0, 0, 0)))


def _assert_close(got: dict, ref: dict, tol: float = 1e-10) -> dict[str, float]:
    """|got - ref| <= tol * max(1, |ref|) for every output; returns max abs differences."""
    diffs = {}
    for key in nfj.OUTPUT_KEYS:
        r = np.asarray(ref[key])
        err = np.abs(np.asarray(got[key]) - r)
        diffs[key] = float(err.max())
        worst = int(np.argmax(err / np.maximum(1.0, np.abs(r))))
        assert err[worst] <= tol * max(1.0, abs(r[worst])), (key, err[worst], r[worst])
    return diffs


def test_float64_enabled() -> None:
    assert jax.config.jax_enable_x64
    assert nfj.load_model("xxsmall").weights[0].dtype == jnp.float64


def test_unknown_model_size() -> None:
    with pytest.raises(ValueError, match="xxxlarge"):
        nfj.load_model("huge")


def test_load_model_structure_and_cache() -> None:
    m = nfj.load_model("medium")
    assert m is nfj.load_model("medium")
    assert len(m.weights) == 5 and m.weights[0].shape == (64, 25)
    assert m.weights[-1].shape == (4, 64) and m.biases[-1].shape == (4,)
    assert m.mean_inputs.shape == (25,) and m.inv_cov_inputs.shape == (25, 25)


@pytest.mark.parametrize("model_size", nfj.MODEL_SIZES)
def test_matches_neuralfoil(nf, cases, model_size: str) -> None:
    designs, alpha, Re = cases
    ones = np.ones(N_CASES)
    got = _batched_aero(nfj.load_model(model_size), designs, alpha, Re, 9.0 * ones, ones, ones)
    ref = nf.get_aero_from_kulfan_parameters(
        g.to_kulfan_dict(designs), alpha, Re, model_size=model_size
    )
    diffs = _assert_close(got, ref)
    print(model_size, diffs)


def test_matches_neuralfoil_ncrit_xtr_and_batched_design(nf, cases) -> None:
    designs, alpha, Re = cases
    rng = np.random.default_rng(7)
    n_crit = rng.uniform(4.0, 14.0, N_CASES)
    xtr_u, xtr_l = rng.uniform(0.0, 1.0, (2, N_CASES))
    model = nfj.load_model("xlarge")
    ref = nf.get_aero_from_kulfan_parameters(
        g.to_kulfan_dict(designs), alpha, Re, n_crit, xtr_u, xtr_l, model_size="xlarge"
    )
    _assert_close(_batched_aero(model, designs, alpha, Re, n_crit, xtr_u, xtr_l), ref)
    # design with a leading batch axis, no vmap
    _assert_close(jax.jit(nfj.aero)(model, designs, alpha, Re, n_crit, xtr_u, xtr_l), ref)


def test_broadcasting_shapes() -> None:
    model = nfj.load_model("xsmall")
    alpha = jnp.linspace(-5, 10, 3)[:, None]
    out = jax.jit(nfj.aero)(model, g.NACA4412, alpha, jnp.array([1e5, 3e5, 1e6, 3e6]))
    for key in nfj.OUTPUT_KEYS:
        assert out[key].shape == (3, 4)
    scalar = jax.jit(nfj.aero)(model, g.NACA4412, 2.5, 1e6)
    for key in nfj.OUTPUT_KEYS:
        assert scalar[key].shape == ()
        np.testing.assert_allclose(scalar[key], out[key][1, 2], rtol=1e-13, atol=1e-15)


def test_jit_equals_eager() -> None:
    model = nfj.load_model("small")
    a, re = jnp.linspace(-10, 15, 7), jnp.geomspace(1e4, 1e6, 7)
    eager = nfj.aero(model, g.NACA4412, a, re)
    jitted = jax.jit(nfj.aero)(model, g.NACA4412, a, re)
    for key in nfj.OUTPUT_KEYS:
        np.testing.assert_allclose(jitted[key], eager[key], rtol=1e-13, atol=1e-15)


def test_vmap_over_designs_and_alpha() -> None:
    model = nfj.load_model("small")
    designs = jnp.stack([g.NACA4412, g.NACA4412 * 0.9])
    alphas = jnp.array([2.0, 6.0])
    out = jax.jit(jax.vmap(nfj.aero, in_axes=(None, 0, 0, None)))(model, designs, alphas, 2e5)
    single_fn = jax.jit(nfj.aero)
    for i in range(2):
        single = single_fn(model, designs[i], alphas[i], 2e5)
        for key in nfj.OUTPUT_KEYS:
            np.testing.assert_allclose(out[key][i], single[key], rtol=1e-13, atol=1e-15)


def _central_fd(f, x: np.ndarray, h: float = 1e-6) -> np.ndarray:
    """Central finite differences of f: R^shape -> R^4 at x; shape (4,) + x.shape."""
    cols = []
    for i in np.ndindex(x.shape):
        e = np.zeros_like(x)
        e[i] = h
        cols.append((np.asarray(f(x + e)) - np.asarray(f(x - e))) / (2 * h))
    return np.stack(cols, axis=-1).reshape((4,) + x.shape)


def _stacked(model: nfj.NeuralFoilModel, design, alpha, Re) -> jax.Array:
    """The four outputs of ``aero`` stacked in OUTPUT_KEYS order, shape (4,)."""
    out = nfj.aero(model, design, alpha, Re)
    return jnp.stack([out[k] for k in nfj.OUTPUT_KEYS])


_value = jax.jit(_stacked)
_jac_design = jax.jit(jax.jacrev(_stacked, argnums=1))
_jac_alpha = jax.jit(jax.jacrev(_stacked, argnums=2))


@pytest.mark.parametrize("alpha, Re", [(3.0, 2e5), (-8.0, 1.5e6)])
def test_grad_design_matches_fd(alpha: float, Re: float) -> None:
    model = nfj.load_model("xxxlarge")
    design = g.NACA4412 + 0.01 * np.random.default_rng(1).standard_normal(18)
    design[17] = g.NACA4412[17]  # keep TE >= 0: at TE < 0 (outside training data) CL is so
    # sharply curved in TE that h = 1e-6 central differences are off by ~5e-4 relative
    jac = np.asarray(_jac_design(model, design, alpha, Re))
    fd = _central_fd(lambda d: _value(model, d, alpha, Re), design)
    for i, key in enumerate(nfj.OUTPUT_KEYS):
        rel = np.max(np.abs(jac[i] - fd[i])) / np.max(np.abs(jac[i]))
        assert rel < 1e-5, (key, rel)


def test_grad_alpha_matches_fd() -> None:
    model = nfj.load_model("xxxlarge")
    alpha = np.array(4.0)
    jac = np.asarray(_jac_alpha(model, g.NACA4412, alpha, 3e5))
    fd = _central_fd(lambda a: _value(model, g.NACA4412, a, 3e5), alpha)
    np.testing.assert_allclose(jac, fd, rtol=1e-5, atol=0)
    # jax.grad of a single output works too
    grad_cl = jax.jit(jax.grad(lambda m, a: nfj.aero(m, g.NACA4412, a, 3e5)["CL"], argnums=1))
    np.testing.assert_allclose(grad_cl(model, 4.0), jac[1], rtol=1e-12)


def test_design_jacobian_matches_jacfwd() -> None:
    model = nfj.load_model("medium")
    a, re = jnp.linspace(-10, 15, 5), jnp.geomspace(1e4, 1e6, 5)
    jac = jax.jit(nfj.design_jacobian)(model, g.NACA4412, a, re)
    ref = jax.jit(jax.jacfwd(nfj.aero, argnums=1))(model, g.NACA4412, a, re)
    for key in nfj.OUTPUT_KEYS:
        assert jac[key].shape == (5, 18)
        np.testing.assert_allclose(jac[key], ref[key], rtol=1e-10, atol=1e-12)


def test_naca4412_sanity() -> None:
    out = nfj.aero_numpy(g.NACA4412, 5.0, 1e5, model_size="xxxlarge")
    assert isinstance(out["CL"], np.ndarray)
    assert 0.5 < float(out["CL"]) < 1.2
    assert 0.0 < float(out["CD"]) < 0.05
    assert float(out["analysis_confidence"]) > 0.5


def test_aero_numpy_validates_design() -> None:
    with pytest.raises(g.DesignError):
        nfj.aero_numpy(np.zeros(17), 5.0, 1e5)
