"""A calibration that ends early asks for the sensors it took off to be mounted back, and
says what it left when that is not confirmed (`Procedure.rods`, `CalibrationRun`)."""

from __future__ import annotations

import asyncio
from typing import Any

import pytest

from station.calibration.errors import CalibrationError
from station.calibration.procedure import Procedure, Prompt
from station.daemon.runs import CalibrationRun
from station.daemon.sequencer import RunFailed

TIMEOUT_S = 30.0


class Hands:
    """An operator that acknowledges every prompt."""

    def __init__(self) -> None:
        self.prompts: list[Prompt] = []

    async def show(self, prompt: Prompt) -> None:
        self.prompts.append(prompt)

    async def wait_ack(self, prompt: Prompt, timeout_s: float) -> dict[str, Any]:
        return {"by": "test"}

    def cancel_all(self) -> None:
        pass


class FailingMethod:
    """Takes r1's sensor off, mounts the target, then fails (or waits forever)."""

    name = "posture"

    def __init__(self, fail: bool = True) -> None:
        self.fail = fail

    async def run(self, proc: Procedure, ins: Any, cell: Any, robots: list[str]) -> dict:
        await proc.ask("r1.bench", "sensor to bench", {"do": "sensor_to_bench", "robot": "r1"})
        await proc.ask(
            "r1.mount_target", "target", {"do": "mount", "robot": "r1", "tool": "target"}
        )
        if self.fail:
            raise CalibrationError("r1: move to posture 1: motion_r1: START 1: connection lost")
        await asyncio.Event().wait()
        return {}


def calibration_run(hands: Hands, method: FailingMethod) -> CalibrationRun:
    return CalibrationRun(
        "cal-x", method, ["r1"], hands, None, None, None, lambda e: None, lambda r: None
    )  # type: ignore[arg-type]


def test_a_failed_calibration_asks_for_the_sensor_back_before_it_ends():
    hands = Hands()
    run = calibration_run(hands, FailingMethod())
    with pytest.raises(RunFailed) as failed:
        asyncio.run(run.run())
    last = hands.prompts[-1]
    assert last.action == {"do": "mount", "robot": "r1", "tool": "sensor"}
    assert "START 1: connection lost" in last.text
    assert "the target is mounted" in last.text
    assert run.procedure.rods == {}
    assert str(failed.value).endswith("connection lost")  # nothing left to say


def test_an_unconfirmed_restore_is_named_in_the_reason():
    hands = Hands()
    run = calibration_run(hands, FailingMethod())

    async def scenario() -> None:
        asked = 0

        async def wait_ack(prompt: Prompt, timeout_s: float) -> dict[str, Any]:
            nonlocal asked
            asked += 1
            if prompt.step == "r1.restore":
                raise TimeoutError
            return {"by": "test"}

        hands.wait_ack = wait_ack  # type: ignore[method-assign]
        with pytest.raises(RunFailed, match="r1: the target is mounted on its rod, not the sensor"):
            await run.run()
        assert asked == 3

    asyncio.run(scenario())


def test_an_aborted_calibration_says_which_rod_lacks_its_sensor():
    hands = Hands()
    run = calibration_run(hands, FailingMethod(fail=False))

    async def scenario() -> None:
        task = asyncio.get_running_loop().create_task(run.run())
        async with asyncio.timeout(TIMEOUT_S):
            while len(hands.prompts) < 2:  # noqa: ASYNC110 - polls the fake operator
                await asyncio.sleep(0.01)
        await asyncio.sleep(0)
        task.cancel()
        with pytest.raises(asyncio.CancelledError):
            await task

    asyncio.run(scenario())
    assert run.aborted == (
        "calibration cal-x aborted, nothing stored; r1: the target is mounted on its rod, not "
        "the sensor: mount the sensor back before measuring"
    )
