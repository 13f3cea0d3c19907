"""One live vehicle: a MAVSDK link (or a recorded log) feeding a :class:`LiveEstimator`.

:class:`VehicleSession` runs on an asyncio loop and never blocks it:

* **Link.** :class:`MavsdkLink` owns one ``Mavsdk`` instance per vehicle (MAVSDK merges
  systems with the same id silently, so vehicles never share one). It listens on the
  vehicle's URL (``udpin://127.0.0.1:PORT``; ``udpin://0.0.0.0`` only when
  ``allow_all_interfaces``), waits for the autopilot with ``first_autopilot_async``,
  subscribes to the few MAVLink messages it needs through ``MavlinkDirect`` and sets their
  rates. MAVSDK's callbacks only decode, assemble a sample
  (:class:`~app.vehicles.telemetry.TelemetryAssembler`) and hand it over through a bounded
  drop-oldest :class:`~app.vehicles.bridge.ThreadBridge`: MAVSDK queues callbacks without
  bound, so a slow callback would grow its queue forever.
* **Mission.** Downloaded when the autopilot appears, when MAVSDK reports it changed, when
  the item count in ``MISSION_CURRENT`` changes and when the link comes back.
* **Heartbeat.** Its age is tracked; after ``stale_after_s`` (2 s; heartbeats come at
  1 Hz) the link is ``"stale"`` and an estimate says so at once. MAVSDK keeps listening,
  so when the vehicle comes back the same estimator resumes: nothing restarts.
* **Gaps.** No sample for ``gap_after_s`` (0.5 s), NaNs, or samples dropped
  by the bridge: estimates go on from the current state (the EKF predicts through, Eq.
  (24)) and carry ``degraded`` with the reason.
* **Shutdown.** ``task.cancel()`` cannot interrupt a blocking MAVSDK call, so everything
  is cancelled through MAVSDK (``cancel_first_autopilot``, ``cancel_mission_download``,
  then waiting for the download callback) before ``destroy()``, in a worker thread.

:class:`RecordPlayer` feeds a recorded flight (:class:`app.core.record.FlightRecord`)
through the same path at real or accelerated time, for demos and tests.

Estimates go to ``on_estimate`` at ``estimate_rate_hz`` (>= 2 Hz) and at every mission-item
or link-state change; every sample fed goes to ``on_sample`` with its index, so a
recorder can store exactly what the estimator saw.
"""

from __future__ import annotations

import asyncio
import dataclasses
import ipaddress
import json
import logging
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from app.core.mission import commands as cmd
from app.core.mission.model import HomePosition, Mission, MissionItem
from app.core.mission.parse import MissionError, mission_from_items
from app.core.record import FlightRecord
from app.core.vehicle import VehicleProfile
from app.vehicles.bridge import ThreadBridge
from app.vehicles.estimate import PX4_SEQ_OFFSET, LinkState, LiveEstimator, LivePack
from app.vehicles.telemetry import Sample, TelemetryAssembler

log = logging.getLogger(__name__)

MESSAGES = (
    "HEARTBEAT",
    "LOCAL_POSITION_NED",
    "BATTERY_STATUS",
    "VFR_HUD",
    "MISSION_CURRENT",
    "GLOBAL_POSITION_INT",
    "EXTENDED_SYS_STATE",
    "HOME_POSITION",
)
_GLOBAL_FRAMES = frozenset(
    {
        cmd.FRAME_GLOBAL,
        cmd.FRAME_GLOBAL_RELATIVE_ALT,
        cmd.FRAME_GLOBAL_INT,
        cmd.FRAME_GLOBAL_RELATIVE_ALT_INT,
        cmd.FRAME_GLOBAL_TERRAIN_ALT,
        cmd.FRAME_GLOBAL_TERRAIN_ALT_INT,
    }
)


class VehicleLinkError(RuntimeError):
    """The vehicle link cannot be opened, or did not answer within the time allowed."""


class LinkCapacityError(VehicleLinkError):
    """This process holds :data:`MAX_MAVLINK_LINKS` MAVSDK links already."""


MAX_MAVLINK_LINKS = 32
"""MAVSDK links one process may hold. MAVSDK gives each connection one of the MAVLink C
library's ``MAVLINK_COMM_NUM_BUFFERS`` (32) parser channels, for the whole process; the
33rd connection is given channel 0 of another ("Could not get a MAVLink channel, using
default 0"), the two interleave their bytes in one parser, packets are lost (bench_live at
40 vehicles: 7.6 of 10 samples/s reached the estimators) and the process can crash when
they are destroyed (``double free or corruption``). So a link beyond it is refused, with
what to do instead: another server process with ``REDIS_URL`` set."""

