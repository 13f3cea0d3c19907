"""Battery tests as cyclers export them (issue 9): the ORNL 10 degC HPPC and 2C discharges.

``ornl-cell-hppc-10c.csv`` has no header row and runs a preconditioning discharge to the
cut-off, a charge and a 1 h rest before the pulses; ``ornl-cell-discharge-2c.csv`` repeats
discharge, rest, charge, rest, and starts in the middle of its first discharge.

Measured (this commit): 10 degC fit RMSE 9.7 mV (max 45.0 mV) over 12,791 samples from the
full-charge rest at t = 20,462 s; the 2C discharges 2-5 validated with the 25 degC model at
16.4, 16.2, 17.1 and 18.8 mV RMSE, with the 10 degC model at 112.6, 107.2, 103.8 and
100.1 mV (the 2C file is not a 10 degC test: the cold cell's higher resistance and lower
OCV are the wrong model for it). Bounds below carry about 30 % headroom over these.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from app.cli import main
from app.core.battery.identify import (
    identify_battery,
    pulse_test_window,
    validate_discharges,
)
from app.logs.battery_test_csv import BatteryTestCsvError, read_battery_test_csv
from tests.core.battery.conftest import DATA, HPPC_CSV

HPPC_10C = DATA / "ornl-cell-hppc-10c.csv"
DISCHARGE_2C = DATA / "ornl-cell-discharge-2c.csv"


@pytest.fixture(scope="module")
def cold():
    test = read_battery_test_csv(HPPC_10C)
    return test, identify_battery(test.time_s, test.current_a, test.voltage_v)


@pytest.fixture(scope="module")
def warm():
    test = read_battery_test_csv(HPPC_CSV)
    return identify_battery(test.time_s, test.current_a, test.voltage_v).battery


def test_a_file_without_its_header_row_reads_as_the_same_file_with_it(tmp_path: Path) -> None:
    lines = HPPC_CSV.read_text().splitlines(keepends=True)
    headless = tmp_path / "no-header.csv"
    headless.write_text("".join(lines[1:]))
    a, b = read_battery_test_csv(HPPC_CSV), read_battery_test_csv(headless)
    assert a.n_samples == b.n_samples == len(lines) - 1
    for name in ("time_s", "current_a", "voltage_v", "step"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    assert list(a.mode) == list(b.mode)
    # The shared 10 degC export: 13,360 rows, the first a 3.096 V rest at t = 1 s.
    c = read_battery_test_csv(HPPC_10C)
    assert c.n_samples == 13360
    assert (c.time_s[0], c.voltage_v[0], c.mode[0]) == (1.0, 3.096, "REST")
    assert np.all(c.current_a[c.mode == "DCHG"] > 0)  # the file's -10 A is a discharge


@pytest.mark.parametrize(
    "first_line",
    [
        "1.0,0.00,3.096,REST\n",  # four fields: not the cycler's layout
        "No,1.0,1,1,1,1,1,1.0,0.00,3.096,0.0,0.00,0.00,IDLE, ,\n",  # unknown mode
    ],
)
def test_a_headerless_file_of_another_layout_is_refused(tmp_path: Path, first_line: str) -> None:
    p = tmp_path / "other.csv"
    p.write_text(first_line + "No,2.0,1,1,1,1,1,2.0,0.00,3.096,0.0,0.00,0.00,REST, ,\n")
    with pytest.raises(BatteryTestCsvError, match="line 1: no header row"):
        read_battery_test_csv(p)
    p.write_text("Zeit,Strom,Spannung\n1,2,3\n")  # a header, but not one this reader knows
    with pytest.raises(BatteryTestCsvError, match="line 1: missing column"):
        read_battery_test_csv(p)


def test_the_pulses_start_after_the_rest_at_full_charge_not_after_preconditioning(cold) -> None:
    test, ident = cold
    w = pulse_test_window(test.time_s, test.current_a, test.voltage_v)
    # The file: rest 3.10 V, a 50 s discharge to 3.0 V, a 1 h rest (relaxed 3.070 V, empty),
    # a 3.6 h charge to 4.2 V, the 1 h rest at full (relaxed 4.176 V), then the pulses.
    assert test.time_s[w.start_index] == pytest.approx(20462.3, abs=1.0)
    assert test.voltage_v[w.start_index] == pytest.approx(4.176, abs=0.002)
    assert np.any(np.isclose(test.voltage_v[: w.start_index], 3.070, atol=0.002))
    assert w.stop_index == test.n_samples  # the test ends at the cut-off, no recharge
    assert w.n_rests == 10
    assert ident.start_index == w.start_index
    assert ident.rest_soc[0] == 1.0 and ident.rest_ocv_v[0] == pytest.approx(4.176, abs=0.002)
    assert np.all(np.diff(ident.rest_ocv_v) < 0)  # SoC falls from rest to rest


def test_the_10c_hppc_fits(cold) -> None:
    _, ident = cold
    b = ident.battery
    s = b.fit_stats
    assert s["rmse_v"] < 0.013  # measured 9.7 mV
    assert s["max_abs_error_v"] < 0.060  # measured 45.0 mV
    assert s["n_samples"] == 12791
    # Capacity: the charge removed from full to the 3.0 V cut-off, 30.27 Ah measured; the
    # data README gives about 32 Ah nominal, and at 10 degC a cell delivers a little less.
    assert 28.0 < b.capacity_ah < 32.5
    assert s["dropped_before_s"] == pytest.approx(20461.3, abs=1.0)
    assert s["ocv_monotone"]


def test_each_2c_discharge_from_full_charge_is_validated_and_reported(cold, warm) -> None:
    other = read_battery_test_csv(DISCHARGE_2C)
    for battery, bound in ((warm, 0.025), (cold[1].battery, 0.15)):
        checks = validate_discharges(battery, other.time_s, other.current_a, other.voltage_v)
        assert [c.number for c in checks] == [1, 2, 3, 4, 5]
        assert checks[0].validation is None
        assert "starts in the middle of this discharge" in (checks[0].skipped_reason or "")
        for c in checks[1:]:
            v = c.validation
            assert v is not None and c.skipped_reason is None
            # Each window starts at the relaxed end of a rest at full charge (4.191 V) ...
            assert v.voltage_v[0] == pytest.approx(4.191, abs=0.002)
            assert v.soc0 == pytest.approx(1.0, abs=0.02)
            assert 1750 < c.duration_s < 1775  # 2C: 30.6 Ah at 61.2 A is 1800 s
            # ... and ends after the 30 min recovery, before the recharge.
            assert v.time_s[-1] - v.time_s[0] == pytest.approx(1763 + 1799, abs=15)
            assert np.all(v.time_s >= c.start_time_s)
            assert v.rmse_v < bound
    warm_rmse = [c.validation.rmse_v for c in validate_discharges(
        warm, other.time_s, other.current_a, other.voltage_v) if c.validation]  # fmt: skip
    assert max(warm_rmse) < 0.025  # measured 16.2-18.8 mV


def test_clear_refusals(tmp_path: Path) -> None:
    other = read_battery_test_csv(DISCHARGE_2C)
    # The 2C file is no pulse test: after a full-charge rest comes one discharge, one rest
    # and a recharge.
    with pytest.raises(ValueError, match=r"none at full charge .* is followed by 2 more rests"):
        identify_battery(other.time_s, other.current_a, other.voltage_v)
    t = np.arange(0.0, 4000.0)
    with pytest.raises(ValueError, match="found no rest"):
        identify_battery(t, np.full(t.size, 10.0), np.linspace(4.1, 3.5, t.size))
    # A validation file whose only discharge starts half empty, after a rest at 3.7 V that
    # is below a later full-charge rest, and one with no discharge at all.
    i = np.concatenate([np.zeros(700), np.full(600, 10.0), np.zeros(700), np.full(600, -10.0),
                        np.zeros(700)])  # fmt: skip
    v = np.concatenate([np.full(700, 3.7), np.linspace(3.65, 3.5, 600), np.full(700, 3.55),
                        np.linspace(3.6, 4.2, 600), np.full(700, 4.19)])  # fmt: skip
    t = np.arange(float(i.size))
    with pytest.raises(ValueError, match=r"discharge 1: it starts from a rest at 3\.700 V"):
        validate_discharges(_any_battery(), t, i, v)
    with pytest.raises(ValueError, match="no discharge"):
        validate_discharges(_any_battery(), t, -np.abs(i), v)


def _any_battery():
    from tests.core.battery.conftest import paper_battery

    return paper_battery()


def test_fit_battery_cli_on_the_two_files(tmp_path: Path, capsys) -> None:
    args = ["fit-battery", str(HPPC_10C), "--validate", str(DISCHARGE_2C)]
    assert main(args) == 0
    text = capsys.readouterr().out
    assert "from the rest at full charge at t = 20462 s" in text
    assert "before it (preconditioning)" in text
    assert "discharge 1 at t = 1 s" in text and "skipped, no rest before it" in text
    assert sum(line.strip().startswith("discharge ") and "RMSE" in line
               for line in text.splitlines()) == 4  # fmt: skip
    assert main([*args, "--json", "--series", "3"]) == 0
    profile = json.loads(capsys.readouterr().out)
    val = profile["fit_stats"]["validation"]
    assert [d["discharge"] for d in val["discharges"]] == [1, 2, 3, 4, 5]
    assert "skipped" in val["discharges"][0]
    cell_rmse = [d["rmse_v"] for d in val["discharges"][1:]]
    # A 3S pack of identical cells: three times each cell's voltage error.
    assert val["worst_rmse_v"] == pytest.approx(max(cell_rmse))
    assert 3 * 0.09 < min(cell_rmse) and max(cell_rmse) < 3 * 0.15
    assert main(["fit-battery", str(DISCHARGE_2C)]) == 2
    assert "none at full charge" in capsys.readouterr().err
