"""The one serialisation contract: pydantic schemas of every stored document.

A battery, a power model and a vehicle profile are JSON documents. They are read by the
CLI (files), the REST API (request bodies and uploads) and the database (stored JSON);
all three go through the ``parse_*`` functions here, so they accept and refuse exactly
the same things, and through the ``dump_*`` functions, so they write the same JSON.

Every document carries ``kind`` (what it is, ``flightmargin.vehicle/1`` as other tools
already read it) and ``version`` (its schema version, ``1``), and loading checks both: a
battery uploaded as a power model, or a future schema, is refused with a message that
says so. Files written before ``version`` existed are read as the version in ``kind``.
Battery and power-model files from early runs carry no ``kind`` at all and are still
read when they look like one; a vehicle profile must say ``kind``.

Bounds are physical, not only types: a mass of 0 kg, 2.5 cells in series, a capacity of
1e12 Ah, NaN anywhere, a flat OCV curve, a power model with negative hover power, a
V_b,s that is not a lithium cell's cut-off: each is refused with the field named,
because each would otherwise give a GO (issue 8). The bounds are wide enough for every
multirotor from a 250 g quad to a 500 kg cargo octocopter.

NaN and infinity are handled one way (:func:`json_safe`): never read (JSON's ``NaN`` and
``Infinity`` literals are refused by :func:`load_json_bytes`, NaN in a parsed body is
refused by the schemas), and written as ``null`` where a computed statistic is not
finite (a condition number of infinity, a mean over no samples).

Extending the vehicle: an optional section (say a flight-time model) is one more field of
:class:`VehicleDoc` with a default of ``None`` plus its line in
:func:`parse_vehicle`/:func:`dump_vehicle`; old files stay valid and ``extra="forbid"``
still refuses misspelt sections.
"""

from __future__ import annotations

import codecs
import json
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Annotated, Any

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from app.core.battery.model import BatteryModel, EcmParameters, ResistanceScale
from app.core.fuzzy import TrapezoidTS
from app.core.margin import MarginSettings
from app.core.power import FuzzySubsystem, MassModel, PowerModel
from app.core.serial import json_safe
from app.core.vehicle import NavigationLimits, VehicleProfile
from app.services.errors import InvalidInput, PayloadTooLarge

# --------------------------------------------------------------------------- constants

BATTERY_KIND = "flightmargin.battery"
POWER_MODEL_KIND = "flightmargin.power_model"
VEHICLE_KIND = "flightmargin.vehicle"
SCHEMA_VERSION = 1
SUPPORTED_VERSIONS = frozenset({1})


def kind_tag(base: str, version: int = SCHEMA_VERSION) -> str:
    """``kind`` as written: ``flightmargin.vehicle/1`` (the form other tools already read)."""
    return f"{base}/{version}"


MAX_DOCUMENT_BYTES = 16_000_000
"""Largest JSON document (battery, power model, vehicle) read by default."""

MAX_JSON_DEPTH = 64
"""Deepest nesting of arrays/objects accepted; every document here needs fewer than 10."""

# Physical bounds (all inclusive unless a strict inequality is written).
MAX_CELLS_SERIES = 400  # a 1,500 V pack of 3.7 V cells
MAX_CELLS_PARALLEL = 1000
MAX_CAPACITY_AH = 2000.0
MAX_PACK_VOLTAGE_V = 1500.0
MIN_CELL_R_I_OHM = 5e-5  # 0.05 mOhm: below any real cell's internal resistance
MIN_CELL_R_D_OHM = 1e-5  # the diffusion branch of a real cell: 1-50 mOhm; 0.01 mOhm is none
MAX_CELL_R_D_OHM = 2.0
TAU_RANGE_S = (0.1, 3600.0)  # R_d C_d of a lithium cell: seconds to minutes
MIN_MASS_KG = 0.01  # the lightest multirotors weigh about 20 g
MIN_DELTA_T_MAX = 0.1  # a maximum thrust fraction below any hover: the vehicle cannot fly
MAX_CELL_R_I_OHM = 2.0
MIN_CELL_OCV_SPAN_V = 0.1  # full to empty changes a lithium cell's OCV by > 0.5 V
CELL_OCV_RANGE_V = (1.0, 5.0)
MAX_CELL_OCV_DIP_V = 0.1  # OCV(SoC) may wiggle where fuzzy rules overlap (a 2-3 rule fit of
# a real cell dips 40-90 mV; the EKF reads the curve through its running maximum) but no
# real curve falls by more
MAX_CELL_OCV_SLOPE_V = 50.0  # per unit SoC: a cell's steepest knee (3.0 -> 3.4 V in 5 %) is ~8
MAX_SOC_OF_OCV_DIP = 0.02  # SoC(OCV) may wiggle by this much, no more
MAX_SOC_ROUND_TRIP = 0.1  # |SoC(OCV(s)) - s|: the paper's own pair is within 0.05
CELL_V_B_S_RANGE_V = (1.8, 4.5)  # cut-off voltages of Li-ion, LiPo, LiFePO4, LTO cells
ETA_RANGE = (0.5, 1.1)  # C_T / (3600 Q_B), Eq. (20)
MAX_MASS_KG = 1000.0
MAX_ROTORS = 64
MAX_POWER_W = 1e6
MIN_HOVER_POWER_W = 1.0  # a 30 g micro quadcopter hovers on ~7 W; below 1 W nothing flies
MIN_SPEED_MPS = 0.1  # slower than any navigator holds a path: a speed this low is a typo
MAX_RULES = 200
MAX_CLUSTERS = 200
SUBSYSTEM_INPUTS = (("v_v_mps", "v_h_mps"), ("v_v_mps", "v_h_mps", "e_p_w"))
# ``train-power --model linear``: one-rule subsystems on (v_v, v_h, v_h^2) [+ e_p]
LINEAR_SUBSYSTEM_INPUTS = (
    (("v_v_mps", "v_h_mps", "v_h_sq_m2ps2"),),
    (("v_v_mps", "v_h_mps", "v_h_sq_m2ps2", "e_p_w"), ("v_v_mps", "v_h_mps", "v_h_sq_m2ps2")),
)

