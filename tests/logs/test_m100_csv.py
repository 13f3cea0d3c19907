"""The DJI Matrice 100 flight CSVs read as a user has them (shared data; see tests/m100.py).

Physical facts checked, each against the raw file rather than against the reader's own output:
hover power of a 3.6 kg quadcopter, an airborne interval that starts and ends on the ground
and holds the climb, the ground speed against the GNSS track, NED signs, the payload from
``parameters.csv``. Data: Rodrigues et al., doi:10.1184/R1/12683453; Scientific Data 8, 155
(2021); CC BY 4.0.
"""

from __future__ import annotations

import gzip
import shutil
from pathlib import Path

import numpy as np
import pytest

from app.cli import main
from app.logs import LogError, detect_format, load_flight_log, read_record_csv
from tests.m100 import m100_file

EARTH_RADIUS_M = 6_371_000.0


def _raw(path: Path) -> dict[str, np.ndarray]:
    with gzip.open(path, "rt") as fh:
        header = fh.readline().strip().split(",")
        arr = np.loadtxt(fh, delimiter=",")
    return {name: arr[:, k] for k, name in enumerate(header)}


def _gnss_track_m(raw: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    lat = np.radians(raw["position_y"])
    lon = np.radians(raw["position_x"])
    north = (lat - lat[0]) * EARTH_RADIUS_M
    east = (lon - lon[0]) * EARTH_RADIUS_M * np.cos(lat[0])
    return north, east


def test_detects_plain_and_gzipped_and_reads_them_alike(tmp_path: Path) -> None:
    gz = m100_file(10)
    plain = tmp_path / "10.csv"
    with gzip.open(gz, "rb") as src, open(plain, "wb") as dst:
        shutil.copyfileobj(src, dst)
    assert detect_format(gz) == "m100-csv"
    assert detect_format(plain) == "m100-csv"
    a, b = load_flight_log(gz), load_flight_log(plain)
    assert len(a) == len(b)
    np.testing.assert_array_equal(a["power_w"], b["power_w"])
    assert a.metadata["format"] == "dji-m100-csv"
    # no parameters.csv beside the copy: no payload unless given
    assert "payload_kg" not in b.metadata
    assert load_flight_log(plain, payload_kg=0.5).metadata["payload_kg"] == 0.5


def test_a_gzipped_file_of_another_kind_is_refused(tmp_path: Path) -> None:
    p = tmp_path / "x.csv.gz"
    p.write_bytes(gzip.compress(b"time_s,v_v_mps\n0,1\n"))
    with pytest.raises(LogError, match="not a DJI Matrice 100 flight CSV"):
        load_flight_log(p)


def test_parameters_beside_the_file_give_payload_and_programmed_speed() -> None:
    rec = load_flight_log(m100_file(91))  # parameters.csv: 10 m/s, 500 g, 75 m
    assert rec.metadata["payload_kg"] == pytest.approx(0.5)
    assert rec.metadata["programmed_speed_mps"] == pytest.approx(10.0)
    assert rec.metadata["programmed_altitude_m"] == pytest.approx(75.0)
    assert rec.metadata["route"] == "R1"
    given = load_flight_log(m100_file(91), payload_kg=0.25)
    assert given.metadata["payload_kg"] == 0.25
    assert any("replaces the log's 0.5 kg" in w for w in given.warnings)


def test_hover_power_of_the_m100_and_more_with_payload() -> None:
    # M100 with TB47 pack, about 3.6 kg: momentum theory with 4 x 13" rotors and a figure of
    # merit near 0.5 gives 400-550 W electrical in hover; 500 g more needs roughly 1.2x.
    hover = load_flight_log(m100_file(222))  # route H: a hover test recorded in the air
    air = hover["in_air"] == 1
    assert air.mean() > 0.9
    p_hover = float(np.nanmedian(hover["power_w"][air]))
    assert 400.0 < p_hover < 550.0
    empty, loaded = load_flight_log(m100_file(10)), load_flight_log(m100_file(93))  # both 6 m/s
    p0 = float(np.nanmedian(empty["power_w"][empty["in_air"] == 1]))
    p5 = float(np.nanmedian(loaded["power_w"][loaded["in_air"] == 1]))
    assert 1.08 < p5 / p0 < 1.35


def test_airborne_interval_is_the_flight_and_not_the_spin_up() -> None:
    path = m100_file(150)  # R1, 12 m/s, 100 m, 0 g
    rec = load_flight_log(path)
    raw = _raw(path)
    t, air = rec["time_s"], rec["in_air"] == 1
    edges = np.flatnonzero(np.diff(air.astype(int)))
    assert edges.size == 2  # one take-off, one landing
    t_off, t_land = t[edges[0] + 1], t[edges[1]]
    offset = rec.metadata["log_time_offset_s"]
    z = raw["position_z"]
    z_at = lambda s: float(np.interp(s + offset, raw["time"], z))  # noqa: E731
    # at take-off and landing the vehicle is within 2 m of the ground it left; the GNSS
    # altitude climbs 100 m between them and not before
    ground = z_at(t_off)
    assert abs(z_at(t_land) - ground) < 2.0
    assert z.max() - ground == pytest.approx(100.0, abs=5.0)
    assert abs(z_at(t_off - 3.0) - ground) < 0.3
    # the motors were at hover current on the ground before the lift-off: a current
    # threshold alone would have called that flight
    before = (raw["time"] < t_off + offset) & (raw["time"] > t_off + offset - 3.0)
    assert raw["battery_current"][before].max() > 15.0
    # after the touchdown the current drops to idle
    after = (raw["time"] > t_land + offset + 1.0) & (raw["time"] < t_land + offset + 3.0)
    assert raw["battery_current"][after].max() < 8.0


def test_ground_runs_are_never_airborne() -> None:
    for flight in (213, 216, 219):  # A1, A2, A3: motors on the ground, with propellers in A3
        rec = load_flight_log(m100_file(flight))
        assert not (rec["in_air"] == 1).any()
        assert any("ground run" in w for w in rec.warnings)


def test_ground_speed_follows_the_gnss_track_and_v_v_is_ned() -> None:
    path = m100_file(10)  # R1, 6 m/s cruise, 25 m
    rec = load_flight_log(path)
    raw = _raw(path)
    north, east = _gnss_track_m(raw)
    track_m = float(np.sum(np.hypot(np.diff(north), np.diff(east))))
    dt = float(rec.metadata["rate_hz"]) ** -1
    flown_m = float(np.nansum(rec["v_h_mps"]) * dt)
    assert flown_m == pytest.approx(track_m, rel=0.05)  # about 470 m
    # the raw horizontal pair is in the body frame: its own integral does not follow the track
    # in direction; rotated, the north component integrates to the track's northing
    assert float(np.nansum(rec["v_n_mps"]) * dt) == pytest.approx(north[-1], abs=5.0)
    assert float(np.nansum(rec["v_e_mps"]) * dt) == pytest.approx(east[-1], abs=5.0)
    cruise = rec["v_h_mps"][rec["v_h_mps"] > 3.0]
    assert float(np.median(cruise)) == pytest.approx(6.0, abs=0.4)  # the programmed speed
    # NED: climbing at the take-off is v_v < 0, about 3 m/s (the M100's climb rate)
    climb = rec["v_v_mps"][(rec["in_air"] == 1) & (rec["alt_m"] > 5) & (rec["alt_m"] < 20)
                           & (rec["v_h_mps"] < 1.0)]  # fmt: skip
    assert float(np.median(climb[climb < 0])) == pytest.approx(-3.0, abs=0.5)
    assert np.isfinite(rec["airspeed_mps"]).all()


def test_import_log_cli_reads_the_gzipped_csv(tmp_path: Path, capsys) -> None:
    out = tmp_path / "rec.csv"
    assert main(["import-log", str(m100_file(91)), "--out", str(out), "--payload-kg", "0.5"]) == 0
    text = capsys.readouterr().out
    assert "payload:       0.500 kg" in text
    assert "programmed:    10.0 m/s cruise" in text
    rec = read_record_csv(out)
    assert "airspeed_mps" in rec.data
    assert main(["import-log", str(m100_file(91)), "--payload-kg", "-1"]) == 2
    assert "payload -1 kg is outside" in capsys.readouterr().err
