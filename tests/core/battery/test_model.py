import dataclasses

import numpy as np
import pytest

from app.core.battery.model import BatteryModel, EcmParameters, ResistanceScale
from app.profiles import load_vehicle

PAPER = load_vehicle("paper-hexarotor").battery


@pytest.mark.parametrize(
    ("field", "value"),
    [("capacity_ah", -4.0), ("capacity_ah", float("inf")), ("nominal_voltage_v", 0.0),
     ("cells_series", 0), ("cells_parallel", 1.5)],
)  # fmt: skip
def test_battery_model_rejects_impossible_values(field, value):
    data = PAPER.to_dict()
    data[field] = value
    with pytest.raises(ValueError, match=field):
        BatteryModel(
            **{
                **{k: getattr(PAPER, k) for k in ("name", "ecm", "ocv_of_soc", "soc_of_ocv")},
                "capacity_ah": data["capacity_ah"],
                "nominal_voltage_v": data["nominal_voltage_v"],
                "cells_series": data["cells_series"],
                "cells_parallel": data["cells_parallel"],
            }
        )


def test_ecm_rejects_infinite_parameters():
    with pytest.raises(ValueError, match="c_t_f must be positive and finite"):
        EcmParameters(r_i_ohm=0.04, r_d_ohm=0.01, c_d_f=1000.0, c_t_f=float("inf"))


def test_resistance_scale_round_trips_and_refuses_bad_tables() -> None:
    scale = ResistanceScale(soc=(0.0, 0.1, 0.5), factor=(2.0, 1.25, 1.0))
    assert float(scale(-0.2)) == 2.0 and float(scale(0.05)) == pytest.approx(1.625)
    assert float(scale(0.9)) == 1.0  # held beyond the table
    paper = PAPER
    b = dataclasses.replace(paper, resistance_scale=scale)
    back = BatteryModel.from_dict(b.to_dict())
    assert back.resistance_scale == scale
    np.testing.assert_allclose(back.resistance_factor([0.0, 0.3]), [2.0, 1.125])
    assert paper.resistance_factor(0.1) == pytest.approx(1.0)
    for soc, factor in (((0.1, 0.1), (1.0, 1.0)), ((0.0, 0.5), (1.0, -1.0)), ((0.0,), (1.0,))):
        with pytest.raises(ValueError, match="resistance scale"):
            ResistanceScale(soc=soc, factor=factor)
