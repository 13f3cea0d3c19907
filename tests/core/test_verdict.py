"""The live verdict's phases (app.core.verdict) and the one t_m band (circuit_margin_band)."""

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from app.core.mission.evaluate import circuit_margin_band, evaluate_mission
from app.core.mission.parse import read_mission_file
from app.core.verdict import HANDOVER_S, hand_over, preflight_check, verdict_of
from app.profiles import load_vehicle
from app.sim.battery import cell_ocv_v
from app.sim.vehicle import TruthVehicle

VEHICLE = load_vehicle("paper-hexarotor")
QGC = Path(__file__).parents[1] / "data" / "missions" / "MAVSDK__qgroundcontrol_sample.plan"


def _rested_voltage_v(soc: float) -> float:
    """The simulator's truth pack at rest at ``soc`` (what a vehicle on the ground reports)."""
    truth = TruthVehicle().battery
    return float(cell_ocv_v(soc)) * truth.cells_series


@settings(max_examples=60, deadline=None)
@given(
    soc=st.floats(0.0, 1.0),
    soc_std=st.floats(0.0, 0.2),
    energy_j=st.floats(0.0, 2e5),
    time_s=st.floats(0.0, 2000.0),
    power_w=st.floats(20.0, 800.0),
    hover_w=st.floats(20.0, 800.0),
    v_b_min_v=st.floats(9.0, 11.5),
    v_d0_v=st.floats(0.0, 0.5),
)
def test_central_margin_lies_inside_its_band(
    soc, soc_std, energy_j, time_s, power_w, hover_w, v_b_min_v, v_d0_v
):
    """From any state, with the filter's polarisation: pessimistic <= central <= optimistic."""
    mb = circuit_margin_band(
        VEHICLE, soc0=soc, soc0_std=soc_std, energy_j=energy_j, mission_time_s=time_s,
        mean_power_w=power_w, hover_power_w=hover_w, v_b_min_v=v_b_min_v, v_d0_v=v_d0_v,
    )  # fmt: skip
    lo, hi = mb.band_s
    assert math.isfinite(mb.flight_time_margin_s)
    assert lo <= mb.flight_time_margin_s <= hi
    e_lo, e_hi = mb.energy_required_band_j
    assert e_lo <= energy_j <= e_hi
    # the decision at the pessimistic edge: GO only when that edge is a margin
    v = verdict_of((lo, mb.flight_time_margin_s, hi), mb.feasible)
    assert (v == "GO") == (mb.feasible and mb.flight_time_margin_s >= 0 and lo >= 0)


def test_polarisation_makes_the_margin_shorter_not_the_band_disjoint():
    kw = dict(soc0=0.6, soc0_std=0.02, energy_j=5e4, mission_time_s=200.0, mean_power_w=250.0,
              hover_power_w=240.0, v_b_min_v=9.6)  # fmt: skip
    rested = circuit_margin_band(VEHICLE, **kw)
    loaded = circuit_margin_band(VEHICLE, **kw, v_d0_v=0.3)
    assert loaded.flight_time_margin_s < rested.flight_time_margin_s
    assert loaded.band_s[0] <= loaded.flight_time_margin_s <= loaded.band_s[1]


def test_preflight_check_is_evaluate_from_the_rested_voltage():
    """A 25 % pack on the ground: the check says what `evaluate --rested-voltage-v` says."""
    mission = read_mission_file(QGC)
    volts = _rested_voltage_v(0.25)
    pre = preflight_check(mission, VEHICLE, volts, 0.0)
    assert pre is not None
    assert pre.soc0 == pytest.approx(0.25, abs=0.05)
    ev = evaluate_mission(mission, VEHICLE, pre.soc0, soc0_std=pre.soc0_std)
    assert pre.flight_time_margin_s == ev.flight_time_margin_s
    assert pre.band_s == tuple(ev.flight_time_margin_band_s)
    assert pre.verdict == "NO-GO" and pre.flight_time_margin_s < 0


def test_preflight_check_refuses_nonsense():
    mission = read_mission_file(QGC)
    assert preflight_check(mission, VEHICLE, math.nan, 0.0) is None
    assert preflight_check(mission, VEHICLE, -3.0, 0.0) is None
    empty = preflight_check(mission, VEHICLE, 8.0, 0.0)  # below the OCV range: empty
    assert empty is not None and empty.verdict == "NO-GO"


def test_hand_over_is_never_more_optimistic_than_preflight_until_released():
    mission = read_mission_file(QGC)
    pre = preflight_check(mission, VEHICLE, _rested_voltage_v(0.6), 0.0)
    assert pre is not None
    live = (3010.0, 3020.0, 3030.0)  # the first airborne estimates of issue 18
    shown, held = hand_over(live, pre, airborne_s=1.0)
    assert held and shown == pre.triple_s
    assert verdict_of(shown, True) == pre.verdict
    released, held = hand_over(live, pre, airborne_s=HANDOVER_S)
    assert not held and released == live
    worse = (-50.0, -20.0, 10.0)  # the data says worse: shown at once
    assert hand_over(worse, pre, airborne_s=1.0)[0] == tuple(
        min(a, b) for a, b in zip(worse, pre.triple_s, strict=True)
    )
    # ordered triples stay ordered
    rng = np.random.default_rng(4)
    for _ in range(200):
        t = tuple(np.sort(rng.normal(0, 300, 3)))
        s, _ = hand_over(t, pre, airborne_s=float(rng.uniform(0, HANDOVER_S)))
        assert s[0] <= s[1] <= s[2]


def test_a_pack_weaker_than_its_profile_is_never_go() -> None:
    from app.core.verdict import capped_by_pack

    assert capped_by_pack("GO", pack_weaker=True) == "CAUTION"
    for verdict in ("CAUTION", "NO-GO", "UNKNOWN", "LANDED"):
        assert capped_by_pack(verdict, pack_weaker=True) == verdict
    for verdict in ("GO", "CAUTION", "NO-GO"):
        assert capped_by_pack(verdict, pack_weaker=False) == verdict


def test_the_pack_source_lowers_only_the_pessimistic_edge() -> None:
    kw = dict(
        soc0=0.7, soc0_std=0.02, energy_j=60e3, mission_time_s=300.0, mean_power_w=200.0,
        hover_power_w=190.0, v_b_min_v=9.6, v_d0_v=0.1,
    )  # fmt: skip
    base = circuit_margin_band(VEHICLE, **kw)
    for shift in (0.1, 0.3, 0.6, 1.0):
        mb = circuit_margin_band(VEHICLE, **kw, pack_v_b_min_shift_v=shift)
        assert mb.flight_time_margin_s == base.flight_time_margin_s
        assert mb.band_s[1] == base.band_s[1]
        assert mb.band_s[0] <= base.band_s[0]
        assert mb.band_s[0] <= mb.flight_time_margin_s <= mb.band_s[1]
        assert mb.sources_s["pack"][1] == 0.0
        if shift >= 0.6:  # V_b,min binds before SoC_s
            assert mb.band_s[0] < base.band_s[0] and mb.sources_s["pack"][0] > 0
    assert "pack" not in circuit_margin_band(VEHICLE, **kw, pack_v_b_min_shift_v=0.0).sources_s
