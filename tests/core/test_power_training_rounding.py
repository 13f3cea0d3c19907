"""Eq. (19) rounding of M' and the e_p lead check of :mod:`app.core.power_training`."""

from __future__ import annotations

import numpy as np
import pytest

from app.core.power_training import (
    PowerSamples,
    TrainingSettings,
    candidate_key,
    effective_lead,
)


@pytest.mark.parametrize(
    ("m_prime", "clusters"),
    [(2.5, 3), (3.5, 4), (4.5, 5), (2.49, 2), (2.51, 3), (19.5, 20), (20.4, 20), (1.2, 2)],
)
def test_m_prime_rounds_half_up(m_prime: float, clusters: int) -> None:
    # np.round sends 2.5 to 2 and 4.5 to 4 (half to even); Eq. (19) means the nearest integer
    assert candidate_key(np.array([m_prime, 2.0]), TrainingSettings(), 1000)[0] == clusters


def test_key_clips_and_rounds_m() -> None:
    s = TrainingSettings()
    assert candidate_key([7.5, 2.004], s, 5) == (5, 2.0)  # at most max_clusters
    assert candidate_key([3.0, 1.0], s, 100) == (3, 1.01)  # m clipped to m_bounds
    assert candidate_key([3.0, 2.345], s, 100) == (3, pytest.approx(2.35))


def _samples(n: int) -> PowerSamples:
    return PowerSamples(
        v_v_mps=np.zeros(n), v_h_mps=np.ones(n), power_w=np.full(n, 300.0),
        flight_id=np.zeros(n, dtype=np.int64),
    )  # fmt: skip


@pytest.mark.parametrize("lead_s", [float("nan"), float("inf"), -1.0])
def test_effective_lead_rejects_non_finite_and_negative(lead_s: float) -> None:
    with pytest.raises(ValueError, match="finite number of seconds >= 0"):
        effective_lead(_samples(100), _samples(100), lead_s)


def test_effective_lead_caps_at_half_the_validation_stretch() -> None:
    assert effective_lead(_samples(100), _samples(100), 2.0) == 20
    assert effective_lead(_samples(100), _samples(100), 60.0) == 50
    assert effective_lead(_samples(100), _samples(100), 0.0) == 0


def test_train_subsystem_fits_three_clusters_for_m_prime_2_5(monkeypatch) -> None:
    """The swarm's best M' = 2.5 becomes a 3-cluster subsystem (np.round gave 2)."""
    from app.core import power_training
    from app.core.pso import PsoResult

    def fake_pso(cost, lower, upper, rng, **kw):  # type: ignore[no-untyped-def]
        best = np.array([2.5, 2.0])
        return PsoResult(best, float(cost(best[None, :])[0]), np.zeros(1), 1)

    monkeypatch.setattr(power_training, "pso_minimize", fake_pso)
    rng = np.random.default_rng(0)
    x = rng.uniform(0.0, 10.0, (200, 2))
    y = 100.0 + 5.0 * x[:, 0] + x[:, 1] ** 2
    out = power_training.train_subsystem(
        x[:150], y[:150], x[150:], y[150:], np.random.default_rng(1),
        inputs=("v_v_mps", "v_h_mps"), settings=TrainingSettings(),
    )  # fmt: skip
    assert out.n_clusters == 3
    assert out.best.subsystem.n_clusters == 3
    assert out.best.subsystem.centers.shape == (3, 2)
