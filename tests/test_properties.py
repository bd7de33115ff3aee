"""Property tests (hypothesis) of the two validators every run goes through first: the
design vector (`geometry.validate_design`, `save_design` / `load_design`) and the task file
(`task.load_task`). Each property is stated in its test's docstring."""

from __future__ import annotations

import math
import tempfile
import tomllib
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from codesign import geometry
from codesign import task as tk

SETTINGS = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
LOW, HIGH = geometry.LOWER_BOUNDS, geometry.UPPER_BOUNDS


# ------------------------------------------------------------------ designs
def inside_box() -> st.SearchStrategy[np.ndarray]:
    """Designs inside the sanity box (its faces included)."""
    return st.tuples(*[st.floats(float(lo), float(hi), allow_nan=False) for lo, hi in zip(LOW, HIGH)]).map(
        lambda v: np.array(v, dtype=np.float64))


@SETTINGS
@given(inside_box())
def test_valid_design_round_trips_exactly(psi: np.ndarray) -> None:
    """Any design inside the box is accepted unchanged and survives save_design / load_design
    bit for bit."""
    assert np.array_equal(geometry.validate_design(psi), psi)
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "design.json"
        geometry.save_design(path, psi, note="property test")
        back = geometry.load_design(path)
    assert back.dtype == np.float64 and np.array_equal(back, psi)


@SETTINGS
@given(st.integers(0, 40).filter(lambda n: n != geometry.N_PARAMS), st.floats(-0.2, 0.2))
def test_wrong_length_is_refused(n: int, value: float) -> None:
    """Any vector whose length is not 18 is refused with DesignError."""
    with pytest.raises(geometry.DesignError):
        geometry.validate_design([value] * n)


@SETTINGS
@given(inside_box(), st.integers(0, geometry.N_PARAMS - 1), st.sampled_from([math.nan, math.inf, -math.inf]))
def test_non_finite_entry_is_refused(psi: np.ndarray, i: int, bad: float) -> None:
    """A NaN or infinite entry anywhere is refused with DesignError."""
    psi = psi.copy()
    psi[i] = bad
    with pytest.raises(geometry.DesignError):
        geometry.validate_design(psi)


@SETTINGS
@given(inside_box(), st.integers(0, geometry.N_PARAMS - 1), st.booleans(),
       st.floats(1e-9, 10.0, allow_nan=False))
def test_outside_the_box_is_refused(psi: np.ndarray, i: int, above: bool, by: float) -> None:
    """An entry beyond either face of the sanity box, by any margin, is refused with DesignError."""
    psi = psi.copy()
    psi[i] = HIGH[i] + by * max(1.0, abs(HIGH[i])) if above else LOW[i] - by * max(1.0, abs(LOW[i]))
    with pytest.raises(geometry.DesignError):
        geometry.validate_design(psi)


# ------------------------------------------------------------------ task files
PERCHING = tk.TASKS_DIR / "perching.toml"
RAW = tomllib.loads(PERCHING.read_text())


