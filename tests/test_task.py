"""Tests of codesign.task: the shipped task files, malformed files, overrides, fingerprints."""

from __future__ import annotations

import math
import re
import shutil
from pathlib import Path

import numpy as np
import pytest

from codesign import geometry
from codesign import task as tk
from codesign.inner.glider import GliderParams

PERCHING = tk.TASKS_DIR / "perching.toml"
PLATFORM = tk.TASKS_DIR / "glider.toml"


# ------------------------------------------------------------------ shipped tasks
def test_load_perching() -> None:
    t = tk.load_task("perching")
    assert t.name == "perching" and Path(t.path) == PERCHING
    assert isinstance(t.glider, GliderParams)
    assert (t.glider.m_f, t.glider.m_w, t.glider.m_e) == (0.026, 0.035, 0.004)
    assert (t.glider.S_w, t.glider.S_e, t.glider.c_w) == (0.158, 0.017, 0.12)
    assert (t.envelope.alpha_min_deg, t.envelope.alpha_max_deg) == (-20.0, 20.0)
    assert (t.envelope.re_min, t.envelope.re_max) == (1e3, 1e5)
    # issue #25: the fit over the gate's range, Radau 5 on 60 x 1 (cold from degree 3)
    assert (t.surrogate.degree_alpha, t.surrogate.degree_re, t.surrogate.fit_alpha_deg, t.surrogate.fit_n_alpha) == \
        (28, 12, 35.0, 56)
    assert t.surrogate.model_size == "xxxlarge"
    o = t.ocp
    assert (o.transcription, o.degree, o.cold_degree, o.segments, o.cold_levels) == ("radau", 5, 3, 1, 1)
    assert t.score.refined_candidates and t.score.band_objective_rtol == 2.1e-4
    assert o.horizon == 60 and o.start_steps == (0.25, 0.25, 0.5, 0.5) and o.Q == (10.0, 10.0, 5.0, 0.01, 5.0, 5.0, 2.0)
    assert (o.R, o.S) == (0.001, 0.01)
    assert t.n_states == 4 and o.initial_states[2] == (-10.0, 1.0, 0.0, 0.0, 6.0, 3.0, 0.0)
    assert o.phi_min == pytest.approx(-math.pi / 3) and o.phi_max == pytest.approx(math.pi / 8)
    assert not o.ground and not o.touchdown and math.isinf(o.theta_max)
    assert t.constraints.confidence_min == 0.6 and t.constraints.aggregate == "mean"
    assert t.paper["nested"] == 13.43


@pytest.mark.parametrize("name", ["perching", "landing"])
def test_task_files_carry_the_design_box(name: str) -> None:
    """TE thickness in [0, 0.01] chord (the paper code's clamp); the rest is the sanity box."""
    t = tk.load_task(name)
    assert t.design == tk.DesignSpec(te_thickness_min=0.0, te_thickness_max=0.01)
    lower, upper = t.design_box()
    assert lower.shape == upper.shape == (geometry.N_PARAMS,)
    assert (lower[geometry.TE_INDEX], upper[geometry.TE_INDEX]) == (0.0, 0.01)
    te = [geometry.TE_INDEX]
    np.testing.assert_array_equal(np.delete(lower, te), np.delete(geometry.LOWER_BOUNDS, te))
    np.testing.assert_array_equal(np.delete(upper, te), np.delete(geometry.UPPER_BOUNDS, te))
    assert upper[geometry.TE_INDEX] < geometry.UPPER_BOUNDS[geometry.TE_INDEX] == 0.05
    lower[0] = 9.0                                                  # a copy: the task is untouched
    assert t.design_box()[0][0] == geometry.LOWER_BOUNDS[0]
    np.testing.assert_array_equal(t.check_design(geometry.NACA4412), geometry.NACA4412)
    assert t.with_overrides(horizon=12).design == t.design


