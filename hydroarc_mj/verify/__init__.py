"""The plant and the loop checked against independent computations: the scipy ODE peer, the EXUDYN
peer, the step-convergence and cross-check tables, the regression runs and the benchmark."""
