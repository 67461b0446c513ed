"""Station controller: domain, calibration, sequencer and daemon."""

__version__ = "0.1.0"
