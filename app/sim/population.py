"""A population of simulated vehicles, to judge the estimators on vehicles they were not made on.

FlightMargin's figures on the project's own hexarotor say little about a vehicle nobody
tuned it for. :func:`draw_vehicle` draws a whole vehicle from an ``np.random.Generator``:
airframe and payload mass, body drag, propellers, motor and ESC efficiency, the pack
(cells in series, capacity, resistances, time constants, ageing), the power module's
calibration, the site (altitude, wind climate) and the autopilot's navigation limits.
Every draw is checked for physical plausibility (:func:`plausibility`) and redrawn if it
fails: a vehicle that cannot hover with a thrust margin at the end of its pack, or whose
hover current is beyond what the pack delivers, is not a vehicle anyone flies.

The ranges (:class:`PopulationRanges`) are those of 1.5-3.5 kg multirotors on 3S/4S packs
of 3-6 Ah, chosen from component data, not from the estimator: nothing here is tuned to
make FlightMargin's figures look good. ``bench/bench_population.py`` runs the user's
workflow on each drawn vehicle.

Also here, the truth the bench measures against:

* :func:`true_hover_margin` - from the pack's state at mission completion, hover in the
  mean wind until the first of the vehicle profile's limits: terminal voltage at V_b,s,
  true SoC at SoC_s, thrust command at delta_T,max (or the pack cannot deliver the power).
  That is what t_m of Eq. (39) promises: time that can still be flown within the limits.
* :func:`airborne_energy_j` - the true electrical energy from take-off to landing.
"""

from __future__ import annotations

import dataclasses
import inspect
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from app.core.mission import commands as cmd
from app.core.mission.model import HomePosition, Mission, MissionItem
from app.core.mission.parse import mission_from_items
from app.core.record import FlightRecord
from app.core.vehicle import NavigationLimits
from app.sim.battery import TruthBattery, cell_ocv_v
from app.sim.physics import flight_power
from app.sim.sensors import SensorSettings
from app.sim.simulator import Simulator
from app.sim.vehicle import MotorParams, RotorParams, TruthBatteryParams, TruthVehicle
from app.sim.wind import WindSettings

CELL_CUTOFF_V = 3.2
"""V_b,s per cell (the paper's 9.6 V for 3S)."""

PACK_KG_PER_AH_CELL = 0.0275
"""LiPo pack mass per Ah per cell in series (a 4 Ah 3S graphene pack is about 0.33 kg)."""

MAX_HOVER_DUTY_AT_CUTOFF = 0.75
"""Hover thrust command at V_b,s at most this: thrust-to-weight >= ~1.8 down to the cut-off."""

MAX_HOVER_C_RATE = 15.0
"""Hover current at most this many times the capacity (a LiPo's continuous rating)."""

HOVER_ENDURANCE_RANGE_S = (300.0, 2400.0)
"""Nominal hover endurance (energy / hover power) a real multirotor has: 5 to 40 minutes."""

CLIMB_POWER_FACTOR = 1.3
SAG_CHECK_SOC = 0.3
"""At SoC 0.3 the pack must still deliver 1.3 x hover power (a climb: R0 and the fast RC pair)
and hover power (all resistances) above V_b,s: a pack that cuts out at 30 % is not flown."""