def test_check_design_names_the_task_key() -> None:
    t = tk.load_task("perching")
    d = geometry.NACA4412.copy()
    d[geometry.TE_INDEX] = 0.03
    with pytest.raises(geometry.DesignError) as info:
        t.check_design(d)
    msg = str(info.value)
    assert "TE_thickness = 0.03 is above the task's design bound 0.01" in msg, msg
    assert f"{PERCHING} [design] te_thickness_max" in msg, msg
    d[geometry.TE_INDEX] = 0.06                                     # outside the sanity box too
    with pytest.raises(geometry.DesignError, match="above its upper bound 0.05"):
        t.check_design(d)


def test_load_landing() -> None:
    t = tk.load_task("landing")
    assert t.name == "landing"
    assert t.ocp.ground and t.ocp.touchdown and t.ocp.target_x_is_start
    assert t.ocp.theta_max == pytest.approx(math.pi / 2)
    assert t.ocp.Q == (5.0, 50.0, 2.0, 0.0, 0.0, 5.0, 0.0)
    assert [s[1] for s in t.ocp.initial_states] == [2.0, 3.0, 4.0, 5.0]
    assert t.glider == tk.load_task("perching").glider            # same platform file
    assert t.fingerprint() != tk.load_task("perching").fingerprint()


def test_load_by_path_equals_load_by_name() -> None:
    assert tk.load_task(PERCHING) == tk.load_task("perching")
    assert tk.load_task(str(PERCHING)).fingerprint() == tk.load_task("perching").fingerprint()


def test_unknown_task_name_lists_known_tasks() -> None:
    with pytest.raises(tk.TaskError, match=r"no task file .*nosuchtask\.toml.*landing, perching"):
        tk.load_task("nosuchtask")


# ---------------------------------------------------------------- malformed files
def _write(tmp_path: Path, text: str, name: str = "t.toml", platform: str | None = None) -> Path:
    """A task file in tmp_path next to a copy of the platform file."""
    shutil.copy(PLATFORM, tmp_path / "glider.toml")
    if platform is not None:
        (tmp_path / "glider.toml").write_text(platform)
    path = tmp_path / name
    path.write_text(text)
    return path


def _edit(pattern: str, repl: str, text: str | None = None) -> str:
    """perching.toml with exactly one line-anchored substitution."""
    text = PERCHING.read_text() if text is None else text
    out, n = re.subn(pattern, repl, text, count=1, flags=re.M)
    assert n == 1, pattern
    return out


def _raises(path: Path, *fragments: str) -> str:
    with pytest.raises(tk.TaskError) as info:
        tk.load_task(path)
    msg = str(info.value)
    assert str(path) in msg, msg
    for f in fragments:
        assert f in msg, (f, msg)
    return msg


def test_copy_of_perching_loads(tmp_path: Path) -> None:
    # The harness itself: an unedited copy is valid (so the failures below are the edits).
    t = tk.load_task(_write(tmp_path, PERCHING.read_text()))
    assert t.fingerprint() == tk.load_task("perching").fingerprint()


def test_invalid_toml(tmp_path: Path) -> None:
    path = _write(tmp_path, PERCHING.read_text() + "\n[ocp\nbroken = \n")
    _raises(path, "not valid TOML")


@pytest.mark.parametrize("line, key, section", [
    (r"^R = .*$", "'R'", "[ocp]"),
    (r"^horizon = .*$", "'horizon'", "[ocp]"),
    (r"^platform = .*$", "'platform'", ""),
    (r"^x_target = .*$", "'x_target'", "[ocp]"),
])
def test_missing_key(tmp_path: Path, line: str, key: str, section: str) -> None:
    _raises(_write(tmp_path, _edit(line, "")), "missing key", key, section)


@pytest.mark.parametrize("section", ["surrogate", "design", "verify"])
def test_misspelt_section(tmp_path: Path, section: str) -> None:
    text = _edit(rf"^\[{section}\]$", f"[{section}_typo]")
    _raises(_write(tmp_path, text), f"unknown key '{section}_typo'", f"did you mean '{section}'?")


@pytest.mark.parametrize("section", ["surrogate", "design", "score"])
def test_missing_section(tmp_path: Path, section: str) -> None:
    text = PERCHING.read_text()
    start = text.index(f"[{section}]")
    end = text.find("\n[", start)
    _raises(_write(tmp_path, text[:start] + (text[end + 1:] if end >= 0 else "")), f"missing section [{section}]")


