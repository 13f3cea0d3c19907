"""The one NaN/infinity policy for JSON output: :func:`json_safe`.

JSON has no NaN or infinity. Every JSON the project writes (CLI ``--json``, model and
profile files, API responses, live updates) passes through :func:`json_safe`, which
writes a non-finite number as ``null``: "no value" (a mean over no samples, a condition
number that overflowed). Readers never accept NaN back (see :mod:`app.services.documents`).
Pure Python and numpy, so the core's ``to_dict`` methods can use it too.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np


def json_safe(obj: Any) -> Any:
    """``obj`` with every non-finite float replaced by ``None``, ready for ``json.dumps``.

    Tuples become lists and numpy scalars and arrays Python values, so the result passes
    ``json.dumps(..., allow_nan=False)``.

    Raises
    ------
    TypeError
        An object that is not JSON data (a set, a dataclass).
    """
    if obj is None or isinstance(obj, bool | str):
        return obj
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, int):
        return obj
    if isinstance(obj, np.generic):
        return json_safe(obj.item())
    if isinstance(obj, np.ndarray):
        return json_safe(obj.tolist())
    if isinstance(obj, Mapping):
        return {str(k): json_safe(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        # Fast path for the long float lists of saved estimator states (every second per
        # live vehicle): a finite sum means every term is finite.
        if obj and all(type(v) is float for v in obj) and math.isfinite(sum(obj)):
            return list(obj)
        return [json_safe(v) for v in obj]
    raise TypeError(f"not JSON data: {type(obj).__name__}")
