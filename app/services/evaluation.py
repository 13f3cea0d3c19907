"""Go/no-go for a mission on a vehicle: the report the CLI prints and the API returns.

:func:`evaluate` wraps :func:`app.core.mission.evaluate.evaluate_mission` with what a
service needs around it:

* the start SoC either given or from a rested pack voltage, through the fuzzy SoC(OCV)
  of the battery (Table 4 / Eq. (36)'s inverse model);
* optional extra hover time, flown at the last waypoint before the landing;
* guards that make nonsense a refusal, never a GO: a power model that predicts zero,
  negative or non-finite power on this mission's segments, a verdict computed from
  non-finite numbers;
* :meth:`EvaluationReport.to_json`: exactly the keys of ``flightmargin evaluate --json``
  plus ``schema_version``, the vehicle's name, the mission in native form, every leg's
  coordinates and the point of no return's leg and position, so a map can draw it.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from app.core.battery.initial import initial_soc
from app.core.mission.evaluate import MissionEvaluation, evaluate_mission
from app.core.mission.legs import Leg, plan_legs
from app.core.mission.model import Mission
from app.core.mission.parse import MissionError, mission_to_native
from app.core.mission.profile import velocity_profile
from app.core.power import MassModel
from app.core.vehicle import VehicleProfile
from app.services.documents import TrainingWind, json_safe, training_wind
from app.services.errors import InvalidInput, located
from app.services.missions import parse_mission

REPORT_SCHEMA_VERSION = 1
MAX_EXTRA_HOVER_S = 24 * 3600.0
MAX_WIND_MPS = 60.0
"""A forecast wind above this (216 km/h) is a typing error, not a flying day."""
WIND_MARGIN_MPS = 2.0
"""How far a forecast may lie outside the training flights' mean winds before the report
says the power model is extrapolating (a flight's mean wind already moves by about this
much with its gusts)."""


def wind_warning(wind_mps: float, trained: TrainingWind) -> str | None:
    """A sentence when the forecast wind is outside what the power model has seen."""
    if trained.low_mps is None or trained.high_mps is None:
        return (
            f"forecast wind {wind_mps:.1f} m/s: the power model's training flights carry no "
            "wind estimate, so whether it has seen such wind is unknown (its power is for "
            "ground speed in the winds it was trained in)"
        )
    if trained.low_mps - WIND_MARGIN_MPS <= wind_mps <= trained.high_mps + WIND_MARGIN_MPS:
        return None
    side = "stronger" if wind_mps > trained.high_mps else "calmer"
    return (
        f"forecast wind {wind_mps:.1f} m/s is {side} than the {trained.low_mps:.1f}-"
        f"{trained.high_mps:.1f} m/s of the {trained.with_estimate} training flights with a "
        "wind estimate: the power model (on ground speed) is extrapolating, so E_R and t_m "
        "may be off by more than their band; train it on flights in such wind"
    )


def _check_range(
    value: object, name: str, what: str, *, units: str, unit: str, high: float, note: str = ""
) -> None:
    """``value`` is a finite number in [0, high], else an InvalidInput located at ``name``."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise InvalidInput(f"{what} must be a number of {units}, got {value!r}", location=(name,))
    if not (math.isfinite(value) and 0.0 <= value <= high):
        raise InvalidInput(
            f"{what} must be 0-{high:.0f} {unit}{note}, got {value!r}", location=(name,)
        )


def check_soc0(soc0: float, *, name: str = "soc0") -> float:
    """The one rule for a start SoC, used by evaluate, sim and replay: a number in (0, 1].

    An empty pack (0) cannot fly a mission; the simulator and the evaluation agree.
    """
    if isinstance(soc0, bool) or not isinstance(soc0, int | float):
        raise InvalidInput(f"must be a number, got {soc0!r}", location=(name,))
    if not (math.isfinite(soc0) and 0.0 < soc0 <= 1.0):
        raise InvalidInput(
            f"must be a state of charge in (0, 1] (1 = full), got {soc0!r}",
            location=(name,),
        )
    return float(soc0)


