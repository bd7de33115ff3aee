"""The house's floors (ARCHITECTURE.md): what must never import what, read from the source.

Every `import` in a module counts, at module level or inside a function (lazy imports are
still dependencies), and the check is transitive over the package's own modules."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

import codesign

PKG = Path(codesign.__file__).parent
ROOT = PKG.parent.parent


def _module_name(path: Path) -> str:
    rel = path.relative_to(PKG).with_suffix("")
    parts = [p for p in rel.parts if p != "__init__"]
    return ".".join(["codesign", *parts])


def _imports(path: Path, name: str) -> set[str]:
    """codesign.* modules imported anywhere in the file."""
    pkg = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names if a.name.startswith("codesign")}
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = pkg.split(".")[: len(pkg.split(".")) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            if not mod.startswith("codesign"):
                continue
            out.add(mod)
            out |= {f"{mod}.{a.name}" for a in node.names}  # `from . import x` imports module x
    return out


GRAPH = {}
for p in PKG.rglob("*.py"):
    GRAPH[_module_name(p)] = _imports(p, _module_name(p))
for p in (ROOT / "baselines").glob("*.py"):
    GRAPH[f"baselines.{p.stem}"] = _imports(p, f"baselines.{p.stem}")
GRAPH = {m: {d for d in deps if d in GRAPH and d != m} for m, deps in GRAPH.items()}


def reachable(module: str) -> set[str]:
    seen, todo = set(), [module]
    while todo:
        for d in GRAPH.get(todo.pop(), ()):
            if d not in seen:
                seen.add(d)
                todo.append(d)
    return seen


#: The layers, lowest first (ARCHITECTURE.md; README "Layout"): a module imports only from its own
#: layer and the ones below. The problem statement (the design vector, the task and its typed
#: TOML reading) is read by every layer; the face (the command line) may import everything.
LAYERS = [
    ("problem statement", ("codesign", "codesign.geometry", "codesign.tables", "codesign.task")),
    ("aerodynamics", ("codesign.aero",)),
    ("inner problem", ("codesign.inner",)),
    ("evaluator", ("codesign.evaluator", "codesign.gradcheck")),
    ("strategies", ("codesign.strategies", "baselines")),
    ("bench", ("codesign.bench",)),
    ("report", ("codesign.report",)),
    ("face", ("codesign.cli",)),
]


def layer_of(module: str) -> int:
    """Index in LAYERS of the most specific entry that is `module` or a package above it."""
    best, depth = None, -1
    for i, (_, roots) in enumerate(LAYERS):
        for r in roots:
            if (module == r or module.startswith(r + ".")) and r.count(".") > depth:
                best, depth = i, r.count(".")
    assert best is not None, f"{module} is in no layer: add it to LAYERS"
    return best


SOLVER_SIDE = {"codesign.inner.ocp", "codesign.inner.model_ocp", "codesign.inner.sensitivity", "codesign.evaluator"}
HARNESS = {m for m in GRAPH if m.startswith(("codesign.bench", "codesign.report"))} | {"codesign.cli"}
REPORT = sorted(m for m in GRAPH if m.startswith("codesign.report"))
AERO = sorted(m for m in GRAPH if m.startswith("codesign.aero"))
STRATEGIES = sorted(m for m in GRAPH if m.startswith("codesign.strategies"))

RULES = [
    # (modules, what they must never reach, why)
    (REPORT, SOLVER_SIDE | {"codesign.bench.runner"}, "the report draws from saved data alone"),
    (AERO + ["codesign.inner.glider"], SOLVER_SIDE | HARNESS | {"codesign.strategies"},
     "physics and aerodynamics know nothing of the solver, runner or CLI"),
    (["codesign.evaluator", "codesign.inner.ocp", "codesign.inner.model_ocp", "codesign.inner.sensitivity"],
     HARNESS | {"codesign.strategies"}, "the evaluator does not own the clock"),
    (["codesign.inner.ocp", "codesign.inner.model_ocp"],
     {"codesign.aero.aerodynamics", "codesign.aero.constraints", "codesign.evaluator"},
     "the OCPs know nothing about designs or NeuralFoil: the wing model is an argument"),
    (STRATEGIES, HARNESS, "a strategy knows nothing of the runner that drives it"),
]


def test_strategies_never_import_the_solver_directly():
    """A strategy asks the evaluator (which solves the OCPs); it never solves one itself."""
    files = {f"codesign.strategies.{p.stem}": p for p in (PKG / "strategies").glob("*.py")}
    files.update({f"baselines.{p.stem}": p for p in (ROOT / "baselines").glob("*.py")})
    for name, p in files.items():
        bad = _imports(p, name) & {"codesign.inner.ocp", "codesign.inner.sensitivity"}
        assert not bad, f"{p} imports {sorted(bad)}"


def test_the_graph_was_read():
    assert len(GRAPH) >= 40 and "codesign.evaluator" in reachable("codesign.bench.runner")
    assert "codesign.task" in reachable("codesign.inner.ocp") and "baselines.fixed" in GRAPH


def test_no_module_imports_a_layer_above_its_own():
    """Issue #39: the subpackages are the layers; every import runs down (or stays in its layer)."""
    upward = [f"{m} ({LAYERS[layer_of(m)][0]}) imports {d} ({LAYERS[layer_of(d)][0]})"
              for m, deps in sorted(GRAPH.items()) for d in sorted(deps) if layer_of(d) > layer_of(m)]
    assert not upward, "\n".join(upward)


@pytest.mark.parametrize("package", ["codesign.aero", "codesign.inner", "codesign.bench", "codesign.report",
                                     "codesign.strategies"])
def test_each_layer_says_its_job_and_what_it_may_import(package):
    import importlib

    doc = importlib.import_module(package).__doc__ or ""
    assert len(doc.splitlines()) >= 3, f"{package} has no docstring saying its job"
    if package != "codesign.strategies":
        assert "May import" in doc, f"{package}'s docstring does not say what it may import"
        listed = {m.rsplit(".", 1)[1] for m in GRAPH if m.startswith(package + ".") and m.count(".") == 2}
        missing = sorted(m for m in listed if f"    {m} " not in doc)
        assert not missing, f"{package}'s docstring does not list {missing}"


def test_an_old_module_path_is_refused_with_its_new_one():
    """Issue #39 moved the modules into the layers' subpackages: the old path is refused, naming
    the new one (never a silent alias); every new path imports."""
    import importlib

    for old, new in codesign.MOVED.items():
        importlib.import_module(new)
        with pytest.raises(ImportError, match=new.replace(".", r"\.")):
            importlib.import_module(old)
    with pytest.raises(ImportError, match=r"codesign\.inner\.ocp"):
        from codesign import ocp  # noqa: F401
    from codesign.bench import cells  # noqa: F401  (a package's old names name their module)
    with pytest.raises(AttributeError, match=r"codesign\.bench\.cells\.run_cell"):
        codesign.bench.run_cell  # noqa: B018


def test_the_plug_in_surface_did_not_move():
    """The README's plug-in example: one import for the protocol, one for the search spread."""
    from codesign import geometry
    from codesign.strategies import Request, Strategy, register  # noqa: F401

    assert geometry.SEARCH_SPREAD.shape == (geometry.N_PARAMS,)


@pytest.mark.parametrize("modules,forbidden,why", RULES, ids=[r[2] for r in RULES])
def test_floors(modules, forbidden, why):
    for m in modules:
        assert m in GRAPH, f"{m} not found"
        bad = reachable(m) & forbidden
        assert not bad, f"{m} reaches {sorted(bad)}: {why}"
