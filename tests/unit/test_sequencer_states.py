"""The sequencer's state table."""

import pytest

from station.sequencer.states import (
    COMMANDS,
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


def test_a_measurement_cycle_and_an_abort():
    sm = StateMachine()
    sm.check("measure")
    sm.to(State.WAITING_FOR_BODY)
    sm.to(State.MEASURING, "body VIN1 clamped")
    sm.check("abort")
    sm.to(State.ABORTING)
    sm.to(State.IDLE)
    with pytest.raises(IllegalTransition):
        sm.to(State.MEASURING)


def test_commands_refused_in_the_wrong_state_name_both():
    sm = StateMachine()
    with pytest.raises(CommandRefused, match="ack is not accepted in state idle"):
        sm.check("ack")
    with pytest.raises(CommandRefused, match="unknown command 'fly'"):
        sm.check("fly")
    sm.to(State.CALIBRATING)
    with pytest.raises(CommandRefused, match="measure is not accepted in state calibrating"):
        sm.check("measure")
    assert all(State.CALIBRATING in COMMANDS[c] for c in ("ack", "abort", "status"))
