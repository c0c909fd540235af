"""Dropping a job into a RIP hot folder so that the RIP only ever sees complete files.

Facts (``shared/specs/hotfolder.md``): RIPs decide a file is complete by a settle timeout (Caldera:
unchanged for 5 s by default; too low gives duplicate jobs) and pick up every file in the folder,
temp files included (Caldera warns against saving into it directly); Ricoh ProcessDirector waits
for every file a ticket names. No vendor documents rename semantics, so :func:`drop_job` makes
the question moot:

1. every file (data files and ticket) is written under a unique hidden temp name in
   ``input_dir/.multilayer-staging/`` (:attr:`HotFolderLayout.STAGING`: on the same volume, so a
   rename is atomic; a subfolder, which RIPs do not poll), flushed and fsynced, with ordinary
   file permissions (a RIP running as another user must be able to read it);
2. the data files are renamed into ``input_dir`` under their final names, then the folder is
   fsynced; 3. the ticket is renamed last and the folder fsynced again. A RIP therefore sees a
   file complete or not at all, and sees the ticket only once every file it names is there.

Nothing appears in ``input_dir`` until every file is staged: a failed write (disk full, share
gone) or Ctrl-C leaves the input folder as it was, and the temp files are removed. If a rename
fails, the data files already published are withdrawn again (when the RIP has not taken them
yet). Either way every file of the abandoned drop leaves a tombstone in the staging folder
(:mod:`drivers.hotfolder.settle`), the record that this job cannot print.

**Refusals**, all :class:`~drivers.transports.errors.TransportError` subclasses naming the folder:

* ``input_dir`` missing or not a folder -> :class:`~drivers.transports.errors.DeviceNotFound`
  (mount the share / create the folder): the print runner stops with rule ``not-found``;
* not writable -> :class:`~drivers.transports.errors.PermissionDenied` (rule ``permission``);
* a final name already in the input, success, error or working folder ->
  :class:`JobAlreadyDropped` (also a :class:`FileExistsError`; rule ``transport``, STOP): a job
  id must never be reused, or one tile could print twice or a stale result be read as new.
  The check and the rename are not one atomic step (POSIX rename replaces silently); with unique
  job ids only a second program writing the same names could slip through that gap.

:func:`drop_non_atomic` is the naive writer (final name, written in pieces): for tests only.

Public objects: :func:`drop_job`, :func:`drop_non_atomic`, :class:`JobAlreadyDropped`,
:func:`check_file_name`.
"""

from __future__ import annotations

import contextlib
import errno as _errno
import os
import tempfile
import time
from collections.abc import Callable, Sequence
from pathlib import Path

from drivers.transports.errors import DeviceNotFound, PermissionDenied, TransportError
from drivers.transports.file import file_mode
from fab.exchange.atomic import _fsync_dir

from .settle import mark_withdrawn, withdraw
from .watch import HotFolderLayout, hotfolder_device

__all__ = ["drop_job", "drop_non_atomic", "JobAlreadyDropped", "check_file_name"]

_NO_ACCESS = (_errno.EACCES, _errno.EPERM, _errno.EROFS)


class JobAlreadyDropped(TransportError, FileExistsError):
    """A file of the job already exists in the hot folder's input/success/error/working folder.

    ``.path`` is the existing file.
    """

    def __init__(self, device: str, path: Path, where: str):
        self.path = Path(path)
        self.where = where
        if where == "input":
            advice = ("the RIP has not taken the earlier drop yet (is it running? is the hot "
                      "folder paused?): wait for it, or delete that file to cancel it; a new "
                      "drop needs a new job id")
        else:
            advice = (f"that job was already {'printed' if where == 'success' else 'taken'} "
                      f"by the RIP: use a new job id (move the old file away only if you really "
                      f"mean to print it again)")
        super().__init__(device, f"{self.path.name} already exists in the {where} folder "
                                 f"{self.path.parent}: a job id must not be reused",
                         advice=advice, errno=_errno.EEXIST)


def check_file_name(name: str) -> str:
    """``name`` if it is a plain file name fit for a hot folder (else ValueError).

    No folder separators, not hidden (a leading ``.``), no ``$`` (Caldera), no control
    characters, not the staging folder's name.
    """
    if (not isinstance(name, str) or not name or name in (".", "..") or "/" in name
            or "\\" in name or name.startswith(".") or "$" in name
            or any(ord(c) < 32 for c in name) or name == HotFolderLayout.STAGING):
        raise ValueError(f"bad hot-folder file name {name!r}: use a plain name without "
                         f"folders, a leading '.', '$' or control characters")
    return name


def _plan(layout: HotFolderLayout, files: Sequence[tuple[str, bytes]],
          ticket: tuple[str, bytes] | None, device: str) -> list[tuple[str, bytes]]:
    entries = [(check_file_name(n), bytes(d)) for n, d in files]
    if ticket is not None:
        entries.append((check_file_name(ticket[0]), bytes(ticket[1])))
    if not entries:
        raise ValueError("drop_job needs at least one file")
    names = [n for n, _ in entries]
    if len(set(names)) != len(names):
        raise ValueError(f"a job cannot hold two files of the same name: {names}")
    folder = layout.input_dir
    if not folder.is_dir():
        what = "is not a folder" if folder.exists() else "does not exist"
        raise DeviceNotFound(device, f"the hot folder {folder} {what}",
                             advice=f"mount the RIP's share (or create the folder {folder}) and "
                                    f"check the hotfolder:// path")
    for where, dirpath in (("input", folder), ("success", layout.success_dir),
                           ("error", layout.error_dir), ("working", layout.working_dir)):
        if dirpath is None:
            continue
        for name in names:
            if os.path.lexists(dirpath / name):
                raise JobAlreadyDropped(device, dirpath / name, where)
    return entries


