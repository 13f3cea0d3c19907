"""Monitor a flying vehicle with MAVSDK: the live half of "during the flight".

:class:`MavsdkMonitor` connects with the in-process MAVSDK C++ library (the ``mavsdk`` 4.x
wheel, no ``mavsdk_server``), downloads the mission once, plans its legs and velocity
profile (:meth:`app.core.mission.ahead.MissionAhead.from_mission`, shared with replay)
with the vehicle profile's navigation limits, then polls telemetry at a fixed wall-clock rate
and feeds :class:`app.core.online.OnlineEstimator` one sample at a time. Once per
``predict_interval_s`` (and whenever the current mission item changes) it predicts E^_R and
the margin over the segments still ahead (Eqs. (16)-(17), (34)-(39)) and yields a
:class:`MonitorUpdate`.

Time is the wall clock since monitoring started, times ``time_scale`` (1 for a real
vehicle; a simulator running ``speedup`` times faster than real time needs
``time_scale=speedup`` so that the EKF integrates current over the vehicle's seconds).
MAVSDK exposes no vehicle timestamp for the messages a PX4 vehicle streams by default.

Every wait is bounded and fails with :class:`VehicleLinkError`, which says what did not
arrive on which URL within how long.
"""

from __future__ import annotations

import ipaddress
import math
import threading
import time
from collections.abc import Iterator
from dataclasses import asdict, dataclass
from typing import Any

from mavsdk import ComponentType, Configuration, Mavsdk
from mavsdk.plugins.mission_raw import MissionRaw, MissionRawResult
from mavsdk.plugins.telemetry import Telemetry

from app.core.battery.initial import initial_soc
from app.core.mission import commands as cmd
from app.core.mission.ahead import MissionAhead
from app.core.mission.model import HomePosition, Mission, MissionItem
from app.core.mission.parse import mission_from_items
from app.core.online import OnlineEstimator
from app.core.serial import json_safe
from app.core.vehicle import VehicleProfile

DEFAULT_URL = "udpin://0.0.0.0:14540"
PX4_SEQ_OFFSET = 1
"""``item_index - MISSION_CURRENT.seq`` for PX4 (and the simulator): PX4 stores no home item."""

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
    """The vehicle did not answer (heartbeat, mission, telemetry) within the time allowed."""


def check_monitor_url(url: str) -> str:
    """Accept only ``udpin://HOST:PORT`` with HOST a loopback address or ``0.0.0.0``.

    ``0.0.0.0`` is MAVSDK's usual listen address for a vehicle sending to 127.0.0.1; no
    other host is accepted, because the monitor may only talk to this machine.

    Raises
    ------
    ValueError
        Any other scheme, host or port.
    """
    scheme, sep, rest = url.partition("://")
    host, _, port = rest.rpartition(":")
    if not sep or scheme != "udpin" or not host or not port.isdigit():
        raise ValueError(f"URL {url!r}: expected udpin://127.0.0.1:PORT or udpin://0.0.0.0:PORT")
    if not 0 < int(port) < 65536:
        raise ValueError(f"URL {url!r}: port out of range")
    if host not in ("localhost", "0.0.0.0"):
        try:
            loopback = ipaddress.ip_address(host.strip("[]")).is_loopback
        except ValueError:
            loopback = False
        if not loopback:
            raise ValueError(
                f"URL {url!r}: only loopback vehicles are allowed (udpin://127.0.0.1:PORT "
                "or udpin://0.0.0.0:PORT)"
            )
    return url


