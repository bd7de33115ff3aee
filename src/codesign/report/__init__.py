"""The report: the bench's pages and figures, functions of saved data alone.

Layer 6 of the house (ARCHITECTURE.md). Everything here reads `<out>/runs/...` and
`<out>/bench.json` back (`rundata`) and never the evaluator or a solver: a figure or a table
comes from what the bench saved, so `codesign report` rebuilds it from committed data.

Modules:
    rundata         saved run data read back into tidy frames (pandas)
    figures         the PNG figures
    page            results.md and the report's other files, assembled from the sections below
    header          results.md's title and command, then its budget and machine lines
    summary         the first screen: the verdict in plain words and one ranked table per task
    rule            the scoring rule under the title (text, K, refined candidates, reference stage)
    ranked          the ranked table: Phi per strategy and task, with bands and ranks, beside the paper's
    ranks           the rank tables: ranks with ties, and the ranking under NeuralFoil against the surrogate's
    runs            the Runs table: per-run detail
    agreement       agreement with `codesign evaluate`
    determinism     which strategies are deterministic
    anytime         the anytime view: time to targets, best so far at budget fractions
    head_to_head    CPU s for one strategy to reach another's final value
    generalisation  the final designs on the validation states
    verification    the per-state audits of the final designs; `mesh_text`
    budgets         budget accuracy and peak memory; `peak_rss`
    constraints     the upper-level constraints of the final designs
    bench_summary   the Bench section, from bench.json
    provenance      where the numbers come from
    csvfiles        results.csv and evaluations.csv
    text            the formatting several sections share

May import: the layers below for their constants and pure read-outs (`codesign.geometry`,
`codesign.task`, `codesign.bench.resolution`, `codesign.bench.trace`) and itself. Never the
evaluator, a solver, the runner or the command line.
"""


from .. import moved_names

#: the names of the module this package replaced (issue #39), now in `codesign.report.page`
__getattr__ = moved_names(__name__, ('RATIO_TARGET', 'VERSION_KEYS', 'RESULT_COLUMNS', 'AGREEMENT_TOL', 'MARK_GAP', 'MARK_UNRESOLVED', 'COST_TABLE_NOTE', 'PAPER_NOTES', 'mesh_text', 'ANYTIME_RULE', 'peak_rss', 'write_tables', 'make_report', 'quick_label'), "codesign.report.page")
