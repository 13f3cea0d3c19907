"""A simulated pulse-discharge (HPPC-like) test of the simulator's truth pack.

The paper identifies its battery from constant-current discharges separated by 15-minute
relaxations (Section 4.1, Experiment 1, Fig. 11); the ORNL HPPC file in ``tests/data/battery``
adds short pulses before each discharge. :func:`simulate_hppc` runs the same test on a
:class:`app.sim.battery.TruthBattery`, so the pack a simulated vehicle flies with can be
identified the way a user would identify a real one (:func:`app.core.battery.identify.
identify_battery`, ``flightmargin fit-battery``):

1. Start fully charged and rest ``first_rest_s``.
2. For every ``soc_step`` of the *nominal* capacity: optionally (``pulses``) a discharge pulse of
   ``pulse_s`` at ``pulse_current_a``, ``pulse_rest_s`` of rest, a charge pulse of
   ``pulse_s`` at ``charge_pulse_fraction * pulse_current_a`` and ``pulse_rest_s`` again
   (the USABC HPPC profile); then a constant-current discharge at ``step_current_a`` that
   removes ``soc_step`` of the nominal charge, then a rest of ``rest_s``.
3. The discharge that reaches the cut-off ends there (the test's last step), followed by a
   last rest so that the end of the test is an OCV point too.

Cut-off. The test stops when the terminal voltage reaches ``cutoff_v`` (default 3.0 V per
cell) *or* when the truth pack's state of charge reaches 0. The truth model's OCV chart ends
at 0 % (3.27 V per cell) and is held there below, where a real LiPo falls off its knee to
the cut-off within a fraction of a percent of charge; at the currents of a pulse test the
voltage cut-off is only reached at 0 % that way. :attr:`HppcTest.end_reason` says which.

Current is controlled exactly: before each 1 s interval the power that draws
``I`` from the pack's present state is ``P = I (E - R_0 I)`` with ``E`` the pack's rest
voltage (OCV minus polarisation) and ``R_0`` its present ohmic resistance, the inverse of
the quadratic :meth:`TruthBattery.step` solves.

Sampling is a cycler's: 1 s while current flows and for the first ``fine_rest_s`` of a rest,
every ``rest_sample_s`` after that. Each sample is logged at the end of the interval it
summarises (the ``hold="next"`` convention of :mod:`app.core.battery.ecm`): its current is
the one that flowed before it and its voltage the terminal voltage at its instant.

Measurement: exact by default; with ``rng`` a laboratory cycler's accuracy
(:class:`CyclerAccuracy`); with ``sensor`` the vehicle's own power module
(:class:`app.sim.sensors.PowerSensor`: 1.2 % gain and 0.05 A offset). The power module's
offset reads about 0.05 A during rests, at the default rest threshold of
:func:`app.core.battery.identify.find_rests` (0.05 A), so identifying such a trace needs a
larger ``rest_current_a``.
"""

from __future__ import annotations

import csv
import math
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from app.sim.battery import TruthBattery
from app.sim.sensors import PowerSensor
from app.sim.vehicle import TruthBatteryParams

FloatArray = NDArray[np.float64]

END_REASONS = ("voltage_cutoff", "empty", "steps_done")


@dataclass(frozen=True)
class CyclerAccuracy:
    """Measurement errors of a laboratory battery cycler (white noise, quantised voltage).

    Attributes
    ----------
    current_noise_a, current_noise_frac : float
        Current noise: absolute, A, plus a fraction of the reading (1 sigma).
    voltage_noise_v, voltage_quantum_v : float
        Voltage noise (1 sigma) and resolution, V.
    """

    current_noise_a: float = 0.002
    current_noise_frac: float = 0.0005
    voltage_noise_v: float = 0.0005
    voltage_quantum_v: float = 0.001