@pytest.mark.parametrize("line, repl, section, fragment", [
    (r"^max_cpu_time = .*$", "max_cpu_tim = 0.001", "[ocp]", "unknown key 'max_cpu_tim'; did you mean 'max_cpu_time'?"),
    (r"^n_re = .*$", 'n_re = 32\ncolour = "red"', "[envelope]", "unknown key 'colour'"),
    (r"^name = .*$", 'name = "perching"\ncolour = "red"', "", "unknown key 'colour'"),
    (r"^gate_slope = .*$", "gate_slop = 20.0", "[surrogate]", "did you mean 'gate_slope'?"),
    (r"^aggregate = .*$", 'agregate = "mean"', "[constraints]", "did you mean 'aggregate'?"),
    (r"^homotopy_steps = .*$", "homotopy_step = 8", "[score]", "did you mean 'homotopy_steps'?"),
    (r"^rtol = .*$", "rtl = 1e-10", "[verify]", "did you mean 'rtol'?"),
    (r"^fixed = .*$", "fixd = 19.06", "[paper]", "did you mean 'fixed'?"),
])
def test_unknown_key_names_the_closest(tmp_path: Path, line: str, repl: str, section: str, fragment: str) -> None:
    _raises(_write(tmp_path, _edit(line, repl)), section, fragment)


@pytest.mark.parametrize("line, repl, fragment", [
    (r"^horizon = .*$", "horizon = 16.7", "[ocp]: 'horizon' must be an integer, got 16.7"),
    (r"^horizon = .*$", 'horizon = "fifty"', "[ocp]: 'horizon' must be an integer, got 'fifty'"),
    (r"^segments = .*$", "segments = true", "[ocp]: 'segments' must be an integer, got True"),
    (r"^max_cpu_time = .*$", "max_cpu_time = -1.0", "[ocp]: 'max_cpu_time' must be > 0"),
    (r"^tol = .*$", "tol = inf", "[ocp]: 'tol' must be a finite number"),
    (r"^uniform_steps = .*$", "uniform_steps = 1", "[ocp]: 'uniform_steps' must be true or false"),
    (r"^start_steps = .*$", "start_steps = [0.25, 0.0]", "[ocp]: 'start_steps'[1] must be > 0, got 0.0"),
    (r"^start_steps = .*$", 'start_steps = 0.25', "[ocp]: 'start_steps' must be a list of numbers, got 0.25"),
    (r"^start_steps = .*$", 'start_steps = ["a"]', "[ocp]: 'start_steps'[0] must be a number, got 'a'"),
    (r"^uniform_steps = .*$", "uniform_steps = false",
     "[ocp]: 'start_steps' needs 'uniform_steps' = true and fewer entries than 'horizon' (60), got 4 with uniform_steps = false"),
    (r"^start_steps = .*$", "start_steps = " + repr([0.5] * 60),
     "[ocp]: 'start_steps' needs 'uniform_steps' = true and fewer entries than 'horizon' (60), got 60"),
    (r"^n_alpha = .*$", "n_alpha = 1", "[envelope]: 'n_alpha' must be >= 2"),
    (r"^model_size = .*$", 'model_size = "huge"', "[surrogate]: 'model_size' must be one of"),
    (r"^verify_candidates = .*$", "verify_candidates = 0", "[score]: 'verify_candidates' must be >= 1"),
    (r"^reference = .*$", 'reference = "xfoil"', "[score]: 'reference' must be one of"),
    (r"^fit_alpha_deg = .*$", "fit_alpha_deg = 15.0",
     "[surrogate]: 'fit_alpha_deg' must exceed the envelope's alpha edge (20 deg"),
    (r"^fit_n_alpha = .*$", "fit_n_alpha = 20",
     "[surrogate]: 'fit_n_alpha' must exceed 'degree_alpha'"),
    (r"^screen_alpha_deg = .*$", "screen_alpha_deg = 25.0",
     "[score]: 'screen_alpha_deg' must exceed the gate's 0.5 point, the envelope's alpha edge plus [surrogate] "
     "'gate_margin_deg' (27 deg), got 25.0"),
    (r"^screen_n_re = .*$", "screen_n_re = 72", "[score]: 'screen_n_re' must exceed 'screen_degree_re'"),
    (r"^reference_max_cpu_time = .*$", "reference_max_cpu_time = 0", "[score]: 'reference_max_cpu_time' must be > 0"),
    (r"^reference_change_max = .*$", "reference_change_max = -0.02", "[verify]: 'reference_change_max' must be > 0"),
    (r"^cm_rms_max = .*$", "cm_rms_max = 0.0", "[verify]: 'cm_rms_max' must be > 0"),
    (r"^nested = .*$", 'nested = "13.43"', "[paper]: 'nested' must be a number"),
])
def test_wrong_kind_names_file_section_and_key(tmp_path: Path, line: str, repl: str, fragment: str) -> None:
    _raises(_write(tmp_path, _edit(line, repl)), fragment)


