"""The command line on a short task file: as a subprocess (the installed `codesign` script) where
the test is about what a shell sees of a real run, in this process (`codesign_here`, the same
`cli.main`) where it is about a refusal that must come before any work (each subprocess costs
3-5 s of imports; the refusals' exit codes and messages are `main`'s own either way)."""

from __future__ import annotations

import contextlib
import io
import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from codesign import cli, geometry
from codesign.bench import rescore, runner, validation
from codesign.report.rundata import fmt
from codesign.task import load_task

from conftest import PERCHING_STATES, SHORT, write_short_task_file

_SCRIPT = Path(sys.executable).parent / "codesign"
CODESIGN = [str(_SCRIPT)] if _SCRIPT.is_file() else [sys.executable, "-m", "codesign.cli"]



def codesign(*args: str, cwd: Path | None = None, timeout: float = 600) -> subprocess.CompletedProcess:
    return subprocess.run([*CODESIGN, *map(str, args)], capture_output=True, text=True,
                          cwd=cwd, timeout=timeout)


def codesign_here(*args: str) -> subprocess.CompletedProcess:
    """`codesign ARGS` through `cli.main` in this process: its exit code (argparse's SystemExit
    included) and what it printed, in the shape `codesign()` returns."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = cli.main([str(a) for a in args])
        except SystemExit as exc:
            code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 2)
    return subprocess.CompletedProcess(["codesign", *map(str, args)], code, out.getvalue(), err.getvalue())


def assert_clean_error(p: subprocess.CompletedProcess, *fragments: str) -> None:
    """Exit code 2, one 'error: ...' message on stderr naming the problem, no traceback."""
    assert p.returncode == 2, (p.returncode, p.stdout, p.stderr)
    assert "Traceback" not in p.stderr, p.stderr
    assert p.stderr.startswith("error: "), p.stderr
    for f in fragments:
        assert f in p.stderr, (f, p.stderr)
    assert p.stdout == ""


def phi_from_text(stdout: str) -> float:
    m = re.search(r"Phi \(mean terminal cost\) = (\S+)", stdout)
    assert m, stdout
    return float(m.group(1))


@pytest.fixture(scope="module")
def task_file(tmp_path_factory) -> Path:
    return write_short_task_file(tmp_path_factory.mktemp("cli") / "short_perching.toml")


def test_task_file_is_the_short_task(task_file, short_task):
    """The CLI's task file is the same problem as the in-process short task."""
    t = load_task(task_file)
    assert t.fingerprint() == short_task.fingerprint()
    assert t.name == "perching" and t.ocp.horizon * t.ocp.segments == 12 and len(t.ocp.initial_states) == 2


def test_evaluate_json(task_file, naca_record):
    p = codesign("evaluate", "--task", task_file, "--json")
    assert p.returncode == 0, p.stderr[-3000:]
    lines = p.stdout.strip().splitlines()
    assert len(lines) == 1
    d = json.loads(lines[0])
    assert {"task", "design", "cost", "costs", "converged", "constraints", "cpu_s"} <= set(d)
    assert d["task"] == "perching" and d["design"] == geometry.NACA4412.tolist()
    assert len(d["costs"]) == len(d["converged"]) == len(PERCHING_STATES)
    assert d["converged"] == [True] * len(PERCHING_STATES) and d["ok"] is True
    assert d["cost"] == pytest.approx(float(np.mean(d["costs"])), rel=1e-12)
    # scored by the rule; its cold-only value is the in-process cold evaluation of the same problem
    assert d["score"]["phi_cold"] == pytest.approx(naca_record.cost, rel=1e-9) and d["mode"] == "score"
    assert {s["source"] for s in d["score"]["states"]} <= {"glide", "continuation", "homotopy", "refined"}
    # each state's cost is its winner's, refined to tolerance on a mesh finer than the short task's 12
    # intervals (issue #37), within the refinement check of its task-mesh candidate
    for s, cost in zip(d["score"]["states"], d["costs"]):
        res = s["candidates"][s["winner"]]["resolution"]
        assert s["verified"] and res["resolved"] and res["local_error_max"] <= 1e-3 and res["mesh"]["intervals"] > 12
        assert cost == pytest.approx(res["terminal_cost"], rel=1e-12)
    assert d["constraints"]["confidence_mean"] == pytest.approx(naca_record.constraints["confidence_mean"])
    assert d["cpu_s"] > 0


