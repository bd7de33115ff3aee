"""The committed tables are rebuilt from the committed data alone (what a fresh clone holds)."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest

from codesign.report import page as report, rundata

ROOT = Path(__file__).resolve().parents[1]


def committed_reports() -> list[str]:
    """Paths under reports/ that git tracks (the data a clone gets), or [] outside a checkout."""
    try:
        out = subprocess.run(["git", "ls-files", "reports"], cwd=ROOT, capture_output=True, text=True, check=True)
    except (OSError, subprocess.CalledProcessError):
        return []
    return [p for p in out.stdout.splitlines() if not p.startswith("reports/quick/")]


def without_dates(text: str) -> list[str]:
    """results.md's lines, the one naming when the report was made left out."""
    return [line for line in text.splitlines() if "report made" not in line]


def scored() -> bool:
    """True once the committed runs carry their pooled scores (score.json, issue #10)."""
    return any(p.endswith("/score.json") for p in committed_reports())


@pytest.mark.skipif(not committed_reports(), reason="not a git checkout with committed reports/")
@pytest.mark.skipif(not scored(), reason="the committed runs predate the pooled score (no score.json yet): "
                                         "the first bench at issue #10's rule is not committed")
def test_results_md_is_rebuilt_exactly_from_committed_data(tmp_path):
    clone = tmp_path / "reports"
    for rel in committed_reports():
        src = ROOT / rel
        if src.is_file():
            dst = tmp_path / rel
            dst.parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, dst)
    committed_md = (clone / "results.md").read_text()
    committed_csv = (clone / "results.csv").read_text()
    (clone / "results.md").unlink()
    # the tables only: redrawing the figures (test_report.test_real_runs) is most of make_report's CPU
    report.write_tables(clone, rundata.load_runs(clone), rundata.load_bench(clone))
    rebuilt = (clone / "results.md").read_text().replace(clone.as_posix(), "reports")  # the --out path it names
    assert without_dates(rebuilt) == without_dates(committed_md)
    assert (clone / "results.csv").read_text() == committed_csv
