"""What adding a strategy to a scored bench costs with the store of candidate solves (issue #38).

    python -P benchmarks/store_increment.py --out /tmp/inc --quick --tasks perching \
        --strategies fixed cmaes --add nested [--jobs 2] [--budget-cpu 20] [--overrides JSON]

1. `codesign bench` of `--strategies` into `--out` (runs, pooled score, validation; the store
   filled as it goes); skipped when `<out>/bench_first.json` says it was done;
2. the same bench with `--add`'s strategy too: its runs, then the incremental pooled score and
   validation (every other cell gets the new cells' final solutions as candidates; what the store
   holds is served); skipped when `<out>/bench_added.json` says it was done;
3. the same runs copied without scores or store, and the old cells scored from scratch with the
   whole pool (`rescore --cell`, process pool): what a full re-score costs them, and their
   score.json compared with the incremental ones apart from times (`store.content`).

Prints the CPU of each part (bench.json's "parts", the CPU clock of the bench and its workers),
the old cells' own scoring CPU in the increment and from scratch, the store's files and size
before and after, whether any stored file changed, and the comparison. A step killed is redone
by the same command.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import shutil
import sys
import time
from pathlib import Path

from codesign.bench import cells as bench, rescore, runner, store, validation


def files(root: Path) -> dict[str, str]:
    """Every file under `root` (relative path -> sha256)."""
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file()} if root.is_dir() else {}


def size_mb(root: Path) -> float:
    return sum(p.stat().st_size for p in root.rglob("*") if p.is_file()) / 1e6 if root.is_dir() else 0.0


def cell_cpu(out: Path, cells: list[str]) -> float:
    """Sum of the listed cells' score.json CPU s (their scoring process's own time)."""
    return sum(float(json.loads((out / "runs" / c / rescore.SCORE).read_text()).get("cpu_s") or 0.0) for c in cells)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--out", required=True)
    p.add_argument("--tasks", nargs="+", default=["perching"])
    p.add_argument("--strategies", nargs="+", default=["fixed", "cmaes"])
    p.add_argument("--add", default="nested")
    p.add_argument("--quick", action="store_true")
    p.add_argument("--budget-cpu", type=float, default=20.0)
    p.add_argument("--seeds", type=int, default=1)
    p.add_argument("--jobs", type=int, default=2)
    p.add_argument("--overrides", type=json.loads, default=None,
                   help="with --quick: these task overrides instead of the smoke bench's (JSON), e.g. the "
                        "test suite's short task (tests/conftest.py SHORT, with SHORT_REFERENCE's stage on)")
    a = p.parse_args(argv)
    if a.overrides is not None:
        if not a.quick:
            p.error("--overrides needs --quick")
        bench.QUICK_OVERRIDES = dict(a.overrides)
    out = Path(a.out)
    kw = dict(budget_cpu_s=a.budget_cpu, tasks=a.tasks, quick=a.quick, seeds=a.seeds, jobs=a.jobs, log=print)
    if not (out / "bench_first.json").is_file():
        first = bench.bench(out, strategies=a.strategies, **kw)
        json.dump(first, open(out / "bench_first.json", "w"), indent=1, default=str)
        json.dump({"old_cells": [rescore.cell_label(c) for c in rescore.finished_cells(out)],
                   "files": files(out / store.STORE_DIR), "mb": size_mb(out / store.STORE_DIR)},
                  open(out / "store_first.json", "w"))
    first = json.load(open(out / "bench_first.json"))
    kept = json.load(open(out / "store_first.json"))
    before, mb_before, old_cells = kept["files"], kept["mb"], kept["old_cells"]
    if not (out / "bench_added.json").is_file():
        added = bench.bench(out, strategies=a.strategies + [a.add], **kw)
        json.dump(added, open(out / "bench_added.json", "w"), indent=1, default=str)
    added = json.load(open(out / "bench_added.json"))
    after = files(out / store.STORE_DIR)
    changed = [k for k in before if after.get(k) != before[k]]
    scratch = out.with_name(out.name + "_scratch")
    if scratch.exists():
        shutil.rmtree(scratch)
    shutil.copytree(out / "runs", scratch / "runs",
                    ignore=shutil.ignore_patterns(rescore.SCORE, "scored_*.npz", validation.VALIDATION))
    shutil.copy(out / "bench.json", scratch / "bench.json")  # the overrides the cells ran with
    clock, t0 = runner.CpuClock(), time.time()
    lines = rescore.rescore_bench(scratch, jobs=a.jobs, log=print, only=old_cells)
    scratch_score = {"cpu_s": round(clock.elapsed(), 1), "wall_s": round(time.time() - t0, 1)}
    same = {}
    for lab in old_cells:
        x = json.loads((out / "runs" / lab / rescore.SCORE).read_text())
        y = json.loads((scratch / "runs" / lab / rescore.SCORE).read_text())
        same[lab] = store.content(x) == store.content(y)
    print("\n## store increment (issue #38)\n")
    print(f"command: python -P benchmarks/store_increment.py {' '.join(sys.argv[1:])}")
    print(f"first bench ({', '.join(a.strategies)}): parts {first.get('parts')}")
    print(f"with {a.add} added: parts {added.get('parts')}")
    print(f"  old cells' own scoring CPU in the increment: {cell_cpu(out, old_cells):.1f} s "
          f"(their from-scratch scoring: {cell_cpu(scratch, old_cells):.1f} s)")
    print(f"the old cells scored from scratch with the same pool: {scratch_score}")
    print(f"store: {len(before)} files {mb_before:.2f} MB -> {len(after)} files {size_mb(out / store.STORE_DIR):.2f} MB; "
          f"{len(after) - len(before)} added, {len(changed)} changed")
    print(f"score.json incremental == from scratch (apart from times): {same}")
    print(f"errors: {[r['error'] for r in lines if r['error']]}")
    return 0 if all(same.values()) and not changed else 1


if __name__ == "__main__":
    raise SystemExit(main())