_links_lock = threading.Lock()
_links_open = 0


def check_link_capacity(url: str, *, freed: int = 0) -> None:
    """Raise :class:`LinkCapacityError` if no MAVSDK link is left for ``url``.

    ``freed``: links that will be closed first (a vehicle connected again). A URL shared
    by system id (:func:`split_system_id`) that is open already needs no new link.
    """
    base, system_id = split_system_id(url)
    if system_id is not None and base in _shared:
        return
    if _links_open - freed >= MAX_MAVLINK_LINKS:
        raise LinkCapacityError(
            f"cannot open {url}: this server process holds {_links_open} MAVLink links, "
            f"MAVSDK's limit per process ({MAX_MAVLINK_LINKS} parser channels); "
            "disconnect a vehicle, or run another server process with REDIS_URL set "
            "and connect the vehicle there"
        )


def _take_link_slot(url: str) -> None:
    global _links_open
    with _links_lock:
        check_link_capacity(url)
        _links_open += 1


def _give_link_slot() -> None:
    global _links_open
    with _links_lock:
        _links_open = max(0, _links_open - 1)


def mavlink_links_open() -> int:
    """MAVSDK links this process holds now (at most :data:`MAX_MAVLINK_LINKS`)."""
    return _links_open


def split_system_id(url: str) -> tuple[str, int | None]:
    """``udpin://HOST:PORT?sysid=N`` -> (``udpin://HOST:PORT``, N); without it, ``None``.

    With a system id, the vehicle shares its URL with others of other ids (behind a
    MAVLink router): one MAVSDK instance and one link for all of them.

    Raises
    ------
    ValueError
        A query other than ``sysid=N`` with N in 1..255.
    """
    base, sep, query = url.partition("?")
    if not sep:
        return url, None
    key, _, value = query.partition("=")
    if key != "sysid" or not value.isdigit() or not 1 <= int(value) <= 255:
        raise ValueError(f"URL {url!r}: the only option is ?sysid=N, N in 1..255")
    return base, int(value)


def check_vehicle_url(url: str, *, allow_all_interfaces: bool = False) -> str:
    """Accept ``udpin://HOST:PORT`` with HOST a loopback address (``0.0.0.0`` if allowed).

    ``udpin://0.0.0.0`` listens on every interface of the machine, so it is refused
    unless the operator allowed it (setting ``LIVE_ALLOW_ALL_INTERFACES``).

    Raises
    ------
    ValueError
        Any other scheme, host or port, saying what is accepted.
    """
    base, _ = split_system_id(url)
    scheme, sep, rest = base.partition("://")
    host, _, port = rest.rpartition(":")
    if not sep or scheme != "udpin" or not host or not port.isdigit():
        raise ValueError(f"URL {url!r}: expected udpin://127.0.0.1:PORT")
    if not 0 < int(port) < 65536:
        raise ValueError(f"URL {url!r}: port out of range")
    if host == "0.0.0.0":
        if not allow_all_interfaces:
            raise ValueError(
                f"URL {url!r}: udpin://0.0.0.0 listens on every interface; use "
                "udpin://127.0.0.1:PORT, or allow all interfaces explicitly"
            )
        return url
    if host != "localhost":
        try:
            loopback = ipaddress.ip_address(host.strip("[]")).is_loopback
        except ValueError:
            loopback = False
        if not loopback:
            raise ValueError(
                f"URL {url!r}: only loopback vehicles are allowed (udpin://127.0.0.1:PORT)"
            )
    return url


def mission_item_from_raw(raw: Any) -> MissionItem:
    """A MAVSDK ``MissionRaw.MissionItem`` as a :class:`MissionItem` (PX4 ``seq`` + 1).

    Global frames carry latitude/longitude as degrees * 1e7 (MISSION_ITEM_INT); the
    altitude ``z`` stays in the item's own frame, as :func:`mission_from_items` expects.
    """
    frame = int(raw.frame)
    scale = 1e-7 if frame in _GLOBAL_FRAMES else 1.0
    return MissionItem(
        source_index=int(raw.seq) + PX4_SEQ_OFFSET,
        command=int(raw.command),
        frame=frame,
        params=(float(raw.param1), float(raw.param2), float(raw.param3), float(raw.param4)),
        lat_deg=float(raw.x) * scale,
        lon_deg=float(raw.y) * scale,
        alt_rel_m=float(raw.z),
        autocontinue=bool(raw.autocontinue),
    )


