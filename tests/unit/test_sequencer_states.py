"""The sequencer's state table and the daemon's command table."""

import asyncio

import pytest

from station.api.models import (
    ACCEPTED_IN,
    COMMAND_PAYLOADS,
    AckCommand,
    EmptyCommand,
    MeasureCommand,
)
from station.sequencer.states import (
    TRANSITIONS,
    CommandRefused,
    IllegalTransition,
    State,
    StateMachine,
)


def test_every_state_has_a_row_and_every_target_is_a_state():
    assert set(TRANSITIONS) == set(State)
    for targets in TRANSITIONS.values():
        assert targets <= set(State)


def test_every_state_but_stopping_can_reach_idle_or_stop():
    for state in State:
        if state is not State.STOPPING:
            assert TRANSITIONS[state] & {State.IDLE, State.STOPPING, State.ABORTING, State.FAULT}


def test_fault_is_left_for_idle_only_by_reset_or_stop():
    assert TRANSITIONS[State.FAULT] == {State.IDLE, State.STOPPING}


def test_a_measurement_cycle_and_an_abort():
    sm = StateMachine()
    sm.to(State.WAITING_FOR_BODY)
    sm.to(State.MEASURING, "body VIN1 clamped")
    sm.to(State.ABORTING)
    sm.to(State.IDLE)
    with pytest.raises(IllegalTransition):
        sm.to(State.ABORTING)
    sm.to(State.MEASURING, "drift check")  # the reference artefacts: no body to wait for


def test_the_command_table_covers_the_api_and_names_states(offline_daemon):
    seq = offline_daemon.sequencer
    assert set(seq.commands) | {"status"} == set(COMMAND_PAYLOADS)
    accepted = {name: spec.accepted for name, spec in seq.commands.items()}
    assert accepted == {n: a for n, a in ACCEPTED_IN.items() if n != "status"}
    assert accepted["reset"] == {State.FAULT}
    assert accepted["ack"] == {State.CALIBRATING}
    assert State.FAULT not in set().union(*(a for n, a in accepted.items() if n != "reset"))

    async def scenario() -> None:
        with pytest.raises(CommandRefused, match="ack is not accepted in state idle"):
            await seq.handle("ack", AckCommand(run_id="x", seq=1))
        with pytest.raises(CommandRefused, match="unknown command 'fly'"):
            await seq.handle("fly", EmptyCommand())
        seq.to(State.CALIBRATING)
        with pytest.raises(CommandRefused, match="measure is not accepted in state calibrating"):
            await seq.handle("measure", MeasureCommand())
        with pytest.raises(TypeError, match="expected AckCommand"):
            await seq.handle("ack", EmptyCommand())

    asyncio.run(scenario())
