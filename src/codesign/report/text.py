"""Formatting shared by several sections of results.md: the marks of a failed or missing audit, local
errors, relative changes, CPU times, a seed range, a run's name and the command that writes the report.

Reads nothing itself: each helper formats what a section hands it (a value, a `rundata.seed_stats` row,
a run as `rundata.load_runs` reads it, the report's directory); `rundata.fmt` formats the plain numbers.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pandas as pd

from .rundata import fmt, to_float


#: how a final design that failed `codesign verify`, or has no saved audit, is marked
MARK_FAILED, MARK_UNVERIFIED = "FAILED", "not verified"


def sci(x: Any) -> str:
    """A local error (scaled, dimensionless) as 1.2e-04, or n/a."""
    v = to_float(x)
    return "n/a" if v is None else f"{v:.1e}"


def pct(x: Any, signed: bool = True) -> str:
    """A relative change as a percentage (+0.31%), or n/a."""
    v = to_float(x)
    return "n/a" if v is None else f"{100.0 * v:{'+' if signed else ''}.2f}%"


def gain_over(x: Any, fixed: Any) -> str:
    """The improvement of Phi `x` over Fixed's Phi `fixed`, 100 (1 - x / fixed), as '+12.3 %'
    (positive: lower than Fixed), or n/a."""
    a, f = to_float(x), to_float(fixed)
    return "n/a" if a is None or f is None or f == 0 else f"{100 * (1 - a / f):+.1f} %"


def cpu_cell(value: Any) -> str:
    """'123.4 s', or 'not reached' for NaN."""
    v = to_float(value)
    return "not reached" if v is None else f"{v:.1f} s"


def seed_range(stats: pd.Series) -> str:
    """'m' for one seed, else 'median [min–max] (n seeds)' of a `seed_stats` row."""
    n = int(stats["n"])
    if n == 1:
        return fmt(stats["median"])
    return f"{fmt(stats['median'])} [{fmt(stats['min'])}–{fmt(stats['max'])}] ({n} seeds)"


def run_name(r: dict[str, Any]) -> str:
    """task/strategy/seed<k>: a run directory under runs/."""
    return f"{r['task']}/{r['strategy']}/seed{r['seed']}"


def command(out: Path) -> str:
    """The command that writes every file of the report."""
    return f"codesign report --out {out.as_posix()}"