@pytest.mark.slow
def test_evaluate_json_gives_both_models(tmp_path):
    """With the reference stage on, `evaluate --json` gives Phi under NeuralFoil beside the task
    surrogate's (the paper's quantity), per state and their gap; `--no-reference` leaves it out."""
    f = write_short_task_file(tmp_path / "short_reference.toml", reference=True)
    p = codesign("evaluate", "--task", f, "--json")
    assert p.returncode == 0, p.stderr[-3000:]
    d = json.loads(p.stdout)
    assert len(d["costs_reference"]) == len(PERCHING_STATES)
    # issue #37: a state whose NeuralFoil candidates none resolved has no cost, says why, and the
    # design then has no Phi under NeuralFoil (never an unverified number in its place)
    missing = [i for i, c in enumerate(d["costs_reference"]) if c is None]
    unverified = d["score"]["reference"]["unverified"]
    assert [int(r.split(":")[0].split()[1]) - 1 for r in unverified] == missing, unverified
    if missing:
        assert d["phi_reference"] is None and d["reference_gap"] is None
    else:
        assert d["phi_reference"] == pytest.approx(float(np.mean(d["costs_reference"])), rel=1e-12)
        assert d["reference_gap"] == pytest.approx(d["phi_reference"] / d["cost"] - 1, rel=1e-9)
    assert d["score"]["reference"]["screen"]["degree"] == [40, 12]
    text = codesign("evaluate", "--task", f)
    assert "Phi under NeuralFoil itself (the reference model)" in text.stdout
    plain = codesign("evaluate", "--task", f, "--json", "--no-reference")
    assert "phi_reference" not in json.loads(plain.stdout) and json.loads(plain.stdout)["cost"] == pytest.approx(d["cost"])


# the dict's parsing is tested in-process (test_geometry::test_load_list_and_kulfan_forms)
# both forms run under `make test-slow` (test_evaluate_json keeps a real `codesign evaluate` subprocess in
# the default suite; the design file's parsing and refusals are tested in-process)
@pytest.mark.parametrize("form", [pytest.param("list", marks=pytest.mark.slow), pytest.param("kulfan", marks=pytest.mark.slow)])
def test_evaluate_design_file(task_file, tmp_path, short_evaluator, perturbed_design, form):
    """--design with 18 numbers or a Kulfan dict evaluates THAT design (not NACA 4412)."""
    if form == "list":
        content = perturbed_design.tolist()
    else:
        content = {k: (v.tolist() if isinstance(v, np.ndarray) else v)
                   for k, v in geometry.to_kulfan_dict(perturbed_design).items()}
    f = tmp_path / f"design_{form}.json"
    f.write_text(json.dumps(content))
    p = codesign("evaluate", "--task", task_file, "--design", f)
    assert p.returncode == 0, (p.stdout, p.stderr[-3000:])
    assert "Traceback" not in p.stderr
    assert len(re.findall(r"^  state \d+: cost", p.stdout, flags=re.M)) == len(PERCHING_STATES)
    assert "all converged: True" in p.stdout
    # the rule's score of THAT design (its winners refined to tolerance, issue #37), in process
    from codesign.bench.scoring import Scorer
    rec = Scorer(short_evaluator).score(perturbed_design, reference=False)
    naca = short_evaluator.evaluate(geometry.NACA4412)
    assert abs(rec.phi - naca.cost) > 1e-2  # the design matters
    assert phi_from_text(p.stdout) == pytest.approx(rec.phi, abs=6e-5)  # printed with 4 decimals