# --------------------------------------------------------------------------- JSON policy

__all__ = [
    "dump_battery",
    "dump_power_model",
    "dump_vehicle",
    "dumps",
    "json_safe",
    "load_json_bytes",
    "parse_battery",
    "parse_power_model",
    "parse_vehicle",
    "training_wind",
]


def dumps(obj: Any, *, indent: int | None = 1) -> str:
    """``json.dumps`` after :func:`json_safe`, never writing NaN or Infinity."""
    return json.dumps(json_safe(obj), indent=indent, allow_nan=False)


_OPEN, _CLOSE = np.array([ord("["), ord("{")]), np.array([ord("]"), ord("}")])


def json_depth(raw: bytes) -> int:
    """Deepest nesting of ``[``/``{`` in JSON text (brackets inside strings ignored),
    without recursion and without building anything: vectorised over the bytes.

    A quote opens or closes a string unless an odd run of backslashes precedes it; a
    bracket counts when an even number of such quotes precede it.
    """
    a = np.frombuffer(raw, dtype=np.uint8)
    brackets = np.flatnonzero(np.isin(a, _OPEN) | np.isin(a, _CLOSE))
    if brackets.size == 0:
        return 0
    quotes = np.flatnonzero(a == ord('"'))
    if quotes.size:
        backslash = a == ord("\\")
        if backslash.any():
            run = np.cumsum(backslash)  # backslashes so far; minus those before the run:
            run -= np.maximum.accumulate(np.where(backslash, 0, run))
            before = np.where(quotes > 0, run[np.maximum(quotes - 1, 0)], 0)
            quotes = quotes[before % 2 == 0]  # escaped quotes do not delimit strings
        outside = np.searchsorted(quotes, brackets) % 2 == 0
        brackets = brackets[outside]
    step = np.where(np.isin(a[brackets], _OPEN), 1, -1)
    return int(np.cumsum(step).max(initial=0))


def _refuse_constant(name: str) -> Any:
    raise ValueError(f"{name} is not a JSON number (write null for a missing value)")


def decode_text(raw: bytes, *, source: str) -> str:
    """UTF-8 text, with or without a byte-order mark; UTF-16/32 named as such."""
    for bom, name in (
        (codecs.BOM_UTF32_LE, "UTF-32"),
        (codecs.BOM_UTF32_BE, "UTF-32"),
        (codecs.BOM_UTF16_LE, "UTF-16"),
        (codecs.BOM_UTF16_BE, "UTF-16"),
    ):
        if raw.startswith(bom):
            raise InvalidInput(f"the file is {name} text; save it as UTF-8", location=(source,))
    try:
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise InvalidInput(
            f"not a UTF-8 text file (byte {exc.start} is not UTF-8)", location=(source,)
        ) from None


def load_json_bytes(raw: bytes, *, source: str, max_bytes: int = MAX_DOCUMENT_BYTES) -> object:
    """Parse a JSON document safely.

    A UTF-8 byte-order mark is skipped; UTF-16/32 is refused by name; nesting deeper than
    :data:`MAX_JSON_DEPTH` is refused before parsing (so no ``RecursionError`` anywhere
    later); the non-standard literals ``NaN``, ``Infinity`` and ``-Infinity`` are refused.

    Raises
    ------
    PayloadTooLarge
        More than ``max_bytes``.
    InvalidInput
        Anything else, naming ``source`` and the line and column.
    """
    if len(raw) > max_bytes:
        raise PayloadTooLarge(
            f"the document is {len(raw)} bytes, larger than the {max_bytes} byte limit",
            location=(source,),
        )
    text = decode_text(raw, source=source)
    if not text.strip():
        raise InvalidInput("the file is empty", location=(source,))
    depth = json_depth(raw)
    if depth > MAX_JSON_DEPTH:
        raise InvalidInput(
            f"JSON nested {depth} levels deep; at most {MAX_JSON_DEPTH} are accepted",
            location=(source,),
        )
    return parse_json_text(text, source=source)


def parse_json_text(text: str, *, source: str) -> object:
    """``json.loads`` with the project's rules (no NaN literals; errors located): for text
    already decoded and depth-checked (:func:`load_json_bytes` does both first)."""
    try:
        return json.loads(text, parse_constant=_refuse_constant)
    except json.JSONDecodeError as exc:
        raise InvalidInput(
            f"not valid JSON ({exc.msg} at line {exc.lineno} column {exc.colno})",
            location=(source,),
        ) from None
    except ValueError as exc:  # from _refuse_constant
        raise InvalidInput(f"not valid JSON: {exc}", location=(source,)) from None


# --------------------------------------------------------------------------- schemas

Finite = Annotated[float, Field(allow_inf_nan=False)]
Positive = Annotated[float, Field(gt=0, allow_inf_nan=False)]


class _Doc(BaseModel):
    """Strict: a string is not a number, 2.5 is not an integer, unknown fields are errors."""

    model_config = ConfigDict(strict=True, extra="forbid", frozen=True)


