"""ModbusLinePlc against the sim line PLC over Modbus TCP on 127.0.0.1."""

from __future__ import annotations

import contextlib
from collections.abc import AsyncIterator

import pytest

from drivers.base import LinkConfig
from drivers.errors import DeviceReportedError, DeviceTimeout, Disconnected
from drivers.modbus_tcp import ModbusTcpConfig
from drivers.plc import LinePlc, ModbusLinePlc, PlcConfig, Result, StationState
from drivers.plc.registers import FAULT_CLAMP_FAILURE, FAULT_RESULT_WRONG_BODY
from sim_devices.sim_plc import BodyEvent, SimLinePlc, SimPlcConfig

BODIES = ("WVWZZZ1KZAW000001", "WVWZZZ1KZAW000002")


@pytest.fixture
def cell(fast_link: LinkConfig):
    """`async with cell(...) as (sim, plc, events)`; the link defaults to `fast_link`."""

    @contextlib.asynccontextmanager
    async def open_cell(
        link: LinkConfig | None = None, heartbeat_period_s: float = 0.2, **plc_kw
    ) -> AsyncIterator[tuple[SimLinePlc, ModbusLinePlc, list[BodyEvent]]]:
        events: list[BodyEvent] = []
        config = SimPlcConfig(**({"bodies": BODIES, "time_scale": 0.02} | plc_kw))
        sim = SimLinePlc(config, on_body=events.append)
        await sim.start()
        modbus = ModbusTcpConfig(
            port=sim.port, link=link or fast_link, heartbeat_period_s=heartbeat_period_s
        )
        plc = ModbusLinePlc(PlcConfig(modbus))
        try:
            await plc.connect()
            yield sim, plc, events
        finally:
            await plc.close()
            await sim.stop()

    return open_cell


def test_two_bodies_through_the_handshake(run, cell):
    async def scenario():
        async with cell() as (sim, plc, events):
            assert isinstance(plc, LinePlc)
            line = await plc.read_line()
            assert not line.body_present
            assert line.body_id is None
            for vin, ok in zip(BODIES, (True, False), strict=True):
                await plc.set_state(StationState.READY)
                line = await plc.wait_for_body(timeout_s=3.0)
                assert line.body_id == vin
                assert line.fixture_clamped
                await plc.set_state(StationState.BUSY)
                await plc.report_result(line.body_seq, ok=ok)
                released = await plc.wait_released(line.body_seq, timeout_s=3.0)
                assert not released.fixture_clamped
            assert sim.logic.results == [(BODIES[0], Result.OK), (BODIES[1], Result.NOK)]
            kinds = [(e.kind, e.body_seq) for e in events]
            assert kinds == [
                (k, seq) for seq in (1, 2) for k in ("loaded", "clamped", "result", "released")
            ]
            await plc.set_state(StationState.READY)
            with pytest.raises(DeviceTimeout, match="clamped, identified body"):
                await plc.wait_for_body(timeout_s=0.2)  # the sequence is exhausted

    run(scenario())


def test_result_for_the_wrong_body_is_a_plc_fault(run, cell):
    async def scenario():
        async with cell() as (_sim, plc, _events):
            await plc.set_state(StationState.READY)
            line = await plc.wait_for_body(timeout_s=3.0)
            await plc.report_result(line.body_seq + 1, ok=True)
            with pytest.raises(DeviceReportedError) as info:
                await plc.wait_released(line.body_seq, timeout_s=2.0)
            assert info.value.code == str(FAULT_RESULT_WRONG_BODY)
            assert plc.health().device_errors == 1

    run(scenario())


def test_injected_fault_and_exception_replies(run, cell):
    async def scenario():
        async with cell() as (sim, plc, _events):
            sim.inject_fault(FAULT_CLAMP_FAILURE)
            with pytest.raises(DeviceReportedError, match="clamp failure"):
                await plc.wait_for_body(timeout_s=1.0)
            sim.inject_fault(0)
            with pytest.raises(DeviceReportedError) as info:
                await plc._write(21, [9], "undefined station state")
            assert info.value.code == "modbus-03"
            with pytest.raises(DeviceReportedError) as info:
                await plc._write(1, [7], "write to the PLC block")
            assert info.value.code == "modbus-02"
            await plc.set_state(StationState.READY)
            assert (await plc.wait_for_body(timeout_s=3.0)).body_id == BODIES[0]

    run(scenario())


def test_disconnect_and_reconnect_mid_body(run, wait_down, slow_backoff, cell):
    async def scenario():
        async with cell(slow_backoff) as (sim, plc, _events):
            await plc.set_state(StationState.READY)
            line = await plc.wait_for_body(timeout_s=3.0)
            sim.modbus.drop_connections()
            await wait_down(plc)
            with pytest.raises(Disconnected):
                await plc.read_line()
            await plc.wait_connected(3.0)
            again = await plc.read_line()
            assert again.body_id == line.body_id
            assert again.body_seq == line.body_seq
            await plc.report_result(line.body_seq, ok=True)
            await plc.wait_released(line.body_seq, timeout_s=3.0)
            assert plc.health().reconnects == 1

    run(scenario())


def test_missing_station_heartbeat_while_busy_is_a_plc_fault(run, cell):
    async def scenario():
        async with cell(heartbeat_period_s=10.0, station_watchdog_s=0.2) as (_sim, plc, _e):
            await plc.set_state(StationState.READY)
            line = await plc.wait_for_body(timeout_s=3.0)
            await plc.set_state(StationState.BUSY)
            with pytest.raises(DeviceReportedError) as info:
                await plc.wait_released(line.body_seq, timeout_s=2.0)
            assert info.value.code == "20"

    run(scenario())


def test_sim_config_refuses_bad_vins():
    with pytest.raises(ValueError, match=r"bodies\[1\]"):
        SimPlcConfig(bodies=(BODIES[0], "NOT-A-VIN"))


def test_temperatures_from_the_plc_with_their_validity(run, fast_link):
    async def scenario():
        now: list[tuple[float | None, float | None]] = [(21.37, -3.5)]
        sim = SimLinePlc(SimPlcConfig(bodies=BODIES), temperatures=lambda: now[0])
        await sim.start()
        plc = ModbusLinePlc(PlcConfig(ModbusTcpConfig(port=sim.port, link=fast_link)))
        try:
            await plc.connect()
            t = await plc.read_temperatures()
            assert t.cell_c == pytest.approx(21.37)
            assert t.body_c == pytest.approx(-3.5)
            now[0] = (20.0, None)
            t = await plc.read_temperatures()
            assert t.cell_c == pytest.approx(20.0)
            assert t.body_c is None
        finally:
            await plc.close()
            await sim.stop()

    run(scenario())
