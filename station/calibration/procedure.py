"""Guided calibration procedures: operator prompts, validated steps, redo with the reason.

A procedure is a coroutine that asks the operator for actions (`Procedure.ask`), reads the
instruments, validates what it got and proceeds. A step whose validation fails is asked again
with the reason (`Procedure.retry`), up to a limit. Prompts are plain data (`Prompt.to_dict`)
so the daemon publishes them over Zenoh; an operator — a person at `stationctl calibrate`, or
the sim operator — answers with an acknowledgement. Cancelling the task aborts the procedure;
nothing is stored until the whole procedure has succeeded (the caller stores the record).

Every prompt, acknowledgement and raw instrument reading is appended to `Procedure.events`,
which becomes part of the calibration record.

The procedure also keeps what its acknowledged actions changed on the robots' rods
(`Procedure.rods`: the sensor laid on the bench, the target mounted): a run that fails before
it mounted a sensor back asks for it (`Procedure.restore`), so that the robot's cycles do not
look through a rod that holds no sensor (the sensor mount is kinematic: mounted back, the
active calibration holds within the mount's repeatability).
"""

from __future__ import annotations

from collections.abc import Awaitable, Callable, Mapping
from dataclasses import asdict, dataclass, field
from typing import Any, Literal, Protocol, TypeVar, overload

import numpy as np

from station.calibration.errors import CalibrationError
from station.calibration.pictures import picture_name
from station.clock import utc_now

T = TypeVar("T")
Expects = Literal["ack", "points"]


@dataclass(frozen=True)
class Prompt:
    """What the operator is asked to do now.

    `action` is machine-readable (`{"do": "place_smr", "location": ["fiducial", "2"]}`) so a
    sim operator can act on it; `text` is for a person. `expects`: "ack" — the operator confirms
    when done; "points" — the arm's probe points are the answer (no ack needed). `picture`:
    the drawing of the step (`station.calibration.pictures.picture_name` of the action).
    """

    run_id: str
    seq: int
    step: str
    text: str
    action: dict[str, Any]
    instrument: str | None = None
    expects: Expects = "ack"
    points: int | None = None
    attempt: int = 1
    redo_reason: str | None = None
    picture: str | None = None

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


class Operator(Protocol):
    """Where prompts go and acknowledgements come from."""

    async def show(self, prompt: Prompt) -> None:
        """Present the prompt (publish it); returns at once."""
        ...

    async def wait_ack(self, prompt: Prompt, timeout_s: float) -> dict[str, Any]:
        """The operator's acknowledgement of this prompt (raises TimeoutError)."""
        ...


class StepFailed(CalibrationError):
    """A step still failed validation after the allowed attempts."""


@overload
def jsonable(value: Mapping[str, Any]) -> dict[str, Any]: ...
@overload
def jsonable(value: Any) -> Any: ...
def jsonable(value: Any) -> Any:
    """numpy arrays and scalars to lists and floats, recursively (for records and payloads)."""
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [jsonable(v) for v in value]
    return value


@dataclass
class Procedure:
    """One run of a guided procedure: the prompt sequence, retries and the event log."""

    run_id: str
    operator: Operator
    max_attempts: int = 3
    ack_timeout_s: float = 900.0
    on_progress: Callable[[dict[str, Any]], None] | None = None
    events: list[dict[str, Any]] = field(default_factory=list)
    rods: dict[str, str] = field(default_factory=dict)  # robot -> its rod when not its sensor
    _seq: int = 0
    _attempt: int = 1
    _reason: str | None = None

    def log(self, kind: str, step: str, **data: Any) -> None:
        """Append an event (prompt, ack, raw measurement, result) to the record."""
        event = {"t": utc_now(), "kind": kind, "step": step, **jsonable(data)}
        self.events.append(event)
        if self.on_progress is not None:
            self.on_progress(event)

    def prompt(
        self,
        step: str,
        text: str,
        action: dict[str, Any],
        instrument: str | None = None,
        expects: Expects = "ack",
        points: int | None = None,
    ) -> Prompt:
        self._seq += 1
        return Prompt(
            self.run_id,
            self._seq,
            step,
            text,
            action,
            instrument,
            expects,
            points,
            self._attempt,
            self._reason,
            picture_name(action),
        )

    async def ask(
        self, step: str, text: str, action: dict[str, Any], instrument: str | None = None
    ) -> dict[str, Any]:
        """Prompt the operator and wait for the acknowledgement."""
        p = self.prompt(step, text, action, instrument)
        self.log("prompt", step, prompt=p.to_dict())
        await self.operator.show(p)
        try:
            ack = await self.operator.wait_ack(p, self.ack_timeout_s)
        except TimeoutError:
            raise StepFailed(
                f"{step}: no acknowledgement within {self.ack_timeout_s:g} s"
            ) from None
        self.log("ack", step, seq=p.seq, ack=ack)
        self._track(action)
        return ack

    def _track(self, action: dict[str, Any]) -> None:
        """Follow what an acknowledged action did to a robot's rod."""
        do, robot = action.get("do"), str(action.get("robot"))
        if do == "sensor_to_bench":
            self.rods[robot] = "its sensor is off the rod (on the calibration bench)"
        elif do == "mount" and action.get("tool") == "sensor":
            self.rods.pop(robot, None)
        elif do == "mount":
            self.rods[robot] = f"the {action.get('tool')} is mounted on its rod, not the sensor"

    async def restore(self, why: str) -> None:
        """Ask for each robot's sensor to be mounted back (after a failure: `why`)."""
        for robot in sorted(self.rods):
            await self.ask(
                f"{robot}.restore",
                f"The calibration ended early ({why}): {self.rods[robot]}. "
                f"Mount the sensor back on the rod of {robot}",
                {"do": "mount", "robot": robot, "tool": "sensor"},
            )

    def not_restored(self) -> str:
        """What the rods still lack, as a clause for a reason ("" when every sensor is back)."""
        return "".join(
            f"; {robot}: {state}: mount the sensor back before measuring"
            for robot, state in sorted(self.rods.items())
        )

    async def show(
        self, step: str, text: str, action: dict[str, Any], instrument: str, points: int
    ) -> Prompt:
        """Prompt for instrument data (probe points): no acknowledgement is awaited."""
        p = self.prompt(step, text, action, instrument, expects="points", points=points)
        self.log("prompt", step, prompt=p.to_dict())
        await self.operator.show(p)
        return p

    async def retry(self, step: str, attempt: Callable[[], Awaitable[T]]) -> T:
        """Run `attempt` until it passes validation (no CalibrationError), at most max_attempts.

        Prompts issued inside carry the attempt number and the reason the last one failed.
        Retries nest (a sphere probed inside the plate step): an inner retry keeps its own count
        and gives the outer one its count back when it ends.
        """
        outer = (self._attempt, self._reason)
        count, self._attempt, self._reason = 1, 1, None
        try:
            while True:
                try:
                    return await attempt()
                except StepFailed:
                    raise
                except CalibrationError as exc:
                    self.log("rejected", step, attempt=count, reason=str(exc))
                    if count >= self.max_attempts:
                        raise StepFailed(f"{step}: failed {count} times, last: {exc}") from None
                    count += 1
                    self._attempt, self._reason = count, str(exc)
        finally:
            self._attempt, self._reason = outer
