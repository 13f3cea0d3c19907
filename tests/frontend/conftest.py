"""Browser tests: the real server and real headless Chromium, nothing mocked.

* ``server``: ``uvicorn --factory app.api.app:create_app`` in a subprocess, on a socket this
  process bound to 127.0.0.1 port 0 and hands over with ``--fd`` (no port race), with its
  SQLite database and data directory in a temporary directory.
* ``browser``: Debian's ``/usr/bin/chromium`` driven by Playwright's Python API (never
  ``playwright install``). Under ``CI=true`` a missing Chromium or Playwright fails the
  tests; elsewhere it skips them.
* ``page``: a 1280x800 page that records uncaught exceptions; a test fails if the page threw.

Screenshots go to ``artifacts/screenshots/`` (gitignored). With
``FLIGHTMARGIN_DOC_SCREENSHOTS=1`` the ones the README shows are also written to
``docs/screenshots/``.
"""

from __future__ import annotations

import os
import shutil
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest

REPO = Path(__file__).resolve().parents[2]
CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = [
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
]
ARTIFACTS = REPO / "artifacts" / "screenshots"
DOC_SCREENSHOTS = REPO / "docs" / "screenshots"


def _missing(why: str) -> None:
    if os.environ.get("CI", "").lower() == "true":
        pytest.fail(f"{why} (required under CI=true)")
    pytest.skip(why)


class Server:
    """A running server: ``url``, an ``httpx.Client`` on it as ``api``, and its log."""

    def __init__(self, url: str, proc: subprocess.Popen[bytes], log_path: Path) -> None:
        self.url = url
        self.proc = proc
        self.log_path = log_path
        self.api = httpx.Client(base_url=url, timeout=30.0)

    def log(self) -> str:
        return self.log_path.read_text(errors="replace")[-8000:]

    def vehicle_id(self, name: str = "paper-hexarotor") -> int:
        rows = self.api.get("/api/vehicles").raise_for_status().json()
        return int(next(v["id"] for v in rows if v["name"] == name))


@pytest.fixture(scope="session")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    data = tmp_path_factory.mktemp("server-data")
    log_path = data / "server.log"
    sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    sock.bind(("127.0.0.1", 0))
    sock.listen(128)
    port = sock.getsockname()[1]
    env = {
        **os.environ,
        "DATABASE_URL": f"sqlite:///{data / 'flightmargin.db'}",
        "FLIGHTMARGIN_DATA_DIR": str(data),
        "FLIGHTMARGIN_API_TOKEN": "",
        "REDIS_URL": "",
        "PYTHONUNBUFFERED": "1",
    }
    cmd = [sys.executable, "-m", "uvicorn", "--factory", "app.api.app:create_app"]
    cmd += ["--fd", str(sock.fileno()), "--log-level", "warning", "--no-access-log"]
    with log_path.open("wb") as log:
        proc = subprocess.Popen(
            cmd, cwd=REPO, env=env, stdout=log, stderr=subprocess.STDOUT, pass_fds=[sock.fileno()]
        )
    sock.close()  # the child holds its own copy
    srv = Server(f"http://127.0.0.1:{port}", proc, log_path)
    try:
        deadline = time.monotonic() + 90.0
        while True:
            if proc.poll() is not None:
                pytest.fail(f"server exited with {proc.returncode}:\n{srv.log()}")
            try:
                if srv.api.get("/api/health", timeout=2.0).status_code == 200:
                    break
            except httpx.HTTPError:
                pass
            if time.monotonic() > deadline:
                pytest.fail(f"server not healthy within 90 s:\n{srv.log()}")
            time.sleep(0.2)
        yield srv
    finally:
        srv.api.close()
        proc.terminate()
        try:
            proc.wait(15)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5)


@pytest.fixture(scope="module")
def browser() -> Iterator[Any]:
    # Module scope: Playwright's sync API keeps an event loop running in the main thread
    # while it is open, and the live tests that follow call asyncio.run().
    if not Path(CHROMIUM).exists():
        _missing(f"{CHROMIUM} not found (apt-get install -y chromium)")
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        _missing("playwright is not installed (pip install -e '.[dev]')")
    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS, headless=True)
        try:
            yield b
        finally:
            b.close()


class PageErrors(list[str]):
    pass


@pytest.fixture
def page(browser: Any, server: Server) -> Iterator[Any]:
    context = browser.new_context(viewport={"width": 1280, "height": 800}, base_url=server.url)
    pg = context.new_page()
    errors = PageErrors()
    pg.on("pageerror", lambda exc: errors.append(str(exc)))
    pg.errors = errors
    pg.set_default_timeout(20_000)
    try:
        yield pg
    finally:
        context.close()
    assert not errors, f"the page threw: {errors}\nserver log:\n{server.log()}"


def screenshot(page: Any, name: str, *, doc: bool = False, full_page: bool = False) -> Path:
    """Save ``artifacts/screenshots/NAME.png`` (and ``docs/screenshots/`` when asked)."""
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    path = ARTIFACTS / f"{name}.png"
    page.screenshot(path=str(path), full_page=full_page)
    if doc and os.environ.get("FLIGHTMARGIN_DOC_SCREENSHOTS") == "1":
        DOC_SCREENSHOTS.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(path, DOC_SCREENSHOTS / f"{name}.png")
    return path
