"""The nesting guard that runs before every JSON parse, against the depth of the parsed
object, on random documents whose strings hold brackets, quotes and backslashes."""

from __future__ import annotations

import json
from typing import Any

import numpy as np

from app.services.documents import json_depth


def _depth(obj: Any) -> int:
    if isinstance(obj, list):
        return 1 + max((_depth(v) for v in obj), default=0)
    if isinstance(obj, dict):
        return 1 + max((_depth(v) for v in obj.values()), default=0)
    return 0


def _random_json(rng: np.random.Generator, level: int) -> Any:
    r = rng.random()
    if level > 8 or r < 0.3:
        text = "".join(rng.choice(list('[]{}"\\ab'), size=int(rng.integers(0, 7))))
        return [1, 2.5, None, True, text][int(rng.integers(5))]
    n = int(rng.integers(0, 4))
    if r < 0.65:
        return [_random_json(rng, level + 1) for _ in range(n)]
    keys = ("".join(rng.choice(list('[]{}"\\k'), size=int(rng.integers(0, 5)))) for _ in range(n))
    return {k: _random_json(rng, level + 1) for k in keys}


def test_depth_of_random_documents_with_brackets_in_strings() -> None:
    rng = np.random.default_rng(7)
    for k in range(2000):
        obj = _random_json(rng, 0)
        raw = json.dumps(obj, ensure_ascii=bool(k % 2)).encode()
        assert json_depth(raw) == _depth(obj), raw


def test_depth_of_edge_cases() -> None:
    assert json_depth(b"") == 0 and json_depth(b"42") == 0
    assert json_depth(b'"[[[["') == 0
    assert json_depth(b'{"a\\"[": [1, [2]]}') == 3  # an escaped quote does not end the key
    assert json_depth(b'["\\\\", [[]]]') == 3  # an escaped backslash does not escape the quote
    assert json_depth(b"[" * 100_000) == 100_000
