"""Reader for battery-cycler CSV exports (the ORNL ``batterysim/equiv-circ-model`` files).

Columns used: ``Time(s)``, ``Current(A)``, ``Voltage(V)`` and ``Mode`` (CHRG, DCHG, REST);
``Step`` and ``Exclude`` when present. Rows whose ``Exclude`` is ``Yes`` are dropped.

Header row. Cyclers can export without it. A file whose first row names none of the
required columns is read in the cycler's own column order (:data:`ORNL_COLUMNS`), but
only if that row is a data row of exactly that layout (15 fields, numeric time, current
and voltage, a known mode); anything else is refused, naming the columns expected.

Sign: each file has its own current sign. Inside FlightMargin discharge is positive,
so the sign is taken from the ``Mode`` column: the raw current of the DCHG rows (or,
without any, of the CHRG rows) decides whether the file's values are flipped, and a
row whose sign then contradicts its mode is an error.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

REQUIRED_COLUMNS = ("Time(s)", "Current(A)", "Voltage(V)", "Mode")
ORNL_COLUMNS = (
    "Exclude", "Time(s)", "Cycle", "Loop", "Loop", "Loop", "Step", "StepTime(s)", "Current(A)",
    "Voltage(V)", "Power(W)", "Capacity(Ah)", "Energy(Wh)", "Mode", "Data",
)  # fmt: skip
"""The cycler's column order, taken when a file has no header row."""
MODES = ("CHRG", "DCHG", "REST")
# Cyclers report a few mA of offset during rests; a mode contradicted by more is an error.
_SIGN_TOLERANCE_A = 0.05


class BatteryTestCsvError(ValueError):
    """The file is not a readable battery-test CSV; the message says what and where."""


@dataclass(frozen=True, eq=False)
class BatteryTest:
    """One battery test as recorded.

    Attributes
    ----------
    time_s, current_a, voltage_v : ndarray, shape (N,)
        Current positive when discharging.
    mode : ndarray of str, shape (N,)
        "CHRG", "DCHG" or "REST".
    step : ndarray of int, shape (N,)
        The cycler's step number (-1 when the file has none).
    source : str
        Path of the file.
    """

    time_s: FloatArray
    current_a: FloatArray
    voltage_v: FloatArray
    mode: NDArray[np.str_]
    step: NDArray[np.int64]
    source: str

    @property
    def n_samples(self) -> int:
        return int(self.time_s.size)


