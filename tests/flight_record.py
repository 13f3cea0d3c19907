"""A recorded flight in the database without a link: the project's simulator flies a
mission, its samples go through the live estimator as a session feeds them, and the
recorder's own rows (:func:`app.live.recorder.sample_row`, :class:`FlightStore`) store
samples and estimates, as a live session does. The last instant is repeated, as the
simulator's stopped clock repeats it after the mission over MAVLink."""

from __future__ import annotations

import dataclasses
from datetime import UTC, datetime

import numpy as np
from sqlalchemy.orm import Session, sessionmaker

from app.core.mission.model import Mission
from app.core.vehicle import NavigationLimits, VehicleProfile
from app.live.recorder import Batch, FlightStore, sample_row
from app.sim.simulator import Simulator
from app.sim.vehicle import TruthVehicle
from app.sim.wind import WindSettings
from app.vehicles.estimate import LiveEstimator
from app.vehicles.session import record_samples

REPEATS = 4


def fly_and_record(
    sessions: sessionmaker[Session],
    vehicle: VehicleProfile,
    mission: Mission,
    *,
    vehicle_id: int | None,
    evaluation_id: int | None = None,
    seed: int = 1,
    download_at: int = 3,
    every: int = 10,
) -> tuple[int, list[dict]]:
    """The flight's id and the estimates it streamed (every ``every`` samples)."""
    sim = Simulator(
        mission, vehicle=TruthVehicle(), nav=NavigationLimits(), wind=WindSettings(),
        rng=np.random.default_rng(seed),
    )  # fmt: skip
    record = sim.run().record
    samples = record_samples(record)
    samples += [dataclasses.replace(samples[-1])] * REPEATS
    store = FlightStore(sessions)
    fid = store.create(
        vehicle_id=vehicle_id, vehicle_name=vehicle.name, source="simulator",
        evaluation_id=evaluation_id,
    )  # fmt: skip
    est = LiveEstimator(vehicle)
    rows, estimates = [], []
    for k, s in enumerate(samples):
        if k == download_at:
            est.set_mission(mission, len(mission.items))
        est.feed(s)
        rows.append(sample_row(fid, k, s))
        if k % every == every - 1 or k == len(samples) - 1:
            msg = est.estimate(vehicle_id=str(vehicle_id), flight_id=fid)
            estimates.append(msg)
    est_rows = [
        {"flight_id": fid, "seq": m["seq"], "sample_index": m["sample_index"],
         "time_s": m["time_s"], "data": m}
        for m in estimates
    ]  # fmt: skip
    meta = {
        "soc0": est.soc0, "sample_period_s": est.sample_period_s, "mission": est.mission_native,
        "state": "ended", "ended_at": datetime.now(UTC), "n_samples": len(rows),
        "n_estimates": len(est_rows), "last_estimate": estimates[-1],
    }  # fmt: skip
    store.write_batches([Batch(flight_id=fid, samples=rows, estimates=est_rows, meta=meta)])
    return fid, estimates
