"""Held-out-flight model selection, baselines, per-job state and parallel candidates."""

from __future__ import annotations

import threading

import numpy as np
import pytest

from app.core.fcm import fcm_memberships
from app.core.fuzzy import fit_consequents
from app.core.power_candidates import CandidateProblem, FitSettings, fit_candidate
from app.core.power_samples import PowerSamples, flight_folds
from app.core.power_training import TrainingSettings, train_power_model
from app.core.power_validation import linear_features

SMALL = TrainingSettings(n_particles=6, n_iterations=4, clusters_bounds=(2, 5), maf_window=20)


def flights(rng: np.random.Generator, n_flights: int = 4, n: int = 600) -> PowerSamples:
    """Flights of one vehicle, each with its own wind offset (a per-flight bias)."""
    vv, vh, pw, fid = [], [], [], []
    for f in range(n_flights):
        t = np.arange(n) * 0.1
        v_h = np.clip(3 + 3 * np.sin(t / 20 + f) + rng.normal(0, 0.3, n), 0, None)
        v_v = 1.5 * np.sin(t / 9 + f) + rng.normal(0, 0.1, n)
        wind = rng.normal(0, 6)
        p = 260 - 18 * v_v - 3 * v_h + 0.6 * v_h**2 + wind + rng.normal(0, 5, n)
        vv.append(v_v), vh.append(v_h), pw.append(p), fid.append(np.full(n, f))
    return PowerSamples(
        np.concatenate(vv), np.concatenate(vh), np.concatenate(pw), np.concatenate(fid), 0.1
    )


def test_folds_hold_out_whole_flights_and_blocks_of_a_single_flight() -> None:
    s = flights(np.random.default_rng(0), n_flights=5, n=50)
    fold, text = flight_folds(s, max_folds=8)
    assert "leave one flight out (5 flights)" == text
    for f in range(5):  # every fold is exactly one flight
        np.testing.assert_array_equal(np.unique(s.log_id[fold == f]), [f])
    fold3, text3 = flight_folds(s, max_folds=3)
    assert text3 == "3 folds of whole flights (5 flights)"
    for f in range(5):  # a flight is never split between folds
        assert np.unique(fold3[s.log_id == f]).size == 1
    one = s.select(s.log_id == 0)
    fold1, text1 = flight_folds(one, max_folds=8)
    assert text1.startswith("one flight only: 4 contiguous blocks")
    np.testing.assert_array_equal(np.bincount(fold1), [13, 12, 13, 12])
    assert np.all(np.diff(fold1) >= 0)  # contiguous


def test_held_out_predictions_come_from_fits_without_that_flight() -> None:
    s = flights(np.random.default_rng(1))
    fold, _ = flight_folds(s, 8)
    problem = CandidateProblem(
        x=s.velocities, y=s.power_w, fold=fold, final_folds=(0, 1, 2, 3),
        heldout_index=np.arange(len(s)), inputs=("v_v_mps", "v_h_mps"), seed=7,
        settings=FitSettings(),
    )  # fmt: skip
    fit = fit_candidate(problem, 3, 1.8)
    centres = fit.subsystem.centers
    u = fcm_memberships(s.velocities, centres, 1.8)
    for f in range(4):  # independent check: lstsq of Eqs. (6)-(9) on the other flights
        tr, te = fold != f, fold == f
        theta = fit_consequents(s.velocities[tr], u[tr], s.power_w[tr]).consequents
        xe = np.column_stack([s.velocities[te], np.ones(te.sum())])
        pred = np.sum(u[te] * (xe @ theta.T), axis=1)
        np.testing.assert_allclose(fit.heldout_predictions_w[te], pred, rtol=1e-9, atol=1e-7)
    # the final consequents are the fit on every flight
    full = fit_consequents(s.velocities, u, s.power_w).consequents
    np.testing.assert_allclose(fit.subsystem.consequents, full, rtol=1e-8, atol=1e-6)
    assert fit.cost == pytest.approx(np.mean(np.abs(fit.validation_errors_w)) + 0.5 * 3)


