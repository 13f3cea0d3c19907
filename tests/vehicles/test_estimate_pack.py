"""Issue 20: the live estimator on a named pack: its estimate's battery, a wider band."""

from __future__ import annotations

from app.core.battery.pack_history import FlightPackEstimate, combine_flights, pack_batteries
from app.profiles import load_vehicle
from app.services.packs import pack_summary
from app.sim.training import validation_mission
from app.vehicles.estimate import LiveEstimator, LivePack
from app.vehicles.telemetry import Sample


def _on_the_ground(est: LiveEstimator) -> dict:
    for k in range(10):
        est.feed(
            Sample(
                time_s=0.1 * k, v_v_mps=0.0, v_h_mps=0.0, voltage_v=12.45, current_a=0.2,
                power_w=2.5, thrust=0.0, battery_valid=True, mission_seq=0, in_air=False,
            )
        )  # fmt: skip
    return est.estimate()


def test_the_pre_flight_check_of_a_weaker_pack_is_on_its_estimate_with_a_wider_band() -> None:
    vehicle = load_vehicle("paper-hexarotor")
    b = vehicle.battery
    flights = [
        FlightPackEstimate(0.8 * b.capacity_ah, 0.06 * b.capacity_ah, False,
                           1.4 * b.ecm.r_i_ohm, 0.1 * b.ecm.r_i_ohm, True, 1000)
        for _ in range(5)
    ]  # fmt: skip
    state = combine_flights(range(1, 6), flights, nominal_capacity_ah=b.capacity_ah,
                            nominal_resistance_ohm=b.ecm.r_i_ohm)  # fmt: skip
    pack = LivePack(pack_id=3, name="pack 3", batteries=pack_batteries(b, state),
                    summary=pack_summary(3, "pack 3", state))  # fmt: skip
    mission = validation_mission()
    nominal = LiveEstimator(vehicle)
    on_pack = LiveEstimator(vehicle, pack=pack)
    assert on_pack.vehicle.battery is pack.batteries.central
    for est in (nominal, on_pack):
        est.set_mission(mission, len(mission.items))
    a, p = _on_the_ground(nominal), _on_the_ground(on_pack)
    assert a["phase"] == p["phase"] == "pre-flight"
    assert a["pack"] is None and p["pack"]["name"] == "pack 3"
    assert p["flight_time_margin_s"] < a["flight_time_margin_s"]
    wa = a["flight_time_margin_band_s"][1] - a["flight_time_margin_band_s"][0]
    wp = p["flight_time_margin_band_s"][1] - p["flight_time_margin_band_s"][0]
    assert wp > wa
    # the saved state resumes on the pack
    again = LiveEstimator.from_state(vehicle, on_pack.state_dict(), pack=pack)
    assert again.vehicle.battery is pack.batteries.central