@dataclass(frozen=True)
class HppcSettings:
    """The test schedule (see the module docstring).

    The defaults are the paper's Experiment 1: 1C discharges of 10 % separated by 15-minute
    rests, no pulses. The schedule matters for a 1-RC fit of a 2-RC pack: the fitted time
    constant follows the test's time scales (``bench/bench_margin_truth.py`` measures it:
    about 240 s without pulses, 30 s with HPPC pulses).

    Currents default to multiples of the pack's nominal capacity (``None``): the constant
    discharge at 1C, pulses at 5C (about the hexarotor's hover current) and charge pulses
    at 0.75 of that.

    Attributes
    ----------
    soc_step : float
        Charge removed by each constant-current discharge, as a fraction of the nominal
        capacity (the paper and ORNL: 0.1).
    step_current_a, pulse_current_a : float or None
        Discharge currents, A (positive).
    charge_pulse_fraction : float
        Charge pulse current over the discharge pulse current (0: no charge pulse).
    pulses : bool
        Run the pulse pair before each discharge.
    pulse_s, pulse_rest_s : float
        Pulse length and the rest after each pulse, s.
    first_rest_s, rest_s, last_rest_s : float
        Rests before the first step, after each step and after the cut-off, s (>= 600 s so
        that :func:`app.core.battery.identify.find_rests` finds them).
    cutoff_v : float or None
        Discharge cut-off, V; default 3.0 V per cell.
    fine_rest_s, rest_sample_s : float
        Rests are logged every second for ``fine_rest_s``, then every ``rest_sample_s``.
    """

    soc_step: float = 0.1
    step_current_a: float | None = None
    pulse_current_a: float | None = None
    charge_pulse_fraction: float = 0.75
    pulses: bool = False
    pulse_s: float = 10.0
    pulse_rest_s: float = 40.0
    first_rest_s: float = 900.0
    rest_s: float = 900.0
    last_rest_s: float = 1800.0
    cutoff_v: float | None = None
    fine_rest_s: float = 60.0
    rest_sample_s: float = 10.0

    def __post_init__(self) -> None:
        if not 0.0 < self.soc_step <= 1.0:
            raise ValueError(f"soc_step must be in (0, 1], got {self.soc_step}")
        for name in ("step_current_a", "pulse_current_a", "cutoff_v"):
            value = getattr(self, name)
            if value is not None and not value > 0:
                raise ValueError(f"{name} must be positive, got {value!r}")
        if not 0.0 <= self.charge_pulse_fraction <= 2.0:
            raise ValueError("charge_pulse_fraction must be in [0, 2]")
        for name in ("pulse_s", "pulse_rest_s", "fine_rest_s", "rest_sample_s"):
            if not getattr(self, name) >= 1.0:
                raise ValueError(f"{name} must be at least 1 s, got {getattr(self, name)!r}")
        for name in ("first_rest_s", "rest_s", "last_rest_s"):
            if not getattr(self, name) >= 600.0:
                raise ValueError(
                    f"{name} must be at least 600 s (a relaxed rest), got {getattr(self, name)!r}"
                )


@dataclass(frozen=True, eq=False)
class HppcTest:
    """A simulated pulse-discharge test, arrays of shape (N,).

    Attributes
    ----------
    time_s : ndarray
        From 0 at the start of the first rest.
    current_a, voltage_v : ndarray
        As measured (discharge positive); equal to the true values without noise.
    true_current_a, true_voltage_v, true_soc : ndarray
        The truth pack's current, terminal voltage and mean cell SoC at each sample.
    mode : ndarray of str
        "DCHG", "CHRG" or "REST", from the commanded current.
    step : ndarray of int
        Cycler step number, from 1, one per segment (rest, pulse or discharge).
    end_reason : str
        "voltage_cutoff", "empty" (the truth's SoC reached 0) or "steps_done".
    cutoff_v : float
    params : TruthBatteryParams
    """

    time_s: FloatArray
    current_a: FloatArray
    voltage_v: FloatArray
    true_current_a: FloatArray
    true_voltage_v: FloatArray
    true_soc: FloatArray
    mode: NDArray[np.str_]
    step: NDArray[np.int64]
    end_reason: str
    cutoff_v: float
    params: TruthBatteryParams

    @property
    def n_samples(self) -> int:
        return int(self.time_s.size)

    @property
    def charge_removed_ah(self) -> float:
        """True net charge drawn over the test (hold-next integral), Ah."""
        dt = np.diff(self.time_s)
        return float(np.sum(self.true_current_a[1:] * dt) / 3600.0)