def test_training_reports_baselines_on_the_same_held_out_flights() -> None:
    s = flights(np.random.default_rng(2))
    model = train_power_model(s, np.random.default_rng(0), settings=SMALL)
    b = model.training["baselines"]
    assert b == model.validation["baselines"]
    assert b["holdout"] == "leave one flight out (4 flights)"
    t1 = b["subsystem1_targets"]
    assert t1["n_samples"] == len(s)
    # independent: leave-one-flight-out constant and linear regression on (v_v, v_h, v_h^2)
    feats = np.column_stack([linear_features(s.v_v_mps, s.v_h_mps), np.ones(len(s))])
    const, lin = [], []
    for f in range(4):
        tr, te = s.log_id != f, s.log_id == f
        const.append(np.abs(s.power_w[te] - s.power_w[tr].mean()))
        th = np.linalg.lstsq(feats[tr], s.power_w[tr], rcond=None)[0]
        lin.append(np.abs(s.power_w[te] - feats[te] @ th))
    assert t1["constant_w"] == pytest.approx(np.mean(np.concatenate(const)), rel=1e-9)
    assert t1["linear_w"] == pytest.approx(np.mean(np.concatenate(lin)), rel=1e-9)
    # the surface is quadratic in v_h: a linear regression on v_h^2 is hard to beat, and
    # the per-flight wind bias (6 W) is what neither explains
    assert t1["linear_w"] < t1["constant_w"] - 5.0
    assert b["model"] in ("fuzzy", "linear")
    t2 = b["subsystem2_targets"]
    assert b["fuzzy_beats_linear"] == (t2["fuzzy_w"] < min(t2["linear_cascade_w"], t2["linear_w"]))
    # by how much the written model won: each candidate's held-out error and the margin
    sel = b["selection"]
    linear = min(t2["linear_cascade_w"], t2["linear_w"])
    assert sel["held_out_w"] == {
        "fuzzy": t2["fuzzy_w"], "linear": linear, "constant": t2["constant_w"]
    }  # fmt: skip
    assert sel["chosen"] == b["model"] and sel["chosen_w"] == sel["held_out_w"][b["model"]]
    other = "linear" if b["model"] == "fuzzy" else "fuzzy"
    assert sel["runner_up"] == other
    assert sel["margin_w"] == pytest.approx(sel["held_out_w"][other] - sel["chosen_w"])
    assert sel["margin_w"] >= 0  # auto picked the lower held-out error
    assert sel["margin_rel"] == pytest.approx(sel["margin_w"] / sel["held_out_w"][other])
    assert sorted(sel["held_out_w"].values()) == [sel["held_out_w"][k] for k in sel["ranking"]]


def test_selection_margin_is_negative_when_the_written_model_is_not_the_best() -> None:
    from app.core.power_training import selection_margin

    sel = selection_margin(
        {"fuzzy": 30.0, "linear": 25.0, "constant": 40.0},
        chosen="fuzzy",
        selectable=("fuzzy", "linear"),
    )
    assert sel["runner_up"] == "linear" and sel["margin_w"] == pytest.approx(-5.0)
    assert sel["margin_rel"] == pytest.approx(-0.2)
    assert sel["ranking"] == ["linear", "fuzzy", "constant"]


def test_linear_model_is_the_regression_and_serves_the_pipeline() -> None:
    s = flights(np.random.default_rng(3))
    settings = TrainingSettings(**{**SMALL.__dict__, "model": "linear"})
    model = train_power_model(s, np.random.default_rng(0), settings=settings)
    assert model.training["model"] == "linear"
    assert model.subsystem1.n_clusters == 1 and model.subsystem2.n_clusters == 1
    feats = np.column_stack([linear_features(s.v_v_mps, s.v_h_mps), np.ones(len(s))])
    th = np.linalg.lstsq(feats, s.power_w, rcond=None)[0]
    np.testing.assert_allclose(model.power_now_w(s.v_v_mps, s.v_h_mps), feats @ th, rtol=1e-9)
    e = model.energy_required_j([0.0, -1.0], [5.0, 2.0], [10.0, 20.0], e_p_w=3.0)
    assert np.isfinite(e) and e > 0


def _key(model):  # type: ignore[no-untyped-def]
    return (
        model.subsystem1.centers.tolist(), model.subsystem2.consequents.tolist(),
        model.training["subsystem1"]["cost_history"], model.training["subsystem2"]["cost_history"],
    )  # fmt: skip


def test_two_trainings_in_threads_equal_serial_runs() -> None:
    a, b = flights(np.random.default_rng(4)), flights(np.random.default_rng(5), n_flights=3)
    serial = [
        train_power_model(a, np.random.default_rng(1), settings=SMALL),
        train_power_model(b, np.random.default_rng(2), settings=SMALL),
    ]
    out: dict[int, object] = {}

    def run(k: int, data: PowerSamples, seed: int) -> None:
        out[k] = train_power_model(data, np.random.default_rng(seed), settings=SMALL)

    threads = [
        threading.Thread(target=run, args=(0, a, 1)),
        threading.Thread(target=run, args=(1, b, 2)),
    ]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert _key(out[0]) == _key(serial[0])
    assert _key(out[1]) == _key(serial[1])
    assert _key(serial[0]) != _key(serial[1])


def test_worker_count_changes_candidates_in_flight_not_the_model() -> None:
    s = flights(np.random.default_rng(6))
    settings = TrainingSettings(**{**SMALL.__dict__, "n_particles": 10, "n_iterations": 3})
    one = train_power_model(s, np.random.default_rng(3), settings=settings)
    many = train_power_model(
        s,
        np.random.default_rng(3),
        settings=TrainingSettings(**{**settings.__dict__, "workers": 4}),
    )
    assert _key(one) == _key(many)
    assert one.training["subsystem1"]["max_candidates_in_flight"] == 1
    # chunk_size is 2: more than 2 in flight means the speculative positions were used
    assert many.training["subsystem1"]["max_candidates_in_flight"] > 2
