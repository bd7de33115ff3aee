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
GRAPH = {m: {d for d in deps if d in GRAPH and d != m} for m, deps in GRAPH.items()}


def reachable(module: str) -> set[str]:
    seen, todo = set(), [module]
    while todo:
        for d in GRAPH.get(todo.pop(), ()):
            if d not in seen:
                seen.add(d)
                todo.append(d)
    return seen


SOLVER_SIDE = {"codesign.ocp", "codesign.model_ocp", "codesign.sensitivity", "codesign.evaluator"}
HARNESS = {"codesign.runner", "codesign.bench", "codesign.cli", "codesign.executor",
           "codesign.dask_executor", "codesign.journal", "codesign.report", "codesign.figures",
           "codesign.rescore", "codesign.validation", "codesign.store"}

RULES = [
    # (modules, what they must never reach, why)
    (["codesign.report", "codesign.figures", "codesign.rundata"], SOLVER_SIDE | {"codesign.runner"},
     "the report draws from saved data alone"),
    (["codesign.geometry", "codesign.neuralfoil_jax", "codesign.surrogate", "codesign.constraints",
      "codesign.aerodynamics", "codesign.glider"], SOLVER_SIDE | HARNESS | {"codesign.strategies"},
     "physics and aerodynamics know nothing of the solver, runner or CLI"),
    (["codesign.evaluator", "codesign.ocp", "codesign.model_ocp", "codesign.sensitivity"],
     HARNESS | {"codesign.strategies"}, "the evaluator does not own the clock"),
    (["codesign.ocp", "codesign.model_ocp"], {"codesign.aerodynamics", "codesign.constraints", "codesign.evaluator"},
     "the OCPs know nothing about designs or NeuralFoil: the wing model is an argument"),
    (["codesign.strategies", "codesign.strategies.nested", "codesign.strategies.nested_sqp", "codesign.strategies.nested_inexact",
      "codesign.strategies.penalty"],
     HARNESS, "a strategy knows nothing of the runner that drives it"),
]


def test_strategies_never_import_the_solver_directly():
    """A strategy asks the evaluator (which solves the OCPs); it never solves one itself."""
    files = {f"codesign.strategies.{p.stem}": p for p in (PKG / "strategies").glob("*.py")}
    files.update({f"baselines.{p.stem}": p for p in (ROOT / "baselines").glob("*.py")})
    for name, p in files.items():
        bad = _imports(p, name) & {"codesign.ocp", "codesign.sensitivity"}
        assert not bad, f"{p} imports {sorted(bad)}"


def test_the_graph_was_read():
    assert len(GRAPH) >= 20 and "codesign.evaluator" in reachable("codesign.runner")


@pytest.mark.parametrize("modules,forbidden,why", RULES, ids=[r[2] for r in RULES])
def test_floors(modules, forbidden, why):
    for m in modules:
        assert m in GRAPH, f"{m} not found"
        bad = reachable(m) & forbidden
        assert not bad, f"{m} reaches {sorted(bad)}: {why}"
