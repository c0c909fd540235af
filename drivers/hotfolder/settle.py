"""After the fact: take back a job the RIP has not picked up, and settle what became of a job.

A print run can stop while a job sits in the hot folder (Ctrl-C, a deadline, a crash). What the
RIP does with it then decides whether the tile prints, so this module answers from the folders
themselves (``shared/specs/hotfolder.md``: completion shows as files in the success or error
folder, a report, or the files gone):

* :func:`withdraw` takes the job's files that are still in the input folder back out, the
  ticket first (it was dropped last, and a RIP that waits for its ticket then never starts the
  job half-withdrawn). Each file is renamed into the staging folder as ``<name>.withdrawn``
  (atomic: from that instant the RIP cannot see it) and then emptied; the empty file stays as a
  **tombstone**, the durable record that multilayer took that file back, so that even a later
  process can tell "withdrawn" from "taken by the RIP" (job ids are never reused, so a
  tombstone never stands for another job). A file that vanishes before the rename was taken by
  the RIP just then ("raced").
* :func:`settle_job` looks once and returns a :class:`Settlement`: ``printed`` (all watched
  files in the success folder, or a report saying printed), ``rejected`` (a file in the error
  folder or a report saying error), ``withdrawn`` (a tombstone, or the job never left the
  staging folder: nothing of it can print; files still in the input folder are withdrawn first,
  so the answer is final), or an answer that settles nothing: ``busy`` (in the RIP's working
  folder), ``taken`` (gone, and this hot folder keeps no success/error folders: the RIP took it,
  nothing more can be known), ``missing`` (in none of the folders), ``unreachable``.
* :func:`discard_finished` removes a finished job's files from the success and error folders
  (dry runs: the TIFFs are large) once the RIP's report, which keeps the verdict, is on disk.

A drop that fails or is interrupted (:func:`drivers.hotfolder.drop.drop_job`) leaves tombstones
too: the published files are withdrawn, the others marked (:func:`mark_withdrawn`).

Public objects: :func:`withdraw`, :func:`mark_withdrawn`, :func:`settle_job`,
:func:`discard_finished`, :class:`Settlement`, :func:`tombstone_path`, :data:`TOMBSTONE_SUFFIX`,
:data:`FINAL_STATES`.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from .watch import HotFolderLayout, look_for_job, rejection, report_path

__all__ = ["withdraw", "mark_withdrawn", "settle_job", "discard_finished", "Settlement", "tombstone_path",
           "TOMBSTONE_SUFFIX", "FINAL_STATES"]

TOMBSTONE_SUFFIX = ".withdrawn"
#: Settlement states that say for sure what became of the job.
FINAL_STATES = ("printed", "rejected", "withdrawn")


@dataclass(frozen=True)
class Settlement:
    """What the hot folder shows of one job (see the module docstring).

    ``state``: ``printed``, ``rejected``, ``withdrawn`` (:data:`FINAL_STATES`), or ``busy``,
    ``taken``, ``missing``, ``unreachable``; ``text``: one line naming the evidence.
    """

    state: str
    text: str

    @property
    def final(self) -> bool:
        """The state says for sure whether the job printed."""
        return self.state in FINAL_STATES


def tombstone_path(layout: HotFolderLayout, name: str) -> Path:
    """``<staging>/<name>.withdrawn``: the record that file ``name`` was withdrawn."""
    return layout.staging_dir / f"{name}{TOMBSTONE_SUFFIX}"


def mark_withdrawn(layout: HotFolderLayout, name: str) -> None:
    """Leave an empty tombstone for ``name``, a file of a drop that never published it (so a
    later look knows it cannot print); errors (a full disk) are ignored."""
    with contextlib.suppress(OSError):
        layout.staging_dir.mkdir(exist_ok=True)
        os.close(os.open(tombstone_path(layout, name), os.O_WRONLY | os.O_CREAT, 0o644))


def withdraw(layout: HotFolderLayout, names: Sequence[str]) -> tuple[list[str], list[str]]:
    """Take the files ``names`` (in drop order: data first, ticket last) that are still in the
    input folder back out, last name first, leaving a tombstone for each.

    Returns
    -------
    (withdrawn, raced) : lists of str
        The names taken back, and those the RIP took during the attempt (or that could not be
        moved: then with the reason in parentheses). Names already gone are in neither.
    """
    withdrawn, raced = [], []
    for name in reversed(list(names)):
        src = layout.input_dir / name
        if not src.exists():
            continue
        dst = tombstone_path(layout, name)
        try:
            layout.staging_dir.mkdir(exist_ok=True)
            os.rename(src, dst)
        except FileNotFoundError:
            raced.append(name)                       # the RIP took it just now
            continue
        except OSError as err:
            raced.append(f"{name} ({err.strerror or err})")
            continue
        withdrawn.append(name)
        with contextlib.suppress(OSError):
            os.truncate(dst, 0)                      # keep the name, not the megabytes
    return withdrawn[::-1], raced[::-1]


def _staged(layout: HotFolderLayout, names: Sequence[str]) -> list[Path]:
    """Temp files of ``names`` left in the staging folder by a drop that never finished."""
    staging = layout.staging_dir
    if not staging.is_dir():
        return []
    return [p for n in names for p in staging.glob(f".{n}.*.part")]


def settle_job(layout: HotFolderLayout, job_id: str, files: Sequence[str],
               watch: Sequence[str] | None = None) -> Settlement:
    """One look at what became of job ``job_id`` (see the module docstring).

    Parameters
    ----------
    layout : HotFolderLayout
        The hot folder the job was dropped into.
    job_id : str
        The job (its report is ``<job_id>.json``).
    files : sequence of str
        Every file dropped for the job, in drop order (data first, ticket last).
    watch : sequence of str, optional
        The files the RIP moves to its success/error folders (default ``files``).

    Returns
    -------
    Settlement
        Files still in the input folder are withdrawn first, so ``withdrawn`` is final.
    """
    files = [str(n) for n in files]
    watch = [str(n) for n in (watch if watch is not None else files)]
    seen = look_for_job(layout, job_id, watch)
    if seen.rejected:
        return Settlement("rejected", rejection(seen, layout).message)
    done = seen.outcome(layout)
    if done is not None and done.state == "printed":
        return Settlement("printed", done.text)
    if not seen.reachable:
        return Settlement("unreachable", f"the hot folder {layout.input_dir} is not reachable: "
                                         f"cannot tell what became of job {job_id}")
    _, raced = withdraw(layout, files)
    if any(tombstone_path(layout, n).exists() for n in watch):   # a data file is out of reach
        return Settlement("withdrawn", f"multilayer withdrew job {job_id} ({', '.join(watch)}) "
                                       f"from the hot folder before the RIP took it")
    if raced:
        return Settlement("busy", f"the RIP took {', '.join(raced)} of job {job_id} just now "
                                  f"and has not given a verdict")
    visible = seen.in_working or seen.in_success or any(
        (layout.input_dir / n).exists() for n in watch)
    staged = _staged(layout, files)
    if staged and not visible:
        for path in staged:
            with contextlib.suppress(OSError):
                path.unlink()
        return Settlement("withdrawn", f"job {job_id} never reached the hot folder (its drop "
                                       f"stopped while staging; the staged files were removed)")
    if seen.in_working:
        return Settlement("busy", f"the RIP is processing job {job_id} ({', '.join(seen.in_working)}"
                                  f" in its working folder {layout.working_dir}) and has not "
                                  f"given a verdict yet")
    if layout.success_dir is None and layout.error_dir is None:
        return Settlement("taken", f"the RIP took job {job_id}; this hot folder keeps no success "
                                   f"or error folder, so whether it printed is not known")
    return Settlement("missing", f"job {job_id} ({', '.join(watch)}) is in none of the hot "
                                 f"folder's folders and has no report: it may never have been "
                                 f"dropped, or the RIP took it and gave no verdict")


def discard_finished(layout: HotFolderLayout, job_id: str, files: Sequence[str]) -> list[Path]:
    """Remove a finished job's files from the success and error folders, when the RIP's report
    (which keeps the verdict) exists; returns the files removed (none without a report)."""
    rpath = report_path(layout, job_id)
    if rpath is None or not rpath.is_file():
        return []
    removed = []
    for folder in (layout.success_dir, layout.error_dir):
        if folder is None:
            continue
        for name in files:
            path = folder / str(name)
            with contextlib.suppress(FileNotFoundError):
                path.unlink()
                removed.append(path)
    return removed