_logging_routed = False
_mavsdk_log = logging.getLogger("mavsdk")


def route_mavsdk_logging() -> None:
    """Send MAVSDK's own log lines to the ``mavsdk`` Python logger (once per process)."""
    global _logging_routed
    if _logging_routed:
        return
    from mavsdk import LogLevel, log_subscribe

    levels = {
        LogLevel.DEBUG: logging.DEBUG,
        LogLevel.INFO: logging.INFO,
        LogLevel.WARN: logging.WARNING,
        LogLevel.ERROR: logging.ERROR,
    }

    def on_log(level: Any, message: str, _file: str | None, _line: int) -> bool:
        _mavsdk_log.log(levels.get(level, logging.INFO), "%s", message)
        return True  # suppress MAVSDK's own printing to stdout

    log_subscribe(on_log)
    _logging_routed = True


@dataclass(frozen=True)
class SessionSettings:
    """Rates and limits of a session.

    Attributes
    ----------
    telemetry_rate_hz : float
        Rate asked of the vehicle for position/velocity and battery (wall clock).
    estimate_rate_hz : float
        Estimates per wall second (plus one at every item or link change).
    stale_after_s : float
        Heartbeat age (wall s) after which the link is stale.
    gap_after_s : float
        Wall seconds without a sample before estimates are marked degraded.
    queue_size : int
        Samples the thread-to-asyncio bridge holds (oldest dropped beyond).
    mission_timeout_s : float
        Bound on one mission download (retried while the link lives).
    allow_all_interfaces : bool
        Accept ``udpin://0.0.0.0:PORT``.
    """

    telemetry_rate_hz: float = 10.0
    estimate_rate_hz: float = 2.0
    stale_after_s: float = 2.0
    gap_after_s: float = 0.5
    queue_size: int = 256
    mission_timeout_s: float = 15.0
    allow_all_interfaces: bool = False

    def __post_init__(self) -> None:
        for name in ("telemetry_rate_hz", "estimate_rate_hz", "stale_after_s", "gap_after_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be positive, got {value!r}")


class _SharedConnection:
    """One MAVSDK instance for a URL that vehicles of distinct system ids share.

    Behind a MAVLink router every vehicle arrives on one port; MAVSDK tells them apart by
    system id, and the whole fleet then costs one link (:data:`MAX_MAVLINK_LINKS`) and one
    set of MAVSDK threads. :func:`_acquire_shared` / :func:`_release_shared` count its
    users; the last one destroys it.
    """

    def __init__(self, url: str, mav: Any) -> None:
        self.url = url
        self.mav = mav
        self.users = 0
        self._lock = threading.Lock()
        self._waiters: dict[int, Callable[[Any], None]] = {}
        self._claimed: set[int] = set()  # system ids a session holds (waiting or attached)
        self._new_system = mav.subscribe_on_new_system(lambda _ud: self._match())

    def wait_for(self, system_id: int, callback: Callable[[Any], None]) -> None:
        """``callback(system)`` once, on a MAVSDK or this thread, when ``system_id`` is seen."""
        with self._lock:
            if system_id in self._claimed:
                raise VehicleLinkError(
                    f"system {system_id} on {self.url} is another vehicle's session already"
                )
            self._claimed.add(system_id)
            self._waiters[system_id] = callback
        self._match()

    def cancel(self, system_id: int) -> None:
        with self._lock:
            self._waiters.pop(system_id, None)
            self._claimed.discard(system_id)

    def _match(self) -> None:
        with self._lock:
            if not self._waiters:
                return
            found = []
            for system in self.mav.get_systems():
                callback = self._waiters.pop(system.get_system_id(), None)
                if callback is not None:
                    found.append((callback, system))
        for callback, system in found:
            callback(system)

    def destroy(self) -> None:
        self.mav.unsubscribe_on_new_system(self._new_system)
        _close_mavsdk(self.mav)


_shared_lock = threading.Lock()
_shared: dict[str, _SharedConnection] = {}
# Ports a session without a system id holds alone: a vehicle of another id behind a router
# on the same port cannot share them (and a sysid-less session cannot take a shared one).
_alone: set[str] = set()


def _open_mavsdk(url: str) -> Any:
    """A ground-station MAVSDK instance listening on ``url``, holding one link slot."""
    from mavsdk import ComponentType, Configuration, Mavsdk

    _take_link_slot(url)
    mav = None
    try:
        mav = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
        result = mav.add_any_connection(url)
        if getattr(result, "name", "SUCCESS") != "SUCCESS":
            raise VehicleLinkError(f"cannot listen on {url}: {result.name}")
    except BaseException:
        if mav is not None:
            mav.destroy()
        _give_link_slot()
        raise
    return mav


