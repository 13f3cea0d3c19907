"""The forecast wind of a pre-flight evaluation, checked against the power model's training."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any

import pytest

from app.services.documents import TrainingWind, training_wind
from app.services.errors import InvalidInput
from app.services.evaluation import MAX_WIND_MPS, WIND_MARGIN_MPS, evaluate, wind_warning
from app.services.missions import parse_mission
from app.services.vehicles import builtin_vehicle

DATA = Path(__file__).resolve().parents[1] / "data" / "missions"
MISSION = parse_mission(
    (DATA / "PX4-Autopilot__MC_mission_box.plan").read_bytes(), filename="box.plan"
)
PAPER = builtin_vehicle("paper-hexarotor")


def _trained_in(*winds: float | None) -> Any:
    """The paper vehicle with a power model whose training logs had these mean winds."""
    logs = [
        {
            "name": f"f{k}.ulg",
            "role": "training",
            "wind": None
            if w is None
            else {"mean_speed_mps": w, "from_deg": 90.0, "max_speed_mps": w + 1, "samples": 9},
        }
        for k, w in enumerate(winds)
    ]
    logs.append({"name": "v.ulg", "role": "validation", "wind": {"mean_speed_mps": 30.0}})
    training = {**PAPER.power_model.training, "provenance": {"logs": logs}}
    model = dataclasses.replace(PAPER.power_model, training=training)
    return dataclasses.replace(PAPER, power_model=model)


def test_training_wind_reads_the_training_logs_only() -> None:
    tw = training_wind(_trained_in(2.5, None, 4.0).power_model)
    assert tw == TrainingWind(logs=3, with_estimate=2, low_mps=2.5, high_mps=4.0)
    # the paper's published model has no provenance of its logs at all
    assert training_wind(PAPER.power_model) == TrainingWind(0, 0, None, None)


def test_the_warning_says_when_the_model_extrapolates_and_which_way() -> None:
    tw = TrainingWind(logs=5, with_estimate=5, low_mps=2.0, high_mps=4.0)
    for inside in (0.0, 2.0, 4.0, 4.0 + WIND_MARGIN_MPS):
        assert wind_warning(inside, tw) is None
    strong = wind_warning(4.0 + WIND_MARGIN_MPS + 0.1, tw)
    assert strong is not None and "stronger than the 2.0-4.0 m/s of the 5 training" in strong
    calm = wind_warning(0.5, TrainingWind(logs=2, with_estimate=2, low_mps=6.0, high_mps=8.0))
    assert calm is not None and "calmer than the 6.0-8.0 m/s" in calm
    unknown = wind_warning(3.0, TrainingWind(logs=2, with_estimate=0, low_mps=None, high_mps=None))
    assert unknown is not None and "carry no wind estimate" in unknown


def test_evaluate_reports_the_wind_and_never_changes_the_numbers_with_it() -> None:
    calm = evaluate(MISSION, _trained_in(2.0, 3.0), soc0=1.0)
    windy = evaluate(MISSION, _trained_in(2.0, 3.0), soc0=1.0, wind_mps=9.0)
    assert windy.evaluation.energy_required_j == calm.evaluation.energy_required_j
    assert windy.evaluation.flight_time_margin_s == calm.evaluation.flight_time_margin_s
    assert windy.feasible == calm.feasible
    extra = set(windy.evaluation.warnings) - set(calm.evaluation.warnings)
    assert len(extra) == 1 and "forecast wind 9.0 m/s is stronger" in extra.pop()
    out = windy.to_json()
    assert out["wind_mps"] == 9.0 and out["training_wind_mps"] == [2.0, 3.0]
    assert calm.to_json()["wind_mps"] is None
    inside = evaluate(MISSION, _trained_in(2.0, 3.0), soc0=1.0, wind_mps=3.5)
    assert inside.evaluation.warnings == calm.evaluation.warnings


@pytest.mark.parametrize("bad", [-0.1, math.nan, math.inf, MAX_WIND_MPS + 1, True, "5"])
def test_a_wind_that_is_not_a_wind_is_refused(bad: Any) -> None:
    with pytest.raises(InvalidInput) as exc:
        evaluate(MISSION, PAPER, soc0=1.0, wind_mps=bad)
    assert exc.value.location == ("wind_mps",)
