"""codesign-bench: co-design of a glider's airfoil and its trajectories.

Importing the package pins numerical libraries to one thread (see below) and switches JAX
to float64: every numerical comparison in this
project (NeuralFoil port to 1e-10, implicit gradients against finite differences)
needs double precision.
"""

import os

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
    (`codesign.compiled.cache_dir`'s parent, or $CODESIGN_CACHE_DIR/jax), so that every later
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
