"""The sequencer's states and the transitions between them: one table (bluesky style).

Every transition is checked against `TRANSITIONS` and logged. Which commands each state accepts
is the command table of the daemon's sequencer (station/daemon/sequencer.py).
"""

from __future__ import annotations

import logging

from station.api.models import State

log = logging.getLogger(__name__)


TRANSITIONS: dict[State, frozenset[State]] = {
    # idle -> measuring: a drift check on the reference artefacts (cmd/drift-check), no body
    State.IDLE: frozenset(
        {State.WAITING_FOR_BODY, State.MEASURING, State.CALIBRATING, State.FAULT, State.STOPPING}
    ),
    State.WAITING_FOR_BODY: frozenset(
        {State.MEASURING, State.IDLE, State.ABORTING, State.FAULT, State.STOPPING}
    ),
    # measuring -> waiting_for_body: the next run of a reproducibility study (cmd/study)
    State.MEASURING: frozenset(
        {State.IDLE, State.WAITING_FOR_BODY, State.ABORTING, State.FAULT, State.STOPPING}
    ),
    State.CALIBRATING: frozenset({State.IDLE, State.ABORTING, State.FAULT, State.STOPPING}),
    State.ABORTING: frozenset({State.IDLE, State.FAULT, State.STOPPING}),
    State.FAULT: frozenset({State.IDLE, State.STOPPING}),
    State.STOPPING: frozenset(),
}


class IllegalTransition(RuntimeError):
    """A transition the table does not allow (a bug in the sequencer, not an operator error)."""


class CommandRefused(ValueError):
    """A command not allowed in the current state; the message names both."""


class StateMachine:
    """The current state, with checked and logged transitions."""

    def __init__(self) -> None:
        self._current = (State.IDLE, "")

    @property
    def state(self) -> State:
        return self._current[0]

    @property
    def reason(self) -> str:
        return self._current[1]

    def snapshot(self) -> tuple[State, str]:
        """State and reason together (one reference: consistent when read from another thread)."""
        return self._current

    def to(self, new: State, reason: str = "") -> None:
        if new not in TRANSITIONS[self.state]:
            raise IllegalTransition(f"{self.state} -> {new} is not in the transition table")
        log.info("state %s -> %s%s", self.state, new, f" ({reason})" if reason else "")
        self._current = (new, reason)