def test_nan_in_an_initial_state_names_its_entry(tmp_path: Path) -> None:
    text = _edit(r"^    \[-8\.5, 0\.0, 0\.0, 0\.0, 6\.0, ", "    [-8.5, 0.0, 0.0, 0.0, nan, ")
    _raises(_write(tmp_path, text), "[ocp]: 'initial_states'[1][4] must be a finite number, got nan")


@pytest.mark.parametrize("key, section", [("reference_solves", "[score]"), ("screen_degree_alpha", "[score]"),
                                          ("reference_change_max", "[verify]")])
def test_the_reference_stage_keys_are_required(tmp_path: Path, key: str, section: str) -> None:
    """The reference stage is decided in the task file before any result: no key defaults."""
    _raises(_write(tmp_path, _edit(rf"^{key} = .*$", "")), section, "missing key", f"'{key}'")


def test_score_overrides_are_checked() -> None:
    t = tk.load_task("perching")
    assert t.with_overrides(reference="none").score.uses_reference is False
    assert t.with_overrides(screen_degree_alpha=40).fingerprint() == t.fingerprint()  # the rule changes no evaluation
    with pytest.raises(tk.TaskError, match="'screen_n_alpha' must exceed 'screen_degree_alpha'"):
        t.with_overrides(screen_degree_alpha=300)


@pytest.mark.parametrize("key", ["te_thickness_min", "te_thickness_max"])
def test_missing_design_key(tmp_path: Path, key: str) -> None:
    _raises(_write(tmp_path, _edit(rf"^{key} = .*$", "")), "[design]", "missing key", f"'{key}'")


@pytest.mark.parametrize("line, repl, fragment", [
    (r"^te_thickness_max = .*$", 'te_thickness_max = "0.01"', "'te_thickness_max' must be a number"),
    (r"^te_thickness_max = .*$", "te_thickness_max = true", "'te_thickness_max' must be a number"),
    (r"^te_thickness_max = .*$", "te_thickness_max = nan", "'te_thickness_max' must be a finite number"),
    (r"^te_thickness_max = .*$", "te_thickness_max = 0.06", "'te_thickness_max' = 0.06 is outside the geometry sanity box"),
    (r"^te_thickness_min = .*$", "te_thickness_min = -0.001", "'te_thickness_min' = -0.001 is outside"),
    (r"^te_thickness_min = .*$", "te_thickness_min = 0.01", "need te_thickness_min < te_thickness_max"),
    (r"^te_thickness_max = .*$", "te_thickness_max = 0.01\nte_thickness_mx = 0.02",
     "unknown key 'te_thickness_mx'; did you mean 'te_thickness_max'?"),
])
def test_bad_design_value(tmp_path: Path, line: str, repl: str, fragment: str) -> None:
    _raises(_write(tmp_path, _edit(line, repl)), "[design]", fragment)


def test_missing_envelope_entry(tmp_path: Path) -> None:
    _raises(_write(tmp_path, _edit(r"^re_max = .*$", "")), "re_max")


@pytest.mark.parametrize("value", ["[1.0, 2.0]", "[1, 2, 3, 4, 5, 6, 7, 8]", '["a", 1, 1, 1, 1, 1, 1]',
                                   "[1.0, 2.0, 3.0, nan, 0.0, 0.0, 0.0]"])
