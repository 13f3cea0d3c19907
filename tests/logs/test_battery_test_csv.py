"""Reader for cycler CSV files (ORNL format)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from app.logs.battery_test_csv import BatteryTestCsvError, read_battery_test_csv

DATA = Path(__file__).resolve().parents[1] / "data" / "battery"
HEADER = (
    "Exclude,Time(s),Cycle,Loop,Loop,Loop,Step,StepTime(s),Current(A),Voltage(V),Power(W),"
    "Capacity(Ah),Energy(Wh),Mode,Data,\n"
)


def _row(t: float, i: float, v: float, mode: str, exclude: str = "No") -> str:
    return f"{exclude},{t},1,1,1,1,4,{t},{i},{v},0,0,0,{mode}, ,\n"


def test_reads_the_real_hppc_file_with_discharge_positive() -> None:
    test = read_battery_test_csv(DATA / "ornl-cell-hppc-25c.csv")
    assert test.n_samples == 13248
    assert test.time_s[0] == 1.0 and test.time_s[-1] == pytest.approx(58968.2)
    dchg = test.mode == "DCHG"
    chrg = test.mode == "CHRG"
    assert set(np.unique(test.mode)) == {"CHRG", "DCHG", "REST"}
    assert dchg.sum() == 10932 and chrg.sum() == 1257
    # The file logs discharge as negative; inside the project it is positive.
    np.testing.assert_allclose(sorted(set(np.round(test.current_a[dchg], 2))), [10.0, 30.0])
    assert test.current_a[chrg].max() == pytest.approx(-0.5)
    assert test.current_a[chrg].min() == pytest.approx(-22.5)
    assert test.voltage_v.min() == pytest.approx(3.0) and test.voltage_v.max() == pytest.approx(
        4.203
    )
    assert test.step[0] == 4


def test_reads_the_1c_discharge_file() -> None:
    test = read_battery_test_csv(DATA / "ornl-cell-discharge-1c.csv")
    assert test.n_samples == 2287
    assert test.current_a[test.mode == "DCHG"].min() == pytest.approx(30.6)


def test_a_file_with_discharge_already_positive_is_not_flipped(tmp_path) -> None:
    p = tmp_path / "pos.csv"
    p.write_text(
        HEADER + _row(0, 0, 4.1, "REST") + _row(1, 5, 4.0, "DCHG") + _row(2, -2, 4.1, "CHRG")
    )
    test = read_battery_test_csv(p)
    np.testing.assert_allclose(test.current_a, [0, 5, -2])


def test_excluded_rows_are_dropped(tmp_path) -> None:
    p = tmp_path / "x.csv"
    p.write_text(
        HEADER
        + _row(0, 0, 4.1, "REST")
        + _row(1, -5, 4.0, "DCHG", "Yes")
        + _row(2, -5, 4.0, "DCHG")
    )
    assert read_battery_test_csv(p).n_samples == 2


@pytest.mark.parametrize(
    ("body", "message"),
    [
        ("", "empty"),
        ("Time(s),Voltage(V)\n1,2\n", "line 1: missing column.*Current"),
        (HEADER + _row(0, 0, 4.1, "REST") + _row(1, "abc", 4.0, "DCHG"), "line 3: non-numeric"),
        (HEADER + _row(0, 0, 4.1, "REST") + _row(1, -1, 4.0, "IDLE"), "line 3: Mode 'IDLE'"),
        (
            HEADER + _row(5, 0, 4.1, "REST") + _row(1, -1, 4.0, "DCHG"),
            "line 3: time goes backwards",
        ),
        (
            HEADER + _row(0, -5, 4.1, "DCHG") + _row(1, -5, 4.0, "DCHG") + _row(2, 5, 4.0, "DCHG"),
            "line 4: current 5.0 A contradicts Mode DCHG",
        ),
        (HEADER + _row(0, 0, 4.1, "REST"), "fewer than 2 data rows"),
    ],
)
def test_bad_files_say_what_and_where(tmp_path, body, message) -> None:
    p = tmp_path / "bad.csv"
    p.write_text(body)
    with pytest.raises(BatteryTestCsvError, match=message) as info:
        read_battery_test_csv(p)
    assert str(p) in str(info.value)


def test_missing_and_binary_files(tmp_path) -> None:
    with pytest.raises(BatteryTestCsvError, match="cannot read"):
        read_battery_test_csv(tmp_path / "nope.csv")
    b = tmp_path / "b.csv"
    b.write_bytes(b"\xff\xfe\x00\x81\x82")
    with pytest.raises(BatteryTestCsvError, match="not a text CSV"):
        read_battery_test_csv(b)
