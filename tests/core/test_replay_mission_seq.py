"""Matching a record's ``mission_seq`` to the mission's items (PX4 vs ArduPilot numbering)."""

import dataclasses

import numpy as np
import pytest

from app.core.power import FuzzySubsystem, PowerModel
from app.core.record import COLUMNS, FlightRecord
from app.core.replay import MissionAhead, mission_seq_offset, replay_flight
from app.profiles import load_vehicle

A_VH, B = 10.0, 200.0  # P = 200 + 10 v_h, W: 230 W at the mission's 3 m/s


def vehicle():
    s1 = FuzzySubsystem(np.zeros((1, 2)), 2.0, np.array([[0.0, A_VH, B]]), ("v_v_mps", "v_h_mps"))
    s2 = FuzzySubsystem(
        np.zeros((1, 3)), 2.0, np.array([[0.0, A_VH, 0.0, B]]), ("v_v_mps", "v_h_mps", "e_p_w")
    )
    model = PowerModel(s1, s2, maf_window=10, sample_period_s=0.1)
    return dataclasses.replace(load_vehicle("paper-hexarotor"), power_model=model)


def flight(first_seq: int, metadata: dict) -> FlightRecord:
    """120 s at 3 m/s, a new mission item every 30 s, numbered from ``first_seq``."""
    n, dt = 1200, 0.1
    t = np.arange(n) * dt
    data = {c: np.full(n, np.nan) for c in COLUMNS}
    data["time_s"] = t
    data["v_h_mps"] = np.full(n, 3.0)
    data["v_v_mps"] = np.zeros(n)
    data["power_w"] = B + A_VH * data["v_h_mps"]
    data["voltage_v"] = 12.3 - 0.0005 * t
    data["current_a"] = data["power_w"] / data["voltage_v"]
    data["in_air"] = np.ones(n)
    data["armed"] = np.ones(n)
    data["mission_seq"] = np.floor(t / 30.0) + first_seq
    valid = {c: np.isfinite(v) for c, v in data.items()}
    return FlightRecord(data, valid, source="synthetic", metadata=metadata)


def ahead(seq_offset: int | None = None) -> MissionAhead:
    # four 30-s segments flying towards items 1..4 (source_index: home = 0)
    return MissionAhead(
        v_v_mps=np.zeros(4), v_h_mps=np.full(4, 3.0), duration_s=np.full(4, 30.0),
        item_index=np.arange(1, 5), seq_offset=seq_offset,
    )  # fmt: skip


EXPECTED_J = 230.0 * 30.0 * np.arange(4, 0, -1)  # the current item's segment and the later ones


@pytest.mark.parametrize(
    ("first_seq", "metadata"),
    [
        (0, {"autopilot": "PX4"}),
        (0, {"mission_seq_convention": "MAVLink/PX4 seq = leg item_index - 1"}),  # simulator
        (1, {"autopilot": "ArduPilot"}),
    ],
)
def test_remaining_segments_start_at_the_current_target(first_seq: int, metadata: dict) -> None:
    r = replay_flight(flight(first_seq, metadata), vehicle(), mission=ahead())
    np.testing.assert_allclose(r.timeline.energy_predicted_j, EXPECTED_J)
    assert r.max_abs_error_s < 0.15  # the record ends one 0.1 s sample before 120 s
    assert not any("autopilot" in w for w in r.warnings)


def test_px4_numbering_taken_as_ardupilot_would_count_a_finished_leg() -> None:
    # Before the fix, PX4 seq s selected item_index >= s: one 30-s leg too many.
    r = replay_flight(flight(0, {"autopilot": "PX4"}), vehicle(), mission=ahead(seq_offset=0))
    # (at seq 0 nothing is left out either way: all four segments remain)
    np.testing.assert_allclose(r.timeline.energy_predicted_j, 230.0 * 30.0 * np.array([4, 4, 3, 2]))
    assert r.max_abs_error_s == pytest.approx(30.0, abs=0.2)


def test_unknown_autopilot_warns_and_an_explicit_offset_wins() -> None:
    offset, note = mission_seq_offset(flight(0, {}))
    assert offset == 0  # the mission file's own numbering (home = 0), as ArduPilot counts
    assert note is not None and "does not say which autopilot" in note and "seq_offset=1" in note
    r = replay_flight(flight(1, {}), vehicle(), mission=ahead())
    assert any("does not say which autopilot" in w for w in r.warnings)
    np.testing.assert_allclose(r.timeline.energy_predicted_j, EXPECTED_J)
    r = replay_flight(flight(0, {}), vehicle(), mission=ahead(seq_offset=1))
    np.testing.assert_allclose(r.timeline.energy_predicted_j, EXPECTED_J)
    assert mission_seq_offset(flight(0, {"autopilot": "PX4"})) == (1, None)
    assert mission_seq_offset(flight(0, {"autopilot": "ArduPilot"})) == (0, None)