def _close_mavsdk(mav: Any) -> None:
    mav.destroy()
    _give_link_slot()


def _acquire_shared(url: str) -> _SharedConnection:
    with _shared_lock:
        if url in _alone:
            raise VehicleLinkError(
                f"{url} is held by a vehicle connected without a system id: connect that one "
                "with ?sysid=N too to share the port"
            )
        conn = _shared.get(url)
        if conn is None:
            conn = _SharedConnection(url, _open_mavsdk(url))
            _shared[url] = conn
        conn.users += 1
        return conn


def _release_shared(conn: _SharedConnection) -> None:
    with _shared_lock:
        conn.users -= 1
        if conn.users > 0:
            return
        del _shared[conn.url]
    conn.destroy()


class MavsdkLink:
    """MAVSDK for one vehicle; callbacks on MAVSDK threads, events posted to the loop.

    ``on_event(kind, payload)`` runs on the loop for ``"system"``, ``"mission"`` (result
    name, raw items) and ``"mission_changed"``.
    """

    def __init__(
        self,
        url: str,
        *,
        loop: asyncio.AbstractEventLoop,
        bridge: ThreadBridge[Sample],
        on_event: Callable[[str, Any], None],
        rate_hz: float,
    ) -> None:
        self.url = url
        # a system id: the URL is shared with other vehicles (one MAVSDK instance)
        self.listen_url, self.system_id = split_system_id(url)
        self._shared: _SharedConnection | None = None
        self.loop = loop
        self.bridge = bridge
        self.on_event = on_event
        self.rate_hz = rate_hz
        self.assembler = TelemetryAssembler()
        self.last_heartbeat: float | None = None
        self.home: HomePosition | None = None
        self._mav: Any = None
        self._wait: Any = None
        self._system: Any = None
        self._direct: Any = None
        self._tel: Any = None
        self._mraw: Any = None
        self._download_done: threading.Event | None = None
        self._lock = threading.Lock()
        self._closed = False

    def _post(self, kind: str, payload: Any = None) -> None:
        try:
            self.loop.call_soon_threadsafe(self.on_event, kind, payload)
        except RuntimeError:  # loop closed during shutdown
            pass

    def open(self) -> None:
        """Listen on the URL and wait for the autopilot without blocking (thread-safe)."""
        route_mavsdk_logging()
        if self.system_id is not None:
            conn = _acquire_shared(self.listen_url)
            self._shared = conn
            try:
                conn.wait_for(self.system_id, self._on_system)
            except BaseException:
                self._shared = None
                _release_shared(conn)
                raise
            return
        with _shared_lock:
            if self.url in _shared or self.url in _alone:
                held = "vehicles share it by system id" if self.url in _shared else "in use"
                raise VehicleLinkError(
                    f"{self.url} is {held}: connect with ?sysid=N (the vehicle's MAVLink "
                    "system id) to monitor one vehicle behind a router"
                )
            _alone.add(self.url)
        try:
            self._mav = _open_mavsdk(self.url)
        except BaseException:
            with _shared_lock:
                _alone.discard(self.url)
            raise
        self._wait = self._mav.first_autopilot_async(-1.0, self._on_system)

    def _on_system(self, system: Any) -> None:
        if system is not None:
            # MAVSDK found the system from its HEARTBEAT: the vehicle is heard now (the
            # HEARTBEAT subscription only starts at attach, up to a second later)
            self.last_heartbeat = time.monotonic()
            self._post("system", system)

    def attach(self, system: Any) -> None:
        """Subscribe to the messages and ask for the rates (blocking calls: run in a thread)."""
        from mavsdk.plugins.mavlink_direct import MavlinkDirect
        from mavsdk.plugins.mission_raw import MissionRaw
        from mavsdk.plugins.telemetry import Telemetry

        with self._lock:
            if self._closed or self._system is not None:
                return
            self._system = system
            self._direct = MavlinkDirect(system)
            self._mraw = MissionRaw(system)
            self._tel = Telemetry(system)
        for name in MESSAGES:
            self._direct.subscribe_message(name, self._on_message)
        self._mraw.subscribe_mission_changed(lambda *_: self._post("mission_changed"))
        # Best effort: a vehicle that refuses keeps its own rates (samples follow them).
        ignore = self._ignore
        self._tel.set_rate_position_velocity_ned_async(self.rate_hz, ignore)
        self._tel.set_rate_battery_async(self.rate_hz, ignore)
        self._tel.set_rate_fixedwing_metrics_async(min(self.rate_hz, 5.0), ignore)

    @staticmethod
    def _ignore(*_args: Any) -> None:
        return None

    def _on_message(self, msg: Any, _user: Any) -> None:
        name = msg.message_name
        if name == "HEARTBEAT":
            self.last_heartbeat = time.monotonic()  # then to the assembler: the armed flag
        try:
            fields = json.loads(msg.fields_json)
        except ValueError:
            return
        if name == "HOME_POSITION":
            lat, lon = fields.get("latitude", 0), fields.get("longitude", 0)
            if (lat, lon) != (0, 0):
                self.home = HomePosition(lat * 1e-7, lon * 1e-7, fields.get("altitude", 0) / 1e3)
            return
        total = self.assembler.mission_total
        sample = self.assembler.on_message(name, fields)
        if name == "MISSION_CURRENT" and total and self.assembler.mission_total != total:
            self._post("mission_changed")
        if sample is not None:
            self.bridge.put(sample)

    def download_mission(self) -> None:
        """Start a download; the result comes back as a ``"mission"`` event."""
        with self._lock:
            if self._closed or self._mraw is None or self._download_done is not None:
                return
            done = self._download_done = threading.Event()

        def on_done(result: Any, items: Any, _user: Any) -> None:
            with self._lock:
                self._download_done = None
            done.set()
            self._post("mission", (getattr(result, "name", str(result)), items))

        self._mraw.download_mission_async(on_done)

    def cancel_download(self) -> None:
        """Cancel a running download through MAVSDK (the callback still reports it)."""
        mraw = self._mraw
        if mraw is not None and self._download_done is not None:
            try:
                mraw.cancel_mission_download()
            except Exception as exc:  # MAVSDK raises its own error types
                log.debug("cancel_mission_download on %s: %s", self.url, exc)

    def close(self, timeout_s: float = 5.0) -> None:
        """Cancel everything through MAVSDK, wait for it, then destroy (blocking; idempotent)."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
            done = self._download_done
        self.bridge.close()
        shared = self._shared
        if shared is not None:
            assert self.system_id is not None
            shared.cancel(self.system_id)
        elif self._mav is None:
            return
        if self._wait is not None:
            self._mav.cancel_first_autopilot(self._wait)  # returns once the callback cannot run
        if done is not None:
            self.cancel_download()
            if not done.wait(timeout_s):
                log.warning("mission download on %s did not end after cancel", self.url)
        for plugin in (self._direct, self._tel, self._mraw):
            if plugin is not None:
                plugin.destroy()
        if self._system is not None:
            self._system.destroy()
        if shared is not None:
            self._shared = None
            _release_shared(shared)
            return
        _close_mavsdk(self._mav)
        self._mav = None
        with _shared_lock:
            _alone.discard(self.url)


def record_samples(r: FlightRecord) -> list[Sample]:
    """A recorded flight as the samples a live link would have given (gaps held)."""
    t = r["time_s"]
    volt, cur = r["voltage_v"], r["current_a"]
    vmask, cmask = r.valid.get("voltage_v"), r.valid.get("current_a")
    # a record without the armed flag: armed throughout (the flight never "ends" early)
    armed = r["armed"] if "armed" in r.data else np.ones(len(r))
    out = []
    last_v = (0.0, 0.0)
    last_p = math.nan
    for k in range(len(r)):
        why = []
        vv, vh = float(r["v_v_mps"][k]), float(r["v_h_mps"][k])
        if math.isfinite(vv) and math.isfinite(vh):
            last_v = (vv, vh)
        else:
            vv, vh = last_v
            why.append("velocity unknown, held")
        valid = math.isfinite(volt[k]) and math.isfinite(cur[k]) and volt[k] > 0
        if vmask is not None and cmask is not None:
            valid = valid and bool(vmask[k]) and bool(cmask[k])
        p = float(volt[k] * cur[k]) if valid else last_p
        if valid:
            last_p = p
        if not math.isfinite(p):
            p = 0.0
            why.append("no power measured yet")
        out.append(
            Sample(
                time_s=float(t[k] - t[0]), v_v_mps=vv, v_h_mps=vh,
                voltage_v=float(volt[k]), current_a=float(cur[k]), power_w=p,
                thrust=float(r["thrust"][k]), battery_valid=bool(valid),
                mission_seq=int(r["mission_seq"][k]) if math.isfinite(r["mission_seq"][k])
                else -1,
                lat_deg=float(r["lat_deg"][k]), lon_deg=float(r["lon_deg"][k]),
                alt_m=float(r["alt_m"][k]), in_air=bool(r["in_air"][k] == 1),
                degraded="; ".join(why), vehicle_time_s=float(t[k]),
                armed=bool(armed[k] != 0) if math.isfinite(armed[k]) else True,
            )
        )  # fmt: skip
    return out


class RecordPlayer:
    """Feeds a recorded flight through the session path at ``speed`` times real time.

    ``speed = math.inf`` feeds as fast as the loop allows (yielding every 50 samples).
    """

    def __init__(
        self,
        record: FlightRecord,
        *,
        bridge: ThreadBridge[Sample],
        speed: float = 1.0,
    ) -> None:
        if not speed > 0:
            raise ValueError(f"replay speed must be positive, got {speed!r}")
        self.record = record
        self.bridge = bridge
        self.speed = float(speed)
        self.last_heartbeat: float | None = None
        self.finished = False

    async def run(self) -> None:
        samples = record_samples(self.record)
        wall0 = time.monotonic()
        for k, s in enumerate(samples):
            if math.isfinite(self.speed):
                delay = wall0 + s.time_s / self.speed - time.monotonic()
                if delay > 0:
                    await asyncio.sleep(delay)
            elif k % 50 == 0:
                await asyncio.sleep(0)
            # Same loop as the consumer: wait for it rather than overflow the bridge.
            while len(self.bridge) >= self.bridge.maxsize // 2:
                await asyncio.sleep(0.002)
            self.last_heartbeat = time.monotonic()
            self.bridge.put(dataclasses.replace(s, received_at=time.time()))
        self.finished = True


EstimateCallback = Callable[[dict[str, Any]], None]
SampleCallback = Callable[[int, Sample], None]


class VehicleSession:
    """A vehicle's live estimate on the running loop (see the module docstring).

    Parameters
    ----------
    vehicle_id : str
    vehicle : VehicleProfile
    url : str, optional
        MAVLink URL to listen on (``udpin://127.0.0.1:PORT``).
    record : FlightRecord, optional
        Replay this flight instead of a link (exactly one of ``url`` and ``record``).
    mission : Mission, optional
        For a replay: the mission flown (a link downloads it from the vehicle).
    replay_speed : float
        Real-time multiple of a replay.
    soc0 : float, optional
        Initial SoC instead of SoC(V + R_i I).
    on_estimate, on_sample : callables, optional
        Called on the loop with each estimate (a JSON-ready dict) and each sample fed.
    resume_state : dict, optional
        :meth:`state_dict` of a session that stopped (a server restart in flight): the
        estimator and the vehicle clock go on from it. If the vehicle rebooted since (its
        clock went back), the estimator starts again from the voltage, as for a new flight.
    pack : LivePack, optional
        The physical pack fitted for the flight (its estimate instead of the profile's).
    """

    def __init__(
        self,
        vehicle_id: str,
        vehicle: VehicleProfile,
        *,
        url: str | None = None,
        record: FlightRecord | None = None,
        mission: Mission | None = None,
        replay_speed: float = 1.0,
        soc0: float | None = None,
        settings: SessionSettings | None = None,
        on_estimate: EstimateCallback | None = None,
        on_sample: SampleCallback | None = None,
        resume_state: dict[str, Any] | None = None,
        pack: LivePack | None = None,
    ) -> None:
        if (url is None) == (record is None):
            raise ValueError("a session needs exactly one of a MAVLink url and a record")
        self.settings = settings or SessionSettings()
        if url is not None:
            url = check_vehicle_url(url, allow_all_interfaces=self.settings.allow_all_interfaces)
        self.vehicle_id = str(vehicle_id)
        self.vehicle = vehicle
        self.url = url
        self.record = record
        self.replay_speed = replay_speed
        self.soc0 = soc0
        self.pack = pack
        self.estimator = LiveEstimator(vehicle, soc0=soc0, pack=pack)
        self._resume_clock: dict[str, Any] | None = None
        self.resumed = False
        if resume_state is not None:
            self.estimator = LiveEstimator.from_state(vehicle, resume_state["estimator"], pack=pack)
            self._resume_clock = resume_state.get("clock")
            self.resumed = True
        if mission is not None:
            self.estimator.set_mission(mission, len(mission.items))
        self.on_estimate = on_estimate
        self.on_sample = on_sample
        self.flight_id: int | None = None
        self.latest: dict[str, Any] | None = None
        self.link = "stale"
        self.mission_downloads = 0
        self.reconnects = 0
        self._source: MavsdkLink | RecordPlayer | None = None
        self._bridge: ThreadBridge[Sample] | None = None
        self._task: asyncio.Task[None] | None = None
        self._player_task: asyncio.Task[None] | None = None
        self._attach_task: asyncio.Task[None] | None = None
        self._stopping = asyncio.Event()
        self.started_at = 0.0
        self._last_sample_wall: float | None = None
        self._dropped_seen = 0
        self._degraded_until = 0.0
        self._degraded_why = ""
        self._mission_retry: asyncio.TimerHandle | None = None
        self._home_wait_until = 0.0

    # ------------------------------------------------------------------ lifecycle

    async def start(self) -> None:
        """Open the link (or start the replay) and the estimate loop; returns at once."""
        loop = asyncio.get_running_loop()
        self._bridge = ThreadBridge(loop, self.settings.queue_size)
        self.started_at = time.monotonic()
        if self.url is not None:
            link = MavsdkLink(
                self.url, loop=loop, bridge=self._bridge, on_event=self._on_event,
                rate_hz=self.settings.telemetry_rate_hz,
            )  # fmt: skip
            self._source = link
            if self._resume_clock is not None:
                link.assembler.load_clock_state(self._resume_clock)
            await asyncio.to_thread(link.open)
        else:
            assert self.record is not None
            player = RecordPlayer(self.record, bridge=self._bridge, speed=self.replay_speed)
            self._source = player
            self._player_task = asyncio.create_task(player.run())
        self._task = asyncio.create_task(self._run(), name=f"vehicle-session-{self.vehicle_id}")

    async def stop(self) -> None:
        """Stop estimating and release MAVSDK (cancelled through MAVSDK, then destroyed)."""
        self._stopping.set()
        if self._mission_retry is not None:
            self._mission_retry.cancel()
        if self._player_task is not None:
            self._player_task.cancel()
        if self._task is not None:
            await asyncio.gather(self._task, return_exceptions=True)
        if isinstance(self._source, MavsdkLink):
            await asyncio.to_thread(self._source.close)

    def state_dict(self) -> dict[str, Any]:
        """The estimator and the vehicle clock, JSON-safe, for ``resume_state``."""
        link = self._source
        clock = link.assembler.clock_state() if isinstance(link, MavsdkLink) else None
        return {"estimator": self.estimator.state_dict(), "clock": clock}

    def _check_resumed_clock(self) -> None:
        """After a resume, a vehicle clock that went back is a reboot: a new flight."""
        link = self._source
        if not (self.resumed and self._resume_clock is not None and isinstance(link, MavsdkLink)):
            return
        saved_resets = int(self._resume_clock.get("resets", 0))
        self._resume_clock = None  # checked once, on the first sample after the resume
        if link.assembler.clock.resets > saved_resets:
            log.warning(
                "vehicle %s rebooted since its saved state: the estimate starts again",
                self.vehicle_id,
            )
            old = self.estimator
            fresh = LiveEstimator(self.vehicle, soc0=self.soc0)
            fresh.set_mission(old.mission, old.mission_items)
            fresh.n_samples, fresh.n_estimates = old.n_samples, old.n_estimates  # k goes on
            self.estimator = fresh
            self._degraded_why = "vehicle rebooted since the saved state: estimate restarted"
            self._degraded_until = time.monotonic() + 10.0

    @property
    def replay_finished(self) -> bool:
        return isinstance(self._source, RecordPlayer) and self._source.finished

    # ------------------------------------------------------------------ link events

    def _on_event(self, kind: str, payload: Any) -> None:
        link = self._source
        if self._stopping.is_set() or not isinstance(link, MavsdkLink):
            return
        if kind == "system":
            self._attach_task = asyncio.create_task(self._attach(link, payload))
        elif kind == "mission_changed":
            link.download_mission()
        elif kind == "mission":
            result, items = payload
            self._on_mission(link, result, items)

    async def _attach(self, link: MavsdkLink, system: Any) -> None:
        await asyncio.to_thread(link.attach, system)
        self._home_wait_until = time.monotonic() + 3.0
        link.download_mission()

    def _on_mission(self, link: MavsdkLink, result: str, items: Any) -> None:
        loop = asyncio.get_running_loop()
        if result != "SUCCESS":
            if not self._stopping.is_set():
                log.info("mission download on %s: %s; retrying", self.url, result)
                self._mission_retry = loop.call_later(2.0, link.download_mission)
            return
        raw = sorted((i for i in items if int(i.mission_type) == 0), key=lambda i: i.seq)
        if link.home is None and time.monotonic() < self._home_wait_until:
            # The mission's home comes with HOME_POSITION; give it a moment.
            self._mission_retry = loop.call_later(0.25, self._on_mission, link, result, items)
            return
        mission = None
        if raw:
            home = link.home or HomePosition(0.0, 0.0, None)
            try:
                mission = mission_from_items(
                    [mission_item_from_raw(i) for i in raw], home,
                    source=f"vehicle on {self.url}", firmware="px4",
                )  # fmt: skip
            except MissionError as exc:
                log.warning("mission from the vehicle on %s not usable: %s", self.url, exc)
        self.estimator.set_mission(mission, len(raw))
        self.mission_downloads += 1
        self._publish()

    # ------------------------------------------------------------------ estimate loop

    def _heartbeat_age(self, now: float) -> float | None:
        hb = None if self._source is None else self._source.last_heartbeat
        return None if hb is None else now - hb

    async def _run(self) -> None:
        assert self._bridge is not None
        period = 1.0 / self.settings.estimate_rate_hz
        next_due = time.monotonic() + period
        last_seq: int | None = None
        while not self._stopping.is_set():
            wait = min(0.15, self.settings.gap_after_s)
            t = time.monotonic()
            target = next_due if t < next_due else next_due + wait
            timeout = max(0.0, min(0.1, target - t))
            batch = await self._bridge.get_batch(timeout)
            now = time.monotonic()
            if batch and self._resume_clock is not None:
                self._check_resumed_clock()
            for s in batch:
                try:
                    self.estimator.feed(s)
                except ValueError as exc:  # a sample the estimator refuses: skip it, say so
                    log.warning("vehicle %s: sample refused: %s", self.vehicle_id, exc)
                    self._degraded_why = f"a sample was refused ({exc})"
                    self._degraded_until = now + 5.0
                    continue
                self._last_sample_wall = now
                if self.on_sample is not None:
                    try:
                        self.on_sample(self.estimator.n_samples - 1, s)
                    except Exception:  # a consumer's bug must not stop the estimate
                        log.exception("vehicle %s: on_sample failed", self.vehicle_id)
            age = self._heartbeat_age(now)
            # Live only once the vehicle has been heard (a HEARTBEAT): a resumed session's
            # saved estimate, or a new one's first, is stale until then.
            link = "stale" if age is None or age > self.settings.stale_after_s else "live"
            if link == "live" and self.link == "stale" and self.estimator.n_samples:
                self.reconnects += 1
                if isinstance(self._source, MavsdkLink):
                    self._source.download_mission()  # it may have changed while away
            changed = link != self.link
            self.link = link
            seq = None if self.estimator.last is None else self.estimator.last.mission_seq
            # When due, wait up to one sample for fresh telemetry (so an estimate is as
            # new as the link allows), but never past the sample gap limit.
            due = now >= next_due and (bool(batch) or now >= next_due + wait)
            if changed or due or (batch and seq != last_seq):
                self._publish(now)
                last_seq = seq
                next_due = max(next_due + period, now + 0.2 * period)

    def _degraded(self, now: float) -> str:
        why = []
        assert self._bridge is not None
        dropped = self._bridge.dropped
        if dropped > self._dropped_seen:
            self._degraded_why = f"{dropped - self._dropped_seen} samples dropped (server behind)"
            self._degraded_until = now + 5.0
            self._dropped_seen = dropped
        if now < self._degraded_until:
            why.append(self._degraded_why)
        last = self._last_sample_wall
        gap = now - (self.started_at if last is None else last)
        if gap > self.settings.gap_after_s and self.estimator.n_samples:
            if self.estimator.online is None:  # still buffering the warm-up: nothing to predict
                why.append(f"no telemetry sample for {gap:.1f} s (before the estimate started)")
            else:
                why.append(f"no telemetry sample for {gap:.1f} s: predicted through")
        return "; ".join(why)

    def _publish(self, now: float | None = None) -> None:
        now = time.monotonic() if now is None else now
        age = self._heartbeat_age(now)
        state = LinkState(
            link=self.link,
            heartbeat_age_s=None if age is None else round(age, 3),
            degraded=self._degraded(now),
        )
        msg = self.estimator.estimate(state, vehicle_id=self.vehicle_id, flight_id=self.flight_id)
        self.latest = msg
        if self.on_estimate is not None:
            try:
                self.on_estimate(msg)
            except Exception:  # a consumer's bug must not stop the estimate
                log.exception("vehicle %s: on_estimate failed", self.vehicle_id)
