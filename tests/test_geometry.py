"""Tests for codesign.geometry: NACA 4412 constant, CST coordinates, validation, I/O, rules."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from codesign import geometry as g
from codesign.task import load_task

#: The thickness rule's threshold: the task files' [constraints] thickness_min (5 % chord).
T_MIN = load_task("perching").constraints.thickness_min


@pytest.fixture(scope="module")
def asb_families():
    """AeroSandbox's airfoil_families module (imported lazily: it is slow to import)."""
    from aerosandbox.geometry.airfoil import airfoil_families

    return airfoil_families


def test_constants_shapes() -> None:
    assert g.N_PARAMS == 18
    assert len(g.PARAM_NAMES) == 18 and len(set(g.PARAM_NAMES)) == 18
    assert g.PARAM_NAMES[0] == "upper_0" and g.PARAM_NAMES[15] == "lower_7"
    assert g.PARAM_NAMES[16:] == ["leading_edge_weight", "TE_thickness"]
    for arr in (g.NACA4412, g.LOWER_BOUNDS, g.UPPER_BOUNDS):
        assert arr.shape == (18,) and arr.dtype == np.float64
    assert np.all(g.LOWER_BOUNDS < g.UPPER_BOUNDS)
    np.testing.assert_array_equal(g.validate_design(g.NACA4412), g.NACA4412)


def test_naca4412_matches_aerosandbox_fit() -> None:
    import aerosandbox as asb

    fit = asb.Airfoil("naca4412").to_kulfan_airfoil(n_weights_per_side=8)
    ref = g.from_kulfan_dict(fit.kulfan_parameters)
    np.testing.assert_allclose(g.NACA4412, ref, rtol=0, atol=1e-4)


@pytest.mark.parametrize("n", [2, 50, 100, 200])
def test_coordinates_match_aerosandbox(asb_families, n: int) -> None:
    rng = np.random.default_rng(n)
    for x in (g.NACA4412, g.NACA4412 + 0.05 * rng.standard_normal(18) * np.r_[np.ones(17), 0]):
        ref = asb_families.get_kulfan_coordinates(**g.to_kulfan_dict(x), n_points_per_side=n)
        got = g.coordinates(x, n_points_per_side=n)
        assert got.shape == (2 * n - 1, 2)
        np.testing.assert_allclose(got, ref, rtol=0, atol=1e-12)


def test_coordinates_selig_order() -> None:
    xy = g.coordinates(g.NACA4412, n_points_per_side=60)
    assert xy[0, 0] == 1.0 and xy[-1, 0] == 1.0 and xy[59, 0] == 0.0
    assert np.all(np.diff(xy[:60, 0]) < 0) and np.all(np.diff(xy[59:, 0]) > 0)
    # TE thickness split half/half.
    assert xy[0, 1] - xy[-1, 1] == pytest.approx(g.NACA4412[17], abs=1e-15)


def test_max_thickness_naca4412() -> None:
    t = g.max_thickness(g.NACA4412)
    assert t == pytest.approx(0.12, abs=2e-3)


def test_kulfan_dict_round_trip() -> None:
    d = g.to_kulfan_dict(g.NACA4412)
    assert set(d) == set(g.KULFAN_KEYS)
    assert d["upper_weights"].shape == (8,) and isinstance(d["TE_thickness"], float)
    np.testing.assert_array_equal(g.from_kulfan_dict(d), g.NACA4412)
    np.testing.assert_array_equal(g.validate_design(d), g.NACA4412)


def test_kulfan_dict_batched_layout() -> None:
    x = np.stack([g.NACA4412, g.NACA4412 * 0.5])
    d = g.to_kulfan_dict(x)
    assert d["upper_weights"].shape == (8, 2)  # NeuralFoil's vectorised layout
    np.testing.assert_array_equal(d["lower_weights"][:, 1], 0.5 * g.NACA4412[8:16])
    np.testing.assert_array_equal(d["TE_thickness"], x[:, 17])


def test_validate_accepts_list_and_ints() -> None:
    out = g.validate_design([0] * 18)
    assert out.dtype == np.float64 and out.shape == (18,)


@pytest.mark.parametrize(
    "bad, match",
    [
        (np.zeros(17), r"shape \(18,\)"),
        (np.zeros((1, 18)), r"shape \(18,\)"),
        (["a"] * 18, "numeric"),
        ([None] * 18, "numeric"),
        (np.r_[np.zeros(17), np.nan], "TE_thickness=nan"),
        (np.r_[np.inf, np.zeros(17)], "upper_0=inf"),
    ],
)
def test_validate_rejects_malformed(bad, match: str) -> None:
    with pytest.raises(g.DesignError, match=match):
        g.validate_design(bad)


