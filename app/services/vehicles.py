"""Vehicle profiles: loading the built-in ones, and composing/rescaling (``make-vehicle``).

:func:`compose_vehicle` starts from a base profile and replaces what is given: a battery,
a power model, the pack's cell arrangement (R_i, R_d, C_d and the OCV curves rescale with
it, :func:`app.core.battery.pack.rescale_pack`), its capacity (C_T = 3600 Q_B eta keeps
its eta, Eq. (20)), the margin limits of Section 3.4 (V_b,s scales with the cells in
series unless given), the cruise speed and the mass. The result is validated as a stored
document would be (:func:`app.services.documents.parse_vehicle` on its own dump), so what
is composed always loads back.

Errors name the parameter in ``location`` (``("capacity_ah",)``); the CLI turns that into
its flag, the API into the body field.
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass
from functools import cache
from importlib import resources
from typing import Any

from app.core.battery.model import BatteryModel, EcmParameters
from app.core.battery.pack import rescale_pack
from app.core.margin import MarginSettings
from app.core.mission.flight_model import FlightModel
from app.core.power import PowerModel
from app.core.vehicle import VehicleProfile
from app.services.documents import (
    MAX_CELLS_PARALLEL,
    MAX_CELLS_SERIES,
    MAX_MASS_KG,
    check_battery,
    dump_battery,
    dump_power_model,
    dump_vehicle,
    json_safe,
    load_json_bytes,
    parse_vehicle,
)
from app.services.errors import InvalidInput, NotFound

CELL_NOMINAL_RANGE_V = (1.8, 4.5)
"""A lithium cell's nominal voltage lies well inside this range."""

_PROFILES_PACKAGE = "app.profiles"


def builtin_names() -> list[str]:
    """Names of the vehicle profiles shipped with FlightMargin."""
    return sorted(
        p.name.removesuffix(".json")
        for p in resources.files(_PROFILES_PACKAGE).iterdir()
        if p.name.endswith(".json")
    )


def builtin_document(name: str) -> dict[str, Any]:
    """The raw JSON of a built-in profile (including published-only tables)."""
    if name not in builtin_names():
        raise NotFound(
            f"no built-in vehicle profile {name!r}; known: {', '.join(builtin_names())}",
            location=("vehicle",),
        )
    raw = resources.files(_PROFILES_PACKAGE).joinpath(f"{name}.json").read_bytes()
    data = load_json_bytes(raw, source=f"built-in profile {name!r}")
    assert isinstance(data, dict)
    return data


@cache
def builtin_vehicle(name: str) -> VehicleProfile:
    """A built-in profile, validated like any uploaded one."""
    return parse_vehicle(builtin_document(name), source=f"built-in profile {name!r}")


def _finite(value: float | None, name: str) -> None:
    if value is None:
        return
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise InvalidInput(f"must be a number, got {value!r}", location=(name,))
    if not math.isfinite(value):
        raise InvalidInput(f"must be a finite number, got {value}", location=(name,))


def _count(value: int | None, name: str, hi: int) -> None:
    if value is None:
        return
    if isinstance(value, bool) or not isinstance(value, int) or not 1 <= value <= hi:
        raise InvalidInput(f"must be an integer from 1 to {hi}, got {value!r}", location=(name,))


def with_capacity(battery: BatteryModel, capacity_ah: float) -> BatteryModel:
    """Same cells, more or less charge: C_T = 3600 Q_B eta (Eq. 20) keeps its eta."""
    ratio = capacity_ah / battery.capacity_ah
    ecm = battery.ecm
    return dataclasses.replace(
        battery,
        capacity_ah=capacity_ah,
        ecm=EcmParameters(
            r_i_ohm=ecm.r_i_ohm, r_d_ohm=ecm.r_d_ohm, c_d_f=ecm.c_d_f, c_t_f=ecm.c_t_f * ratio
        ),
    )


