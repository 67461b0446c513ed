"""Slow browser tests: a method-1 calibration acknowledged by clicking (each prompt's picture
shown), a device fault in the health panel, and the screenshots of docs/img/hmi_*.png (with
HMI_SCREENSHOTS=DIR)."""

from __future__ import annotations

import json
import time

import pytest

from station.hmi.pictures import OUT as PICTURES
from tests.browser.conftest import SHOTS, TIMEOUT_S, feature_counts, login, shot

pytestmark = [pytest.mark.browser, pytest.mark.slow]


def test_engineer_calibrates_r1_acknowledging_every_prompt_then_measures(station, browser):
    from playwright.sync_api import expect

    stack, hmi = station
    if SHOTS:
        browser.clear_cookies()
        login_page = browser.new_page()
        login_page.goto(hmi.url + "/login")
        login_page.fill("#login-user", "erik")
        shot(login_page, "login")
        login_page.close()
    page = login(browser, hmi, "erik")
    expect(page.locator("#state")).to_have_text("idle")
    before = stack.query("status")["calibrations"]["r1"]
    prompts: list[dict] = []  # every prompt published, as a subscriber sees it
    sub = stack.session.declare_subscriber(
        stack.keys.prompt, lambda s: prompts.append(json.loads(s.payload.to_string()))
    )
    page.select_option("#cal-method", "posture")
    page.check("#cal-robot-r1")
    page.click("#btn-calibrate")
    expect(page.locator("#cmd-message")).to_contain_text("calibrate accepted")
    run_id = json.loads(page.locator("#cmd-message").text_content().split("accepted ", 1)[1])[
        "run_id"
    ]
    expect(page.locator("#btn-measure")).to_be_disabled()

    acked: list[int] = []
    shown: dict[int, str | None] = {}  # seq -> the picture the page showed
    deadline = time.monotonic() + 4 * TIMEOUT_S
    ack = page.locator("#btn-ack")
    # Wait on the page itself: either the run is over, or a prompt not yet acked can be acked.
    next_step = (
        "(acked) => { const s = document.querySelector('#state').textContent;"
        " const b = document.querySelector('#btn-ack');"
        " const seq = Number(document.querySelector('#prompt-seq').textContent);"
        " const ackable = b.offsetParent !== null && !b.disabled && !acked.includes(seq);"
        " return s === 'idle' || ackable; }"
    )
    while time.monotonic() < deadline:
        remaining_ms = max(1.0, (deadline - time.monotonic()) * 1000.0)
        page.wait_for_function(next_step, arg=acked, timeout=remaining_ms)
        if page.locator("#state").text_content() == "idle":
            break
        seq = int(page.locator("#prompt-seq").text_content())
        page.wait_for_function(
            "() => { const i = document.querySelector('#prompt-picture');"
            " return i.complete && i.naturalWidth > 0 && !i.hidden; }"
        )
        shown[seq] = page.locator("#prompt-picture").get_attribute("data-picture")
        if not acked:
            shot(page, "calibration_prompt")
        ack.click()
        expect(page.locator("#cmd-message")).to_contain_text(f'"acked":{seq}}}')
        acked.append(seq)
    else:
        pytest.fail(f"calibration not finished; acked {acked}")
    status = stack.wait_state("idle", TIMEOUT_S)
    sub.undeclare()
    assert "nothing stored" not in status["reason"], status
    assert status["calibrations"]["r1"] is not None, status
    # the sim operator runs with --no-ack: the calibration completed on the page's clicks alone
    after = status["calibrations"]["r1"]
    assert after["method"] == "posture"
    assert after != before
    expect(page.locator('#calibrations tr[data-robot="r1"] td').nth(1)).to_have_text(
        str(after["id"])
    )
    # the calibration run ends with the reference drift check of r1's plate: the drift column
    drift = status["drift"]["r1"]
    assert drift is not None, status["drift"]
    assert drift["kind"] == "reference", drift
    expect(page.locator('#calibrations td[data-drift="r1"]')).to_have_text("ref")
    # no sensor calibration in this stack (sensor units off): r1 measures with the nominal file
    assert status["sensor_calibrations"]["r1"] is None, status["sensor_calibrations"]
    expect(page.locator('#calibrations td[data-sensor="r1"]')).to_have_text("nominal")
    assert acked, "no prompt expected an acknowledgement"
    assert acked == sorted(set(acked))
    # every prompt (acknowledged or answered by the arm) names a picture this HMI ships
    published = {p["seq"]: p["picture"] for p in prompts if p["run_id"] == run_id}
    assert shown == {seq: published[seq] for seq in acked}, shown
    missing = {p["picture"] for p in prompts if not (PICTURES / f"{p['picture']}.svg").is_file()}
    assert not missing, missing
    print(f"calibration {run_id}: {len(acked)} prompts acknowledged by clicking")

    # a refused engineer command, shown as the daemon words it
    page.click("#activate-form summary")
    page.select_option("#act-robot", "r1")
    page.fill("#act-id", "999")
    page.fill("#act-reason", "browser test")
    page.click("#btn-activate")
    expect(page.locator("#cmd-error")).to_be_visible()
    direct = stack.query("activate", {"robot": "r1", "calibration_id": 999, "reason": "x"})
    assert direct["ok"] is False
    expect(page.locator("#cmd-error")).to_have_text(direct["error"])

    page.click("#btn-measure")
    expect(page.locator("#cmd-message")).to_contain_text("measure accepted")
    cycle = json.loads(page.locator("#cmd-message").text_content().split("accepted ", 1)[1])[
        "cycle"
    ]
    expect(page.locator("#result-title")).to_contain_text(f"cycle {cycle} ")
    (result,) = [r for _, r in stack.history("results") if r["cycle"] == cycle]
    counts = feature_counts(result)
    assert counts["OK"] + counts["NOK"] > 0, counts  # r1's features measured with its calibration
    assert page.locator("#count-ok").text_content() == str(counts["OK"])
    assert page.locator("#count-nok").text_content() == str(counts["NOK"])
    assert page.locator("#count-nm").text_content() == str(counts["NOT_MEASURED"])
    expect(page.locator("#state")).to_have_text("idle")
    shot(page, "results")