def test_wrong_q(tmp_path: Path, value: str) -> None:
    _raises(_write(tmp_path, _edit(r"^Q = .*$", f"Q = {value}")), "'Q'", "[ocp]")


def test_wrong_length_initial_state(tmp_path: Path) -> None:
    text = _edit(r"^    \[-8\.5, 0\.0, .*$", "    [-8.5, 0.0, 0.0],")
    _raises(_write(tmp_path, text), "[ocp]: 'initial_states'[1] must be a list of 7 numbers")


@pytest.mark.parametrize("line, repl, fragment", [
    (r"^R = .*$", "R = -0.001", "'R' must be >= 0"),
    (r"^S = .*$", "S = -1.0", "'S' must be >= 0"),
    (r"^Q = .*$", "Q = [10.0, 10.0, 5.0, -0.01, 5.0, 5.0, 2.0]", "'Q', 'R', 'S' must be >= 0"),
])
def test_negative_weights(tmp_path: Path, line: str, repl: str, fragment: str) -> None:
    _raises(_write(tmp_path, _edit(line, repl)), "[ocp]", fragment)


@pytest.mark.parametrize("horizon, segments, fragment", [
    (1, 1, "at least 2 intervals"), (0, 100, "'horizon' must be >= 1"), (-3, 4, "'horizon' must be >= 1"),
    (10, 0, "'segments' must be >= 1")])
def test_mesh_too_short(tmp_path: Path, horizon: int, segments: int, fragment: str) -> None:
    text = _edit(r"^horizon = .*$", f"horizon = {horizon}")
    text = _edit(r"^segments = .*$", f"segments = {segments}", text)
    _raises(_write(tmp_path, text), "[ocp]", fragment)


@pytest.mark.parametrize("line, repl, fragment", [
    (r"^duration_guess = .*$", "duration_guess = 20.0", "duration_guess"),
    (r"^u_max = .*$", "u_max = 0.0", "[ocp]: 'u_max' must be > 0"),
    (r"^h_min = .*$", "h_min = 0.5", "0 < 'h_min' < 'h_max'"),
    (r"^phi_max = .*$", "phi_max = -2.0", "need 'phi_min' < 'phi_max'"),
    (r"^aggregate = .*$", 'aggregate = "median"', "[constraints]: 'aggregate' must be one of"),
    (r"^alpha_min_deg = .*$", "alpha_min_deg = 30.0", "invalid envelope"),
])
def test_inconsistent_values(tmp_path: Path, line: str, repl: str, fragment: str) -> None:
    _raises(_write(tmp_path, _edit(line, repl)), fragment)


def test_initial_phi_outside_bounds(tmp_path: Path) -> None:
    text = _edit(r"^    \[-10\.0, 0\.0, 0\.0, 0\.0, ", "    [-10.0, 0.0, 0.0, 1.0, ")
    _raises(_write(tmp_path, text), "[ocp]: 'initial_states'[3] has phi = 1.0 outside")


def test_bad_platform_path(tmp_path: Path) -> None:
    text = _edit(r"^platform = .*$", 'platform = "no_such_platform.toml"')
    _raises(_write(tmp_path, text), "'platform' -> names", "no_such_platform.toml", "which is not a file")


def test_malformed_platform_file(tmp_path: Path) -> None:
    platform = tmp_path / "glider.toml"
    broken = PLATFORM.read_text().replace("[area]", "[areas]")
    _raises(_write(tmp_path, PERCHING.read_text(), platform=broken), "'platform'", str(platform),
            "unknown key 'areas'; did you mean 'area'?")
    _raises(_write(tmp_path, PERCHING.read_text(), platform="[mass\n"), str(platform), "not valid TOML")
    broken = PLATFORM.read_text().replace("wing = 0.035", "wing = -0.035")
    _raises(_write(tmp_path, PERCHING.read_text(), platform=broken), f"{platform} [mass]: 'wing' must be > 0")
    broken = PLATFORM.read_text().replace('inertia = "point_masses"', 'inertia = "measured"')
    _raises(_write(tmp_path, PERCHING.read_text(), platform=broken), f"{platform} [model]: 'inertia' must be one of")


