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

__version__ = "0.1.0"

#: the entry-point group strategy plug-ins register under (`codesign.strategies`)
STRATEGY_ENTRY_POINTS = "codesign.strategies"
