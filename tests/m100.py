"""Where the shared DJI Matrice 100 flights are (``../shared`` beside the repository, as CI has it).

The data set: Rodrigues et al., *Data Collected with Package Delivery Quadcopter Drone*,
Carnegie Mellon University (2020), doi:10.1184/R1/12683453; article: *In-flight positional and
energy use data set of a DJI Matrice 100 quadcopter for small package delivery*, Scientific
Data 8, 155 (2021). CC BY 4.0.
"""

from __future__ import annotations

from pathlib import Path

from tests.servers import missing

REPO = Path(__file__).resolve().parents[1]
M100_DIR = REPO.parent / "shared" / "data" / "flights" / "cmu-m100"


def m100_file(flight: int | str) -> Path:
    """``<flight>.csv.gz`` of the shared data set (skips, or fails under CI, when absent)."""
    path = M100_DIR / f"{flight}.csv.gz"
    if not path.is_file():
        missing(f"the shared M100 flights are not at {M100_DIR}")
    return path
