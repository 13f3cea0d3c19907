"""A live estimator saved mid-flight and restored goes on exactly as if never stopped.

What a restarted server relies on (app.live.recorder saves the state with every batch):
the restored estimator, fed the rest of the flight, gives the same estimates to the last
bit as the one that ran through, and the saved state survives JSON (no NaN, no arrays).
"""

import json

import pytest

from app.profiles import load_vehicle
from app.sim.training import validation_mission
from app.vehicles.estimate import LiveEstimator
from app.vehicles.session import record_samples
from tests.sim_link import free_port, validation_vehicle

VEHICLE = load_vehicle("paper-hexarotor")
COMPARED = ("soc_ekf", "soc_cc", "e_p_smoothed_w", "energy_required_j", "soc_min",
            "soc_final", "flight_time_margin_s", "flight_time_margin_band_s", "hover_after_s",
            "verdict", "seq", "sample_index", "mission_seq")  # fmt: skip


@pytest.fixture(scope="module")
def samples():
    vehicle = validation_vehicle(free_port(), speedup=1.0)
    vehicle.close()
    sim = vehicle.sim
    return record_samples(sim.run().record)


def _estimates(est, samples, every=50):
    out = []
    for k, s in enumerate(samples):
        est.feed(s)
        if k % every == 0:
            out.append({key: est.estimate()[key] for key in COMPARED})
    return out


@pytest.mark.parametrize("cut", [3, 1200, 2500])  # in the warm-up, mid-flight, late
def test_restored_estimator_continues_bit_for_bit(samples, cut):
    through = LiveEstimator(VEHICLE)
    through.set_mission(validation_mission(), 50)
    for s in samples[:cut]:
        through.feed(s)
    saved = json.loads(json.dumps(through.state_dict(), allow_nan=False))
    restored = LiveEstimator.from_state(VEHICLE, saved)
    assert restored.n_samples == cut and restored.mission_items == 50
    rest = samples[cut:]
    want, got = _estimates(through, rest), _estimates(restored, rest)
    assert len(want) > 5
    assert got == want
    assert got[-1]["soc_ekf"] is not None and got[-1]["flight_time_margin_s"] is not None


def test_a_state_for_another_vehicle_or_version_is_refused(samples):
    est = LiveEstimator(VEHICLE)
    for s in samples[:100]:
        est.feed(s)
    state = est.state_dict()
    other = load_vehicle("paper-hexarotor")
    with pytest.raises(ValueError, match="version"):
        LiveEstimator.from_state(other, {**state, "version": 99})
    with pytest.raises(ValueError, match="saved for"):
        LiveEstimator.from_state(other, {**state, "vehicle": "another"})
