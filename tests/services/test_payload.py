"""The payload as an input: trained on the empty vehicle's power (real M100 flights, shared
data; tests/m100.py), predicted for 500 g, flagged outside the trained payloads."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from app.core.mission.parse import read_mission_file
from app.core.power import MassModel
from app.core.power_training import TrainingSettings
from app.logs import load_flight_log
from app.profiles import load_vehicle
from app.services.errors import InvalidInput
from app.services.evaluation import evaluate
from app.services.power_models import LogInput, train_power
from tests.m100 import REPO, m100_file

BOX = REPO / "tests" / "data" / "missions" / "PX4-Autopilot__MC_mission_box.plan"
SMALL = TrainingSettings(n_particles=2, n_iterations=1, workers=1, model="fuzzy")


def _mean_power_error(model, rec, payload_kg: float) -> float:
    air = rec["in_air"] == 1
    vv, vh, p = rec["v_v_mps"][air], rec["v_h_mps"][air], rec["power_w"][air]
    ok = np.isfinite(vv) & np.isfinite(vh) & np.isfinite(p)
    pred = model.for_payload(payload_kg).power_now_w(vv[ok], vh[ok])
    return float(np.mean(pred) / np.mean(p[ok]) - 1.0)


def test_trained_on_0_g_the_mass_law_predicts_500_g_better_than_without() -> None:
    train = [LogInput(str(m100_file(n)), m100_file(n)) for n in (10, 108, 170)]  # 0 g, 6 m/s
    with_mass = train_power(train, settings=SMALL, vehicle_mass_kg=3.1).model
    without = train_power(train, settings=SMALL).model
    assert with_mass.mass is not None and with_mass.mass.trained_payloads_kg == (0.0,)
    loaded = load_flight_log(m100_file(93))  # 500 g, 6 m/s
    err_mass = _mean_power_error(with_mass, loaded, 0.5)
    err_none = _mean_power_error(without, loaded, 0.0)
    # measured: 500 g takes about 19 % more power; the model without mass misses all of it
    assert err_none < -0.12
    assert abs(err_mass) < 0.08 and abs(err_mass) < abs(err_none) / 2


def test_the_vehicle_mass_needs_every_log_s_payload(tmp_path) -> None:
    plain = tmp_path / "10.csv"
    import gzip
    import shutil

    with gzip.open(m100_file(10), "rb") as src, open(plain, "wb") as dst:
        shutil.copyfileobj(src, dst)
    with pytest.raises(InvalidInput, match="does not say its payload") as info:
        train_power([LogInput("10.csv", plain)], settings=SMALL, vehicle_mass_kg=3.1)
    assert info.value.location == ("10.csv",)


def test_evaluate_flags_a_payload_outside_the_trained_ones_and_widens_the_band() -> None:
    base = load_vehicle("paper-hexarotor")
    vehicle = dataclasses.replace(
        base, power_model=dataclasses.replace(base.power_model, mass=MassModel(1.8, (0.0, 0.3)))
    )
    mission = read_mission_file(BOX)
    inside = evaluate(mission, vehicle, soc0=1.0, payload_kg=0.3)
    outside = evaluate(mission, vehicle, soc0=1.0, payload_kg=0.9)
    empty = evaluate(mission, vehicle, soc0=1.0, payload_kg=0.0)
    assert inside.evaluation.energy_required_j > empty.evaluation.energy_required_j
    assert not any("outside the payloads" in w for w in inside.evaluation.warnings)
    assert any("0.6 kg outside the payloads" in w for w in outside.evaluation.warnings)

    def rel_width(r) -> float:
        lo, hi = r.evaluation.energy_required_band_j
        return (hi - lo) / r.evaluation.energy_required_j

    assert rel_width(outside) > rel_width(inside) + 0.1
    assert outside.to_json()["payload_kg"] == 0.9
    assert outside.to_json()["training_payloads_kg"] == [0.0, 0.3]
    # no payload given: predicted for the heaviest trained payload, and said so
    unsaid = evaluate(mission, vehicle, soc0=1.0)
    assert unsaid.evaluation.energy_required_j == pytest.approx(inside.evaluation.energy_required_j)
    assert any("no payload given" in w for w in unsaid.evaluation.warnings)
    assert unsaid.to_json()["payload_assumed_kg"] == 0.3 and unsaid.to_json()["payload_kg"] is None
    # a model without a mass model: the payload still enters (issue 19: a payload that
    # changes nothing is a wrong GO), by the mass law from the vehicle's mass, widened
    plain = evaluate(mission, base, soc0=1.0, payload_kg=0.5)
    bare = evaluate(mission, base, soc0=1.0)
    assert any("trained without a mass" in w for w in plain.evaluation.warnings)
    assert any("0.5 kg outside the payloads" in w for w in plain.evaluation.warnings)
    ratio = plain.evaluation.energy_required_j / bare.evaluation.energy_required_j
    assert ratio == pytest.approx(((1.8 + 0.5) / 1.8) ** 1.5, rel=1e-6)
    assert plain.evaluation.flight_time_margin_s < bare.evaluation.flight_time_margin_s
    lo, hi = plain.evaluation.energy_required_band_j
    assert lo < plain.evaluation.energy_required_j < hi
    # and is refused when neither the model nor the vehicle has a mass
    with pytest.raises(InvalidInput, match="cannot enter the prediction") as no_mass:
        evaluate(mission, dataclasses.replace(base, mass_kg=None), soc0=1.0, payload_kg=0.5)
    assert no_mass.value.location == ("payload_kg",)
    with pytest.raises(InvalidInput) as bad:
        evaluate(mission, base, soc0=1.0, payload_kg=-1.0)
    assert bad.value.location == ("payload_kg",)