def test_unknown_override() -> None:
    t = tk.load_task("perching")
    with pytest.raises(tk.TaskError, match=r"unknown override.*'horizn'"):
        t.with_overrides(horizn=4)
    with pytest.raises(tk.TaskError, match=r"'foo'"):
        t.with_overrides(horizon=4, foo=1)


def test_overrides_reach_each_part() -> None:
    t = tk.load_task("perching")
    o = t.with_overrides(horizon=6, degree_alpha=8, n_alpha=16,
                         initial_states=[[0, 1, 0, 0, 6, 0, 0]])
    assert o.ocp.horizon == 6 and o.surrogate.degree_alpha == 8 and o.envelope.n_alpha == 16
    assert o.ocp.initial_states == ((0.0, 1.0, 0.0, 0.0, 6.0, 0.0, 0.0),)
    assert all(isinstance(v, float) for v in o.ocp.initial_states[0])
    assert t.ocp.horizon == 60 and t.surrogate.degree_alpha == 28     # original untouched
    assert o.glider == t.glider and o.constraints == t.constraints


# ---------------------------------------------------------------------- fingerprint
def test_fingerprint_stable_and_sensitive(tmp_path: Path) -> None:
    t = tk.load_task("perching")
    fp = t.fingerprint()
    assert re.fullmatch(r"[0-9a-f]{16}", fp)
    assert tk.load_task("perching").fingerprint() == fp                # deterministic
    assert t.with_overrides().fingerprint() == fp
    assert t.with_overrides(horizon=60, degree_re=12).fingerprint() == fp   # same values
    changed = {
        t.with_overrides(horizon=61).fingerprint(),
        t.with_overrides(R=0.002).fingerprint(),
        t.with_overrides(degree_alpha=19).fingerprint(),
        t.with_overrides(model_size="xsmall").fingerprint(),
        t.with_overrides(gate_slope=10.0).fingerprint(),
        t.with_overrides(re_max=2e5).fingerprint(),
        t.with_overrides(initial_states=[[-8.5, 1.0, 0.0, 0.0, 6.0, 3.0, 0.0]]).fingerprint(),
        t.with_overrides(tol=1e-8).fingerprint(),
    }
    assert fp not in changed and len(changed) == 8


def test_fingerprint_ignores_path_and_paper_but_not_files(tmp_path: Path) -> None:
    fp = tk.load_task("perching").fingerprint()
    # Same content elsewhere, and a different [paper] table: same fingerprint.
    a = tmp_path / "a"
    a.mkdir()
    assert tk.load_task(_write(a, PERCHING.read_text(), name="copy.toml")).fingerprint() == fp
    b = tmp_path / "b"
    b.mkdir()
    assert tk.load_task(_write(b, _edit(r"^nested = .*$", "nested = 1.0"))).fingerprint() == fp
    # Comments and formatting do not matter either.
    c = tmp_path / "c"
    c.mkdir()
    assert tk.load_task(_write(c, _edit(r"^R = .*$", "R   =   1.0e-3   # reformatted"))).fingerprint() == fp
    # A physical change in the platform file, in the envelope or in a constraint does.
    d = tmp_path / "d"
    d.mkdir()
    heavier = PLATFORM.read_text().replace("fuselage = 0.026", "fuselage = 0.027")
    assert heavier != PLATFORM.read_text()
    assert tk.load_task(_write(d, PERCHING.read_text(), platform=heavier)).fingerprint() != fp
    e = tmp_path / "e"
    e.mkdir()
    assert tk.load_task(_write(e, _edit(r"^n_re = .*$", "n_re = 30"))).fingerprint() != fp
    f = tmp_path / "f"
    f.mkdir()
    text = _edit(r"^lift_to_drag_min = .*$", "lift_to_drag_min = 3.0")
    assert tk.load_task(_write(f, text)).fingerprint() != fp
    # ... and so does the design box.
    h = tmp_path / "h"
    h.mkdir()
    text = _edit(r"^te_thickness_max = .*$", "te_thickness_max = 0.02")
    assert tk.load_task(_write(h, text)).fingerprint() != fp