@dataclass(frozen=True)
class PopulationRanges:
    """Uniform ranges ``(low, high)`` of every drawn quantity (see the module docstring).

    Multiplicative ranges (``*_factor``) scale the paper hexarotor's value
    (:class:`app.sim.vehicle.TruthVehicle` defaults).
    """

    airframe_mass_kg: tuple[float, float] = (1.1, 2.2)
    payload_kg: tuple[float, float] = (0.0, 0.6)
    payload_probability: float = 0.5
    drag_area_xy_m2: tuple[float, float] = (0.03, 0.09)
    drag_area_z_m2: tuple[float, float] = (0.08, 0.20)
    rotor_radius_m: tuple[float, float] = (0.108, 0.140)
    profile_drag_factor: tuple[float, float] = (0.85, 1.20)
    kv_factor: tuple[float, float] = (0.80, 1.10)  # times 920 KV x 3 / cells
    motor_resistance_ohm: tuple[float, float] = (0.07, 0.20)
    no_load_current_a: tuple[float, float] = (0.3, 0.7)
    esc_efficiency: tuple[float, float] = (0.90, 0.97)
    avionics_power_w: tuple[float, float] = (4.0, 12.0)
    cells_4s_probability: float = 0.35
    capacity_ah: tuple[float, float] = (3.0, 6.0)
    r0_cell_ohm: tuple[float, float] = (0.007, 0.013)  # at 4 Ah, scaled by 4 Ah / capacity
    rc_factor: tuple[float, float] = (0.7, 1.4)
    tau1_s: tuple[float, float] = (8.0, 20.0)
    tau2_s: tuple[float, float] = (150.0, 320.0)
    aged_probability: float = 0.4
    aged_capacity_fraction: tuple[float, float] = (0.80, 0.95)
    aged_resistance_factor: tuple[float, float] = (1.15, 1.6)
    current_gain: tuple[float, float] = (0.985, 1.02)
    current_offset_a: tuple[float, float] = (0.0, 0.12)
    home_alt_amsl_m: tuple[float, float] = (0.0, 2500.0)
    wind_mean_kmh: tuple[float, float] = (1.0, 10.0)
    gust_excess_kmh: tuple[float, float] = (6.0, 16.0)
    cruise_speed_mps: tuple[float, float] = (4.0, 8.0)
    max_horizontal_speed_mps: tuple[float, float] = (10.0, 15.0)
    climb_speed_mps: tuple[float, float] = (1.5, 3.5)
    descent_speed_mps: tuple[float, float] = (0.8, 2.0)
    takeoff_speed_mps: tuple[float, float] = (0.8, 2.0)
    land_speed_mps: tuple[float, float] = (0.4, 1.0)
    horizontal_accel_mps2: tuple[float, float] = (1.5, 4.0)
    up_accel_mps2: tuple[float, float] = (2.0, 4.0)
    down_accel_mps2: tuple[float, float] = (1.5, 3.0)
    acceptance_radius_m: tuple[float, float] = (1.0, 3.0)
    navigators: tuple[str, ...] | None = None  # None: every navigator the simulator has


@dataclass(frozen=True)
class Plausibility:
    """What :func:`plausibility` computed for a vehicle (hover at its home altitude, calm air)."""

    hover_power_w: float
    hover_current_a: float
    hover_duty_at_cutoff: float
    hover_endurance_s: float
    reasons: tuple[str, ...]

    @property
    def ok(self) -> bool:
        return not self.reasons


