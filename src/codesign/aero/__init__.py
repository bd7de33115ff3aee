"""The aerodynamics: a design psi's wing coefficients, and the design's upper-level constraints.

Layer 1 of the house (ARCHITECTURE.md). Two models, and the difference matters: the **task
surrogate** (a Chebyshev polynomial in alpha and log Re fitted to NeuralFoil over the flight
envelope, blended to a flat plate past stall: what every strategy searches with) and the
**reference model** (NeuralFoil itself with the same gate: what a final design is ranked by).

Modules:
    neuralfoil_jax   NeuralFoil 0.3.3 ported to JAX (CL, CD, CM, confidence), checked to 1e-10
    surrogate        the Chebyshev fit, its evaluation and the flat-plate blend
    flat_plate       the flat-plate section (the elevator; the wing past stall)
    aerodynamics     the design -> aerodynamics map for the task's models (task, screen, reference)
    constraints      g(psi) <= 0: confidence, L/D and thickness over the envelope
    backend          the elementary functions (`Ops`) NumPy, JAX and CasADi code share

May import: `codesign.geometry`, `codesign.task` (the problem statement) and itself. Never the
inner problem, the evaluator, the strategies, the bench or the report: physics and aerodynamics
know nothing of the solver, the runner or the command line.
"""
