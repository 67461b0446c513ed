"""Slow: a page open while many bodies are measured keeps its JS heap and DOM flat, and the
state publications reach it quickly (HMI_SOAK_BODIES bodies, default 40; the sim at
HMI_SOAK_TIME_SCALE, default 0.005). Every HMI_SOAK_EVERY bodies (default 100) the footprint
so far is printed (run with -s to follow a long soak)."""

from __future__ import annotations

import os
import statistics
import time

import pytest

from tests.browser.conftest import TIMEOUT_S, check_latency_goal, login, state_delays_ms

BODIES = int(os.environ.get("HMI_SOAK_BODIES", "40"))
TIME_SCALE = float(os.environ.get("HMI_SOAK_TIME_SCALE", "0.005"))
EVERY = int(os.environ.get("HMI_SOAK_EVERY", "100"))
# pytest-timeout's 300 s default does not fit a long soak: 2 s per body on top of the start
pytestmark = [
    pytest.mark.browser,
    pytest.mark.slow,
    pytest.mark.timeout(TIMEOUT_S * 3 + 2 * BODIES * TIMEOUT_S / 120),
]
WARMUP = 5
HEAP_GROWTH_MAX = 2 * 1024 * 1024  # bytes, after garbage collection


def measure(stack, page, expect) -> None:
    reply = stack.query("measure", {})
    assert reply, reply
    assert reply["ok"], reply
    expect(page.locator("#result-title")).to_contain_text(f"cycle {reply['cycle']} ")
    stack.wait_state("idle", TIMEOUT_S)


def footprint(cdp) -> tuple[int, int, int]:
    """JS heap used after a full GC (bytes), DOM nodes, event listeners."""
    cdp.send("HeapProfiler.collectGarbage")
    heap = int(cdp.send("Runtime.getHeapUsage")["usedSize"])
    metrics = {m["name"]: m["value"] for m in cdp.send("Performance.getMetrics")["metrics"]}
    return heap, int(metrics["Nodes"]), int(metrics["JSEventListeners"])


def test_page_memory_stays_flat_over_many_bodies(station, browser):
    from playwright.sync_api import expect

    stack, hmi = station
    page = login(browser, hmi, "olga")
    cdp = browser.new_cdp_session(page)
    cdp.send("Performance.enable")
    for _ in range(WARMUP):
        measure(stack, page, expect)
    heap0, nodes0, listeners0 = footprint(cdp)
    start = time.monotonic()
    for n in range(WARMUP + 1, BODIES + 1):
        measure(stack, page, expect)
        if n % EVERY == 0:
            heap, nodes, listeners = footprint(cdp)
            print(
                f"soak body {n}: heap {heap / 1e6:.2f} MB, nodes {nodes}, listeners {listeners}, "
                f"{(time.monotonic() - start) / (n - WARMUP):.2f} s per body",
                flush=True,
            )
    heap1, nodes1, listeners1 = footprint(cdp)
    delays, to_hmi = state_delays_ms(page)
    q, q_hmi = statistics.quantiles(delays, n=20), statistics.quantiles(to_hmi, n=20)
    print(
        f"soak {BODIES} bodies: heap {heap0 / 1e6:.2f} -> {heap1 / 1e6:.2f} MB, nodes "
        f"{nodes0} -> {nodes1}, listeners {listeners0} -> {listeners1}; state -> page n="
        f"{len(delays)} median {statistics.median(delays):.1f} p95 {q[18]:.1f} "
        f"max {max(delays):.1f} ms; of which to station-hmi median "
        f"{statistics.median(to_hmi):.1f} p95 {q_hmi[18]:.1f} ms"
    )
    assert heap1 - heap0 < HEAP_GROWTH_MAX
    assert abs(nodes1 - nodes0) <= 50
    assert listeners1 <= listeners0 + 10
    check_latency_goal(delays)
