"""Global calibration: building blocks, method 1 (per posture), method 2 (kinematic model)."""
