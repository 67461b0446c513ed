"""The sequencer: the state, one command table, and the one run (cycle or calibration) at a time.

The command table maps a command name to its payload model (station.api), the states it is
accepted in and its handler; a command not accepted now is refused naming the state. A run is
started in its running state and ends in idle (done, aborted, or failed in a way that leaves
the station usable), or in FAULT (a device lost that its policy could not ride out, an internal
error, an abort that did not end within ABORT_DEADLINE_S). FAULT holds until `reset`.
"""

from __future__ import annotations

import asyncio
import inspect
import logging
from collections.abc import Awaitable, Callable
from dataclasses import dataclass
from typing import Any, Protocol

from pydantic import BaseModel

from drivers.errors import DeviceError
from station.api.models import (
    ACCEPTED_IN,
    COMMAND_PAYLOADS,
    RUNNING_STATES,
    AbortReply,
    Command,
    State,
)
from station.sequencer.states import CommandRefused, StateMachine

log = logging.getLogger(__name__)
ABORT_DEADLINE_S = 10.0  # an aborted run still going after this puts the station in FAULT
ABORT_RECANCEL_S = 0.5  # an aborted run is cancelled again this often until it has ended

Handler = Callable[[Any], BaseModel | Awaitable[BaseModel]]


class RunFailed(Exception):
    """A run that ended without its product but leaves the station usable (back to idle)."""


class Run(Protocol):
    """A cycle or a calibration, run once by the sequencer."""

    @property
    def label(self) -> str:
        """ "cycle 7", "calibration cal-…": names the run in reasons."""
        ...

    @property
    def aborted(self) -> str:
        """The idle reason after an abort."""
        ...

    async def run(self) -> str:
        """Do it; returns the idle reason. RunFailed: back to idle with its message;
        DeviceError or any other exception: FAULT."""
        ...

    def abort(self) -> None:
        """Called before the run's task is cancelled (cancel what it waits on)."""
        ...

    @property
    def unsafe(self) -> str:
        """What the run, once ended, left unsafe ("" when nothing): after a failure or an
        abort the station goes to FAULT with it instead of idle."""
        ...


@dataclass(frozen=True)
class CommandSpec:
    payload: type[Command]
    accepted: frozenset[State]
    handler: Handler


