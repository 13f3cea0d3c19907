"""The ``flightmargin`` command line: thin shells over :mod:`app.services`.

Each sub-command lives in its own module of this package and exposes
``register(subparsers)``, which adds its parser and sets ``func`` to a callable
``func(args) -> int`` (the exit status). Modules are discovered, so adding a command
means adding a module; the command ``fit-battery`` lives in ``fit_battery.py``. Only the
module of the command being run is imported (``--help`` imports them all), and modules
import their heavy dependencies inside ``run``, so ``flightmargin evaluate`` does not pay
for scipy.

Exit status:

* 0 success (for ``evaluate``: GO, the mission is feasible);
* 1 a negative answer (``evaluate``: NO-GO);
* 2 bad input, with one line on stderr naming the file, item and field (or the flag);
* 3 an internal error (a bug): one line on stderr, the traceback with
  ``FLIGHTMARGIN_DEBUG=1``;
* 130 interrupted.

A closed stdout (``flightmargin evaluate --json m.plan | head -c 10``) does not change
the answer: output goes through :func:`emit`, which drops what cannot be written. A stdout
that cannot take the output (a full disk) is exit 2 with one line, never 0 with half a file.
"""

from __future__ import annotations

import argparse
import importlib
import os
import pkgutil
import sys
import traceback
from collections.abc import Mapping, Sequence
from typing import Any

EXIT_OK = 0
EXIT_NO_GO = 1
EXIT_BAD_INPUT = 2
EXIT_INTERNAL = 3
EXIT_INTERRUPTED = 130


class UserError(Exception):
    """Bad input from the user: printed as one line on stderr, exit status 2."""


_stdout_closed = False


def _drop_stdout() -> None:
    """After a broken pipe: send further output (and the interpreter's flush) nowhere."""
    global _stdout_closed
    _stdout_closed = True
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
    except (OSError, ValueError):
        pass


def emit(text: str) -> None:
    """Write ``text`` to stdout in one call, ending with a newline if it lacks one.

    Encoding first and writing once keeps ``--json`` to one write even with
    ``PYTHONUNBUFFERED=1``. A reader that went away (BrokenPipeError) is not an error of
    the command: the rest of the output is dropped and the exit status stands.
    """
    if _stdout_closed:
        return
    if not text.endswith("\n"):
        text += "\n"
    try:
        buffer = getattr(sys.stdout, "buffer", None)
        if buffer is not None:
            sys.stdout.flush()
            buffer.write(text.encode(sys.stdout.encoding or "utf-8", errors="replace"))
            buffer.flush()
        else:  # a StringIO under test
            sys.stdout.write(text)
            sys.stdout.flush()
    except BrokenPipeError:
        _drop_stdout()
    except OSError as exc:  # a full disk (ENOSPC), a quota, an I/O error: not a GO
        raise OutputError(exc) from None


class OutputError(UserError):
    """stdout could not take the whole output (exit 2: for ``evaluate`` 0 would mean GO)."""

    def __init__(self, exc: OSError) -> None:
        super().__init__(
            f"cannot write the output to stdout ({exc.strerror or exc}): what was written is "
            "incomplete and must not be used"
        )


def _flush_stdout() -> None:
    """The last buffered output (``print``) is written before the exit status is given."""
    if _stdout_closed:
        return
    try:
        sys.stdout.flush()
    except BrokenPipeError:
        _drop_stdout()
    except OSError as exc:
        raise OutputError(exc) from None


MAX_INDENT = 8


def add_json_flags(parser: argparse.ArgumentParser, help_text: str) -> None:
    """``--json`` (compact: one line) and ``--indent N`` (the same JSON, indented for people)."""
    parser.add_argument("--json", action="store_true", help=help_text)
    parser.add_argument(
        "--indent",
        type=int,
        choices=range(1, MAX_INDENT + 1),
        metavar="N",
        default=None,
        help=f"with --json: indent by N spaces (1-{MAX_INDENT}; default compact)",
    )