@pytest.mark.parametrize("line, repl, fragment", [
    (r"^local_error_max = .*$", "", "missing key 'local_error_max'"),
    (r"^replay_change_max = .*$", "replay_change_max = 0.0", "'replay_change_max' must be > 0"),
    (r"^rtol = .*$", 'rtol = "1e-10"', "'rtol' must be a number, got '1e-10'"),
    (r"^atol = .*$", "atol = 1e-10\nsloppy = 1.0", "unknown key 'sloppy'"),
])
def test_bad_verify_value(tmp_path: Path, line: str, repl: str, fragment: str) -> None:
    _raises(_write(tmp_path, _edit(line, repl)), "[verify]", fragment)


def test_verify_thresholds_do_not_change_the_fingerprint() -> None:
    t = tk.load_task("perching")
    from dataclasses import replace
    assert replace(t, verify=replace(t.verify, local_error_max=0.5)).fingerprint() == t.fingerprint()
    assert t.verify.local_error_max == 1e-3 and t.verify.refinement_change_max == 0.01


@pytest.mark.parametrize("override, fragment", [
    ({"horizon": 16.7}, "[ocp]: 'horizon' must be an integer, got 16.7"),
    ({"h_max": float("nan")}, "[ocp]: 'h_max' must be a finite number"),
    ({"model_size": "huge"}, "[surrogate]: 'model_size' must be one of"),
    ({"initial_states": [[0.0] * 6]}, "'initial_states'[0] must be a list of 7 numbers"),
    ({"max_cpu_tme": 1.0}, "unknown override 'max_cpu_tme'; did you mean 'max_cpu_time'?"),
])
def test_overrides_are_checked_like_the_file(override, fragment) -> None:
    with pytest.raises(tk.TaskError) as info:
        tk.load_task("perching").with_overrides(**override)
    assert fragment in str(info.value) and "(overrides)" in str(info.value)


def test_overrides_take_numpy_values() -> None:
    t = tk.load_task("perching").with_overrides(horizon=np.int64(12), initial_states=np.zeros((2, 7)))
    assert t.ocp.horizon == 12 and isinstance(t.ocp.horizon, int) and t.ocp.initial_states == ((0.0,) * 7,) * 2


def test_validation_states_are_read_and_kept_out_of_the_fingerprint(tmp_path: Path) -> None:
    """Both task files carry 4 validation states, none a design state; the validation task has
    them as its initial states and is otherwise the same task; the states change no run's hash."""
    for name in ("perching", "landing"):
        t = tk.load_task(name)
        assert len(t.validation_states) == 4
        assert not set(t.validation_states) & set(t.ocp.initial_states)
        v = t.validation_task()
        assert v.ocp.initial_states == t.validation_states and v.ocp.horizon == t.ocp.horizon
    t = tk.load_task("perching")
    import dataclasses
    assert dataclasses.replace(t, validation_states=()).fingerprint() == t.fingerprint()
    with pytest.raises(tk.TaskError, match="no \\[validation\\] states"):
        dataclasses.replace(t, validation_states=()).validation_task()


@pytest.mark.parametrize("first, fragments", [
    ("[-8.5, 1.0, 0.0, 0.0, 6.0, 3.0, 0.0]",
     ("'states'[0] = [-8.5, 1.0, 0.0, 0.0, 6.0, 3.0, 0.0] is a design state", "'initial_states'[0]")),
    ("[-9.25, 0.5, 0.0]", ("'states'[0] must be a list of 7 numbers",)),
    ("[-9.25, 0.5, 0.0, 1.5, 6.0, 3.0, 0.0]", ("'states'[0] has phi = 1.5 outside",)),
])
def test_bad_validation_state_is_refused(tmp_path: Path, first: str, fragments: tuple[str, ...]) -> None:
    """A validation state equal to a design state, of the wrong length, or outside the elevator
    range is refused naming the file, [validation] and the entry."""
    text = _edit(r"^    \[-9\.25, 0\.5, 0\.0, 0\.0, 6\.0, 3\.0, 0\.0\],$", f"    {first},")
    _raises(_write(tmp_path, text), "[validation]", *fragments)