class TrapezoidRuleDoc(_Doc):
    trapezoid: Annotated[list[Finite], Field(min_length=4, max_length=4)]
    slope: Finite
    intercept: Finite

    # Points are not required to be ordered: the paper's Table 3 has rules with c < b,
    # which trapezoid_membership reads as written (ERRATA).


class TrapezoidTSDoc(_Doc):
    rules: list[TrapezoidRuleDoc] = Field(min_length=1, max_length=MAX_RULES)


class EcmDoc(_Doc):
    r_i_ohm: Annotated[float, Field(gt=0, le=100.0, allow_inf_nan=False)]
    r_d_ohm: Annotated[float, Field(gt=0, le=100.0, allow_inf_nan=False)]
    c_d_f: Annotated[float, Field(gt=0, le=1e8, allow_inf_nan=False)]
    c_t_f: Annotated[float, Field(gt=0, le=1e10, allow_inf_nan=False)]


class ResistanceScaleDoc(_Doc):
    soc: list[Annotated[float, Field(ge=-0.5, le=1.5, allow_inf_nan=False)]] = Field(
        min_length=2, max_length=200
    )
    factor: list[Annotated[float, Field(gt=0, le=20.0, allow_inf_nan=False)]] = Field(
        min_length=2, max_length=200
    )

    @model_validator(mode="after")
    def _table(self) -> ResistanceScaleDoc:
        if len(self.soc) != len(self.factor):
            raise ValueError("soc and factor must have the same length")
        if any(b <= a for a, b in zip(self.soc, self.soc[1:], strict=False)):
            raise ValueError("soc points must be strictly increasing")
        return self


class BatteryDoc(_Doc):
    kind: str | None = None
    version: int | None = None
    name: Annotated[str, Field(min_length=1, max_length=200)]
    capacity_ah: Annotated[float, Field(gt=0, le=MAX_CAPACITY_AH, allow_inf_nan=False)]
    nominal_voltage_v: Annotated[float, Field(gt=0, le=MAX_PACK_VOLTAGE_V, allow_inf_nan=False)]
    cells_series: Annotated[int, Field(ge=1, le=MAX_CELLS_SERIES)] = 1
    cells_parallel: Annotated[int, Field(ge=1, le=MAX_CELLS_PARALLEL)] = 1
    ecm: EcmDoc
    ocv_of_soc: TrapezoidTSDoc
    soc_of_ocv: TrapezoidTSDoc
    fit_stats: dict[str, Any] = Field(default_factory=dict)
    resistance_scale: ResistanceScaleDoc | None = None
    # The paper's published inverse table, kept beside the fitted one in the built-in profile.
    soc_of_ocv_published: TrapezoidTSDoc | None = None


class SubsystemDoc(_Doc):
    inputs: list[str]
    clusters: Annotated[int, Field(ge=1, le=MAX_CLUSTERS)] | None = None
    fcm_exponent_m: Annotated[float, Field(gt=1.0, le=20.0, allow_inf_nan=False)]
    centers: list[list[Finite]] = Field(min_length=1, max_length=MAX_CLUSTERS)
    consequents: list[list[Finite]] = Field(min_length=1, max_length=MAX_CLUSTERS)


class WindowErrorDoc(BaseModel):
    model_config = ConfigDict(strict=True, extra="allow", frozen=True)
    window_s: list[Positive]
    rms_w: list[Annotated[float, Field(ge=0, allow_inf_nan=False)]]


class PowerValidationDoc(BaseModel):
    """Validation statistics; the ones the evaluation's band uses are typed and bounded."""

    model_config = ConfigDict(strict=True, extra="allow", frozen=True)
    n_samples: Annotated[int, Field(ge=0)] | None = None
    bias_w: Finite | None = None
    rmse_w: Annotated[float, Field(ge=0, allow_inf_nan=False)] | None = None
    residual_std_w: Annotated[float, Field(ge=0, allow_inf_nan=False)] | None = None
    window_mean_error: WindowErrorDoc | None = None


class MassModelDoc(_Doc):
    form: str | None = None
    vehicle_mass_kg: Annotated[float, Field(gt=0, le=100_000, allow_inf_nan=False)]
    exponent: Annotated[float, Field(gt=0, le=5.0, allow_inf_nan=False)] = 1.5
    trained_payloads_kg: list[Annotated[float, Field(ge=0, le=100_000, allow_inf_nan=False)]] = (
        Field(default_factory=list, max_length=10_000)
    )


class PowerModelDoc(_Doc):
    kind: str | None = None
    version: int | None = None
    subsystem1: SubsystemDoc
    subsystem2: SubsystemDoc
    maf_window: Annotated[int, Field(ge=1, le=1_000_000)] = 10
    sample_period_s: Annotated[float, Field(gt=0, le=60.0, allow_inf_nan=False)] = 0.1
    validation: PowerValidationDoc = Field(default_factory=PowerValidationDoc)
    training: dict[str, Any] = Field(default_factory=dict)
    mass_model: MassModelDoc | None = None
    """Absent in documents written before the mass model (they load as before: no mass)."""


class MarginDoc(_Doc):
    delta_t_max: Annotated[float, Field(ge=MIN_DELTA_T_MAX, le=1.0, allow_inf_nan=False)]
    v_b_s_v: Annotated[float, Field(gt=0, le=MAX_PACK_VOLTAGE_V, allow_inf_nan=False)]
    soc_s: Annotated[float, Field(ge=0, lt=1.0, allow_inf_nan=False)]


def _speed(default: float, hi: float = 100.0, lo: float = MIN_SPEED_MPS) -> Any:
    return Field(default=default, ge=lo, le=hi, allow_inf_nan=False)


