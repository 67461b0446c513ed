"""`station-sim --config config/sim/world.toml`: the whole simulated cell in one process.

Starts every sim device (see `sim_devices.cell`), writes the endpoints JSON the daemon's sim
config reads (path printed; `--endpoints PATH`), and runs the sim operator: it follows the
daemon's operator prompts (`station.api` key `prompt`, and the open prompt of `status`, so that
one published before a restart or during a router outage is not missed), acts in the world and
acknowledges with the `ack` command (with `--no-ack` it acts but leaves the acknowledgement to
a person at the HMI, as the browser tests do). Fault injection: the queryable
`sim/<id>/control` takes `{"device": "tracker", "fault": "beam_broken", "on": true}` (devices:
tracker, arm, camera.<robot>, robot.<robot>, plc; faults as the sim devices name them, see
docs/protocols.md). The queryable `sim/<id>/zones` answers the cell's own zone check
(sim_devices/zone_watch.py): `{"violations": N, "stays": M, "log": [{"zone", "robots", "t"}]}`,
N the times two robots were in one shared zone at once, M the stays of a robot in a zone so far.
Stops cleanly on SIGINT/SIGTERM.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import logging
import signal
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import zenoh

from sim_devices.cell import SimCell, load_programs, previous_ports, vin
from sim_devices.socketcand_server import CAN_ERR_BUSOFF
from sim_devices.world import World, WorldError
from sim_devices.world_config import load_world_config
from station.api.keys import StationKeys
from station.api.models import AckCommand
from station.config import ConfigError, load_station_config
from station.zenoh_session import DEFAULT_ROUTER, open_session

log = logging.getLogger("station-sim")
CATCH_UP_S = 1.0  # how often the sim operator looks at the prompt `status` shows open


class SimOperator:
    """Answers the daemon's prompts by acting in the simulated world."""

    def __init__(
        self,
        cell: SimCell,
        session: zenoh.Session,
        station_id: str,
        loop: asyncio.AbstractEventLoop,
        ack: bool = True,
    ) -> None:
        self.cell, self.session, self.loop, self.ack = cell, session, loop, ack
        self.keys = StationKeys(station_id)
        self.handled = 0
        self._seen: set[tuple[str, int, int]] = set()  # (run_id, seq, attempt) of those taken
        self._queue: asyncio.Queue[dict[str, Any]] = asyncio.Queue()
        self._sub = session.declare_subscriber(self.keys.prompt, self._on_prompt)
        self._tasks = [loop.create_task(self._run()), loop.create_task(self._catch_up())]

    def _on_prompt(self, sample: zenoh.Sample) -> None:
        try:
            prompt = json.loads(sample.payload.to_string())
        except (ValueError, UnicodeDecodeError):
            log.warning("sim operator: unreadable prompt")
            return
        self.loop.call_soon_threadsafe(self._take, prompt)

    async def _catch_up(self) -> None:
        """Every CATCH_UP_S, the prompt `status` shows open: one published before this sim
        started (a restart) or while the router was down is taken up, as an operator would
        read it off the HMI."""
        while True:
            await asyncio.sleep(CATCH_UP_S)
            status = await asyncio.to_thread(self._status)
            prompt = status.get("prompt") if status else None
            if isinstance(prompt, dict):
                self._take(prompt)

    def _status(self) -> dict[str, Any] | None:
        for reply in self.session.get(self.keys.command("status"), timeout=5.0):
            if reply.ok is not None:
                return json.loads(reply.ok.payload.to_string())
        return None

    def _take(self, prompt: dict[str, Any]) -> None:
        key = _prompt_key(prompt)
        if key not in self._seen:
            self._seen.add(key)
            self._queue.put_nowait(prompt)

    async def _run(self) -> None:
        while True:
            prompt = await self._queue.get()
            try:
                await self.cell.act(prompt["action"])
            except Exception as exc:  # a bad action is the daemon's bug: log, do not ack
                log.error("sim operator cannot do %s: %s", prompt.get("action"), exc)
                continue
            self.handled += 1
            if self.ack and prompt.get("expects") == "ack":
                ack = AckCommand(run_id=prompt["run_id"], seq=prompt["seq"], note="sim operator")
                payload = ack.model_dump_json()
                if not await asyncio.to_thread(self._ack, payload):  # lost (router down):
                    self._seen.discard(_prompt_key(prompt))  # the catch-up takes it again

    def _ack(self, payload: str) -> bool:
        """Send the ack; True when the daemon answered (accepted or refused)."""
        for reply in self.session.get(self.keys.command("ack"), payload=payload, timeout=10.0):
            if reply.ok is None:
                log.warning("sim operator: ack failed: %s", reply.err.payload.to_string())
                return False
            return True
        log.warning("sim operator: ack got no answer")
        return False

    def close(self) -> None:
        for task in self._tasks:
            task.cancel()
        self._sub.undeclare()