def soc_from_rested_voltage(vehicle: VehicleProfile, voltage_v: float) -> float:
    """SoC of a pack at rest from its terminal voltage (= OCV after rest), fuzzy SoC(OCV).

    Raises
    ------
    InvalidInput
        The voltage is not finite, or outside the pack's OCV range by more than 5 %
        (a wrong pack or a wrong cell count), or the pack is empty.
    """
    b = vehicle.battery
    loc = ("rested_voltage_v",)
    if isinstance(voltage_v, bool) or not isinstance(voltage_v, int | float):
        raise InvalidInput(f"rested voltage must be a number, got {voltage_v!r}", location=loc)
    ocv_lo, ocv_hi = float(b.ocv_of_soc(0.0)), float(b.ocv_of_soc(1.0))
    if not (math.isfinite(voltage_v) and 0.95 * ocv_lo <= voltage_v <= 1.05 * ocv_hi):
        raise InvalidInput(
            f"rested voltage {voltage_v!r} V is outside the OCV range {ocv_lo:.2f}-{ocv_hi:.2f} V "
            f"of the vehicle's {b.cells_series}S battery {b.name!r}: wrong pack or cell count?",
            location=loc,
        )
    soc = initial_soc(b, float(voltage_v), 0.0).soc  # the estimator's own start, at rest
    if voltage_v >= ocv_hi:
        soc = 1.0
    if not soc > 0.0:
        raise InvalidInput(
            f"rested voltage {voltage_v:g} V means an empty pack (SoC 0): charge it",
            location=loc,
        )
    return soc


@dataclass(frozen=True, eq=False)
class EvaluationReport:
    """Result of :func:`evaluate`.

    Attributes
    ----------
    evaluation : MissionEvaluation
        Everything the core found (arrays included).
    vehicle : VehicleProfile
    soc0 : float
        Start SoC used.
    soc0_source : str
        ``"given"``, ``"default (full pack)"`` or ``"rested voltage 12.35 V"``.
    rested_voltage_v : float or None
    extra_hover_s : float
    wind_mps : float or None
        The forecast mean wind the operator gave (m/s), checked against the training
        flights' (:class:`TrainingWind`); it does not enter E_R or t_m.
    payload_kg : float or None
        The payload the operator gave (kg): an input of a power model with a mass model.
    """

    evaluation: MissionEvaluation
    vehicle: VehicleProfile
    soc0: float
    soc0_source: str
    rested_voltage_v: float | None
    extra_hover_s: float
    wind_mps: float | None = None
    payload_kg: float | None = None
    payload_assumed_kg: float | None = None
    """The payload the power model predicted for (None without a mass model)."""
    pack: dict[str, Any] | None = None
    """The physical pack named (:func:`app.services.packs.evaluate_on_pack`): its estimate
    and ``pack_health``; None on the nominal profile."""

    @property
    def feasible(self) -> bool:
        return self.evaluation.feasible

    @property
    def mission(self) -> Mission:
        return self.evaluation.mission

    def to_json(self) -> dict[str, Any]:
        """The ``evaluate --json`` object plus what a map needs; JSON-safe (no NaN)."""
        ev = self.evaluation
        out = ev.to_dict()
        legs = ev.legs
        home = ev.mission.home
        prev = (home.lat_deg, home.lon_deg, 0.0)
        leg_rows = []
        for k, lg in enumerate(legs):
            leg_rows.append(
                {
                    "leg": k,
                    "item_index": int(lg.item_index),
                    "kind": lg.kind,
                    "from": {"lat_deg": prev[0], "lon_deg": prev[1], "alt_m": prev[2]},
                    "to": {"lat_deg": lg.lat_deg, "lon_deg": lg.lon_deg, "alt_m": lg.alt_rel_m},
                    "north_m": lg.north_m,
                    "east_m": lg.east_m,
                    "horizontal_m": lg.horizontal_m,
                    "hold_s": lg.hold_s,
                    "can_return": bool(ev.waypoints.can_return[k]),
                }
            )
            prev = (lg.lat_deg, lg.lon_deg, lg.alt_rel_m)
        pnr_leg = ev.point_of_no_return_leg
        trained = training_wind(self.vehicle.power_model)
        out.update(
            {
                "schema_version": REPORT_SCHEMA_VERSION,
                "vehicle": self.vehicle.name,
                "soc0_source": self.soc0_source,
                "rested_voltage_v": self.rested_voltage_v,
                "extra_hover_s": self.extra_hover_s,
                "wind_mps": self.wind_mps,
                "payload_kg": self.payload_kg,
                "payload_assumed_kg": self.payload_assumed_kg,
                "training_payloads_kg": (
                    None
                    if self.vehicle.power_model.mass is None
                    else list(self.vehicle.power_model.mass.trained_payloads_kg)
                ),
                "training_wind_mps": (
                    None if trained.low_mps is None else [trained.low_mps, trained.high_mps]
                ),
                "mission_native": mission_to_native(ev.mission),
                "home": {
                    "lat_deg": home.lat_deg,
                    "lon_deg": home.lon_deg,
                    "alt_amsl_m": home.alt_amsl_m,
                },
                "legs": leg_rows,
                "point_of_no_return_leg": pnr_leg,
                "point_of_no_return": (
                    None
                    if pnr_leg is None
                    else {
                        "lat_deg": legs[pnr_leg].lat_deg,
                        "lon_deg": legs[pnr_leg].lon_deg,
                        "alt_m": legs[pnr_leg].alt_rel_m,
                    }
                ),
            }
        )
        if self.pack is not None:
            out["pack"] = self.pack
            out["pack_health"] = self.pack["pack_health"]
        return json_safe(out)


