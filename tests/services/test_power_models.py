"""train_power: the model with its provenance, from bytes as the API uploads them."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import pytest

from app.core.power_training import TrainingSettings
from app.services.documents import parse_power_model
from app.services.errors import InvalidInput
from app.services.power_models import LogInput, train_power

MECH = (
    Path(__file__).resolve().parents[2]
    / "tests"
    / "data"
    / "logs"
    / ("ardupilot-copter-mechanical_fail.log")
)
FAST = TrainingSettings(n_particles=4, n_iterations=2, workers=1)


def test_provenance_and_document_round_trip() -> None:
    raw = MECH.read_bytes()
    calls: list[tuple[int, int]] = []
    report = train_power(
        [LogInput("flight.log", raw, 0.0, 70.0)],
        validation_logs=[LogInput("flight.log@70:93", MECH, 70.0, 93.0)],
        settings=FAST,
        seed=3,
        progress=lambda sub, it, n, *rest: calls.append((sub, it)),
    )
    prov = report.model.training["provenance"]
    assert prov["seed"] == 3 and prov["settings"]["n_particles"] == 4
    first, second = prov["logs"]
    assert first["sha256"] == hashlib.sha256(raw).hexdigest() == second["sha256"]
    assert (first["role"], first["window_s"]) == ("training", [0.0, 70.0])
    assert second["role"] == "validation" and first["selection"]["kept"] > 0
    assert {s for s, _ in calls} == {1, 2}
    doc = json.loads(json.dumps(report.model_document(), allow_nan=False))
    back = parse_power_model(doc, source="m.json")
    assert back.subsystem2.n_clusters == report.model.subsystem2.n_clusters
    assert report.to_json()["provenance"] == json.loads(json.dumps(prov))


def test_bad_logs_and_settings_are_invalid_input() -> None:
    with pytest.raises(InvalidInput) as info:
        train_power([("x.ulg", b"ULog\x01\x12\x35 truncated")], settings=FAST)
    assert info.value.location[0] == "x.ulg"
    with pytest.raises(InvalidInput) as info:
        train_power([("m.log", MECH)], settings=TrainingSettings(n_particles=1))
    assert info.value.location == ("n_particles",)
    with pytest.raises(InvalidInput, match="at least one training log"):
        train_power([], settings=FAST)