def test_validate_rejects_out_of_bounds() -> None:
    x = g.NACA4412.copy()
    x[9] = 0.7
    with pytest.raises(g.DesignError, match="lower_1 = 0.7 is above its upper bound 0.5"):
        g.validate_design(x)
    x = g.NACA4412.copy()
    x[17] = -1e-3
    with pytest.raises(g.DesignError, match="TE_thickness = -0.001 is below its lower bound 0.0"):
        g.validate_design(x)


def test_design_error_is_value_error() -> None:
    assert issubclass(g.DesignError, ValueError)


def test_bad_kulfan_dicts() -> None:
    d = g.to_kulfan_dict(g.NACA4412)
    missing = {k: v for k, v in d.items() if k != "TE_thickness"}
    with pytest.raises(g.DesignError, match=r"missing \['TE_thickness'\]"):
        g.validate_design(missing)
    with pytest.raises(g.DesignError, match=r"unexpected \['upper'\]"):
        g.validate_design({**d, "upper": 1.0})
    with pytest.raises(g.DesignError, match="'upper_weights' must hold 8"):
        g.validate_design({**d, "upper_weights": d["upper_weights"][:7]})


def test_save_load_round_trip(tmp_path: Path) -> None:
    path = tmp_path / "design.json"
    x = g.NACA4412 + 1e-3 * np.arange(18) / 18
    g.save_design(path, x, name="test", seed=3)
    content = json.loads(path.read_text())
    assert content["name"] == "test" and content["seed"] == 3
    assert set(content["kulfan"]) == set(g.KULFAN_KEYS)
    np.testing.assert_array_equal(g.load_design(path), x)  # exact: json keeps repr()


def test_load_list_and_kulfan_forms(tmp_path: Path) -> None:
    p1 = tmp_path / "list.json"
    p1.write_text(json.dumps(g.NACA4412.tolist()))
    np.testing.assert_array_equal(g.load_design(p1), g.NACA4412)
    kulfan = g.to_kulfan_dict(g.NACA4412)
    d = {k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in kulfan.items()}
    p2 = tmp_path / "kulfan.json"
    p2.write_text(json.dumps(d))
    np.testing.assert_array_equal(g.load_design(p2), g.NACA4412)
    p3 = tmp_path / "wrapped.json"
    p3.write_text(json.dumps({"design": d, "note": "x"}))
    np.testing.assert_array_equal(g.load_design(p3), g.NACA4412)


def test_load_errors_name_the_file(tmp_path: Path) -> None:
    bad_json = tmp_path / "broken.json"
    bad_json.write_text("[0.1, 0.2,")
    with pytest.raises(g.DesignError, match="broken.json: not valid JSON"):
        g.load_design(bad_json)
    short = tmp_path / "short.json"
    short.write_text("[0.1, 0.2]")
    with pytest.raises(g.DesignError, match=r"short.json: design must have shape \(18,\)"):
        g.load_design(short)
    with pytest.raises(g.DesignError, match="absent.json: cannot read"):
        g.load_design(tmp_path / "absent.json")


def test_save_rejects_reserved_metadata(tmp_path: Path) -> None:
    with pytest.raises(g.DesignError, match="reserved"):
        g.save_design(tmp_path / "x.json", g.NACA4412, kulfan=1)


def test_naca4412_thickness_margin() -> None:
    margin = g.thickness_margin(g.NACA4412, T_MIN)
    assert margin.shape == (8,)
    # Fact: NACA 4412 satisfies the rule; smallest margin is at CST index 5
    # (upper_5 - lower_5 = 0.25181), i.e. 0.20181.
    assert np.all(margin > 0)
    assert int(np.argmin(margin)) == 5
    assert margin.min() == pytest.approx(0.20180998, abs=1e-8)
    assert g.te_margin(g.NACA4412) == pytest.approx(0.00257)


def test_thin_design_fails_thickness_rule() -> None:
    thin = g.NACA4412.copy()
    thin[8:16] = thin[:8] - 0.03  # 3% < 5%
    assert T_MIN == 0.05
    assert np.all(g.thickness_margin(thin, T_MIN) < 0)
    np.testing.assert_allclose(g.thickness_margin(thin, T_MIN), -0.02, atol=1e-12)
    np.testing.assert_allclose(g.thickness_margin(thin, 0.01), 0.02, atol=1e-12)  # t_min is the caller's


