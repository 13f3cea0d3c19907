"""What was flown (app.core.flown): energy, time and the margin left at landing, checked by
hand and against the simulator's true margin; the judge of a prediction against it."""

from __future__ import annotations

import numpy as np
import pytest

from app.core.flown import flown_summary, judge
from app.core.margin import hover_time_to_limit_s
from app.core.mission.parse import read_mission_file
from app.core.vehicle import NavigationLimits
from app.profiles import load_vehicle
from app.sim.simulator import SimConfig, Simulator
from app.sim.vehicle import TruthVehicle
from app.sim.wind import WindSettings
from tests.api.helpers import MISSIONS

VEHICLE = load_vehicle("paper-hexarotor")


def test_constant_draw_by_hand() -> None:
    t = np.arange(0.0, 101.0)  # 100 s, airborne from 10 s to 90 s
    v, i = np.full(t.size, 11.0), np.full(t.size, 20.0)
    in_air = (t >= 10) & (t <= 90)
    f = flown_summary(VEHICLE, time_s=t, voltage_v=v, current_a=i, battery_valid=np.ones(t.size),
                      in_air=in_air, soc0=0.9)  # fmt: skip
    assert f is not None
    assert f.flight_time_s == 80.0 and f.energy_j == pytest.approx(80 * 220.0)
    # coulomb counting to touchdown (90 s), Eq. (21)
    assert f.soc_landing == pytest.approx(0.9 - 20.0 * 90 / VEHICLE.battery.ecm.c_t_f)
    assert f.hover_power_source == "power model"  # no velocities given
    want = hover_time_to_limit_s(
        battery=VEHICLE.battery, settings=VEHICLE.margin, soc_start=f.soc_landing,
        power_w=f.hover_power_w, v_b_min_v=VEHICLE.margin.v_b_s_v,
        v_d0_v=VEHICLE.battery.ecm.r_d_ohm * f.hover_power_w / 11.0,
    )  # fmt: skip
    assert f.margin_left_s == pytest.approx(float(want))
    # hovering the whole time at a measured 220 W: that power is the hover's
    z = np.zeros(t.size)
    g = flown_summary(VEHICLE, time_s=t, voltage_v=v, current_a=i, battery_valid=np.ones(t.size),
                      in_air=in_air, soc0=0.9, v_v_mps=z, v_h_mps=z)  # fmt: skip
    assert g is not None and g.hover_power_source == "measured hover"
    assert g.hover_power_w == pytest.approx(220.0)


def test_never_airborne_is_none() -> None:
    t = np.arange(10.0)
    one = np.ones(10)
    assert flown_summary(VEHICLE, time_s=t, voltage_v=one, current_a=one, battery_valid=one,
                         in_air=np.zeros(10), soc0=1.0) is None  # fmt: skip


def test_judge_sides_and_band() -> None:
    # energy: predicted below what was flown is optimistic
    e = judge(90.0, 100.0, band=(80.0, 95.0), optimistic_when_above=False)
    assert e.error == -10.0 and e.error_pct == -10.0 and e.side == "optimistic"
    assert e.inside_band is False
    # margin: predicted above what was left is optimistic; the band in either order
    m = judge(300.0, 250.0, band=(320.0, 240.0), optimistic_when_above=True)
    assert m.side == "optimistic" and m.inside_band is True
    assert judge(200.0, 250.0, optimistic_when_above=True).side == "pessimistic"
    assert judge(1.0, 1.0, optimistic_when_above=True).side == "exact"
    assert judge(1.0, 0.0, optimistic_when_above=True).to_dict("s")["error_pct"] is None


@pytest.mark.parametrize("soc0", [1.0, 0.6])
def test_margin_left_against_the_simulator_s_truth(soc0: float) -> None:
    """Fresh pack, PX4 box mission: within 15 % of the true hover endurance at mission end
    (measured on 16 flights: median 6.2 %, p90 11.4 %, docs/api.md)."""
    mission = read_mission_file(MISSIONS / "PX4-Autopilot__MC_mission_box.plan")
    sim = Simulator(mission, vehicle=TruthVehicle(), nav=NavigationLimits(), wind=WindSettings(),
                    rng=np.random.default_rng(2), config=SimConfig(soc0=soc0))  # fmt: skip
    res = sim.run()
    r = res.record
    ok = r.valid["voltage_v"] & r.valid["current_a"]
    f = flown_summary(VEHICLE, time_s=r["time_s"], voltage_v=r["voltage_v"],
                      current_a=r["current_a"], battery_valid=ok, in_air=r["in_air"] == 1,
                      soc0=soc0, v_v_mps=r["v_v_mps"], v_h_mps=r["v_h_mps"])  # fmt: skip
    assert f is not None and res.true_margin_s is not None
    assert abs(f.margin_left_s - res.true_margin_s) <= 0.15 * res.true_margin_s
    assert abs(f.soc_landing - float(r["true_soc"][np.flatnonzero(r["in_air"] == 1)[-1]])) < 0.02
    assert f.energy_j == pytest.approx(res.energy_j, rel=0.05)