@dataclass(frozen=True)
class PopulationVehicle:
    """One drawn vehicle: the simulator's truth and what its operator knows of it.

    Attributes
    ----------
    index : int
    truth : TruthVehicle
        Airframe, rotors, motors, pack (``truth.battery``), V_b,s, home altitude.
    nav : NavigationLimits
        How its autopilot really flies (the profile only learns the cruise speed from the
        operator).
    navigator : str
        Which simulated navigator flies it (``"px4"``; more when the simulator has them).
    sensors : SensorSettings
        Its power module's calibration.
    wind_mean_kmh, gust_excess_kmh : float
        The site's wind climate: each flight draws a mean of 0.6-1.4 times it, gusts above.
    home : HomePosition
    payload_kg : float
        Part of ``truth.mass_kg``.
    aged : bool
    plausibility : Plausibility
    draws : int
        Draws it took to find a plausible vehicle.
    """

    index: int
    truth: TruthVehicle
    nav: NavigationLimits
    navigator: str
    sensors: SensorSettings
    wind_mean_kmh: float
    gust_excess_kmh: float
    home: HomePosition
    payload_kg: float
    aged: bool
    plausibility: Plausibility
    draws: int = 1

    @property
    def cells_series(self) -> int:
        return self.truth.battery.cells_series

    def flight_wind(self, rng: np.random.Generator) -> WindSettings:
        """One flight's wind from the site's climate."""
        mean = self.wind_mean_kmh * float(rng.uniform(0.6, 1.4))
        return WindSettings(
            mean_kmh=mean,
            gust_kmh=mean + self.gust_excess_kmh * float(rng.uniform(0.7, 1.3)),
            from_deg=float(rng.uniform(0.0, 360.0)),
        )

    def summary(self) -> dict[str, Any]:
        """JSON-ready description (truth parameters, for the bench's output)."""
        t = self.truth
        b = t.battery
        return {
            "index": self.index,
            "mass_kg": t.mass_kg,
            "payload_kg": self.payload_kg,
            "drag_area_xy_m2": t.drag_area_xy_m2,
            "drag_area_z_m2": t.drag_area_z_m2,
            "rotor_radius_m": t.rotor.radius_m,
            "kv_rpm_per_v": t.motor.kv_rpm_per_v,
            "motor_resistance_ohm": t.motor.resistance_ohm,
            "esc_efficiency": t.motor.esc_efficiency,
            "cells_series": b.cells_series,
            "capacity_ah": b.capacity_ah,
            "r0_cell_ohm": b.r0_ohm,
            "aged": self.aged,
            "v_b_s_v": t.v_b_s_v,
            "home_alt_amsl_m": t.home_alt_amsl_m,
            "wind_mean_kmh": self.wind_mean_kmh,
            "navigator": self.navigator,
            "navigation": dataclasses.asdict(self.nav),
            "current_sensor_gain": self.sensors.current_gain,
            "hover_power_w": self.plausibility.hover_power_w,
            "hover_duty_at_cutoff": self.plausibility.hover_duty_at_cutoff,
            "hover_endurance_s": self.plausibility.hover_endurance_s,
            "draws": self.draws,
        }


def _u(rng: np.random.Generator, r: tuple[float, float]) -> float:
    return float(rng.uniform(r[0], r[1]))


def plausibility(truth: TruthVehicle) -> Plausibility:
    """Hover power, current, thrust command at V_b,s and endurance; reasons it is implausible."""
    fp = flight_power(np.zeros((1, 3)), np.zeros(3), np.zeros(3), [truth.home_alt_amsl_m], truth)
    p = float(fp.electrical_power_w[0])
    v_m = float(fp.motor_voltage_v[0])
    b = truth.battery
    nominal_v = 3.7 * b.cells_series
    current = p / nominal_v
    duty = v_m / truth.v_b_s_v
    endurance = b.capacity_ah * 3600.0 * nominal_v / p if p > 0 else math.inf
    reasons = []
    if not (math.isfinite(p) and p > 0):
        reasons.append("no finite hover power")
    if duty > MAX_HOVER_DUTY_AT_CUTOFF:
        reasons.append(f"hover thrust command {duty:.2f} at V_b,s > {MAX_HOVER_DUTY_AT_CUTOFF}")
    if current > MAX_HOVER_C_RATE * b.capacity_ah:
        reasons.append(f"hover current {current:.0f} A > {MAX_HOVER_C_RATE:g}C")
    shape = 1.0 + b.low_soc_rise * math.exp(-SAG_CHECK_SOC / b.low_soc_scale)
    e_pack = b.cells_series * float(cell_ocv_v([SAG_CHECK_SOC])[0])
    # A climb lasts seconds (R0 and the fast RC pair); a hover lasts minutes (all of it).
    for label, power, r_cell in (
        ("a climb", CLIMB_POWER_FACTOR * p, b.r0_ohm + b.r1_ohm),
        ("a long hover", p, b.r0_ohm + b.r1_ohm + b.r2_ohm),
    ):
        r_pack = b.cells_series * r_cell * shape
        disc = e_pack * e_pack - 4.0 * r_pack * power
        v_load = 0.5 * (e_pack + math.sqrt(disc)) if disc >= 0 else 0.0
        if v_load <= truth.v_b_s_v:
            reasons.append(
                f"{label} at SoC {SAG_CHECK_SOC} sags the pack to {v_load:.2f} V <= V_b,s "
                f"{truth.v_b_s_v:.2f} V"
            )
    lo, hi = HOVER_ENDURANCE_RANGE_S
    if not lo <= endurance <= hi:
        reasons.append(f"hover endurance {endurance:.0f} s outside {lo:g}-{hi:g} s")
    return Plausibility(
        hover_power_w=p,
        hover_current_a=current,
        hover_duty_at_cutoff=duty,
        hover_endurance_s=endurance,
        reasons=tuple(reasons),
    )


