"""A real FAULT through the page: a PLC fault code from the sim puts the idle station in FAULT
(a latched line fault, docs/RELIABILITY.md), the page shows the daemon's reason, an engineer
resets it from the page once the line has cleared it and the station measures again."""

from __future__ import annotations

import json
import re

import pytest

from drivers.plc.registers import FAULT_CLAMP_FAILURE, FAULT_TEXT
from tests.browser.conftest import TIMEOUT_S, login, shot

pytestmark = pytest.mark.browser
BODIES = 3


def plc_fault(stack, code: int) -> None:
    """Set the sim PLC's PLC_FAULT register (0 clears it)."""
    (reply,) = stack.session.get(
        "sim/sim1/control",
        payload=json.dumps({"device": "plc", "fault": "fault_code", "on": code}),
        timeout=5.0,
    )
    assert json.loads(reply.ok.payload.to_string())["ok"]


def reason_text(reason: str) -> re.Pattern[str]:
    """The page's reason line: the daemon's reason, then " · since <local time>"."""
    return re.compile("^" + re.escape(reason) + " · since ")


def test_engineer_resets_a_plc_fault_from_the_page(station, browser):
    from playwright.sync_api import expect

    stack, hmi = station
    operator = login(browser, hmi, "olga")  # watches only (the engineer's login replaces the
    # context's cookie; its open event stream stays olga's)
    page = login(browser, hmi, "erik")
    expect(page.locator("#state")).to_have_text("idle")
    expect(page.locator("#btn-reset")).to_be_disabled()  # reset is accepted in FAULT only
    plc_fault(stack, FAULT_CLAMP_FAILURE)
    try:
        status = stack.wait_state("fault", TIMEOUT_S)  # seen while idle, no cycle needed
        assert FAULT_TEXT[FAULT_CLAMP_FAILURE] in status["reason"], status
        for p in (page, operator):
            expect(p.locator("#state")).to_have_text("fault")
            expect(p.locator("#reason")).to_have_text(reason_text(status["reason"]))
        expect(operator.locator("#btn-reset")).to_have_count(0)
        expect(operator.locator("#btn-measure")).to_be_disabled()
        expect(page.locator("#btn-reset")).to_be_enabled()
        shot(page, "fault")
    finally:
        plc_fault(stack, 0)  # the line cleared its fault; the station stays in FAULT until reset
    expect(page.locator("#state")).to_have_text("fault")
    page.click("#btn-reset")
    expect(page.locator("#cmd-message")).to_contain_text("reset accepted")
    assert status["reason"] in page.locator("#cmd-message").text_content()  # what it cleared
    for p in (page, operator):
        expect(p.locator("#state")).to_have_text("idle")
        expect(p.locator("#reason")).to_have_text(reason_text(f"reset (was: {status['reason']})"))
    expect(page.locator("#btn-reset")).to_be_disabled()

    # back in production: the next body is measured
    page.click("#btn-measure")
    expect(page.locator("#cmd-message")).to_contain_text("measure accepted")
    cycle = json.loads(page.locator("#cmd-message").text_content().split("accepted ", 1)[1])[
        "cycle"
    ]
    expect(page.locator("#result-title")).to_contain_text(f"cycle {cycle} ")
    stack.wait_state("idle", TIMEOUT_S)