@dataclass(frozen=True, eq=False)
class ComposedVehicle:
    """Result of :func:`compose_vehicle`.

    Attributes
    ----------
    vehicle : VehicleProfile
        The new profile, validated.
    base : VehicleProfile
    changes : tuple of str
        What was replaced, in words (also in the profile's description).
    v_b_s_note : str
        How V_b,s was chosen (given, scaled with the cells, kept).
    cell_note : str
        A warning when the nominal voltage per cell is not a lithium cell's.
    """

    vehicle: VehicleProfile
    base: VehicleProfile
    changes: tuple[str, ...]
    v_b_s_note: str
    cell_note: str

    @property
    def warnings(self) -> tuple[str, ...]:
        return (self.cell_note,) if self.cell_note else ()

    def to_json(self) -> dict[str, Any]:
        """The profile document plus what was done (``make-vehicle --json``)."""
        v = self.vehicle
        b = v.battery
        return json_safe(
            {
                "vehicle": dump_vehicle(v),
                "base": self.base.name,
                "changes": list(self.changes),
                "v_b_s_note": self.v_b_s_note,
                "warnings": list(self.warnings),
                "energy_total_j": b.energy_total_j,
                "hover_power_w": float(v.power_model.power_ahead_w(0.0, 0.0, 0.0)[0]),
            }
        )


