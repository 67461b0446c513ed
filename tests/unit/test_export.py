"""Export formatters: golden JSON, CSV and DFQ text for a small pair of results."""

from __future__ import annotations

import copy
import json

import pytest

from station.export import (
    CSV_COLUMNS,
    ExportError,
    characteristics,
    to_csv,
    to_dfq,
    to_json,
)
from station.export.dfq import dfq_time


def _feature(fid, kind, status, measured, nominal, dev, dn, reason=None):
    return {
        "id": fid,
        "name": f"F{fid:03d}",
        "kind": kind,
        "robot": "r2",
        "posture": fid,
        "status": status,
        "reason": reason,
        "measured_w_mm": measured,
        "nominal_w_mm": nominal,
        "deviation_w_mm": dev,
        "deviation_normal_mm": dn,
        "diameter_mm": 8.0 if kind == "hole" else None,
        "tolerance_mm": 0.5,
        "normal_tolerance_mm": 0.4,
        "calibration": {"method": "posture", "id": 3},
        "quality": {"points": 120},
    }


def _result(cycle, body, finished, features):
    return {
        "schema": 1,
        "result_id": f"sim1-{cycle:06d}-{body}",
        "station": "sim1",
        "cycle": cycle,
        "body_id": body,
        "started": "2026-12-13T04:00:00.000Z",
        "finished": finished,
        "verdict": "NOK",
        "features": features,
    }


NEWER = _result(
    13,
    "WSM2",
    "2026-12-13T04:05:10.250Z",
    [
        _feature(7, "hole", "NOK", [10.6, 20.0, 30.1], [10.0, 20.0, 30.0], [0.6, 0.0, 0.1], 0.55),
        _feature(8, "surface", "NOT_MEASURED", None, [1.0, 2.0, 3.0], None, None, "beam broken"),
    ],
)
OLDER = _result(
    12,
    "WSM1",
    "2026-12-13T04:00:41.000Z",
    [
        _feature(7, "hole", "OK", [10.1, 19.9, 30.0], [10.0, 20.0, 30.0], [0.1, -0.1, 0.0], 0.0),
        _feature(8, "surface", "OK", [1.0, 2.0, 3.2], [1.0, 2.0, 3.0], [0.0, 0.0, 0.2], 0.2),
    ],
)

DFQ_GOLDEN = (
    "K0100 5\r\n"
    "K1001 BIW-1\r\n"
    "K1002 sim body\r\n"
    "K2001/1 F007.X\r\nK2002/1 F007 hole deviation X (W)\r\nK2101/1 0.0000\r\n"
    "K2110/1 -0.5000\r\nK2111/1 0.5000\r\nK2142/1 mm\r\n"
    "K2001/2 F007.Y\r\nK2002/2 F007 hole deviation Y (W)\r\nK2101/2 0.0000\r\n"
    "K2110/2 -0.5000\r\nK2111/2 0.5000\r\nK2142/2 mm\r\n"
    "K2001/3 F007.Z\r\nK2002/3 F007 hole deviation Z (W)\r\nK2101/3 0.0000\r\n"
    "K2110/3 -0.5000\r\nK2111/3 0.5000\r\nK2142/3 mm\r\n"
    "K2001/4 F007.N\r\nK2002/4 F007 hole deviation along normal\r\nK2101/4 0.0000\r\n"
    "K2110/4 -0.4000\r\nK2111/4 0.4000\r\nK2142/4 mm\r\n"
    "K2001/5 F008.N\r\nK2002/5 F008 surface deviation along normal\r\nK2101/5 0.0000\r\n"
    "K2110/5 -0.4000\r\nK2111/5 0.4000\r\nK2142/5 mm\r\n"
    # older result first
    "K0001/1 0.1000\r\nK0002/1 0\r\nK0004/1 13.12.2026/04:00:41\r\nK0014/1 WSM1\r\n"
    "K0001/2 -0.1000\r\nK0002/2 0\r\nK0004/2 13.12.2026/04:00:41\r\nK0014/2 WSM1\r\n"
    "K0001/3 0.0000\r\nK0002/3 0\r\nK0004/3 13.12.2026/04:00:41\r\nK0014/3 WSM1\r\n"
    "K0001/4 0.0000\r\nK0002/4 0\r\nK0004/4 13.12.2026/04:00:41\r\nK0014/4 WSM1\r\n"
    "K0001/5 0.2000\r\nK0002/5 0\r\nK0004/5 13.12.2026/04:00:41\r\nK0014/5 WSM1\r\n"
    "K0001/1 0.6000\r\nK0002/1 0\r\nK0004/1 13.12.2026/04:05:10\r\nK0014/1 WSM2\r\n"
    "K0001/2 0.0000\r\nK0002/2 0\r\nK0004/2 13.12.2026/04:05:10\r\nK0014/2 WSM2\r\n"
    "K0001/3 0.1000\r\nK0002/3 0\r\nK0004/3 13.12.2026/04:05:10\r\nK0014/3 WSM2\r\n"
    "K0001/4 0.5500\r\nK0002/4 0\r\nK0004/4 13.12.2026/04:05:10\r\nK0014/4 WSM2\r\n"
    "K0002/5 255\r\nK0009/5 not measured: beam broken\r\n"
    "K0004/5 13.12.2026/04:05:10\r\nK0014/5 WSM2\r\n"
)

