"""The station daemon `stationd`: devices, sequencer, Zenoh service."""