def test_margins_are_batched_and_jax_differentiable() -> None:
    import jax
    import jax.numpy as jnp

    batch = np.stack([g.NACA4412] * 3)
    assert g.thickness_margin(batch, T_MIN).shape == (3, 8)
    assert g.te_margin(batch).shape == (3,)
    jac = jax.jacobian(lambda x: g.thickness_margin(x, T_MIN))(jnp.asarray(g.NACA4412))
    expected = np.hstack([np.eye(8), -np.eye(8), np.zeros((8, 2))])
    np.testing.assert_array_equal(np.asarray(jac), expected)
    grad_te = jax.grad(g.te_margin)(jnp.asarray(g.NACA4412))
    np.testing.assert_array_equal(np.asarray(grad_te), np.eye(18)[17])


def test_check_in_box_names_parameter_value_bound_and_source() -> None:
    lower, upper = g.LOWER_BOUNDS.copy(), g.UPPER_BOUNDS.copy()
    upper[g.TE_INDEX] = 0.01
    where = [("lo-src", "hi-src")] * g.N_PARAMS
    np.testing.assert_array_equal(g.check_in_box(g.NACA4412, lower, upper, where), g.NACA4412)
    x = g.NACA4412.copy()
    x[g.TE_INDEX] = 0.03
    with pytest.raises(g.DesignError, match=r"TE_thickness = 0\.03 is above the task's design bound 0\.01 \(hi-src\)"):
        g.check_in_box(x, lower, upper, where)
    x[g.TE_INDEX], x[3] = 0.01, lower[3] - 0.1                    # the bound itself is inside
    with pytest.raises(g.DesignError, match=r"upper_3 = .* is below the task's design bound .* \(lo-src\)"):
        g.check_in_box(x, lower, upper, where)


# ------------------------------------------------------------------ seeded_start
def test_seeded_start_seed_zero_is_naca4412_bit_for_bit() -> None:
    lower, upper = load_task("perching").design_box()
    for x in (g.seeded_start(0), g.seeded_start(0, lower, upper), g.seeded_start(np.int64(0), lower, upper)):
        assert np.array_equal(x, g.NACA4412) and x.dtype == np.float64
        assert x is not g.NACA4412 and not np.shares_memory(x, g.NACA4412)  # a copy
    x[0] = 0.9
    assert g.NACA4412[0] != 0.9


@pytest.mark.parametrize("seed", [1, 2, 3, 17, 2**31])
def test_seeded_start_is_a_small_perturbation_inside_the_box(seed: int) -> None:
    task = load_task("perching")
    lower, upper = task.design_box()
    x = g.seeded_start(seed, lower, upper)
    delta = x - g.NACA4412
    assert np.all(delta != 0)                                                # every parameter moved
    assert np.all(np.abs(delta) <= 6 * g.SEEDED_START_SCALE * g.SEARCH_SPREAD)  # within 6 sigma
    assert g.SEEDED_START_SCALE == 1e-3
    assert np.all(x >= lower) and np.all(x <= upper)
    np.testing.assert_array_equal(task.check_design(x), x)
    # the formula: NACA 4412 + 1e-3 x SEARCH_SPREAD x z, z from default_rng(seed)
    z = np.random.default_rng(seed).standard_normal(g.N_PARAMS)
    np.testing.assert_array_equal(x, g.NACA4412 + 1e-3 * g.SEARCH_SPREAD * z)


def test_seeded_start_same_seed_same_start_different_seeds_differ() -> None:
    lower, upper = load_task("perching").design_box()
    starts = [g.seeded_start(k, lower, upper) for k in range(6)]
    np.testing.assert_array_equal(g.seeded_start(3, lower, upper), starts[3])
    for i in range(len(starts)):
        for j in range(i + 1, len(starts)):
            assert not np.array_equal(starts[i], starts[j]), (i, j)


def test_seeded_start_is_clipped_into_the_box_and_checks_seed_zero() -> None:
    lower, upper = g.LOWER_BOUNDS.copy(), g.UPPER_BOUNDS.copy()
    lower[0] = upper[0] = g.NACA4412[0]          # a box pinned at NACA 4412's first weight
    lower[1] = g.NACA4412[1]                      # and closed below at its second
    for seed in range(1, 8):
        x = g.seeded_start(seed, lower, upper)
        assert x[0] == g.NACA4412[0] and x[1] >= g.NACA4412[1]
        assert np.all(x >= lower) and np.all(x <= upper)
    # a large scale is clipped too (the TE thickness at its lower bound 0)
    x = g.seeded_start(1, scale=1e3)
    assert np.all(x >= g.LOWER_BOUNDS) and np.all(x <= g.UPPER_BOUNDS)
    # seed 0 is never clipped: NACA 4412 outside the box is an error, not a silent move
    upper[g.TE_INDEX] = 0.001
    with pytest.raises(g.DesignError, match="TE_thickness"):
        g.seeded_start(0, lower, upper)
