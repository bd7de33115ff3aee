"""codesign-bench: co-design of a glider's airfoil and its trajectories.

Importing the package pins numerical libraries to one thread (see below) and switches JAX
to float64: every numerical comparison in this
project (NeuralFoil port to 1e-10, implicit gradients against finite differences)
needs double precision.
"""

import os
import sys

# One thread per process unless the user says otherwise: CPU-time budgets are compared across
# strategies (a second BLAS/OpenMP thread would be counted, and would make MUMPS' pivoting,
# hence IPOPT's path through a nonconvex problem, depend on thread timing). Set before any
# numerical library starts its thread pool.
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")
os.environ.setdefault("XLA_FLAGS", "--xla_cpu_multi_thread_eigen=false")

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)

#: Environment switch: CODESIGN_JAX_CACHE=0 compiles every JAX map afresh in each process.
JAX_CACHE_ENV = "CODESIGN_JAX_CACHE"


def _persistent_jax_cache() -> None:
    """Keep XLA's compiled NeuralFoil maps on disk beside the compiled surrogates
    (`codesign.inner.compiled.cache_dir`'s parent, or $CODESIGN_CACHE_DIR/jax), so that every later
    process (a bench worker, a CLI call, a test) loads them instead of compiling again: an
    Evaluator's build 3.9 -> 2.4 CPU s on the test suite's short task, the reference stage's
    NeuralFoil derivatives tens of seconds. The cached executable is the same compilation of
    the same graph, so the numbers do not change. Safe to delete."""
    if os.environ.get(JAX_CACHE_ENV, "1") == "0":
        return
    from pathlib import Path

    if os.environ.get("CODESIGN_CACHE_DIR"):
        path = Path(os.environ["CODESIGN_CACHE_DIR"]) / "jax"
    else:
        path = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "codesign-bench" / "jax"
    jax.config.update("jax_compilation_cache_dir", str(path))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)


_persistent_jax_cache()

__version__ = "0.1.0"

#: the entry-point group strategy plug-ins register under (`codesign.strategies`)
STRATEGY_ENTRY_POINTS = "codesign.strategies"

#: The modules issue #39's layout moved into the layers' subpackages: old path -> new path. An
#: import by the old path is refused with a message naming the new one (never a silent alias,
#: so that a plug-in or script finds out where the code lives now). The plug-in surface did not
#: move: `codesign.strategies`, `codesign.geometry` (`SEARCH_SPREAD`), `codesign.task`.
MOVED = {
    "codesign.aerodynamics": "codesign.aero.aerodynamics",
    "codesign.backend": "codesign.aero.backend",
    "codesign.compiled": "codesign.inner.compiled",
    "codesign.constraints": "codesign.aero.constraints",
    "codesign.dask_executor": "codesign.bench.dask_executor",
    "codesign.executor": "codesign.bench.executor",
    "codesign.figures": "codesign.report.figures",
    "codesign.glider": "codesign.inner.glider",
    "codesign.interrupt": "codesign.inner.interrupt",
    "codesign.joint_nlp": "codesign.inner.joint_nlp",
    "codesign.journal": "codesign.bench.journal",
    "codesign.mesh": "codesign.inner.mesh",
    "codesign.model_ocp": "codesign.inner.model_ocp",
    "codesign.neuralfoil_jax": "codesign.aero.neuralfoil_jax",
    "codesign.ocp": "codesign.inner.ocp",
    "codesign.refinement": "codesign.inner.refinement",
    "codesign.rescore": "codesign.bench.rescore",
    "codesign.resolution": "codesign.bench.resolution",
    "codesign.rundata": "codesign.report.rundata",
    "codesign.runner": "codesign.bench.runner",
    "codesign.scoring": "codesign.bench.scoring",
    "codesign.sensitivity": "codesign.inner.sensitivity",
    "codesign.store": "codesign.bench.store",
    "codesign.surrogate": "codesign.aero.surrogate",
    "codesign.validation": "codesign.bench.validation",
    "codesign.verify": "codesign.inner.verify",
}


def _moved_message(old: str) -> str:
    return f"{old} moved to {MOVED[old]} (issue #39: the layout by layers, README 'Layout'): import {MOVED[old]}"


class _MovedFinder:
    """Refuses `import codesign.<old>` / `from codesign import <old>` for a moved module."""

    @staticmethod
    def find_spec(name: str, path: object = None, target: object = None) -> None:
        if name in MOVED:
            raise ImportError(_moved_message(name), name=name)
        return None


sys.meta_path.insert(0, _MovedFinder())


def moved_names(package: str, names: tuple[str, ...], module: str):
    """The `__getattr__` of a package that replaced a module of the same path (issue #39:
    `codesign.bench`, `codesign.report`): the old module's `names` are refused, naming `module`."""
    moved = frozenset(names)

    def __getattr__(name: str) -> object:
        if name in moved:
            raise AttributeError(f"{package}.{name} moved to {module}.{name} (issue #39: the layout by layers)")
        raise AttributeError(f"module {package!r} has no attribute {name!r}")
    return __getattr__


def __getattr__(name: str) -> object:
    if f"codesign.{name}" in MOVED:
        raise AttributeError(_moved_message(f"codesign.{name}"))
    raise AttributeError(f"module 'codesign' has no attribute {name!r}")
