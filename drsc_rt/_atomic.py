"""Atomic output files: every file drsc writes is either the new one, complete, or what was there before.

``atomic_write(path)`` yields a file object open on a temporary name in
``path``'s own folder (``.NAME.XXXXXXXX.tmp``, same file system, so the
rename is atomic). On a clean exit the file is flushed, fsync'd and
``os.replace``'d onto ``path`` (the new file gets the mode a plain ``open``
would give it, or the mode of the file it replaces). On any error the
temporary is removed and ``path`` is left as it was (the previous file, or
none); an ``OSError`` (a full disk: ENOSPC, EDQUOT; EFBIG; permissions; a
failed fsync or rename) becomes one ``OutputError`` line naming the file and
the OS reason, which ``drsc`` reports as ``drsc: error: ...``, exit 2. Any
other exception (KeyboardInterrupt included) is re-raised unchanged after
the clean-up.

Only the file is fsync'd, not its folder: cheap, and enough that a rename
never exposes a file whose data is not yet on disk (after a power cut the
folder may still show the previous version, which is what atomic means
here). Not RT-safe: used after the runs.
"""

from __future__ import annotations

import errno
import os
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from drsc_rt.errors import OutputError

__all__ = ["atomic_write", "os_reason", "output_error"]


def os_reason(exc: OSError) -> str:
    """``No space left on device (ENOSPC)``: the OS's text and the errno name of ``exc``."""
    text = exc.strerror or str(exc) or type(exc).__name__
    name = errno.errorcode.get(exc.errno) if exc.errno is not None else None
    return f"{text} ({name})" if name else text


def output_error(path: Path, exc: OSError, existed: bool) -> OutputError:
    """The one-line OutputError for ``path`` failing with ``exc``; says what is on disk now."""
    kept = "the previous file is left as it was" if existed else "nothing was written"
    return OutputError(f"cannot write {path}: {os_reason(exc)}; {kept}")


def _new_file_mode(path: Path) -> int:
    """The mode ``path`` would get from ``open(path, "w")``: the replaced file's, else 0o666 less the umask."""
    try:
        return os.stat(path).st_mode & 0o7777
    except OSError:
        mask = os.umask(0o022)  # read the umask (os has no getter): set and restore at once
        os.umask(mask)
        return 0o666 & ~mask


def _remove(tmp: str) -> None:
    try:
        os.unlink(tmp)
    except OSError:
        pass  # already gone, or the folder itself vanished: nothing left to clean


@contextmanager
def atomic_write(
    path: str | os.PathLike, mode: str = "w", *, encoding: str | None = "utf-8", newline: str | None = None
) -> Iterator:
    """A file object on a temporary name next to ``path``, renamed onto ``path`` when the block ends cleanly.

    ``mode`` is ``"w"`` (text, ``encoding`` and ``newline`` as for ``open``)
    or ``"wb"``. Raises OutputError (one line) on any OSError; see the module
    docstring for what is left on disk.
    """
    path = Path(path)
    if mode not in ("w", "wb"):
        raise ValueError(f"atomic_write: mode {mode!r}, not 'w' or 'wb'")
    existed = path.exists()
    tmp = None
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
        try:
            os.fchmod(fd, _new_file_mode(path))  # mkstemp makes 0o600
            f = _fdopen(fd, mode, path, encoding=None if "b" in mode else encoding, newline=newline)
        except BaseException:
            os.close(fd)
            raise
        with f:
            yield f
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
        tmp = None
    except OSError as exc:
        raise output_error(path, exc, existed) from None
    finally:
        if tmp is not None:
            _remove(tmp)


def _fdopen(fd: int, mode: str, path: Path, **kwargs):
    """``os.fdopen`` of the temporary for ``path``; a seam for the tests, which make it fail part-way (a full disk)."""
    return os.fdopen(fd, mode, **kwargs)
