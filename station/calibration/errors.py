"""Calibration failures: each names the step, the artefact and the figure against its limit."""


class CalibrationError(ValueError):
    """A calibration input or result that cannot be used; the message says why and where."""
