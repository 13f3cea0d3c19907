"""Write requirements.lock: every package the runtime needs (not the dev tools), pinned to
the versions installed in this environment. The Docker image installs exactly these.

    .venv/bin/python scripts/lock.py   # after `make test` has installed a tested set
"""

from __future__ import annotations

import re
import sys
from importlib import metadata
from pathlib import Path

from packaging.markers import default_environment
from packaging.requirements import Requirement

ROOT = Path(__file__).resolve().parents[1]


def _closure(root: str) -> dict[str, str]:
    env = default_environment()
    seen: dict[str, str] = {}
    todo: list[tuple[str, frozenset[str]]] = [(root, frozenset())]
    while todo:
        name, extras = todo.pop()
        dist = metadata.distribution(name)
        key = re.sub(r"[-_.]+", "-", dist.metadata["Name"]).lower()
        if key in seen and not extras:
            continue
        seen[key] = dist.version
        for line in dist.requires or []:
            req = Requirement(line)
            if req.marker is not None and not any(
                req.marker.evaluate({**env, "extra": e}) for e in (extras or {""})
            ):
                continue
            todo.append((req.name, frozenset(req.extras)))
    return seen


def main() -> int:
    pins = _closure("flightmargin")
    pins.pop("flightmargin")
    lines = [f"{name}=={version}" for name, version in sorted(pins.items())]
    header = "# Runtime dependencies, pinned by scripts/lock.py; the image installs these.\n"
    (ROOT / "requirements.lock").write_text(header + "\n".join(lines) + "\n")
    print(f"requirements.lock: {len(lines)} packages")
    return 0


if __name__ == "__main__":
    sys.exit(main())
