"""Battery identification from a cycler pulse-discharge test (``fit-battery``, ``POST
/api/batteries/fit``), with validation on a second discharge and the fit's statistics.

The identification itself is :func:`app.core.battery.identify.identify_battery`
(Section 3.3); this module reads the files, validates on a held-out discharge, scales the
cell to a pack, and refuses a fit that no real cell could give (a constant-voltage
"pulse test" fits R_i = 0.001 mOhm and a flat OCV, which then gives GO on any mission):
the fitted battery must pass the same physical checks as any stored battery document.
"""

from __future__ import annotations

import contextlib
import csv
import dataclasses
import os
import tempfile
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from app.core.battery.identify import (
    BatteryIdentification,
    BatteryValidation,
    DischargeCheck,
    identify_battery,
    validate_discharges,
)
from app.core.battery.model import BatteryModel
from app.core.battery.pack import rescale_pack, scale_to_pack
from app.logs.battery_test_csv import BatteryTest, BatteryTestCsvError, read_battery_test_csv
from app.services.documents import CELL_OCV_RANGE_V, check_battery, dump_battery, json_safe
from app.services.errors import InvalidInput, PayloadTooLarge, located

MAX_TEST_CSV_BYTES = 256_000_000
MIN_VOLTAGE_SWING_V = 0.05
"""A pulse test whose terminal voltage moves less than this (per cell) identifies nothing."""

MIN_RULES, MAX_RULES = 2, 20


@contextlib.contextmanager
def _as_path(data: bytes | Path, source: str) -> Iterator[Path]:
    """The CSV reader reads files: bytes go through a private temporary file."""
    if isinstance(data, Path):
        yield data
        return
    if len(data) > MAX_TEST_CSV_BYTES:
        raise PayloadTooLarge(
            f"the file is {len(data)} bytes, larger than the {MAX_TEST_CSV_BYTES} byte limit",
            location=(source,),
        )
    fd, tmp = tempfile.mkstemp(prefix="flightmargin-test-", suffix=".csv")
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
        yield Path(tmp)
    finally:
        with contextlib.suppress(OSError):
            os.unlink(tmp)


def read_test(data: bytes | Path, *, source: str) -> BatteryTest:
    """A cycler CSV as a :class:`BatteryTest`; every failure is :class:`InvalidInput`."""
    with _as_path(data, source) as path:
        try:
            test = read_battery_test_csv(path)
        except BatteryTestCsvError as exc:
            msg = str(exc)
            prefix = f"{path}: "
            raise InvalidInput(msg.removeprefix(prefix), location=(source,)) from None
        except csv.Error as exc:  # e.g. a field over the csv module's 128 KiB limit
            raise InvalidInput(
                f"not a readable CSV ({exc}); a cycler export has short numeric fields",
                location=(source,),
            ) from None
        except UnicodeDecodeError as exc:
            raise InvalidInput(
                f"not a UTF-8 text file (byte {exc.start} is not UTF-8)", location=(source,)
            ) from None
        except OSError as exc:
            raise InvalidInput(
                f"cannot read it: {exc.strerror or exc}", location=(source,)
            ) from None
    return BatteryTest(
        time_s=test.time_s,
        current_a=test.current_a,
        voltage_v=test.voltage_v,
        mode=test.mode,
        step=test.step,
        source=source,
    )


