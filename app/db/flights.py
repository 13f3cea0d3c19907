"""Recorded flights read back for their export, report and a vehicle's calibration, and
flights stored from logs as history (:mod:`app.services.flights` does the figures).

A flight is tied to the pre-flight evaluation it flew by ``flights.evaluation_id`` (named
at connect, or stored with a history flight); a live flight connected without one is
matched, when read, to the vehicle's latest evaluation made before its start whose
mission has the same waypoints as the mission downloaded from the vehicle.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from datetime import UTC, datetime
from typing import Any

from sqlalchemy import insert, select
from sqlalchemy.orm import Session

from app.core.mission.model import Mission
from app.core.mission.parse import MissionError, mission_from_native, mission_to_native
from app.core.record import FlightRecord
from app.core.vehicle import VehicleProfile
from app.db import repositories as repo
from app.db.models import (
    EvaluationRow,
    FlightEstimateRow,
    FlightRow,
    FlightSampleRow,
    MissionRow,
)
from app.services.documents import parse_vehicle
from app.services.errors import InvalidInput, NotFound
from app.services.flights import FlightExport, flight_record, flight_report

SAMPLE_COLUMNS = (
    "k", "time_s", "v_v_mps", "v_h_mps", "voltage_v", "current_a", "power_w", "thrust",
    "battery_valid", "mission_seq", "lat_deg", "lon_deg", "alt_m", "in_air", "armed",
)  # fmt: skip

MATCH_TOLERANCE_M = 2.0
"""Waypoints of a downloaded mission within this of the evaluated one's are the same."""


def flight_summary(row: FlightRow) -> dict[str, Any]:
    return {
        "id": row.id,
        "vehicle_id": row.vehicle_id,
        "vehicle_name": row.vehicle_name,
        "evaluation_id": row.evaluation_id,
        "source": row.source,
        "state": row.state,
        "started_at": row.started_at.isoformat() if row.started_at else None,
        "ended_at": row.ended_at.isoformat() if row.ended_at else None,
        "soc0": row.soc0,
        "sample_period_s": row.sample_period_s,
        "n_samples": row.n_samples,
        "n_estimates": row.n_estimates,
        "pack_id": row.pack_id,
    }


def get_flight(session: Session, *, flight_id: int) -> FlightRow:
    row = session.get(FlightRow, flight_id)
    if row is None:
        raise NotFound(f"no flight with id {flight_id}", location=[f"flight {flight_id}"])
    return row


def sample_columns(session: Session, flight_id: int) -> dict[str, list[Any]]:
    """All the flight's samples, column by column, in ``k`` order."""
    cols = [getattr(FlightSampleRow, c) for c in SAMPLE_COLUMNS]
    rows = session.execute(
        select(*cols).where(FlightSampleRow.flight_id == flight_id).order_by(FlightSampleRow.k)
    ).all()
    out: dict[str, list[Any]] = {c: [] for c in SAMPLE_COLUMNS}
    for r in rows:
        for c, v in zip(SAMPLE_COLUMNS, r, strict=True):
            out[c].append(v)
    return out


def estimates(session: Session, flight_id: int) -> list[dict[str, Any]]:
    return list(
        session.scalars(
            select(FlightEstimateRow.data)
            .where(FlightEstimateRow.flight_id == flight_id)
            .order_by(FlightEstimateRow.seq)
        ).all()
    )


def export_flight(session: Session, *, flight_id: int) -> FlightExport:
    """The flight as a record (:func:`app.services.flights.flight_record`).

    Raises
    ------
    NotFound
        No such flight.
    InvalidInput
        A flight with no samples (nothing to replay).
    """
    row = get_flight(session, flight_id=flight_id)
    samples = sample_columns(session, flight_id)
    if not samples["k"]:
        raise InvalidInput(
            f"flight {flight_id} has no recorded samples yet", location=[f"flight {flight_id}"]
        )
    return flight_record(
        samples,
        flight_id=row.id,
        vehicle_name=row.vehicle_name,
        soc0=row.soc0,
        sample_period_s=row.sample_period_s,
        mission=row.mission,
        evaluation_id=row.evaluation_id,
        started_at=row.started_at.isoformat() if row.started_at else None,
    )


# --------------------------------------------------------------------------- evaluations


def _waypoints(mission: Mission) -> list[tuple[float, float, float]]:
    return [
        (it.lat_deg, it.lon_deg, it.alt_rel_m)
        for it in mission.items
        if math.isfinite(it.lat_deg) and math.isfinite(it.lon_deg) and (it.lat_deg or it.lon_deg)
    ]


def same_route(a: Mission, b: Mission, *, tolerance_m: float = MATCH_TOLERANCE_M) -> bool:
    """The same waypoints in the same order (lat/lon within ``tolerance_m``, altitude too)."""
    wa, wb = _waypoints(a), _waypoints(b)
    if not wa or len(wa) != len(wb):
        return False
    for (la, lo, al), (lb, ob, bl) in zip(wa, wb, strict=True):
        dn = (la - lb) * 111_320.0
        de = (lo - ob) * 111_320.0 * math.cos(math.radians(la))
        if math.hypot(dn, de) > tolerance_m or abs(al - bl) > tolerance_m:
            return False
    return True


