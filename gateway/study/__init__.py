"""Studies with the crane model: scenarios, trajectories, the paper, optimize, figures."""