@pytest.mark.parametrize("content, fragment", [
    ("[0.1, 0.2,", "not valid JSON"),
    (json.dumps(geometry.NACA4412[:17].tolist()), "shape (18,)"),
    (json.dumps(geometry.NACA4412.tolist() + [0.0]), "shape (18,)"),
    (json.dumps({"upper_weights": [0.2] * 8, "lower_weights": [-0.1] * 8}), "Kulfan dict"),
    (json.dumps([*geometry.NACA4412[:17].tolist(), -0.01]), "TE_thickness"),
    (json.dumps(["x"] * 18), "numeric"),
    (None, "cannot read design file"),
], ids=["malformed", "17-numbers", "19-numbers", "kulfan-missing-keys", "out-of-bounds",
        "strings", "missing-file"])
def test_evaluate_bad_design_file(task_file, tmp_path, content, fragment):
    f = tmp_path / "design.json"
    if content is not None:
        f.write_text(content)
    p = codesign_here("evaluate", "--task", task_file, "--design", f)
    assert_clean_error(p, fragment, str(f))


@pytest.mark.parametrize("kind", ["unknown-name", "missing-path", "bad-toml", "missing-platform"])
def test_evaluate_bad_task(tmp_path, task_file, kind):
    if kind == "unknown-name":
        task, fragments = "no-such-task", ["no task file", "perching"]
    elif kind == "missing-path":
        task, fragments = str(tmp_path / "nope.toml"), ["no task file"]
    elif kind == "bad-toml":
        task = tmp_path / "bad.toml"
        task.write_text("name = 'x'\n[ocp\nhorizon = 3\n")
        fragments = ["not valid TOML", str(task)]
    else:
        task = tmp_path / "noplatform.toml"
        task.write_text(re.sub(r'(?m)^platform = ".*"$', 'platform = "missing_glider.toml"',
                               task_file.read_text()))
        fragments = ["'platform' -> names", "missing_glider.toml", "which is not a file"]
    assert_clean_error(codesign_here("evaluate", "--task", task), *fragments)


def test_evaluate_refuses_a_design_breaking_the_thickness_rule_at_once(task_file, tmp_path):
    """Upper and lower weights swapped (a self-intersecting airfoil): refused before any
    solve with exit 3, the rule, its task-file key and the stations named; nothing on stdout."""
    swapped = geometry.NACA4412.copy()
    swapped[:8], swapped[8:16] = geometry.NACA4412[8:16], geometry.NACA4412[:8]
    f = tmp_path / "swapped.json"
    geometry.save_design(f, swapped)
    p = codesign_here("evaluate", "--task", task_file, "--design", f)
    assert p.returncode == 3, (p.returncode, p.stderr)
    assert p.stdout == "" and "Traceback" not in p.stderr
    for fragment in ("violates the thickness rule", "[constraints] thickness_min = 0.05", "upper_0 - lower_0",
                     "--allow-infeasible"):
        assert fragment in p.stderr, (fragment, p.stderr)


@pytest.mark.parametrize("budget", ["0", "-1", "nan", "inf", "ten"])
@pytest.mark.parametrize("command", ["run", "bench"])
def test_senseless_budget_is_refused_before_anything_is_written(tmp_path, task_file, command, budget):
    out = tmp_path / "out"
    args = ["--strategy", "fixed", "--task", task_file] if command == "run" else ["--tasks", "perching"]
    p = codesign_here(command, *args, f"--budget-cpu={budget}", "--out", out)
    assert p.returncode == 2, (p.returncode, p.stderr)
    assert "--budget-cpu: must be a finite number of CPU seconds > 0" in p.stderr and p.stdout == ""
    assert not out.exists()


def test_unknown_strategy_is_refused_before_anything_is_built(tmp_path, task_file):
    out = tmp_path / "out"
    assert_clean_error(codesign_here("run", "--strategy", "nestd", "--task", task_file, "--out", out),
                       "unknown strategy 'nestd'", "registered: ", "nested")
    assert not out.exists()
    p = codesign_here("run", "--help")
    assert p.returncode == 0 and "a registered strategy: " in p.stdout and "nested" in p.stdout


def test_bad_task_file_in_run_is_refused_before_anything_is_written(tmp_path, task_file):
    bad = tmp_path / "typo.toml"
    bad.write_text(task_file.read_text().replace("max_cpu_time = ", "max_cpu_tim = "))
    out = tmp_path / "out"
    assert_clean_error(codesign_here("run", "--strategy", "fixed", "--task", bad, "--out", out),
                       str(bad), "[ocp]", "unknown key 'max_cpu_tim'; did you mean 'max_cpu_time'?")
    assert not out.exists()


