"""Format detection, binary DataFlash, and damaged logs: a clear LogError or warnings."""

import struct
from pathlib import Path

import numpy as np
import pytest

from app.core.record import wind_summary
from app.logs import LogError, detect_format, load_flight_log

DATA = Path(__file__).resolve().parents[1] / "data" / "logs"


def _fmt(type_id: int, name: str, fmt: str, cols: str) -> bytes:
    length = 3 + struct.calcsize("<" + fmt.replace("Q", "Q").replace("f", "f"))
    body = struct.pack("<BB4s16s64s", type_id, length, name.encode(), fmt.encode(), cols.encode())
    return b"\xa3\x95\x80" + body


def _msg(type_id: int, fmt: str, *values: float) -> bytes:
    return b"\xa3\x95" + bytes([type_id]) + struct.pack("<" + fmt, *values)


def write_bin(path: Path, n: int = 300, truncate: int = 0, wind: bool = False) -> None:
    """A modern-style .bin: BAT, XKF1, CTUN (ThO), EV, at 10-20 Hz for n/10 s; with
    ``wind``, XKF2 at 5 Hz: core 0 (-0.5, -1.7) m/s, core 1 a different (9, 9)."""
    out = bytearray()
    out += _fmt(129, "BAT", "QBff", "TimeUS,Inst,Volt,Curr")
    out += _fmt(130, "XKF1", "QBfff", "TimeUS,C,VN,VE,VD")
    out += _fmt(131, "CTUN", "Qf", "TimeUS,ThO")
    out += _fmt(132, "EV", "QB", "TimeUS,Id")
    if wind:
        out += _fmt(133, "XKF2", "QBff", "TimeUS,C,VWN,VWE")
    out += _msg(132, "QB", 1_000_000, 10)  # armed
    out += _msg(132, "QB", 2_000_000, 16)  # take-off
    for k in range(n):
        t = 1_000_000 + k * 100_000
        out += _msg(130, "QBfff", t, 0, 3.0, 4.0, -0.5)
        if wind and k % 2 == 0:
            out += _msg(133, "QBff", t + 40, 0, -0.5, -1.7)
            out += _msg(133, "QBff", t + 50, 1, 9.0, 9.0)
        out += _msg(131, "Qf", t + 10, 0.45)
        if k % 2 == 0:
            out += _msg(129, "QBff", t + 20, 0, 16.0 - k * 0.001, 20.0)
            out += _msg(129, "QBff", t + 30, 1, 5.0, 0.5)  # a second, idle battery
    out += _msg(132, "QB", 1_000_000 + (n - 5) * 100_000, 18)  # land complete
    data = bytes(out)
    path.write_bytes(data[: len(data) - truncate] if truncate else data)


def test_binary_dataflash(tmp_path: Path) -> None:
    p = tmp_path / "flight.bin"
    write_bin(p)
    assert detect_format(p) == "dataflash-bin"
    rec = load_flight_log(p)
    assert rec.metadata["battery_instance"] == 0
    assert any("2 BAT instances; using instance 0" in w for w in rec.warnings)
    np.testing.assert_allclose(np.nanmax(rec["v_h_mps"]), 5.0, atol=1e-6)
    np.testing.assert_allclose(np.nanmin(rec["v_v_mps"]), -0.5, atol=1e-6)
    np.testing.assert_allclose(np.nanmax(rec["current_a"]), 20.0, atol=1e-6)
    np.testing.assert_allclose(np.nanmax(rec["thrust"]), 0.45, atol=1e-6)
    assert rec.duration_s == pytest.approx(29.9, abs=0.05)
    air = rec["time_s"][rec["in_air"] == 1]
    assert air[0] == pytest.approx(1.0, abs=0.06) and air[-1] == pytest.approx(29.4, abs=0.06)
    assert np.nanmax(rec["power_w"]) == pytest.approx(320.0, abs=0.1)


