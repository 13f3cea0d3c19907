"""MissionAhead: the one place replay and the live monitor choose the segments left to fly."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from app.core.mission.ahead import MissionAhead
from app.core.mission.legs import plan_legs
from app.core.mission.parse import read_mission_file
from app.core.mission.profile import velocity_profile
from app.profiles import load_vehicle

PLAN = Path(__file__).parents[2] / "data" / "missions" / "PX4-Autopilot__MC_mission_box.plan"
NAV = load_vehicle("paper-hexarotor").navigation


@pytest.fixture(scope="module")
def ahead() -> MissionAhead:
    return MissionAhead.from_mission(read_mission_file(PLAN), NAV)


def test_from_mission_is_the_velocity_profile_of_the_planned_legs(ahead) -> None:
    prof = velocity_profile(plan_legs(read_mission_file(PLAN), NAV), NAV)
    np.testing.assert_array_equal(ahead.duration_s, prof.duration_s)
    np.testing.assert_array_equal(ahead.v_h_mps, prof.v_h_mps)
    np.testing.assert_array_equal(ahead.item_index, prof.item_index)
    assert ahead.target_ned_m is not None and ahead.target_ned_m.shape == (prof.duration_s.size, 3)


@pytest.mark.parametrize("offset", [0, 1])
def test_remaining_keeps_the_current_target_and_everything_after(ahead, offset) -> None:
    items = np.unique(ahead.item_index)
    for seq in items - offset:
        rest = ahead.remaining(seq, seq_offset=offset)
        keep = ahead.item_index >= seq + offset
        np.testing.assert_array_equal(rest.duration_s, ahead.duration_s[keep])
        np.testing.assert_array_equal(rest.v_v_mps, ahead.v_v_mps[keep])
    # Before the first item (seq -1, as a vehicle on the ground reports): the whole mission.
    assert ahead.remaining(-1).total_time_s == pytest.approx(float(np.sum(ahead.duration_s)))
    # Past the last item: nothing.
    assert ahead.remaining(int(items.max()) + 1, seq_offset=0).duration_s.size == 0


def test_a_position_shortens_the_leg_being_flown(ahead) -> None:
    seq = int(np.unique(ahead.item_index)[2])
    whole = ahead.remaining(seq, seq_offset=0)
    sel = ahead.item_index >= seq
    target = ahead.target_ned_m[sel][0]
    assert ahead.distance_m is not None
    dist = ahead.distance_m[sel]
    first_leg = np.all(ahead.target_ned_m[sel] == target, axis=1)
    first_leg &= np.logical_and.accumulate(first_leg)
    leg_len = float(np.sum(dist[first_leg]))
    assert leg_len > 0
    # At the target: the moving part of the current leg is gone, the later legs stay.
    at = ahead.remaining(seq, target, seq_offset=0)
    moving = first_leg & (dist > 0)
    np.testing.assert_allclose(at.duration_s[moving], 0.0)
    np.testing.assert_array_equal(at.duration_s[~first_leg], whole.duration_s[~first_leg])
    # Half-way along (straight line to the target): about half the leg's moving time.
    prev = ahead.target_ned_m[ahead.item_index < seq][-1]
    half = ahead.remaining(seq, 0.5 * (prev + target), seq_offset=0)
    t_whole = float(np.sum(whole.duration_s[moving]))
    t_half = float(np.sum(half.duration_s[moving]))
    assert 0.3 * t_whole < t_half < 0.7 * t_whole
    with pytest.raises(ValueError, match="3 finite numbers"):
        ahead.remaining(seq, [0.0, np.nan, 0.0])