def test_strategies_lists_fixed():
    p = codesign_here("strategies")
    assert p.returncode == 0, p.stderr
    lines = [ln for ln in p.stdout.splitlines() if ln.split() and ln.split()[0] == "fixed"]
    assert len(lines) == 1 and "baselines.fixed.FixedStrategy" in lines[0]


@pytest.mark.slow  # end to end, tens of CPU s: `make test-slow` (README, "Tests")
def test_report_from_runner_output(tmp_path, short_evaluator, naca_record):
    run_dir = tmp_path / "runs" / "perching" / "fixed" / "seed0"
    res = runner.run("fixed", "perching", 20.0, 0, run_dir, evaluator=short_evaluator)
    # the run's final score is the rule's (its winners refined to tolerance, issue #37)
    from codesign.bench.scoring import Scorer
    ruled = Scorer(short_evaluator).score(geometry.NACA4412, reference=False)
    assert res.final is not None and res.final.cost == pytest.approx(ruled.phi, rel=1e-6)
    refused = codesign("report", "--out", tmp_path)  # a complete run without its pooled score
    assert_clean_error(refused, "score.json", "codesign rescore --out")
    rescore.rescore_bench(tmp_path, overrides=SHORT, log=None, refine=False)
    lines = validation.validate_bench(tmp_path, overrides=SHORT, log=None)  # the 4 validation states
    assert [ln["error"] for ln in lines] == [None] and lines[0]["phi"] is not None
    p = codesign("report", "--out", tmp_path)
    assert p.returncode == 0, p.stderr[-3000:]
    md = tmp_path / "results.md"
    assert md.is_file() and str(md) in p.stdout
    text = md.read_text()
    row = next(ln for ln in text.splitlines() if ln.startswith("| fixed |"))
    cells = [c.strip() for c in row.strip("|").split("|")]
    # perching (ours): the short task scores without the reference stage, so its NeuralFoil number is
    # missing and marked; the short test mesh is deliberately coarse, so its audit fails and says so
    # perching (ours, NeuralFoil): the short task scores without the reference stage, so there is no
    # ranked number; the cell carries no other verdict (issue #37: the audits are the Verification section's)
    assert cells[1] == "n/a"
    assert cells[2:4] == [f"{ruled.phi:.2f}", "n/a"]  # the task surrogate's Phi, no gap
    result = json.loads((run_dir / "result.json").read_text())
    # the run's audit is of the rule's winners, refined to tolerance: it passes on the coarse short mesh
    assert result["verify"]["passed"] is True and (run_dir / "final_solutions.npz").is_file()
    assert cells[4] == "19.06"                     # perching (paper)
    assert cells[5] == "not run"                   # landing (ours)
    assert (tmp_path / "results.csv").is_file() and (tmp_path / "evaluations.csv").is_file()
    gen = text.split("## Generalisation")[1].split("\n## ")[0]
    # the validation states' winners are refined to tolerance too (issue #37): verified, no mark
    assert f"| fixed | {fmt(naca_record.cost)} | {fmt(lines[0]['phi'])} | +0.00% | +0.00% |" in gen
    for fig in ("convergence_perching.png", "trajectories_perching.png", "airfoils_perching.png"):
        assert (tmp_path / fig).stat().st_size > 0


def test_validate_without_scored_cells_is_a_clean_error(tmp_path):
    (tmp_path / "runs").mkdir()
    assert_clean_error(codesign_here("validate", "--out", tmp_path), "no scored cell", "codesign rescore")


def test_report_without_runs_is_a_clean_error(tmp_path):
    assert_clean_error(codesign_here("report", "--out", tmp_path), "no runs")


VERIFY_STATE_KEYS = ("local_error_max", "local_error_by_state", "replay_terminal_cost", "terminal_cost",
                     "refined_terminal_cost", "surrogate_errors", "min_confidence_visited",
                     "post_stall_time_fraction")


