"""Real PostgreSQL and Redis servers for the tests, started on 127.0.0.1 on free ports.

Debian's binaries (``scripts/test-deps.sh`` installs them): PostgreSQL 15 from
``/usr/lib/postgresql/*/bin`` and ``/usr/bin/redis-server``. PostgreSQL refuses to run as
root, so as root its commands run as the ``postgres`` user (``runuser``) in a temporary
directory owned by it. Each server is the test session's own (fresh data directory, no
persistence) and is stopped when the session ends.

When a binary is missing, a test that needs it FAILS under ``CI=true`` and is skipped with
the reason otherwise (a developer's machine without the servers).
"""

from __future__ import annotations

import contextlib
import glob
import os
import shutil
import socket
import subprocess
import tempfile
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def missing(what: str) -> None:
    """Fail under CI, skip elsewhere, saying what is missing."""
    msg = f"{what} (install with: bash scripts/test-deps.sh)"
    if os.environ.get("CI", "").lower() in ("1", "true", "yes"):
        pytest.fail(f"CI=true and {msg}", pytrace=False)
    pytest.skip(msg)


def _pg_bin(name: str) -> str | None:
    hits = sorted(glob.glob(f"/usr/lib/postgresql/*/bin/{name}"))
    return hits[-1] if hits else shutil.which(name)


@dataclass
class PostgresServer:
    port: int
    root: Path
    prefix: list[str]
    pg_ctl: str
    process_started: bool = False

    def url(self, database: str = "postgres") -> str:
        return f"postgresql+psycopg://postgres@127.0.0.1:{self.port}/{database}"

    def create_database(self, name: str) -> str:
        """A new empty database; returns its SQLAlchemy URL."""
        import psycopg

        with psycopg.connect(
            f"host=127.0.0.1 port={self.port} user=postgres dbname=postgres", autocommit=True
        ) as conn:
            conn.execute(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)')
            conn.execute(f'CREATE DATABASE "{name}"')
        return self.url(name)

    def stop(self) -> None:
        subprocess.run(
            [*self.prefix, self.pg_ctl, "-D", str(self.root / "data"), "-m", "immediate", "stop"],
            capture_output=True,
            timeout=60,
            check=False,
        )
        shutil.rmtree(self.root, ignore_errors=True)


def start_postgres() -> PostgresServer:
    initdb, pg_ctl = _pg_bin("initdb"), _pg_bin("pg_ctl")
    if initdb is None or pg_ctl is None:
        missing("PostgreSQL server binaries (initdb, pg_ctl) are not installed")
    assert initdb is not None and pg_ctl is not None
    root = Path(tempfile.mkdtemp(prefix="flightmargin-pg-"))
    prefix: list[str] = []
    if os.geteuid() == 0:
        runuser = shutil.which("runuser")
        if runuser is None:
            missing("runuser is needed to run PostgreSQL as the postgres user")
        prefix = [str(runuser), "-u", "postgres", "--"]
        shutil.chown(root, user="postgres", group="postgres")
    root.chmod(0o700)
    data = root / "data"
    subprocess.run(
        [*prefix, initdb, "-D", str(data), "-U", "postgres", "--auth=trust", "-E", "UTF8",
         "--no-sync"],
        capture_output=True, check=True, timeout=120,
    )  # fmt: skip
    last_error = ""
    for _attempt in range(5):
        port = free_port()
        opts = (
            f"-c listen_addresses=127.0.0.1 -p {port} -k {root} -c fsync=off "
            "-c synchronous_commit=off -c full_page_writes=off -c max_connections=100"
        )
        proc = subprocess.run(
            [*prefix, pg_ctl, "-D", str(data), "-l", str(root / "log"), "-o", opts, "-w",
             "-t", "60", "start"],
            capture_output=True, text=True, timeout=90, check=False,
        )  # fmt: skip
        if proc.returncode == 0:
            return PostgresServer(port=port, root=root, prefix=prefix, pg_ctl=pg_ctl)
        last_error = proc.stderr + (root / "log").read_text(errors="replace")[-2000:]
    shutil.rmtree(root, ignore_errors=True)
    raise RuntimeError(f"PostgreSQL did not start: {last_error}")


@dataclass
class RedisServer:
    port: int
    process: subprocess.Popen[bytes]

    @property
    def url(self) -> str:
        return f"redis://127.0.0.1:{self.port}/0"

    def stop(self) -> None:
        self.process.terminate()
        try:
            self.process.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.process.kill()
            self.process.wait(timeout=10)


def start_redis() -> RedisServer:
    binary = shutil.which("redis-server") or (
        "/usr/bin/redis-server" if os.path.exists("/usr/bin/redis-server") else None
    )
    if binary is None:
        missing("redis-server is not installed")
    assert binary is not None
    for _attempt in range(5):
        port = free_port()
        process = subprocess.Popen(
            [binary, "--bind", "127.0.0.1", "--port", str(port), "--save", "",
             "--appendonly", "no", "--protected-mode", "yes", "--daemonize", "no"],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        )  # fmt: skip
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline and process.poll() is None:
            with contextlib.suppress(OSError), socket.create_connection(("127.0.0.1", port), 0.5):
                return RedisServer(port=port, process=process)
            time.sleep(0.05)
        if process.poll() is None:
            process.kill()
        process.wait()
    raise RuntimeError("redis-server did not start")


@pytest.fixture(scope="session")
def postgres_server() -> Iterator[PostgresServer]:
    server = start_postgres()
    try:
        yield server
    finally:
        server.stop()


@pytest.fixture(scope="session")
def redis_server() -> Iterator[RedisServer]:
    server = start_redis()
    try:
        yield server
    finally:
        server.stop()
