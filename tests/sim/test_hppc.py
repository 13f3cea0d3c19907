"""The simulated pulse-discharge test of the truth pack, its CSV and its identification.

Bounds are measured (``bench/bench_margin_truth.py``, HPPC seed 0, validation seed 2) with
headroom: Q_B +0.00 %, R_i 39.4 mOhm, R_i + R_d 49.7 mOhm; EKF SoC RMSE on the validation
flight with Algorithm 1 as printed 0.0752 with the paper's battery, 0.0105 with the
identified one; with the default robust filter 0.0074 and 0.0056.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from app.cli import main
from app.core.battery.ekf import EkfNoise
from app.core.battery.identify import find_rests, identify_battery
from app.core.replay import ReplaySettings, replay_flight
from app.logs.battery_test_csv import read_battery_test_csv
from app.profiles import load_vehicle
from app.sim.battery import LIPO_OCV_CELL_V
from app.sim.hppc import HppcSettings, HppcTest, simulate_hppc, write_hppc_csv
from app.sim.simulator import SimConfig, Simulator
from app.sim.training import validation_mission
from app.sim.vehicle import TruthBatteryParams, truth_vehicle
from app.sim.wind import WindSettings

TRUTH = TruthBatteryParams()


@pytest.fixture(scope="module")
def test_run() -> HppcTest:
    return simulate_hppc(TRUTH, rng=np.random.default_rng(0))


def test_schedule_rests_and_cutoff(test_run: HppcTest) -> None:
    h = test_run
    rests = find_rests(h.time_s, h.current_a)
    # First rest, ten after the 10 % steps and the last one.
    assert rests.count == 11
    assert np.all(rests.duration_s >= 890.0)
    assert np.all(np.diff(h.time_s) > 0)
    during = h.true_current_a > 0
    assert np.all(np.diff(h.time_s)[during[1:]] == 1.0)  # 1 s while current flows
    assert np.allclose(h.true_current_a[during], TRUTH.capacity_ah)  # 1C, held exactly
    # Discharged to the truth's empty point, above the 9.0 V cut-off at 1C.
    assert h.end_reason == "empty"
    assert h.true_soc[np.flatnonzero(during)[-1]] <= 1e-9
    assert abs(h.charge_removed_ah - TRUTH.capacity_ah) < 2e-3
    assert h.cutoff_v == pytest.approx(9.0)
    assert np.min(h.true_voltage_v) > h.cutoff_v
    assert set(np.unique(h.mode)) == {"DCHG", "REST"}


def test_flight_current_ends_at_voltage_cutoff() -> None:
    h = simulate_hppc(TRUTH, HppcSettings(step_current_a=20.0))
    assert h.end_reason == "voltage_cutoff"
    assert h.true_voltage_v[np.flatnonzero(h.true_current_a > 0)[-1]] <= 9.0
    assert 0.0 < h.true_soc[-1] < 0.05


def test_pulses_charge_and_discharge() -> None:
    h = simulate_hppc(TRUTH, HppcSettings(pulses=True))
    assert set(np.unique(h.mode)) == {"CHRG", "DCHG", "REST"}
    assert np.allclose(h.true_current_a[h.mode == "CHRG"], -15.0)
    assert np.max(h.true_current_a) == pytest.approx(20.0)


def test_csv_round_trip_and_identification(test_run: HppcTest, tmp_path: Path) -> None:
    path = write_hppc_csv(tmp_path / "hppc.csv", test_run)
    assert not list(tmp_path.glob(".*.tmp"))
    t = read_battery_test_csv(path)
    assert t.n_samples == test_run.n_samples
    np.testing.assert_allclose(t.time_s, test_run.time_s, atol=0.05)
    np.testing.assert_allclose(t.current_a, test_run.current_a, atol=1e-4)
    np.testing.assert_allclose(t.voltage_v, test_run.voltage_v, atol=1e-4)
    assert list(t.mode) == list(test_run.mode)
    ident = identify_battery(t.time_s, t.current_a, t.voltage_v)
    b = ident.battery
    # Capacity: the test ends at the truth's empty point (end_reason "empty"), so the net
    # charge removed is the truth's capacity; 0.5 % covers the integrated cycler current
    # noise (2 mA + 0.05 % per sample, zero mean). Measured +0.00 %.
    assert abs(b.capacity_ah / TRUTH.capacity_ah - 1.0) < 0.005
    # R_i lies between the truth's instantaneous R0 (33 mOhm) and R0 + the fast RC's R1
    # (40.5 mOhm): the 1-RC model's R_i absorbs the 12 s pair. Measured 39.4 mOhm.
    r0 = TRUTH.cells_series * TRUTH.r0_ohm
    r1 = TRUTH.cells_series * TRUTH.r1_ohm
    assert r0 <= b.ecm.r_i_ohm <= r0 + r1 + 1.5e-3
    r_total = TRUTH.cells_series * (TRUTH.r0_ohm + TRUTH.r1_ohm + TRUTH.r2_ohm)
    # Steady state: R_i + R_d is the truth's R0 + R1 + R2 (the resistances a 1 C step sees
    # once both RC pairs settle); 8 % because the 1-RC time constant cannot settle both the
    # 12 s and the 220 s pair at once (and R rises near empty). Measured +3.6 %.
    assert abs(b.ecm.r_i_ohm + b.ecm.r_d_ohm - r_total) < 0.08 * r_total
    assert b.fit_stats["n_rest_points"] == 11
    # A 1-RC model of a 2-RC pack: its voltage error is the 220 s pair it cannot follow,
    # about R2 I (1 - e^(-t/220)) ~ 7.5 mOhm * 4 A = 30 mV at most in a 1 C step; the bound is
    # that worst case plus the cycler's 0.5 mV noise. It holds above 10 %, where rests bracket
    # the OCV (measured 12.6 mV). Below, no rest measures the OCV inside the last step: its
    # interpolation lies under the truth's knee (220 mV at 5 %), and the resistance table's
    # rise toward empty adds to that; over the whole test 42.4 mV (25.7 mV without the table).
    above = ident.soc >= 0.1
    err = ident.model_voltage_v[above] - ident.voltage_v[above]
    assert float(np.sqrt(np.mean(err**2))) < 0.035
    assert 0.035 < b.fit_stats["rmse_v"] < 0.06
    # Rest points: the truth's OCV chart (3 cells) at SoC 1.0, 0.9, ..., 0: the relaxed end of
    # each 900 s rest, where the 220 s polarisation has decayed to e^(-900/220) = 1.7 % of
    # R2 I = 30 mV (0.5 mV), plus the cycler's 0.5 mV noise and 1 mV quantum: 5 mV bound.
    chart = TRUTH.cells_series * LIPO_OCV_CELL_V[::2]  # SoC 0, 0.1, ..., 1.0
    assert np.max(np.abs(np.sort(b.fit_stats["rest_ocv_v"]) - chart)) < 0.005


def test_fit_battery_cli_reads_it(test_run: HppcTest, tmp_path: Path, capsys) -> None:
    path = write_hppc_csv(tmp_path / "hppc.csv", test_run)
    # The simulated test is of the 3S pack: fitted as one "cell" its OCV (9.8-12.6 V) is
    # no lithium cell's, so it is refused unless the test's arrangement is given.
    assert main(["fit-battery", str(path), "--json"]) == 2
    assert "was the test of a pack?" in capsys.readouterr().err
    assert main(["fit-battery", str(path), "--json", "--test-series", "3"]) == 0
    profile = json.loads(capsys.readouterr().out)
    assert profile["cells_series"] == 3
    assert profile["capacity_ah"] == pytest.approx(4.0, rel=0.005)
    # Between the truth's R0 (33 mOhm) and R0 + R1 + 1.5 mOhm, as for the direct fit above.
    assert 0.033 <= profile["ecm"]["r_i_ohm"] <= 0.042


def test_identified_battery_tracks_true_soc_better(test_run: HppcTest) -> None:
    paper = load_vehicle("paper-hexarotor")
    ident = identify_battery(test_run.time_s, test_run.current_a, test_run.voltage_v)
    identified = dataclasses.replace(
        paper, battery=dataclasses.replace(ident.battery, cells_series=3)
    )
    rng = np.random.default_rng(2)
    sim = Simulator(
        validation_mission(),
        vehicle=truth_vehicle(paper.name),
        nav=paper.navigation,
        wind=WindSettings.paper(rng),
        rng=rng,
        config=SimConfig(),
    )
    rec = sim.run().record
    air = np.flatnonzero(rec["in_air"] == 1)
    true_soc = rec["true_soc"][air[0] : air[-1] + 1]

    def rmse(vehicle: object, noise: EkfNoise | None = None) -> tuple[float, float]:
        settings = ReplaySettings(ekf_noise=noise)
        r = replay_flight(rec, vehicle, settings=settings)  # type: ignore[arg-type]
        e = r.traces.soc_ekf - true_soc
        return float(np.sqrt(np.mean(e**2))), float(e[-1])

    # Algorithm 1 as printed (EkfNoise()): the paper's model is 0.07 off the truth, the
    # identified one tracks it; the identification is what fixes the paper's filter.
    rmse_paper, end_paper = rmse(paper, EkfNoise())
    rmse_ident, end_ident = rmse(identified, EkfNoise())
    assert rmse_paper > 0.06  # measured 0.0752
    assert rmse_ident < 0.03  # measured 0.0105
    assert rmse_ident < 0.4 * rmse_paper  # measured ratio 0.14
    assert end_paper > 0.05  # measured +0.063
    # The default filter (robust_noise, initial SoC before take-off): both within the
    # issue's 2 % RMSE aim, the identified model better still (measured 0.0074 and 0.0056).
    rmse_paper, end_paper = rmse(paper)
    rmse_ident, end_ident = rmse(identified)
    assert rmse_paper < 0.02 and rmse_ident < 0.02
    assert abs(end_paper) < 0.03 and abs(end_ident) < 0.03  # measured +0.022 / +0.016