def read_battery_test_csv(path: str | Path) -> BatteryTest:
    """Read a cycler CSV into a :class:`BatteryTest`.

    Raises
    ------
    BatteryTestCsvError
        Missing file or column, a non-numeric or non-finite value, a voltage <= 0, an
        unknown mode, time going backwards, or a current whose sign contradicts its mode,
        with the line number.
    """
    p = Path(path)
    try:
        with p.open(newline="", encoding="utf-8-sig") as fh:
            rows = list(csv.reader(fh))
    except OSError as exc:
        raise BatteryTestCsvError(f"{p}: cannot read: {exc.strerror or exc}") from exc
    except UnicodeDecodeError as exc:
        raise BatteryTestCsvError(f"{p}: not a text CSV file ({exc.reason})") from exc
    if not rows:
        raise BatteryTestCsvError(f"{p}: the file is empty")
    header = [h.strip() for h in rows[0]]
    first_data = 1
    # A first row of numbers is data: the cycler's own layout is read without a header,
    # anything else is refused (guessing the columns of an unknown export is not safe).
    if _is_ornl_data_row(header):
        header, first_data = list(ORNL_COLUMNS), 0  # exported without its header row
    elif sum(_is_number(c) for c in header) >= 2:
        raise BatteryTestCsvError(
            f"{p}: line 1: no header row with {', '.join(REQUIRED_COLUMNS)}, and the row "
            f"is not a data row of the cycler's {len(ORNL_COLUMNS)}-column layout "
            f"({', '.join(ORNL_COLUMNS)})"
        )
    index: dict[str, int] = {}
    for k, name in enumerate(header):
        index.setdefault(name, k)  # the ORNL header repeats "Loop": keep the first
    missing = [c for c in REQUIRED_COLUMNS if c not in index]
    if missing:
        raise BatteryTestCsvError(
            f"{p}: line 1: missing column(s) {', '.join(missing)}; "
            f"need {', '.join(REQUIRED_COLUMNS)}"
        )
    i_t, i_i, i_v, i_m = (index[c] for c in REQUIRED_COLUMNS)
    i_s = index.get("Step")
    i_x = index.get("Exclude")
    width = max(i_t, i_i, i_v, i_m, i_s or 0, i_x or 0) + 1

    time: list[tuple[float, int]] = []  # (time, line number) for error messages
    current: list[float] = []
    voltage: list[float] = []
    modes: list[str] = []
    steps: list[int] = []
    for line_no, row in enumerate(rows[first_data:], start=first_data + 1):
        if not row or all(not c.strip() for c in row):
            continue
        if len(row) < width:
            raise BatteryTestCsvError(
                f"{p}: line {line_no}: {len(row)} fields, expected at least {width}"
            )
        if i_x is not None and row[i_x].strip().lower() == "yes":
            continue
        try:
            t, i, v = float(row[i_t]), float(row[i_i]), float(row[i_v])
            s = int(float(row[i_s])) if i_s is not None else -1
        except ValueError:
            raise BatteryTestCsvError(
                f"{p}: line {line_no}: non-numeric time, current, voltage or step "
                f"({row[i_t]!r}, {row[i_i]!r}, {row[i_v]!r})"
            ) from None
        if not (np.isfinite(t) and np.isfinite(i) and np.isfinite(v)):
            raise BatteryTestCsvError(f"{p}: line {line_no}: non-finite value")
        if not v > 0:
            raise BatteryTestCsvError(
                f"{p}: line {line_no}: Voltage(V) {row[i_v].strip()!r} is not positive"
            )
        mode = row[i_m].strip().upper()
        if mode not in MODES:
            raise BatteryTestCsvError(
                f"{p}: line {line_no}: Mode {row[i_m]!r} is not one of {', '.join(MODES)}"
            )
        if time and t < time[-1][0]:
            raise BatteryTestCsvError(
                f"{p}: line {line_no}: time goes backwards ({time[-1][0]} s -> {t} s)"
            )
        time.append((t, line_no))
        current.append(i)
        voltage.append(v)
        modes.append(mode)
        steps.append(s)
    if len(time) < 2:
        raise BatteryTestCsvError(f"{p}: fewer than 2 data rows")

    t_arr = np.array([t for t, _ in time])
    lines = np.array([ln for _, ln in time])
    raw = np.array(current)
    mode_arr = np.array(modes)
    sign = _discharge_sign(raw, mode_arr)
    i_arr = sign * raw
    bad = ((mode_arr == "DCHG") & (i_arr < -_SIGN_TOLERANCE_A)) | (
        (mode_arr == "CHRG") & (i_arr > _SIGN_TOLERANCE_A)
    )
    if np.any(bad):
        k = int(np.flatnonzero(bad)[0])
        raise BatteryTestCsvError(
            f"{p}: line {lines[k]}: current {raw[k]} A contradicts Mode {mode_arr[k]} "
            "(the file's other rows use the opposite sign)"
        )
    return BatteryTest(
        time_s=t_arr,
        current_a=i_arr,
        voltage_v=np.array(voltage),
        mode=mode_arr,
        step=np.array(steps, dtype=np.int64),
        source=str(p),
    )


def _is_number(cell: str) -> bool:
    try:
        float(cell)
    except ValueError:
        return False
    return True


def _is_ornl_data_row(row: list[str]) -> bool:
    """Whether a first row is data in :data:`ORNL_COLUMNS` order (a trailing empty field ok)."""
    cells = row[:-1] if len(row) == len(ORNL_COLUMNS) + 1 and not row[-1] else row
    if len(cells) != len(ORNL_COLUMNS):
        return False
    try:
        for k in (1, 6, 7, 8, 9):  # Time(s), Step, StepTime(s), Current(A), Voltage(V)
            float(cells[k])
    except ValueError:
        return False
    return cells[13].upper() in MODES and cells[0].lower() in ("yes", "no")


def _discharge_sign(raw: FloatArray, mode: NDArray[np.str_]) -> float:
    """+1 if the file already has discharge positive, else -1."""
    dchg = raw[mode == "DCHG"]
    if dchg.size:
        return 1.0 if np.median(dchg) >= 0 else -1.0
    chrg = raw[mode == "CHRG"]
    if chrg.size:
        return -1.0 if np.median(chrg) >= 0 else 1.0
    return 1.0
