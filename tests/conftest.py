"""Shared fixtures: short (cheap) versions of the benchmark tasks and one shared Evaluator.

A full-mesh evaluation (200 intervals, 4 states) costs tens of CPU s, so every test here works on
a short mesh; `duration_guess` is overridden with it (it must lie in [N h_min, N h_max];
the short tasks keep duration_guess / N = 0.03 s, close to the full task's 0.04 s).
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest

from codesign import geometry
from codesign.task import TASKS_DIR, Task, load_task

#: Paper perching states 1 and 4 (the nearest and the farthest start).
PERCHING_STATES = [[-8.5, 1.0, 0.0, 0.0, 6.0, 3.0, 0.0], [-10.0, 0.0, 0.0, 0.0, 6.0, 3.0, 0.0]]
#: The short task every evaluator / strategy / CLI test uses.
#: 6 uniform steps x 2 Hermite-Simpson segments = 12 intervals, cold starts sequenced over 2
#: levels (6 x 1, then 6 x 2): the task files' kind of mesh, small, without perching's graded start
#: (test_ocp checks the grading on its own).
#: It keeps the Hermite-Simpson transcription and the envelope fit the task files had before
#: issue #25 switched perching to Radau 5 and a fit over +-35 deg (test_radau tests Radau; the
#: short mesh's numbers and CPU are those every test here was written against).
SHORT = dict(horizon=6, segments=2, uniform_steps=True, cold_levels=2, initial_states=PERCHING_STATES,
             duration_guess=0.36, start_steps=[], reference="none", transcription="hermite-simpson",
             cold_degree=0, fit_alpha_deg=0.0, fit_n_alpha=0, degree_alpha=20,
             # issue #25's refined candidates (a 2x solve and its coarsening per state) only where they
             # are tested (test_scoring's scorer): every scored state of the short task is refined to
             # tolerance since issue #37, 37.5 against 47.6 CPU s for a far design's score without them
             refined_candidates=False)
#: The scoring rule's reference stage on the short task (tests that exercise it): NeuralFoil itself
#: for the final solves, a small screening fit (its degree only ranks the starts).
SHORT_REFERENCE = dict(reference="neuralfoil", screen_degree_alpha=40, screen_degree_re=12, screen_n_alpha=64,
                       screen_n_re=24)
#: Overrides that make a horizon-only override mean N plain intervals (no segments, no sequencing).
PLAIN = dict(segments=1, cold_levels=1)


def short_perching(**extra) -> Task:
    """Perching with 12 intervals and two initial states (plus any extra overrides)."""
    return load_task("perching").with_overrides(**{**SHORT, **extra})


def write_short_task_file(path: Path, horizon: int = SHORT["horizon"],
                          states: list[list[float]] = PERCHING_STATES,
                          duration_guess: float = SHORT["duration_guess"],
                          segments: int = SHORT["segments"], cold_levels: int = SHORT["cold_levels"],
                          reference: bool = False, score: dict | None = None) -> Path:
    """tasks/perching.toml with an absolute platform path and a short horizon, written to `path`;
    the scoring rule's reference stage off unless `reference` (then `SHORT_REFERENCE`'s screening fit);
    issue #25's refined candidates off, as in `SHORT`; `score`: other [score] values."""
    text = (TASKS_DIR / "perching.toml").read_text()
    platform = (TASKS_DIR / "glider.toml").resolve()
    text, n1 = re.subn(r'(?m)^platform = ".*"$', f'platform = "{platform}"', text)
    text, n2 = re.subn(r"(?m)^horizon = \d+", f"horizon = {horizon}", text)
    text, n3 = re.subn(r"(?ms)^initial_states = \[.*?^\]", "initial_states = "
                       + repr([[float(v) for v in s] for s in states]), text)
    text, n4 = re.subn(r"(?m)^duration_guess = [0-9.]+", f"duration_guess = {duration_guess!r}", text)
    text, n5 = re.subn(r"(?m)^segments = \d+", f"segments = {segments}", text)
    text, n6 = re.subn(r"(?m)^cold_levels = \d+", f"cold_levels = {cold_levels}", text)
    text, n7 = re.subn(r"(?m)^uniform_steps = \w+", "uniform_steps = true", text)
    text, n8 = re.subn(r"(?m)^start_steps = .*$", "start_steps = []", text)
    # Hermite-Simpson and the envelope fit, as `SHORT`
    text, n9 = re.subn(r'(?m)^transcription = "\w+"', 'transcription = "hermite-simpson"', text)
    text, n10 = re.subn(r"(?m)^(cold_degree|fit_alpha_deg|fit_n_alpha) = .*\n", "", text)
    text, n11 = re.subn(r"(?m)^degree_alpha = \d+", "degree_alpha = 20", text)
    assert (n1, n2, n3, n4, n5, n6, n7, n8, n9, n10, n11) == (1,) * 9 + (3, 1), "tasks/perching.toml changed layout"
    settings = {**(SHORT_REFERENCE if reference else {"reference": "none"}), "refined_candidates": False,
                **(score or {})}
    for key, value in settings.items():
        toml = json.dumps(value) if isinstance(value, bool) else repr(value).replace("'", '"')
        text, n = re.subn(rf"(?m)^{key} = [^#\n]*", f"{key} = {toml}", text)
        assert n == 1, f"tasks/perching.toml has no single '{key}'"
    path.write_text(text)
    return path


def perturbed_designs(seed: int, n: int, scale: float = 0.01) -> list[np.ndarray]:
    """`n` valid designs: NACA 4412 plus Gaussian noise of `scale`, TE thickness 0.003."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        d = geometry.NACA4412 + scale * rng.standard_normal(geometry.N_PARAMS)
        d[17] = 0.003
        out.append(geometry.validate_design(d))
    return out


@pytest.fixture(scope="session")
def short_task() -> Task:
    return short_perching()


@pytest.fixture(scope="session")
def short_evaluator(short_task):
    """One Evaluator on the short task for the whole session (its build costs ~5 CPU s)."""
    from codesign.evaluator import Evaluator

    return Evaluator(short_task)


@pytest.fixture(scope="session")
def naca_record(short_evaluator):
    """Cold evaluation of NACA 4412 on the short task (cached inside the evaluator too)."""
    return short_evaluator.evaluate(geometry.NACA4412)


@pytest.fixture(scope="session")
def perturbed_design() -> np.ndarray:
    """A valid design a little away from NACA 4412 (feasible, different cost)."""
    d = geometry.NACA4412 + 0.003 * np.random.default_rng(5).standard_normal(18)
    d[17] = 0.003
    return geometry.validate_design(d)