def compose_vehicle(
    *,
    base: VehicleProfile,
    battery: BatteryModel | None = None,
    power_model: PowerModel | None = None,
    cells_series: int | None = None,
    cells_parallel: int | None = None,
    capacity_ah: float | None = None,
    delta_t_max: float | None = None,
    v_b_s_v: float | None = None,
    soc_s: float | None = None,
    cruise_speed_mps: float | None = None,
    mass_kg: float | None = None,
    name: str | None = None,
    battery_label: str = "the given battery",
    power_model_label: str = "the given power model",
    flight_model: FlightModel | None = None,
    flight_model_label: str = "the given flight model",
) -> ComposedVehicle:
    """Compose a vehicle profile from ``base`` and the parts given.

    Parameters
    ----------
    base : VehicleProfile
    battery, power_model : optional
        Already parsed (:func:`app.services.documents.parse_battery`, ``parse_power_model``).
    cells_series, cells_parallel : int, optional
        Rearrange the battery's cells.
    capacity_ah : float, optional
        Pack capacity Q_B (C_T scales with it; R_i, R_d, C_d are kept).
    delta_t_max, v_b_s_v, soc_s : float, optional
        Margin limits of Section 3.4. Without ``v_b_s_v``, V_b,s scales with the cells in
        series when they change.
    cruise_speed_mps, mass_kg : float, optional
    name : str, optional
        Default: the base's name.
    battery_label, power_model_label, flight_model_label : str
        How the parts are named in the profile's description (a file name, an id).
    flight_model : FlightModel, optional
        How the vehicle flies its legs (``fit-flight``); default: the base's, if any.

    Raises
    ------
    InvalidInput
        With ``location`` the parameter's name.
    """
    for key, value in (
        ("capacity_ah", capacity_ah), ("delta_t_max", delta_t_max), ("v_b_s_v", v_b_s_v),
        ("soc_s", soc_s), ("cruise_speed_mps", cruise_speed_mps), ("mass_kg", mass_kg),
    ):  # fmt: skip
        _finite(value, key)
    _count(cells_series, "cells_series", MAX_CELLS_SERIES)
    _count(cells_parallel, "cells_parallel", MAX_CELLS_PARALLEL)
    changes: list[str] = []

    pack = base.battery
    if battery is not None:
        pack = battery
        changes.append(f"battery from {battery_label}")
    if cells_series is not None or cells_parallel is not None:
        s = pack.cells_series if cells_series is None else cells_series
        p = pack.cells_parallel if cells_parallel is None else cells_parallel
        if (s, p) != (pack.cells_series, pack.cells_parallel):
            old = f"{pack.cells_series}S{pack.cells_parallel}P"
            try:
                pack = rescale_pack(pack, s, p)
            except ValueError as exc:
                raise InvalidInput(
                    f"cannot rescale the battery: {exc}", location=("cells_series",)
                ) from None
            changes.append(f"cells rearranged {old} -> {s}S{p}P")
    if capacity_ah is not None:
        if not capacity_ah > 0:
            raise InvalidInput(f"must be positive, got {capacity_ah}", location=("capacity_ah",))
        pack = with_capacity(pack, float(capacity_ah))
        changes.append(f"capacity {capacity_ah:g} Ah")
    check_battery(pack, source="the composed battery")

    per_cell_v = pack.nominal_voltage_v / pack.cells_series
    cell_note = ""
    if not CELL_NOMINAL_RANGE_V[0] <= per_cell_v <= CELL_NOMINAL_RANGE_V[1]:
        cell_note = (
            f"note: {per_cell_v:.2f} V nominal per cell is not a lithium cell's; check that "
            f"the battery's cells_series ({pack.cells_series}) is right"
        )

    model = base.power_model
    if power_model is not None:
        model = power_model
        changes.append(f"power model from {power_model_label}")

    s0, s1 = base.battery.cells_series, pack.cells_series
    margin = base.margin
    v_b_s_note = ""
    if v_b_s_v is not None:
        v_b_s = float(v_b_s_v)
        v_b_s_note = "(given)"
    elif s1 != s0:
        v_b_s = margin.v_b_s_v * s1 / s0
        v_b_s_note = (
            f"(scaled from {margin.v_b_s_v:.2f} V with the cells in series, {s0}S -> {s1}S)"
        )
        changes.append(f"V_b,s scaled to {v_b_s:.2f} V")
    else:
        v_b_s = margin.v_b_s_v
    new_delta = margin.delta_t_max if delta_t_max is None else float(delta_t_max)
    new_soc_s = margin.soc_s if soc_s is None else float(soc_s)
    if not 0.0 < new_delta <= 1.0:
        raise InvalidInput(f"must be in (0, 1], got {new_delta}", location=("delta_t_max",))
    if not v_b_s > 0:
        raise InvalidInput(f"must be positive, got {v_b_s}", location=("v_b_s_v",))
    if not 0.0 <= new_soc_s < 1.0:
        raise InvalidInput(f"must be in [0, 1), got {new_soc_s}", location=("soc_s",))
    margin = MarginSettings(delta_t_max=new_delta, v_b_s_v=v_b_s, soc_s=new_soc_s)
    ocv_full = float(pack.ocv_of_soc(1.0))
    if not margin.v_b_s_v < ocv_full:
        raise InvalidInput(
            f"V_b,s {margin.v_b_s_v:.2f} V is not below the battery's full-charge OCV "
            f"{ocv_full:.2f} V: no charge would be usable",
            location=("v_b_s_v",),
        )
    for key, value in (("delta_t_max", delta_t_max), ("v_b_s_v", v_b_s_v), ("soc_s", soc_s)):
        if value is not None:
            changes.append(f"{key} {value:g}")

    navigation = base.navigation
    if cruise_speed_mps is not None:
        if not cruise_speed_mps > 0:
            raise InvalidInput(
                f"must be positive, got {cruise_speed_mps}", location=("cruise_speed_mps",)
            )
        if cruise_speed_mps > navigation.max_horizontal_speed_mps:
            raise InvalidInput(
                f"{cruise_speed_mps:g} m/s exceeds the profile's maximum horizontal speed "
                f"{navigation.max_horizontal_speed_mps:g} m/s",
                location=("cruise_speed_mps",),
            )
        navigation = dataclasses.replace(navigation, cruise_speed_mps=float(cruise_speed_mps))
        changes.append(f"cruise speed {cruise_speed_mps:g} m/s")
    new_mass = base.mass_kg
    if mass_kg is not None:
        if not 0 < mass_kg <= MAX_MASS_KG:
            raise InvalidInput(
                f"must be positive (at most {MAX_MASS_KG:g} kg), got {mass_kg}",
                location=("mass_kg",),
            )
        new_mass = float(mass_kg)
        changes.append(f"mass {mass_kg:g} kg")

    if flight_model is not None:
        changes.append(f"flight model from {flight_model_label}")

    new_name = (base.name if name is None else name).strip()
    if not new_name:
        raise InvalidInput("must not be empty", location=("name",))
    if len(new_name) > 200:
        raise InvalidInput("must be at most 200 characters", location=("name",))
    description = base.description
    if changes:
        description = f"made by make-vehicle from {base.name}: " + "; ".join(changes)
    vehicle = VehicleProfile(
        name=new_name,
        battery=pack,
        power_model=model,
        margin=margin,
        navigation=navigation,
        mass_kg=new_mass,
        rotors=base.rotors,
        # Eq. (33)'s prior was fitted to the base battery's voltages.
        thrust_voltage_alpha=base.thrust_voltage_alpha if s1 == s0 else None,
        description=description,
        flight_model=base.flight_model if flight_model is None else flight_model,
    )
    # What evaluate/replay/the API will do with the document, before it exists.
    document = json.loads(json.dumps(dump_vehicle(vehicle), allow_nan=False))
    vehicle = parse_vehicle(document, source="the composed vehicle")
    return ComposedVehicle(vehicle, base, tuple(changes), v_b_s_note, cell_note)


__all__ = [
    "ComposedVehicle",
    "builtin_document",
    "builtin_names",
    "builtin_vehicle",
    "compose_vehicle",
    "dump_battery",
    "dump_power_model",
    "with_capacity",
]
