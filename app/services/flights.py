"""Recorded flights as files and as evidence: the record CSV export, the flight report
(predicted against flown) and a vehicle's calibration across its flights.

Shared by ``GET /api/flights/{id}/record.csv``, ``GET /api/flights/{id}/report``,
``GET /api/vehicles/{id}/calibration`` and ``flightmargin export-flight``; the database
reads are in :mod:`app.db.flights`, which hands plain columns and dicts to this module.

The export
----------
A recorded flight is what the live estimator was fed (:mod:`app.live.recorder`), one
sample per ``LOCAL_POSITION_NED``, on the vehicle's clock. It is written as a record CSV
(:mod:`app.logs.csv_record`) that ``flightmargin replay`` and ``monitor --replay`` read:

* ``mission_seq`` is MAVLink's ``MISSION_CURRENT.seq``, PX4's numbering (item index - 1,
  no home item; what the live estimator assumed, :data:`app.vehicles.estimate.PX4_SEQ_OFFSET`):
  the metadata says so (``autopilot``, ``mission_seq_convention``), so that ``replay``
  matches the mission's items as the live estimator did. Without it ``replay`` took the
  numbers as ArduPilot's (home = 0) and predicted one item too many at every waypoint.
* The mission flown (native JSON) goes into the metadata, and ``replay`` and ``monitor
  --replay`` fly it when not given ``--mission``; so do the live SoC_0 and sample period,
  for the record: ``monitor --replay`` computes the same SoC_0 from the same first battery
  sample, and ``replay`` reads its own start at take-off (the charge drawn on the ground
  since the session's first sample is not in the live SoC_0).
* Samples that share one time are written once, as the last of them (a simulator stops
  its clock once the mission is over and keeps streaming the same instant, in which the
  vehicle lands and disarms; the record format needs an increasing clock): the live
  estimator saw them as zero steps. The metadata counts them; column ``sample_k`` keeps
  each row's recorded index, so the replayed estimates line up with the live ones (sample
  for sample up to the first repeated time).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from app.core.battery.initial import initial_soc_at
from app.core.flown import Flown, flown_summary, judge
from app.core.record import COLUMNS, FlightRecord
from app.core.vehicle import VehicleProfile
from app.services.errors import InvalidInput
from app.services.evaluation import EvaluationReport, evaluate
from app.services.plan_from_log import PlanFromLog, plan_from_log
from app.services.power_models import LogInput, load_log

PX4_SEQ_CONVENTION = "MAVLink/PX4 seq = leg item_index - 1"
"""What :func:`app.core.replay.mission_seq_offset` reads as PX4's numbering."""


@dataclass(frozen=True, eq=False)
class FlightExport:
    """A recorded flight as a :class:`FlightRecord`, and what was left out."""

    record: FlightRecord
    n_recorded: int
    n_repeated: int


def _col(samples: Mapping[str, Sequence[Any]], name: str) -> np.ndarray:
    return np.array([math.nan if x is None else float(x) for x in samples[name]], dtype=float)