def test_verify_json_on_a_coarse_mesh_fails_with_its_figures(tmp_path, naca_record):
    """`codesign verify --json`: the contract's keys; the short mesh is too coarse and, with the
    refinement's cap at the task mesh itself (`[score] mesh_max_intervals` = its 12 intervals), the
    rule cannot refine it (issue #37): no state resolved, the task-mesh solutions fail, exit 1."""
    capped = write_short_task_file(tmp_path / "capped.toml", score={"mesh_max_intervals": 12})
    p = codesign("verify", "--task", capped, "--json")
    assert p.returncode == 1, p.stderr[-3000:]
    d = json.loads(p.stdout)
    for key in ("task", "design", "states", "phi", "phi_refined", "passed"):
        assert key in d
    assert d["passed"] is False and d["phi"] == pytest.approx(naca_record.cost, rel=1e-6)
    assert len(d["states"]) == 2
    for s in d["states"]:
        assert all(k in s for k in VERIFY_STATE_KEYS) and s["checks"]["local_error"] is False
        assert s["intervals"] == 12
    text = codesign("verify", "--task", capped, "--no-refine")
    assert text.returncode == 1 and "FAILED" in text.stdout and "max(1, max_t |x_i(t)|)" in text.stdout


@pytest.mark.slow  # end to end, tens of CPU s: `make test-slow` (README, "Tests")
def test_verify_run_audits_saved_solutions_and_refuses_a_missing_run(tmp_path, task_file, short_evaluator):
    run_dir = tmp_path / "runs" / "perching" / "fixed" / "seed0"
    runner.run("fixed", "perching", 20.0, 0, run_dir, evaluator=short_evaluator)
    other = codesign("verify", "--run", run_dir)  # the run used the short task, not tasks/perching.toml
    assert other.returncode == 2 and "another definition of task 'perching'" in other.stderr
    p = codesign("verify", "--run", run_dir, "--task", task_file, "--json", "--no-refine")
    assert p.returncode == 1, p.stderr[-3000:]
    d = json.loads(p.stdout)
    saved = json.loads((run_dir / "result.json").read_text())["verify"]
    assert [s["local_error_max"] for s in d["states"]] == pytest.approx(
        [s["local_error_max"] for s in saved["states"]], rel=1e-9)
    missing = codesign("verify", "--run", tmp_path / "nowhere")
    assert missing.returncode == 2 and "result.json is missing" in missing.stderr
    (run_dir / "final_solutions.npz").unlink()
    gone = codesign("verify", "--run", run_dir, "--task", task_file)
    assert gone.returncode == 2 and "final_solutions.npz is missing" in gone.stderr


def test_rescore_refuses_an_unknown_cell_before_any_work(tmp_path, task_file):
    """`codesign rescore --cell` naming no finished cell: exit 2, the selector named, nothing written."""
    d = tmp_path / "runs" / "perching" / "fixed" / "seed0"
    d.mkdir(parents=True)
    (d / runner.RESULT).write_text(json.dumps({"task": "perching"}))
    p = codesign_here("rescore", "--out", tmp_path, "--cell", "perching/nested")
    assert_clean_error(p, "--cell perching/nested: no finished cell matches", "perching/fixed/seed0")
    assert sorted(x.name for x in d.iterdir()) == [runner.RESULT]


def test_verify_refuses_a_degree_refinement_of_a_hermite_simpson_task_before_any_work(task_file):
    """`codesign verify --refinement degree` on a Hermite-Simpson task: exit 2 with the reason,
    before the design is evaluated (a p-refinement needs a Radau task)."""
    p = codesign_here("verify", "--task", task_file, "--refinement", "degree")
    assert_clean_error(p, "degree refinement needs transcription", "radau")


# ------------------------------------------------------------------ --plugin (issue #24)
def readme_plugin_example() -> str:
    """The README's `my_strategies/random_search.py` block, as written there."""
    text = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    start = text.index("# my_strategies/random_search.py")
    return text[start:text.index("```", start)]