def _draw_once(
    rng: np.random.Generator, index: int, r: PopulationRanges
) -> tuple[TruthVehicle, NavigationLimits, SensorSettings, dict[str, Any]]:
    cells = 4 if rng.random() < r.cells_4s_probability else 3
    capacity = _u(rng, r.capacity_ah)
    rc = _u(rng, r.rc_factor)
    size = 4.0 / capacity  # a cell of more capacity has proportionally less resistance
    pack = TruthBatteryParams(
        name=f"population-{index} {capacity:.1f}Ah {cells}S",
        cells_series=cells,
        capacity_ah=capacity,
        nominal_voltage_v=3.7 * cells,
        r0_ohm=_u(rng, r.r0_cell_ohm) * size,
        r1_ohm=0.0025 * rc * size,
        tau1_s=_u(rng, r.tau1_s),
        r2_ohm=0.0025 * rc * _u(rng, r.rc_factor) * size,
        tau2_s=_u(rng, r.tau2_s),
    )
    aged = bool(rng.random() < r.aged_probability)
    if aged:
        pack = pack.aged(_u(rng, r.aged_capacity_fraction), _u(rng, r.aged_resistance_factor))
    payload = _u(rng, r.payload_kg) if rng.random() < r.payload_probability else 0.0
    # The pack's mass follows its nominal size (ageing does not make it lighter).
    pack_kg = PACK_KG_PER_AH_CELL * capacity * cells
    base_rotor = RotorParams()
    rotor = dataclasses.replace(
        base_rotor,
        radius_m=_u(rng, r.rotor_radius_m),
        profile_drag_coeff=base_rotor.profile_drag_coeff * _u(rng, r.profile_drag_factor),
    )
    motor = MotorParams(
        kv_rpm_per_v=920.0 * 3.0 / cells * _u(rng, r.kv_factor),
        resistance_ohm=_u(rng, r.motor_resistance_ohm),
        no_load_current_a=_u(rng, r.no_load_current_a),
        esc_efficiency=_u(rng, r.esc_efficiency),
    )
    truth = TruthVehicle(
        name=f"population-{index}",
        mass_kg=_u(rng, r.airframe_mass_kg) + pack_kg + payload,
        rotor=rotor,
        motor=motor,
        drag_area_xy_m2=_u(rng, r.drag_area_xy_m2),
        drag_area_z_m2=_u(rng, r.drag_area_z_m2),
        avionics_power_w=_u(rng, r.avionics_power_w),
        battery=pack,
        v_b_s_v=CELL_CUTOFF_V * cells,
        home_alt_amsl_m=_u(rng, r.home_alt_amsl_m),
    )
    max_h = _u(rng, r.max_horizontal_speed_mps)
    nav = NavigationLimits(
        cruise_speed_mps=min(_u(rng, r.cruise_speed_mps), max_h),
        max_horizontal_speed_mps=max_h,
        climb_speed_mps=_u(rng, r.climb_speed_mps),
        descent_speed_mps=_u(rng, r.descent_speed_mps),
        takeoff_speed_mps=_u(rng, r.takeoff_speed_mps),
        land_speed_mps=_u(rng, r.land_speed_mps),
        horizontal_accel_mps2=_u(rng, r.horizontal_accel_mps2),
        up_accel_mps2=_u(rng, r.up_accel_mps2),
        down_accel_mps2=_u(rng, r.down_accel_mps2),
        acceptance_radius_m=_u(rng, r.acceptance_radius_m),
    )
    sensors = dataclasses.replace(
        SensorSettings(),
        current_gain=_u(rng, r.current_gain),
        current_offset_a=_u(rng, r.current_offset_a),
    )
    navs = r.navigators or available_navigators()
    extra = {
        "payload_kg": payload,
        "aged": aged,
        # In turn, not drawn: balanced in a small population, and a branch with more
        # navigators draws the same vehicles otherwise (figures compare across branches).
        "navigator": str(navs[index % len(navs)]),
        "wind_mean_kmh": _u(rng, r.wind_mean_kmh),
        "gust_excess_kmh": _u(rng, r.gust_excess_kmh),
    }
    return truth, nav, sensors, extra