def _plain(value: Any) -> Any:
    """What pydantic-core cannot encode itself: numpy arrays and scalars."""
    import numpy as np

    if isinstance(value, np.ndarray | np.generic):
        return value.tolist()
    raise TypeError(f"not JSON data: {type(value).__name__}")


def emit_json(obj: Any, *, indent: int | None = None) -> None:
    """``obj`` as JSON, compact unless ``indent``, written once: encoded in one pass by
    pydantic-core (NaN and infinity as null, the project's one rule, never NaN literals);
    the report is already JSON data, so no second walk in Python."""
    import pydantic_core

    text = pydantic_core.to_json(obj, indent=indent, inf_nan_mode="null", fallback=_plain)
    emit(text.decode())


def save_figure(fig: Any, path: str, *, flag: str = "--plot") -> None:
    """Write a matplotlib figure as PNG atomically and close it."""
    import matplotlib.pyplot as plt

    from app.services.files import atomic_output

    fig.tight_layout()
    try:
        with atomic_output(path, label=f"{flag} {path}") as tmp:
            fig.savefig(tmp, dpi=110, format="png")
    finally:
        plt.close(fig)


def check_png_path(path: str, flag: str = "--plot") -> None:
    """matplotlib would quietly write DIR.png for a directory, or guess a format."""
    if os.path.isdir(path):
        raise UserError(f"{flag} {path}: is a directory; give a .png file to write")
    if not path.lower().endswith(".png"):
        raise UserError(f"{flag} {path}: the plot is a PNG; the name must end in .png")


def format_service_error(exc: Any, flags: Mapping[str, str]) -> str:
    """A ServiceError in the CLI's words: a parameter location becomes its flag."""
    loc = list(exc.location)
    if loc and loc[0] in flags:
        head = flags[loc[0]]
        rest = loc[1:]
        return f"{head}, {', '.join(rest)}: {exc.message}" if rest else f"{head} {exc.message}"
    return str(exc)


def _modules() -> list[str]:
    return sorted(i.name for i in pkgutil.iter_modules(__path__) if not i.name.startswith("_"))


def build_parser(argv: Sequence[str] | None = None) -> argparse.ArgumentParser:
    """The parser; with ``argv`` naming a command, only that command's module is imported."""
    parser = argparse.ArgumentParser(
        prog="flightmargin",
        description="Energy and flight-time margin for multirotor missions.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    names = _modules()
    wanted = None
    if argv:
        first = next((a for a in argv if not a.startswith("-")), None)
        if first is not None and first.replace("-", "_") in names:
            wanted = first.replace("-", "_")
    for name in [wanted] if wanted else names:
        module = importlib.import_module(f"{__name__}.{name}")
        register = getattr(module, "register", None)
        if register is not None:
            register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser(argv)
    args = parser.parse_args(argv)
    from app.services.errors import ServiceError

    name = f"flightmargin {args.command}"
    try:
        status: int = args.func(args)
        _flush_stdout()
    except UserError as exc:
        print(f"{name}: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except ServiceError as exc:
        text = format_service_error(exc, getattr(args, "flags", {}))
        print(f"{name}: error: {text}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except BrokenPipeError:
        # A reader that went away before the command finished: not bad input.
        _drop_stdout()
        return EXIT_OK
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except Exception as exc:
        from app.core.mission.parse import MissionError
        from app.logs.errors import LogError

        if isinstance(exc, MissionError | LogError):  # domain errors of the adapters
            print(f"{name}: error: {exc}", file=sys.stderr)
            return EXIT_BAD_INPUT
        if isinstance(exc, OSError) and exc.filename is not None:
            print(f"{name}: error: {exc.filename}: {exc.strerror or exc}", file=sys.stderr)
            return EXIT_BAD_INPUT
        print(
            f"{name}: internal error: {type(exc).__name__}: {exc} (a bug: please report it; "
            "FLIGHTMARGIN_DEBUG=1 shows the traceback)",
            file=sys.stderr,
        )
        if os.environ.get("FLIGHTMARGIN_DEBUG"):
            traceback.print_exc()
        return EXIT_INTERNAL
    return status


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
