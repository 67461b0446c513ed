"""Hardware-in-the-loop fixtures: the simulated cell and the real drivers connected to it."""

from __future__ import annotations

import asyncio
from pathlib import Path
from typing import Any

from drivers.arm.serial_arm import SerialArm, SerialArmConfig
from drivers.camera.network_camera import NetworkCamera, NetworkCameraConfig
from drivers.modbus_tcp import ModbusTcpConfig
from drivers.robot_motion.client import ModbusRobotMotion, RobotMotionConfig
from drivers.serial_line.device import SerialPortConfig
from drivers.tracker.serial_tracker import SerialTracker, SerialTrackerConfig
from sim_devices.cell import SimCell
from station.calibration.instruments import Instruments
from station.calibration.procedure import Prompt

WORLD = Path(__file__).resolve().parents[2] / "config" / "sim" / "world.toml"


class CellOperator:
    """The sim operator in-process: carries out each prompt's action in the world, then acks."""

    def __init__(self, cell: SimCell) -> None:
        self.cell = cell
        self.prompts: list[Prompt] = []
        self._tasks: set[asyncio.Task[None]] = set()

    async def show(self, prompt: Prompt) -> None:
        self.prompts.append(prompt)
        if prompt.expects == "points":
            task = asyncio.get_running_loop().create_task(self.cell.act(prompt.action))
            self._tasks.add(task)
            task.add_done_callback(self._tasks.discard)

    async def wait_ack(self, prompt: Prompt, timeout_s: float) -> dict[str, Any]:
        await self.cell.act(prompt.action)
        return {"by": "sim operator"}


async def connect_instruments(cell: SimCell, robots: list[str]) -> Instruments:
    """Real drivers on the cell's endpoints, connected."""
    ep = cell.endpoints()
    tracker = SerialTracker(SerialTrackerConfig(port=SerialPortConfig(url=ep["tracker"]["url"])))
    arm = SerialArm(SerialArmConfig(port=SerialPortConfig(url=ep["arm"]["url"])))
    cameras = {
        r: NetworkCamera(
            NetworkCameraConfig(
                host="127.0.0.1", port=ep["robots"][r]["camera"]["port"], name=f"camera_{r}"
            )
        )
        for r in robots
    }
    motion = {
        r: ModbusRobotMotion(
            RobotMotionConfig(
                modbus=ModbusTcpConfig(port=ep["robots"][r]["motion"]["port"]), name=f"motion_{r}"
            )
        )
        for r in robots
    }
    for device in [tracker, arm, *cameras.values(), *motion.values()]:
        await device.connect()
    return Instruments(tracker=tracker, arm=arm, cameras=cameras, motion=motion)


async def close_instruments(ins: Instruments) -> None:
    for device in [ins.tracker, ins.arm, *ins.cameras.values(), *ins.motion.values()]:
        await device.close()
