"""Read and write the normalised flight record (:class:`app.core.record.FlightRecord`) as CSV.

Format
------
* Optional comment lines starting with ``#`` before the header. ``write_record_csv``
  writes none unless ``with_metadata=True``; then it writes ``# source: ...``,
  ``# warning: ...`` (one per warning) and ``# metadata: {json}``, which
  ``read_record_csv`` restores.
* One header line: exactly the names of :data:`app.core.record.COLUMNS` in that order,
  then any extra columns (for example the simulator's ``true_soc``, ``true_ocv_v``,
  ``true_power_w``), then ``valid_<name>`` for every data column, in the same order.
* One row per sample, comma separated. Numbers are decimal floats (``%.12g``);
  a missing value is ``nan`` (an empty field is read as NaN too). Masks are ``0``/``1``.
  ``exact=True`` writes the shortest text that reads back to the same float instead
  (an exported flight, so that its replay is bit for bit).
* ``time_s`` is finite and strictly increasing (seconds from the start of the record).
* A file without a ``valid_<name>`` column gets the mask ``isfinite(<name>)``.

Anything else (a missing standard column, a non-number, a ragged row) raises
:class:`app.logs.errors.LogError` naming the line and column.
"""

from __future__ import annotations

import csv
import io
import json
import math
import warnings as _warnings
from pathlib import Path
from typing import Any, TextIO

import numpy as np

from app.core.record import COLUMNS, FlightRecord
from app.logs.errors import LogError

VALID_PREFIX = "valid_"


def _fmt(x: float) -> str:
    return "nan" if math.isnan(x) else f"{x:.12g}"


def _fmt_exact(x: float) -> str:
    return "nan" if math.isnan(x) else repr(float(x))  # the shortest text that reads back


def write_record_csv(
    record: FlightRecord, path: str | Path, *, with_metadata: bool = False, exact: bool = False
) -> None:
    """Write ``record`` to ``path`` in the format of the module docstring.

    Parameters
    ----------
    record : FlightRecord
        Columns of shape (N,); extra columns are written after the standard ones.
    path : str or Path
    with_metadata : bool
        Also write source, warnings and metadata as leading ``#`` comment lines.
    exact : bool
        Numbers as the shortest text that reads back to the same float (``repr``) instead
        of 12 significant digits: a recorded flight replays to the same bits.
    """
    with open(path, "w", newline="", encoding="utf-8") as fh:
        write_record_stream(record, fh, with_metadata=with_metadata, exact=exact)


def record_csv_text(
    record: FlightRecord, *, with_metadata: bool = False, exact: bool = False
) -> str:
    """:func:`write_record_csv` into a string (a download, ``GET /api/flights/{id}/record.csv``)."""
    buf = io.StringIO(newline="")
    write_record_stream(record, buf, with_metadata=with_metadata, exact=exact)
    return buf.getvalue()


def write_record_stream(
    record: FlightRecord, fh: TextIO, *, with_metadata: bool = False, exact: bool = False
) -> None:
    """:func:`write_record_csv` to an open text stream."""
    fmt = _fmt_exact if exact else _fmt
    names = list(COLUMNS) + [c for c in record.data if c not in COLUMNS]
    for name in names:
        if name.startswith(VALID_PREFIX) or "," in name or not name:
            raise LogError(f"cannot write column name {name!r} to a record CSV")
    n = len(record)
    values = np.column_stack([np.asarray(record.data[c], dtype=float) for c in names])
    masks = np.column_stack(
        [np.asarray(record.valid.get(c, np.isfinite(record.data[c])), dtype=bool) for c in names]
    ).astype(int)
    if with_metadata:
        fh.write(f"# source: {' '.join(record.source.splitlines())}\n")
        for w in record.warnings:
            fh.write(f"# warning: {' '.join(w.splitlines())}\n")
        fh.write(f"# metadata: {json.dumps(record.metadata, default=str)}\n")
    fh.write(",".join(names + [VALID_PREFIX + c for c in names]) + "\n")
    for k in range(n):  # row-wise text output; formatting dominates, not the loop
        fh.write(",".join([fmt(v) for v in values[k]] + [str(b) for b in masks[k]]) + "\n")


def _column_floats(cells: list[str], name: str, col: int, first_line: int, path: str) -> Any:
    fixed = ["nan" if c.strip() == "" else c for c in cells]
    try:
        return np.asarray(fixed, dtype=float)
    except ValueError:
        for i, c in enumerate(fixed):  # only on failure: find the culprit to report it
            try:
                float(c)
            except ValueError:
                raise LogError(
                    f"{path}: line {first_line + i}, column {col + 1} ({name}): "
                    f"{c!r} is not a number"
                ) from None
        raise  # pragma: no cover