def test_binary_dataflash_keeps_velocity_components_and_the_ekf_wind(tmp_path: Path) -> None:
    p = tmp_path / "windy.bin"
    write_bin(p, wind=True)
    rec = load_flight_log(p)
    air = rec["in_air"] == 1
    np.testing.assert_allclose(rec["v_n_mps"][air], 3.0, atol=1e-6)
    np.testing.assert_allclose(rec["v_e_mps"][air], 4.0, atol=1e-6)
    np.testing.assert_allclose(rec["wind_n_mps"][air], -0.5, atol=1e-6)  # core 0 only
    np.testing.assert_allclose(rec["wind_e_mps"][air], -1.7, atol=1e-6)
    assert rec.metadata["origins"]["wind_e_mps"] == "XKF2.VWE"
    w = wind_summary(rec)
    assert w is not None and w.mean_speed_mps == pytest.approx(np.hypot(0.5, 1.7), abs=1e-6)
    assert w.from_deg == pytest.approx(np.degrees(np.arctan2(1.7, 0.5)), abs=1e-6)  # 73.6
    # without XKF2 the wind columns are absent, not NaN-filled
    write_bin(tmp_path / "calm.bin")
    calm = load_flight_log(tmp_path / "calm.bin")
    assert "wind_n_mps" not in calm.data and "v_n_mps" in calm.data


def test_truncated_binary_dataflash_still_loads(tmp_path: Path) -> None:
    p = tmp_path / "cut.bin"
    write_bin(p, truncate=7)
    rec = load_flight_log(p)
    assert rec.duration_s > 29.0


def test_no_current_is_an_error_that_says_so(tmp_path: Path) -> None:
    p = tmp_path / "nocur.bin"
    out = _fmt(130, "XKF1", "QBfff", "TimeUS,C,VN,VE,VD")
    for k in range(50):
        out += _msg(130, "QBfff", 1_000_000 + k * 100_000, 0, 1.0, 0.0, 0.0)
    p.write_bytes(out)
    with pytest.raises(LogError, match="no battery current"):
        load_flight_log(p)


@pytest.mark.parametrize(
    ("content", "match"),
    [
        (b"", "empty file"),
        (b"\x00\x01\x02 garbage" * 10, "unrecognised flight log"),
        (b"ULog\x01\x12\x35\x01" + b"\x00" * 20, "nothing to import|ULog"),
        (b"FMT, 128, 89, FMT, BBnNZ, Type,Length,Name,Format\n", "no|nothing"),
    ],
)
def test_bad_files_give_log_errors(tmp_path: Path, content: bytes, match: str) -> None:
    p = tmp_path / "bad.log"
    p.write_bytes(content)
    with pytest.raises(LogError, match=match):
        load_flight_log(p)


def test_missing_file() -> None:
    with pytest.raises(LogError, match="no such file"):
        load_flight_log("/nonexistent/flight.ulg")


def test_truncated_ulog_gives_error_or_partial_record(tmp_path: Path) -> None:
    raw = (DATA / "px4-real-esc_status_log.ulg").read_bytes()
    p = tmp_path / "half.ulg"
    p.write_bytes(raw[: len(raw) // 2])
    rec = load_flight_log(p)
    assert 10.0 < rec.duration_s < 39.0
    p.write_bytes(raw[:3000])
    with pytest.raises(LogError):
        load_flight_log(p)


def test_truncated_text_dataflash_loads_the_first_part(tmp_path: Path) -> None:
    raw = (DATA / "ardupilot-copter-mechanical_fail.log").read_bytes()
    p = tmp_path / "cut.log"
    p.write_bytes(raw[: len(raw) // 3 + 17])  # cut mid-line
    rec = load_flight_log(p)
    assert 20.0 < rec.duration_s < 100.0
    assert np.nanmax(rec["voltage_v"]) == pytest.approx(16.95, abs=0.05)


def test_renamed_files_are_detected_by_content(tmp_path: Path) -> None:
    p = tmp_path / "flight.dat"
    p.write_bytes((DATA / "ardupilot-octo-power-module.log").read_bytes())
    assert detect_format(p) == "dataflash-text"
    p2 = tmp_path / "other.bin"
    p2.write_bytes((DATA / "px4-real-esc_status_log.ulg").read_bytes())
    assert detect_format(p2) == "ulog"
