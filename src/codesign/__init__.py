"""codesign-bench: co-design of a glider's airfoil and its trajectories.

Importing the package switches JAX to float64: every numerical comparison in this
project (NeuralFoil port to 1e-10, implicit gradients against finite differences)
needs double precision.
"""

import jax

jax.config.update("jax_enable_x64", True)

__version__ = "0.1.0"
