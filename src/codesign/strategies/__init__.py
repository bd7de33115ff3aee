"""Strategies: the plug-in protocol and its registry.

A strategy proposes designs; it never evaluates them. The runner asks it for requests
(`ask`), has the Evaluator answer them under the runner's clock, and hands the records back
(`tell`). So the clock, the budget and the evaluation are the same for every strategy, and
a new strategy is one class:

    from codesign.strategies import Strategy, Request, register

    @register("my-random")
    class MyRandom(Strategy):
        def ask(self):
            return [Request(self.rng.normal(self.start, 0.01))]
        def tell(self, requests, records):
            self.observe(records)

Registering is the decorator above, run by importing the module: from the command line,
``codesign run|bench --plugin my_strategies/random_search.py`` (a file or an importable module,
`load_plugins`), or, for an installed package, an entry point in the group
``codesign.strategies`` (how the baselines in ``baselines/`` are registered).

Layer 4 of the house (ARCHITECTURE.md). May import: `codesign.geometry`, `codesign.task`, the
aerodynamics and the glider's physics (the sequential baseline's proxy computes with them), the
evaluator's record types (`codesign.evaluator`) and itself. Never a solver (`inner.ocp`,
`inner.sensitivity`), the bench or the report: a strategy asks the evaluator, it never solves an
OCP itself (tests/test_architecture.py).
"""

from __future__ import annotations

import hashlib
import importlib
import importlib.metadata
import importlib.util
import sys
from abc import ABC, abstractmethod
from pathlib import Path
from dataclasses import dataclass
from typing import Any, Callable, ClassVar, Sequence

import numpy as np

from .. import STRATEGY_ENTRY_POINTS, geometry
from ..evaluator import EvaluationRecord, JointStep, WarmStop
from ..task import Task

ENTRY_POINT_GROUP = STRATEGY_ENTRY_POINTS


@dataclass
class Request:
    """Evaluate `design`; warm-start its OCPs from `start` (a previous record) if given;
    `gradient=True` also asks for dPhi/dpsi (gradient-based strategies); `warm_stop` ends the
    warm solves early (`codesign.inner.ocp.WarmStop`: an inexact method's tracked inner solutions);
    `joint` asks for one simultaneous step from `design` (`codesign.inner.joint_nlp.JointStep`,
    `Evaluator.joint_step`: `start` must then be a record of `design` with every state
    converged, and the answer is the record of the design the step reaches)."""

    design: np.ndarray
    start: EvaluationRecord | None = None
    gradient: bool = False
    warm_stop: WarmStop | None = None
    joint: JointStep | None = None


def best_of(records: list[EvaluationRecord],
            best: EvaluationRecord | None = None) -> EvaluationRecord | None:
    """The lowest-Phi converged, feasible record among `records` and `best` (the first wins ties)."""
    for r in records:
        if r.ok and r.feasible and (best is None or r.cost < best.cost):
            best = r
    return best


class Strategy(ABC):
    """Base class of every strategy. Subclasses implement `ask` and `tell`.

    `ask()` returns the next batch of requests (evaluated in order, possibly in parallel),
    or None when the strategy has finished. The runner may stop it earlier (budget): it
    starts no request once the budget is spent. A strategy that does long work of its own
    inside `ask` (the sequential baseline's proxy optimisation) polls `budget_left()` (CPU
    seconds, set by the runner; infinite outside a run) and cuts that work short. The runner
    journals every answer and gives the same answers again when the run resumes, so such
    work stops at the same point in a replay.
    `observe` keeps the best feasible design seen, which `best()` reports.

    `lower`, `upper` (18,) are the task's design box (`Task.design_box()`, chord units): every
    requested design must lie inside it (the Evaluator refuses anything outside). `start` (18,)
    is where the search starts: NACA 4412, or the seed's perturbation of it (`perturbed_start`)."""

    name: ClassVar[str] = ""
    #: True when the seed changes nothing (the bench then runs one seed; stochastic
    #: strategies, and plug-ins that do not say, run on every bench seed).
    deterministic: ClassVar[bool] = False
    #: True when the seed perturbs the start: `start` is then `geometry.seeded_start(seed,
    #: lower, upper)`, NACA 4412 plus a Gaussian of 1e-3 x `geometry.SEARCH_SPREAD` per
    #: parameter (seed 0: NACA 4412 itself, bit for bit). For the rounding-sensitive gradient
    #: methods, whose bench seeds are then samples of their path; False: NACA 4412 on every seed.
    perturbed_start: ClassVar[bool] = False
    #: True when the strategy asks for gradients: the runner then builds the Evaluator's
    #: one-off gradient machinery before its clock starts (`Evaluator.prepare_gradient`).
    uses_gradient: ClassVar[bool] = False
    #: True when the strategy asks for joint steps (`Request.joint`): the runner then builds the
    #: Evaluator's joint NLP before its clock starts (`Evaluator.prepare_joint`).
    uses_joint: ClassVar[bool] = False

    def __init__(self, task: Task, seed: int = 0, **options: Any):
        self.task = task
        self.seed = seed
        self.options = options
        self.rng = np.random.default_rng(seed)
        self.lower, self.upper = task.design_box()
        self.start = (geometry.seeded_start(seed, self.lower, self.upper) if self.perturbed_start
                      else geometry.NACA4412.copy())
        self.best_record: EvaluationRecord | None = None
        self.budget_left: Callable[[], float] = lambda: float("inf")

    @abstractmethod
    def ask(self) -> list[Request] | None:
        """Next requests, or None when done."""

    @abstractmethod
    def tell(self, requests: list[Request], records: list[EvaluationRecord]) -> None:
        """Receive the records of the last `ask`, in the same order."""

    def observe(self, records: list[EvaluationRecord]) -> None:
        """Track the best feasible, converged record (lowest Phi)."""
        self.best_record = best_of(records, self.best_record)

    def best(self) -> np.ndarray | None:
        """Best feasible design found so far (18,), or None."""
        return None if self.best_record is None else np.asarray(self.best_record.design)


