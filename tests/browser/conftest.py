"""Browser tests: Debian's Chromium driven by Playwright against station-hmi and the sim station.

Chromium is `/usr/bin/chromium` (installed by `.ci/run`; Playwright's own browser is never
downloaded); without it every test here is skipped, saying so. Every wait is derived from
`TIMEOUT_S`, scaled by `HMI_TEST_TIMEOUT_SCALE` on a slow machine.
"""

from __future__ import annotations

import os
import signal
import statistics
import subprocess
import sys
import time
import urllib.request
from collections.abc import Iterator
from pathlib import Path

import pytest

from station.tools.launch import ROOT, Stack, free_port

CHROMIUM = Path("/usr/bin/chromium")
CHROMIUM_ARGS = [
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
    "--disable-quic",
]
VIEWPORT = {"width": 1280, "height": 800}
TIMEOUT_S = 120.0 * float(os.environ.get("HMI_TEST_TIMEOUT_SCALE", "1"))
SHOTS = os.environ.get("HMI_SCREENSHOTS")  # a directory: the tests save docs/img/hmi_*.png there
USERS = {"olga": ("operator", "operator-pass-1"), "erik": ("engineer", "engineer-pass-1")}


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    if CHROMIUM.exists():
        return
    skip = pytest.mark.skip(reason=f"{CHROMIUM} is absent (apt-get install chromium; .ci/run does)")
    for item in items:
        if "tests/browser" in str(item.path):
            item.add_marker(skip)


class Hmi:
    """A station-hmi process on a free port of 127.0.0.1, with the USERS added."""

    def __init__(self, work: Path, stack: Stack) -> None:
        self.state_dir = work / "hmi"
        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self.log = work / "hmi.log"
        env = dict(os.environ, PYTHONPATH=str(ROOT))
        for name, (role, password) in USERS.items():
            subprocess.run(
                [sys.executable, "-m", "station.hmi.main", "add-user", name, "--role", role,
                 "--state-dir", str(self.state_dir)],
                input=password + "\n", text=True, check=True, env=env, capture_output=True,
            )  # fmt: skip
        with open(self.log, "w") as log:
            self.proc = subprocess.Popen(
                [sys.executable, "-m", "station.hmi.main", "--port", str(self.port),
                 "--state-dir", str(self.state_dir), "--connect", stack.endpoint,
                 "--station", "sim1"],
                env=env, stdout=log, stderr=subprocess.STDOUT,
            )  # fmt: skip
        deadline = time.monotonic() + TIMEOUT_S
        while True:
            try:
                with urllib.request.urlopen(self.url + "/login", timeout=2) as r:
                    if r.status == 200:
                        return
            except OSError:
                pass
            if self.proc.poll() is not None or time.monotonic() > deadline:
                self.stop()
                raise RuntimeError(f"station-hmi did not start: {self.log.read_text()}")
            time.sleep(0.1)

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(15)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5)


@pytest.fixture(scope="module")
def station(request, tmp_path_factory) -> Iterator[tuple[Stack, Hmi]]:
    """Router + station-sim (its operator acts but does not ack) + stationd + station-hmi.

    The sim PLC presents the test module's `BODIES` bodies (default 20), at its `TIME_SCALE`
    (real seconds per device second; default 0.005)."""
    work = tmp_path_factory.mktemp("hmi")
    bodies = getattr(request.module, "BODIES", 20) + 5
    scale = getattr(request.module, "TIME_SCALE", 0.005)
    # the HMI's buttons and pages, not accuracy: the per-unit sensor term is switched off
    # (every sensor its nominal file), so r1's method 1 needs no sensor calibration first
    stack = Stack(work, time_scale=scale, bodies=bodies, sim_args=("--no-ack",), sensor_units=False)
    stack.start()
    hmi = None
    try:
        hmi = Hmi(work, stack)
        yield stack, hmi
    finally:
        if hmi is not None:
            hmi.stop()
        stack.stop()


