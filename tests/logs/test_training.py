import numpy as np
import pytest

from app.core.record import COLUMNS, FlightRecord
from app.logs.training import in_flight_mask, power_samples, slice_record


def synthetic(n: int = 600, dt: float = 0.1) -> FlightRecord:
    t = np.arange(n) * dt
    data = {c: np.zeros(n) for c in COLUMNS}
    data["time_s"] = t
    air = (t >= 5.0) & (t < 55.0)
    data["in_air"] = air.astype(float)
    data["armed"] = ((t >= 2.0) & (t < 58.0)).astype(float)
    data["current_a"] = np.where(air, 20.0, 0.5)
    data["current_a"][(t >= 30.0) & (t < 31.0)] = 2.0  # idle dip in the air
    data["voltage_v"] = np.full(n, 16.0)
    data["power_w"] = data["voltage_v"] * data["current_a"]
    data["thrust"] = np.where(air, 0.5, 0.0)
    data["thrust"][(t >= 40.0) & (t < 41.0)] = 1.0  # saturated
    data["v_h_mps"] = np.where(air, 3.0, 0.0)
    valid = {c: np.ones(n, dtype=bool) for c in COLUMNS}
    return FlightRecord(data, valid, source="synthetic")


def test_rule_excludes_ground_transients_idle_and_saturation() -> None:
    rec = synthetic()
    keep, sel = in_flight_mask(rec)
    t = rec["time_s"]
    assert sel.in_air == 500
    assert sel.settled == 500 - 2 * 30  # 3 s at each end
    assert not keep[(t < 8.0 - 1e-9) | (t >= 52.0)].any()
    assert not keep[(t >= 30.0) & (t < 31.0)].any()
    assert not keep[(t >= 40.0) & (t < 41.0)].any()
    assert sel.kept == 440 - 20


def test_power_samples_split_stretches_at_gaps() -> None:
    samples, _sels = power_samples([synthetic(), synthetic()])
    assert len(samples) == 2 * 420
    assert len(np.unique(samples.flight_id)) == 6  # 3 stretches per record
    assert samples.sample_period_s == pytest.approx(0.1)
    assert np.all(samples.power_w == 320.0)


def test_no_in_flight_samples_is_an_error() -> None:
    rec = synthetic()
    rec.data["in_air"][:] = 0
    with pytest.raises(ValueError, match="no in-flight samples"):
        power_samples([rec])


def test_slice_record_restarts_clock() -> None:
    part = slice_record(synthetic(), 10.0, 20.0)
    assert len(part) == 100
    assert part["time_s"][0] == 0.0
    assert part.metadata["slice_s"] == [10.0, 20.0]
    with pytest.raises(ValueError):
        slice_record(synthetic(), 100.0, 200.0)
