"""Errors raised by the log adapters."""

from __future__ import annotations


class LogError(ValueError):
    """A flight log or record that cannot be read, with what and where.

    The message names the file and, when known, the line and column (CSV) or the
    message/topic (ULog, DataFlash) at fault. The CLI prints it as one line.
    """
