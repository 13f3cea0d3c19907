"""The mass model of the power model: power ~ mass^1.5 (momentum theory), the error input of
subsystem 2 on the empty vehicle's scale, extrapolation flagged, documents old and new."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from app.core.power import MassModel, PowerModel
from app.profiles import load_vehicle

G = 9.80665
RHO = 1.225


def _paper_model() -> PowerModel:
    return load_vehicle("paper-hexarotor").power_model


def test_the_factor_is_the_ratio_of_momentum_theory_hover_powers() -> None:
    # P_ind = (m g)^1.5 / sqrt(2 rho A): the ratio of two masses does not depend on A
    mass = MassModel(vehicle_mass_kg=3.1)
    area = 4 * np.pi * 0.165**2
    ideal = lambda m: (m * G) ** 1.5 / np.sqrt(2 * RHO * area)  # noqa: E731
    assert mass.factor(0.5) == pytest.approx(ideal(3.6) / ideal(3.1))
    assert mass.factor(0.0) == 1.0


def test_predictions_scale_and_the_error_input_is_on_the_empty_scale() -> None:
    base = _paper_model()
    with_mass = dataclasses.replace(base, mass=MassModel(3.1, (0.0, 0.5)))
    loaded = with_mass.for_payload(0.5)
    f = MassModel(3.1).factor(0.5)
    vv, vh = np.array([0.0, -1.0, 1.0]), np.array([0.0, 5.0, 10.0])
    np.testing.assert_allclose(loaded.power_now_w(vv, vh), f * base.power_now_w(vv, vh))
    # an error measured at the payload's scale is the empty vehicle's error times f
    np.testing.assert_allclose(
        loaded.power_ahead_w(vv, vh, f * 20.0), f * base.power_ahead_w(vv, vh, 20.0)
    )
    assert with_mass.mass_factor == 1.0  # payload 0: the empty vehicle
    with pytest.raises(ValueError, match="payload must be >= 0 kg"):
        with_mass.for_payload(-0.1)


def test_a_payload_outside_the_trained_ones_is_flagged_and_the_share_grows() -> None:
    m = MassModel(3.1, (0.0, 0.5))
    assert m.outside_kg(0.25) == 0.0 and m.extrapolation_share(0.25) == 0.0
    assert m.outside_kg(1.0) == pytest.approx(0.5)
    shares = [m.extrapolation_share(p) for p in (0.6, 1.0, 2.0)]
    assert 0 < shares[0] < shares[1] < shares[2]
    # half the spread of exponents 1 and 2 on the mass ratio to the nearest trained payload
    r = 4.1 / 3.6
    assert shares[1] == pytest.approx((r**2 - r) / 2)


def test_documents_with_and_without_mass_model_round_trip() -> None:
    base = _paper_model()
    old = base.to_dict()
    assert "mass_model" not in old and PowerModel.from_dict(old).mass is None
    new = dataclasses.replace(base, mass=MassModel(3.1, (0.5, 0.0))).to_dict()
    back = PowerModel.from_dict(new)
    assert back.mass == MassModel(3.1, (0.0, 0.5))
    # a payload nobody gave is taken on the pessimistic side: the heaviest trained one
    assert back.payload_kg == 0.5 and back.mass_factor == pytest.approx(MassModel(3.1).factor(0.5))
    with pytest.raises(ValueError, match="vehicle mass must be > 0"):
        MassModel(0.0)
