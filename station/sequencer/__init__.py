"""The station's sequencer: state machine, measurement cycle, calibration runs."""