class NavigationDoc(_Doc):
    """PX4 multicopter defaults where a field is absent (names in app.core.vehicle)."""

    cruise_speed_mps: float = _speed(5.0)
    max_horizontal_speed_mps: float = _speed(12.0)
    climb_speed_mps: float = _speed(3.0, 50.0)
    descent_speed_mps: float = _speed(1.5, 50.0)
    takeoff_speed_mps: float = _speed(1.5, 50.0)
    land_speed_mps: float = _speed(0.7, 20.0)
    horizontal_accel_mps2: float = _speed(3.0, 100.0)
    up_accel_mps2: float = _speed(4.0, 100.0)
    down_accel_mps2: float = _speed(3.0, 100.0)
    acceptance_radius_m: float = _speed(2.0, 1000.0)
    takeoff_alt_m: float = _speed(2.5, 1000.0)
    rtl_return_alt_m: float = _speed(60.0, 10_000.0)


class FlightModelDoc(_Doc):
    """How this vehicle flies its legs (:class:`app.core.mission.flight_model.FlightModel`);
    the ranges are the core's ``BOUNDS``, checked again when the model is built."""

    kind: str | None = None
    speed_ratio: Finite = 1.0
    takeoff_speed_mps: Finite | None = None
    climb_speed_mps: Finite | None = None
    descent_speed_mps: Finite | None = None
    land_speed_mps: Finite | None = None
    horizontal_accel_mps2: Finite | None = None
    vertical_accel_mps2: Finite | None = None
    corner_angle_deg: list[Finite] | None = Field(default=None, min_length=2, max_length=64)
    corner_speed_ratio: list[Finite] | None = Field(default=None, min_length=2, max_length=64)
    corner_speed_cap_mps: list[Finite] | None = Field(default=None, min_length=2, max_length=64)
    waypoint_overhead_s: Finite = 0.0
    time_error_rel: Finite = 0.1
    vertical_speed_commands: bool = True
    jerk_mps3: Finite | None = None
    residuals: dict[str, Any] = Field(default_factory=dict)
    source: dict[str, Any] = Field(default_factory=dict)


class VehicleDoc(_Doc):
    kind: str
    version: int | None = None
    name: Annotated[str, Field(min_length=1, max_length=200)]
    description: Annotated[str, Field(max_length=10_000)] = ""
    mass_kg: Annotated[float, Field(ge=MIN_MASS_KG, le=MAX_MASS_KG, allow_inf_nan=False)] | None = (
        None
    )
    rotors: Annotated[int, Field(ge=1, le=MAX_ROTORS)] | None = None
    battery: BatteryDoc
    power_model: PowerModelDoc
    margin: MarginDoc  # required: a silently defaulted margin gave GO (issue 8)
    navigation: NavigationDoc = Field(default_factory=NavigationDoc)
    thrust_voltage_alpha: Annotated[list[Finite], Field(min_length=2, max_length=2)] | None = None
    flight_model: FlightModelDoc | None = None
    # Optional sections of other parts go here, each defaulting to None.


# --------------------------------------------------------------------------- errors


def _loc_str(loc: tuple[int | str, ...], prefix: str) -> str:
    out = prefix
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out = f"{out}.{part}" if out else str(part)
    return out


_TYPE_WORDS = {
    "float_type": "must be a number",
    "int_type": "must be an integer",
    "string_type": "must be a string",
    "dict_type": "must be an object",
    "list_type": "must be a list",
    "tuple_type": "must be a list",
    "missing": "is missing",
    "extra_forbidden": "is not a known field",
    "finite_number": "must be a finite number",
    "bool_type": "must be true or false",
}


def _validation_error(exc: ValidationError, *, source: str, prefix: str = "") -> InvalidInput:
    details: list[dict[str, Any]] = []
    for err in exc.errors(include_url=False):
        field = _loc_str(tuple(err["loc"]), prefix)
        typ = err["type"]
        ctx = err.get("ctx", {})
        msg = _TYPE_WORDS.get(typ)
        if typ == "greater_than":
            msg = (
                "must be positive"
                if ctx.get("gt") == 0
                else f"must be greater than {ctx.get('gt')}"
            )
        elif typ == "greater_than_equal":
            msg = f"must be at least {ctx.get('ge')}"
        elif typ == "less_than_equal":
            msg = f"must be at most {ctx.get('le')}"
        elif typ == "less_than":
            msg = f"must be less than {ctx.get('lt')}"
        elif typ in ("too_short", "too_long"):
            msg = f"must have {ctx.get('min_length', 0)}-{ctx.get('max_length', '...')} entries"
        if msg is None:
            msg = str(err["msg"])
            msg = msg.removeprefix("Value error, ").replace("Input should be", "must be")
            msg = msg[0].lower() + msg[1:] if msg else msg
        if typ not in ("missing",) and "input" in err and not isinstance(err["input"], dict | list):
            msg = f"{msg}, got {err['input']!r}"
        details.append({"message": msg, "location": [source, f"field {field}"]})
    first = details[0]
    more = f" (and {len(details) - 1} more problems)" if len(details) > 1 else ""
    return InvalidInput(
        str(first["message"]) + more, location=list(first["location"]), details=details
    )


