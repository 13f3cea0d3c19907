"""Issue 20, done when: 20 simulated flights of one vehicle on a pack that loses 1 % of its
capacity and gains 2 % of resistance per flight, each flown through the live session and
recorded (the simulator's record replayed by :class:`app.live.manager.LiveManager`, the same
session, recorder and end-of-flight re-estimate as a MAVLink link). The flights are short
(a 100 s mission, 3 minutes in the air) and recorded at 5 Hz, to keep the test near a
minute; a flight must draw 20 % of the pack for its capacity to count.

* the pack's estimated capacity and resistance follow the truth within their uncertainty
  (the 1.96-sigma band the margin uses) from the fifth flight on;
* the health flag rises when the truth crosses the threshold, within three flights, and not
  before (thresholds of this test: the default 80 % capacity, 1.25 x resistance; the
  default 1.5 x is crossed after 20 flights of this pack only);
* the pre-flight margin on the pack's estimate holds the true margin in its band where the
  nominal profile's band does not (the last flights, pack aged to 85 % / 1.35 x and beyond).
"""

from __future__ import annotations

import asyncio
import dataclasses
import math
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from app.core.battery.identify import identify_battery
from app.core.battery.pack_history import HealthThresholds
from app.db import migrate
from app.db import packs as packs_db
from app.db import repositories as repo
from app.db.engine import make_engine, make_session_factory, session_scope
from app.live.hub import Hub
from app.live.manager import LiveManager
from app.live.packs import pack_for_flight
from app.live.recorder import FlightStore
from app.services.evaluation import evaluate
from app.services.packs import PackFields, evaluate_on_pack
from app.sim.hppc import HppcSettings, simulate_hppc
from app.sim.simulator import SimConfig, Simulator
from app.sim.training import training_mission
from app.sim.vehicle import TruthBatteryParams, truth_vehicle
from app.sim.wind import WindSettings

N_FLIGHTS = 20
CAPACITY_LOSS, RESISTANCE_GAIN = 0.99, 1.02  # per flight
THRESHOLDS = HealthThresholds(min_capacity_fraction=0.8, max_resistance_ratio=1.25)
K = 1.96


def _fitted_pack_model(fresh: TruthBatteryParams) -> Any:
    """The pack's battery model as an operator makes it: its HPPC test, fitted (new)."""
    test = simulate_hppc(fresh, HppcSettings(pulses=True), rng=np.random.default_rng(0))
    b = identify_battery(test.time_s, test.current_a, test.voltage_v, name="fitted 3S").battery
    return dataclasses.replace(b, cells_series=fresh.cells_series)


