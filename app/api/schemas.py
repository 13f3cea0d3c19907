"""Pydantic schemas at the API boundary.

Requests forbid unknown fields (a typo is a 422, never silently ignored) and refuse NaN
and infinity. Profile documents (battery, power model, vehicle JSON as the CLI writes
them) are not modelled here: they are read by the services' own validating loaders,
the same ones that read files.
"""

from __future__ import annotations

from datetime import datetime
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

from app.core.vehicle import NavigationLimits
from app.services.evaluation import MAX_EXTRA_HOVER_S, MAX_WIND_MPS

MAX_ID = 2**31 - 1


class Request(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)


class Response(BaseModel):
    model_config = ConfigDict(from_attributes=True)


# --- batteries and power models -----------------------------------------------------------


class BatteryOut(Response):
    id: int
    name: str
    capacity_ah: float = Field(description="pack capacity Q_B, Ah")
    nominal_voltage_v: float = Field(description="pack nominal voltage, V")
    cells_series: int
    cells_parallel: int
    source: str = Field(description="where it came from: built-in, upload, fit job ...")
    builtin: bool
    created_at: datetime
    updated_at: datetime


class BatteryDetail(BatteryOut):
    document: dict[str, Any] = Field(description="the battery document (fit-battery --json)")


class PowerModelOut(Response):
    id: int
    name: str
    source: str
    builtin: bool
    created_at: datetime
    updated_at: datetime


class PowerModelDetail(PowerModelOut):
    document: dict[str, Any] = Field(description="the power model document (train-power --out)")


# --- vehicles -----------------------------------------------------------------------------


class MarginIn(Request):
    """The operator's limits of Section 3.4."""

    delta_t_max: float = Field(ge=0.01, le=1, description="delta_T,max, 0-1 (paper 0.78)")
    v_b_s_v: float = Field(ge=0.5, le=1500, description="V_b,s, V (paper 9.6 V for 3S)")
    soc_s: float = Field(ge=0, lt=1, description="SoC_s, 0-1 (paper 0.10)")


class MarginPatch(Request):
    delta_t_max: float | None = Field(default=None, ge=0.01, le=1)
    v_b_s_v: float | None = Field(default=None, ge=0.5, le=1500)
    soc_s: float | None = Field(default=None, ge=0, lt=1)


_NAV_DOC = "m, m/s, m/s^2 (PX4 parameter defaults when left out)"


class NavigationIn(Request):
    """How the autopilot flies a mission; fields left out keep PX4's defaults."""

    cruise_speed_mps: float | None = Field(default=None, ge=0.01, le=100)
    max_horizontal_speed_mps: float | None = Field(default=None, ge=0.01, le=100)
    climb_speed_mps: float | None = Field(default=None, ge=0.01, le=100)
    descent_speed_mps: float | None = Field(default=None, ge=0.01, le=100)
    takeoff_speed_mps: float | None = Field(default=None, ge=0.01, le=100)
    land_speed_mps: float | None = Field(default=None, ge=0.01, le=100)
    horizontal_accel_mps2: float | None = Field(default=None, ge=0.01, le=100)
    up_accel_mps2: float | None = Field(default=None, ge=0.01, le=100)
    down_accel_mps2: float | None = Field(default=None, ge=0.01, le=100)
    acceptance_radius_m: float | None = Field(default=None, ge=0.01, le=10_000)
    takeoff_alt_m: float | None = Field(default=None, ge=0.01, le=10_000)
    rtl_return_alt_m: float | None = Field(default=None, ge=0.01, le=10_000)

    def values(self) -> dict[str, float]:
        return {k: v for k, v in self.model_dump().items() if v is not None}


assert set(NavigationIn.model_fields) == set(NavigationLimits.__dataclass_fields__)

MAVLINK_URL = Field(
    default=None,
    max_length=500,
    pattern=r"^(udpin|udpout|udp|tcpin|tcpout|tcp|serial)://\S+$",
    description="where the vehicle's MAVLink is, e.g. udpin://127.0.0.1:14550",
)
NAME = Field(min_length=1, max_length=200, pattern=r"^\S(.*\S)?$")