def evaluation_of(session: Session, row: FlightRow) -> tuple[EvaluationRow | None, str]:
    """The pre-flight evaluation the flight flew, and how it was found."""
    if row.evaluation_id is not None:
        ev = session.get(EvaluationRow, row.evaluation_id)
        if ev is not None:
            return ev, "stored with the log" if row.state == "history" else "named at connect"
    if row.vehicle_id is None or row.mission is None:
        return None, "none"
    try:
        flown = mission_from_native(row.mission, source=f"flight {row.id}")
    except MissionError:
        return None, "none"
    stmt = (
        select(EvaluationRow)
        .where(EvaluationRow.vehicle_id == row.vehicle_id)
        .where(EvaluationRow.created_at <= row.started_at)
        .order_by(EvaluationRow.id.desc())
        .limit(50)
    )
    for ev in session.scalars(stmt):
        mission_row = session.get(MissionRow, ev.mission_id)
        if mission_row is None:
            continue
        try:
            planned = mission_from_native(mission_row.parsed, source=mission_row.filename)
        except MissionError:
            continue
        if same_route(planned, flown):
            return ev, "the vehicle's latest evaluation of this mission before take-off"
    return None, "none"


def _vehicle_for(
    session: Session, row: FlightRow, ev: EvaluationRow | None
) -> VehicleProfile | None:
    """The profile the prediction was made with (the evaluation's), else the vehicle's."""
    if ev is not None:
        try:
            return parse_vehicle(ev.vehicle_document, source=f"evaluation {ev.id}")
        except InvalidInput:
            pass
    if row.vehicle_id is None:
        return None
    try:
        return repo.vehicle_profile(repo.get_vehicle(session, vehicle_id=row.vehicle_id))
    except NotFound:
        return None


def _iso(x: datetime | None) -> str | None:
    return None if x is None else x.isoformat()


def report(session: Session, *, flight_id: int, with_live: bool = True) -> dict[str, Any]:
    """``GET /api/flights/{id}/report`` (:func:`app.services.flights.flight_report`)."""
    row = get_flight(session, flight_id=flight_id)
    ev, how = evaluation_of(session, row)
    mission_name = None
    if ev is not None:
        m = session.get(MissionRow, ev.mission_id)
        mission_name = None if m is None else m.name
    return flight_report(
        flight=flight_summary(row),
        vehicle=_vehicle_for(session, row, ev),
        samples=sample_columns(session, row.id),
        estimates=estimates(session, row.id) if with_live else [],
        evaluation=None
        if ev is None
        else {
            "id": ev.id,
            "mission_id": ev.mission_id,
            "report": ev.report,
            "created_at": _iso(ev.created_at),
        },
        matched=how,
        mission_name=mission_name,
    )


def vehicle_flight_ids(session: Session, *, vehicle_id: int, limit: int = 500) -> list[int]:
    return list(
        session.scalars(
            select(FlightRow.id)
            .where(FlightRow.vehicle_id == vehicle_id)
            .order_by(FlightRow.started_at, FlightRow.id)
            .limit(limit)
        ).all()
    )


# --------------------------------------------------------------------------- history


def create_history_flight(
    session: Session,
    *,
    vehicle_id: int,
    vehicle_name: str,
    source: str,
    record: FlightRecord,
    soc0: float,
    mission: Mission,
    evaluation_id: int,
    started_at: datetime | None = None,
) -> FlightRow:
    """A flight from a log (``state`` ``history``), its samples from the record."""
    n = len(record)
    row = FlightRow(
        vehicle_id=vehicle_id, vehicle_name=vehicle_name, source=source[:500], state="history",
        started_at=started_at or datetime.now(UTC), ended_at=started_at or datetime.now(UTC),
        soc0=soc0, sample_period_s=record.duration_s / max(n - 1, 1),
        mission=mission_to_native(mission), n_samples=n, n_estimates=0,
        evaluation_id=evaluation_id, updated_at=datetime.now(UTC),
    )  # fmt: skip
    session.add(row)
    session.flush()
    d, valid = record.data, record.valid
    t0 = float(d["time_s"][0])
    ok = valid["voltage_v"] & valid["current_a"]

    def num(x: float) -> float | None:
        return float(x) if math.isfinite(x) else None

    rows: list[dict[str, Any]] = []
    for k in range(n):
        vv, vh = float(d["v_v_mps"][k]), float(d["v_h_mps"][k])
        p = float(d["power_w"][k])
        seq = d["mission_seq"][k]
        armed = d["armed"][k]
        rows.append(
            {
                "flight_id": row.id, "k": k, "time_s": float(d["time_s"][k]) - t0,
                "v_v_mps": vv if math.isfinite(vv) else 0.0,
                "v_h_mps": vh if math.isfinite(vh) else 0.0,
                "voltage_v": num(d["voltage_v"][k]), "current_a": num(d["current_a"][k]),
                "power_w": p if math.isfinite(p) else 0.0, "thrust": num(d["thrust"][k]),
                "battery_valid": bool(ok[k]),
                "mission_seq": int(seq) if math.isfinite(seq) else -1,
                "lat_deg": num(d["lat_deg"][k]), "lon_deg": num(d["lon_deg"][k]),
                "alt_m": num(d["alt_m"][k]), "in_air": bool(d["in_air"][k] == 1),
                "armed": None if not math.isfinite(armed) else bool(armed),
                "degraded": "",
            }
        )  # fmt: skip
    for j in range(0, n, 5000):  # bounded statements
        session.execute(insert(FlightSampleRow), rows[j : j + 5000])
    return row


def history_rows(session: Session, flight_ids: Sequence[int]) -> list[dict[str, Any]]:
    """Per flight what the calibration needs (:func:`app.services.flights.calibration`)."""
    out = []
    for fid in flight_ids:
        r = report(session, flight_id=fid, with_live=False)
        ev = r["evaluation"]
        out.append(
            {
                "flight_id": fid,
                "started_at": r["flight"]["started_at"],
                "source": r["flight"]["source"],
                "mission": None if ev is None else ev["mission"],
                "comparison": r["comparison"],
            }
        )
    return out
