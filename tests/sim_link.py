"""Shared by the tests that talk MAVLink to the simulator over 127.0.0.1."""

import asyncio
import socket
import threading
import time

import numpy as np

from app.core.vehicle import NavigationLimits
from app.sim.mavlink_vehicle import MavlinkVehicle
from app.sim.simulator import Simulator
from app.sim.training import validation_mission
from app.sim.vehicle import TruthVehicle
from app.sim.wind import WindSettings


def free_port() -> int:
    """A UDP port on 127.0.0.1 that nothing is bound to now."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def validation_vehicle(
    port: int,
    *,
    sysid: int = 1,
    seed: int | None = None,
    speedup: float = 5.0,
    faults: tuple = (),
) -> MavlinkVehicle:
    """The simulated hexarotor flying the 42-waypoint validation mission, sending to ``port``.

    ``faults`` are :class:`app.sim.faults.Fault` objects injected into the flight.
    """
    sim = Simulator(
        validation_mission(),
        faults=list(faults),
        vehicle=TruthVehicle(),
        nav=NavigationLimits(),
        wind=WindSettings(),
        rng=np.random.default_rng(sysid if seed is None else seed),
    )
    return MavlinkVehicle(sim, url=f"udpout:127.0.0.1:{port}", sysid=sysid, speedup=speedup)


class VehicleRunner:
    """Ticks simulated vehicles in a background thread for the duration of a ``with``."""

    def __init__(self, vehicles: list[MavlinkVehicle]) -> None:
        self.vehicles = vehicles
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._loop, daemon=True)

    def _loop(self) -> None:
        while not self.stop.is_set():
            for v in self.vehicles:
                v.tick()
            time.sleep(0.005)

    def __enter__(self) -> "VehicleRunner":
        self.thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop.set()
        self.thread.join(5)
        for v in self.vehicles:
            v.close()


def wait_for(pred, timeout_s: float = 10.0):
    """Poll ``pred`` until it returns something truthy or the time is up; returns its value."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        value = pred()
        if value:
            return value
        time.sleep(0.05)
    return pred()


async def wait_until(pred, timeout_s: float, what: str) -> None:
    """Await until ``pred()`` is truthy; fail saying ``what`` was awaited after ``timeout_s``."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if pred():
            return
        await asyncio.sleep(0.05)
    raise AssertionError(f"timed out after {timeout_s:g} s waiting for {what}")


def run_async(coro):
    """``asyncio.run(coro)`` in a thread of its own.

    It works even when the calling thread already runs an event loop (Playwright's sync
    API, used by the browser tests in the same session, leaves one running).
    """
    box: dict = {}

    def target() -> None:
        try:
            box["value"] = asyncio.run(coro)
        except BaseException as exc:  # re-raised in the caller
            box["error"] = exc

    thread = threading.Thread(target=target, name="run-async")
    thread.start()
    thread.join()
    if "error" in box:
        raise box["error"]
    return box["value"]
