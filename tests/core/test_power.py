import numpy as np
import pytest

from app.core.fcm import fcm_memberships
from app.core.power import FuzzySubsystem, PowerModel, moving_average
from app.profiles import load_vehicle
from tests.paper_by_hand import power_ahead_by_hand


def test_moving_average_eq15_is_trailing_and_starts_without_zeros():
    out = moving_average([2.0, 4.0, 6.0, 8.0, 10.0], 3)
    np.testing.assert_allclose(out, [2.0, 3.0, 4.0, 6.0, 8.0])
    with pytest.raises(ValueError):
        moving_average([1.0], 0)


def test_subsystem_prediction_is_eq2_over_eq5_memberships():
    sub = FuzzySubsystem(
        centers=[[0.0, 1.0], [0.0, 4.0]],
        m=2.0,
        consequents=[[-10.0, -2.0, 260.0], [-20.0, -4.0, 270.0]],
        inputs=("v_v_mps", "v_h_mps"),
    )
    x = np.array([[0.5, 2.0]])
    u = fcm_memberships(x, sub.centers, 2.0)[0]
    # distances^2: 0.25 + 1 = 1.25 and 0.25 + 4 = 4.25 -> u1 = 4.25 / 5.5
    assert u[0] == pytest.approx(4.25 / 5.5)
    y1 = -10 * 0.5 - 2 * 2 + 260
    y2 = -20 * 0.5 - 4 * 2 + 270
    assert sub.predict(x)[0] == pytest.approx(u[0] * y1 + u[1] * y2)


def test_subsystem_rejects_inconsistent_shapes():
    with pytest.raises(ValueError, match="do not match"):
        FuzzySubsystem(centers=[[0.0, 1.0]], m=2.0, consequents=[[1.0, 2.0]], inputs=("a", "b"))


def test_energy_eq17_sums_power_times_duration_with_ep_zero_before_takeoff():
    model = load_vehicle("paper-hexarotor").power_model
    v_v = np.array([-2.0, 0.0, 1.0])
    v_h = np.array([0.0, 5.0, 0.0])
    t = np.array([10.0, 60.0, 20.0])
    # Table 6 evaluated by hand (Eqs. (5) and (2)), e_p = 0: 292.2606, 243.6184, 245.2803 W
    p_hand = [power_ahead_by_hand(a, b, 0.0) for a, b in zip(v_v, v_h, strict=True)]
    assert p_hand == pytest.approx([292.2606, 243.6184, 245.2803], abs=1e-4)
    expected = sum(p * d for p, d in zip(p_hand, t, strict=True))  # Eq. (17): 22445.32 J
    assert model.energy_required_j(v_v, v_h, t) == pytest.approx(expected, rel=1e-12)
    # climbing (v_v < 0) costs more than descending: a1 < 0 in Table 6 (ERRATA 7)
    p = model.power_ahead_w([-2.0, 2.0], [0.0, 0.0])
    assert p[0] > p[1]
    with pytest.raises(ValueError, match="non-negative"):
        model.energy_required_j([0.0], [0.0], [-1.0])


def test_power_model_round_trips_through_json_dict():
    model = load_vehicle("paper-hexarotor").power_model
    again = PowerModel.from_dict(model.to_dict())
    x = np.array([[-1.0, 3.0, 20.0], [0.5, 0.0, -10.0]])
    np.testing.assert_allclose(
        again.power_ahead_w(x[:, 0], x[:, 1], x[:, 2]),
        model.power_ahead_w(x[:, 0], x[:, 1], x[:, 2]),
    )
    assert again.maf_window == model.maf_window


def test_energy_to_end_matches_the_direct_sum_of_eq_17() -> None:
    from app.core.power import EnergyToEnd

    model = load_vehicle("paper-hexarotor").power_model
    rng = np.random.default_rng(0)
    n = 3000
    vv = np.cumsum(rng.normal(0, 0.05, n)).clip(-3, 3)
    vh = np.abs(np.cumsum(rng.normal(0, 0.1, n))).clip(0, 10)
    dt = np.full(n, 0.1)
    starts = np.arange(0, n, 97)
    e_at = rng.uniform(-40.0, 60.0, starts.size)
    grid = EnergyToEnd.build(model, vv, vh, dt, starts, (-40.0, 60.0))
    for w, (k, e) in enumerate(zip(starts, e_at, strict=True)):
        direct = model.energy_required_j(vv[k:], vh[k:], dt[k:], e_p_w=float(e))
        got = grid.energy_j(w, float(e))
        # 257 grid values: measured worst 1.2e-4 for this nearly crisp subsystem 2 (m2 = 1.03),
        # 0.06 s of the replay metric on 75 kJ; 1025 values give 1.6e-6
        assert got == pytest.approx(direct, rel=2e-4)
    assert grid.energy_j(0, 500.0) is None  # outside the grid: the caller sums directly
