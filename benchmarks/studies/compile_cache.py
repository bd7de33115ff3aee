"""What the on-disk cache of compiled surrogates (`codesign.inner.compiled`) saves per OCP build.

    .venv/bin/python -P benchmarks/studies/compile_cache.py [--task perching] [--reps 3]

Builds the task's GliderOCP (the NLP and its cold and warm IPOPT solvers) alternately with an
empty cache directory (the library is compiled: gcc's CPU counted, it runs as a child
process) and with the directory the previous build filled (the library is loaded), `--reps`
times each, side by side in one process, and prints CPU s (this process + its children).
"""

from __future__ import annotations

import argparse
import os
import resource
import tempfile
import time

import numpy as np


def cpu_with_children() -> float:
    c = resource.getrusage(resource.RUSAGE_CHILDREN)
    return time.process_time() + c.ru_utime + c.ru_stime


def build(task) -> float:
    from codesign.inner.ocp import GliderOCP

    t0 = cpu_with_children()
    ocp = GliderOCP(task)
    ocp.prepare(True)
    if not ocp.compiled_surrogate:
        raise SystemExit("error: no compiled surrogate (no C compiler, or CODESIGN_COMPILE=0)")
    return cpu_with_children() - t0


def main() -> None:
    from codesign.inner import compiled
    from codesign.task import load_task

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--task", default="perching")
    ap.add_argument("--reps", type=int, default=3)
    a = ap.parse_args()
    task = load_task(a.task)
    cold, warm = [], []
    with tempfile.TemporaryDirectory() as root:
        for rep in range(a.reps):
            os.environ[compiled.CACHE_ENV] = os.path.join(root, f"cache{rep}")
            cold.append(build(task))  # empty cache: compiles
            warm.append(build(task))  # the same directory: loads
            print(f"rep {rep}: compiled {cold[-1]:.2f} CPU s, from the cache {warm[-1]:.2f} CPU s", flush=True)
    print(f"{a.task}, {task.ocp.horizon * task.ocp.segments} intervals: one GliderOCP build (NLP + cold and warm "
          f"solvers), median CPU s: compiled {np.median(cold):.2f}, from the cache {np.median(warm):.2f} "
          f"(saves {np.median(cold) - np.median(warm):.2f} per build; the Evaluator builds one per mesh level)")


if __name__ == "__main__":
    main()