def test_a_device_fault_appears_in_the_health_panel(station, browser):
    from playwright.sync_api import expect

    stack, hmi = station
    page = login(browser, hmi, "olga")
    assert stack.query("status")["calibrations"]["r1"], "r1 must be calibrated (test above)"
    row = page.locator('#devices tr[data-device="camera_r1"]')
    expect(row).to_have_count(1)
    errors_before = int(row.locator("td").nth(2).text_content())  # the calibration may have some
    (reply,) = stack.session.get(
        "sim/sim1/control",
        payload=json.dumps({"device": "camera.r1", "fault": "fail", "on": True}),
        timeout=5.0,
    )
    assert json.loads(reply.ok.payload.to_string())["ok"]
    try:
        page.click("#btn-measure")  # the camera is used (and fails) only in a cycle
        page.wait_for_function(
            """n => Number(document.querySelector(
                '#devices tr[data-device="camera_r1"] td:nth-child(3)').textContent) > n""",
            arg=errors_before,
        )
        expect(row).to_have_class("warn")
        expect(page.locator("#state")).to_have_text("idle")
        health = stack.query("status")["devices"]["camera_r1"]
        assert "CAMERA_FAULT" in health["last_error"], health  # the injected fault's error
        error_row = page.locator('#devices tr[data-device-error="camera_r1"] td.note')
        expect(error_row).to_have_text(health["last_error"])
        shot(page, "device_fault")
    finally:
        stack.session.get(
            "sim/sim1/control",
            payload=json.dumps({"device": "camera.r1", "fault": "fail", "on": False}),
            timeout=5.0,
        )