def _check_kind(
    data: Mapping[str, Any], expected: str, *, source: str, what: str, required: bool
) -> None:
    kind = data.get("kind")
    version = data.get("version")
    if kind is None:
        if required:
            raise InvalidInput(
                f"no 'kind': not a {what} document (expected kind {expected!r})",
                location=(source, "field kind"),
            )
    else:
        if not isinstance(kind, str):
            raise InvalidInput(
                f"kind must be a string, got {kind!r}", location=(source, "field kind")
            )
        base, _, legacy = kind.partition("/")
        if base != expected:
            other = {
                BATTERY_KIND: "a battery",
                POWER_MODEL_KIND: "a power model",
                VEHICLE_KIND: "a vehicle profile",
                "flightmargin.mission": "a mission",
            }.get(base)
            seen = f"is {other}" if other else f"has an unknown kind {kind!r}"
            raise InvalidInput(
                f"{seen}, not {what} (expected kind {expected!r})", location=(source, "field kind")
            )
        if legacy:
            if not legacy.isdigit() or int(legacy) not in SUPPORTED_VERSIONS:
                raise InvalidInput(
                    f"kind {kind!r}: schema version {legacy} is not supported "
                    f"(supported: {sorted(SUPPORTED_VERSIONS)})",
                    location=(source, "field kind"),
                )
            if version is None:
                version = int(legacy)
    if version is not None and (
        isinstance(version, bool)
        or not isinstance(version, int)
        or version not in SUPPORTED_VERSIONS
    ):
        raise InvalidInput(
            f"schema version {version!r} is not supported "
            f"(supported: {sorted(SUPPORTED_VERSIONS)})",
            location=(source, "field version"),
        )


def _object(data: object, *, source: str, what: str) -> Mapping[str, Any]:
    if not isinstance(data, Mapping):
        raise InvalidInput(
            f"a {what} must be a JSON object, got a JSON {_json_type(data)}", location=(source,)
        )
    return data


def _json_type(data: object) -> str:
    return {list: "array", str: "string", int: "number", float: "number", bool: "boolean"}.get(
        type(data), "null" if data is None else type(data).__name__
    )


def _guess_kind(data: Mapping[str, Any]) -> str:
    if "battery" in data and "power_model" in data:
        return "a vehicle profile"
    if "subsystem1" in data:
        return "a power model"
    if "ecm" in data or "ocv_of_soc" in data:
        return "a battery"
    return ""


# --------------------------------------------------------------------------- battery


def _battery_from_doc(doc: BatteryDoc) -> BatteryModel:
    return BatteryModel(
        name=doc.name,
        capacity_ah=doc.capacity_ah,
        nominal_voltage_v=doc.nominal_voltage_v,
        cells_series=doc.cells_series,
        cells_parallel=doc.cells_parallel,
        ecm=EcmParameters(**doc.ecm.model_dump()),
        ocv_of_soc=TrapezoidTS.from_dict(doc.ocv_of_soc.model_dump()),
        soc_of_ocv=TrapezoidTS.from_dict(doc.soc_of_ocv.model_dump()),
        fit_stats=dict(doc.fit_stats),
        resistance_scale=(
            None
            if doc.resistance_scale is None
            else ResistanceScale.from_dict(doc.resistance_scale.model_dump())
        ),
    )


def check_battery(battery: BatteryModel, *, source: str, prefix: str = "") -> None:
    """Physical checks across fields (the schema checks each field alone).

    Raises
    ------
    InvalidInput
        A flat or falling OCV curve, an OCV or a resistance no lithium cell has, a nominal
        voltage outside the OCV range, a charge capacitance C_T that does not match the
        capacity, an inverse SoC(OCV) that is not finite.
    """

    def bad(field: str, message: str) -> InvalidInput:
        return InvalidInput(message, location=(source, f"field {prefix}{field}"))

    s, p = battery.cells_series, battery.cells_parallel
    grid = np.linspace(0.0, 1.0, 21)
    with np.errstate(all="ignore"):
        ocv = np.asarray(battery.ocv_of_soc(grid), dtype=float)
        soc_back = np.asarray(battery.soc_of_ocv(ocv), dtype=float)
    if not np.all(np.isfinite(ocv)):
        raise bad("ocv_of_soc", "OCV(SoC) is not finite over SoC 0-1")
    lo, hi = float(ocv[0]), float(ocv[-1])
    cell_lo, cell_hi = lo / s, hi / s
    if not hi > lo:
        raise bad("ocv_of_soc", f"OCV(SoC) must rise from SoC 0 to 1, got {lo:.3f} V to {hi:.3f} V")
    if (hi - lo) / s < MIN_CELL_OCV_SPAN_V:
        raise bad(
            "ocv_of_soc",
            f"OCV(SoC) is flat: it changes by only {1000 * (hi - lo) / s:.1f} mV per cell from "
            f"empty to full (a lithium cell changes by more than {MIN_CELL_OCV_SPAN_V:g} V); "
            "was the test a real pulse discharge?",
        )
    if not (CELL_OCV_RANGE_V[0] <= cell_lo and cell_hi <= CELL_OCV_RANGE_V[1]):
        raise bad(
            "ocv_of_soc",
            f"OCV {cell_lo:.2f}-{cell_hi:.2f} V per cell ({s} in series) is not a lithium "
            f"cell's ({CELL_OCV_RANGE_V[0]:g}-{CELL_OCV_RANGE_V[1]:g} V): check cells_series",
        )
    if not np.all(np.isfinite(soc_back)):
        raise bad("soc_of_ocv", "SoC(OCV) is not finite inside the OCV range")
    _check_monotone_pair(battery, bad)
    if not 0.9 * lo <= battery.nominal_voltage_v <= 1.1 * hi:
        raise bad(
            "nominal_voltage_v",
            f"nominal voltage {battery.nominal_voltage_v:g} V does not fit the OCV range "
            f"{lo:.2f}-{hi:.2f} V",
        )
    for field, name, ohm, (r_lo, r_hi), what in (
        ("r_i_ohm", "R_i", battery.ecm.r_i_ohm, (MIN_CELL_R_I_OHM, MAX_CELL_R_I_OHM), "internal"),
        ("r_d_ohm", "R_d", battery.ecm.r_d_ohm, (MIN_CELL_R_D_OHM, MAX_CELL_R_D_OHM), "diffusion"),
    ):
        r_cell = ohm * p / s
        if not r_lo <= r_cell <= r_hi:
            raise bad(
                f"ecm.{field}",
                f"{name} {ohm * 1e3:.4g} mOhm is {r_cell * 1e3:.4g} mOhm per cell ({s}S{p}P), "
                f"outside {r_lo * 1e3:g}-{r_hi * 1e3:g} mOhm: not a real cell's {what} resistance",
            )
    if not (math.isfinite(battery.capacity_ah) and 0 < battery.capacity_ah <= MAX_CAPACITY_AH):
        raise bad(
            "capacity_ah",
            f"capacity {battery.capacity_ah:.6g} Ah is not a pack's (0-{MAX_CAPACITY_AH:g} Ah)",
        )
    tau_s = battery.ecm.r_d_ohm * battery.ecm.c_d_f
    if not TAU_RANGE_S[0] <= tau_s <= TAU_RANGE_S[1]:
        raise bad(
            "ecm.c_d_f",
            f"C_d {battery.ecm.c_d_f:.6g} F gives tau = R_d C_d = {tau_s:.3g} s, outside a "
            f"lithium cell's {TAU_RANGE_S[0]:g}-{TAU_RANGE_S[1]:g} s (Eq. (22))",
        )
    eta = battery.ecm.c_t_f / (3600.0 * battery.capacity_ah)
    if not ETA_RANGE[0] <= eta <= ETA_RANGE[1]:
        raise bad(
            "ecm.c_t_f",
            f"C_T {battery.ecm.c_t_f:g} F is {eta:.3g} x 3600 Q_B (Eq. 20); with capacity "
            f"{battery.capacity_ah:g} Ah it should be {ETA_RANGE[0]:g}-{ETA_RANGE[1]:g} x",
        )