class VehicleCreate(Request):
    name: str = NAME
    battery_id: int = Field(ge=1, le=MAX_ID)
    power_model_id: int = Field(ge=1, le=MAX_ID)
    margin: MarginIn
    navigation: NavigationIn = Field(default_factory=NavigationIn)
    mass_kg: float | None = Field(default=None, ge=0.01, le=1000, description="take-off mass, kg")
    rotors: int | None = Field(default=None, ge=1, le=64)
    mavlink_url: str | None = MAVLINK_URL
    thrust_voltage_alpha: tuple[float, float] | None = Field(
        default=None, description="Eq. (33) prior [alpha_1, alpha_2] from earlier flights"
    )
    description: str = Field(default="", max_length=10_000)
    flight_model: dict[str, Any] | None = Field(
        default=None, description="how it flies its legs (flightmargin fit-flight), optional"
    )


class VehicleUpdate(Request):
    """Fields to change; ``margin`` and ``navigation`` merge into the stored ones."""

    name: str | None = Field(default=None, min_length=1, max_length=200, pattern=r"^\S(.*\S)?$")
    battery_id: int | None = Field(default=None, ge=1, le=MAX_ID)
    power_model_id: int | None = Field(default=None, ge=1, le=MAX_ID)
    margin: MarginPatch | None = None
    navigation: NavigationIn | None = None
    mass_kg: float | None = Field(default=None, ge=0.01, le=1000)
    rotors: int | None = Field(default=None, ge=1, le=64)
    mavlink_url: str | None = MAVLINK_URL
    thrust_voltage_alpha: tuple[float, float] | None = None
    description: str | None = Field(default=None, max_length=10_000)
    flight_model: dict[str, Any] | None = Field(
        default=None, description="how it flies its legs (flightmargin fit-flight), optional"
    )

    def changes(self) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for key in self.model_fields_set:
            value = getattr(self, key)
            if key == "margin" and value is not None:
                value = {k: v for k, v in value.model_dump().items() if v is not None}
            elif key == "navigation" and value is not None:
                value = value.values()
            elif value is None and key in ("name", "battery_id", "power_model_id", "description"):
                continue
            out[key] = value
        return out


class VehicleCompose(Request):
    """As ``flightmargin make-vehicle``: start from a stored vehicle and replace parts."""

    name: str = NAME
    base_vehicle_id: int = Field(ge=1, le=MAX_ID, description="the vehicle to start from (--from)")
    battery_id: int | None = Field(default=None, ge=1, le=MAX_ID, description="--battery")
    power_model_id: int | None = Field(default=None, ge=1, le=MAX_ID, description="--power-model")
    cells_series: int | None = Field(default=None, ge=1, le=400, description="--cells-series")
    cells_parallel: int | None = Field(default=None, ge=1, le=1000, description="--cells-parallel")
    capacity_ah: float | None = Field(default=None, ge=0.001, le=2000, description="--capacity-ah")
    delta_t_max: float | None = Field(default=None, ge=0.01, le=1, description="--delta-t-max")
    v_b_s_v: float | None = Field(default=None, ge=0.5, le=1500, description="--v-b-s, V")
    soc_s: float | None = Field(default=None, ge=0, lt=1, description="--soc-s")
    cruise_speed_mps: float | None = Field(default=None, ge=0.01, le=100)
    mass_kg: float | None = Field(default=None, ge=0.01, le=1000)
    mavlink_url: str | None = MAVLINK_URL


class VehicleOut(Response):
    id: int
    name: str
    description: str
    battery_id: int
    power_model_id: int
    mass_kg: float | None = Field(description="take-off mass, kg")
    rotors: int | None
    mavlink_url: str | None
    margin: dict[str, float] = Field(description="delta_t_max (0-1), v_b_s_v (V), soc_s (0-1)")
    navigation: dict[str, float] = Field(description=_NAV_DOC)
    thrust_voltage_alpha: list[float] | None
    flight_model: dict[str, Any] | None
    builtin: bool
    created_at: datetime
    updated_at: datetime


class VehicleDetail(VehicleOut):
    profile: dict[str, Any] = Field(description="the full vehicle profile (make-vehicle --out)")


class ComposedOut(Response):
    vehicle: VehicleOut
    battery_created: bool = Field(description="a rescaled pack was stored as a new battery")
    composition: dict[str, Any] = Field(description="what make-vehicle reports")


# --- missions and evaluations -------------------------------------------------------------