@dataclass(frozen=True, eq=False)
class BatteryFit:
    """Result of :func:`fit_battery`.

    Attributes
    ----------
    battery : BatteryModel
        The pack (the cell when 1S1P), with ``fit_stats`` including ``validation``.
    cell : BatteryModel
        The fitted cell.
    identification : BatteryIdentification
        Traces for plots.
    validation : BatteryValidation or None
        The first discharge validated on.
    source, validation_source : str
    warnings : tuple of str
    discharges : tuple of DischargeCheck
        Every discharge of the validation file, validated (from full charge) or skipped with
        the reason (:func:`app.core.battery.identify.validate_discharges`).
    """

    battery: BatteryModel
    cell: BatteryModel
    identification: BatteryIdentification
    validation: BatteryValidation | None
    source: str
    validation_source: str
    warnings: tuple[str, ...]
    discharges: tuple[DischargeCheck, ...] = ()

    @property
    def is_pack(self) -> bool:
        return self.battery is not self.cell

    def statistics(self) -> dict[str, Any]:
        """Fit statistics: the cell fit's, the validation's, and the warnings."""
        stats = dict(self.battery.fit_stats)
        stats["warnings"] = list(self.warnings)
        return json_safe(stats)

    def to_json(self) -> dict[str, Any]:
        """The battery document (``fit-battery --json``): kind, version and ``fit_stats``
        with the validation statistics and warnings."""
        doc = dump_battery(self.battery)
        doc["fit_stats"] = self.statistics()
        return doc