def flight_record(
    samples: Mapping[str, Sequence[Any]],
    *,
    flight_id: int,
    vehicle_name: str,
    soc0: float | None,
    sample_period_s: float | None,
    mission: dict[str, Any] | None,
    evaluation_id: int | None = None,
    started_at: str | None = None,
) -> FlightExport:
    """The record of a flight's samples (columns named as :data:`app.live.recorder.SAMPLE_FIELDS`).

    Raises
    ------
    ValueError
        No samples.
    """
    k_all = np.asarray(samples["k"], dtype=int)
    if k_all.size == 0:
        raise ValueError(f"flight {flight_id} has no recorded samples")
    t_all = _col(samples, "time_s")
    # the last sample of each instant (the landing and disarm a stopped clock reports
    # come after the repeated in-air ones); the session clock never goes back, but a
    # sample behind the one kept before it is dropped too
    keep = np.ones(k_all.size, dtype=bool)
    keep[:-1] = t_all[1:] != t_all[:-1]
    last = -math.inf
    for j in np.flatnonzero(keep):
        if not t_all[j] > last:
            keep[j] = False
        else:
            last = t_all[j]
    n = int(np.count_nonzero(keep))
    battery_ok = np.asarray(samples["battery_valid"], dtype=bool)[keep]
    data: dict[str, np.ndarray] = {c: np.full(n, np.nan) for c in COLUMNS}
    for name in ("time_s", "v_v_mps", "v_h_mps", "voltage_v", "current_a", "power_w",
                 "thrust", "alt_m", "lat_deg", "lon_deg"):  # fmt: skip
        data[name] = _col(samples, name)[keep]
    data["in_air"] = np.asarray(samples["in_air"], dtype=float)[keep]
    data["mission_seq"] = np.asarray(samples["mission_seq"], dtype=float)[keep]
    if "armed" in samples:
        data["armed"] = _col(samples, "armed")[keep]
    data["sample_k"] = k_all[keep].astype(float)
    valid = {c: np.isfinite(v) for c, v in data.items()}
    # a held battery value is not a measurement: the live estimator did not correct on it
    for name in ("voltage_v", "current_a", "power_w"):
        valid[name] = valid[name] & battery_ok
    repeated = int(k_all.size - n)
    warnings: list[str] = []
    if repeated:
        first = int(k_all[np.flatnonzero(~keep)[0]])
        warnings.append(
            f"{repeated} recorded samples (the first at k = {first}) share their time with "
            "the next one (a simulator stops its clock after the mission): the last of each "
            "instant is kept"
        )
    meta: dict[str, Any] = {
        "autopilot": "PX4",
        "mission_seq_convention": PX4_SEQ_CONVENTION,
        "flight_id": flight_id,
        "vehicle": vehicle_name,
        "soc0": soc0,
        "sample_period_s": sample_period_s,
        "evaluation_id": evaluation_id,
        "started_at": started_at,
        "samples_recorded": int(k_all.size),
        "samples_repeated_time": repeated,
        "mission": mission,
    }
    record = FlightRecord(
        data=data,
        valid=valid,
        source=f"flight {flight_id} ({vehicle_name})",
        warnings=tuple(warnings),
        metadata=meta,
    )
    return FlightExport(record=record, n_recorded=int(k_all.size), n_repeated=repeated)


# --------------------------------------------------------------------------- the report


def _f(x: Any) -> float:
    return math.nan if x is None else float(x)


def _band(x: Any) -> tuple[float, float] | None:
    if not isinstance(x, list | tuple) or len(x) != 2 or any(v is None for v in x):
        return None
    return (float(x[0]), float(x[1]))


def prediction_of(report: Mapping[str, Any]) -> dict[str, Any]:
    """The pre-flight prediction of a stored evaluation report, with units in the keys."""
    return {
        "energy_required_j": report.get("energy_required_j"),
        "energy_required_band_j": report.get("energy_required_band_j"),
        "mission_time_s": report.get("mission_time_s"),
        "mission_time_band_s": report.get("mission_time_band_s"),
        "flight_time_margin_s": report.get("flight_time_margin_s"),
        "flight_time_margin_band_s": report.get("flight_time_margin_band_s"),
        "soc0": report.get("soc0"),
        "feasible": report.get("feasible"),
        "verdict": _verdict(report),
        "mission": report.get("mission"),
    }


def _verdict(report: Mapping[str, Any]) -> str | None:
    if "feasible" not in report:
        return None
    if report.get("feasible"):
        return "GO"
    return "CAUTION" if report.get("feasible_central") else "NO-GO"


def flown_of(
    vehicle: VehicleProfile, samples: Mapping[str, Sequence[Any]], *, soc0: float | None
) -> Flown | None:
    """:func:`app.core.flown.flown_summary` of a flight's sample columns."""
    if not samples.get("time_s"):
        return None
    start = soc0
    if start is None:
        return None
    return flown_summary(
        vehicle,
        time_s=_col(samples, "time_s"),
        voltage_v=_col(samples, "voltage_v"),
        current_a=_col(samples, "current_a"),
        battery_valid=np.asarray(samples["battery_valid"], dtype=bool),
        in_air=np.asarray(samples["in_air"], dtype=bool),
        soc0=float(start),
        v_v_mps=_col(samples, "v_v_mps"),
        v_h_mps=_col(samples, "v_h_mps"),
    )


def compare(prediction: Mapping[str, Any], flown: Flown) -> dict[str, Any]:
    """Pre-flight prediction against what was flown (:func:`app.core.flown.judge`).

    Energy and time: optimistic when the prediction was below what was flown. The
    margin: the flown one is the margin left at landing; optimistic when predicted above.
    """
    out: dict[str, Any] = {}
    e = prediction.get("energy_required_j")
    if e is not None:
        out["energy"] = judge(
            float(e), flown.energy_j, band=_band(prediction.get("energy_required_band_j")),
            optimistic_when_above=False,
        ).to_dict("j")  # fmt: skip
    t = prediction.get("mission_time_s")
    if t is not None:
        out["time"] = judge(
            float(t), flown.flight_time_s, band=_band(prediction.get("mission_time_band_s")),
            optimistic_when_above=False,
        ).to_dict("s")  # fmt: skip
    m = prediction.get("flight_time_margin_s")
    if m is not None and math.isfinite(flown.margin_left_s):
        out["margin"] = judge(
            float(m), flown.margin_left_s,
            band=_band(prediction.get("flight_time_margin_band_s")), optimistic_when_above=True,
        ).to_dict("s")  # fmt: skip
    return out