def test_twenty_flights_of_an_ageing_pack(tmp_path: Path) -> None:
    t_start = time.monotonic()
    url = f"sqlite:///{tmp_path / 'packs.db'}"
    migrate.upgrade(url)
    sessions = make_session_factory(make_engine(url))
    fresh = TruthBatteryParams()
    with session_scope(sessions) as s:
        repo.seed_builtin(s)
        vehicle_row = repo.builtin_vehicle(s)
        assert vehicle_row is not None
        vid = vehicle_row.id
        battery_row = repo.create_battery(s, battery=_fitted_pack_model(fresh), source="test")
        fields = PackFields(name="pack 7", serial="SN7", chemistry="LiPo", cells_series=3,
                            capacity_ah=fresh.capacity_ah)  # fmt: skip
        pack_id = packs_db.create_pack(s, battery_id=battery_row.id, fields=fields).id
        vehicle = repo.vehicle_profile(vehicle_row)
    mission = training_mission(np.random.default_rng(100), "mixed", duration_s=100.0)
    truth0 = truth_vehicle("paper-hexarotor")

    rows: list[dict[str, Any]] = []

    async def fly_all() -> None:
        loop = asyncio.get_running_loop()
        ended: asyncio.Queue[int] = asyncio.Queue()

        def flight_ended(flight_id: int) -> None:
            with session_scope(sessions) as s:
                packs_db.reestimate_flight(s, flight_id=flight_id)
            loop.call_soon_threadsafe(ended.put_nowait, flight_id)

        manager = LiveManager(
            Hub(), FlightStore(sessions), flush_interval_s=0.2, on_flight_ended=flight_ended
        )
        for n in range(N_FLIGHTS):
            c_true, r_true = CAPACITY_LOSS**n, RESISTANCE_GAIN**n
            pack = fresh.aged(c_true, r_true)
            rng = np.random.default_rng(n)
            res = Simulator(
                mission, vehicle=dataclasses.replace(truth0, battery=pack),
                nav=vehicle.navigation, wind=WindSettings.paper(rng), rng=rng,
                config=SimConfig(soc0=1.0, record_hz=5.0, compute_margin=n >= N_FLIGHTS - 5),
            ).run()  # fmt: skip
            assert res.end_reason == "mission_complete"
            with session_scope(sessions) as s:
                on_pack, live = pack_for_flight(s, pack_id, vehicle, THRESHOLDS)
                before = packs_db.pack_state(s, packs_db.get_pack(s, pack_id=pack_id), THRESHOLDS)
            row: dict[str, Any] = {"n": n, "c_true": c_true, "r_true": r_true}
            if res.true_margin_s is not None:
                # the pre-flight check of this flight, from its rested voltage
                v0 = float(res.record["voltage_v"][0])
                nominal = evaluate(mission, on_pack, rested_voltage_v=v0)
                packed = evaluate_on_pack(
                    mission, vehicle, before, pack_battery=on_pack.battery, pack_id=pack_id,
                    pack_name="pack 7", rested_voltage_v=v0,
                )  # fmt: skip
                row.update(
                    true_margin_s=res.true_margin_s,
                    nominal=(nominal.evaluation.flight_time_margin_s,
                             nominal.evaluation.flight_time_margin_band_s),
                    packed=(packed.evaluation.flight_time_margin_s,
                            packed.evaluation.flight_time_margin_band_s),
                )  # fmt: skip
            session = await manager.connect(
                vid, on_pack, None, db_vehicle_id=vid, pack=live, record=res.record,
                mission=mission,
            )  # fmt: skip
            assert session.estimator.pack is live
            flight_id = await asyncio.wait_for(ended.get(), timeout=60.0)
            assert flight_id == session.flight_id
            with session_scope(sessions) as s:
                st = packs_db.pack_state(s, packs_db.get_pack(s, pack_id=pack_id), THRESHOLDS)
            assert st.capacity is not None and st.resistance is not None
            row.update(
                c=st.capacity.value / fresh.capacity_ah, c_std=st.capacity.std / fresh.capacity_ah,
                r=st.resistance_ratio, r_std=st.resistance.std / st.nominal_resistance_ohm,
                flag=st.health_flag, reasons=st.health_reasons,
            )  # fmt: skip
            rows.append(row)
        await manager.stop_all()

    asyncio.run(fly_all())
    elapsed = time.monotonic() - t_start
    table = "\n".join(
        f"{r['n']:2d} C {r['c']:.3f}+-{r['c_std']:.3f} (true {r['c_true']:.3f}) "
        f"R {r['r']:.3f}+-{r['r_std']:.3f} (true {r['r_true']:.3f}) flag {r['flag']}"
        + (
            f" t_m true {r['true_margin_s']:.0f} s, nominal {r['nominal'][0]:.0f} "
            f"[{r['nominal'][1][0]:.0f}, {r['nominal'][1][1]:.0f}], pack {r['packed'][0]:.0f} "
            f"[{r['packed'][1][0]:.0f}, {r['packed'][1][1]:.0f}]"
            if "true_margin_s" in r
            else ""
        )
        for r in rows
    )
    print(f"\n{table}\n{elapsed:.1f} s")
    # the estimates follow the truth within their uncertainty from the fifth flight on
    for r in rows[4:]:
        assert abs(r["c"] - r["c_true"]) <= K * r["c_std"], table
        assert abs(r["r"] - r["r_true"]) <= K * r["r_std"], table
    # and are informative: doubts below the ageing they follow (17 % and 46 % by flight 20)
    assert rows[-1]["r_std"] < 0.1 and rows[-1]["c_std"] < 0.1, table
    # the flag rises when the truth crosses a threshold, not before: within three flights
    # (the step resistance reads 5-7 % low, app.core.battery.pack_history, 3 flights of
    # this ageing)
    crossed = [
        r["n"]
        for r in rows
        if r["c_true"] < THRESHOLDS.min_capacity_fraction
        or r["r_true"] > THRESHOLDS.max_resistance_ratio
    ]
    first = crossed[0]
    assert not any(r["flag"] for r in rows if r["n"] < first - 2), table
    assert all(r["flag"] for r in rows if r["n"] >= first + 3), table
    # the pre-flight margin: the truth inside the pack's band, outside the nominal one's
    checked = [r for r in rows if "true_margin_s" in r]
    assert len(checked) == 5
    for r in checked:
        lo, hi = r["packed"][1]
        assert lo <= r["true_margin_s"] <= hi, table
        n_lo, n_hi = r["nominal"][1]
        assert not n_lo <= r["true_margin_s"] <= n_hi, table
        assert r["true_margin_s"] < n_lo  # the nominal profile errs on the optimistic side
    assert math.isfinite(elapsed)


if __name__ == "__main__":  # pragma: no cover
    pytest.main([__file__, "-s"])
