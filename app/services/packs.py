"""Physical packs (issue 20): their fields checked, their estimate as JSON, and the
pre-flight check on a named pack's estimate instead of the nominal profile.

Shared by the API (``/api/packs``, the evaluation's ``pack_id``, the vehicle connect's
``pack``) and the CLI (``evaluate --pack``); the rows are read and written by
:mod:`app.db.packs`, the estimate is :mod:`app.core.battery.pack_history`'s.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

from app.core.battery.model import BatteryModel
from app.core.battery.pack_history import (
    MAX_RESISTANCE_RATIO,
    MIN_CAPACITY_FRACTION,
    HealthThresholds,
    PackBatteries,
    PackState,
    pack_batteries,
    widen_band,
)
from app.core.mission.model import Mission
from app.core.vehicle import VehicleProfile
from app.services.errors import InvalidInput

CHEMISTRIES = ("LiPo", "LiHV", "Li-ion", "LiFePO4")
"""Chemistries a pack may be (the battery models are lithium: SoC(OCV) of a lithium cell)."""
MAX_CAPACITY_AH = 1000.0
MAX_CELLS = 400
CAPACITY_RATIO_RANGE = (0.5, 2.0)
"""A pack's nominal capacity within this ratio of its battery model's: else the model is
not this pack's (its OCV per unit charge would be wrong by more than that)."""


def thresholds_from(
    min_capacity_fraction: float | None = None, max_resistance_ratio: float | None = None
) -> HealthThresholds:
    """The health thresholds, defaults :data:`MIN_CAPACITY_FRACTION` (0.8 of the nominal
    capacity) and :data:`MAX_RESISTANCE_RATIO` (1.5 times the model's R_i)."""
    return HealthThresholds(
        min_capacity_fraction=(
            MIN_CAPACITY_FRACTION if min_capacity_fraction is None else min_capacity_fraction
        ),
        max_resistance_ratio=(
            MAX_RESISTANCE_RATIO if max_resistance_ratio is None else max_resistance_ratio
        ),
    )


@dataclass(frozen=True)
class PackFields:
    """A pack as given (checked by :func:`check_pack`)."""

    name: str
    serial: str
    chemistry: str
    cells_series: int
    capacity_ah: float
    notes: str = ""


def check_pack(fields: PackFields, battery: BatteryModel, *, source: str = "body") -> PackFields:
    """The pack's fields, trimmed, or :class:`InvalidInput` naming the field.

    Its cells must be its battery model's (the model's OCV is per pack), its nominal
    capacity within :data:`CAPACITY_RATIO_RANGE` of the model's.
    """
    name = fields.name.strip()
    if not name or len(name) > 200:
        raise InvalidInput("must be 1 to 200 characters", location=(source, "field name"))
    serial = fields.serial.strip()
    if len(serial) > 200:
        raise InvalidInput("must be at most 200 characters", location=(source, "field serial"))
    chem = next((c for c in CHEMISTRIES if c.lower() == fields.chemistry.strip().lower()), None)
    if chem is None:
        raise InvalidInput(
            f"must be one of {', '.join(CHEMISTRIES)}, got {fields.chemistry!r}",
            location=(source, "field chemistry"),
        )
    cells = fields.cells_series
    if isinstance(cells, bool) or not isinstance(cells, int) or not 1 <= cells <= MAX_CELLS:
        raise InvalidInput(
            f"must be an integer from 1 to {MAX_CELLS} (cells in series), got {cells!r}",
            location=(source, "field cells_series"),
        )
    if cells != battery.cells_series:
        raise InvalidInput(
            f"the pack has {cells} cells in series but its battery model {battery.name!r} "
            f"has {battery.cells_series}: give the pack's battery model",
            location=(source, "field cells_series"),
        )
    cap = fields.capacity_ah
    if isinstance(cap, bool) or not isinstance(cap, int | float) or not math.isfinite(cap):
        raise InvalidInput(
            f"must be a number of Ah, got {cap!r}", location=(source, "field capacity_ah")
        )
    if not 0 < cap <= MAX_CAPACITY_AH:
        raise InvalidInput(
            f"must be above 0 and at most {MAX_CAPACITY_AH:g} Ah, got {cap:g} Ah",
            location=(source, "field capacity_ah"),
        )
    lo, hi = CAPACITY_RATIO_RANGE
    if not lo <= cap / battery.capacity_ah <= hi:
        raise InvalidInput(
            f"{cap:g} Ah is not a capacity of the battery model {battery.name!r} "
            f"({battery.capacity_ah:g} Ah; {lo:g} to {hi:g} times it is accepted)",
            location=(source, "field capacity_ah"),
        )
    if len(fields.notes) > 2000:
        raise InvalidInput("must be at most 2000 characters", location=(source, "field notes"))
    return PackFields(
        name=name, serial=serial, chemistry=chem, cells_series=cells,
        capacity_ah=float(cap), notes=fields.notes,
    )  # fmt: skip


def _num(x: float | None) -> float | None:
    return None if x is None or not math.isfinite(x) else float(x)