class _Recorder:
    """Collects samples and steps the pack (1 s intervals)."""

    def __init__(self, battery: TruthBattery) -> None:
        self.battery = battery
        self.t = 0.0
        self.step_no = 0
        self.cols: dict[str, list[float]] = {"t": [], "i": [], "v": [], "soc": []}
        self.modes: list[str] = []
        self.steps: list[int] = []

    def _r0_pack_ohm(self) -> float:
        prm = self.battery.params
        return prm.r0_ohm * sum(
            (1.0 + prm.low_soc_rise * math.exp(-max(s, 0.0) / prm.low_soc_scale)) * f
            for s, f in zip(self.battery.state.soc, self.battery.resistance_factor, strict=True)
        )

    def log(self, current_a: float, mode: str) -> None:
        self.cols["t"].append(self.t)
        self.cols["i"].append(current_a)
        self.cols["v"].append(self.battery.rest_voltage_v() - self._r0_pack_ohm() * current_a)
        self.cols["soc"].append(self.battery.soc)
        self.modes.append(mode)
        self.steps.append(self.step_no)

    def current(self, current_a: float, duration_s: float, cutoff_v: float) -> str | None:
        """Draw ``current_a`` (negative: charge) for ``duration_s``; stop at the cut-off."""
        self.step_no += 1
        mode = "DCHG" if current_a > 0 else "CHRG"
        n = max(round(duration_s), 1)
        for _ in range(n):
            e = self.battery.rest_voltage_v()
            r0 = self._r0_pack_ohm()
            # The pack delivers I when 2 R0 I < E; the quadratic's smaller root is then I.
            self.battery.step([current_a * (e - r0 * current_a)], 1.0)
            self.t += 1.0
            self.log(current_a, mode)
            if current_a > 0:
                if self.cols["v"][-1] <= cutoff_v:
                    return "voltage_cutoff"
                if self.battery.soc <= 0.0:
                    return "empty"
        return None


def _rest_logged(rec: _Recorder, duration_s: float, fine_s: float, every_s: float) -> None:
    """Rest for ``duration_s``, logging at 1 s for ``fine_s`` then every ``every_s``."""
    rec.step_no += 1
    n = max(round(duration_s), 1)
    log_at = sorted(
        {k for k in range(1, n + 1) if k <= fine_s or k % round(every_s) == 0 or k == n}
    )
    done = 0
    for k in log_at:
        rec.battery.step(np.zeros(k - done), 1.0)  # zero power: zero current, RC decay
        rec.t += k - done
        done = k
        rec.log(0.0, "REST")