def _with_extra_hover(legs: tuple[Leg, ...], extra_s: float) -> tuple[Leg, ...]:
    """Add ``extra_s`` of hover at the last leg end before the landing descent."""
    airborne = [k for k, lg in enumerate(legs) if lg.kind not in ("land", "takeoff")]
    k = airborne[-1] if airborne else len(legs) - 1
    out = list(legs)
    out[k] = dataclasses.replace(legs[k], hold_s=legs[k].hold_s + extra_s)
    return tuple(out)


def evaluate(
    mission: Mission,
    vehicle: VehicleProfile,
    *,
    soc0: float | None = None,
    rested_voltage_v: float | None = None,
    extra_hover_s: float = 0.0,
    wind_mps: float | None = None,
    payload_kg: float | None = None,
) -> EvaluationReport:
    """Is there enough battery for ``mission`` on ``vehicle``?

    Parameters
    ----------
    mission : Mission
        From :func:`app.services.missions.parse_mission`.
    vehicle : VehicleProfile
        From :func:`app.services.documents.parse_vehicle` (or a stored one).
    soc0 : float in (0, 1], optional
        Start SoC. Default 1 (full) unless ``rested_voltage_v`` is given.
    rested_voltage_v : float, optional
        Pack voltage after rest; turned into SoC by the fuzzy SoC(OCV). Not with ``soc0``.
    extra_hover_s : float >= 0
        Hover time added at the last waypoint before landing (a reserve the operator
        wants to keep, or a planned wait).
    wind_mps : float in [0, 60], optional
        The forecast mean wind, m/s. The power model takes ground speed, so it is not an
        input to E_R; the report warns when it lies outside the winds of the power model's
        training flights (:func:`wind_warning`).
    payload_kg : float in [0, 1000], optional
        The payload carried (kg). With a power model that has a mass model
        (``train-power --mass-kg``) it scales the power by ``((m + payload) / m)^1.5``; a
        payload outside the trained ones is flagged and widens the E_R band
        (:meth:`app.core.power.MassModel.extrapolation_share`). Without a mass model the
        same law from the vehicle's ``mass_kg`` (its training flights taken as flown
        without payload, so the band widens), and refused if the vehicle has no mass.

    Raises
    ------
    InvalidInput
        Bad SoC/voltage/hover, a mission that never leaves the ground, a power model that
        gives non-positive or non-finite power on this mission.
    """
    if soc0 is not None and rested_voltage_v is not None:
        raise InvalidInput(
            "give either soc0 or rested_voltage_v, not both", location=("rested_voltage_v",)
        )
    start_std = 0.0  # a start charge given is taken as known
    if rested_voltage_v is not None:
        start = soc_from_rested_voltage(vehicle, rested_voltage_v)
        source = f"rested voltage {rested_voltage_v:g} V"
        # the SoC(OCV) uncertainty at that voltage: a source of the t_m band
        start_std = (
            0.0 if start >= 1.0 else initial_soc(vehicle.battery, rested_voltage_v, 0.0).soc_std
        )
    elif soc0 is not None:
        start = check_soc0(soc0)
        source = "given"
    else:
        start, source = 1.0, "default (full pack)"
    _check_range(extra_hover_s, "extra_hover_s", "extra hover time",
                 units="seconds", unit="s", high=MAX_EXTRA_HOVER_S)  # fmt: skip
    if wind_mps is not None:
        _check_range(wind_mps, "wind_mps", "wind", units="m/s", unit="m/s",
                     high=MAX_WIND_MPS, note=" (a mean wind speed)")  # fmt: skip
    payload_notes: list[str] = []
    if payload_kg is None and vehicle.power_model.mass is not None:
        mass = vehicle.power_model.mass
        payload_notes.append(
            f"no payload given: the power model takes one, so the mission is predicted for "
            f"the heaviest payload it was trained on, {mass.default_payload_kg:g} kg (the "
            "pessimistic side); give the payload (--payload-kg, payload_kg) to predict for it"
        )
        vehicle = dataclasses.replace(
            vehicle, power_model=vehicle.power_model.for_payload(mass.default_payload_kg)
        )
    if payload_kg is not None:
        _check_range(payload_kg, "payload_kg", "payload", units="kg", unit="kg",
                     high=MAX_PAYLOAD_KG, note="")  # fmt: skip
        vehicle, payload_notes = _with_payload(vehicle, float(payload_kg))
    try:
        legs = plan_legs(mission, vehicle.navigation)
        if legs and extra_hover_s > 0:
            legs = _with_extra_hover(legs, float(extra_hover_s))
        prof = velocity_profile(legs, vehicle.navigation) if legs else None
    except MissionError as exc:
        raise located(exc, source=mission.source) from None
    if prof is not None and prof.duration_s.size:
        # Before Eqs. (34)-(39): zero or negative power makes any mission "free" (GO).
        with np.errstate(all="ignore"):
            power = vehicle.power_model.power_ahead_w(prof.v_v_mps, prof.v_h_mps, 0.0)
        if not (np.all(np.isfinite(power)) and np.all(power > 0)):
            k = int(np.argmin(np.where(np.isfinite(power), power, -np.inf)))
            raise InvalidInput(
                f"the power model predicts {float(power[k]):.6g} W at v_v = "
                f"{prof.v_v_mps[k]:.2f} m/s, v_h = {prof.v_h_mps[k]:.2f} m/s (segment {k}, "
                f"item {int(prof.item_index[k])}): a power model must give positive power "
                "on every segment; it is not usable for this mission",
                location=(f"vehicle {vehicle.name!r}", "field power_model"),
            )
    try:
        with np.errstate(all="ignore"):
            ev = evaluate_mission(mission, vehicle, start, legs=legs, soc0_std=start_std)
    except MissionError as exc:
        raise located(exc, source=mission.source) from None
    numbers = (
        ev.energy_required_j,
        ev.mission_time_s,
        ev.flight_time_margin_s,
        ev.soc_final,
        ev.soc_min,
        *ev.energy_required_band_j,
        *ev.flight_time_margin_band_s,
    )
    if not all(math.isfinite(x) for x in numbers):
        raise InvalidInput(
            "the evaluation gives non-finite numbers for this vehicle (check its battery "
            "and margin limits); no verdict",
            location=(f"vehicle {vehicle.name!r}",),
        )
    if wind_mps is not None:
        warning = wind_warning(float(wind_mps), training_wind(vehicle.power_model))
        if warning is not None:
            ev = dataclasses.replace(ev, warnings=(*ev.warnings, warning))
    if payload_notes:
        ev = dataclasses.replace(ev, warnings=(*ev.warnings, *payload_notes))
    return EvaluationReport(
        evaluation=ev,
        vehicle=vehicle,
        soc0=start,
        soc0_source=source,
        rested_voltage_v=None if rested_voltage_v is None else float(rested_voltage_v),
        extra_hover_s=float(extra_hover_s),
        wind_mps=None if wind_mps is None else float(wind_mps),
        payload_kg=None if payload_kg is None else float(payload_kg),
        payload_assumed_kg=vehicle.power_model.payload_kg
        if vehicle.power_model.mass is not None
        else None,
    )