def estimate_json(state: PackState) -> dict[str, Any]:
    """The pack's current estimate (units in the keys) and its ``pack_health``."""
    c, r = state.capacity, state.resistance
    th = state.thresholds
    return {
        "estimate": {
            "capacity_ah": None if c is None else _num(c.value),
            "capacity_std_ah": None if c is None else _num(c.std),
            "capacity_fraction": _num(state.capacity_fraction),
            "capacity_slope_ah_per_cycle": None if c is None else _num(c.slope_per_cycle),
            "resistance_ohm": None if r is None else _num(r.value),
            "resistance_std_ohm": None if r is None else _num(r.std),
            "resistance_ratio": _num(state.resistance_ratio),
            "resistance_slope_ohm_per_cycle": None if r is None else _num(r.slope_per_cycle),
            "nominal_capacity_ah": state.nominal_capacity_ah,
            "nominal_resistance_ohm": state.nominal_resistance_ohm,
            "n_flights": max(0 if c is None else c.n_flights, 0 if r is None else r.n_flights),
        },
        "pack_health": {
            "flag": state.health_flag,
            "reasons": list(state.health_reasons),
            "min_capacity_fraction": th.min_capacity_fraction,
            "max_resistance_ratio": th.max_resistance_ratio,
        },
    }


def pack_summary(pack_id: int, name: str, state: PackState) -> dict[str, Any]:
    """What an evaluation or a live estimate says of the pack it used."""
    est = estimate_json(state)
    return {"id": pack_id, "name": name, **est}


def check_pack_fits(pack_battery: BatteryModel, vehicle_cells: int, *, field: str) -> None:
    """A pack flies a vehicle whose battery has its cells in series (V_b,s, V_b,min of the
    vehicle's margin settings are for that pack), else :class:`InvalidInput` at ``field``."""
    if pack_battery.cells_series != vehicle_cells:
        raise InvalidInput(
            f"the pack is {pack_battery.cells_series}S but the vehicle's battery is "
            f"{vehicle_cells}S: it does not fit this vehicle",
            location=(field,) if field.startswith("--") else ("body", field),
        )


def vehicle_for_pack(vehicle: VehicleProfile, batteries: PackBatteries) -> VehicleProfile:
    """The vehicle with the pack's central battery (never better than the profile's)."""
    return dataclasses.replace(vehicle, battery=batteries.central)


def evaluate_on_pack(
    mission: Mission,
    vehicle: VehicleProfile,
    state: PackState,
    *,
    pack_battery: BatteryModel,
    pack_id: int,
    pack_name: str,
    **kwargs: Any,
) -> Any:
    """:func:`app.services.evaluation.evaluate` on the pack's estimate (module docstring).

    ``pack_battery`` is the pack's battery model (it replaces the vehicle's). The central
    figures are on the pack's central battery; the t_m band is widened by the
    pack's estimate (its pessimistic and optimistic batteries, 1.96 sigma, as one more
    independent source: :func:`app.core.battery.pack_history.widen_band`), and the verdict
    is taken at the widened band's pessimistic edge. The report gains ``pack`` (the pack,
    its estimate and ``pack_health``) and the band source ``pack``.
    """
    from app.services.evaluation import evaluate  # evaluation imports nothing of packs

    vehicle = dataclasses.replace(vehicle, battery=pack_battery)
    batteries = pack_batteries(pack_battery, state)
    central = evaluate(mission, vehicle_for_pack(vehicle, batteries), **kwargs)
    pess = evaluate(mission, dataclasses.replace(vehicle, battery=batteries.pessimistic), **kwargs)
    opt = evaluate(mission, dataclasses.replace(vehicle, battery=batteries.optimistic), **kwargs)
    ev = central.evaluation
    t_m = ev.flight_time_margin_s
    p_s, o_s = pess.evaluation.flight_time_margin_s, opt.evaluation.flight_time_margin_s
    band = widen_band(t_m, ev.flight_time_margin_band_s, p_s, o_s)
    sources = dict(ev.flight_time_margin_sources_s)
    sources["pack"] = (max(t_m - min(p_s, o_s), 0.0), max(max(p_s, o_s) - t_m, 0.0))
    feasible = bool(ev.feasible_central and band[0] >= 0.0)
    reason = ev.reason
    if ev.feasible and not feasible:
        reason = (
            f"the pessimistic edge of the margin band with the pack's estimate is "
            f"{band[0]:.0f} s: not feasible over the whole band"
        )
    warnings = list(ev.warnings)
    if state.health_flag:
        warnings.append(f"pack health: {pack_name!r} is below its health threshold: "
                        + "; ".join(state.health_reasons))  # fmt: skip
    ev = dataclasses.replace(
        ev, flight_time_margin_band_s=band, flight_time_margin_sources_s=sources,
        feasible=feasible, reason=reason, warnings=tuple(warnings),
    )  # fmt: skip
    summary = pack_summary(pack_id, pack_name, state)
    summary["battery_factors"] = {
        "capacity": batteries.capacity_factor,
        "resistance": batteries.resistance_factor,
    }
    return dataclasses.replace(central, evaluation=ev, pack=summary)


def evaluate_file_on_pack(
    content: bytes,
    vehicle: VehicleProfile,
    *,
    filename: str,
    state: PackState,
    pack_battery: BatteryModel,
    pack_id: int,
    pack_name: str,
    **kwargs: Any,
) -> dict[str, Any]:
    """The report JSON of a stored mission file on a named pack: what
    ``POST /api/missions/{id}/evaluations`` with ``pack`` computes, in a worker process
    (:mod:`app.api.compute`); as :func:`app.services.evaluation.evaluate_file`."""
    from app.services.missions import parse_mission

    report = evaluate_on_pack(
        parse_mission(content, filename=filename), vehicle, state, pack_battery=pack_battery,
        pack_id=pack_id, pack_name=pack_name, **kwargs,
    )  # fmt: skip
    out: dict[str, Any] = report.to_json()
    return out
