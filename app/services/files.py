"""Writing outputs: atomically, or not at all.

:func:`atomic_output` yields a temporary path in the target's directory; when the block
ends without an error the file is flushed to disk and renamed over the target in one
step, otherwise it is removed. A failed write (disk full, an exception half-way) leaves
no partial file and keeps an older file intact.

The target's nature is respected: a symbolic link is followed (the file it points at is
replaced, the link stays a link); a device, FIFO or socket (``/dev/null``, a named pipe,
``/dev/stdout``) is written in place, since it cannot be renamed over; a directory is
refused.
"""

from __future__ import annotations

import contextlib
import os
import stat
import tempfile
from collections.abc import Iterator
from pathlib import Path

from app.services.errors import InvalidInput


def _describe(exc: OSError) -> str:
    return exc.strerror or str(exc)


def resolve_output(path: str | Path, *, label: str = "") -> tuple[Path, bool]:
    """``(where to write, whether it can be replaced atomically)`` for ``path``.

    Raises
    ------
    InvalidInput
        A directory, or a missing parent directory.
    """
    p = Path(path)
    where = label or str(p)
    real = Path(os.path.realpath(p)) if p.is_symlink() else p
    try:
        st = os.stat(real)
    except FileNotFoundError:
        st = None
    except OSError as exc:
        raise InvalidInput(f"cannot use it: {_describe(exc)}", location=(where,)) from None
    if st is not None and stat.S_ISDIR(st.st_mode):
        raise InvalidInput("is a directory; give a file to write", location=(where,))
    if st is not None and not stat.S_ISREG(st.st_mode):
        return real, False  # device, FIFO, socket: write in place
    parent = real.parent
    if not parent.is_dir():
        raise InvalidInput(
            f"cannot write in {parent}: the directory {parent} does not exist",
            location=(where,),
        )
    return real, True


def check_writable(path: str | Path, *, label: str = "") -> None:
    """Fail now, not after minutes of work, if ``path`` cannot be written."""
    real, atomic = resolve_output(path, label=label)
    where = label or str(path)
    if not atomic:
        return
    try:
        # os.access says yes to root everywhere (even /proc): try creating a file instead
        fd, probe = tempfile.mkstemp(dir=real.parent, prefix=".flightmargin-", suffix=".tmp")
    except OSError as exc:
        raise InvalidInput(
            f"cannot create files in {real.parent} ({_describe(exc)})", location=(where,)
        ) from None
    os.close(fd)
    os.unlink(probe)
    if real.exists() and not os.access(real, os.W_OK):
        raise InvalidInput("the file exists and is not writable", location=(where,))


@contextlib.contextmanager
def atomic_output(path: str | Path, *, label: str = "") -> Iterator[Path]:
    """Yield a temporary path to write; on success it replaces ``path`` atomically.

    Parameters
    ----------
    path : str or Path
        The output.
    label : str
        How the output is named in messages (``--out v.json``).
    """
    real, atomic = resolve_output(path, label=label)
    where = label or str(path)
    if not atomic:
        yield real
        return
    try:
        fd, tmp_name = tempfile.mkstemp(dir=real.parent, prefix=f".{real.name}.", suffix=".tmp")
    except OSError as exc:
        raise InvalidInput(
            f"cannot write in {real.parent}: {_describe(exc)}", location=(where,)
        ) from None
    os.close(fd)
    tmp = Path(tmp_name)
    try:
        yield tmp
        with open(tmp, "rb+") as fh:
            os.fsync(fh.fileno())
        mode = 0o666 & ~_umask()
        if real.exists():
            mode = stat.S_IMODE(os.stat(real).st_mode)
        os.chmod(tmp, mode)  # mkstemp makes 0600; keep the old file's mode or the usual one
        os.replace(tmp, real)
    except OSError as exc:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise InvalidInput(f"cannot write: {_describe(exc)}", location=(where,)) from None
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def write_atomic(path: str | Path, data: str | bytes, *, label: str = "") -> None:
    """Write ``data`` (text is UTF-8) to ``path`` with :func:`atomic_output`."""
    raw = data.encode("utf-8") if isinstance(data, str) else data
    with atomic_output(path, label=label) as tmp:
        with open(tmp, "wb") as fh:
            fh.write(raw)
