"""Power-model training from flight logs (``train-power``, ``POST /api/power-models/train``).

Reads the logs (PX4 ULog, ArduPilot DataFlash binary or text, record CSV; bytes or
paths), keeps the in-flight samples (:mod:`app.logs.training`), trains both fuzzy
subsystems (:func:`app.core.power_training.train_power_model`, Section 3.2.2) and records
the provenance of the run in the model's ``training`` section: which logs (name, size,
SHA-256, window, samples kept), the seed, the settings, the selection rule, and when.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import math
import os
import tempfile
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from app.core.power import MassModel, PowerModel
from app.core.power_samples import PowerSamples
from app.core.power_training import TrainingSettings, train_power_model
from app.core.record import FlightRecord, wind_summary
from app.logs import LogError
from app.logs.loader import load_flight_log
from app.logs.training import SampleSelection, power_samples, slice_record
from app.services.documents import dump_power_model, json_safe
from app.services.errors import InvalidInput, PayloadTooLarge

MAX_LOG_BYTES = 1_000_000_000
SELECTION_RULE = "app.logs.training (in air, armed, settled 3 s, powered)"
MAX_PARTICLES = 10_000
MAX_ITERATIONS = 100_000

__all__ = ["LogInput", "TrainingReport", "TrainingSettings", "load_log", "train_power"]


@dataclass(frozen=True)
class LogInput:
    """One flight log to read: a name (for messages and provenance), its bytes or path,
    and optionally a window ``[start_s, end_s)`` on the record clock."""

    name: str
    data: bytes | Path
    start_s: float | None = None
    end_s: float | None = None
    payload_kg: float | None = None
    """The payload carried (kg); None: what the log (or the M100 ``parameters.csv``) says."""


def _digest(data: bytes | Path) -> tuple[str, int]:
    h = hashlib.sha256()
    if isinstance(data, Path):
        n = 0
        with data.open("rb") as fh:
            for block in iter(lambda: fh.read(1 << 20), b""):
                h.update(block)
                n += len(block)
        return h.hexdigest(), n
    h.update(data)
    return h.hexdigest(), len(data)


@contextlib.contextmanager
def _as_path(item: LogInput) -> Iterator[Path]:
    if isinstance(item.data, Path):
        yield item.data
        return
    if len(item.data) > MAX_LOG_BYTES:
        raise PayloadTooLarge(
            f"the log is {len(item.data)} bytes, larger than the {MAX_LOG_BYTES} byte limit",
            location=(item.name,),
        )
    # The format is detected from the content; the suffix only breaks ties.
    suffix = Path(item.name).suffix[:8]
    fd, tmp = tempfile.mkstemp(prefix="flightmargin-log-", suffix=suffix)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(item.data)
        yield Path(tmp)
    finally:
        with contextlib.suppress(OSError):
            os.unlink(tmp)


def load_log(
    item: LogInput | tuple[str, bytes | Path], *, require_current: bool = True
) -> FlightRecord:
    """A flight log as a validated :class:`FlightRecord`; failures are :class:`InvalidInput`."""
    if not isinstance(item, LogInput):
        item = LogInput(item[0], item[1])
    with _as_path(item) as path:
        try:
            record = load_flight_log(
                path, require_current=require_current, payload_kg=item.payload_kg
            )
        except LogError as exc:
            msg = str(exc)
            for prefix in (f"{path}: ", f"{path.name}: "):
                msg = msg.removeprefix(prefix)
            raise InvalidInput(msg, location=(item.name,)) from None
    record = dataclasses.replace(record, source=item.name)
    if item.start_s is None and item.end_s is None:
        return record
    lo = 0.0 if item.start_s is None else item.start_s
    hi = math.inf if item.end_s is None else item.end_s
    try:
        return slice_record(record, lo, hi)
    except ValueError as exc:
        raise InvalidInput(
            f"{exc} (the record lasts {record.duration_s:.1f} s)", location=(item.name,)
        ) from None


def check_settings(settings: TrainingSettings) -> None:
    """Bounds of the user-facing settings, named as the API and the CLI name them."""
    s = settings

    def bad(field: str, message: str) -> InvalidInput:
        return InvalidInput(message, location=(field,))

    if not 2 <= s.n_particles <= MAX_PARTICLES:
        raise bad("n_particles", f"must be 2-{MAX_PARTICLES}, got {s.n_particles}")
    if not 1 <= s.n_iterations <= MAX_ITERATIONS:
        raise bad("n_iterations", f"must be 1-{MAX_ITERATIONS}, got {s.n_iterations}")
    if s.workers < 1:
        raise bad("workers", f"must be >= 1, got {s.workers}")
    if not 1 <= s.maf_window <= 100_000:
        raise bad("maf_window", f"must be 1-100000 samples, got {s.maf_window}")
    if not (math.isfinite(s.e_p_lead_s) and 0 <= s.e_p_lead_s <= 3600):
        raise bad("e_p_lead_s", f"must be a finite number of seconds 0-3600, got {s.e_p_lead_s}")
    if not 0 < s.validation_fraction < 1:
        raise bad("validation_fraction", f"must be in (0, 1), got {s.validation_fraction}")


@dataclass(frozen=True, eq=False)
class TrainingReport:
    """Result of :func:`train_power`.

    Attributes
    ----------
    model : PowerModel
        With the provenance in ``model.training``.
    selections : tuple of SampleSelection
        Per log: samples in air, settled, powered, kept.
    n_samples : int
        In-flight training samples.
    sample_period_s : float
    seconds : float
        Wall time of the training.
    """

    model: PowerModel
    selections: tuple[SampleSelection, ...]
    n_samples: int
    sample_period_s: float
    seconds: float

    def model_document(self) -> dict[str, Any]:
        """The stored power-model document (``train-power --out``)."""
        return dump_power_model(self.model)

    def to_json(self) -> dict[str, Any]:
        return json_safe(
            {
                "model": self.model_document(),
                "provenance": self.model.training.get("provenance", {}),
                "selections": [dataclasses.asdict(s) for s in self.selections],
                "n_samples": self.n_samples,
                "sample_period_s": self.sample_period_s,
                "validation": self.model.validation,
                # auto's choice: every candidate's held-out error and the winning margin
                "selection": self.model.training.get("baselines", {}).get("selection"),
                "seconds": self.seconds,
            }
        )


def _payloads(records: Sequence[FlightRecord], items: Sequence[LogInput]) -> list[float | None]:
    out: list[float | None] = []
    for r in records:
        p = r.metadata.get("payload_kg")
        out.append(None if p is None else float(p))
    return out


def normalise_to_empty(
    samples: PowerSamples, payloads: Sequence[float], mass: MassModel, first_log_id: int = 0
) -> PowerSamples:
    """The samples' power divided by the mass factor of their flight's payload."""
    factors = np.array([mass.factor(p) for p in payloads])
    f = factors[samples.log_id - first_log_id]
    return dataclasses.replace(samples, power_w=samples.power_w / f)


def _mass_model(
    vehicle_mass_kg: float | None,
    payloads: list[float | None],
    items: Sequence[LogInput],
) -> MassModel | None:
    if vehicle_mass_kg is None:
        return None
    if not (math.isfinite(vehicle_mass_kg) and 0 < vehicle_mass_kg <= 100_000):
        raise InvalidInput(
            f"must be a mass in (0, 100000] kg, got {vehicle_mass_kg!r}", location=("mass_kg",)
        )
    missing = [x.name for x, p in zip(items, payloads, strict=True) if p is None]
    if missing:
        raise InvalidInput(
            "the vehicle mass is given but this log does not say its payload: give the "
            "payload (train-power --payload-kg, or a parameters.csv beside an M100 CSV)",
            location=(missing[0],),
        )
    return MassModel(
        vehicle_mass_kg=float(vehicle_mass_kg),
        trained_payloads_kg=tuple(float(p) for p in payloads if p is not None),
    )


def train_power(
    logs: Sequence[LogInput | tuple[str, bytes | Path]],
    *,
    settings: TrainingSettings,
    progress: Callable[..., None] | None = None,
    validation_logs: Sequence[LogInput | tuple[str, bytes | Path]] = (),
    seed: int = 0,
    vehicle_mass_kg: float | None = None,
) -> TrainingReport:
    """Train the power model on ``logs``.

    Parameters
    ----------
    logs : sequence of LogInput or (name, bytes | Path)
        Training flights.
    settings : TrainingSettings
    progress : callable, optional
        ``progress(subsystem, iteration, n_iterations, best_cost, best_M, best_m)``.
    validation_logs : sequence, optional
        Held-out flights; without them, flights of ``logs`` are held out in turn
        (:func:`app.core.power_samples.flight_folds`).
    seed : int
        Seed of the ``numpy`` generator: the same seed and logs give the same model.
    vehicle_mass_kg : float, optional
        Take-off mass without payload (kg). With it, every log must say its payload
        (``metadata["payload_kg"]``) and the model takes the payload as an input
        (:class:`app.core.power.MassModel`: trained on the power normalised to the empty
        vehicle, predicting ``((m_0 + payload) / m_0)^1.5`` times it).

    Raises
    ------
    InvalidInput
        No logs, unreadable logs, no in-flight samples, bad settings.
    """
    if not logs:
        raise InvalidInput("give at least one training log", location=("logs",))
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise InvalidInput(f"must be an integer >= 0, got {seed!r}", location=("seed",))
    check_settings(settings)
    items = [x if isinstance(x, LogInput) else LogInput(x[0], x[1]) for x in logs]
    vitems = [x if isinstance(x, LogInput) else LogInput(x[0], x[1]) for x in validation_logs]
    records = [load_log(x) for x in items]
    vrecords = [load_log(x) for x in vitems]
    payloads = _payloads(records, items)
    vpayloads = _payloads(vrecords, vitems)
    mass = _mass_model(vehicle_mass_kg, payloads + vpayloads, [*items, *vitems])
    try:
        samples, selections = power_samples(records)
        validation = None
        if vrecords:
            validation, vsel = power_samples(vrecords, first_flight_id=10_000)
            selections = [*selections, *vsel]
    except ValueError as exc:
        raise InvalidInput(str(exc), location=("logs",)) from None
    if mass is not None:
        # trained on the empty vehicle's power: each flight's by its payload's factor
        samples = normalise_to_empty(samples, [p or 0.0 for p in payloads], mass)
        if validation is not None:
            validation = normalise_to_empty(
                validation, [p or 0.0 for p in vpayloads], mass, first_log_id=10_000
            )
    started = time.perf_counter()
    try:
        model = train_power_model(
            samples, np.random.default_rng(seed), validation=validation,
            settings=settings, progress=progress,
        )  # fmt: skip
    except ValueError as exc:
        raise InvalidInput(f"training failed: {exc}", location=("logs",)) from None
    seconds = time.perf_counter() - started

    def describe(x: LogInput, record: FlightRecord, role: str) -> dict[str, Any]:
        sha, size = _digest(x.data)
        wind = wind_summary(record)
        return {
            "name": x.name,
            "role": role,
            "bytes": size,
            "sha256": sha,
            "window_s": [x.start_s, x.end_s],
            "payload_kg": record.metadata.get("payload_kg"),
            # the model takes ground speed: the wind it was trained in is part of its scope
            "wind": None if wind is None else dataclasses.asdict(wind),
        }

    described = [describe(x, r, "training") for x, r in zip(items, records, strict=True)] + [
        describe(x, r, "validation") for x, r in zip(vitems, vrecords, strict=True)
    ]
    for d, sel in zip(described, selections, strict=True):  # one selection per record
        d["selection"] = dataclasses.asdict(sel)
    provenance = {
        "logs": described,
        "seed": seed,
        "selection_rule": SELECTION_RULE,
        "settings": dataclasses.asdict(settings),
        "trained_at": datetime.now(UTC).isoformat(timespec="seconds"),
        "seconds": seconds,
    }
    training = dict(model.training)
    # The flat keys earlier model files carry, kept for the tools that read them.
    training["logs"] = [x.name for x in items]
    training["validation_logs"] = [x.name for x in vitems]
    training["seed"] = seed
    training["selection_rule"] = SELECTION_RULE
    training["provenance"] = provenance
    model = dataclasses.replace(
        model, training=json_safe(training), mass=mass,
        payload_kg=0.0 if mass is None else mass.default_payload_kg,
    )  # fmt: skip
    return TrainingReport(
        model=model,
        selections=tuple(selections),
        n_samples=len(samples),
        sample_period_s=float(samples.sample_period_s),
        seconds=seconds,
    )
