"""Guided procedure engine: prompts, acknowledgements, retries with reasons, nesting."""

import asyncio

import pytest

from station.calibration.errors import CalibrationError
from station.calibration.procedure import Procedure, StepFailed


class Operator:
    def __init__(self):
        self.prompts = []

    async def show(self, prompt):
        self.prompts.append(prompt)

    async def wait_ack(self, prompt, timeout_s):
        return {"ok": True}


def test_a_redo_carries_the_attempt_and_the_reason():
    op = Operator()
    proc = Procedure("run", op)
    calls = []

    async def attempt():
        await proc.ask("step", "do it", {"do": "x"})
        calls.append(1)
        if len(calls) < 2:
            raise CalibrationError("residual 0.3 mm over 0.1 mm")
        return "done"

    assert asyncio.run(proc.retry("step", attempt)) == "done"
    assert [p.attempt for p in op.prompts] == [1, 2]
    assert op.prompts[1].redo_reason == "residual 0.3 mm over 0.1 mm"
    assert [e["kind"] for e in proc.events].count("rejected") == 1


def test_nested_retries_end():
    proc = Procedure("run", Operator(), max_attempts=3)
    outer_calls = []

    async def inner():
        return 1

    async def outer():
        outer_calls.append(1)
        await proc.retry("inner", inner)  # succeeds, must not reset the outer count
        raise CalibrationError("outer keeps failing")

    with pytest.raises(StepFailed, match="outer: failed 3 times"):
        asyncio.run(proc.retry("outer", outer))
    assert len(outer_calls) == 3
