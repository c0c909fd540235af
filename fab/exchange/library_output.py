"""What the file-reading libraries say, as one line each and never as a traceback.

trimesh, PIL, pydicom, nibabel and tifffile report trouble three ways: by raising (with messages
that may span lines), by logging (trimesh logs some failures *with their traceback* and carries
on), and by Python warnings. Readers in :mod:`fab.exchange` wrap every read in
:func:`held_library_output`, so none of it reaches the user's terminal; what matters comes back as
one-line notes the reader turns into warnings or errors of its own.

Public objects
--------------
one_line
    Any text with its line breaks and runs of blanks collapsed to single spaces.
describe
    An exception as ``"TypeName: message"`` on one line.
held_library_output
    Context manager holding the libraries' log records and warnings; yields the list of notes.
"""

from __future__ import annotations

import contextlib
import logging
import warnings
from collections.abc import Iterator

__all__ = ["one_line", "describe", "held_library_output", "LIBRARY_LOGGERS"]

#: Loggers of the libraries that read the project's input files.
LIBRARY_LOGGERS = ("trimesh", "PIL", "pydicom", "nibabel", "tifffile")
#: Warnings meant for programmers, not for the person running the command (Python hides them
#: by default; a ResourceWarning may also come from collecting some unrelated object): dropped.
_DEVELOPER_WARNINGS = (DeprecationWarning, PendingDeprecationWarning, ResourceWarning)


def one_line(text: object) -> str:
    """``str(text)`` with every line break and run of white space made one space."""
    return " ".join(str(text).split())


def describe(exc: BaseException) -> str:
    """``"OSError: image file is truncated"``: the exception's type and message, one line."""
    message = one_line(exc)
    return f"{type(exc).__name__}: {message}" if message else type(exc).__name__


class _Held(logging.Handler):
    """Keeps the records of warning level and above, prints nothing."""

    def __init__(self) -> None:
        super().__init__(logging.WARNING)
        self.records: list[logging.LogRecord] = []

    def emit(self, record: logging.LogRecord) -> None:
        self.records.append(record)


def _record_note(record: logging.LogRecord) -> str:
    """One line for a log record: its message, and the exception it carried (no traceback)."""
    try:
        text = one_line(record.getMessage())
    except Exception:  # a library's malformed format string must not become our traceback
        text = one_line(record.msg)
    if record.exc_info and record.exc_info[1] is not None:
        text += f" ({describe(record.exc_info[1])})"
    return f"{record.name.split('.')[0]}: {text}"


@contextlib.contextmanager
def held_library_output(loggers: tuple[str, ...] = LIBRARY_LOGGERS) -> Iterator[list[str]]:
    """Hold the libraries' log output and Python warnings for the duration of the block.

    Parameters
    ----------
    loggers : tuple of str
        Logger names whose records (warning level and above) are held instead of printed.

    Yields
    ------
    list of str
        Filled when the block ends (also when it raises): one line per distinct message,
        ``"trimesh: failed to extract face_normals (ValueError: ...)"``, repeated ones counted.
        Deprecation and resource warnings are dropped.
    """
    notes: list[str] = []
    held = _Held()
    saved = []
    for name in loggers:
        logger = logging.getLogger(name)
        saved.append((logger, logger.propagate))
        logger.addHandler(held)
        logger.propagate = False
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            yield notes
    finally:
        for logger, propagate in saved:
            logger.removeHandler(held)
            logger.propagate = propagate
        lines = [_record_note(r) for r in held.records]
        lines += [f"{w.category.__name__}: {one_line(w.message)}" for w in caught
                  if not issubclass(w.category, _DEVELOPER_WARNINGS)]
        counts: dict[str, int] = {}
        for line in lines:
            counts[line] = counts.get(line, 0) + 1
        notes.extend(line if n == 1 else f"{line} ({n} times)" for line, n in counts.items())