CSV_GOLDEN = (
    ",".join(CSV_COLUMNS) + "\r\n"
    "sim1-000012-WSM1,sim1,12,WSM1,2026-12-13T04:00:00.000Z,2026-12-13T04:00:41.000Z,NOK,"
    "7,F007,hole,r2,7,OK,,10.1,19.9,30.0,10.0,20.0,30.0,0.1,-0.1,0.0,0.0,8.0,0.5,0.4,posture,3,\r\n"
    "sim1-000012-WSM1,sim1,12,WSM1,2026-12-13T04:00:00.000Z,2026-12-13T04:00:41.000Z,NOK,"
    "8,F008,surface,r2,8,OK,,1.0,2.0,3.2,1.0,2.0,3.0,0.0,0.0,0.2,0.2,,0.5,0.4,posture,3,\r\n"
    "sim1-000013-WSM2,sim1,13,WSM2,2026-12-13T04:00:00.000Z,2026-12-13T04:05:10.250Z,NOK,"
    "7,F007,hole,r2,7,NOK,,10.6,20.0,30.1,10.0,20.0,30.0,0.6,0.0,0.1,0.55,8.0,0.5,0.4,posture,3,\r\n"
    "sim1-000013-WSM2,sim1,13,WSM2,2026-12-13T04:00:00.000Z,2026-12-13T04:05:10.250Z,NOK,"
    "8,F008,surface,r2,8,NOT_MEASURED,beam broken,,,,1.0,2.0,3.0,,,,,,0.5,0.4,posture,3,\r\n"
)


def test_dfq_golden():
    assert to_dfq([NEWER, OLDER], part_number="BIW-1", part_description="sim body") == DFQ_GOLDEN


def test_csv_golden():
    assert to_csv([NEWER, OLDER]) == CSV_GOLDEN


def test_u95_in_csv_and_dfq():
    r = copy.deepcopy(OLDER)
    r["features"][0]["U95_mm"] = 0.1234
    r["features"][1]["U95_mm"] = None
    rows = to_csv([r]).split("\r\n")
    assert CSV_COLUMNS[-1] == "U95_mm"
    assert rows[1].endswith(",posture,3,0.1234")
    assert rows[2].endswith(",posture,3,")
    dfq = to_dfq([r], part_number="BIW-1")
    for i in (1, 2, 3, 4):  # the hole's four characteristics carry it, the surface point not
        assert f"K0002/{i} 0\r\nK0009/{i} U95_mm=0.1234\r\n" in dfq
    assert "K0009/5" not in dfq


def test_json_is_oldest_first_and_unchanged():
    doc = json.loads(to_json([NEWER, OLDER]))
    assert doc == {"schema": 1, "results": [OLDER, NEWER]}


def test_characteristics_of_a_hole_and_a_surface_point():
    chars = characteristics(OLDER)
    assert [c.number for c in chars] == ["F007.X", "F007.Y", "F007.Z", "F007.N", "F008.N"]
    assert (chars[0].lower_mm, chars[0].upper_mm) == (-0.5, 0.5)
    assert (chars[3].lower_mm, chars[3].upper_mm) == (-0.4, 0.4)


def test_dfq_without_normal_tolerance_writes_no_limits():
    r = copy.deepcopy(OLDER)
    del r["features"][1]["normal_tolerance_mm"]
    text = to_dfq([r], part_number="BIW-1")
    assert "K2002/5 F008 surface deviation along normal\r\nK2101/5 0.0000\r\nK2142/5 mm\r\n" in text
    assert "K2110/5" not in text
    assert "K1002" not in text


def test_dfq_refuses_mixed_feature_sets():
    r = copy.deepcopy(NEWER)
    r["features"][0]["name"] = "F099"
    with pytest.raises(ExportError, match="one body type per DFQ file"):
        to_dfq([OLDER, r], part_number="BIW-1")


def test_dfq_refuses_a_measured_feature_without_value():
    r = copy.deepcopy(OLDER)
    r["features"][0]["deviation_normal_mm"] = None
    with pytest.raises(ExportError, match=r"features\[0\]\.deviation_normal_mm: null"):
        to_dfq([r], part_number="BIW-1")


def test_bad_fields_are_named():
    r = copy.deepcopy(OLDER)
    r["features"][0]["deviation_w_mm"] = [0.1, 0.2]
    with pytest.raises(ExportError, match=r"sim1-000012-WSM1\.features\[0\]\.deviation_w_mm"):
        to_csv([r])
    r = copy.deepcopy(OLDER)
    del r["finished"]
    with pytest.raises(ExportError, match="missing field 'finished'"):
        to_json([r])
    with pytest.raises(ExportError, match="no results"):
        to_dfq([], part_number="x")


def test_dfq_text_fields_stay_on_one_line():
    r = copy.deepcopy(NEWER)
    r["features"][1]["reason"] = "beam\r\nbroken"
    assert "K0009/5 not measured: beam broken\r\n" in to_dfq([r], part_number="A\nB")
    assert "K1001 A B\r\n" in to_dfq([r], part_number="A\nB")


def test_dfq_time_is_utc():
    assert dfq_time("2026-12-13T05:00:41+01:00", "t") == "13.12.2026/04:00:41"
    assert dfq_time("2026-12-13T04:00:41", "t") == "13.12.2026/04:00:41"
    with pytest.raises(ExportError, match="ISO 8601"):
        dfq_time("13.12.2026", "result x.finished")
