"""Checking bus samples (pure): what is stored, and the reason for what is quarantined."""

from __future__ import annotations

import json
import re

import pytest

from station.api.keys import StationKeys
from station.plant.records import BadInput, parse, parse_calibration, parse_result

K = StationKeys("sim1")

FEATURE = {
    "id": 7,
    "name": "F007",
    "kind": "hole",
    "robot": "r2",
    "posture": 1,
    "status": "OK",
    "reason": None,
    "measured_w_mm": [1.0, 2.0, 3.0],
    "nominal_w_mm": [1, 2, 3],
    "deviation_w_mm": [0.1, 0.0, -0.1],
    "deviation_normal_mm": 0.05,
    "diameter_mm": 8.01,
    "tolerance_mm": 0.5,
    "normal_tolerance_mm": 0.7,
    "calibration": {"method": "posture", "id": 3},
    "quality": {"anything": "kept"},
}
RESULT = {
    "schema": 1,
    "result_id": "sim1-000012-WSM1",
    "station": "sim1",
    "cycle": 12,
    "body_id": "WSM1",
    "body_seq": 12,
    "started": "2026-12-13T04:00:00.000Z",
    "finished": "2026-12-13T04:00:41.000Z",
    "verdict": "OK",
    "features": [FEATURE],
    "extra_field_of_a_newer_station": True,
}


def raw(d) -> bytes:
    return json.dumps(d).encode()


def test_a_live_result_and_its_history_reply_parse_alike():
    live = parse_result(K.results("WSM1"), raw(RESULT))
    hist = parse(K.history("results", "WSM1/sim1-000012-WSM1"), raw(RESULT))
    assert live.result == hist.result
    assert live.result.features[0].calibration.id == 3
    assert json.loads(live.text)["extra_field_of_a_newer_station"] is True  # stored as it came


@pytest.mark.parametrize(
    ("key", "payload", "reason"),
    [
        (K.results("WSM1"), b"{nope", "payload is not JSON"),
        (K.results("WSM1"), b"\xff\xfe", "payload is not JSON"),
        (K.results("WSM1"), b"[1]", "must be a JSON object, got list"),
        (K.results("WSM1"), raw({**RESULT, "schema": 2}), "got 2"),
        (K.results("WSM1"), raw({**RESULT, "schema": True}), "got True"),
        (
            K.results("WSM1"),
            raw({k: v for k, v in RESULT.items() if k != "schema"}),
            "payload.schema: missing",
        ),
        (
            K.results("WSM1"),
            raw({k: v for k, v in RESULT.items() if k != "result_id"}),
            "payload.result_id: Field required",
        ),
        (K.results("WSM1"), raw({**RESULT, "verdict": "MAYBE"}), "payload.verdict"),
        (K.results("WSM1"), raw({**RESULT, "cycle": "12"}), "payload.cycle"),
        (
            K.results("WSM1"),
            raw({**RESULT, "finished": "yesterday"}),
            "not an ISO 8601 time",
        ),
        (
            K.results("WSM1"),
            raw({**RESULT, "features": [{**FEATURE, "nominal_w_mm": [1, 2]}]}),
            "payload.features.0.nominal_w_mm",
        ),
        (
            K.results("WSM1"),
            raw({**RESULT, "features": [FEATURE, FEATURE]}),
            "a feature id appears twice",
        ),
        (
            "station/sim2/results/WSM1",
            raw(RESULT),
            "payload.station is 'sim1', the key says 'sim2'",
        ),
        (K.results("OTHER"), raw(RESULT), "the key says 'OTHER'"),
        (
            K.history("results", "WSM1/sim1-000013-WSM1"),
            raw(RESULT),
            "payload.result_id is 'sim1-000012-WSM1', the key says 'sim1-000013-WSM1'",
        ),
        (K.prefix + "/results", raw(RESULT), "not a result key"),
        (K.state, raw(RESULT), "neither a result nor a calibration"),
    ],
)
def test_bad_results_name_key_and_field(key, payload, reason):
    with pytest.raises(BadInput) as info:
        parse(key, payload)
    assert reason in str(info.value)
    assert str(info.value).startswith(key)


def test_calibrations_live_and_from_history():
    summary = {"id": 3, "method": "posture", "robots": ["r1"], "created_utc": "2026-12-13T04:00Z"}
    live = parse_calibration(
        K.calibration("r1"), raw({"schema": 1, "robot": "r1", "calibration": summary})
    )
    hist = parse_calibration(
        K.history("calibration", "r1/3"),
        raw({"schema": 1, **summary, "robot": "r1", "data": {"H": []}}),
    )
    for rec in (live, hist):
        assert (rec.station, rec.robot, rec.summary.id, rec.summary.method) == (
            "sim1",
            "r1",
            3,
            "posture",
        )
    with pytest.raises(BadInput, match=re.escape("payload.id is 3, the key says '4'")):
        parse_calibration(
            K.history("calibration", "r1/4"),
            raw({"schema": 1, **summary, "robot": "r1"}),
        )
    with pytest.raises(BadInput, match=re.escape("payload.robot is 'r1', the key says 'r2'")):
        parse_calibration(
            K.calibration("r2"), raw({"schema": 1, "robot": "r1", "calibration": summary})
        )


def test_the_json_fast_path_reads_what_the_python_path_reads():
    """A result is checked from its bytes; the fields it yields are those of json.loads and the
    model's Python validation, and a payload that fails there is refused all the same."""
    from station.plant.records import ResultIn

    payload = raw({**RESULT, "features": [FEATURE, {**FEATURE, "id": 8, "posture": None}]})
    fast = parse_result(K.results("WSM1"), payload).result
    slow = ResultIn.model_validate(json.loads(payload))
    assert fast.model_dump(exclude={"schema_"}) == slow.model_dump()
    with pytest.raises(BadInput, match=re.escape("payload.features.0.status")):
        parse_result(K.results("WSM1"), raw({**RESULT, "features": [{**FEATURE, "status": 1}]}))
