"""Shared fixtures: the paper's battery (Table 3, ECM of Section 4.1) and the ORNL cell tests."""

from __future__ import annotations

from pathlib import Path

import pytest

from app.core.battery.model import BatteryModel, EcmParameters
from app.core.battery.ocv import invert_ocv_model
from app.core.fuzzy import TrapezoidTS

REPO = Path(__file__).resolve().parents[3]
PAPER_JSON = REPO.parent / "shared" / "reference" / "paper-hexarotor.json"
DATA = REPO / "tests" / "data" / "battery"
HPPC_CSV = DATA / "ornl-cell-hppc-25c.csv"
DISCHARGE_CSV = DATA / "ornl-cell-discharge-1c.csv"

# Table 3 and the ECM as published (paper-hexarotor.json), so the tests do not depend on the
# shared folder being present.
PAPER_OCV_RULES = [
    {"trapezoid": [-0.2073, -0.1045, -0.2485, 0.1568], "slope": 14.14, "intercept": 10.76},
    {"trapezoid": [0.0033, 0.0887, 0.2246, 0.4007], "slope": 2.565, "intercept": 10.71},
    {"trapezoid": [0.1731, 0.3055, 0.5641, 0.6686], "slope": 1.325, "intercept": 10.83},
    {"trapezoid": [0.5565, 0.6668, 0.7931, 1.0], "slope": 1.827, "intercept": 10.57},
    {"trapezoid": [0.7793, 0.8354, 1.077, 1.18], "slope": 1.912, "intercept": 10.69},
]
PAPER_ECM = {"r_i_ohm": 0.0416, "r_d_ohm": 0.0096, "c_d_f": 1016.0, "c_t_f": 14400.0}


def paper_battery() -> BatteryModel:
    ocv = TrapezoidTS.from_dict(PAPER_OCV_RULES)
    return BatteryModel(
        name="paper 3S 4Ah",
        capacity_ah=4.0,
        nominal_voltage_v=11.1,
        ecm=EcmParameters(**PAPER_ECM),
        ocv_of_soc=ocv,
        soc_of_ocv=invert_ocv_model(ocv, 5),
        cells_series=3,
    )


@pytest.fixture(scope="session")
def paper() -> BatteryModel:
    return paper_battery()
