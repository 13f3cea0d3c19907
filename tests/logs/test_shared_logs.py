"""Every shared flight log imported with ranges checked by hand against the raw messages.

Raw numbers (read with pyulog / pymavlink directly, before resampling):

* px4-real-esc_status_log.ulg: battery_status 73 samples, 21.748-22.577 V, 26.64-73.90 A;
  vehicle_local_position max hypot(vx, vy) 5.886 m/s; first battery sample 4.38 s after
  the logger started, last local position at 43.94 s (so the record lasts 39.5 s; the
  README's 44 s counts the logger's first 4.4 s without data); landed=0 until 42.9 s.
* px4-sitl-sample_px4_events.ulg: battery_status current_a == -1 throughout, voltage
  15.748-16.200 V; vz -1.03..0.75 m/s; min z -2.16 m; 31.1 s.
* ardupilot-copter-mechanical_fail.log: CURR Volt 1383-1695 and Curr 0-6036 (centi-units,
  FMT 'h'); GPS Spd max 12.24 m/s (a single sample during the fall), VZ -3.28..11.25 m/s,
  RelAlt -4.5..107.29 m; GPS T (ms since boot) 66937-177076; EV 28/16 (in air) ... EV 11.
* ardupilot-octo-power-module.log: CURR Volt 1334-1511, Curr 2-2564; GPS Spd max 2.78 m/s,
  RelAlt 1.28-41.93 m; GPS time of week spans 155.4 s, with 12 CURR before the first GPS.
"""

from pathlib import Path

import numpy as np
import pytest
from pyulog import ULog

from app.core.record import wind_summary
from app.logs import LogError, load_flight_log
from app.logs.summary import format_summary, summarize

DATA = Path(__file__).resolve().parents[1] / "data" / "logs"


def _range(rec, name):
    v = rec[name]
    return float(np.nanmin(v)), float(np.nanmax(v))


def test_every_shared_log_is_covered() -> None:
    names = {p.name for p in DATA.iterdir() if p.suffix in (".ulg", ".log", ".bin")}
    assert names == {
        "px4-real-esc_status_log.ulg",
        "px4-sitl-sample_px4_events.ulg",
        "ardupilot-copter-mechanical_fail.log",
        "ardupilot-octo-power-module.log",
    }


def test_px4_real_flight_keeps_its_wind_estimate_and_velocity_components() -> None:
    rec = load_flight_log(DATA / "px4-real-esc_status_log.ulg")
    assert rec.metadata["origins"]["wind_n_mps"] == "wind_estimate.windspeed_north"
    # independently: pyulog's own samples of the topic, averaged over the airborne span
    raw = next(d for d in ULog(str(DATA / "px4-real-esc_status_log.ulg")).data_list
               if d.name == "wind_estimate")  # fmt: skip
    t_raw = raw.data["timestamp"] * 1e-6 - rec.metadata["log_time_offset_s"]
    air_t = rec["time_s"][rec["in_air"] == 1]
    in_air = (t_raw >= air_t[0]) & (t_raw <= air_t[-1])
    mean_n = float(np.mean(raw.data["windspeed_north"][in_air]))
    mean_e = float(np.mean(raw.data["windspeed_east"][in_air]))
    w = wind_summary(rec)
    assert w is not None
    assert w.mean_speed_mps == pytest.approx(np.hypot(mean_n, mean_e), abs=0.05)  # ~1.8 m/s
    assert w.from_deg == pytest.approx(np.degrees(np.arctan2(-mean_e, -mean_n)) % 360, abs=2.0)
    assert 60 < w.from_deg < 85  # air moving west-south-west: an east-north-east wind
    assert "wind:          1.8 m/s from 73 deg" in format_summary(summarize(rec))
    # the velocity's components agree with its magnitude (one source, one clock)
    speed = np.hypot(rec["v_n_mps"], rec["v_e_mps"])
    np.testing.assert_allclose(speed[np.isfinite(speed)], rec["v_h_mps"][np.isfinite(speed)],
                               atol=0.1)  # fmt: skip


def test_logs_without_a_wind_estimate_say_so() -> None:
    for name in ("ardupilot-copter-mechanical_fail.log", "ardupilot-octo-power-module.log"):
        rec = load_flight_log(DATA / name)
        assert "wind_n_mps" not in rec.data and wind_summary(rec) is None
        assert "wind:          not in the log" in format_summary(summarize(rec))