def _largest_dip(values: np.ndarray) -> tuple[float, int]:
    """The largest fall below the running maximum, and where it is deepest."""
    dip = np.maximum.accumulate(values) - values
    k = int(np.argmax(dip))
    return float(dip[k]), k


def _check_monotone_pair(battery: BatteryModel, bad: Callable[[str, str], InvalidInput]) -> None:
    """OCV(SoC) and SoC(OCV) rise (small wiggles allowed), within a real cell's slope, and
    each inverts the other: a curve that falls, or one inverse that disagrees with the other,
    gives the EKF (Eq. (23)) and the SoC of a rested voltage the wrong sign or the wrong pack."""
    s = battery.cells_series
    grid = np.linspace(0.0, 1.0, 201)
    with np.errstate(all="ignore"):
        ocv = np.asarray(battery.ocv_of_soc(grid), dtype=float)
        volts = np.linspace(float(ocv[0]), float(ocv[-1]), 201)
        soc_of_v = np.asarray(battery.soc_of_ocv(volts), dtype=float)
        round_trip = np.asarray(battery.soc_of_ocv(ocv), dtype=float) - grid
    if not np.all(np.isfinite(ocv)):
        k = int(np.argmin(np.isfinite(ocv)))
        raise bad("ocv_of_soc", f"OCV(SoC) is not finite at SoC {grid[k]:.3f}")
    outside = (ocv / s < CELL_OCV_RANGE_V[0]) | (ocv / s > CELL_OCV_RANGE_V[1])
    if np.any(outside):
        k = int(np.argmax(outside))
        raise bad(
            "ocv_of_soc",
            f"OCV(SoC) is {ocv[k] / s:.4g} V per cell at SoC {grid[k]:.3f}, outside a lithium "
            f"cell's {CELL_OCV_RANGE_V[0]:g}-{CELL_OCV_RANGE_V[1]:g} V",
        )
    dip_v, k = _largest_dip(ocv / s)
    if dip_v > MAX_CELL_OCV_DIP_V:
        raise bad(
            "ocv_of_soc",
            f"OCV(SoC) falls by {1000 * dip_v:.0f} mV per cell up to SoC {grid[k]:.3f} (more than "
            f"{1000 * MAX_CELL_OCV_DIP_V:g} mV): a cell's OCV rises with its charge",
        )
    slope = np.diff(ocv / s) / np.diff(grid)
    if float(np.max(slope)) > MAX_CELL_OCV_SLOPE_V:
        k = int(np.argmax(slope))
        raise bad(
            "ocv_of_soc",
            f"OCV(SoC) rises by {slope[k]:.4g} V per cell per unit SoC at SoC {grid[k]:.3f}: "
            f"no cell is that steep (at most {MAX_CELL_OCV_SLOPE_V:g})",
        )
    if not np.all(np.isfinite(soc_of_v)):
        raise bad("soc_of_ocv", "SoC(OCV) is not finite inside the OCV range")
    dip_soc, k = _largest_dip(soc_of_v)
    if dip_soc > MAX_SOC_OF_OCV_DIP:
        raise bad(
            "soc_of_ocv",
            f"SoC(OCV) falls by {dip_soc:.3f} up to {volts[k]:.3f} V (more than "
            f"{MAX_SOC_OF_OCV_DIP:g}): the charge rises with the open-circuit voltage",
        )
    worst = float(np.max(np.abs(round_trip)))
    if not worst <= MAX_SOC_ROUND_TRIP:
        k = int(np.nanargmax(np.abs(round_trip)))
        raise bad(
            "soc_of_ocv",
            f"SoC(OCV) does not invert OCV(SoC): SoC {grid[k]:.2f} comes back as "
            f"{grid[k] + round_trip[k]:.3f} (more than {MAX_SOC_ROUND_TRIP:g} off)",
        )


