"""A calibration that ends early asks for the sensors it took off to be mounted back, and
says what it left when that is not confirmed (`Procedure.rods`, `CalibrationRun`)."""

from __future__ import annotations

import asyncio
from types import SimpleNamespace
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


class Motion:
    def __init__(self, fault: tuple[int, str] | None = None) -> None:
        self.fault = fault


class Store:
    def __init__(self) -> None:
        self.added: list[Any] = []

    def add(self, method: str, robots: list[str], record: dict) -> Any:
        self.added.append(record)
        return SimpleNamespace(id=len(self.added))


def calibration_run(
    hands: Hands, method: Any, motion: Motion | None = None, store: Store | None = None
) -> CalibrationRun:
    instruments = SimpleNamespace(motion={"r1": motion or Motion()})
    return CalibrationRun(
        "cal-x", method, ["r1"], hands, instruments, None, store, lambda e: None, lambda r: None
    )  # type: ignore[arg-type]


class PassingMethod:
    """Takes r1's sensor off and mounts it back (`mount_back` False: forgets to)."""

    name = "posture"

    def __init__(self, mount_back: bool = True) -> None:
        self.mount_back = mount_back

    async def run(self, proc: Procedure, ins: Any, cell: Any, robots: list[str]) -> dict:
        await proc.ask("r1.bench", "sensor to bench", {"do": "sensor_to_bench", "robot": "r1"})
        if self.mount_back:
            sensor = {"do": "mount", "robot": "r1", "tool": "sensor"}
            await proc.ask("r1.mount_sensor", "sensor back", sensor)
        return {"robots": {"r1": {}}}


def test_a_passed_calibration_is_stored_only_from_a_robot_in_a_fit_state():
    store = Store()
    assert asyncio.run(calibration_run(Hands(), PassingMethod(), store=store).run()) == (
        "calibration 1 stored"
    )
    with pytest.raises(RunFailed, match="not stored: r1: controller alarm 17"):
        asyncio.run(calibration_run(Hands(), PassingMethod(), Motion((17, "x")), store).run())
    with pytest.raises(RunFailed, match="not stored: r1: its sensor is off the rod"):
        asyncio.run(calibration_run(Hands(), PassingMethod(False), store=store).run())
    assert len(store.added) == 1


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
