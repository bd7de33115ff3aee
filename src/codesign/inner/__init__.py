"""The inner problem: per design and initial state, the optimal flight, solved and audited.

Layer 2 of the house (ARCHITECTURE.md): solves trajectories and audits them; knows nothing of
strategies, clocks or files. The wing's model is an argument (a surrogate's coefficients W, or a
batched model from `codesign.aero`), so the OCPs know nothing of designs or NeuralFoil.

Modules:
    glider       the planar glider of Moore et al. 2014 (dynamics on any `Ops` backend)
    ocp          the OCP (Hermite-Simpson or Radau collocation) as one parametric NLP, IPOPT via CasADi
    compiled     CasADi functions compiled to C once and kept on disk
    model_ocp    the same OCP under a batched wing model (NeuralFoil itself, or a fit)
    joint_nlp    the simultaneous strategy's NLP: the design step and every trajectory at once
    sensitivity  implicit differentiation of an OCP solution (dPhi/dw from IPOPT's KKT point)
    mesh         the collocation mesh of a final solve and its refinement
    refinement   mesh refinement to tolerance (continue on finer meshes until every interval passes)
    verify       the verifier: a solution against physics and aerodynamics it shares no code with
    interrupt    Ctrl-C through solvers that swallow it

May import: `codesign.geometry`, `codesign.task`, `codesign.aero` and itself. Never the evaluator,
the strategies, the bench or the report. The verifier reads solutions and never computes a cost.
"""