MAX_LIVE_POINTS = 3000
"""Live estimates a report carries at most (evenly thinned, the last one kept)."""

LIVE_KEYS = (
    "seq", "time_s", "sample_index", "phase", "verdict", "soc_ekf", "soc_cc",
    "energy_required_j", "energy_required_band_j", "time_ahead_s", "flight_time_margin_s",
    "flight_time_margin_band_s", "power_w", "mission_seq", "mission_items",
)  # fmt: skip


def flight_report(
    *,
    flight: Mapping[str, Any],
    vehicle: VehicleProfile | None,
    samples: Mapping[str, Sequence[Any]],
    estimates: Sequence[Mapping[str, Any]],
    evaluation: Mapping[str, Any] | None,
    matched: str,
    mission_name: str | None,
) -> dict[str, Any]:
    """The flight report: the pre-flight prediction, the live estimates, what was flown.

    ``flight`` is the flight's summary, ``evaluation`` ``{"id", "report", "created_at",
    "mission_id"}`` or None, ``matched`` how it was found.
    """
    pred = None if evaluation is None else prediction_of(evaluation["report"])
    soc0 = flight.get("soc0")
    if soc0 is None and pred is not None:
        soc0 = pred.get("soc0")
    flown = None if vehicle is None else flown_of(vehicle, samples, soc0=soc0)
    # an hour at 2 estimates/s is 7200: every n-th, and always the last (the landing)
    step = max(1, math.ceil(len(estimates) / MAX_LIVE_POINTS))
    picked = list(estimates[::step])
    if estimates and picked[-1] is not estimates[-1]:
        picked.append(estimates[-1])
    live = [{k: m.get(k) for k in LIVE_KEYS} for m in picked]
    out: dict[str, Any] = {
        "energy_used": energy_used_series(samples),
        "flight": dict(flight),
        "vehicle": None if vehicle is None else vehicle.name,
        "evaluation": None
        if evaluation is None
        else {
            "id": evaluation["id"],
            "mission_id": evaluation.get("mission_id"),
            "mission": mission_name,
            "created_at": evaluation.get("created_at"),
            "matched": matched,
        },
        "predicted": pred,
        "live": live,
        "flown": None if flown is None else flown.to_dict(),
        "comparison": None if (pred is None or flown is None) else compare(pred, flown),
        "units": {
            "energy": "J",
            "time": "s",
            "power": "W",
            "soc": "fraction 0..1",
            "error_pct": "% of the flown figure",
        },
        "notes": [],
    }
    if evaluation is None:
        out["notes"].append(
            "no pre-flight evaluation is tied to this flight: name one at connect "
            '({"evaluation_id": N}) or evaluate the mission on this vehicle before take-off'
        )
    if flown is None:
        out["notes"].append("the flight has no airborne stretch with battery samples")
    elif not flight.get("ended_at"):
        out["notes"].append("the flight is still recording: what was flown is so far")
    return out


def energy_used_series(
    samples: Mapping[str, Sequence[Any]], *, max_points: int = 600
) -> dict[str, list[float]]:
    """Energy drawn so far, ``int V I dt`` over the battery samples (J), at up to
    ``max_points`` times (s): what the report's energy chart plots against the predictions."""
    if not samples.get("time_s"):
        return {"time_s": [], "energy_j": []}
    t, v, i = _col(samples, "time_s"), _col(samples, "voltage_v"), _col(samples, "current_a")
    ok = np.asarray(samples["battery_valid"], dtype=bool) & np.isfinite(v) & np.isfinite(i)
    k = np.flatnonzero(ok)
    if k.size < 2:
        return {"time_s": [], "energy_j": []}
    p = v[k] * i[k]
    cum = np.concatenate([[0.0], np.cumsum(0.5 * (p[1:] + p[:-1]) * np.diff(t[k]))])
    step = max(1, math.ceil(k.size / max_points))
    pick = np.unique(np.concatenate([np.arange(0, k.size, step), [k.size - 1]]))
    return {"time_s": t[k][pick].tolist(), "energy_j": cum[pick].tolist()}


