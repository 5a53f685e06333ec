"""SIGINT and SIGTERM as exceptions, so ``drsc simulate`` and ``drsc reproduce`` can still write their summary.

Python raises KeyboardInterrupt for SIGINT but dies silently on SIGTERM;
inside ``sigterm_raises()`` SIGTERM raises ``Terminated``, a
KeyboardInterrupt whose ``signame`` is ``"SIGTERM"``, so one ``except
KeyboardInterrupt`` sees both and ``signal_name`` tells them apart.
(hil/run.py turns both into a stop request at the next cycle boundary
instead, and hil/cli.py has its own SIGTERM exception outside the run,
which carries the same ``signame``.) Not RT-safe.
"""

from __future__ import annotations

import signal
import threading
from contextlib import contextmanager

__all__ = ["Terminated", "sigterm_raises", "signal_name", "exit_status", "EXIT_SIGINT", "EXIT_SIGTERM"]

EXIT_SIGINT = 128 + signal.SIGINT  # 130, the shell's convention for "killed by signal N"
EXIT_SIGTERM = 128 + signal.SIGTERM  # 143


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised where Ctrl-C raises KeyboardInterrupt."""

    signame = "SIGTERM"


def signal_name(exc: BaseException) -> str | None:
    """``"SIGINT"`` / ``"SIGTERM"`` for an interruption (its ``signame``, KeyboardInterrupt: SIGINT), else None."""
    name = getattr(exc, "signame", None)
    if name is not None:
        return name
    return "SIGINT" if isinstance(exc, KeyboardInterrupt) else None


def exit_status(exc: BaseException) -> int:
    """130 for SIGINT, 143 for SIGTERM."""
    return EXIT_SIGTERM if signal_name(exc) == "SIGTERM" else EXIT_SIGINT


def _raise_terminated(signum, frame):
    raise Terminated


@contextmanager
def sigterm_raises():
    """SIGTERM raises ``Terminated`` inside the block (main thread only; elsewhere nothing changes)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGTERM, _raise_terminated)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)