def toml_value(v: Any) -> str:
    """One value in TOML syntax (the task files' kinds: str, bool, int, float, lists)."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, float):
        return "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf") if math.isinf(v) else repr(v)
    if isinstance(v, int):
        return str(v)
    return "[" + ", ".join(toml_value(x) for x in v) + "]"


def toml_text(raw: dict[str, Any]) -> str:
    """A parsed task file written back as TOML (top-level keys, then one table per section)."""
    lines = [f"{k} = {toml_value(v)}" for k, v in raw.items() if not isinstance(v, dict)]
    for name, table in raw.items():
        if isinstance(table, dict):
            lines += ["", f"[{name}]"] + [f"{k} = {toml_value(v)}" for k, v in table.items()]
    return "\n".join(lines) + "\n"


def schema_of(section: str | None) -> dict[str, Any]:
    return tk.TOP_KEYS if section is None else tk.TASK_SECTIONS[section][0]


#: every (section, key) the shipped perching file writes (None: top level)
KEYS = [(None, k) for k, v in RAW.items() if not isinstance(v, dict)] + [
    (s, k) for s, table in RAW.items() if isinstance(table, dict) for k in table]
#: a value of the wrong kind for each kind of key
WRONG = {"int": ["fifty", 16.5, True], "number": ["1.0", True, [1.0]], "bool": [1, "yes"],
         "str": [3, True, [1]], "vector": [[1.0, 2.0], "1,2,3", [1, 2, 3, 4, 5, 6, "x"]],
         "numbers": ["0.5", 0.5, ["a"], [math.nan], [True]],
         "states": [[], [[1.0, 2.0]], "state", [[0.0] * 6 + [math.nan]]]}


def load_edited(tmp_path: Path, raw: dict[str, Any]) -> Any:
    """load_task of `raw` written next to a copy of the platform file."""
    (tmp_path / "glider.toml").write_text((tk.TASKS_DIR / "glider.toml").read_text())
    path = tmp_path / "t.toml"
    path.write_text(toml_text(raw))
    return tk.load_task(path)


def edited(section: str | None, change: Any) -> dict[str, Any]:
    """A deep-enough copy of the perching file with `change(table)` applied to one table."""
    raw = {k: dict(v) if isinstance(v, dict) else v for k, v in RAW.items()}
    change(raw if section is None else raw[section])
    return raw


def test_the_writer_round_trips(tmp_path: Path) -> None:
    """The harness: the perching file written back by toml_text loads to the same task."""
    assert load_edited(tmp_path, RAW).fingerprint() == tk.load_task("perching").fingerprint()


@SETTINGS
@given(st.sampled_from(KEYS))
def test_removed_key_is_refused_by_name_or_defaulted(tmp_path: Path, where: tuple[str | None, str]) -> None:
    """Removing any key either is refused with a message naming the file, the section and the
    key (a required key), or loads with that key's documented default (an optional one)."""
    section, key = where
    raw = edited(section, lambda t: t.pop(key))
    spec = schema_of(section)[key]
    if spec.required:
        with pytest.raises(tk.TaskError) as info:
            load_edited(tmp_path, raw)
        assert f"missing key '{key}'" in str(info.value)
        assert str(tmp_path / "t.toml") in str(info.value)
        assert section is None or f"[{section}]" in str(info.value)
    else:
        try:
            load_edited(tmp_path, raw)  # the default stands in
        except tk.TaskError as exc:
            # or the default contradicts another key (uniform_steps = false beside perching's
            # start_steps): refused by the consistency check, which names the removed key
            msg = str(exc)
            assert f"'{key}'" in msg and str(tmp_path / "t.toml") in msg, msg
            assert section is None or f"[{section}]" in msg, msg


@SETTINGS
@given(st.sampled_from(KEYS), st.text("abcdefghijklmnopqrstuvwxyz_", min_size=1, max_size=6))
def test_renamed_key_is_refused_by_name(tmp_path: Path, where: tuple[str | None, str], suffix: str) -> None:
    """Renaming any key (a typo: a suffix added) is refused with a message naming the file,
    the section and the unknown key."""
    section, key = where
    new = key + suffix
    raw = edited(section, lambda t: t.__setitem__(new, t.pop(key)))
    with pytest.raises(tk.TaskError) as info:
        load_edited(tmp_path, raw)
    msg = str(info.value)
    assert f"unknown key '{new}'" in msg and str(tmp_path / "t.toml") in msg
    assert section is None or f"[{section}]" in msg


@SETTINGS
@given(st.sampled_from(KEYS), st.data())
def test_wrong_kind_is_refused_by_name(tmp_path: Path, where: tuple[str | None, str], data: st.DataObject) -> None:
    """Giving any key a value of the wrong kind (a string for a number, a float for an
    integer, a short vector, a NaN in a state, ...) is refused with a message naming the file,
    the section and the key."""
    section, key = where
    spec = schema_of(section)[key]
    bad = data.draw(st.sampled_from(WRONG[spec.kind]))
    raw = edited(section, lambda t: t.__setitem__(key, bad))
    with pytest.raises(tk.TaskError) as info:
        load_edited(tmp_path, raw)
    msg = str(info.value)
    assert f"'{key}'" in msg and str(tmp_path / "t.toml") in msg, msg
    assert section is None or f"[{section}]" in msg, msg