def fit_battery(
    hppc: bytes | Path,
    *,
    source: str,
    validation: bytes | Path | None = None,
    validation_source: str | None = None,
    n_rules: int = 8,
    cells_series: int | None = None,
    cells_parallel: int | None = None,
    name: str | None = None,
    test_cells_series: int = 1,
) -> BatteryFit:
    """Identify the 1-RC model and the fuzzy OCV curves from a pulse-discharge test.

    Parameters
    ----------
    hppc : bytes or Path
        Cycler CSV (``Time(s)``, ``Current(A)``, ``Voltage(V)``, ``Mode``) of a test that
        starts fully charged and ends at the discharge cut-off.
    source : str
        Its name in messages and in ``fit_stats``.
    validation : bytes or Path, optional
        A discharge of the same cell: its first discharge is simulated with the fitted
        model and compared (``fit_stats["validation"]``: RMSE, max error, SoC_0).
    n_rules : int
        Rules of each fuzzy OCV model, 2-20.
    cells_series, cells_parallel : int, optional
        The pack to output; default the arrangement tested (one cell, or
        ``test_cells_series`` in series).
    name : str, optional
        Default ``fitted-<file stem>`` (and ``-<S>s<P>p`` for a pack).
    test_cells_series : int
        Cells in series in the tested unit (1: a cell). A pack's OCV per cell is checked
        against a lithium cell's, so a pack test must say how many cells it had.

    Raises
    ------
    InvalidInput
        Unreadable file; a test that identifies nothing (constant voltage); a fit that is
        not a physical cell (flat OCV, R_i below any real cell's).
    """
    if (
        isinstance(n_rules, bool)
        or not isinstance(n_rules, int)
        or not (MIN_RULES <= n_rules <= MAX_RULES)
    ):
        raise InvalidInput(
            f"must be an integer from {MIN_RULES} to {MAX_RULES}, got {n_rules!r}",
            location=("n_rules",),
        )
    for key, value in (
        ("cells_series", cells_series),
        ("cells_parallel", cells_parallel),
        ("test_cells_series", test_cells_series),
    ):
        if value is None and key != "test_cells_series":
            continue
        if isinstance(value, bool) or not isinstance(value, int) or not 1 <= value <= 1000:
            raise InvalidInput(f"must be an integer >= 1, got {value!r}", location=(key,))
    test = read_test(hppc, source=source)
    swing = float(np.ptp(test.voltage_v)) if test.voltage_v.size else 0.0
    if swing < MIN_VOLTAGE_SWING_V:
        raise InvalidInput(
            f"the terminal voltage hardly changes ({1000 * swing:.1f} mV over the whole test): "
            "not a pulse-discharge test from full to empty, nothing can be identified",
            location=(source, "field Voltage(V)"),
        )
    stem = Path(source).stem or "battery"
    cell_name = name or f"fitted-{stem}"
    try:
        with np.errstate(all="ignore"):
            ident = identify_battery(
                test.time_s, test.current_a, test.voltage_v, n_rules=n_rules, name=cell_name
            )
    except ValueError as exc:
        raise InvalidInput(f"cannot identify a battery model: {exc}", location=(source,)) from None
    cell = ident.battery
    if test_cells_series > 1:
        cell = dataclasses.replace(cell, cells_series=test_cells_series)
    try:
        check_battery(cell, source=source)
    except InvalidInput as exc:
        hint = ""
        per_cell = float(cell.ocv_of_soc(1.0)) / cell.cells_series
        if per_cell > CELL_OCV_RANGE_V[1]:
            hint = (
                f" (a full OCV of {per_cell:.2f} V per cell: was the test of a pack? say how "
                "many cells it had in series)"
            )
        if not hint and exc.location[-1:] in (("field ocv_of_soc",), ("field soc_of_ocv",)):
            hint = f" (with {n_rules} fuzzy rules; more rules follow the curve closer)"
        raise InvalidInput(
            f"the fitted model is not physical, so the test cannot be used: {exc.message}{hint}",
            location=exc.location,
        ) from None

    warnings: list[str] = []
    if not cell.fit_stats.get("ocv_monotone", True):
        warnings.append(
            f"the fuzzy OCV(SoC) with {n_rules} rules is not monotone: try another number of rules"
        )
    val: BatteryValidation | None = None
    checks: tuple[DischargeCheck, ...] = ()
    vsource = validation_source or "validation"
    if validation is not None:
        other = read_test(validation, source=vsource)
        try:
            with np.errstate(all="ignore"):
                checks = validate_discharges(cell, other.time_s, other.current_a, other.voltage_v)
        except ValueError as exc:
            raise located(
                ValueError(f"cannot validate on this file: {exc}"), source=vsource
            ) from None
        done = [c.validation for c in checks if c.validation is not None]
        if not all(np.isfinite(v.rmse_v) for v in done):
            raise InvalidInput(
                "the model's voltage on a discharge is not finite", location=(vsource,)
            )
        val = done[0]
        stats = dict(cell.fit_stats)
        # The first validated discharge keeps the flat keys; every discharge (validated or
        # skipped with its reason) is listed under "discharges".
        stats["validation"] = {
            "source": vsource,
            **val.to_stats(),
            "worst_rmse_v": max(v.rmse_v for v in done),
            "discharges": [c.to_stats() for c in checks],
        }
        cell = dataclasses.replace(cell, fit_stats=stats)
    battery = cell
    s_out = cell.cells_series if cells_series is None else cells_series
    p_out = cell.cells_parallel if cells_parallel is None else cells_parallel
    if (s_out, p_out) != (cell.cells_series, cell.cells_parallel):
        pack_name = name or f"{cell_name}-{s_out}s{p_out}p"
        if cell.cells_series == 1 and cell.cells_parallel == 1:
            battery = scale_to_pack(cell, s_out, p_out, name=pack_name)
        else:
            battery = dataclasses.replace(rescale_pack(cell, s_out, p_out), name=pack_name)
        if val is not None:
            # Voltages of identical cells in series add, as in scale_to_pack.
            battery.fit_stats["validation"] = _scale_volts(
                cell.fit_stats["validation"], s_out / cell.cells_series
            )
    if warnings:
        battery.fit_stats["warnings"] = list(warnings)
    return BatteryFit(
        battery=battery,
        cell=cell,
        identification=ident,
        validation=val,
        source=source,
        validation_source=vsource if validation is not None else "",
        warnings=tuple(warnings),
        discharges=checks,
    )


def _scale_volts(stats: Any, series: float) -> Any:
    """``stats`` with every number under a key ending in ``_v`` times ``series`` (nested)."""
    if isinstance(stats, dict):
        return {
            k: (
                v * series
                if k.endswith("_v") and isinstance(v, int | float) and not isinstance(v, bool)
                else _scale_volts(v, series)
            )
            for k, v in stats.items()
        }
    if isinstance(stats, list):
        return [_scale_volts(v, series) for v in stats]
    return stats