class MissionOut(Response):
    id: int
    name: str
    filename: str
    size_bytes: int
    sha256: str
    file_format: str = Field(description="qgc-plan, qgc-wpl, mavlink-items or native")
    firmware: str
    n_items: int
    warnings: list[str]
    created_at: datetime


class MissionDetail(MissionOut):
    parsed: dict[str, Any] = Field(description="the mission in FlightMargin's native JSON")


class EvaluationCreate(Request):
    """Take-off charge: ``soc0`` (0-1], or the pack's rested voltage (V), not both."""

    vehicle_id: int = Field(ge=1, le=MAX_ID)
    soc0: float | None = Field(default=None, description="state of charge at take-off, (0, 1]")
    rested_voltage_v: float | None = Field(
        default=None, description="rested pack voltage (V), turned into SoC by SoC(OCV)"
    )
    extra_hover_s: float = Field(
        default=0.0, ge=0, le=MAX_EXTRA_HOVER_S, description="extra hover time to plan for, s"
    )
    wind_mps: float | None = Field(
        default=None,
        ge=0,
        le=MAX_WIND_MPS,
        description="forecast mean wind, m/s: checked against the power model's training "
        "flights (a warning when it has not seen such wind); not an input to E_R",
    )
    payload_kg: float | None = Field(
        default=None,
        ge=0,
        le=1000,
        description="payload carried, kg: an input of a power model trained with a vehicle "
        "mass (a warning and a wider band outside its trained payloads)",
    )
    pack_id: int | None = Field(
        default=None,
        ge=1,
        le=MAX_ID,
        description="the physical pack fitted (GET /api/packs): the check uses its estimated "
        "capacity and resistance, with their doubt in the band, instead of the nominal profile",
    )
    pack: str | None = Field(
        default=None, min_length=1, max_length=200, description="the pack by name (or id)"
    )

    @model_validator(mode="after")
    def _one_charge(self) -> EvaluationCreate:
        if self.pack_id is not None and self.pack is not None:
            raise ValueError("give the pack by pack_id or by pack, not both")
        if (self.soc0 is None) == (self.rested_voltage_v is None):
            raise ValueError("give exactly one of soc0 and rested_voltage_v")
        return self


class EvaluationOut(BaseModel):
    """The ``flightmargin evaluate --json`` report, plus where it is stored."""

    model_config = ConfigDict(extra="allow")

    id: int
    mission_id: int
    vehicle_id: int
    created_at: datetime
    feasible: bool
    reason: str
    energy_required_j: float | None = Field(description="E_R, J")
    energy_required_band_j: list[float | None]
    flight_time_margin_s: float | None = Field(
        description="t_m flown on the battery circuit, s (Eq. (39) in flight_time_margin_eq39_s)"
    )
    flight_time_margin_band_s: list[float | None]
    mission_time_s: float | None
    point_of_no_return_index: int | None


# --- jobs ---------------------------------------------------------------------------------


class JobOut(Response):
    id: str
    kind: Literal["fit-battery", "train-power"]
    state: Literal["queued", "running", "succeeded", "failed", "cancelled"]
    backend: str
    params: dict[str, Any]
    progress: dict[str, Any] = Field(
        description="stage, fraction 0-1; training: subsystem, iteration, n_iterations, "
        "best_cost, best_clusters, best_m"
    )
    result: dict[str, Any] | None = Field(
        description="fit: battery_id and the fit; training: power_model_id and the report"
    )
    error: str | None
    cancel_requested: bool
    created_at: datetime
    started_at: datetime | None
    finished_at: datetime | None


class Health(BaseModel):
    status: Literal["ok"]
    database: str
    jobs: str
    version: str


# --- packs --------------------------------------------------------------------------------


class PackCreate(Request):
    """A physical pack: a thing of a battery model, fitted to a vehicle for each flight."""

    name: str = Field(min_length=1, max_length=200, description="name or label on the pack")
    serial: str = Field(default="", max_length=200, description="serial number, if any")
    chemistry: str = Field(default="LiPo", max_length=32, description="LiPo, LiHV, Li-ion ...")
    cells_series: int = Field(ge=1, le=400, description="cells in series (S)")
    capacity_ah: float = Field(gt=0, le=1000, description="nominal (rated) capacity, Ah")
    battery_id: int = Field(ge=1, le=MAX_ID, description="its battery model (GET /api/batteries)")
    notes: str = Field(default="", max_length=2000)
