"""The vision worker pool: `measure_feature` off the event loop, as many at once as there are
cores, so the four robots' images are measured in parallel and the loop only dispatches.

`kind="process"`: worker processes (started with `spawn`, never forked from the daemon's
threads), each with the station's sensor models loaded once by its initializer; an image goes
to a worker through a shared-memory slot (one per image in flight, reused; only its name
and shape are pickled). `kind="thread"`: threads of the daemon (OpenCV and numpy
release the GIL for part of the work only). The daemon uses threads: measured, they cost less
CPU and memory per image than processes for the same event-loop latency (docs/RESULTS.md,
daemon section); `bench/bench_daemon.py --pool` measures both.
"""

from __future__ import annotations

import asyncio
import multiprocessing
import os
from concurrent.futures import Executor, ProcessPoolExecutor, ThreadPoolExecutor
from multiprocessing.shared_memory import SharedMemory
from typing import Any, Literal

import numpy as np

from station.features import Feature
from station.geometry import fit_circle_2d
from station.measurement import measure_feature
from station.vision.sensor import SensorModel

PoolKind = Literal["process", "thread"]
_SENSORS: dict[str, SensorModel] = {}  # in a worker process: robot -> sensor model
_SLOTS: dict[str, SharedMemory] = {}  # in a worker process: the slots attached so far


def cores() -> int:
    """The cores this process may run on."""
    return len(os.sched_getaffinity(0))


def _load(sensors: dict[str, SensorModel]) -> None:
    """Worker initializer: the sensor models, OpenCV on one thread (the pool is the
    parallelism), the vision's imports done."""
    import cv2

    cv2.setNumThreads(1)
    _SENSORS.update(sensors)
    # the hole fit imports scipy.optimize on first use (~0.3 s): here, not on the first image
    angle = np.linspace(0.0, 2.0 * np.pi, 12, endpoint=False)
    fit_circle_2d(np.c_[np.cos(angle), np.sin(angle)])


def _slot(name: str) -> SharedMemory:
    shm = _SLOTS.get(name)
    if shm is None:
        # registers the name with the resource tracker the workers share with the daemon,
        # which has it already (a set); the daemon unlinks the slot at close
        shm = _SLOTS[name] = SharedMemory(name)
    return shm


def _measure(
    robot: str,
    image: str | np.ndarray,
    shape: tuple[int, ...],
    feature: Feature,
    H_w_s: np.ndarray,
    calibration: dict[str, Any] | None,
    sensor: SensorModel | None,
) -> dict[str, Any]:
    if isinstance(image, str):  # a shared-memory slot's name
        image = np.ndarray(shape, dtype=np.uint8, buffer=_slot(image).buf)
    model = _SENSORS[robot] if sensor is None else sensor
    return measure_feature(image, model, feature, H_w_s, calibration)


class VisionPool:
    """`measure(robot, image, feature, H_w_s, calibration)` on a worker; `workers` defaults to
    the cores."""

    def __init__(
        self, sensors: dict[str, SensorModel], kind: PoolKind = "process", workers: int = 0
    ) -> None:
        self.kind = kind
        self.workers = workers or cores()
        self._executor: Executor
        self._free: list[SharedMemory] = []  # process pool: slots not in use
        self._slots: list[SharedMemory] = []
        if kind == "process":
            self._executor = ProcessPoolExecutor(
                self.workers,
                mp_context=multiprocessing.get_context("spawn"),
                initializer=_load,
                initargs=(sensors,),
            )
        else:
            _SENSORS.update(sensors)
            self._executor = ThreadPoolExecutor(self.workers, thread_name_prefix="vision")

    def start(self) -> asyncio.Future[list[int]]:
        """Start every worker now (a process pool starts them on first use otherwise); the
        future is done when each has loaded (its result: the workers' process ids, or
        thread's)."""
        loop = asyncio.get_running_loop()
        started = [loop.run_in_executor(self._executor, os.getpid) for _ in range(self.workers)]
        return asyncio.gather(*started)

    async def measure(
        self,
        robot: str,
        image: np.ndarray,
        feature: Feature,
        H_w_s: np.ndarray,
        calibration: dict[str, Any] | None,
        sensor: SensorModel | None = None,
    ) -> dict[str, Any]:
        """`station.measurement.measure_feature` of one 8-bit image on a worker, with `sensor`
        (the robot's active sensor calibration; None: the model the pool was started with)."""
        loop = asyncio.get_running_loop()
        args = (feature, H_w_s, calibration, sensor)
        if self.kind == "thread":
            return await loop.run_in_executor(
                self._executor, _measure, robot, image, image.shape, *args
            )
        if image.dtype != np.uint8:
            raise ValueError(f"image: expected 8-bit pixels, got {image.dtype}")
        slot = self._take(image.nbytes)
        try:
            np.ndarray(image.shape, dtype=np.uint8, buffer=slot.buf)[...] = image
            return await loop.run_in_executor(
                self._executor, _measure, robot, slot.name, image.shape, *args
            )
        finally:
            self._free.append(slot)

    def _take(self, nbytes: int) -> SharedMemory:
        """A free slot of at least `nbytes` (a new one when none is free)."""
        for i, slot in enumerate(self._free):
            if slot.size >= nbytes:
                return self._free.pop(i)
        slot = SharedMemory(create=True, size=nbytes)
        self._slots.append(slot)
        return slot

    def close(self) -> None:
        self._executor.shutdown(wait=True, cancel_futures=True)
        for slot in self._slots:
            slot.close()
            slot.unlink()
        self._slots.clear()
        self._free.clear()
