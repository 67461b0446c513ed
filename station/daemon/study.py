"""A gauge study run by the sequencer (`cmd/study`): N measurements of one body through the PLC.

- repeatability (the source paper's table 2): the body is accepted once (READY, clamped, BUSY)
  and measured `runs` times without being moved, then reported and released once.
- reproducibility (its table 3): `runs` whole cycles, the body unclamped, released and
  presented again by the line between runs (each run its own load).

The line must present the study's body every time: `body_id` if given, else the first one
presented; another body ends the study with nothing stored. The runs' results are not cycle
results (they stay out of the results store, the SPC and the exports); the study record with
its figures (`station.quality.studies`) is stored when the last run is done.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from drivers.errors import DeviceError
from drivers.plc.registers import LineStatus, StationState
from station.api.models import State
from station.assembly import RobotSetup
from station.clock import utc_now
from station.config import CycleSection
from station.daemon.cycle import Progress, accept_body, finish_body, measure_body
from station.daemon.sequencer import RunFailed
from station.devices import StationDrivers
from station.features import FeatureList
from station.quality.gauge import GaugeError
from station.quality.studies import StudyStore, study_record

log = logging.getLogger(__name__)
PLC_READY_TIMEOUT_S = 2.0  # after an abort: how long setting the PLC back to READY may take


@dataclass
class StudyRun:
    """One gauge study (see the module docstring)."""

    study_id: str
    kind: str  # "repeatability" | "reproducibility"
    runs: int
    min_runs: int
    station_id: str
    drivers: StationDrivers
    features: FeatureList
    setups: dict[str, RobotSetup]
    cfg: CycleSection
    store: StudyStore
    on_state: Callable[[State, str], None]  # waiting for the body, measuring (with the run)
    progress: Progress  # every feature, as a cycle's (`cycle`: the run)
    body_id: str | None = None
    results: list[dict[str, Any]] = field(default_factory=list)

    @property
    def label(self) -> str:
        return f"study {self.study_id}"

    @property
    def aborted(self) -> str:
        return f"study {self.study_id} aborted after {len(self.results)} runs, nothing stored"

    @property
    def unsafe(self) -> str:
        return ""  # its robots end in the cycle's zone plan (parked or outside every zone)

    def abort(self) -> None:
        """Nothing to cancel beside the task: the PLC is set back to READY as it unwinds."""

    def _body(self, line: LineStatus, run: int) -> str:
        presented = line.body_id or f"body-{line.body_seq}"
        if self.body_id is None:
            self.body_id = presented
        elif line.body_id is not None and line.body_id != self.body_id:
            raise RunFailed(
                f"{self.label}, run {run}: the line presented body {line.body_id}, the study "
                f"measures {self.body_id}; nothing stored"
            )
        return self.body_id

    async def _measure(self, run: int, body: str, line: LineStatus) -> dict[str, Any]:
        result = await measure_body(
            self.station_id,
            run,
            body,
            line.body_seq,
            self.features,
            self.setups,
            self.cfg,
            self.progress,
        )
        result["result_id"] = f"{self.study_id}-{run:03d}"
        result["study_id"] = self.study_id
        self.results.append(result)
        return result

    async def run(self) -> str:
        plc = self.drivers.plc
        started = utc_now()
        try:
            if self.kind == "repeatability":
                body, line = await accept_body(plc, self.cfg)
                body = self._body(line, 1)
                self.on_state(State.MEASURING, f"{self.label}: {self.runs} runs of body {body}")
                for run in range(1, self.runs + 1):
                    await self._measure(run, body, line)
                ok = all(r["verdict"] == "OK" for r in self.results)
                await finish_body(self.drivers, line.body_seq, ok, self.cfg)
            else:
                for run in range(1, self.runs + 1):
                    if run > 1:
                        self.on_state(
                            State.WAITING_FOR_BODY, f"{self.label}: run {run}/{self.runs}"
                        )
                    body, line = await accept_body(plc, self.cfg)
                    body = self._body(line, run)
                    self.on_state(
                        State.MEASURING, f"{self.label}: run {run}/{self.runs}, body {body}"
                    )
                    result = await self._measure(run, body, line)
                    await finish_body(
                        self.drivers, line.body_seq, result["verdict"] == "OK", self.cfg
                    )
        except asyncio.CancelledError:
            with contextlib.suppress(DeviceError, TimeoutError):
                async with asyncio.timeout(PLC_READY_TIMEOUT_S):
                    await plc.set_state(StationState.READY)
            raise
        loads = (
            ["load"] * self.runs
            if self.kind == "repeatability"
            else [f"load{i}" for i in range(1, self.runs + 1)]
        )
        assert self.body_id is not None
        try:
            record = study_record(
                self.study_id,
                self.kind,
                self.body_id,
                self.results,
                loads,
                self.min_runs,
                started,
                utc_now(),
            )
            self.store.add(record)
        except (GaugeError, ValueError, OSError) as exc:
            raise RunFailed(f"{self.label}: not stored: {exc}") from None
        sigma = record["max_sigma_mm"]
        what = record["compare"]
        figure = (
            "no σ (no characteristic measured in every run)"
            if sigma is None
            else (f"largest σ of x, y, z {sigma:.3f} mm ({what['what']}: {what['sigma_mm']} mm)")
        )
        return f"{self.label} stored: {figure}"