def _prompt_key(prompt: dict[str, Any]) -> tuple[str, int, int]:
    return str(prompt.get("run_id")), int(prompt.get("seq", 0)), int(prompt.get("attempt", 1))


def fault_target(cell: SimCell, device: str) -> Any:
    """The `faults` switchboard of a sim device by name."""
    kind, _, robot = device.partition(".")
    if kind == "tracker":
        return cell.tracker.faults
    if kind == "arm":
        return cell.arm.faults
    if kind == "camera":
        return cell.cameras[robot].faults
    raise KeyError(device)


async def set_offline(cell: SimCell, request: dict[str, Any]) -> dict[str, Any]:
    """Fault `{"device": "robot.<robot>", "fault": "offline", "on": true}`: the robot's Modbus
    server and its camera stop listening and drop their connections (a lost link, as a powered
    down controller); `"on": false` serves them again on the same ports."""
    device, on = str(request.get("device")), bool(request.get("on", True))
    kind, _, robot = device.partition(".")
    if kind != "robot" or robot not in cell.robots:
        raise KeyError(f"{device}.offline")
    modbus, camera = cell.robots[robot].modbus, cell.cameras[robot]
    if on:
        await modbus.stop()
        await camera.stop()
    else:
        await modbus.start()
        await camera.start()
    return {"ok": True, "device": device, "fault": "offline", "on": on}


async def set_unplugged(cell: SimCell, request: dict[str, Any]) -> dict[str, Any]:
    """Fault `{"device": "tracker"|"arm", "fault": "unplugged", "on": true}`: the serial port
    goes away (the pty closed and its link removed, as a pulled USB adapter); `"on": false`
    plugs it in again (a new pty under the same link path)."""
    device, on = str(request.get("device")), bool(request.get("on", True))
    port = cell.serial_ports[device]
    if on:
        await port.stop()
    else:
        await port.start()
    return {"ok": True, "device": device, "fault": "unplugged", "on": on}


ASYNC_CONTROLS = {"offline": set_offline, "unplugged": set_unplugged}  # run on the sim's loop
GARBAGE = b"\x00\xff#\x13noise\xfe$*\r\n\x80"
"""What the `garbage` fault sends before every reply: bytes no frame can start with, a NUL,
non-ASCII, a frame start without a checksum, a line end."""


def _can_channel(cell: SimCell, robot: str) -> str:
    return f"can{list(cell.robots).index(robot)}"