def _os_error(device: str, folder: Path, exc: OSError, what: str) -> TransportError:
    text = f"cannot {what} in the hot folder {folder}: {exc.strerror or exc}"
    if exc.errno in _NO_ACCESS:
        return PermissionDenied(device, text, errno=exc.errno,
                                advice=f"mount the share read-write and give this user write "
                                       f"permission on {folder} (check with `ls -ld {folder}`)")
    if exc.errno == _errno.ENOSPC:
        return TransportError(device, text, errno=exc.errno,
                              advice="free space on the RIP's share, then resume")
    if exc.errno == _errno.ENOENT and what == "publish a file" and folder.is_dir():
        return TransportError(device, f"{text}: a staged file vanished from "
                                      f"{folder / HotFolderLayout.STAGING} before its rename",
                              errno=exc.errno,
                              advice="another program took it: if the RIP polls subfolders, "
                                     "switch that off for this hot folder (or make it ignore "
                                     f"{HotFolderLayout.STAGING}); then resume")
    if exc.errno == _errno.ENOENT:
        return DeviceNotFound(device, text, errno=exc.errno,
                              advice=f"mount the RIP's share (or create the folder {folder})")
    return TransportError(device, text, errno=exc.errno,
                          advice="check the RIP's share (network connection, disk), then resume")


def _stage(staging: Path, name: str, data: bytes) -> Path:
    fd, tmp = tempfile.mkstemp(prefix=f".{name}.", suffix=".part", dir=staging)
    try:
        os.fchmod(fd, file_mode())           # mkstemp makes 0600: the RIP must be able to read it
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
    return Path(tmp)


def drop_job(layout: HotFolderLayout, files: Sequence[tuple[str, bytes]],
             ticket: tuple[str, bytes] | None, *, device: str = "") -> list[Path]:
    """Put one job into the hot folder atomically: data files first, the ticket last.

    Parameters
    ----------
    layout : HotFolderLayout
        The hot folder.
    files : sequence of (str, bytes)
        Print files: final base name and content.
    ticket : (str, bytes) or None
        The job ticket (:func:`drivers.hotfolder.tickets.make_ticket`), published last.
    device : str
        Name for messages (default ``hotfolder://<input_dir>``).

    Returns
    -------
    list of Path
        The published files in ``input_dir``, in the order they appeared (ticket last).

    Raises
    ------
    DeviceNotFound, PermissionDenied
        The input folder is missing / not writable.
    JobAlreadyDropped
        A name is already taken (see the module docstring).
    TransportError
        Any other failure writing the files (nothing of the job is left in the folder).
    ValueError
        A bad file name or duplicate names.
    """
    device = device or hotfolder_device(layout)
    entries = _plan(layout, files, ticket, device)
    folder, staging = layout.input_dir, layout.staging_dir
    try:
        staging.mkdir(exist_ok=True)
    except OSError as exc:
        raise _os_error(device, folder, exc, "create the staging folder") from exc
    staged: list[tuple[Path, str]] = []
    published: list[Path] = []
    try:
        try:
            for name, data in entries:
                staged.append((_stage(staging, name, data), name))
        except OSError as exc:
            raise _os_error(device, folder, exc, "write a file") from exc
        n_data = len(files)
        try:
            for k, (tmp, name) in enumerate(staged):
                if k == n_data and k > 0:         # the ticket: only after the data is durable
                    _fsync_dir(folder)
                final = folder / name
                os.rename(tmp, final)
                published.append(final)
            _fsync_dir(folder)
        except OSError as exc:
            raise _os_error(device, folder, exc, "publish a file") from exc
    except BaseException:                      # incomplete (an error, Ctrl-C)
        for tmp, _ in staged:
            with contextlib.suppress(OSError):
                os.unlink(tmp)
        withdraw(layout, [p.name for p in published])   # what the RIP has not taken
        for name, _ in entries[len(published):]:
            mark_withdrawn(layout, name)
        _fsync_dir(folder)
        raise
    return published


def drop_non_atomic(layout: HotFolderLayout, files: Sequence[tuple[str, bytes]],
                    ticket: tuple[str, bytes] | None, *, chunk: int = 64 * 1024,
                    pause_s: float = 0.05,
                    on_chunk: Callable[[str, int], None] | None = None) -> list[Path]:
    """What a naive writer does: write straight under the final names, in pieces. Tests only.

    Each file is opened under its final name in ``input_dir`` and written ``chunk`` bytes at a
    time, flushed after each piece (so a poller sees it grow), then ``on_chunk(name, written)``
    is called and ``pause_s`` slept; data files first, the ticket last. Nothing is fsynced or
    renamed: a RIP polling meanwhile can take a half-written file.
    """
    entries = [(check_file_name(n), bytes(d)) for n, d in files]
    if ticket is not None:
        entries.append((check_file_name(ticket[0]), bytes(ticket[1])))
    chunk = max(1, int(chunk))
    paths = []
    for name, data in entries:
        path = layout.input_dir / name
        with open(path, "wb") as fh:
            for start in range(0, max(len(data), 1), chunk):
                fh.write(data[start:start + chunk])
                fh.flush()
                if on_chunk is not None:
                    on_chunk(name, min(start + chunk, len(data)))
                if pause_s > 0:
                    time.sleep(pause_s)
        paths.append(path)
    return paths