def draw_vehicle(
    rng: np.random.Generator,
    index: int = 0,
    ranges: PopulationRanges | None = None,
    *,
    max_draws: int = 200,
) -> PopulationVehicle:
    """Draw one plausible vehicle (redrawing implausible ones).

    Parameters
    ----------
    rng : np.random.Generator
    index : int
        Its number in the population (names it).
    ranges : PopulationRanges, optional
    max_draws : int

    Raises
    ------
    RuntimeError
        If no plausible vehicle was drawn in ``max_draws`` attempts (the ranges are wrong).
    """
    r = ranges or PopulationRanges()
    lat = float(rng.uniform(-50.0, 60.0))
    lon = float(rng.uniform(-170.0, 170.0))
    for attempt in range(1, max_draws + 1):
        truth, nav, sensors, extra = _draw_once(rng, index, r)
        check = plausibility(truth)
        if check.ok:
            return PopulationVehicle(
                index=index,
                truth=truth,
                nav=nav,
                navigator=extra["navigator"],
                sensors=sensors,
                wind_mean_kmh=extra["wind_mean_kmh"],
                gust_excess_kmh=extra["gust_excess_kmh"],
                home=HomePosition(lat_deg=lat, lon_deg=lon, alt_amsl_m=truth.home_alt_amsl_m),
                payload_kg=extra["payload_kg"],
                aged=extra["aged"],
                plausibility=check,
                draws=attempt,
            )
    raise RuntimeError(f"no plausible vehicle in {max_draws} draws; check PopulationRanges")


def draw_population(
    n: int, rng: np.random.Generator, ranges: PopulationRanges | None = None
) -> list[PopulationVehicle]:
    """``n`` vehicles, drawn one after the other from ``rng``."""
    if n < 1:
        raise ValueError(f"a population needs at least one vehicle, got {n}")
    return [draw_vehicle(rng, k, ranges) for k in range(n)]


# --------------------------------------------------------------------------- missions


def _latlon(home: HomePosition, north_m: float, east_m: float) -> tuple[float, float]:
    r = 6_371_008.8
    lat = home.lat_deg + math.degrees(north_m / r)
    lon = home.lon_deg + math.degrees(east_m / (r * math.cos(math.radians(home.lat_deg))))
    return lat, lon


