"""Crash-safe writes: write beside the target under a temporary name, fsync, rename.

A reader never sees a half-written file or folder: either the old one or the new one.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
from pathlib import Path
from typing import Iterator

__all__ = ["atomic_write_bytes", "atomic_write_text", "atomic_directory",
           "atomic_replace_with_backup"]


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _fsync_dir(path: Path) -> None:
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically (temp file in the same folder, fsync, rename)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        os.fchmod(fd, 0o666 & ~_umask())  # mkstemp makes 0600: give the file ordinary permissions
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise
    _fsync_dir(path.parent)


def atomic_write_text(path: str | os.PathLike, text: str) -> None:
    """Write UTF-8 text atomically."""
    atomic_write_bytes(path, text.encode("utf-8"))


def _remove_stale_partials(path: Path) -> None:
    """Remove the ``.NAME.PID.*.partial`` folders beside ``path`` whose writing process is gone
    (a write killed before it could clean up after itself); a live writer's are left alone."""
    prefix, suffix = f".{path.name}.", ".partial"
    try:
        entries = list(path.parent.iterdir())
    except OSError:
        return
    for entry in entries:
        name = entry.name
        if not (name.startswith(prefix) and name.endswith(suffix)):
            continue
        pid = name[len(prefix):-len(suffix)].split(".", 1)[0]
        if not pid.isdigit() or not entry.is_dir():
            continue
        try:
            os.kill(int(pid), 0)
        except ProcessLookupError:
            shutil.rmtree(entry, ignore_errors=True)
        except (OSError, OverflowError):  # alive but not ours, or not a pid at all
            pass


@contextlib.contextmanager
def atomic_directory(path: str | os.PathLike, overwrite: bool = True) -> Iterator[Path]:
    """Build a folder under a temporary name and move it into place when the block succeeds.

    On an exception the temporary folder is removed and an existing ``path`` is left untouched.
    With ``overwrite`` an existing folder is replaced (moved aside, then deleted).
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.exists() and not overwrite:
        raise FileExistsError(f"{path}: already exists")
    _remove_stale_partials(path)
    tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}.{os.getpid()}.", suffix=".partial", dir=path.parent))
    os.chmod(tmp, 0o777 & ~_umask())  # mkdtemp makes 0700
    try:
        yield tmp
        for root, _dirs, files in os.walk(tmp):
            for name in files:
                with open(os.path.join(root, name), "rb") as fh:
                    os.fsync(fh.fileno())
        old = None
        if path.exists():
            if not overwrite:  # someone created it while we were writing: never take theirs
                raise FileExistsError(f"{path}: already exists")
            old = path.with_name(f".{path.name}.old-{os.getpid()}")
            os.replace(path, old)
        os.replace(tmp, path)
        _fsync_dir(path.parent)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def atomic_replace_with_backup(path: str | os.PathLike, data: bytes, *,
                               backup: bool = True) -> None:
    """Replace ``path`` with ``data`` CUPS-style, keeping the previous file as ``<name>.bak``.

    The steps are those of CUPS's control files: write ``<name>.new``, flush and fsync it,
    rename the live file to ``<name>.bak``, rename ``.new`` over the live name, fsync the folder.
    A crash at any step leaves either the live file or the backup intact (plus possibly a
    complete or partial ``.new``, which readers must ignore).

    Parameters
    ----------
    path : path-like
        The live file.
    data : bytes
        Its new content.
    backup : bool
        Rotate the live file to ``.bak`` (the default). With ``False`` the live file is replaced
        directly and an existing ``.bak`` is kept: use it when the live file is known to be
        corrupt, so that it does not overwrite a good backup.
    """
    path = Path(path)
    new, bak = path.with_name(path.name + ".new"), path.with_name(path.name + ".bak")
    fd = os.open(new, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o666)
    with os.fdopen(fd, "wb") as fh:
        fh.write(data)
        fh.flush()
        os.fsync(fh.fileno())
    if backup and path.exists():
        os.replace(path, bak)
    os.replace(new, path)
    _fsync_dir(path.parent)
