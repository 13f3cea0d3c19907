"""Where the files that are not Python live: the Alembic migrations and the dashboard."""

from __future__ import annotations

from pathlib import Path

_APP = Path(__file__).resolve().parent


def bundled_dir(name: str) -> Path:
    """``migrations`` or ``frontend``: inside the installed package (``app/_bundled/NAME``,
    put there by the wheel build, ``setup.py``), else beside ``app/`` in a checkout.

    Raises
    ------
    FileNotFoundError
        Neither exists: a broken installation, said at start-up rather than as a 404.
    """
    for candidate in (_APP / "_bundled" / name, _APP.parent / name):
        if candidate.is_dir():
            return candidate
    raise FileNotFoundError(
        f"FlightMargin's {name}/ is neither in the installed package ({_APP / '_bundled'}) nor "
        f"beside it ({_APP.parent}): reinstall the package"
    )
