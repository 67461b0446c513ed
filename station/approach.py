"""Approach postures: every joint arrives at a measuring or calibration posture moving in one
fixed direction, whatever posture came before, so that the reducers' lost motion (backlash)
rests on the same flank each time the robot stands there.

Numbering rule (the cell's programs, docs/protocols.md "Approach postures"): posture N in
1..29999 has its approach posture N + 30000 (30001..59999, reserved for approaches; 60000..65535
unused). The approach posture is taught at the joints of N minus APPROACH_DELTA_DEG on every
controller joint (station/tools/offline_programming.py), so the last move into N is +δ on each
joint. `ApproachMotion` plays "approach posture, then posture" on every `move_to`; a cell whose
programs lack approach postures runs with `[motion] approach_postures = false`.

δ = 0.1° per joint, because:
- a joint keeps its flank until it moves by more than the lost motion; the UP50N's RV-type
  reducers are specified at ≤ 1 arcmin (0.017°) lost motion, the simulated world changes flank
  above 0.005° (sim_devices/world.py); 0.1° is 6× the datasheet bound, 20× the world's;
- the stop scatter of a posture is 0.0002-0.0005° (1σ, encoder-seen and hidden repeatability of
  config/sim/world.toml; UP50N ±0.07 mm at ~2 m), so the +δ hop never reverses by chance;
- a 0.1° hop peaks at ~8°/s (triangular at 590°/s², config/sim/motion.toml), where a servo's
  overshoot at the stop is far below the lost motion, and takes ~0.03 s;
- it moves the flange by 3.5 mm at most (nominal model, the 617 approach postures of
  config/sim/programs.toml), well
  inside the 300 mm clearance of the interference zones: the approach posture lies in its
  posture's zones, and the zone plan counts it as part of that posture's stop.
"""

from __future__ import annotations

from drivers.errors import DeviceReportedError
from drivers.health import Health
from drivers.robot_motion.interface import RobotMotion
from drivers.robot_motion.registers import ALARM_POSTURE_NOT_TAUGHT, RobotStatus

APPROACH_OFFSET = 30000
LAST_APPROACHED = APPROACH_OFFSET - 1  # the highest posture number that has an approach
APPROACH_DELTA_DEG = 0.1  # via = posture - δ on every controller joint (see the docstring)


class ApproachNotTaught(DeviceReportedError):
    """The controller does not know a posture's approach posture (alarm 10 on the via)."""


def approach_posture(posture: int) -> int:
    """The approach posture of `posture` (1..29999); ValueError naming the number otherwise."""
    if not 1 <= posture <= LAST_APPROACHED:
        raise ValueError(
            f"posture {posture}: only postures 1..{LAST_APPROACHED} have an approach posture "
            f"({APPROACH_OFFSET + 1}..{APPROACH_OFFSET + LAST_APPROACHED} are the approaches)"
        )
    return posture + APPROACH_OFFSET


class ApproachMotion:
    """A `RobotMotion` whose `move_to(N)` moves to N's approach posture, then to N (each move
    within `timeout_s`); every other call goes to the wrapped motion unchanged."""

    def __init__(self, motion: RobotMotion) -> None:
        self.motion = motion
        self.name = motion.name

    @property
    def connected(self) -> bool:
        return self.motion.connected

    @property
    def reconnecting(self) -> bool:
        return self.motion.reconnecting

    @property
    def fault(self) -> tuple[int, str] | None:
        return self.motion.fault

    def health(self) -> Health:
        return self.motion.health()

    async def connect(self) -> None:
        await self.motion.connect()

    async def close(self) -> None:
        await self.motion.close()

    async def wait_connected(self, timeout_s: float) -> None:
        await self.motion.wait_connected(timeout_s)

    async def read_status(self) -> RobotStatus:
        return await self.motion.read_status()

    async def start_move(self, posture: int) -> RobotStatus:
        return await self.motion.start_move(posture)

    async def wait_in_position(self, posture: int, timeout_s: float) -> RobotStatus:
        return await self.motion.wait_in_position(posture, timeout_s)

    async def reset_alarm(self) -> RobotStatus:
        return await self.motion.reset_alarm()

    async def move_to(self, posture: int, timeout_s: float) -> RobotStatus:
        via = approach_posture(posture)
        try:
            await self.motion.move_to(via, timeout_s)
        except DeviceReportedError as exc:
            if exc.code != str(ALARM_POSTURE_NOT_TAUGHT):
                raise
            raise ApproachNotTaught(
                self.motion.name,
                exc.code,
                f"posture {posture}: its approach posture {via} is not taught on the "
                "controller (teach the programs' approach_postures, or set [motion] "
                "approach_postures = false in the station config to run without them)",
            ) from exc
        return await self.motion.move_to(posture, timeout_s)
