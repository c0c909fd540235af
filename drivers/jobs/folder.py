"""Job folders: one folder per print job under the jobs root.

A job folder holds ``job.json`` (what is printed, on what, with which profiles, and the digest of
the stack's files), byte-exact copies of the two profile files (``printer.toml``, ``tile.toml``)
so that a job resumes with the values it started with, and the journal (``journal.json``, see
:mod:`drivers.jobs.journal`), which the print runner keeps. The first journal (every tile
pending) is written with the rest, inside the one atomic creation of the folder: a job folder
either does not exist or has a journal, so a folder without one is damaged and is refused
(:meth:`JobFolder.load_journal`), never restarted.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import json
import os
import shutil
import tempfile
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Iterator

from fab.exchange.atomic import atomic_directory

from .journal import Journal, JournalError, _need

try:
    import fcntl
except ImportError:  # no POSIX locks (Windows): creation is then not serialised
    fcntl = None  # type: ignore[assignment]

__all__ = ["JOB_FORMAT", "JobFolder", "jobs_root", "stack_digest", "list_jobs"]

JOB_FORMAT = "multilayer-print-job"
JOB_VERSION = 1
_JOB_KEYS = ("format", "version", "job_id", "created", "stack", "printer", "tile", "device",
             "dry_run", "n_tiles")


def jobs_root(explicit: str | None = None) -> Path:
    """The folder holding the job folders.

    ``explicit`` if given, else ``$MULTILAYER_JOBS_DIR``, else ``$XDG_DATA_HOME/multilayer/jobs``
    (when that is an absolute path), else ``~/.local/share/multilayer/jobs``. It need not exist.
    """
    if explicit:
        return Path(explicit).expanduser()
    env = os.environ.get("MULTILAYER_JOBS_DIR")
    if env:
        return Path(env).expanduser()
    xdg = os.environ.get("XDG_DATA_HOME")
    base = Path(xdg) if xdg and os.path.isabs(xdg) else Path.home() / ".local" / "share"
    return base / "multilayer" / "jobs"


def _layer_images(stack_dir: Path) -> list[str]:
    """The layer image names listed in ``stack.json``, in layer-index order."""
    path = stack_dir / "stack.json"
    try:
        layers = json.loads(path.read_bytes())["layers"]
        return [e["image"] for e in sorted(layers, key=lambda e: e["index"])]
    except FileNotFoundError:
        raise JournalError(f"{path}: not found (is {stack_dir} a stack folder?)") from None
    except OSError as exc:
        raise JournalError(f"{path}: cannot read ({exc.strerror or exc})") from None
    except (ValueError, KeyError, TypeError) as exc:
        raise JournalError(f"{path}: cannot list the layer images ({exc!r})") from None


def stack_digest(stack_dir: Path) -> str:
    """sha256 identifying a stack folder's content.

    The digest is taken over the lines ``<json name> <sha256 of the file's bytes>\\n`` for
    ``stack.json`` and then every layer image listed in it, in layer-index order. Other files in
    the folder do not count.

    Raises
    ------
    JournalError
        If ``stack.json`` or a layer image cannot be read.
    """
    stack_dir = Path(stack_dir)
    outer = hashlib.sha256()
    for name in ["stack.json", *_layer_images(stack_dir)]:
        inner = hashlib.sha256()
        try:
            with open(stack_dir / name, "rb") as fh:
                for chunk in iter(lambda: fh.read(1 << 20), b""):
                    inner.update(chunk)
        except OSError as exc:
            raise JournalError(f"{stack_dir / name}: cannot read layer image "
                               f"({exc.strerror or exc})") from None
        outer.update(f"{json.dumps(name)} {inner.hexdigest()}\n".encode())
    return outer.hexdigest()


@contextlib.contextmanager
def _locked(root: Path) -> Iterator[None]:
    """Serialise job creation under ``root`` (choosing a free id, then creating it)."""
    with open(root / ".create.lock", "a") as fh:
        if fcntl is not None:
            fcntl.flock(fh, fcntl.LOCK_EX)  # released when the file is closed
        yield


def _read_manifest(folder: Path) -> dict[str, Any]:
    path = folder / "job.json"
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise JournalError(f"{path}: missing ({folder} is not a print job folder)") from None
    except OSError as exc:
        raise JournalError(f"{path}: cannot read ({exc.strerror or exc})") from None
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise JournalError(f"{path}: not valid JSON ({exc})") from None
    src = str(path)
    _need(isinstance(data, dict), src, "expected a JSON object")
    missing = [k for k in _JOB_KEYS if k not in data]
    _need(not missing, src, f"missing {', '.join(missing)}")
    _need(data["format"] == JOB_FORMAT, src, f"format is {data['format']!r}, not {JOB_FORMAT!r}")
    _need(data["version"] == JOB_VERSION, src, f"version {data['version']!r} is not supported")
    _need(isinstance(data["job_id"], str) and data["job_id"] != "", src, "bad job_id")
    st = data["stack"]
    _need(isinstance(st, dict) and isinstance(st.get("path"), str)
          and isinstance(st.get("digest"), str), src, "stack must have a path and a digest")
    _need(type(data["n_tiles"]) is int and data["n_tiles"] >= 1, src, "bad n_tiles")
    return data


@dataclass
class JobFolder:
    """One print job's folder: its path, id and ``job.json`` content."""

    path: Path
    job_id: str
    manifest: dict

    @property
    def journal_path(self) -> Path:
        """``<folder>/journal.json`` (backup ``journal.json.bak``)."""
        return self.path / "journal.json"

    @classmethod
    def create(cls, root: Path, stack_dir: Path, printer_profile: Any, tile_profile: Any,
               device: str, *, dry_run: bool, inks_per_tile: list[list[str]]) -> "JobFolder":
        """Create a new job folder atomically, with its first journal (seq 1, all pending).

        Parameters
        ----------
        root : Path
            The jobs root (see :func:`jobs_root`); created if missing.
        stack_dir : Path
            The stack folder; one tile per layer.
        printer_profile, tile_profile
            Loaded profiles (``.path``, ``.sha256``, ``.to_manifest()``); their files are copied.
        device : str
            The device URI printed to.
        dry_run : bool
            Recorded in ``job.json``.
        inks_per_tile : list of list of str
            The passes of each tile in print order (one list per layer), for the journal.

        Returns
        -------
        JobFolder
            Id ``<UTC yyyymmdd-HHMMSS>-<first 8 of the stack digest>``, with ``-2``, ``-3``...
            if taken.

        Raises
        ------
        JournalError
            If the stack cannot be read, a profile file changed since it was loaded, or
            ``inks_per_tile`` does not give one list per layer.
        """
        root, stack_dir = Path(root), Path(stack_dir).resolve()
        digest, n_tiles = stack_digest(stack_dir), len(_layer_images(stack_dir))
        copies: dict[str, bytes] = {}
        for name, prof in (("printer.toml", printer_profile), ("tile.toml", tile_profile)):
            try:
                raw = Path(prof.path).read_bytes()
            except OSError as exc:
                raise JournalError(f"{prof.path}: cannot copy the profile "
                                   f"({exc.strerror or exc})") from None
            _need(not prof.sha256 or hashlib.sha256(raw).hexdigest() == prof.sha256,
                  str(prof.path), "changed since it was loaded; load the profile again")
            copies[name] = raw
        root.mkdir(parents=True, exist_ok=True)
        with _locked(root):
            now = datetime.now(timezone.utc)
            base = job_id = f"{now:%Y%m%d-%H%M%S}-{digest[:8]}"
            k = 2
            while (root / job_id).exists():
                job_id, k = f"{base}-{k}", k + 1
            manifest = {
                "format": JOB_FORMAT, "version": JOB_VERSION, "job_id": job_id,
                "created": now.strftime("%Y-%m-%dT%H:%M:%S.%fZ"),
                "stack": {"path": str(stack_dir), "digest": digest},
                "printer": {**printer_profile.to_manifest(), "path": str(printer_profile.path)},
                "tile": {**tile_profile.to_manifest(), "path": str(tile_profile.path)},
                "device": device, "dry_run": bool(dry_run), "n_tiles": n_tiles}
            journal = Journal.new(job_id, n_tiles, inks_per_tile)   # checked before writing
            with atomic_directory(root / job_id, overwrite=False) as tmp:
                text = json.dumps(manifest, indent=2, sort_keys=True, ensure_ascii=False)
                (tmp / "job.json").write_text(text + "\n", encoding="utf-8")
                for name, raw in copies.items():
                    (tmp / name).write_bytes(raw)
                journal.save(tmp / "journal.json")
        return cls(root / job_id, job_id, manifest)

    @classmethod
    def open(cls, path_or_id: str, root: Path | None = None) -> "JobFolder":
        """Open a job by folder path, or by id under ``root`` (default :func:`jobs_root`).

        Raises
        ------
        JournalError
            If there is no such job, or its ``job.json`` is missing or broken.
        """
        given = Path(path_or_id).expanduser()
        if os.sep in str(path_or_id) or given.is_absolute():
            folder = given
        else:
            base = Path(root) if root is not None else jobs_root()
            folder = base / str(path_or_id)
            if not folder.is_dir() and given.is_dir():
                folder = given
        if not folder.is_dir():
            raise JournalError(f"{folder}: no such print job (list the jobs to see their ids)")
        manifest = _read_manifest(folder)
        return cls(folder, manifest["job_id"], manifest)

    def load_journal(self) -> Journal:
        """The job's journal (:meth:`Journal.load`: from the backup if the live file is
        damaged). JournalError if it is unusable, missing (a damaged folder: every job folder is
        created with one) or another job's."""
        jp = self.journal_path
        journal = Journal.load(jp)
        n = self.manifest["n_tiles"]
        _need(journal.job_id == self.job_id and len(journal.tiles) == n, str(jp),
              f"belongs to job {journal.job_id!r} with {len(journal.tiles)} tiles, but job.json "
              f"is {self.job_id!r} with {n}; not used")
        return journal

    def check_stack(self) -> None:
        """Raise JournalError if the stack's files changed since the job was created."""
        stack = Path(self.manifest["stack"]["path"])
        digest = stack_digest(stack)
        if digest != self.manifest["stack"]["digest"]:
            raise JournalError(
                f"{stack}: the stack was recomputed: its layers no longer match the tiles already "
                f"printed by job {self.job_id} (digest {digest[:12]}, job has "
                f"{self.manifest['stack']['digest'][:12]}). Print it as a new job.")

    def load_profiles(self) -> tuple[Any, Any]:
        """Load the printer and tile profiles from the copies kept in the folder.

        Returns
        -------
        (PrinterProfile, TileProfile)
            With ``path`` pointing at ``printer.toml`` / ``tile.toml`` in the job folder.

        Raises
        ------
        JournalError
            If a copy no longer gives the values recorded in ``job.json`` (e.g. a profile
            inherits from a file that was edited since).
        """
        from profiles import ProfileError, load_printer, load_tile

        out = []
        with tempfile.TemporaryDirectory() as tmp:
            for key, loader in (("printer", load_printer), ("tile", load_tile)):
                want, src = self.manifest[key], self.path / f"{key}.toml"
                dst = Path(tmp) / key / f"{want.get('id')}.toml"  # loaders want id == file stem
                dst.parent.mkdir()
                try:
                    shutil.copyfile(src, dst)
                    prof = loader(dst)
                except (OSError, ProfileError) as exc:
                    raise JournalError(f"{src}: cannot load the job's {key} profile "
                                       f"({exc})") from None
                _need({**prof.to_manifest(), "path": want.get("path")} == want, str(src),
                      f"no longer gives the {key} values recorded in job.json")
                out.append(dataclasses.replace(prof, path=str(src)))
        return out[0], out[1]