def parse_battery(data: object, *, source: str) -> BatteryModel:
    """A battery document (``fit-battery --json``, an API body) into a :class:`BatteryModel`."""
    d = _object(data, source=source, what="battery")
    guess = _guess_kind(d)
    if d.get("kind") is None and guess and guess != "a battery":
        raise InvalidInput(f"is {guess}, not a battery", location=(source,))
    _check_kind(d, BATTERY_KIND, source=source, what="a battery", required=False)
    try:
        doc = BatteryDoc.model_validate(d)
    except ValidationError as exc:
        raise _validation_error(exc, source=source) from None
    battery = _battery_from_doc(doc)
    check_battery(battery, source=source)
    return battery


def dump_battery(b: BatteryModel) -> dict[str, Any]:
    """JSON-safe battery document with kind and version."""
    return json_safe({"kind": kind_tag(BATTERY_KIND), "version": SCHEMA_VERSION, **b.to_dict()})


# --------------------------------------------------------------------------- power model


def _subsystem(doc: SubsystemDoc, k: int, source: str) -> FuzzySubsystem:
    expected: tuple[str, ...] = SUBSYSTEM_INPUTS[k - 1]
    where = f"subsystem{k}"
    if tuple(doc.inputs) in LINEAR_SUBSYSTEM_INPUTS[k - 1]:
        expected = tuple(doc.inputs)
    if tuple(doc.inputs) != expected:
        raise InvalidInput(
            f"inputs must be {list(expected)}, got {doc.inputs}",
            location=(source, f"field {where}.inputs"),
        )
    n = len(expected)
    if any(len(c) != n for c in doc.centers) or any(len(c) != n + 1 for c in doc.consequents):
        raise InvalidInput(
            f"centers must be rows of {n} numbers and consequents rows of {n + 1}",
            location=(source, f"field {where}"),
        )
    if len(doc.centers) != len(doc.consequents) or (
        doc.clusters is not None and doc.clusters != len(doc.centers)
    ):
        raise InvalidInput(
            f"clusters ({doc.clusters}), centers ({len(doc.centers)}) and consequents "
            f"({len(doc.consequents)}) do not agree",
            location=(source, f"field {where}"),
        )
    return FuzzySubsystem(
        centers=np.asarray(doc.centers, dtype=float),
        m=doc.fcm_exponent_m,
        consequents=np.asarray(doc.consequents, dtype=float),
        inputs=expected,
    )


def check_power_model(model: PowerModel, *, source: str, prefix: str = "") -> None:
    """Hover power of both subsystems, and power at every cluster centre, positive and finite.

    A power model with zero or negative power makes every mission free: GO for anything.
    """
    with np.errstate(all="ignore"):
        hover_now = float(model.power_now_w(0.0, 0.0)[0])
        hover_ahead = float(model.power_ahead_w(0.0, 0.0, 0.0)[0])
        c1 = model.subsystem1.centers
        c2 = model.subsystem2.centers
        at1 = model.power_now_w(c1[:, 0], c1[:, 1])
        at2 = model.power_ahead_w(c2[:, 0], c2[:, 1], 0.0)
    for k, value, at in ((1, hover_now, at1), (2, hover_ahead, at2)):
        where = (source, f"field {prefix}subsystem{k}")
        if not (math.isfinite(value) and MIN_HOVER_POWER_W <= value <= MAX_POWER_W):
            raise InvalidInput(
                f"hover power (v_v = v_h = 0{', e_p = 0' if k == 2 else ''}) is {value:.6g} W: "
                f"a multirotor hovers on {MIN_HOVER_POWER_W:g} W to {MAX_POWER_W:g} W",
                location=where,
            )
        if not (np.all(np.isfinite(at)) and np.all(at > 0)):
            worst = float(np.nanmin(at)) if np.any(np.isfinite(at)) else float("nan")
            raise InvalidInput(
                f"power at the cluster centres is not positive (lowest {worst:.6g} W)",
                location=where,
            )


def parse_power_model(data: object, *, source: str) -> PowerModel:
    """A power-model document (``train-power --out``, an API body) into a :class:`PowerModel`."""
    d = _object(data, source=source, what="power model")
    guess = _guess_kind(d)
    if d.get("kind") is None and guess and guess != "a power model":
        raise InvalidInput(f"is {guess}, not a power model", location=(source,))
    _check_kind(d, POWER_MODEL_KIND, source=source, what="a power model", required=False)
    try:
        doc = PowerModelDoc.model_validate(d)
    except ValidationError as exc:
        raise _validation_error(exc, source=source) from None
    return _power_model_from_doc(doc, source=source)


def _power_model_from_doc(doc: PowerModelDoc, *, source: str, prefix: str = "") -> PowerModel:
    mass = (
        None
        if doc.mass_model is None
        else MassModel(
            vehicle_mass_kg=doc.mass_model.vehicle_mass_kg,
            trained_payloads_kg=tuple(doc.mass_model.trained_payloads_kg),
            exponent=doc.mass_model.exponent,
        )
    )
    model = PowerModel(
        subsystem1=_subsystem(doc.subsystem1, 1, source),
        subsystem2=_subsystem(doc.subsystem2, 2, source),
        maf_window=doc.maf_window,
        sample_period_s=doc.sample_period_s,
        validation=doc.validation.model_dump(exclude_none=True),
        training=dict(doc.training),
        mass=mass,
        # a payload nobody gave is taken on the pessimistic side: the heaviest trained one
        payload_kg=0.0 if mass is None else mass.default_payload_kg,
    )
    check_power_model(model, source=source, prefix=prefix)
    return model


