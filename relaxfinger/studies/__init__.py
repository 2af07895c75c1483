"""Studies built on the solver: comparisons of methods, parameter sweeps, one posture explained, the sEMG comparison."""