MAX_PAYLOAD_KG = 1000.0


def _with_payload(vehicle: VehicleProfile, payload_kg: float) -> tuple[VehicleProfile, list[str]]:
    """The vehicle with its power model predicting for ``payload_kg``, and what to say."""
    model = vehicle.power_model
    notes = []
    mass = model.mass
    if mass is None:
        # A payload must enter the prediction or be refused (a heavier vehicle predicted as
        # the one the model was trained on errs on the unsafe side). Without a trained mass
        # law, momentum theory from the vehicle's own mass, the model's flights taken as
        # flown empty: any payload then lies outside them and widens the band.
        if vehicle.mass_kg is None:
            raise InvalidInput(
                f"a payload of {payload_kg:g} kg cannot enter the prediction: the power model "
                "was trained without a mass (train-power --mass-kg) and the vehicle states "
                "none (make-vehicle --mass-kg)",
                location=("payload_kg",),
            )
        mass = MassModel(vehicle.mass_kg, (0.0,))
        model = dataclasses.replace(model, mass=mass)
        notes.append(
            f"the power model was trained without a mass: the payload scales its power by "
            f"((m + payload) / m)^{mass.exponent:g} from the vehicle's {vehicle.mass_kg:g} kg, "
            "its training flights taken as flown without payload"
        )
    outside = mass.outside_kg(payload_kg)
    if outside > 0:
        trained = ", ".join(f"{p:g}" for p in mass.trained_payloads_kg)
        share = mass.extrapolation_share(payload_kg)
        notes.append(
            f"payload {payload_kg:g} kg is {outside:g} kg outside the payloads the power "
            f"model was trained on ({trained} kg): the mass law extrapolates, and the E_R band "
            f"is widened by +/-{share:.1%} of the power (mass exponent 1 to 2)"
        )
    return dataclasses.replace(vehicle, power_model=model.for_payload(payload_kg)), notes


def evaluate_file(
    content: bytes,
    vehicle: VehicleProfile,
    *,
    filename: str,
    soc0: float | None = None,
    rested_voltage_v: float | None = None,
    extra_hover_s: float = 0.0,
    wind_mps: float | None = None,
    payload_kg: float | None = None,
) -> dict[str, Any]:
    """The report JSON of a stored mission file, parsed again exactly as the CLI parses a
    file: what ``POST /api/missions/{id}/evaluations`` computes (in a worker process,
    :mod:`app.api.compute`). Parameters as :func:`evaluate`."""
    report = evaluate(
        parse_mission(content, filename=filename), vehicle, soc0=soc0,
        rested_voltage_v=rested_voltage_v, extra_hover_s=extra_hover_s, wind_mps=wind_mps,
        payload_kg=payload_kg,
    )  # fmt: skip
    return report.to_json()
