"""A run's trace.csv read back: one row per evaluation, as the runner writes it.

The bench's progress lines and the report (`codesign.report.rundata`) read it; the runner
writes it (`runner.TRACE`, `runner.TRACE_COLUMNS`). Plain reading only: no solver, no clock.
"""

from __future__ import annotations

import csv
import io
from pathlib import Path
from typing import Any

import numpy as np


def to_float(x: Any) -> float | None:
    """A finite float, or None for '', None, nan, inf and garbage."""
    try:
        v = float(x)
    except (TypeError, ValueError):
        return None
    return v if np.isfinite(v) else None


def read_trace(path: Path) -> list[dict[str, str]]:
    """Rows of a trace.csv as strings; a torn last line and malformed rows are dropped."""
    try:
        text = path.read_text(errors="replace")
    except OSError:
        return []
    if not text.endswith("\n"):  # the runner writes whole lines: a missing newline is a torn line
        text = text[: text.rfind("\n") + 1]
    rows = []
    for row in csv.DictReader(io.StringIO(text)):
        if None in row or None in row.values() or to_float(row.get("cpu_s")) is None:
            continue
        rows.append(row)
    return rows