def _summary(job: JobFolder) -> dict[str, Any]:
    try:
        journal = job.load_journal()
    except JournalError as exc:
        return {"error": str(exc)}
    summary = journal.summary()
    if journal.recovery_note:
        summary["recovery_note"] = journal.recovery_note
    return summary


def list_jobs(root: Path) -> list[tuple[JobFolder, dict]]:
    """Every job folder under ``root`` with its journal summary, newest first.

    A job whose ``job.json`` or journal is unusable (or missing: see :meth:`JobFolder.
    load_journal`) is listed with ``{"error": message}`` (its JobFolder then has the folder name
    as id and an empty manifest if ``job.json`` is broken). Hidden entries (a folder still being
    created) are skipped.
    """
    root = Path(root)
    if not root.is_dir():
        return []
    entries: list[tuple[JobFolder, dict]] = []
    for folder in root.iterdir():
        if folder.name.startswith(".") or not folder.is_dir():
            continue
        try:
            job = JobFolder.open(str(folder))
        except JournalError as exc:
            entries.append((JobFolder(folder, folder.name, {}), {"error": str(exc)}))
            continue
        entries.append((job, _summary(job)))
    entries.sort(key=lambda e: (e[0].path.name[:15], e[0].manifest.get("created", ""),
                                e[0].path.name), reverse=True)
    return entries