class Sequencer:
    """State, commands and the running run. `on_state(state, reason)` is called after every
    transition (publication, status, systemd status)."""

    def __init__(self, on_state: Callable[[State, str], None]) -> None:
        self.sm = StateMachine()
        self.on_state = on_state
        self.commands: dict[str, CommandSpec] = {}
        self.run: Run | None = None
        self.task: asyncio.Task[None] | None = None
        self.fault_devices: tuple[str, ...] = ()  # the devices a FAULT was entered for
        self._watchers: set[asyncio.Task[None]] = set()

    @property
    def state(self) -> State:
        return self.sm.state

    def register(self, name: str, handler: Handler) -> None:
        """One row of the command table: the API's payload model and accepted states of
        `name` (station.api.models) with its handler."""
        self.commands[name] = CommandSpec(COMMAND_PAYLOADS[name], ACCEPTED_IN[name], handler)

    async def handle(self, name: str, command: Command) -> BaseModel:
        """Carry out a command; CommandRefused (a ValueError) when not accepted now."""
        spec = self.commands.get(name)
        if spec is None:
            raise CommandRefused(f"unknown command {name!r} (known: {', '.join(self.commands)})")
        state, reason = self.sm.snapshot()
        if state not in spec.accepted:
            why = f" ({reason})" if state is State.FAULT and reason else ""
            raise CommandRefused(
                f"{name} is not accepted in state {state}{why} (accepted in: "
                f"{', '.join(sorted(spec.accepted))})"
            )
        if not isinstance(command, spec.payload):
            raise TypeError(f"{name}: expected {spec.payload.__name__}, got {command!r}")
        reply = spec.handler(command)
        return await reply if inspect.isawaitable(reply) else reply

    def to(self, state: State, reason: str = "") -> None:
        self.sm.to(state, reason)
        self.on_state(state, reason)

    def fault(self, reason: str, devices: tuple[str, ...] = ()) -> None:
        """Enter FAULT (held until reset) for `reason`; `devices` must be back before reset."""
        log.error("FAULT: %s", reason)
        self.fault_devices = devices
        self.to(State.FAULT, reason)

    # --- runs ----------------------------------------------------------------------------

    def start(self, run: Run, state: State, reason: str) -> None:
        """Enter `state` and run `run` in its own task."""
        self.to(state, reason)
        self.run = run
        self.task = asyncio.get_running_loop().create_task(self._execute(run))
        self.task.add_done_callback(lambda task: self._ended(task, run))

    async def _execute(self, run: Run) -> None:
        try:
            reason = await run.run()
        except asyncio.CancelledError:
            self._ended_without(run, run.aborted)  # not after an abort that timed out (FAULT)
            raise
        except RunFailed as exc:
            log.error("%s: %s", run.label, exc)
            self._ended_without(run, str(exc))
        except DeviceError as exc:
            self._fault_if_running(f"{run.label}: {exc}", (exc.device,))
        except Exception as exc:  # a bug must not leave the sequencer in a running state
            log.exception("%s: internal error", run.label)
            self._fault_if_running(f"{run.label}: internal error: {exc}")
        else:
            self._idle(reason)

    def _ended_without(self, run: Run, reason: str) -> None:
        """A run failed or was aborted: idle with `reason`, or FAULT when it left something
        unsafe (`Run.unsafe`)."""
        unsafe = run.unsafe
        if unsafe:
            self._fault_if_running(f"{reason}; {unsafe}")
        else:
            self._idle(reason)

    def _idle(self, reason: str) -> None:
        if self.state in RUNNING_STATES:
            self.to(State.IDLE, reason)

    def _fault_if_running(self, reason: str, devices: tuple[str, ...] = ()) -> None:
        if self.state in RUNNING_STATES:
            self.fault(reason, devices)

    def _ended(self, task: asyncio.Task[None], run: Run) -> None:
        """Safety net: a run cancelled before it ran its first line (no handler of its own
        ran) returns the sequencer to idle here."""
        if self.state in RUNNING_STATES and task.cancelled():
            run.abort()
            self.to(State.IDLE, f"{run.label} cancelled before it started")

    def abort(self) -> AbortReply:
        """Cancel the running run and what it waits on; FAULT if it has not ended within
        ABORT_DEADLINE_S."""
        was = self.state
        self.to(State.ABORTING, "abort command")
        task, run = self.task, self.run
        if task is None or task.done() or run is None:
            self.to(State.IDLE, "abort: nothing was running")
            return AbortReply(aborted=was)
        run.abort()
        task.cancel()
        watch = asyncio.get_running_loop().create_task(self._watch_abort(task, run))
        self._watchers.add(watch)
        watch.add_done_callback(self._watchers.discard)
        return AbortReply(aborted=was)

    async def _watch_abort(self, task: asyncio.Task[None], run: Run) -> None:
        """Cancel `task` again every ABORT_RECANCEL_S (a step that swallowed the cancellation
        gets another); still running after ABORT_DEADLINE_S: FAULT, naming the abort."""
        loop = asyncio.get_running_loop()
        deadline = loop.time() + ABORT_DEADLINE_S
        while not task.done():
            left = deadline - loop.time()
            if left <= 0:
                self._fault_if_running(
                    f"abort: {run.label} did not end within {ABORT_DEADLINE_S:g} s"
                )
                return
            await asyncio.wait({task}, timeout=min(left, ABORT_RECANCEL_S))
            if not task.done():
                log.warning("%s: still running after the abort, cancelling again", run.label)
                run.abort()
                task.cancel()

    async def stop(self) -> None:
        """Cancel the run (if any) and wait for it; then STOPPING."""
        if self.task is not None and not self.task.done():
            if self.run is not None:
                self.run.abort()
            self.task.cancel()
            await asyncio.wait({self.task}, timeout=ABORT_DEADLINE_S)
        for watch in list(self._watchers):
            watch.cancel()