def read_record_csv(path: str | Path, *, fast: bool = True) -> FlightRecord:
    """Read a record CSV written by :func:`write_record_csv` (or by hand, same format).

    Returns
    -------
    FlightRecord
        ``source`` is the path unless the file carries a ``# source:`` comment.

    Raises
    ------
    LogError
        Missing file, missing or misplaced standard columns, ragged rows, non-numbers,
        masks other than 0/1, or a ``time_s`` that is not finite and increasing.
    """
    p = str(path)
    quick = _read_fast(path) if fast else None
    try:
        if quick is not None and quick[1] is not None:
            lines = quick[0]
        else:
            quick = None
            with open(path, newline="", encoding="utf-8-sig") as fh:
                lines = fh.read().splitlines()
    except OSError as exc:
        raise LogError(f"{p}: cannot read: {exc.strerror or exc}") from None
    except UnicodeDecodeError:
        raise LogError(f"{p}: not a text CSV file") from None

    source, warnings, metadata = p, [], {}
    i = 0
    while i < len(lines) and (lines[i].startswith("#") or not lines[i].strip()):
        text = lines[i][1:].strip()
        if text.startswith("source:"):
            source = text[len("source:") :].strip() or p
        elif text.startswith("warning:"):
            warnings.append(text[len("warning:") :].strip())
        elif text.startswith("metadata:"):
            try:
                metadata = json.loads(text[len("metadata:") :])
            except json.JSONDecodeError:
                raise LogError(f"{p}: line {i + 1}: metadata comment is not JSON") from None
        i += 1
    if i >= len(lines):
        raise LogError(f"{p}: no header line (expected {', '.join(COLUMNS[:3])}, ...)")
    header_line = i + 1
    try:
        header = [h.strip() for h in next(csv.reader([lines[i]]))]
    except csv.Error as exc:
        raise LogError(f"{p}: line {header_line}: not a CSV header ({exc})") from None
    if tuple(header[: len(COLUMNS)]) != COLUMNS:
        missing = [c for c in COLUMNS if c not in header]
        if missing:
            raise LogError(
                f"{p}: line {header_line}: header lacks standard column(s) {', '.join(missing)}"
            )
        for col, (got, want) in enumerate(zip(header, COLUMNS, strict=False)):
            if got != want:
                raise LogError(
                    f"{p}: line {header_line}, column {col + 1}: expected {want!r}, "
                    f"found {got!r} (standard columns come first, in order)"
                )
    if len(set(header)) != len(header):
        dup = sorted({h for h in header if header.count(h) > 1})
        raise LogError(f"{p}: line {header_line}: duplicate column(s) {', '.join(dup)}")

    first = header_line + 1
    if quick is not None:
        if quick[1].shape[0] == len(header):
            return _finish(p, header, header_line, first, quick[1], source, warnings, metadata)
        return read_record_csv(path, fast=False)  # let the line reader name the problem

    try:
        rows = list(csv.reader(lines[i + 1 :]))
    except csv.Error as exc:  # a field over the csv module's 128 KiB limit, a NUL byte
        raise LogError(f"{p}: not a readable record CSV ({exc})") from None
    body: list[list[str]] = []
    for j, row in enumerate(rows):
        if not row or (len(row) == 1 and not row[0].strip()):
            continue
        if len(row) != len(header):
            raise LogError(
                f"{p}: line {header_line + 1 + j}: {len(row)} fields, header has {len(header)}"
            )
        body.append(row)
    if not body:
        raise LogError(f"{p}: no samples after the header")
    cols = list(zip(*body, strict=True))
    columns = [_column_floats(list(cols[c]), header[c], c, first, p) for c in range(len(header))]
    return _finish(p, header, header_line, first, columns, source, warnings, metadata)


def _read_fast(path: str | Path) -> tuple[list[str], Any] | None:
    """Header lines and the numeric body parsed in C (``np.loadtxt``), or None.

    The body is streamed from the file into one float array, about the file's size in
    memory; any irregularity (empty fields, ragged rows, non-numbers) returns the array
    as None so the line-by-line reader reports it with its line and column.
    """
    try:
        fh = open(path, newline="", encoding="utf-8-sig")
    except OSError:
        return None
    with fh:
        head: list[str] = []
        try:
            for line in fh:
                head.append(line.rstrip("\r\n"))
                if not (line.startswith("#") or not line.strip()):
                    break
            else:
                return head, None
            with _warnings.catch_warnings():
                _warnings.simplefilter("ignore", UserWarning)  # "no data": handled below
                arr = np.loadtxt(fh, delimiter=",", dtype=float, ndmin=2, comments=None)
        except (ValueError, UnicodeDecodeError):
            return None
    if arr.shape[0] == 0:
        return head, None
    return head, arr.T


def _finish(
    p: str,
    header: list[str],
    header_line: int,
    first: int,
    columns: Any,
    source: str,
    warnings: list[str],
    metadata: dict[str, Any],
) -> FlightRecord:
    """Masks, checks and the record from float columns (one per header name)."""
    data: dict[str, Any] = {}
    valid: dict[str, Any] = {}
    mask_cols: dict[str, int] = {}
    for col, name in enumerate(header):
        if name.startswith(VALID_PREFIX):
            mask_cols[name[len(VALID_PREFIX) :]] = col
        else:
            data[name] = np.ascontiguousarray(columns[col])
    for target, col in mask_cols.items():
        if target not in data:
            raise LogError(
                f"{p}: line {header_line}, column {col + 1}: mask {header[col]!r} "
                f"has no column {target!r}"
            )
        m = np.asarray(columns[col])
        bad = np.flatnonzero((m != 0) & (m != 1))
        if bad.size:
            raise LogError(
                f"{p}: line {first + int(bad[0])}, column {col + 1} ({header[col]}): "
                f"mask must be 0 or 1, found {m[bad[0]]:g}"
            )
        valid[target] = m == 1
    for name, values in data.items():
        valid.setdefault(name, np.isfinite(values))

    t = data["time_s"]
    bad_t = np.flatnonzero(~np.isfinite(t))
    if bad_t.size:
        raise LogError(f"{p}: line {first + int(bad_t[0])}, column 1 (time_s): not finite")
    back = np.flatnonzero(np.diff(t) <= 0)
    if back.size:
        raise LogError(
            f"{p}: line {first + int(back[0]) + 1}, column 1 (time_s): time does not "
            f"increase ({t[back[0]]:g} s then {t[back[0] + 1]:g} s)"
        )
    return FlightRecord(
        data=data, valid=valid, source=source, warnings=tuple(warnings), metadata=metadata
    )