def calibration(vehicle_name: str, rows: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """A vehicle's calibration: per flight the pre-flight error, and over the flights the
    share inside the band and which side the predictions err on.

    ``rows``: per flight ``{"flight_id", "started_at", "source", "mission", "comparison"}``
    (``comparison`` from :func:`compare`, None when the flight has no prediction).
    """
    flights = []
    summary: dict[str, Any] = {}
    for row in rows:
        c = row.get("comparison") or {}
        flights.append(
            {
                "flight_id": row["flight_id"],
                "started_at": row.get("started_at"),
                "source": row.get("source"),
                "mission": row.get("mission"),
                "energy_error_pct": (c.get("energy") or {}).get("error_pct"),
                "time_error_pct": (c.get("time") or {}).get("error_pct"),
                "margin_error_s": (c.get("margin") or {}).get("error_s"),
                "energy": c.get("energy"),
                "time": c.get("time"),
                "margin": c.get("margin"),
            }
        )
    for figure in ("energy", "time", "margin"):
        judged = [f[figure] for f in flights if f[figure] is not None]
        banded = [j for j in judged if j["inside_band"] is not None]
        errs = [j["error_pct"] for j in judged if j["error_pct"] is not None]
        summary[figure] = {
            "flights": len(judged),
            "inside_band": sum(1 for j in banded if j["inside_band"]),
            "inside_band_share": (
                sum(1 for j in banded if j["inside_band"]) / len(banded) if banded else None
            ),
            "optimistic": sum(1 for j in judged if j["side"] == "optimistic"),
            "pessimistic": sum(1 for j in judged if j["side"] == "pessimistic"),
            "mean_abs_error_pct": float(np.mean(np.abs(errs))) if errs else None,
            "mean_error_pct": float(np.mean(errs)) if errs else None,
        }
    return {
        "vehicle": vehicle_name,
        "n_flights": len(flights),
        "n_with_prediction": sum(1 for r in rows if r.get("comparison")),
        "flights": flights,
        "summary": summary,
        "units": {"error_pct": "% of the flown figure", "margin_error_s": "s"},
    }


# --------------------------------------------------------------------------- history


@dataclass(frozen=True, eq=False)
class HistoryFlight:
    """A flight log made a history flight: its record, the route flown as a mission, and
    the pre-flight evaluation of that route from the rested voltage before take-off."""

    record: FlightRecord
    plan: PlanFromLog
    report: EvaluationReport
    rested_voltage_v: float
    payload_kg: float | None
    started_at: datetime | None


def _log_start(meta: Mapping[str, Any]) -> datetime | None:
    """When the log was flown, from an importer's ``date`` (and ``local_time``)."""
    date = meta.get("date")
    if not isinstance(date, str):
        return None
    clock = meta.get("local_time") if isinstance(meta.get("local_time"), str) else "00:00"
    try:
        return datetime.fromisoformat(f"{date}T{clock}").replace(tzinfo=UTC)
    except ValueError:
        return None


def history_from_log(
    vehicle: VehicleProfile,
    name: str,
    data: bytes | Path,
    *,
    payload_kg: float | None = None,
    speed_mps: float | None = None,
) -> HistoryFlight:
    """Read a flight log as a history flight of ``vehicle`` (module docstring of
    :mod:`app.db.flights`): the route by ``plan-from-log``, the start charge from the most
    lightly loaded sample in the minute before take-off (its OCV, ``V + R_i I``, as the
    rested voltage of the pre-flight check), the payload given or the log's.

    Raises
    ------
    InvalidInput
        An unreadable log, no route, a voltage outside the vehicle's pack.
    """
    plan = plan_from_log(name, data, speed_mps=speed_mps)
    record = load_log(LogInput(name, data, payload_kg=payload_kg))
    air = np.flatnonzero(record["in_air"] == 1)
    if air.size < 2:
        raise InvalidInput("the log has no airborne samples", location=(name,))
    try:
        start = initial_soc_at(
            vehicle.battery, record["time_s"],
            np.where(record.valid["voltage_v"], record["voltage_v"], np.nan),
            np.where(record.valid["current_a"], record["current_a"], np.nan),
            at_index=int(air[0]),
        )  # fmt: skip
    except ValueError as exc:
        raise InvalidInput(str(exc), location=(name, "voltage_v")) from None
    payload = payload_kg
    if payload is None and isinstance(record.metadata.get("payload_kg"), int | float):
        payload = float(record.metadata["payload_kg"])
    report = evaluate(
        plan.mission, vehicle, rested_voltage_v=float(start.ocv_v),
        payload_kg=payload if payload else None,
    )  # fmt: skip
    return HistoryFlight(
        record=record, plan=plan, report=report, rested_voltage_v=float(start.ocv_v),
        payload_kg=payload, started_at=_log_start(record.metadata),
    )  # fmt: skip