def dump_power_model(m: PowerModel) -> dict[str, Any]:
    """JSON-safe power-model document with kind and version (non-finite statistics -> null)."""
    d = m.to_dict()
    d["kind"] = kind_tag(POWER_MODEL_KIND)
    return json_safe({"version": SCHEMA_VERSION, **d})


# --------------------------------------------------------------------------- vehicle


def check_vehicle(v: VehicleProfile, *, source: str) -> None:
    """Cross-section checks: V_b,s must be a cut-off voltage of this pack's cells."""
    b, m = v.battery, v.margin
    per_cell = m.v_b_s_v / b.cells_series
    if not CELL_V_B_S_RANGE_V[0] <= per_cell <= CELL_V_B_S_RANGE_V[1]:
        raise InvalidInput(
            f"V_b,s {m.v_b_s_v:g} V is {per_cell:.2f} V per cell for a {b.cells_series}S pack, "
            f"not a cell cut-off voltage ({CELL_V_B_S_RANGE_V[0]:g}-{CELL_V_B_S_RANGE_V[1]:g} V); "
            "scale it with the cells in series",
            location=(source, "field margin.v_b_s_v"),
        )
    ocv_full = float(b.ocv_of_soc(1.0))
    if not m.v_b_s_v < ocv_full:
        raise InvalidInput(
            f"V_b,s {m.v_b_s_v:.2f} V is not below the battery's full-charge OCV "
            f"{ocv_full:.2f} V: no charge would be usable",
            location=(source, "field margin.v_b_s_v"),
        )
    nav = v.navigation
    if nav.cruise_speed_mps > nav.max_horizontal_speed_mps:
        raise InvalidInput(
            f"cruise speed {nav.cruise_speed_mps:g} m/s exceeds the maximum horizontal speed "
            f"{nav.max_horizontal_speed_mps:g} m/s",
            location=(source, "field navigation.cruise_speed_mps"),
        )


def parse_vehicle(data: object, *, source: str) -> VehicleProfile:
    """A vehicle-profile document into a :class:`VehicleProfile`; every section is required
    except ``navigation`` (PX4 defaults), ``mass_kg``, ``rotors`` and the Eq. (33) prior."""
    d = _object(data, source=source, what="vehicle profile")
    guess = _guess_kind(d)
    if d.get("kind") is None and guess and guess != "a vehicle profile":
        raise InvalidInput(f"is {guess}, not a vehicle profile", location=(source,))
    _check_kind(d, VEHICLE_KIND, source=source, what="a vehicle profile", required=True)
    for section, expected in (("battery", BATTERY_KIND), ("power_model", POWER_MODEL_KIND)):
        sub = d.get(section)
        if isinstance(sub, Mapping):
            _check_kind(
                sub, expected, source=source, what=section.replace("_", " "), required=False
            )
    try:
        doc = VehicleDoc.model_validate(d)
    except ValidationError as exc:
        raise _validation_error(exc, source=source) from None
    battery = _battery_from_doc(doc.battery)
    check_battery(battery, source=source, prefix="battery.")
    power = _power_model_from_doc(doc.power_model, source=source, prefix="power_model.")
    flight_model = None
    if doc.flight_model is not None:
        from app.core.mission.flight_model import FlightModel

        try:
            flight_model = FlightModel.from_dict(doc.flight_model.model_dump(exclude_none=True))
        except ValueError as exc:
            raise InvalidInput(str(exc), location=(source, "field flight_model")) from None
    vehicle = VehicleProfile(
        name=doc.name,
        description=doc.description,
        mass_kg=doc.mass_kg,
        rotors=doc.rotors,
        battery=battery,
        power_model=power,
        margin=MarginSettings(**doc.margin.model_dump()),
        navigation=NavigationLimits(**doc.navigation.model_dump()),
        thrust_voltage_alpha=(
            None
            if doc.thrust_voltage_alpha is None
            else (doc.thrust_voltage_alpha[0], doc.thrust_voltage_alpha[1])
        ),
        flight_model=flight_model,
    )
    check_vehicle(vehicle, source=source)
    return vehicle


def dump_vehicle(v: VehicleProfile) -> dict[str, Any]:
    """JSON-safe vehicle document with kind and version, sections with theirs."""
    d = v.to_dict()
    d["kind"] = kind_tag(VEHICLE_KIND)
    d["battery"] = dump_battery(v.battery)
    d["power_model"] = dump_power_model(v.power_model)
    return json_safe({"version": SCHEMA_VERSION, **d})


@dataclass(frozen=True)
class TrainingWind:
    """The mean winds of the flights a power model was trained on (its provenance).

    ``logs`` training logs, ``with_estimate`` of them with a wind estimate; ``low_mps`` and
    ``high_mps`` the weakest and strongest of their mean winds (None without any)."""

    logs: int
    with_estimate: int
    low_mps: float | None
    high_mps: float | None


def training_wind(model: PowerModel) -> TrainingWind:
    """What a power model says of its training flights' wind (:func:`train_power` stores
    each log's in ``training.provenance.logs[].wind``; older models have none)."""
    logs = model.training.get("provenance", {}).get("logs", [])
    rows = [d for d in logs if isinstance(d, dict) and d.get("role") == "training"]
    winds = [d.get("wind") for d in rows]
    speeds = [
        float(w["mean_speed_mps"])
        for w in winds
        if isinstance(w, dict) and isinstance(w.get("mean_speed_mps"), int | float)
    ]
    return TrainingWind(
        logs=len(rows),
        with_estimate=len(speeds),
        low_mps=min(speeds) if speeds else None,
        high_mps=max(speeds) if speeds else None,
    )