def apply_control(cell: SimCell, request: dict[str, Any]) -> dict[str, Any]:
    """One fault switch: `{"device", "fault", "on"}` (or robot/plc actions); returns the reply."""
    device, fault, on = request.get("device"), request.get("fault"), request.get("on", True)
    kind, _, robot = str(device).partition(".")
    if kind == "robot" and robot in cell.robots:
        ctrl = cell.robots[robot]
        if fault == "can_silent":
            ctrl.set_can_silent(bool(on))
        elif fault == "modbus_silent":
            ctrl.modbus.set_silent(bool(on))
        elif fault == "modbus_drop":
            ctrl.modbus.drop_connections()
        elif fault == "alarm":
            ctrl.inject_alarm(int(on))
        elif fault == "can_stale":
            ctrl.set_can_stale(bool(on))
        elif fault == "can_bus_off":  # an error frame with the bus-off class, then silence
            assert cell.can is not None
            if on:
                cell.can.publish_error(_can_channel(cell, robot), CAN_ERR_BUSOFF)
            ctrl.set_can_silent(bool(on))
        elif fault == "drive_fault":  # axis `on` (1..6) faults (EMCY 0x2310: overcurrent)
            ctrl.inject_drive_fault(int(on), 0x2310)
        elif fault == "frozen":  # controller cycle stops, Modbus answers frozen status
            ctrl.set_cycle_frozen(bool(on))
        elif fault == "modbus_exception":  # every request refused with code `on` (0: off)
            ctrl.modbus.set_exception(int(on))
        else:
            raise KeyError(f"{device}.{fault}")
    elif kind == "plc":
        if fault == "fault_code":
            cell.plc.inject_fault(int(on))
        elif fault == "modbus_drop":
            cell.plc.modbus.drop_connections()
        elif fault == "modbus_silent":
            cell.plc.modbus.set_silent(bool(on))
        elif fault == "modbus_exception":
            cell.plc.modbus.set_exception(int(on))
        else:
            raise KeyError(f"{device}.{fault}")
    else:
        faults = fault_target(cell, str(device))
        if not hasattr(faults, str(fault)):
            raise KeyError(f"{device}.{fault}")
        if fault == "bad_header" and on not in ("magic", "version", "length", "", False):
            raise KeyError(f"{device}.bad_header: {on!r} (magic, version, length or false)")
        if fault == "bad_header":
            on = on or ""
        if fault == "garbage":  # bytes: true sends GARBAGE, a string its latin-1 bytes
            on = GARBAGE if on is True else str(on or "").encode("latin-1")
            faults.garbage = on
            return {"ok": True, "device": device, "fault": fault, "on": bool(on)}
        setattr(faults, str(fault), on)
    return {"ok": True, "device": device, "fault": fault, "on": on}


def next_bodies(counter: Path, n: int) -> list[str]:
    """The next n VINs of the simulated line: numbering goes on from the last run's (kept in
    `counter`), so a restarted sim does not present body ids the station has measured already."""
    try:
        last = int(counter.read_text().strip())
    except (OSError, ValueError):
        last = 0
    counter.parent.mkdir(parents=True, exist_ok=True)
    counter.write_text(f"{last + n}\n")
    return [vin(i) for i in range(last + 1, last + n + 1)]