def test_px4_real_flight() -> None:
    rec = load_flight_log(DATA / "px4-real-esc_status_log.ulg")
    lo, hi = _range(rec, "voltage_v")
    assert 21.74 <= lo <= 21.80 and 22.50 <= hi <= 22.58
    lo, hi = _range(rec, "current_a")
    assert 26.6 <= lo <= 27.5 and 73.0 <= hi <= 73.91
    assert 5.80 <= _range(rec, "v_h_mps")[1] <= 5.89
    assert rec.duration_s == pytest.approx(39.5, abs=0.2)
    s = summarize(rec)
    assert s.airborne_s == pytest.approx(38.5, abs=0.5)
    assert np.count_nonzero(rec.valid["current_a"]) == 73
    assert rec.metadata["battery_instance"] == 0
    assert rec.metadata["origins"]["thrust"] == "actuator_controls_0.control[3]"
    assert 0.40 <= _range(rec, "thrust")[1] <= 0.45
    assert rec.metadata["sample_rates_hz"]["voltage_v"] == pytest.approx(1.83, abs=0.1)
    np.testing.assert_allclose(np.diff(rec["time_s"]), 0.1, atol=1e-9)
    assert rec.warnings == ()


def test_px4_sitl_without_current_is_refused_and_explained() -> None:
    path = DATA / "px4-sitl-sample_px4_events.ulg"
    with pytest.raises(LogError, match="no battery current"):
        load_flight_log(path)
    rec = load_flight_log(path, require_current=False)
    assert not np.any(np.isfinite(rec["current_a"]))
    assert any("no battery current" in w for w in rec.warnings)
    lo, hi = _range(rec, "voltage_v")
    assert 15.74 <= lo <= 15.80 and hi == pytest.approx(16.2, abs=0.01)
    lo, hi = _range(rec, "v_v_mps")
    assert -1.04 <= lo <= -0.95 and 0.70 <= hi <= 0.76
    assert _range(rec, "alt_m")[1] == pytest.approx(2.16, abs=0.05)
    assert rec.duration_s == pytest.approx(31.1, abs=0.2)
    assert 10.0 <= summarize(rec).airborne_s <= 12.0
    assert rec.metadata["origins"]["thrust"] == "|vehicle_thrust_setpoint.xyz[2]|"


def test_ardupilot_mechanical_fail_centi_units() -> None:
    rec = load_flight_log(DATA / "ardupilot-copter-mechanical_fail.log")
    lo, hi = _range(rec, "voltage_v")
    assert 13.83 <= lo <= 13.90 and 16.90 <= hi <= 16.95
    lo, hi = _range(rec, "current_a")
    assert lo == 0.0 and 59.5 <= hi <= 60.36
    # resampled onto 10 Hz: the single 12.24 m/s GPS sample is shaved by interpolation
    assert 11.0 <= _range(rec, "v_h_mps")[1] <= 12.24
    lo, hi = _range(rec, "v_v_mps")
    assert lo == pytest.approx(-3.28, abs=0.05) and 10.5 <= hi <= 11.25
    lo, hi = _range(rec, "alt_m")
    assert lo == pytest.approx(-4.5, abs=0.05) and hi == pytest.approx(107.28, abs=0.05)
    assert rec.duration_s == pytest.approx(110.1, abs=0.2)
    assert summarize(rec).airborne_s == pytest.approx(103.0, abs=1.0)
    assert rec["in_air"][0] == 0 and rec["armed"][0] == 1
    assert rec.metadata["firmware_version"] == "3.1"
    assert "centi" in rec.metadata["units_note"]["Volt"]
    assert rec.metadata["origins"]["thrust"] == "CTUN.ThrOut x 0.001"
    assert _range(rec, "thrust") == (0.0, 1.0)
    assert rec.metadata["sample_rates_hz"]["current_a"] == pytest.approx(1.0, abs=0.05)


def test_ardupilot_octo_power_module() -> None:
    rec = load_flight_log(DATA / "ardupilot-octo-power-module.log")
    lo, hi = _range(rec, "voltage_v")
    assert 13.34 <= lo <= 13.40 and 15.0 <= hi <= 15.11
    lo, hi = _range(rec, "current_a")
    assert 0.0 <= lo <= 0.05 and 25.0 <= hi <= 25.64
    assert 2.6 <= _range(rec, "v_h_mps")[1] <= 2.78
    lo, hi = _range(rec, "alt_m")
    assert lo == pytest.approx(1.28, abs=0.05) and 41.0 <= hi <= 41.93
    # 155.4 s of GPS time plus the pre-GPS stretch placed by message rate (~9 s)
    assert 160.0 <= rec.duration_s <= 168.0
    assert any("approximate" in w for w in rec.warnings)
    assert rec.metadata["origins"]["v_v_mps"] == "-CTUN.CRate / 100"
    assert np.count_nonzero(rec.valid["current_a"]) == 68