@dataclass(frozen=True)
class MonitorUpdate:
    """One prediction during the flight.

    Attributes
    ----------
    time_s : float
        Seconds since monitoring started (wall clock times ``time_scale``).
    mission_seq : int
        ``MISSION_CURRENT.seq`` as the vehicle reports it (PX4: ``item_index - 1``).
    soc : float
        EKF state of charge.
    e_p_smoothed_w : float
        e~_p, Eq. (15).
    energy_required_j : float
        E^_R over the segments ahead, Eq. (17).
    soc_final, soc_min, flight_time_margin_s : float
        Eqs. (37), (36), (39).
    hover_after_s : float
        Hover time left after the mission on the battery circuit (0 when infeasible).
    feasible : bool
    """

    time_s: float
    mission_seq: int
    soc: float
    e_p_smoothed_w: float
    energy_required_j: float
    soc_final: float
    soc_min: float
    flight_time_margin_s: float
    hover_after_s: float
    feasible: bool

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready (non-finite numbers become ``None``)."""
        out: dict[str, Any] = json_safe(asdict(self))
        return out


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


def _ignore(*_args: Any) -> None:
    return None


def _finite(*values: float) -> bool:
    return all(math.isfinite(v) for v in values)


class MavsdkMonitor:
    """Connect to a vehicle, download its mission and predict the margin while it flies.

    Parameters
    ----------
    vehicle : VehicleProfile
        Battery, power model, margin settings and navigation limits.
    url : str
        ``udpin://0.0.0.0:PORT`` or ``udpin://127.0.0.1:PORT`` (the vehicle sends there).
    rate_hz : float
        Telemetry polling rate (wall clock).
    predict_interval_s : float
        Wall seconds between predictions (one also at every mission-item change).
    connect_timeout_s, mission_timeout_s, telemetry_timeout_s : float
        Bounds on the heartbeat, the mission download and the first battery sample.
    time_scale : float
        Vehicle seconds per wall second (1 for a real vehicle, the speedup of a simulator).
    soc0 : float, optional
        Initial SoC; by default from the first battery sample, SoC(V + R_i I).
    seq_offset : int
        ``item_index - mission_seq`` (1 for PX4 and the simulator, 0 for ArduPilot).
    """

    def __init__(
        self,
        vehicle: VehicleProfile,
        *,
        url: str = DEFAULT_URL,
        rate_hz: float = 10.0,
        predict_interval_s: float = 1.0,
        connect_timeout_s: float = 10.0,
        mission_timeout_s: float = 15.0,
        telemetry_timeout_s: float = 10.0,
        time_scale: float = 1.0,
        soc0: float | None = None,
        seq_offset: int = PX4_SEQ_OFFSET,
    ) -> None:
        self.url = check_monitor_url(url)
        if not (math.isfinite(rate_hz) and rate_hz > 0):
            raise ValueError(f"rate_hz must be positive, got {rate_hz!r}")
        if not (math.isfinite(time_scale) and time_scale > 0):
            raise ValueError(f"time_scale must be positive, got {time_scale!r}")
        if not predict_interval_s > 0:
            raise ValueError("predict_interval_s must be positive")
        if soc0 is not None and not 0.0 <= soc0 <= 1.0:
            raise ValueError(f"soc0 must be in [0, 1], got {soc0}")
        self.vehicle = vehicle
        self.rate_hz = float(rate_hz)
        self.predict_interval_s = float(predict_interval_s)
        self.connect_timeout_s = float(connect_timeout_s)
        self.mission_timeout_s = float(mission_timeout_s)
        self.telemetry_timeout_s = float(telemetry_timeout_s)
        self.time_scale = float(time_scale)
        self.soc0 = soc0
        self.seq_offset = int(seq_offset)
        self.mission: Mission | None = None
        self.ahead: MissionAhead | None = None
        self.n_raw_items = 0
        self._mav: Any = None
        self._system: Any = None
        self._tel: Any = None
        self._mraw: Any = None
        self._lock = threading.Lock()
        self._battery: Any = None
        self._battery_count = 0
        self._battery_sub: Any = None

    # ------------------------------------------------------------------ connection

    def __enter__(self) -> MavsdkMonitor:
        self.connect()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def connect(self) -> None:
        """Wait for the autopilot's heartbeat, subscribe to the battery, get the mission."""
        if self._mav is not None:
            return
        self._mav = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
        try:
            result = self._mav.add_any_connection(self.url)
            if getattr(result, "name", "SUCCESS") != "SUCCESS":
                raise VehicleLinkError(f"cannot open {self.url}: {result.name}")
            self._system = self._mav.first_autopilot(self.connect_timeout_s)
            if self._system is None:
                raise VehicleLinkError(
                    f"no vehicle heartbeat on {self.url} within {self.connect_timeout_s:g} s"
                )
            self._tel = Telemetry(self._system)
            self._mraw = MissionRaw(self._system)
            self._battery_sub = self._tel.subscribe_battery(self._on_battery)
            # PX4 streams BATTERY_STATUS at 1 Hz; ask for the polling rate (best effort: a
            # vehicle that refuses keeps its rate, and fresh samples are detected anyway).
            self._tel.set_rate_battery_async(self.rate_hz, _ignore)
            self._tel.set_rate_velocity_ned_async(self.rate_hz, _ignore)
            self._download_mission()
        except BaseException:
            self.close()
            raise

    def close(self) -> None:
        """Unsubscribe and destroy the MAVSDK objects (idempotent)."""
        for plugin in (self._tel, self._mraw):
            if plugin is not None:
                plugin.destroy()
        self._tel = self._mraw = self._system = None
        if self._mav is not None:
            self._mav.destroy()
            self._mav = None

    def _on_battery(self, battery: Any, _user: Any) -> None:
        with self._lock:
            self._battery = battery
            self._battery_count += 1

    def _download_mission(self) -> None:
        done = threading.Event()
        box: dict[str, Any] = {}

        def on_done(result: Any, items: Any, _user: Any) -> None:
            box["result"], box["items"] = result, items
            done.set()

        self._mraw.download_mission_async(on_done)
        if not done.wait(self.mission_timeout_s):
            self._mraw.cancel_mission_download()
            raise VehicleLinkError(
                f"no mission download from the vehicle on {self.url} "
                f"within {self.mission_timeout_s:g} s"
            )
        if box["result"] != MissionRawResult.SUCCESS:
            raise VehicleLinkError(
                f"mission download from the vehicle on {self.url} failed: {box['result'].name}"
            )
        raw = [i for i in box["items"] if int(i.mission_type) == 0]
        if not raw:
            raise VehicleLinkError(f"the vehicle on {self.url} has no mission")
        self.n_raw_items = len(raw)
        items = [mission_item_from_raw(i) for i in sorted(raw, key=lambda i: i.seq)]
        mission = mission_from_items(
            items, self._home(), source=f"vehicle on {self.url}", firmware="px4"
        )
        self.mission = mission
        self.ahead = MissionAhead.from_mission(
            mission, self.vehicle.navigation, seq_offset=self.seq_offset
        )

    def _home(self) -> HomePosition:
        """HOME_POSITION if the vehicle sent one within 3 s, else unknown (first item)."""
        end = time.monotonic() + 3.0
        while True:
            h = self._tel.home()
            if _finite(h.latitude_deg, h.longitude_deg) and (h.latitude_deg, h.longitude_deg) != (
                0.0,
                0.0,
            ):
                alt = float(h.absolute_altitude_m)
                return HomePosition(
                    float(h.latitude_deg),
                    float(h.longitude_deg),
                    alt if math.isfinite(alt) else None,
                )
            if time.monotonic() >= end:
                return HomePosition(0.0, 0.0, None)
            time.sleep(0.05)

    # ------------------------------------------------------------------ monitoring

    def _first_samples(self) -> Any:
        """The first battery sample, once MISSION_CURRENT has arrived too (bounded)."""
        end = time.monotonic() + self.telemetry_timeout_s
        while True:
            with self._lock:
                bat = self._battery
            have_bat = bat is not None and _finite(bat.voltage_v, bat.current_battery_a)
            have_seq = int(self._mraw.mission_progress().total) > 0
            if have_bat and have_seq:
                return bat
            if time.monotonic() >= end:
                missing = " and ".join(
                    n for n, ok in (("battery", have_bat), ("mission progress", have_seq)) if not ok
                )
                raise VehicleLinkError(
                    f"no {missing} telemetry from the vehicle on {self.url} "
                    f"within {self.telemetry_timeout_s:g} s"
                )
            time.sleep(0.02)

    def updates(
        self, *, duration_s: float | None = None, stop: threading.Event | None = None
    ) -> Iterator[MonitorUpdate]:
        """Poll telemetry, feed the online estimator and yield a prediction now and then.

        Parameters
        ----------
        duration_s : float, optional
            Stop after this many wall seconds (default: until ``stop`` or the caller stops).
        stop : threading.Event, optional
            Set it to end the iteration.
        """
        self.connect()
        assert self.ahead is not None
        ahead = self.ahead
        bat = self._first_samples()
        soc0: Any = self.soc0
        if soc0 is None:
            soc0 = initial_soc(
                self.vehicle.battery, float(bat.voltage_v), float(bat.current_battery_a)
            )
        period_wall = 1.0 / self.rate_hz
        est = OnlineEstimator(
            self.vehicle, sample_period_s=period_wall * self.time_scale, soc0=soc0
        )
        wall0 = time.monotonic()
        last_count = -1
        last_seq: int | None = None
        # The first prediction waits one interval: e~_p of a single sample is a transient.
        next_predict = wall0 + self.predict_interval_s
        next_tick = wall0
        while True:
            now = time.monotonic()
            if (duration_s is not None and now - wall0 >= duration_s) or (
                stop is not None and stop.is_set()
            ):
                return
            with self._lock:
                bat, count = self._battery, self._battery_count
            t = (now - wall0) * self.time_scale
            vel = self._tel.velocity_ned()
            thrust = float(self._tel.fixedwing_metrics().throttle_percentage)
            seq = int(self._mraw.mission_progress().current)
            volt, cur = float(bat.voltage_v), float(bat.current_battery_a)
            fresh = count != last_count and _finite(volt, cur)
            last_count = count
            v_h = math.hypot(float(vel.north_m_s), float(vel.east_m_s))
            v_v = float(vel.down_m_s)
            power = volt * cur
            if _finite(v_h, v_v, power):  # a gap holds nothing new: skip the sample
                est.update(
                    time_s=t, v_v_mps=v_v, v_h_mps=v_h, power_w=power, voltage_v=volt,
                    current_a=cur, thrust=thrust if math.isfinite(thrust) else math.nan,
                    battery_valid=fresh,
                )  # fmt: skip
            if now >= next_predict or (last_seq is not None and seq != last_seq):
                rest = ahead.remaining(seq)
                p = est.predict(rest.v_v_mps, rest.v_h_mps, rest.duration_s)
                next_predict = now + self.predict_interval_s
                last_seq = seq
                yield MonitorUpdate(
                    time_s=t,
                    mission_seq=seq,
                    soc=float(est.soc),
                    e_p_smoothed_w=float(est.e_p_smoothed_w),
                    energy_required_j=p.energy_required_j,
                    soc_final=p.soc_final,
                    soc_min=p.soc_min,
                    flight_time_margin_s=p.flight_time_margin_s,
                    hover_after_s=p.hover_after_s,
                    feasible=p.feasible,
                )
            next_tick += period_wall
            time.sleep(max(0.0, next_tick - time.monotonic()))