async def run(args: argparse.Namespace) -> int:
    world_file = Path(args.config).resolve()  # noqa: ASYNC240 - once at start-up, before any device runs
    world = load_world_config(world_file)
    station = load_station_config(world_file.parent / world.station_config)
    endpoints = (
        Path(args.endpoints)
        if args.endpoints
        else (world_file.parent / world.station_config).parent / station.devices.endpoints_file
    )
    try:
        session = open_session(connect=[args.connect])
    except zenoh.ZError as exc:
        print(
            f"station-sim: cannot open the Zenoh session to {args.connect}: {exc}", file=sys.stderr
        )
        return 1
    bodies = next_bodies(endpoints.parent / "sim-run" / "last_vin.txt", args.bodies)
    if args.same_body:  # one body brought back to the station (a reproducibility study)
        bodies = bodies[:1] * args.bodies
    try:  # serve on the ports of the previous run where they are free (a restart of the sim)
        ports = previous_ports(json.loads(endpoints.read_text()))
    except (OSError, ValueError):
        ports = {}
    cell = SimCell(
        world_file,
        endpoints.parent / "sim-run",
        args.time_scale,
        bodies,
        ports=ports,
        plc_watchdog_s=args.plc_watchdog,
    )
    await cell.start()
    for fault in world.faults:
        log.warning("fault from config: %s", apply_control(cell, fault.model_dump()))
    endpoints.parent.mkdir(parents=True, exist_ok=True)
    endpoints.write_text(json.dumps(cell.endpoints(), indent=2) + "\n")
    print(f"station-sim: endpoints written to {endpoints}", flush=True)
    loop = asyncio.get_running_loop()
    operator = SimOperator(cell, session, station.station.id, loop, ack=not args.no_ack)

    def on_control(query: zenoh.Query) -> None:
        try:
            request = json.loads(query.payload.to_string())
            if request.get("fault") in ASYNC_CONTROLS:  # servers stop and start on the loop
                act = ASYNC_CONTROLS[request["fault"]]
                done = asyncio.run_coroutine_threadsafe(act(cell, request), loop)
                reply = done.result(timeout=10.0)
            else:
                reply = apply_control(cell, request)
        except (KeyError, ValueError, TypeError, AttributeError) as exc:
            reply = {"ok": False, "error": f"control: unknown device or fault: {exc}"}
        query.reply(str(query.key_expr), json.dumps(reply))

    control = session.declare_queryable(f"sim/{station.station.id}/control", on_control)

    def zones_now() -> dict[str, Any]:
        watch = cell.zone_watch
        watch.check(time.monotonic())
        return {"violations": watch.violations, "stays": watch.stays, "log": watch.log}

    def on_zones(query: zenoh.Query) -> None:
        async def read() -> dict[str, Any]:
            return zones_now()  # on the loop: the watch is the loop's

        reply = asyncio.run_coroutine_threadsafe(read(), loop).result(timeout=10.0)
        query.reply(str(query.key_expr), json.dumps(reply))

    zones = session.declare_queryable(f"sim/{station.station.id}/zones", on_zones)
    log.info("serving: %s", json.dumps(cell.endpoints()))
    stop = asyncio.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):
        loop.add_signal_handler(sig, stop.set)
    await stop.wait()
    log.info("stopping (sim operator handled %d prompts)", operator.handled)
    control.undeclare()
    zones.undeclare()
    operator.close()
    session.close()
    await cell.stop()
    return 0


def check(world_file: Path) -> int:
    """`--check`: build the world and load the robot programs, as a start would."""
    try:
        world = World.from_file(world_file)
        load_station_config(world_file.resolve().parent / world.config.station_config)
        load_programs(world_file.parent / "programs.toml")
    except ConfigError as exc:
        print("\n".join(exc.errors))
        return 1
    except WorldError as exc:
        print(f"{world_file}: {exc}")
        return 1
    print("OK")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="station-sim", description=__doc__.split("\n")[0])
    parser.add_argument("--config", required=True, help="world file (config/sim/world.toml)")
    parser.add_argument(
        "--endpoints",
        help="where to write the endpoints JSON (default: the "
        "station config's devices.endpoints_file)",
    )
    parser.add_argument("--connect", default=DEFAULT_ROUTER, help="Zenoh router endpoint")
    parser.add_argument(
        "--time-scale",
        type=float,
        default=1.0,
        help="multiply every simulated duration (0.01: 100x faster)",
    )
    parser.add_argument("--bodies", type=int, default=3, help="bodies the sim PLC presents")
    parser.add_argument(
        "--same-body",
        action="store_true",
        help="present the first body --bodies times (re-clamped each time: reproducibility)",
    )
    parser.add_argument(
        "--plc-watchdog",
        type=float,
        default=1.0,
        metavar="S",
        help="the PLC faults a BUSY station whose heartbeat stops for S s (1.0; real time)",
    )
    parser.add_argument(
        "--no-ack",
        action="store_true",
        help="the sim operator acts on each prompt but does not acknowledge it (a person does)",
    )
    parser.add_argument("--log-level", default="INFO")
    parser.add_argument(
        "--check",
        action="store_true",
        help="only check the world config and what it names (print OK or the errors), then exit",
    )
    args = parser.parse_args(argv)
    if args.check:
        return check(Path(args.config))
    logging.basicConfig(
        level=args.log_level.upper(), format="%(asctime)s %(levelname)s %(name)s: %(message)s"
    )
    logging.getLogger("can.interfaces.socketcand").setLevel(logging.ERROR)
    try:
        return asyncio.run(run(args))
    except ConfigError as exc:
        print("\n".join(exc.errors), file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