@pytest.fixture(scope="module")
def browser(tmp_path_factory):
    """A headless Chromium context (fresh profile) at 1280×800."""
    from playwright.sync_api import expect, sync_playwright

    expect.set_options(timeout=TIMEOUT_S * 1000)
    with sync_playwright() as pw:
        context = pw.chromium.launch_persistent_context(
            str(tmp_path_factory.mktemp("chromium-profile")),
            executable_path=str(CHROMIUM),
            headless=True,
            args=CHROMIUM_ARGS,
            viewport=VIEWPORT,
        )
        context.set_default_timeout(TIMEOUT_S * 1000)
        yield context
        context.close()


def login(browser, hmi: Hmi, name: str):
    """A new page logged in as `name` and showing the station (the first picture arrived)."""
    from playwright.sync_api import expect

    browser.clear_cookies()
    page = browser.new_page()
    page.goto(hmi.url + "/")
    assert page.url.endswith("/login")
    page.fill("#login-user", name)
    page.fill("#login-password", USERS[name][1])
    page.click("#login-submit")
    expect(page.locator("body")).to_have_attribute("data-ready", "1")
    return page


def shot(page, name: str) -> None:
    """Save the page as SHOTS/hmi_<name>.png when HMI_SCREENSHOTS is set."""
    if SHOTS:
        Path(SHOTS).mkdir(parents=True, exist_ok=True)
        page.screenshot(path=str(Path(SHOTS) / f"hmi_{name}.png"))


def post_from_page(page, name: str, payload: dict, csrf: bool = True) -> tuple[int, dict]:
    """POST /api/cmd/<name> from the page's own origin, as a crafted request would."""
    return page.evaluate(
        """async ([name, payload, csrf]) => {
            const s = await (await fetch('/api/session')).json();
            const headers = {'content-type': 'application/json'};
            if (csrf) headers['x-csrf-token'] = s.csrf;
            const r = await fetch('/api/cmd/' + name,
                {method: 'POST', headers, body: JSON.stringify(payload)});
            return [r.status, await r.json()];
        }""",
        [name, payload, csrf],
    )


def _epoch_ms(iso: str) -> float:
    from datetime import datetime

    return datetime.fromisoformat(iso.replace("Z", "+00:00")).timestamp() * 1000.0


def state_delays_ms(page) -> tuple[list[float], list[float]]:
    """Per `state` publication seen by the page: (publication `t` -> page's Date.now, the part
    of it from the publication to station-hmi's receipt `t_hmi`), in ms."""
    log = page.evaluate("window.hmiStateLog")
    total = [e["t_page"] - _epoch_ms(e["t_pub"]) for e in log]
    to_hmi = [_epoch_ms(e["t_hmi"]) - _epoch_ms(e["t_pub"]) for e in log]
    return total, to_hmi


LATENCY_GOAL_MS = 100.0
OVERLOADED_PER_CORE = 1.5  # 1-minute load average per core above which the goal is not asserted


def check_latency_goal(delays_ms: list[float]) -> None:
    """Median state delay within LATENCY_GOAL_MS, unless the machine is overloaded (then a
    10x bound, and the reason is printed): on a shared 2-core machine at a load of 10 and
    more, the browser's processes are scheduled late, whatever the HMI does."""
    median = statistics.median(delays_ms)
    load = os.getloadavg()[0] / (os.cpu_count() or 1)
    if load <= OVERLOADED_PER_CORE:
        assert median <= LATENCY_GOAL_MS, delays_ms
    else:
        print(f"load {load:.1f} per core: {LATENCY_GOAL_MS:g} ms goal not asserted")
        assert median <= 10 * LATENCY_GOAL_MS, delays_ms


def feature_counts(result: dict) -> dict[str, int]:
    counts = {"OK": 0, "NOK": 0, "NOT_MEASURED": 0}
    for f in result["features"]:
        counts[f["status"]] += 1
    return counts
