from pathlib import Path

import numpy as np
import pytest

from app.core.record import COLUMNS, FlightRecord
from app.logs import LogError, read_record_csv, write_record_csv


def _record(n: int = 6) -> FlightRecord:
    data = {c: np.linspace(0.0, 1.0, n) + i for i, c in enumerate(COLUMNS)}
    data["time_s"] = np.arange(n) * 0.1
    data["voltage_v"][2] = np.nan
    data["true_soc"] = np.linspace(1.0, 0.9, n)
    valid = {c: np.isfinite(v) for c, v in data.items()}
    valid["current_a"] = np.array([True, False] * (n // 2))
    return FlightRecord(data, valid, source="unit", warnings=("w1",), metadata={"k": 3})


def test_round_trip_keeps_values_masks_and_extra_columns(tmp_path: Path) -> None:
    rec = _record()
    path = tmp_path / "r.csv"
    write_record_csv(rec, path)
    header = path.read_text().splitlines()[0].split(",")
    assert header[: len(COLUMNS)] == list(COLUMNS)
    assert header[len(COLUMNS)] == "true_soc"
    assert header[len(COLUMNS) + 1] == "valid_time_s"
    back = read_record_csv(path)
    assert len(back) == 6
    np.testing.assert_allclose(back["true_soc"], rec["true_soc"], rtol=1e-11)
    np.testing.assert_allclose(back["lat_deg"], rec["lat_deg"], rtol=1e-11)
    assert np.isnan(back["voltage_v"][2])
    assert back.valid["current_a"].tolist() == [True, False] * 3
    assert back.source == str(path) and back.warnings == ()


def test_metadata_comments_round_trip(tmp_path: Path) -> None:
    path = tmp_path / "r.csv"
    write_record_csv(_record(), path, with_metadata=True)
    back = read_record_csv(path)
    assert back.source == "unit"
    assert back.warnings == ("w1",)
    assert back.metadata == {"k": 3}


def _write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "bad.csv"
    p.write_text(text)
    return p


HEADER = ",".join(COLUMNS)
ROW = ",".join(["0"] * len(COLUMNS))


def test_non_number_names_line_and_column(tmp_path: Path) -> None:
    bad = ROW.split(",")
    bad[3] = "abc"
    p = _write(tmp_path, f"{HEADER}\n{ROW}\n" + ",".join(["0.1", *bad[1:]]) + "\n")
    with pytest.raises(LogError, match=r"line 3, column 4 \(voltage_v\): 'abc'"):
        read_record_csv(p)


def test_ragged_row_and_missing_column(tmp_path: Path) -> None:
    with pytest.raises(LogError, match="line 2: 3 fields"):
        read_record_csv(_write(tmp_path, f"{HEADER}\n0,1,2\n"))
    short = ",".join(c for c in COLUMNS if c != "thrust")
    with pytest.raises(LogError, match=r"lacks standard column.*thrust"):
        read_record_csv(_write(tmp_path, f"{short}\n"))


def test_time_must_increase_and_mask_must_be_binary(tmp_path: Path) -> None:
    with pytest.raises(LogError, match="line 3, column 1 \\(time_s\\): time does not increase"):
        read_record_csv(_write(tmp_path, f"{HEADER}\n{ROW}\n{ROW}\n"))
    row2 = "0.1" + ROW[1:]
    text = f"{HEADER},valid_thrust\n{ROW},1\n{row2},2\n"
    with pytest.raises(LogError, match="mask must be 0 or 1"):
        read_record_csv(_write(tmp_path, text))


def test_missing_mask_defaults_to_finite_and_empty_is_nan(tmp_path: Path) -> None:
    cells = ROW.split(",")
    cells[3] = ""
    p = _write(tmp_path, f"{HEADER}\n" + ",".join(cells) + "\n" + "0.1" + ROW[1:] + "\n")
    rec = read_record_csv(p)
    assert np.isnan(rec["voltage_v"][0])
    assert rec.valid["voltage_v"].tolist() == [False, True]


def test_missing_file_is_a_log_error(tmp_path: Path) -> None:
    with pytest.raises(LogError, match="cannot read"):
        read_record_csv(tmp_path / "nope.csv")


def test_array_reader_and_line_reader_agree(tmp_path: Path) -> None:
    """The streamed np.loadtxt path gives the line-by-line reader's record."""
    rec = _record(50)
    path = tmp_path / "r.csv"
    write_record_csv(rec, path, with_metadata=True)
    fast, slow = read_record_csv(path), read_record_csv(path, fast=False)
    assert fast.source == slow.source and fast.metadata == slow.metadata
    assert list(fast.data) == list(slow.data) and list(fast.valid) == list(slow.valid)
    for k in slow.data:
        np.testing.assert_array_equal(fast.data[k], slow.data[k])
        np.testing.assert_array_equal(fast.valid[k], slow.valid[k])
