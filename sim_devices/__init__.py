"""The simulated world (ground truth) and simulated devices serving the real wire protocols."""
