"""app/core is the functional core: importing all of it must not load the shell's libraries."""

import subprocess
import sys

FORBIDDEN = ("fastapi", "starlette", "sqlalchemy", "mavsdk", "pymavlink", "pyulog", "uvicorn")

SCRIPT = """
import importlib, pkgutil, sys
import app.core
for info in pkgutil.walk_packages(app.core.__path__, "app.core."):
    importlib.import_module(info.name)
print(",".join(sorted(m for m in sys.modules if m.split(".")[0] in {forbidden})))
print(len([m for m in sys.modules if m.startswith("app.core")]))
"""


def test_importing_all_of_app_core_loads_no_web_database_or_vehicle_library():
    out = subprocess.run(
        [sys.executable, "-c", SCRIPT.format(forbidden=set(FORBIDDEN))],
        capture_output=True,
        text=True,
        check=True,
    ).stdout.splitlines()
    assert out[0] == "", f"app.core imported {out[0]}"
    assert int(out[1]) >= 8  # the walk really imported the core modules
