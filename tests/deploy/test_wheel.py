"""The package as a deployment gets it: a wheel built from the checkout, installed in a
clean virtual environment, run from a directory that is not the checkout. ``pip install .``
once installed only ``app/``, and the server looked for ``migrations/`` and ``frontend/``
beside the installed package (``CommandError: Path doesn't exist``): the image could not
start. The third-party packages come from the test environment's site-packages (added as
a path only, so its editable finder for ``app`` is not loaded): the wheel is the one
FlightMargin there."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import sysconfig
import time
import venv
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest

from tests.servers import free_port

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def installed(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Path]:
    """The ``bin/`` of a clean venv holding the wheel built from this checkout."""
    base = tmp_path_factory.mktemp("wheel")
    # built from a copy of what the Dockerfile copies: the build leaves nothing in the
    # checkout, and pip runs away from it (its egg-info would read as "already installed")
    source = base / "src"
    source.mkdir()
    for name in ("pyproject.toml", "setup.py", "README.md"):
        shutil.copy2(ROOT / name, source / name)
    for name in ("app", "migrations", "frontend"):
        shutil.copytree(ROOT / name, source / name,
                        ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))  # fmt: skip
    wheels = base / "dist"
    clean_env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    build = subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "--quiet", "-w", str(wheels),
         str(source)],
        cwd=base, env=clean_env, capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert build.returncode == 0, build.stderr[-3000:]
    (wheel,) = wheels.glob("flightmargin-*.whl")
    env_dir = base / "venv"
    venv.EnvBuilder(with_pip=False).create(env_dir)
    python = env_dir / "bin" / "python"
    purelib = subprocess.run(
        [str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
        capture_output=True, text=True, check=True,
    ).stdout.strip()  # fmt: skip
    install = subprocess.run(
        [sys.executable, "-m", "pip", "--python", str(python), "install", "--no-deps",
         "--no-index", "--quiet", str(wheel)],
        cwd=base, env=clean_env, capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert install.returncode == 0, install.stderr[-3000:]
    # only now: with the test environment visible, pip would take it as already installed
    Path(purelib, "deps.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    yield env_dir / "bin"


def _env(tmp: Path) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "DATABASE_URL")}
    return {**env, "DATABASE_URL": f"sqlite:///{tmp / 'fm.db'}", "REDIS_URL": "",
            "FLIGHTMARGIN_API_TOKEN": "", "FLIGHTMARGIN_DATA_DIR": str(tmp)}  # fmt: skip


def test_the_installed_package_is_the_wheel_with_its_data(installed: Path, tmp_path: Path) -> None:
    out = subprocess.run(
        [str(installed / "python"), "-c",
         "import app, app.paths as p; print(app.__file__); print(p.bundled_dir('migrations'));"
         "print(p.bundled_dir('frontend'))"],
        cwd=tmp_path, env=_env(tmp_path), capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert out.returncode == 0, out.stderr
    package, migrations, frontend = out.stdout.split()
    assert not package.startswith(str(ROOT)), "app was imported from the checkout"
    assert migrations.endswith("app/_bundled/migrations")
    assert frontend.endswith("app/_bundled/frontend")
    assert (Path(frontend) / "index.html").is_file()


def test_db_upgrade_then_serve_from_the_installed_package(installed: Path, tmp_path: Path) -> None:
    env = _env(tmp_path)
    upgrade = subprocess.run(
        [str(installed / "flightmargin"), "db", "upgrade"],
        cwd=tmp_path, env=env, capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert upgrade.returncode == 0, upgrade.stderr
    assert "at revision" in upgrade.stdout
    port = free_port()
    log = (tmp_path / "serve.log").open("wb")
    server = subprocess.Popen(
        [str(installed / "flightmargin"), "serve", "--host", "127.0.0.1", "--port", str(port),
         "--log-level", "warning"],
        cwd=tmp_path, env=env, stdout=log, stderr=subprocess.STDOUT,
    )  # fmt: skip
    base = f"http://127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + 60
        while True:
            assert server.poll() is None, (tmp_path / "serve.log").read_text()[-3000:]
            try:
                if httpx.get(base + "/api/health", timeout=2).status_code == 200:
                    break
            except httpx.HTTPError:
                pass
            assert time.monotonic() < deadline, "the installed server never became healthy"
            time.sleep(0.2)
        page = httpx.get(base + "/", timeout=10)
        assert page.status_code == 200 and "<html" in page.text.lower()
        docs = httpx.get(base + "/docs", timeout=10).text
        # the documentation pages load their scripts from this server, not a CDN
        assert "/vendor/swagger-ui/swagger-ui-bundle.js" in docs and "cdn" not in docs.lower()
        for asset in (
            "/vendor/swagger-ui/swagger-ui-bundle.js",
            "/vendor/redoc/redoc.standalone.js",
        ):
            assert httpx.get(base + asset, timeout=10).status_code == 200, asset
        redoc = httpx.get(base + "/redoc", timeout=10).text
        assert "/vendor/redoc/redoc.standalone.js" in redoc and "fonts.googleapis" not in redoc
    finally:
        server.terminate()
        server.wait(timeout=20)
        log.close()