@pytest.fixture
def clean_registry(monkeypatch):
    """The registry and the loaded plug-ins restored after the test (a plug-in's strategy must
    not leak into tests that list every registered strategy)."""
    from codesign import strategies as strat
    strat.available()
    monkeypatch.setattr(strat, "_REGISTRY", dict(strat._REGISTRY))
    monkeypatch.setattr(strat, "_PLUGINS", dict(strat._PLUGINS))
    return strat


def test_the_readme_strategy_loads_from_a_file_as_written(tmp_path, clean_registry, short_task):
    """`--plugin` on the README's example file registers `random-search`, a working strategy;
    loading it again is a no-op; a module name works the same."""
    strat = clean_registry
    f = tmp_path / "my_strategies" / "random_search.py"
    f.parent.mkdir()
    f.write_text(readme_plugin_example())
    assert strat.load_plugins([str(f)]) == {str(f): ["random-search"]}
    assert strat.load_plugins([str(f)]) == {str(f): ["random-search"]}
    s = strat.create("random-search", short_task, seed=1)
    (req,) = s.ask()
    assert np.asarray(req.design).shape == (18,)
    assert strat.load_plugins(["baselines.ngopt"]) == {"baselines.ngopt": ["ngopt"]}


def test_run_and_bench_refuse_a_bad_plugin_before_any_work(tmp_path, task_file, clean_registry):
    """A plug-in file that does not exist, fails to import, or registers nothing: exit 2 with
    the plug-in named and why; nothing is written."""
    missing = tmp_path / "nowhere.py"
    broken = tmp_path / "broken.py"
    broken.write_text("raise RuntimeError('boom')\n")
    empty = tmp_path / "empty.py"
    empty.write_text("X = 1\n")
    out = tmp_path / "out"
    for path, why in ((missing, "no such file"), (broken, "import failed: RuntimeError: boom"),
                      (empty, "registers no strategy")):
        p = codesign_here("run", "--plugin", path, "--strategy", "random-search", "--task", task_file,
                          "--out", out)
        assert_clean_error(p, f"--plugin {path}", why)
        b = codesign_here("bench", "--plugin", path, "--tasks", task_file, "--out", out)
        assert_clean_error(b, f"--plugin {path}", why)
    assert_clean_error(codesign_here("run", "--plugin", "no_such_module_xyz", "--strategy", "x", "--task",
                                     task_file, "--out", out), "import failed: ModuleNotFoundError")
    assert not out.exists()


@pytest.mark.slow  # a real run of the short task (tens of CPU s): `make test-slow`
def test_codesign_run_runs_the_readme_strategy_from_a_file(tmp_path, task_file):
    """The README's example, unpackaged, run by `codesign run --plugin FILE` as a user would."""
    f = tmp_path / "my_strategies" / "random_search.py"
    f.parent.mkdir()
    f.write_text(readme_plugin_example())
    out = tmp_path / "runs" / "random-search"
    p = codesign("run", "--plugin", f, "--strategy", "random-search", "--task", task_file,
                 "--budget-cpu", "15", "--out", out, "--quiet")
    assert p.returncode == 0, p.stderr[-3000:]
    summary = json.loads(p.stdout)
    assert summary["strategy"] == "random-search" and summary["n_evaluations"] >= 1
    assert json.loads((out / "result.json").read_text())["strategy"] == "random-search"


@pytest.mark.slow  # a bench cell in a spawned worker (tens of CPU s): `make test-slow`
def test_a_bench_worker_loads_the_plugin_itself(tmp_path, task_file):
    """`codesign bench --plugin`: each cell runs in a spawned process, which has none of the
    parent's imports; `run_cell` loads the plug-in there and the cell runs the strategy."""
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    from codesign.bench import cells as bench
    f = tmp_path / "random_search.py"
    f.write_text(readme_plugin_example())
    with ProcessPoolExecutor(1, mp_context=mp.get_context("spawn")) as pool:
        cell = pool.submit(bench.run_cell, str(task_file), "random-search", {}, 10.0, 0,
                           str(tmp_path / "cell"), 1, "process", None, False, [str(f)]).result()
    assert cell["status"] == "done" and cell["error"] is None, cell
    assert json.loads((tmp_path / "cell" / "result.json").read_text())["strategy"] == "random-search"