def random_waypoint_mission(
    rng: np.random.Generator,
    home: HomePosition,
    *,
    n_waypoints: tuple[int, int] = (3, 9),
    leg_m: tuple[float, float] = (20.0, 130.0),
    alt_m: tuple[float, float] = (8.0, 45.0),
    speed_mps: tuple[float, float] = (2.0, 10.0),
    loiter_probability: float = 0.15,
    speed_change_probability: float = 0.4,
    duration_s: float | None = None,
    cruise_speed_mps: float = 5.0,
    source: str = "random-waypoints",
) -> Mission:
    """A survey-like mission: takeoff, waypoints at random altitudes and speeds, RTL or land.

    Unlike the training patterns of :mod:`app.sim.training` (one kind of motion per
    flight), legs here mix climbs, descents and level flight, speeds change mid-mission
    and some waypoints hold; some missions fly at the vehicle's cruise speed (no speed item).
    With ``duration_s`` the number of waypoints is not drawn: they are added until the
    nominal time (distance over commanded speed, holds; ``cruise_speed_mps`` where no speed
    is set) reaches it, as a planner fills a mission to the pack.
    """
    items: list[MissionItem] = []

    def add(command: int, n: float = 0.0, e: float = 0.0, alt: float = 0.0,
            params: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)) -> None:  # fmt: skip
        positional = command in cmd.POSITIONAL
        lat, lon = _latlon(home, n, e) if positional else (0.0, 0.0)
        items.append(
            MissionItem(
                source_index=len(items) + 1,
                command=command,
                frame=3 if positional else 2,
                params=params,
                lat_deg=lat,
                lon_deg=lon,
                alt_rel_m=alt if positional else 0.0,
            )
        )

    alt = _u(rng, alt_m)
    add(cmd.NAV_TAKEOFF, alt=alt)
    speed = cruise_speed_mps
    if rng.random() < 0.8:
        speed = _u(rng, speed_mps)
        add(cmd.DO_CHANGE_SPEED, params=(1.0, speed, -1.0, 0.0))
    n = e = 0.0
    heading = float(rng.uniform(0.0, 2.0 * math.pi))
    count = int(rng.integers(n_waypoints[0], n_waypoints[1] + 1))
    nominal_s = 0.0
    k = 0
    while (k < count) if duration_s is None else (nominal_s < duration_s and k < 200):
        k += 1
        if rng.random() < speed_change_probability:
            speed = _u(rng, speed_mps)
            add(cmd.DO_CHANGE_SPEED, params=(1.0, speed, -1.0, 0.0))
        heading += float(rng.uniform(-2.4, 2.4))
        d = _u(rng, leg_m)
        n, e = n + d * math.cos(heading), e + d * math.sin(heading)
        alt = float(np.clip(alt + rng.uniform(-15.0, 15.0), alt_m[0], alt_m[1]))
        nominal_s += d / speed
        if rng.random() < loiter_probability:
            hold = _u(rng, (5.0, 30.0))
            nominal_s += hold
            add(cmd.NAV_LOITER_TIME, n, e, alt, params=(hold, 0.0, 0.0, 0.0))
        else:
            add(cmd.NAV_WAYPOINT, n, e, alt)
    if rng.random() < 0.5:
        add(cmd.NAV_RETURN_TO_LAUNCH)
    else:
        add(cmd.NAV_WAYPOINT, 0.0, 0.0, alt)
        add(cmd.NAV_LAND, 0.0, 0.0, 0.0)
    return mission_from_items(items, home, source=source)


# --------------------------------------------------------------------------- simulation


def available_navigators() -> tuple[str, ...]:
    """The simulator's navigators (``app.sim.simulator.NAVIGATORS``), or PX4's alone."""
    from app.sim import simulator

    names = getattr(simulator, "NAVIGATORS", None)
    if names and simulator_supports_navigator():
        return tuple(str(n) for n in names)
    return ("px4",)


def simulator_supports_navigator() -> bool:
    """Whether :class:`app.sim.simulator.Simulator` takes a ``navigator`` keyword."""
    return "navigator" in inspect.signature(Simulator.__init__).parameters


