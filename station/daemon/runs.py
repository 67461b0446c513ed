"""The runs the sequencer starts: one measurement cycle (`CycleRun`) and one guided
calibration (`CalibrationRun`).

A cycle owns the PLC handshake from READY to the body's release: accept the body, measure it,
commit the result (then publish it through the outbox), report it to the PLC, wait until the
body has left. Aborted, it sets the PLC back to READY. A calibration runs its method's
procedure, checks the record against the method's schema, stores it (which activates it) and
publishes the new calibration of each robot; aborted or failed, nothing is stored.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import sqlite3
from collections.abc import Awaitable, Callable
from dataclasses import dataclass, field
from typing import Any

from drivers.errors import DeviceError
from drivers.plc.registers import StationState
from station.assembly import RobotSetup
from station.calibration.cell import CellData
from station.calibration.errors import CalibrationError
from station.calibration.instruments import Instruments
from station.calibration.methods import Method
from station.calibration.procedure import Procedure
from station.calibration.zones import stranded_text
from station.config import CycleSection
from station.daemon.cycle import (
    Progress,
    accept_body,
    finish_body,
    measure_body,
    read_temperatures,
)
from station.daemon.operator import ZenohOperator
from station.daemon.sequencer import RunFailed
from station.daemon.vision import VisionPool
from station.devices import StationDrivers
from station.features import FeatureList
from station.quality.thermal import Compensation
from station.sequencer.guard import ZonePlanFile
from station.store.calibrations import CalibrationStore, CalibrationStoreError
from station.store.results import ResultStore

log = logging.getLogger(__name__)
PLC_READY_TIMEOUT_S = 2.0  # after an abort: how long setting the PLC back to READY may take


@dataclass
class CycleRun:
    """One body, from READY to its release (see the module docstring)."""

    station_id: str
    cycle: int
    drivers: StationDrivers
    features: FeatureList
    setups: dict[str, RobotSetup]
    cfg: CycleSection
    results: ResultStore
    progress: Progress
    committed: Callable[[dict[str, Any]], None]  # this result was committed (outbox, SPC)
    on_body: Callable[[str], None]  # the body is clamped and identified: measuring
    body_id: str | None = None  # overrides the PLC's id
    vision: VisionPool | None = None  # the images measured there (a thread each without)
    zones: ZonePlanFile | None = None  # the zone interlock and posture order (none: neither)
    compensation: Compensation | None = None  # results at its reference temperature
    then: Callable[[], Awaitable[None]] | None = None  # after the release (a due drift check)

    @property
    def label(self) -> str:
        return f"cycle {self.cycle}"

    @property
    def aborted(self) -> str:
        return f"cycle {self.cycle} aborted"

    @property
    def unsafe(self) -> str:
        return ""  # its robots end in the cycle's zone plan (parked or outside every zone)

    def abort(self) -> None:
        """Nothing to cancel beside the task: the PLC is set back to READY as it unwinds."""

    async def run(self) -> str:
        plc = self.drivers.plc
        try:
            body_id, line = await accept_body(plc, self.cfg, self.body_id)
            self.on_body(body_id)
            thermal = None
            if self.compensation is not None:
                thermal = (self.compensation, await read_temperatures(plc))
            result = await measure_body(
                self.station_id,
                self.cycle,
                body_id,
                line.body_seq,
                self.features,
                self.setups,
                self.cfg,
                self.progress,
                self.vision,
                None if self.zones is None else self.zones.guard(),
                thermal,
            )
            self.results.commit(result["result_id"], result["body_id"], result)
            self.committed(result)
            ok = result["verdict"] == "OK"
            await finish_body(self.drivers, line.body_seq, ok, self.cfg)
        except asyncio.CancelledError:
            with contextlib.suppress(DeviceError, TimeoutError):
                async with asyncio.timeout(PLC_READY_TIMEOUT_S):
                    await plc.set_state(StationState.READY)
            raise
        if self.then is not None:
            await self.then()
        return f"cycle {self.cycle} done: {result['verdict']}"


@dataclass
class CalibrationRun:
    """One guided calibration of `robots` by `method` (see the module docstring)."""

    run_id: str
    method: Method
    robots: list[str]
    operator: ZenohOperator
    instruments: Instruments
    cell: CellData
    store: CalibrationStore
    on_event: Callable[[dict[str, Any]], None]  # each event of the procedure (progress)
    stored: Callable[[list[str]], None]  # the record is stored: publish the robots' calibration
    then: Callable[[], Awaitable[None]] | None = None  # after storing (the drift reference)
    procedure: Procedure = field(init=False)

    def __post_init__(self) -> None:
        self.procedure = Procedure(self.run_id, self.operator, on_progress=self.on_event)

    @property
    def label(self) -> str:
        return f"calibration {self.run_id}"

    @property
    def aborted(self) -> str:
        return f"calibration {self.run_id} aborted, nothing stored{self.procedure.not_restored()}"

    @property
    def unsafe(self) -> str:
        """Robots the run left out of park holding their zones (station.calibration.zones)."""
        zones = self.instruments.zones
        return "" if zones is None else stranded_text(zones.stranded)

    def abort(self) -> None:
        """Every prompt the procedure waits on is cancelled (its wait raises CancelledError)."""
        self.operator.cancel_all()

    async def run(self) -> str:
        try:
            record = await self.method.run(self.procedure, self.instruments, self.cell, self.robots)
        except CalibrationError as exc:
            left = await self._restore(str(exc))
            raise RunFailed(f"{self.label} failed, nothing stored: {exc}{left}") from None
        finally:
            self.operator.cancel_all()
        unfit = self._unfit()
        if unfit:
            raise RunFailed(f"{self.label} not stored: {unfit}")
        try:
            stored = self.store.add(self.method.name, self.robots, record)
        except (CalibrationStoreError, ValueError, sqlite3.Error) as exc:
            raise RunFailed(f"{self.label} not stored: {exc}") from None
        self.stored(self.robots)
        if self.then is not None:
            await self.then()
        return f"calibration {stored.id} stored"

    def _unfit(self) -> str:
        """Why the record must not be stored although the procedure passed: a robot whose
        rod lacks its sensor or whose controller is in alarm now ("" when none)."""
        problems = [f"{robot}: {state}" for robot, state in sorted(self.procedure.rods.items())]
        for robot in self.robots:
            motion = self.instruments.motion.get(robot)
            fault = None if motion is None else motion.fault
            if fault is not None:
                problems.append(f"{robot}: controller alarm {fault[0]} ({fault[1]})")
        return "; ".join(problems)

    async def _restore(self, why: str) -> str:
        """After a failure: the operator mounts back each sensor the run took off; returns
        what is still not restored (a clause for the reason, "" when all is back)."""
        try:
            await self.procedure.restore(why)
        except CalibrationError as exc:  # no acknowledgement: the rod stays as it was
            log.error("%s: the cell was not restored: %s", self.label, exc)
        return self.procedure.not_restored()
