"""stationctl's status text: per-robot calibration lines."""

from station.cli.render import status_text


def test_status_lists_each_robots_calibrations_padded_and_none_named() -> None:
    text = status_text(
        {
            "state": "idle",
            "calibrations": {"r10": {"id": "c1", "method": "2c"}, "r1": None},
            "sensor_calibrations": {"r1": None},
        },
        "st1",
    )
    lines = text.splitlines()
    start = lines.index("active calibrations:")
    assert lines[start + 1 : start + 3] == ["  r1   none", "  r10  id=c1 method=2c"]
    sensors = lines.index("active sensor calibrations:")
    assert lines[sensors + 1] == "  r1  none (nominal sensor file)"