def make_simulator(
    vehicle: PopulationVehicle,
    mission: Mission,
    rng: np.random.Generator,
    *,
    soc0: float = 1.0,
    wind: WindSettings | None = None,
    compute_margin: bool = True,
) -> Simulator:
    """A :class:`Simulator` of ``vehicle`` flying ``mission`` from ``soc0`` in one flight's wind."""
    from app.sim.simulator import SimConfig

    kwargs: dict[str, Any] = {}
    if simulator_supports_navigator():
        kwargs["navigator"] = vehicle.navigator
    return Simulator(
        mission,
        vehicle=vehicle.truth,
        nav=vehicle.nav,
        wind=wind or vehicle.flight_wind(rng),
        rng=rng,
        config=SimConfig(soc0=soc0, compute_margin=compute_margin, sensors=vehicle.sensors),
        **kwargs,
    )


@dataclass(frozen=True)
class HoverMargin:
    """The true flight-time margin: hover from the mission-end state to the first limit.

    ``limit`` is one of ``"v_b_s"``, ``"soc_s"``, ``"delta_t_max"``, ``"power_limit"``,
    ``"none"`` (the time limit), ``"not_completed"`` (the battery ended the mission first).
    """

    margin_s: float
    limit: str
    hover_power_w: float
    soc_start: float
    soc_end: float


def true_hover_margin(
    sim: Simulator,
    *,
    v_b_s_v: float,
    soc_s: float,
    delta_t_max: float,
    max_time_s: float = 7200.0,
) -> HoverMargin:
    """Hover (mean wind, home altitude) from ``sim``'s final pack state until a limit.

    ``sim`` must have finished; when its mission did not complete, the margin is NaN and
    ``limit`` is ``"not_completed"``. The first sample at a limit ends the hover (no
    persistence: in a steady hover the truth's voltage falls monotonically).
    """
    if not sim.finished:
        raise ValueError("the flight has not ended")
    if sim.mission_complete_time_s is None:
        return HoverMargin(math.nan, "not_completed", math.nan, sim.battery.soc, math.nan)
    veh = sim.vehicle
    dt = sim.config.dt_s
    fp = flight_power(
        np.zeros((1, 3)), np.zeros(3), sim.wind.mean_ned_mps, [sim.home_alt_amsl_m], veh
    )
    p, v_m = float(fp.electrical_power_w[0]), float(fp.motor_voltage_v[0])
    bat: TruthBattery = sim.battery.copy()
    soc_start = bat.soc
    block = 2000
    elapsed = 0
    while elapsed * dt < max_time_s:
        bs = bat.step(np.full(block, p), dt)
        with np.errstate(divide="ignore"):
            duty = v_m / np.maximum(bs.voltage_v, 1e-9)
        flags = {
            "power_limit": ~bs.ok,
            "v_b_s": bs.voltage_v <= v_b_s_v,
            "soc_s": bs.soc <= soc_s,
            "delta_t_max": duty >= delta_t_max,
        }
        firsts = {k: int(np.argmax(v)) for k, v in flags.items() if v.any()}
        if firsts:
            limit = min(firsts, key=lambda k: firsts[k])
            k = firsts[limit]
            return HoverMargin((elapsed + k) * dt, limit, p, soc_start, float(bs.soc[k]))
        elapsed += block
    return HoverMargin(max_time_s, "none", p, soc_start, bat.soc)


def airborne_energy_j(record: FlightRecord) -> float:
    """True electrical energy (``true_power_w``, trapezoid) from first take-off to last landing."""
    air = np.flatnonzero(record["in_air"] == 1)
    if air.size < 2:
        return 0.0
    sl = slice(int(air[0]), int(air[-1]) + 1)
    t = record["time_s"][sl]
    p = record["true_power_w"][sl]
    return float(np.sum(0.5 * (p[1:] + p[:-1]) * np.diff(t)))


def soc_starts(
    rng: np.random.Generator, n: int, low: float = 0.4, high: float = 1.0
) -> list[float]:
    """``n`` initial states of charge drawn uniformly in ``[low, high]``."""
    return [float(x) for x in rng.uniform(low, high, size=n)]
