import json

import numpy as np
import pytest

from app.core.power import PowerModel
from app.core.power_training import (
    PowerSamples,
    TrainingSettings,
    lead_pairs,
    split_train_validation,
    train_power_model,
    window_error_statistics,
)


def synthetic_flights(rng, n=4000, flights=4):
    """Power that depends on climb and on speed the way Table 5 does, plus a slow drift."""
    t = np.arange(n) * 0.1
    v_h = np.clip(3 + 3 * np.sin(t / 40) + rng.normal(0, 0.3, n), 0, None)
    v_v = 1.5 * np.sin(t / 17) + rng.normal(0, 0.1, n)
    power = 260 - 18 * v_v - 3 * v_h + 0.4 * v_h**2 + 8 * np.sin(t / 100) + rng.normal(0, 5, n)
    return PowerSamples(v_v, v_h, power, np.arange(n) // (n // flights), 0.1)


# The end-of-flight split, the old w2 and the fuzzy model: the figures below were measured
# with them before held-out-flight validation (tests/core/test_power_heldout.py).
SMALL = TrainingSettings(
    n_particles=8, n_iterations=6, clusters_bounds=(2, 6), maf_window=20, w2=0.5,
    holdout="end-of-flight", model="fuzzy",
)  # fmt: skip


def test_training_learns_the_power_surface_and_reports_progress():
    rng = np.random.default_rng(11)
    samples = synthetic_flights(rng)
    events = []
    model = train_power_model(
        samples, np.random.default_rng(0), settings=SMALL, progress=lambda *a: events.append(a)
    )
    # 6 iterations per subsystem, reported in order
    assert [e[:2] for e in events] == [(1, i) for i in range(1, 7)] + [(2, i) for i in range(1, 7)]
    assert 2 <= model.subsystem1.n_clusters <= 6 and 1.01 <= model.subsystem1.m <= 3.5
    # Eq. (19) for the chosen candidates: J = w1 mean|e_p| + w2 M on the validation set
    # (measured J1 = 5.7243 + 0.5 * 2, J2 = 5.6466 + 0.5 * 2)
    t = model.training
    v = model.validation
    assert SMALL.w1 == 1.0 and SMALL.w2 == 0.5
    maes = {"subsystem1": v["subsystem1"]["mean_abs_error_w"], "subsystem2": v["mean_abs_error_w"]}
    subs = {"subsystem1": model.subsystem1, "subsystem2": model.subsystem2}
    for name, mae in maes.items():
        clusters = t[name]["clusters"]
        assert t[name]["cost"] == pytest.approx(1.0 * mae + 0.5 * clusters, rel=1e-12)
        assert clusters == subs[name].n_clusters and t[name]["fcm_exponent_m"] == subs[name].m
        assert t[name]["cost"] == pytest.approx(min(t[name]["cost_history"]), rel=1e-12)
    # Subsystem 1 from velocities alone: its error is the noise (5 W) plus the drift (8 W).
    s1 = model.validation["subsystem1"]
    assert s1["mean_abs_error_w"] < 10.0
    # Subsystem 2 sees the smoothed error, so it explains the drift: better than subsystem 1.
    assert model.validation["mean_abs_error_w"] < s1["mean_abs_error_w"]
    # Validation: the last 300 samples of each of 4 flights. The 60 s lead is capped at
    # half a validation stretch (15 s = 150 samples), leaving 150 pairs per flight.
    assert model.training["e_p_lead_s_used"] == pytest.approx(15.0)
    assert model.validation["n_samples"] == 600
    # Climb costs power: the fitted surface says so (ERRATA 7 sign convention).
    # The surface's only climb term is -18 v_v: 4 * 18 = 72 W between v_v = -2 and +2 m/s.
    # The fit departs from it by what of the drift 8 sin(t / 100) the v_v slope absorbs
    # (least squares of the training drift on [v_v, v_h, 1]: -0.77 W per m/s, 3.1 W over
    # the 4 m/s) and by the 5 W noise (slope s.e. 5 / (1.07 sqrt(2800)) = 0.09 W per m/s,
    # 0.35 W over 4 m/s): within 72 +- (3.1 + 3 * 0.35) = 72 +- 4.2 W. Measured 69.67 W.
    p = model.power_now_w([-2.0, 2.0], [3.0, 3.0])
    assert p[0] - p[1] == pytest.approx(4 * 18, abs=4.2)
    assert p[0] - p[1] == pytest.approx(69.67, abs=0.5)
    assert t["n_train_samples"] == 2800 and t["subsystem1"]["n_evaluations"] == 8 * 7
    # The constricted swarm revisits candidates: measured 28 and 23 distinct of 56.
    assert t["subsystem1"]["n_unique_candidates"] < t["subsystem1"]["n_evaluations"]
    assert t["subsystem2"]["n_unique_candidates"] < t["subsystem2"]["n_evaluations"]
    windows = model.validation["window_mean_error"]
    assert windows["window_s"][0] == 1.0 and len(windows["rms_w"]) == len(windows["window_s"])
    assert windows["rms_w"][-1] < model.validation["rmse_w"]  # noise averages out


def test_training_is_reproducible_and_serialisable():
    samples = synthetic_flights(np.random.default_rng(1), n=2000, flights=2)
    a = train_power_model(samples, np.random.default_rng(3), settings=SMALL)
    b = train_power_model(samples, np.random.default_rng(3), settings=SMALL)
    np.testing.assert_array_equal(a.subsystem2.centers, b.subsystem2.centers)
    for sa, sb in ((a.subsystem1, b.subsystem1), (a.subsystem2, b.subsystem2)):
        np.testing.assert_array_equal(sa.centers, sb.centers)
        np.testing.assert_array_equal(sa.consequents, sb.consequents)
        assert sa.m == sb.m
    assert a.training["subsystem2"]["cost_history"] == b.training["subsystem2"]["cost_history"]
    # Another seed flies another swarm: the cost histories differ (measured first-iteration
    # J1 5.0683 against 5.0594).
    c = train_power_model(samples, np.random.default_rng(4), settings=SMALL)
    assert c.training["subsystem1"]["cost_history"] != a.training["subsystem1"]["cost_history"]
    again = PowerModel.from_dict(json.loads(json.dumps(a.to_dict())))
    np.testing.assert_allclose(
        again.power_ahead_w([0.0], [2.0], [5.0]), a.power_ahead_w([0.0], [2.0], [5.0])
    )


def test_parallel_workers_give_the_same_model_as_one_process():
    samples = synthetic_flights(np.random.default_rng(5), n=2000, flights=2)
    serial = train_power_model(samples, np.random.default_rng(9), settings=SMALL)
    parallel = train_power_model(
        samples,
        np.random.default_rng(9),
        settings=TrainingSettings(**{**SMALL.__dict__, "workers": 2}),
    )
    np.testing.assert_allclose(parallel.subsystem1.centers, serial.subsystem1.centers)
    np.testing.assert_allclose(parallel.subsystem2.consequents, serial.subsystem2.consequents)


def test_split_holds_out_the_end_of_every_flight():
    s = PowerSamples(np.zeros(10), np.ones(10), np.arange(10.0), [0] * 6 + [1] * 4)
    train, val = split_train_validation(s, 0.5)
    np.testing.assert_array_equal(val.power_w, [3.0, 4.0, 5.0, 8.0, 9.0])
    np.testing.assert_array_equal(train.power_w, [0.0, 1.0, 2.0, 6.0, 7.0])


def test_samples_reject_bad_input():
    with pytest.raises(ValueError, match="NaN"):
        PowerSamples([np.nan], [0.0], [1.0], [0])
    with pytest.raises(ValueError, match=">= 0"):
        PowerSamples([0.0], [-1.0], [1.0], [0])
    with pytest.raises(ValueError, match="samples"):
        PowerSamples([0.0, 1.0], [0.0], [1.0], [0])
    with pytest.raises(ValueError, match="training samples"):
        train_power_model(PowerSamples(np.zeros(5), np.zeros(5), np.ones(5), np.zeros(5)),
                          np.random.default_rng(0), settings=SMALL)  # fmt: skip


def test_window_statistics_average_out_noise_but_keep_a_bias():
    rng = np.random.default_rng(0)
    noise = rng.normal(0.0, 10.0, 60000)  # 10 W white noise at 10 Hz, two flights
    stats = window_error_statistics(noise, np.repeat([0, 1], 30000), 0.1, (1.0, 10.0, 100.0))
    assert stats["window_s"] == [1.0, 10.0, 100.0]
    # RMS of a mean of n independent samples: 10 / sqrt(n)
    np.testing.assert_allclose(
        stats["rms_w"], [10 / np.sqrt(10), 1.0, 10 / np.sqrt(1000)], rtol=0.1
    )
    assert stats["n_blocks"] == [6000.0, 600.0, 60.0]
    biased = window_error_statistics(noise + 5.0, np.zeros(60000), 0.1, (100.0, 10000.0))
    assert biased["rms_w"][0] == pytest.approx(5.0, abs=0.1)
    assert biased["window_s"] == [100.0]  # a window longer than every flight is left out


def test_lead_pairs_pair_the_earlier_error_with_the_later_power():
    s = PowerSamples(np.zeros(6), np.arange(6.0), np.arange(6.0) * 10, [0, 0, 0, 0, 1, 1])
    x, y = lead_pairs(s, np.array([1.0, 2.0, 3.0, 4.0, 5.0, 6.0]), 2)
    np.testing.assert_array_equal(y, [20.0, 30.0])  # flight 1 is too short for the lead
    np.testing.assert_array_equal(x[:, 2], [1.0, 2.0])  # the error two samples earlier
    np.testing.assert_array_equal(x[:, 1], [2.0, 3.0])  # with the velocities of the power
    e_p = np.array([0.5, -1.5, 2.5, -3.5, 4.5, -5.5])
    x0, y0 = lead_pairs(s, e_p, 0)  # the paper's pairing: every sample with its own error
    assert x0.shape == (6, 3)
    assert y0.size == 6
    np.testing.assert_array_equal(x0[:, 2], e_p)
    np.testing.assert_array_equal(x0[:, :2], s.velocities)
    np.testing.assert_array_equal(y0, s.power_w)


def test_the_paper_pairing_keeps_every_validation_sample():
    samples = synthetic_flights(np.random.default_rng(2), n=2000, flights=2)
    settings = TrainingSettings(**{**SMALL.__dict__, "e_p_lead_s": 0.0})
    model = train_power_model(samples, np.random.default_rng(0), settings=settings)
    assert model.validation["n_samples"] == 600
    assert model.training["e_p_lead_s_used"] == 0.0
