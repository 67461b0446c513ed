"""bench.common.report: the printed table and the --json file, unmeasured figures included."""

import json

from bench.common import NOT_MEASURED, dump, report


def test_report_writes_none_as_null_and_prints_it_as_not_measured(tmp_path, capsys):
    path = tmp_path / "out" / "r.json"
    report("t", {"a_mm": 0.125, "b_mm": None}, path, {"settings": {"n": 3}})
    out = capsys.readouterr().out
    assert "0.125" in out
    assert f"b_mm  {NOT_MEASURED}" in out
    payload = json.loads(path.read_text())
    assert payload["figures"] == {"a_mm": 0.125, "b_mm": None}
    assert payload["settings"] == {"n": 3}
    assert {"machine", "date"} <= set(payload)


def test_dump_prints_the_figures_and_writes_the_whole_run(tmp_path, capsys):
    out = {"figures": {"cycles": 3, "fds_min_max": [52, 52]}, "samples": [{"cycle": 0}]}
    dump(out, tmp_path / "run.json")
    lines = capsys.readouterr().out.splitlines()
    assert lines[:2] == ["cycles       3", "fds_min_max  [52, 52]"]
    assert json.loads((tmp_path / "run.json").read_text()) == out
