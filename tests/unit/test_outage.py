"""Riding out a lost link (`station.outage`) and the bounded PLC release wait."""

from __future__ import annotations

import asyncio
import time

import pytest

from drivers.errors import DeviceReportedError, DeviceTimeout, Disconnected
from station.config import CycleSection
from station.daemon.cycle import finish_body
from station.outage import Outage, through_outage


class Link:
    """A device whose link the test drops and restores."""

    def __init__(self, name: str) -> None:
        self.name = name
        self._up = asyncio.Event()
        self._up.set()

    @property
    def connected(self) -> bool:
        return self._up.is_set()

    def drop(self) -> None:
        self._up.clear()

    def restore(self) -> None:
        self._up.set()

    async def wait_connected(self, timeout_s: float) -> None:
        try:
            async with asyncio.timeout(timeout_s):
                await self._up.wait()
        except TimeoutError:
            raise DeviceTimeout(self.name, f"not connected within {timeout_s} s") from None


def test_a_link_back_within_the_window_costs_the_outage_only() -> None:
    async def main() -> tuple[list[str], float]:
        link = Link("motion_r1")
        outage = Outage([link], window_s=30.0)
        link.drop()
        loop = asyncio.get_running_loop()
        loop.call_later(0.2, link.restore)
        t0 = time.monotonic()
        gone = await outage.ride_out()
        return gone, time.monotonic() - t0

    gone, waited = asyncio.run(main())
    assert gone == []
    assert 0.15 < waited < 10.0


def test_the_window_counts_from_when_the_outage_was_first_met() -> None:
    async def main() -> tuple[list[str], list[str], float]:
        link = Link("camera_r1")
        outage = Outage([link], window_s=0.2)
        link.drop()
        first = await outage.ride_out()
        t0 = time.monotonic()
        second = await outage.ride_out()  # the window is spent: no second wait
        return first, second, time.monotonic() - t0

    first, second, waited = asyncio.run(main())
    assert first == second == ["camera_r1"]
    assert waited < 0.1


def test_a_step_is_run_again_after_the_link_came_back() -> None:
    async def main() -> tuple[str, int]:
        link = Link("line_plc")
        calls = 0

        async def step() -> str:
            nonlocal calls
            calls += 1
            if calls == 1:
                link.drop()
                asyncio.get_running_loop().call_later(0.1, link.restore)
                raise Disconnected("line_plc", "result: connection lost")
            return "written"

        return await through_outage(Outage([link], 30.0), "result", step), calls

    assert asyncio.run(main()) == ("written", 2)


def test_a_link_not_back_names_the_step_and_the_window() -> None:
    async def main() -> None:
        link = Link("line_plc")

        async def step() -> None:
            link.drop()
            raise Disconnected("line_plc", "connection lost")

        await through_outage(Outage([link], 0.1), "result for body 4", step)

    with pytest.raises(Disconnected, match=r"result for body 4: link not back within 0.1 s"):
        asyncio.run(main())


def test_a_fault_with_the_link_up_is_not_retried() -> None:
    async def main() -> int:
        link, calls = Link("line_plc"), 0

        async def step() -> None:
            nonlocal calls
            calls += 1
            raise DeviceReportedError("line_plc", "20", "station heartbeat lost")

        with pytest.raises(DeviceReportedError):
            await through_outage(Outage([link], 30.0), "wait", step)
        return calls

    assert asyncio.run(main()) == 1


class StuckPlc(Link):
    """A PLC that takes the result but never releases the body."""

    def __init__(self) -> None:
        super().__init__("line_plc")
        self.reported: list[tuple[int, bool]] = []

    async def report_result(self, body_seq: int, ok: bool) -> None:
        self.reported.append((body_seq, ok))

    async def wait_released(self, body_seq: int, timeout_s: float) -> None:
        await asyncio.sleep(timeout_s)
        raise DeviceTimeout(self.name, f"no release of body {body_seq} within {timeout_s} s")


def test_a_release_that_does_not_come_is_a_timeout_naming_the_body() -> None:
    class Drivers:
        plc = StuckPlc()

    cfg = CycleSection(release_timeout_s=0.1, body_timeout_s=600.0)

    async def main() -> None:
        async with asyncio.timeout(30.0):  # body_timeout_s (600 s) would run into this
            await finish_body(Drivers(), 7, True, cfg)  # type: ignore[arg-type]

    with pytest.raises(DeviceTimeout, match=r"no release of body 7 within 0\.1 s"):
        asyncio.run(main())
    assert Drivers.plc.reported == [(7, True)]
