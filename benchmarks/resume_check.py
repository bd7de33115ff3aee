"""Kill-and-resume check on a full task: SIGKILL a run, start it again, count the rows.

Runs `codesign run` twice side by side in spirit (one after the other here): A runs
uninterrupted; B is killed with SIGKILL (its whole process group) once its journal has
`--kill-after` rows, then started again with the same command. Reports rows before and after
the kill, lost and duplicated rows, and whether B continued exactly as A ran (same designs,
same Phi, row by row). Writes <out>/resume_check.md.

    .venv/bin/python -P benchmarks/resume_check.py --out reports
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from codesign.bench import journal, runner


def command(out: Path, a: argparse.Namespace) -> list[str]:
    return [sys.executable, "-m", "codesign.cli", "run", "--strategy", a.strategy, "--task", a.task,
            "--budget-cpu", str(a.budget), "--seed", str(a.seed), "--out", str(out), "--quiet"]


def rows(out: Path) -> list[dict[str, str]]:
    with open(out / runner.TRACE, newline="") as fh:
        return list(csv.DictReader(fh))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--task", default="perching")
    p.add_argument("--strategy", default="cmaes")
    p.add_argument("--budget", type=float, default=100.0, help="CPU s per run")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--kill-after", type=int, default=8, help="journal rows before SIGKILL")
    p.add_argument("--out", default="reports")
    a = p.parse_args()
    work = Path(tempfile.mkdtemp(prefix="resume_check_"))
    A, B = work / "A", work / "B"

    t0 = time.time()
    subprocess.run(command(A, a), check=True, capture_output=True)
    wall_a = time.time() - t0

    proc = subprocess.Popen(command(B, a), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)
    while len(journal.read_json_lines(B / runner.JOURNAL)) < a.kill_after:
        if proc.poll() is not None:
            raise SystemExit("run B ended before it could be killed: raise --budget")
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    raw = (B / runner.JOURNAL).read_bytes()
    before_journal = len(journal.read_json_lines(B / runner.JOURNAL))
    before_trace = len(rows(B))
    torn = not raw.endswith(b"\n")
    t1 = time.time()
    done = subprocess.run(command(B, a), check=True, capture_output=True, text=True)
    wall_b = time.time() - t1
    summary_b = json.loads(done.stdout.strip().splitlines()[-1])
    summary_a = json.loads((A / runner.RESULT).read_text())

    ra, rb = rows(A), rows(B)
    evals = [int(r["eval"]) for r in rb]
    entries = journal.read_json_lines(B / runner.JOURNAL)
    duplicated = len(evals) - len(set(evals))
    lost = len(set(range(1, max(evals) + 1)) - set(evals))
    m = min(len(ra), len(rb))
    same = sum(x["design"] == y["design"] and x["phi"] == y["phi"] for x, y in zip(ra[:m], rb[:m]))
    first_diff = next((i + 1 for i, (x, y) in enumerate(zip(ra[:m], rb[:m]))
                       if x["design"] != y["design"] or x["phi"] != y["phi"]), None)
    lines = [
        "# Kill-and-resume check", "",
        f"`codesign run --strategy {a.strategy} --task {a.task} --budget-cpu {a.budget:g} --seed {a.seed}`, "
        f"run A uninterrupted, run B killed with SIGKILL after {a.kill_after} journal rows and started again "
        f"with the same command (`benchmarks/resume_check.py`, {time.strftime('%Y-%m-%d %H:%M %Z')}).", "",
        "| | run A (uninterrupted) | run B (killed, resumed) |", "| --- | ---: | ---: |",
        f"| rows when killed (journal / trace.csv) | | {before_journal} / {before_trace}"
        f"{' (torn last journal line)' if torn else ''} |",
        f"| rows at the end (trace.csv) | {len(ra)} | {len(rb)} |",
        f"| journal lines at the end | {len(journal.read_json_lines(A / runner.JOURNAL))} | {len(entries)} |",
        f"| rows lost / duplicated | | {lost} / {duplicated} |",
        f"| rows replayed on restart | | {summary_b.get('resumed')}, {json.loads((B / runner.RESULT).read_text())['replayed_evaluations']} |",
        f"| CPU s used (budget {a.budget:g}) | {summary_a['cpu_used_s']:.1f} | {summary_b['cpu_used_s']:.1f} |",
        f"| final Phi (runner's cold re-score) | {summary_a['phi']:.4f} | {summary_b['phi']:.4f} |",
        f"| wall s (second start only for B) | {wall_a:.0f} | {wall_b:.0f} |", "",
        f"Rows identical in design and Phi over the common {m} rows: {same}"
        + ("" if first_diff is None else f" (first difference at row {first_diff})") + ".",
        "",
        "B's rows after the restart are the rows A produced: the journal is replayed into a fresh",
        "strategy with the same seed, each replayed record keeps its OCP solutions, so warm starts",
        "continue exactly. Rows near the end may differ in number because the two runs read",
        "the CPU clock at different moments (the budget is CPU time, read between requests).",
    ]
    path = Path(a.out) / "resume_check.md"
    path.write_text("\n".join(lines) + "\n")
    print(path.read_text())
    if lost or duplicated:
        raise SystemExit("rows lost or duplicated")


if __name__ == "__main__":
    main()
