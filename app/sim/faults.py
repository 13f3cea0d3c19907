"""Faults injected at a time, parsed from ``KIND=VALUE@TIME`` (e.g. ``rotor-efficiency=0.85@120``).

Kinds (persistent from their time on, except the dropout):

* ``rotor-efficiency=ETA``: rotor 1 keeps only ETA of its thrust per blade loading and
  needs 1/ETA of the aerodynamic power (a chipped or loose propeller).
* ``payload=KG``: extra mass picked up (KG added to the take-off mass).
* ``wind=FACTOR``: mean wind and gusts multiplied by FACTOR.
* ``cell-resistance=FACTOR``: cell 1 of the pack gets FACTOR times its resistances.
* ``dropout=SECONDS``: the telemetry link goes silent for SECONDS, then returns (the
  vehicle flies on; logged samples in the gap are marked invalid).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

FAULT_KINDS = ("rotor-efficiency", "payload", "wind", "cell-resistance", "dropout")


@dataclass(frozen=True)
class Fault:
    kind: str
    value: float
    time_s: float

    def __post_init__(self) -> None:
        if self.kind not in FAULT_KINDS:
            raise ValueError(f"unknown fault {self.kind!r}; known: {', '.join(FAULT_KINDS)}")
        if not (math.isfinite(self.value) and math.isfinite(self.time_s)) or self.time_s < 0:
            raise ValueError(f"fault {self.kind}: value and time must be finite, time >= 0")
        if self.kind == "rotor-efficiency" and not 0.2 <= self.value <= 1.0:
            raise ValueError("rotor-efficiency must be between 0.2 and 1")
        if self.kind in ("wind", "cell-resistance") and self.value <= 0:
            raise ValueError(f"{self.kind} factor must be positive")
        if self.kind in ("payload", "dropout") and self.value < 0:
            raise ValueError(f"{self.kind} must be >= 0")


def parse_fault(text: str) -> Fault:
    """Parse ``KIND=VALUE@TIME`` (``@TIME`` optional, default 0 s).

    Raises
    ------
    ValueError
        Saying what is wrong with the text.
    """
    spec = text.strip()
    if "=" not in spec:
        raise ValueError(
            f"fault {text!r}: expected KIND=VALUE@TIME, e.g. rotor-efficiency=0.85@120"
        )
    kind, rest = spec.split("=", 1)
    value_s, _, time_s = rest.partition("@")
    try:
        value = float(value_s)
        t = float(time_s) if time_s else 0.0
    except ValueError:
        raise ValueError(f"fault {text!r}: value and time must be numbers") from None
    try:
        return Fault(kind.strip(), value, t)
    except ValueError as exc:
        raise ValueError(f"fault {text!r}: {exc}") from None