def simulate_hppc(
    params: TruthBatteryParams | None = None,
    settings: HppcSettings | None = None,
    *,
    soc0: float = 1.0,
    rng: np.random.Generator | None = None,
    accuracy: CyclerAccuracy | None = None,
    sensor: PowerSensor | None = None,
) -> HppcTest:
    """Run the pulse-discharge test of the module docstring on a fresh truth pack.

    Parameters
    ----------
    params : TruthBatteryParams, optional
        The pack (default: the simulator's default pack, ``TruthBatteryParams()``).
    settings : HppcSettings, optional
    soc0 : float
        Initial state of charge (rested).
    rng : numpy.random.Generator, optional
        Adds a cycler's measurement errors (``accuracy``, default :class:`CyclerAccuracy`).
        Without it (and without ``sensor``) the measurement is exact.
    accuracy : CyclerAccuracy, optional
    sensor : PowerSensor, optional
        Measure through the vehicle's power module instead (its own generator is used).

    Returns
    -------
    HppcTest
    """
    prm = params if params is not None else TruthBatteryParams()
    s = settings if settings is not None else HppcSettings()
    q = prm.capacity_ah
    i_step = s.step_current_a if s.step_current_a is not None else q
    i_pulse = s.pulse_current_a if s.pulse_current_a is not None else 5.0 * q
    cutoff = s.cutoff_v if s.cutoff_v is not None else 3.0 * prm.cells_series
    step_s = s.soc_step * q * 3600.0 / i_step

    rec = _Recorder(TruthBattery(prm, soc0=soc0))
    rec.log(0.0, "REST")
    _rest_logged(rec, s.first_rest_s, s.fine_rest_s, s.rest_sample_s)
    end_reason = "steps_done"
    n_steps = math.ceil(1.0 / s.soc_step) + 1  # one more: the truth may hold more than nominal
    for _ in range(n_steps):
        if s.pulses:
            reason = rec.current(i_pulse, s.pulse_s, cutoff)
            if reason is None:
                _rest_logged(rec, s.pulse_rest_s, s.pulse_rest_s, s.rest_sample_s)
                if s.charge_pulse_fraction > 0:
                    rec.current(-s.charge_pulse_fraction * i_pulse, s.pulse_s, cutoff)
                    _rest_logged(rec, s.pulse_rest_s, s.pulse_rest_s, s.rest_sample_s)
                # A pulse at the knee may hit the cut-off that the 1C step would not yet:
                # finish at the step current then, as a cycler's next step would.
                reason = rec.current(i_step, step_s, cutoff)
        else:
            reason = rec.current(i_step, step_s, cutoff)
        if reason is not None:
            end_reason = reason
            break
        _rest_logged(rec, s.rest_s, s.fine_rest_s, s.rest_sample_s)
    _rest_logged(rec, s.last_rest_s, s.fine_rest_s, s.rest_sample_s)

    t = np.asarray(rec.cols["t"], dtype=float)
    i_true = np.asarray(rec.cols["i"], dtype=float)
    v_true = np.asarray(rec.cols["v"], dtype=float)
    if sensor is not None:
        i_meas, v_meas = sensor.current_a(i_true), sensor.voltage_v(v_true)
    elif rng is not None:
        acc = accuracy if accuracy is not None else CyclerAccuracy()
        i_meas = i_true + rng.standard_normal(t.size) * (
            acc.current_noise_a + acc.current_noise_frac * np.abs(i_true)
        )
        noisy = v_true + acc.voltage_noise_v * rng.standard_normal(t.size)
        v_meas = np.round(noisy / acc.voltage_quantum_v) * acc.voltage_quantum_v
    else:
        i_meas, v_meas = i_true.copy(), v_true.copy()
    return HppcTest(
        time_s=t,
        current_a=np.asarray(i_meas, dtype=float),
        voltage_v=np.asarray(v_meas, dtype=float),
        true_current_a=i_true,
        true_voltage_v=v_true,
        true_soc=np.asarray(rec.cols["soc"], dtype=float),
        mode=np.array(rec.modes),
        step=np.asarray(rec.steps, dtype=np.int64),
        end_reason=end_reason,
        cutoff_v=float(cutoff),
        params=prm,
    )


CSV_COLUMNS = (
    "Time(s)",
    "Step",
    "StepTime(s)",
    "Current(A)",
    "Voltage(V)",
    "Power(W)",
    "Capacity(Ah)",
    "Mode",
)


def write_hppc_csv(path: str | Path, test: HppcTest) -> Path:
    """Write ``test`` as a cycler CSV that :func:`app.logs.battery_test_csv.read_battery_test_csv`
    (and ``flightmargin fit-battery``) reads.

    Columns as in the ORNL export (a subset): ``Time(s)``, ``Step``, ``StepTime(s)``,
    ``Current(A)`` (measured, discharge positive; the reader takes the sign from the DCHG
    rows), ``Voltage(V)``, ``Power(W)``, ``Capacity(Ah)`` (net discharged, measured) and
    ``Mode``. Only measured values are written, never the truth. The file is written to a
    temporary file beside ``path`` and renamed, so nothing is left half-written.

    Returns
    -------
    Path
        ``path``.
    """
    p = Path(path)
    t, i, v = test.time_s, test.current_a, test.voltage_v
    cap = np.concatenate([[0.0], np.cumsum(i[1:] * np.diff(t))]) / 3600.0
    first_of_step = np.concatenate([[True], test.step[1:] != test.step[:-1]])
    step_start = np.maximum.accumulate(np.where(first_of_step, np.arange(t.size), 0))
    # A step's clock starts at the sample before its first one (the previous step's end).
    step_t0 = t[np.maximum(step_start - 1, 0)]
    fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", suffix=".tmp", dir=p.parent or Path("."))
    try:
        with os.fdopen(fd, "w", newline="", encoding="utf-8") as fh:
            w = csv.writer(fh)
            w.writerow(CSV_COLUMNS)
            for k in range(t.size):
                w.writerow(
                    [
                        f"{t[k]:.1f}",
                        int(test.step[k]),
                        f"{t[k] - step_t0[k]:.1f}",
                        f"{i[k]:.4f}",
                        f"{v[k]:.4f}",
                        f"{i[k] * v[k]:.3f}",
                        f"{cap[k]:.5f}",
                        str(test.mode[k]),
                    ]
                )
        os.replace(tmp, p)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return p
