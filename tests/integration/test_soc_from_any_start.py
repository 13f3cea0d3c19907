"""EKF SoC from any start (issue 9): the simulator's test matrix, initial SoC not given.

soc0 in {1.0, 0.9, 0.8, 0.6, 0.4} x {fresh, aged pack} x {a model identified from a
simulated pulse test of that pack, the paper's model}, the 42-waypoint validation flight
(seed 3), replayed with the mission as a live link would. ``bench/bench_soc_matrix.py``
prints the same matrix as a table (measured, this commit: fitted model worst RMSE 0.015
and worst |error| after 60 s 0.018; paper model worst RMSE 0.039).

Checked: the issue's aims for the fitted model (RMSE <= 2 %, |error| <= 3 % after 60 s),
for the paper's model no false NO-GO caused by the SoC (the SoC errs optimistic or within
2 % wherever the flight completed), and consistency: the truth inside the filter's 3 sigma.
"""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench"))

from bench_soc_matrix import SOC0, fitted_battery, fly, run_case

from app.profiles import load_vehicle
from app.sim.vehicle import TruthBatteryParams

pytestmark = pytest.mark.slow

PAPER = load_vehicle("paper-hexarotor")
FRESH = TruthBatteryParams()
PACKS = {"fresh": FRESH, "aged": FRESH.aged()}


@pytest.fixture(scope="module")
def cases():
    out = {}
    for name, pack in PACKS.items():
        fitted = dataclasses.replace(PAPER, battery=fitted_battery(pack))
        for soc0 in SOC0:
            res = fly(pack, soc0, 3, PAPER)
            for model, vehicle in (("fitted", fitted), ("paper", PAPER)):
                out[(name, soc0, model)] = (run_case(res, vehicle, soc0, labels=(name, model)), res)
    return out


@pytest.mark.parametrize("pack", list(PACKS))
@pytest.mark.parametrize("soc0", SOC0)
def test_fitted_model_meets_the_aim(cases, pack, soc0) -> None:
    c, _ = cases[(pack, soc0, "fitted")]
    assert c.rmse <= 0.02
    if np.isfinite(c.max_after_60s):  # the aged pack at 0.4 flies 25 s only
        assert c.max_after_60s <= 0.03
    assert c.within_3_sigma == 1.0
    assert c.flags == "-"  # a model fitted to the pack is not flagged


@pytest.mark.parametrize("pack", list(PACKS))
@pytest.mark.parametrize("soc0", SOC0)
def test_paper_model_is_consistent_and_never_pessimistic_where_it_matters(
    cases, pack, soc0
) -> None:
    c, res = cases[(pack, soc0, "paper")]
    assert c.within_3_sigma >= 0.99
    assert c.rmse <= 0.05
    if res.mission_complete_time_s is not None:
        # Where the flight completed, a SoC below the truth could give a false NO-GO: the
        # estimate at landing is never more than 2 % below it.
        assert c.final_error > -0.02


def test_the_known_divergence_is_gone(cases) -> None:
    # Issue 9's repro (`sim validation --soc0 0.8 --seed 3`, replay with paper-hexarotor):
    # the EKF ended 0.1 above the truth (0.308 against 0.192, measured before this change).
    c, _ = cases[("fresh", 0.8, "paper")]
    assert abs(c.final_error) < 0.03  # measured +0.012
