"""The bench: every strategy under the same CPU budget, and the one scoring rule for all.

Layer 5 of the house (ARCHITECTURE.md). The runner owns the CPU clock; the scoring rule is
written once and used by `codesign evaluate`, the runner and the pooled re-score alike; every
candidate solve of the rule is kept in the store under the key of what it depends on.

Modules:
    runner         one strategy on one task under a CPU budget: the clock, the trace, the final score
    executor       evaluate a batch of requests in this process or a pool of worker processes
    dask_executor  the same on a Dask cluster; the bench's runs, scores and validations as its tasks
    journal        the append-only run journal (survives SIGKILL) and the saved solutions
    trace          a run's trace.csv read back (the progress lines and the report read it)
    store          the store of candidate solves, keyed by (rule, model, design, start)
    scoring        the scoring rule: a design's cost is the best verified trajectory found for it
    rescore        the pooled score: every final design tried from every cell's trajectories
    validation     every final design on initial states it was not designed for
    resolution     every Phi with its band, and ranks that declare ties
    cells          the whole bench: every (task, strategy, seed) cell, then the scores

May import: the layers below (`codesign.geometry`, `codesign.task`, `codesign.aero`,
`codesign.inner`, `codesign.evaluator`, `codesign.strategies`) and itself. Never the report or
the command line: the command line hands the bench its report (`cells.bench(report=...)`).
"""


from .. import moved_names

#: the names of the module this package replaced (issue #39), now in `codesign.bench.cells`
__getattr__ = moved_names(__name__, ('QUICK_OVERRIDES', 'QUICK_BUDGET_CPU_S', 'FINISH_EARLY', 'cell_dir', 'plan', 'run_cell', 'bench'), "codesign.bench.cells")