_REGISTRY: dict[str, type[Strategy]] = {}
_entry_points_loaded = False


def register(name: str) -> Callable[[type[Strategy]], type[Strategy]]:
    """Class decorator: register a strategy under `name` (duplicates are refused)."""

    def deco(cls: type[Strategy]) -> type[Strategy]:
        if name in _REGISTRY and _REGISTRY[name] is not cls:
            raise ValueError(f"a strategy named {name!r} is already registered ({_REGISTRY[name]!r})")
        cls.name = name
        _REGISTRY[name] = cls
        return cls

    return deco


_LOAD_ERRORS: dict[str, str] = {}


def _load_entry_points() -> None:
    """Register every entry point of the group. A plug-in that fails to import is set aside
    with its error (one broken plug-in must not take the others down); asking for it by
    name then raises that error."""
    global _entry_points_loaded
    if _entry_points_loaded:
        return
    _entry_points_loaded = True
    for ep in importlib.metadata.entry_points(group=ENTRY_POINT_GROUP):
        try:
            cls = ep.load()
        except Exception as exc:  # noqa: BLE001 - reported, not swallowed
            _LOAD_ERRORS[ep.name] = f"{ep.value}: {type(exc).__name__}: {exc}"
            continue
        if not (isinstance(cls, type) and issubclass(cls, Strategy)):
            _LOAD_ERRORS[ep.name] = f"{ep.value} is not a Strategy subclass"
            continue
        if ep.name not in _REGISTRY:
            register(ep.name)(cls)


class PluginError(ValueError):
    """A `--plugin` that cannot be used: missing file, failed import, or no strategy registered."""


#: Plug-ins loaded in this process: the resolved file (or module name) -> the strategies it registered.
_PLUGINS: dict[str, list[str]] = {}


def load_plugins(specs: Sequence[str]) -> dict[str, list[str]]:
    """Import each plug-in of `specs` (a path to a ``.py`` file, or an importable module name) so
    that its ``@register`` classes join the registry; -> {spec: the names it registered}.
    Raises `PluginError` naming the plug-in when the file does not exist, the import fails (with
    the exception), or it registers no strategy. Loading the same plug-in again is a no-op (its
    names are returned again), so a bench worker can load what the command line named."""
    _load_entry_points()  # an entry point's module registers through it, not through @register
    out: dict[str, list[str]] = {}
    for spec in specs:
        path = Path(spec)
        as_file = spec.endswith(".py") or path.parent != Path(".")
        key = str(path.resolve()) if as_file else spec
        if key not in _PLUGINS:
            module = _import_plugin(spec, path, key) if as_file else _import_plugin(spec)
            # what the module's own classes registered (also when an entry point imported it first)
            added = sorted(n for n, cls in _REGISTRY.items() if cls.__module__ == module.__name__)
            if not added:
                raise PluginError(f"--plugin {spec}: registers no strategy (no class decorated with "
                                  "@codesign.strategies.register)")
            _PLUGINS[key] = added
        out[spec] = _PLUGINS[key]
    return out


def _import_plugin(spec: str, path: Path | None = None, key: str = "") -> Any:
    """The plug-in's module: a file `path` executed under a name of its own (`key`, its resolved
    path, makes the name unique), or the importable module `spec`; `PluginError` otherwise."""
    if path is not None and not path.is_file():
        raise PluginError(f"--plugin {spec}: no such file")
    try:
        if path is None:
            return importlib.import_module(spec)
        name = f"codesign_plugin_{path.stem}_{hashlib.sha256(key.encode()).hexdigest()[:12]}"
        module_spec = importlib.util.spec_from_file_location(name, path)
        if module_spec is None or module_spec.loader is None:
            raise ImportError("not an importable Python file")
        module = importlib.util.module_from_spec(module_spec)
        sys.modules[name] = module  # dataclasses and pickling look the module up by name
        try:
            module_spec.loader.exec_module(module)
        except BaseException:
            sys.modules.pop(name, None)
            raise
        return module
    except Exception as exc:  # noqa: BLE001 - the user's code: reported with its own error
        raise PluginError(f"--plugin {spec}: import failed: {type(exc).__name__}: {exc}") from exc


def available() -> dict[str, type[Strategy]]:
    """All registered strategies, by name (decorated ones and entry points that loaded;
    `load_errors()` says why any others did not)."""
    _load_entry_points()
    return dict(sorted(_REGISTRY.items()))


def load_errors() -> dict[str, str]:
    """Entry points that failed to load, with the reason."""
    _load_entry_points()
    return dict(_LOAD_ERRORS)


def check_name(name: str) -> type[Strategy]:
    """The registered strategy `name`; KeyError (unknown: the message lists the registered
    ones) or ImportError (its plug-in failed to load, and why). Cheap: callers check the
    name before they build anything."""
    strategies = available()
    if name in _LOAD_ERRORS and name not in strategies:
        raise ImportError(f"strategy {name!r} failed to load: {_LOAD_ERRORS[name]}")
    if name not in strategies:
        raise KeyError(f"unknown strategy {name!r}; registered: {', '.join(strategies)}")
    return strategies[name]


def create(name: str, task: Task, seed: int = 0, **options: Any) -> Strategy:
    """Instantiate a registered strategy (`check_name`'s errors for an unknown or broken one)."""
    return check_name(name)(task, seed=seed, **options)
