"""The simulated flight: navigator + wind + truth physics + truth battery + faults.

Each chunk of N steps is computed as: navigation (recursive, per step), wind (filtered
noise), power (vectorised over the chunk, :func:`app.sim.physics.flight_power`), battery
(recursive), thrust command ``delta_T = V_m / V_b`` (Eqs. 31-32). Offline runs use large
chunks; the live MAVLink vehicle advances a few steps at a time with the same code.

The flight ends when
* ``delta_T`` stays at or above 1 (the motors cannot make the thrust) for
  ``end_persistence_s``, or the terminal voltage stays at or below ``V_b,s`` as long
  (``end_reason`` = ``"thrust_saturated"`` / ``"voltage_cutoff"``), or the pack cannot
  deliver the power at all (``"power_limit"``);
* the mission is complete (landed and disarmed, or ended in the air when
  ``hover_after_mission`` is False): ``"mission_complete"``;
* ``max_time_s`` is reached: ``"time_limit"``.

The true flight-time margin is the hover endurance left at mission completion, found by
hovering on (in the flight itself when ``hover_after_mission``; otherwise by a hover
continuation from the battery state at completion, with the mean wind) until the same
end conditions.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from app.core.mission.legs import Leg, plan_legs
from app.core.mission.model import Mission
from app.core.record import FlightRecord
from app.core.vehicle import NavigationLimits
from app.sim.battery import TruthBattery
from app.sim.faults import Fault
from app.sim.navigator import ARMED_IDLE_S, Navigator
from app.sim.navigator_ardupilot import ArduPilotNavigator
from app.sim.physics import flight_power
from app.sim.sensors import PowerSensor, SensorSettings
from app.sim.vehicle import TruthVehicle
from app.sim.wind import WindField, WindSettings

FloatArray = NDArray[np.float64]
EARTH_RADIUS_M = 6_371_008.8

NAVIGATORS = ("px4", "ardupilot")
"""Navigators the simulated vehicle can fly with (:mod:`app.sim.navigator`,
:mod:`app.sim.navigator_ardupilot`)."""


def make_navigator(
    kind: str, legs: Sequence[Leg], nav: NavigationLimits, dt_s: float, **kwargs: Any
) -> Navigator | ArduPilotNavigator:
    """The navigator of ``kind`` (one of :data:`NAVIGATORS`) for these legs."""
    if kind == "px4":
        return Navigator(legs, nav, dt_s, **kwargs)
    if kind == "ardupilot":
        return ArduPilotNavigator(legs, nav, dt_s, **kwargs)
    raise ValueError(f"unknown navigator {kind!r}; known: {', '.join(NAVIGATORS)}")


END_REASONS = (
    "thrust_saturated",
    "voltage_cutoff",
    "power_limit",
    "mission_complete",
    "time_limit",
)


@dataclass(frozen=True)
class SimConfig:
    """Run settings.

    Attributes
    ----------
    dt_s : float
        Integration step (20 Hz).
    record_hz : float
        Sample rate of the flight record (PX4 logs battery_status at ~10 Hz).
    soc0 : float
        Initial true state of charge.
    hover_after_mission : bool
        When the mission ends in the air, hover there until the battery ends the flight.
    compute_margin : bool
        Find the true margin by a hover continuation when the flight itself does not.
    ground_idle_s : float
        Seconds armed on the ground before take-off.
    """

    dt_s: float = 0.05
    record_hz: float = 10.0
    soc0: float = 1.0
    max_time_s: float = 3 * 3600.0
    end_persistence_s: float = 2.0
    hover_after_mission: bool = False
    compute_margin: bool = True
    sensors: SensorSettings = field(default_factory=SensorSettings)
    ground_idle_s: float = ARMED_IDLE_S

    def __post_init__(self) -> None:
        if not (math.isfinite(self.ground_idle_s) and self.ground_idle_s >= 0):
            raise ValueError("ground_idle_s must be a finite number of seconds >= 0")
        if not 0 < self.dt_s <= 0.5:
            raise ValueError("dt_s must be in (0, 0.5] s")
        ratio = 1.0 / (self.dt_s * self.record_hz)
        if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
            raise ValueError("record_hz must divide the step rate 1/dt_s")


@dataclass(frozen=True, eq=False)
class SimResult:
    """A finished simulated flight.

    Attributes
    ----------
    record : FlightRecord
        The normalised record (measured values) plus truth columns ``true_soc``,
        ``true_ocv_v``, ``true_power_w``, ``true_current_a``, ``true_voltage_v``,
        ``wind_n_mps``, ``wind_e_mps``, ``wind_d_mps``.
    end_reason : str
        One of :data:`END_REASONS`.
    end_time_s : float
    mission_complete_time_s : float or None
        When the last leg was done (None: the battery ended the flight first).
    true_margin_s : float or None
        Hover endurance left at mission completion (the true flight-time margin).
    energy_j : float
        True electrical energy drawn from the pack.
    legs : tuple of Leg
    """

    record: FlightRecord
    end_reason: str
    end_time_s: float
    mission_complete_time_s: float | None
    true_margin_s: float | None
    energy_j: float
    legs: tuple[Leg, ...]
    metadata: dict[str, Any]


class Simulator:
    """One simulated vehicle.

    Parameters
    ----------
    mission : Mission
    vehicle : TruthVehicle
    nav : NavigationLimits
    wind : WindSettings
    rng : np.random.Generator
    faults : sequence of Fault
    config : SimConfig
    navigator : str
        ``"px4"`` (:class:`app.sim.navigator.Navigator`) or ``"ardupilot"``
        (:class:`app.sim.navigator_ardupilot.ArduPilotNavigator`): how the legs are flown.
    """

    def __init__(
        self,
        mission: Mission,
        *,
        vehicle: TruthVehicle,
        nav: NavigationLimits,
        wind: WindSettings,
        rng: np.random.Generator,
        faults: Sequence[Fault] = (),
        config: SimConfig | None = None,
        navigator: str = "px4",
    ) -> None:
        if navigator not in NAVIGATORS:
            raise ValueError(f"unknown navigator {navigator!r}; known: {', '.join(NAVIGATORS)}")
        self.navigator_kind = navigator
        self.config = config or SimConfig()
        self.vehicle = vehicle
        self.nav = nav
        self.mission = mission
        self.rng = rng
        self.faults = tuple(sorted(faults, key=lambda f: f.time_s))
        self.home_alt_amsl_m = (
            mission.home.alt_amsl_m
            if mission.home.alt_amsl_m is not None
            else vehicle.home_alt_amsl_m
        )
        self.legs = plan_legs(mission, nav)
        if not self.legs:
            raise ValueError(f"{mission.source or 'mission'}: the mission never leaves the ground")
        dt = self.config.dt_s
        self.navigator = make_navigator(
            navigator, self.legs, nav, dt, idle_s=self.config.ground_idle_s
        )
        self.battery = TruthBattery(vehicle.battery, soc0=self.config.soc0)
        self.wind_settings = wind
        self.wind = WindField(wind, dt, rng)
        self.sensor = PowerSensor(self.config.sensors, rng)
        self.step_index = 0
        self.end_reason: str | None = None
        self.end_time_s: float | None = None
        self.mission_complete_time_s: float | None = None
        self.true_margin_s: float | None = None
        self._persist_sat = 0
        self._persist_low = 0
        self._applied_cell_faults: set[int] = set()
        self._chunks: list[dict[str, NDArray[Any]]] = []
        self.energy_drawn_j = 0.0  # electrical energy so far (BATTERY_STATUS reports it)
        self.latest: dict[str, Any] = {}

    # ------------------------------------------------------------------ properties

    @property
    def time_s(self) -> float:
        return self.step_index * self.config.dt_s

    @property
    def finished(self) -> bool:
        return self.end_reason is not None

    def set_mission(self, mission: Mission) -> None:
        """Fly a new mission from the current state (a mission upload)."""
        legs = plan_legs(mission, self.nav)
        if not legs:
            raise ValueError("the uploaded mission has no legs")
        nv = self.navigator
        airborne = nv.in_air
        self.mission = mission
        self.legs = legs
        new = make_navigator(
            self.navigator_kind,
            legs,
            self.nav,
            self.config.dt_s,
            start_ned=nv.p,
            start_vel_ned=nv.v,
            airborne=airborne,
            yaw_rad=nv.yaw,
        )
        new.time_s = nv.time_s
        self.navigator = new
        self.mission_complete_time_s = None

    # ------------------------------------------------------------------ fault schedule

    def _fault_value(self, kind: str, t: FloatArray, default: float, combine: str) -> FloatArray:
        out = np.full(t.shape, default)
        for f in self.faults:
            if f.kind != kind:
                continue
            on = t >= f.time_s
            out = np.where(on, out + f.value if combine == "add" else out * f.value, out)
            if combine == "set":
                out = np.where(on, f.value, out)
        return out

    # ------------------------------------------------------------------ stepping

    def advance(self, n: int) -> dict[str, NDArray[Any]] | None:
        """Advance up to ``n`` steps (fewer if the flight ends); returns the chunk's samples."""
        if self.finished or n <= 0:
            return None
        cfg = self.config
        dt = cfg.dt_s
        veh = self.vehicle
        t: FloatArray = np.asarray((self.step_index + 1 + np.arange(n)) * dt, dtype=float)
        nv = self.navigator.run(n)
        wind = self.wind.sample(n) * self._fault_value("wind", t, 1.0, "mul")[:, None]
        mass = self._fault_value("payload", t, veh.mass_kg, "add")
        eta = np.ones(n)
        for f in self.faults:
            if f.kind == "rotor-efficiency":
                eta = np.where(t >= f.time_s, f.value, eta)
        alt_amsl = self.home_alt_amsl_m - nv.pos_ned_m[:, 2]
        fp = flight_power(
            nv.vel_ned_mps,
            nv.acc_ned_mps2,
            wind,
            alt_amsl,
            veh,
            mass_kg=mass,
            faulty_rotor_efficiency=eta,
            in_air=nv.in_air,
            armed=nv.armed,
        )
        bat_before = self.battery.copy()
        bs = self._battery_steps(fp.electrical_power_w, t)
        with np.errstate(invalid="ignore", divide="ignore"):
            duty = np.where(
                nv.in_air,
                fp.motor_voltage_v / np.where(bs.voltage_v > 0, bs.voltage_v, np.nan),
                np.where(nv.armed, veh.idle_duty, 0.0),
            )
        duty = np.where(np.isfinite(duty), duty, 1.0)

        end_k, reason = self._check_end(duty, bs.voltage_v, bs.ok, nv.in_air)
        mc = self.navigator.mission_complete_time_s
        mission_k: int | None = None
        if mc is not None and self.mission_complete_time_s is None:
            mission_k = max(round(mc / dt) - self.step_index - 1, 0)
            if end_k is None or mission_k <= end_k:
                self.mission_complete_time_s = mc
                if cfg.compute_margin and not (cfg.hover_after_mission and nv.in_air[mission_k]):
                    mbat = bat_before.copy()
                    mbat.step(fp.electrical_power_w[: mission_k + 1], dt)
                    self.true_margin_s = self._hover_endurance(
                        mbat, alt_amsl[mission_k], float(mass[mission_k]), float(eta[mission_k])
                    )
                stop = self.navigator.finished or not (
                    cfg.hover_after_mission and nv.in_air[mission_k]
                )
                if stop and end_k is None:
                    end_k, reason = (
                        (mission_k, "mission_complete")
                        if not nv.in_air[mission_k] or not cfg.hover_after_mission
                        else (None, None)
                    )
                    if self.navigator.finished:
                        # Wait for the disarm before ending the record.
                        disarm = np.flatnonzero(~nv.armed)
                        end_k = int(disarm[0]) if disarm.size else None
                        reason = "mission_complete" if end_k is not None else None
        if end_k is None and (t[-1] >= cfg.max_time_s):
            end_k, reason = n - 1, "time_limit"
        if end_k is None and self.mission_complete_time_s is not None and self.navigator.finished:
            end_k, reason = n - 1, "mission_complete"
        m = n if end_k is None else end_k + 1
        yaw = nv.yaw_rad
        th = fp.thrust_dir_ned
        cy, sy = np.cos(yaw), np.sin(yaw)
        fwd = th[:, 0] * cy + th[:, 1] * sy
        right = -th[:, 0] * sy + th[:, 1] * cy
        pitch = np.arctan2(-fwd, -th[:, 2])
        roll = np.arctan2(right, np.sqrt(fwd**2 + th[:, 2] ** 2))
        chunk: dict[str, NDArray[Any]] = {
            "time_s": t,
            "pos_ned_m": nv.pos_ned_m,
            "vel_ned_mps": nv.vel_ned_mps,
            "acc_ned_mps2": nv.acc_ned_mps2,
            "wind_ned_mps": wind,
            "roll_rad": roll,
            "pitch_rad": pitch,
            "yaw_rad": yaw,
            "mission_seq": nv.mission_seq,
            "in_air": nv.in_air,
            "armed": nv.armed,
            "power_w": fp.electrical_power_w,
            "current_a": bs.current_a,
            "voltage_v": bs.voltage_v,
            "ocv_v": bs.ocv_v,
            "soc": bs.soc,
            "cell_voltage_v": bs.cell_voltage_v,
            "duty": np.clip(duty, 0.0, 1.0),
            "mass_kg": mass,
        }
        if m < n:
            chunk = {k: v[:m] for k, v in chunk.items()}
        self.step_index += m
        self._chunks.append(chunk)
        self.energy_drawn_j += float(np.sum(chunk["power_w"])) * self.config.dt_s
        self.latest = {k: v[-1] for k, v in chunk.items()}
        self.latest["consumed_ah"] = self.battery.state.consumed_ah
        if end_k is not None:
            self.end_reason = reason
            self.end_time_s = float(t[end_k])
            if (
                self.true_margin_s is None
                and self.mission_complete_time_s is not None
                and reason in ("thrust_saturated", "voltage_cutoff", "power_limit")
            ):
                self.true_margin_s = self.end_time_s - self.mission_complete_time_s
        return chunk

    def _battery_steps(self, power_w: FloatArray, t: FloatArray) -> Any:
        # Split the chunk at cell-resistance faults so each applies from its own step.
        cuts = [0]
        pending = []
        for i, f in enumerate(self.faults):
            if f.kind == "cell-resistance" and i not in self._applied_cell_faults:
                k = int(np.searchsorted(t, f.time_s))
                if k < len(t):
                    pending.append((k, i, f))
                    cuts.append(k)
        cuts = [*sorted(set(cuts)), len(t)]
        parts = []
        for a, b in itertools.pairwise(cuts):
            for k, i, f in pending:
                if k == a:
                    self.battery.set_cell_resistance_factor(0, f.value)
                    self._applied_cell_faults.add(i)
            if b > a:
                parts.append(self.battery.step(power_w[a:b], self.config.dt_s))
        if len(parts) == 1:
            return parts[0]
        from app.sim.battery import BatteryStep

        return BatteryStep(
            *(
                np.concatenate([getattr(p, f) for p in parts])
                for f in ("current_a", "voltage_v", "ocv_v", "soc", "cell_voltage_v", "ok")
            )
        )

    def _check_end(
        self, duty: FloatArray, v_b: FloatArray, ok: NDArray[np.bool_], in_air: NDArray[np.bool_]
    ) -> tuple[int | None, str | None]:
        need = max(round(self.config.end_persistence_s / self.config.dt_s), 1)
        sat = (duty >= 1.0) & in_air
        low = (v_b <= self.vehicle.v_b_s_v) & in_air
        bad = np.flatnonzero(~ok)
        first_fail = int(bad[0]) if bad.size else None
        candidates = np.flatnonzero(sat | low)
        if first_fail is not None:
            candidates = candidates[candidates < first_fail]
        ps, pl = self._persist_sat, self._persist_low
        prev = -1
        for k in candidates:  # only the few flagged samples are visited
            if k != prev + 1:
                ps = pl = 0
            ps = ps + 1 if sat[k] else 0
            pl = pl + 1 if low[k] else 0
            prev = int(k)
            if ps >= need:
                return int(k), "thrust_saturated"
            if pl >= need:
                return int(k), "voltage_cutoff"
        if first_fail is not None:
            return first_fail, "power_limit"
        last = len(duty) - 1
        self._persist_sat = ps if prev == last else 0
        self._persist_low = pl if prev == last else 0
        return None, None

    def _hover_endurance(
        self, bat: TruthBattery, alt_amsl_m: float, mass_kg: float, eta: float
    ) -> float:
        """Seconds of hover (mean wind) until an end condition, from ``bat``'s state."""
        cfg = self.config
        veh = self.vehicle
        fp = flight_power(
            np.zeros((1, 3)),
            np.zeros(3),
            self.wind.mean_ned_mps * self._fault_value("wind", np.array([self.time_s]), 1.0, "mul"),
            [alt_amsl_m],
            veh,
            mass_kg=mass_kg,
            faulty_rotor_efficiency=eta,
        )
        p = float(fp.electrical_power_w[0])
        v_m = float(fp.motor_voltage_v[0])
        need = max(round(cfg.end_persistence_s / cfg.dt_s), 1)
        block = 2000
        elapsed = 0
        while elapsed * cfg.dt_s < cfg.max_time_s:
            bs = bat.step(np.full(block, p), cfg.dt_s)
            with np.errstate(divide="ignore"):
                bad = (
                    (~bs.ok)
                    | (bs.voltage_v <= veh.v_b_s_v)
                    | (v_m / np.maximum(bs.voltage_v, 1e-9) >= 1.0)
                )
            idx = np.flatnonzero(bad)
            if idx.size:
                return (elapsed + int(idx[0]) + need) * cfg.dt_s
            elapsed += block
        return cfg.max_time_s

    def run(self, chunk_steps: int = 4000) -> SimResult:
        """Fly to the end as fast as possible."""
        while not self.finished:
            self.advance(chunk_steps)
        return self.result()

    # ------------------------------------------------------------------ output

    def trace(self) -> dict[str, NDArray[Any]]:
        """All samples at the integration rate, concatenated."""
        if not self._chunks:
            raise ValueError("nothing simulated yet")
        return {k: np.concatenate([c[k] for c in self._chunks]) for k in self._chunks[0]}

    def result(self) -> SimResult:
        if not self.finished:
            raise ValueError("the flight has not ended")
        tr = self.trace()
        energy = float(np.sum(tr["power_w"]) * self.config.dt_s)
        meta = {
            "simulator": "flightmargin.sim",
            "navigator": self.navigator_kind,
            "vehicle": self.vehicle.name,
            "end_reason": self.end_reason,
            "end_time_s": self.end_time_s,
            "mission_complete_time_s": self.mission_complete_time_s,
            "true_margin_s": self.true_margin_s,
            "true_energy_j": energy,
            "wind_mean_kmh": self.wind_settings.mean_kmh,
            "wind_gust_kmh": self.wind_settings.gust_kmh,
            "wind_from_deg": self.wind_settings.from_deg,
            "faults": [f"{f.kind}={f.value}@{f.time_s}" for f in self.faults],
            "home_alt_amsl_m": self.home_alt_amsl_m,
            "current_sensor_gain": self.sensor.gain,
            "current_sensor_offset_a": self.sensor.offset_a,
            "mission_seq_convention": "MAVLink/PX4 seq = leg item_index - 1",
            "sample_rate_hz": self.config.record_hz,
        }
        return SimResult(
            record=self._record(tr, meta),
            end_reason=str(self.end_reason),
            end_time_s=float(self.end_time_s or 0.0),
            mission_complete_time_s=self.mission_complete_time_s,
            true_margin_s=self.true_margin_s,
            energy_j=energy,
            legs=self.legs,
            metadata=meta,
        )

    def _record(self, tr: dict[str, NDArray[Any]], meta: dict[str, Any]) -> FlightRecord:
        cfg = self.config
        every = round(1.0 / (cfg.dt_s * cfg.record_hz))
        idx = np.arange(every - 1, len(tr["time_s"]), every)
        if idx.size == 0 or idx[-1] != len(tr["time_s"]) - 1:
            idx = np.append(idx, len(tr["time_s"]) - 1)
        s = {k: v[idx] for k, v in tr.items()}
        vel = self.sensor.velocity(s["vel_ned_mps"])
        cur = self.sensor.current_a(s["current_a"])
        volt = self.sensor.voltage_v(s["voltage_v"])
        home = self.mission.home
        lat = home.lat_deg + np.degrees(s["pos_ned_m"][:, 0] / EARTH_RADIUS_M)
        lon = home.lon_deg + np.degrees(
            s["pos_ned_m"][:, 1] / (EARTH_RADIUS_M * math.cos(math.radians(home.lat_deg)))
        )
        data: dict[str, FloatArray] = {
            "time_s": s["time_s"],  # simulated time, the clock the fault times use
            "v_v_mps": vel[:, 2],
            "v_h_mps": np.hypot(vel[:, 0], vel[:, 1]),
            "voltage_v": volt,
            "current_a": cur,
            "power_w": volt * cur,
            "thrust": s["duty"],
            "alt_m": -s["pos_ned_m"][:, 2],
            "lat_deg": lat,
            "lon_deg": lon,
            "roll_rad": s["roll_rad"],
            "pitch_rad": s["pitch_rad"],
            "yaw_rad": s["yaw_rad"],
            "armed": s["armed"].astype(float),
            "in_air": s["in_air"].astype(float),
            "mission_seq": s["mission_seq"].astype(float),
            "true_soc": s["soc"],
            "true_ocv_v": s["ocv_v"],
            "true_power_w": s["power_w"],
            "true_current_a": s["current_a"],
            "true_voltage_v": s["voltage_v"],
            "wind_n_mps": s["wind_ned_mps"][:, 0],
            "wind_e_mps": s["wind_ned_mps"][:, 1],
            "wind_d_mps": s["wind_ned_mps"][:, 2],
        }
        n = len(idx)
        valid = {k: np.ones(n, dtype=bool) for k in data}
        t_abs = s["time_s"]
        for f in self.faults:
            if f.kind != "dropout" or f.value <= 0:
                continue
            gap = (t_abs >= f.time_s) & (t_abs < f.time_s + f.value)
            if not gap.any():
                continue
            # An importer holds the last value through a gap and marks it invalid.
            last = np.maximum.accumulate(np.where(~gap, np.arange(n), 0))
            for k in data:
                if k == "time_s" or k.startswith("true_") or k.startswith("wind_"):
                    continue
                data[k] = data[k][last]
                valid[k] = valid[k] & ~gap
        return FlightRecord(data=data, valid=valid, source="sim", metadata=meta)
