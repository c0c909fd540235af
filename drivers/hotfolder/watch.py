"""Where a RIP hot folder keeps its files, the per-job report format, and waiting for a result.

Facts (``shared/specs/hotfolder.md``): a RIP polls a folder (Caldera, ONYX, PrintFactory, Durst,
Fiery); what it does with a finished job differs: Caldera eventually deletes the files, Kodak
Prinergy moves them to ``Input_Success/`` or ``Input_Error/`` (with a ``Working/`` folder while it
processes them), Caldera lists errors under Hotfolders -> Reports. None documents rename semantics
or a report format, so completion is found by polling, with a deadline, for one of:

* every dropped file of the job in the success folder -> ``printed``;
* any of them in the error folder, or a report saying ``error``/``rejected`` ->
  :class:`~drivers.transports.errors.PrinterFault` with ``.condition = "rip-rejected"``
  (:data:`REJECTED_CONDITION`: :func:`drivers.jobs.errors.classify` has a rule of that name,
  HOLD: read the RIP's report, fix, resume), ``.report``, ``.where`` and ``.job_id``;
* a report saying ``printed``/``ok`` -> ``printed``;
* the files gone from the input folder when neither a success nor an error folder is configured
  -> ``removed`` (the RIP took them: that is all one can know). With one of those folders, or
  with the files in the layout's working folder, the RIP is still busy: keep waiting;
* the deadline -> :class:`~drivers.transports.errors.TransportTimeout` saying whether the files
  are still in the input folder (the RIP never picked them up) or were taken without a result
  (the RIP may have crashed mid-job).

**Report format** (written by :mod:`drivers.hotfolder.simulator`, read here): one UTF-8 JSON
object per job in ``report_dir/<job_id>.json``, written atomically::

    {"job_id": "job-0001", "status": "printed" | "error", "reason": "one line",
     "files": ["job-0001.tif", "job-0001.xml"], "utc": "2025-01-31T12:00:00.000000Z",
     "problems": ["...", ...], "sha256": {"job-0001.tif": "<hex>", ...}}

``status`` ``"rejected"`` is read as ``"error"`` and ``"ok"`` as ``"printed"``; ``sha256`` is
optional. A report that does not parse (half written by a RIP that does not write atomically)
is ignored until a later poll.

Public objects: :class:`HotFolderLayout`, :class:`HotFolderOutcome`, :func:`wait_for_outcome`,
:func:`look_for_job` (one look, no waiting: :class:`JobSighting`), :func:`rejection`,
:func:`report_path`, :func:`read_report`, :func:`write_report`, :func:`hotfolder_device`,
:data:`REPORT_PRINTED`, :data:`REPORT_FAILED`, :data:`REJECTED_CONDITION`.
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path

from drivers.transports.errors import PrinterFault, TransportTimeout

__all__ = ["HotFolderLayout", "HotFolderOutcome", "wait_for_outcome", "look_for_job",
           "JobSighting", "rejection", "report_path",
           "read_report", "write_report", "hotfolder_device", "REPORT_PRINTED", "REPORT_FAILED",
           "REJECTED_CONDITION"]

#: Report ``status`` values meaning the job printed / failed.
REPORT_PRINTED = ("printed", "ok")
REPORT_FAILED = ("error", "rejected")
#: The PrinterFault condition of a job the RIP rejected: :data:`drivers.jobs.errors.RULES` has
#: the row ``rip-rejected`` (HOLD) for it. (``job-rejected``, STOP, means bytes a printer could
#: not decode; the message also says "rejected", so keyword matching alone would pick that.)
REJECTED_CONDITION = "rip-rejected"


def _folder(base: Path, name: str | os.PathLike | None) -> Path | None:
    if name is None:
        return None
    text = os.fspath(name)
    if text == "":
        return None
    path = Path(text).expanduser()
    return path if path.is_absolute() else base / path


@dataclass(frozen=True)
class HotFolderLayout:
    """The folders of one hot folder.

    Attributes
    ----------
    input_dir : Path
        The folder the RIP polls (``hotfolder://PATH``).
    success_dir, error_dir : Path or None
        Where the RIP moves finished / failed jobs (None: it does not, or we do not know).
    report_dir : Path or None
        Where the RIP writes per-job reports (``<job_id>.json``, module docstring); None: none.
    working_dir : Path or None
        Where the RIP keeps jobs while it processes them (Kodak's ``Working/``), if it shows
        them; files found there mean "still busy". The simulator uses it (default
        ``input_dir/working``).

    Every folder other than ``input_dir`` must differ from it (the RIP would take its own
    output as input); subfolders of ``input_dir`` are fine, as RIPs poll non-recursively.
    """

    input_dir: Path
    success_dir: Path | None
    error_dir: Path | None
    report_dir: Path | None
    working_dir: Path | None = None

    #: The hidden subfolder of ``input_dir`` where :func:`~drivers.hotfolder.drop.drop_job`
    #: stages files (same volume, so the final rename is atomic; RIPs ignore subfolders).
    STAGING = ".multilayer-staging"

    def __post_init__(self) -> None:
        for name in ("input_dir", "success_dir", "error_dir", "report_dir", "working_dir"):
            value = getattr(self, name)
            if value is not None and not isinstance(value, Path):
                object.__setattr__(self, name, Path(value))

    @classmethod
    def from_uri_path(cls, path: str | os.PathLike, success: str | None = "success",
                      error: str | None = "error", reports: str | None = "reports",
                      working: str | None = "working") -> "HotFolderLayout":
        """The layout of ``hotfolder://PATH``.

        Relative folder names resolve against ``PATH`` (``"success"`` is ``PATH/success``,
        ``"../done"`` is a sibling), absolute ones are used as given, ``""`` or None means the
        folder is not used.
        """
        text = os.fspath(path)
        if text.startswith("hotfolder://"):
            text = text[len("hotfolder://"):]
        if not text:
            raise ValueError("a hot folder needs a path: hotfolder:///path/to/input")
        base = Path(text).expanduser()
        return cls(base, _folder(base, success), _folder(base, error), _folder(base, reports),
                   _folder(base, working))

    @property
    def staging_dir(self) -> Path:
        """``input_dir/.multilayer-staging``."""
        return self.input_dir / self.STAGING


@dataclass(frozen=True)
class HotFolderOutcome:
    """How a job left the hot folder.

    Attributes
    ----------
    state : str
        ``"printed"`` (success folder or report) or ``"removed"`` (gone, nothing else known).
    where : Path or None
        The evidence: the first file in the success folder, or the report; None for removed.
    report : dict or None
        The RIP's report, when there was one.
    seconds : float
        Time waited, s.
    text : str
        One line for the operator.
    """

    state: str
    where: Path | None
    report: dict | None
    seconds: float
    text: str


def hotfolder_device(layout: HotFolderLayout) -> str:
    """``hotfolder://<input_dir>``: the device name used in messages."""
    return f"hotfolder://{layout.input_dir}"


# ---------------------------------------------------------------------------- reports
def report_path(layout: HotFolderLayout, job_id: str) -> Path | None:
    """``report_dir/<job_id>.json`` (None without a report folder)."""
    return None if layout.report_dir is None else layout.report_dir / f"{job_id}.json"


def read_report(path: Path | None, job_id: str | None = None) -> dict | None:
    """The report at ``path``, or None when it is missing, incomplete or not this job's.

    A report is a JSON object with a string ``status``; ``"ok"`` is returned as ``"printed"``
    and ``"rejected"`` as ``"error"`` (the original is kept in ``status_given``).
    """
    if path is None:
        return None
    try:
        data = path.read_bytes()
        report = json.loads(data.decode("utf-8"))
    except (OSError, UnicodeDecodeError, ValueError):
        return None
    if not isinstance(report, dict) or not isinstance(report.get("status"), str):
        return None
    if job_id is not None and report.get("job_id", job_id) != job_id:
        return None
    status = report["status"].strip().lower()
    if status in REPORT_PRINTED:
        report["status_given"], report["status"] = report["status"], "printed"
    elif status in REPORT_FAILED:
        report["status_given"], report["status"] = report["status"], "error"
    else:
        return None                          # a status we do not know: not a result (yet)
    return report


def write_report(layout: HotFolderLayout, job_id: str, status: str, *, reason: str = "",
                 files: Sequence[str] = (), problems: Sequence[str] = (),
                 sha256: Mapping[str, str] | None = None) -> Path | None:
    """Write ``report_dir/<job_id>.json`` atomically (the RIP side; None without a folder)."""
    from fab.exchange.atomic import atomic_write_bytes

    if status not in ("printed", "error"):
        raise ValueError(f"report status must be 'printed' or 'error', not {status!r}")
    path = report_path(layout, job_id)
    if path is None:
        return None
    body = {"job_id": job_id, "status": status, "reason": str(reason), "files": list(files),
            "utc": datetime.now(timezone.utc).strftime("%Y-%m-%dT%H:%M:%S.%fZ"),
            "problems": [str(p) for p in problems]}
    if sha256:
        body["sha256"] = dict(sha256)
    atomic_write_bytes(path, (json.dumps(body, indent=2, ensure_ascii=False) + "\n")
                       .encode("utf-8"))
    return path


# ---------------------------------------------------------------------------- waiting
def _present(folder: Path | None, names: Sequence[str]) -> list[str]:
    if folder is None:
        return []
    return [n for n in names if os.path.isfile(folder / n)]


def _names(names: Sequence[str]) -> str:
    return ", ".join(names)


def _rejected(device: str, layout: HotFolderLayout, job_id: str, report: dict | None,
              in_error: Sequence[str], where: Path | None) -> PrinterFault:
    reason = (report or {}).get("reason") or ""
    problems = [str(p) for p in (report or {}).get("problems") or []]
    if not reason and problems:
        reason = problems[0]
    if not reason:
        reason = (f"the RIP moved {_names(in_error)} to its error folder {layout.error_dir} "
                  f"and gave no reason")
    message = f"the RIP rejected job {job_id}: {reason}"
    if len(problems) > 1:
        message += f" (+{len(problems) - 1} more problem{'s' if len(problems) > 2 else ''})"
    look = []
    rpath = report_path(layout, job_id)
    if report is not None and rpath is not None:
        look.append(f"its report {rpath}")
    look.append("the RIP's own job log (Caldera: Hotfolders -> Reports)")
    advice = (f"look at {' and '.join(look)}, fix the cause (the print file, its channels or the "
              f"ticket)")
    if in_error:
        advice += f"; the rejected files are in {layout.error_dir}"
    fault = PrinterFault(device, message, advice=advice)
    fault.condition = REJECTED_CONDITION
    fault.report = report
    fault.where = where
    fault.job_id = job_id
    return fault


def wait_for_outcome(layout: HotFolderLayout, job_id: str, file_names: Sequence[str], *,
                     deadline_s: float, poll_s: float = 0.5, device: str = "",
                     on_status: Callable[[str], None] | None = None,
                     clock: Callable[[], float] = time.monotonic,
                     sleep: Callable[[float], None] = time.sleep) -> HotFolderOutcome:
    """Poll the hot folder until the RIP has finished job ``job_id``.

    Parameters
    ----------
    layout : HotFolderLayout
        The folders.
    job_id : str
        The job (names its report ``<job_id>.json``).
    file_names : sequence of str
        The base names dropped for the job (data files and ticket) that the RIP moves to its
        success/error folders. Leave out a file the RIP deletes instead (e.g. a ticket).
    deadline_s : float
        Give up after this many seconds (at least one poll is made).
    poll_s : float
        Poll interval, s.
    device : str
        Name for messages (default ``hotfolder://<input_dir>``).
    on_status : callable, optional
        Called with a short text each time the job's state changes ("waiting for the RIP to
        pick up X", "RIP took X", ...).
    clock, sleep : callables
        Time source and sleep (tests pass fakes).

    Returns
    -------
    HotFolderOutcome
        ``printed`` or ``removed`` (see the module docstring).

    Raises
    ------
    PrinterFault
        The RIP rejected the job (``.condition == "rip-rejected"``, ``.report``, ``.where``).
    TransportTimeout
        No result within ``deadline_s``; the message says which files are still waiting.
        Its device is ``device``: keep the ``hotfolder://`` prefix, by which
        :func:`drivers.jobs.errors.classify` recognises a RIP timeout (rule ``rip-no-answer``).
    """
    names = [str(n) for n in file_names]
    if not names:
        raise ValueError("wait_for_outcome needs the names of the files dropped for the job")
    device = device or hotfolder_device(layout)
    t0 = clock()
    last_text = None
    poll_s = max(float(poll_s), 1e-3)

    def say(text: str) -> None:
        nonlocal last_text
        if text != last_text:
            last_text = text
            if on_status is not None:
                on_status(text)

    while True:
        elapsed = clock() - t0
        seen = look_for_job(layout, job_id, names)
        if seen.rejected:
            raise rejection(seen, layout, device)
        outcome = seen.outcome(layout, elapsed)
        if outcome is not None:
            return outcome
        say(seen.progress_text(layout))
        if elapsed >= deadline_s:
            raise _timeout(device, layout, job_id, names, elapsed, seen.reachable,
                           seen.in_input, seen.in_working)
        sleep(min(poll_s, deadline_s - elapsed))


@dataclass(frozen=True)
class JobSighting:
    """What one look at a hot folder's folders shows of one job (:func:`look_for_job`).

    ``names`` are the job's watched files; ``in_*`` those of them found in each folder;
    ``report`` the RIP's report (None: none yet); ``reachable``: the input folder is there.
    """

    job_id: str
    names: tuple[str, ...]
    report: dict | None
    reachable: bool
    in_input: tuple[str, ...]
    in_working: tuple[str, ...]
    in_success: tuple[str, ...]
    in_error: tuple[str, ...]

    @property
    def rejected(self) -> bool:
        """The RIP said no: a report saying error, or a file in the error folder."""
        return (self.report is not None and self.report["status"] == "error") or bool(
            self.in_error)

    @property
    def taken(self) -> tuple[str, ...]:
        """The files no longer in the input folder."""
        return tuple(n for n in self.names if n not in self.in_input)

    def outcome(self, layout: HotFolderLayout, elapsed: float = 0.0) -> HotFolderOutcome | None:
        """``printed`` / ``removed`` when this look shows the job finished well, else None
        (see the module docstring; a rejection is :attr:`rejected`)."""
        job_id, names = self.job_id, self.names
        rpath = report_path(layout, job_id)
        if self.report is not None and self.report["status"] == "printed":
            where = layout.success_dir / self.in_success[0] if self.in_success else rpath
            return HotFolderOutcome("printed", where, self.report, elapsed,
                                    f"the RIP printed job {job_id} (report {rpath})")
        if len(self.in_success) == len(names):
            return HotFolderOutcome("printed", layout.success_dir / names[0], None, elapsed,
                                    f"the RIP printed job {job_id} ({_names(names)} in "
                                    f"{layout.success_dir})")
        if (self.reachable and not self.in_input and not self.in_success
                and not self.in_working and layout.success_dir is None
                and layout.error_dir is None):
            return HotFolderOutcome("removed", None, None, elapsed,
                                    f"the RIP took job {job_id} ({_names(names)}); this hot "
                                    f"folder shows nothing more")
        return None

    def progress_text(self, layout: HotFolderLayout) -> str:
        """One line saying where the job is ("waiting for the RIP to pick up X", ...)."""
        names, taken = self.names, self.taken
        if not self.reachable:
            return f"the hot folder {layout.input_dir} is not reachable (share unmounted?)"
        if not taken:
            return f"waiting for the RIP to pick up {_names(self.in_input)}"
        if self.in_input:
            return f"RIP took {_names(taken)}; waiting for it to pick up {_names(self.in_input)}"
        if self.in_success:
            return (f"RIP finished {_names(self.in_success)}; waiting for "
                    f"{_names([n for n in names if n not in self.in_success])}")
        if self.in_working:
            return f"RIP is processing {_names(names)}"
        return f"RIP took {_names(names)}; waiting for its result"


def look_for_job(layout: HotFolderLayout, job_id: str, names: Sequence[str]) -> JobSighting:
    """One look at every folder of ``layout`` for job ``job_id`` (files ``names``), no waiting."""
    names = tuple(str(n) for n in names)
    reachable = layout.input_dir.is_dir()
    return JobSighting(job_id, names, read_report(report_path(layout, job_id), job_id), reachable,
                       tuple(_present(layout.input_dir, names)) if reachable else (),
                       tuple(_present(layout.working_dir, names)),
                       tuple(_present(layout.success_dir, names)),
                       tuple(_present(layout.error_dir, names)))


def rejection(seen: JobSighting, layout: HotFolderLayout, device: str = "") -> PrinterFault:
    """The PrinterFault (``rip-rejected``) of a job that :attr:`JobSighting.rejected`."""
    rpath = report_path(layout, seen.job_id)
    where = (layout.error_dir / seen.in_error[0]) if seen.in_error else rpath
    return _rejected(device or hotfolder_device(layout), layout, seen.job_id, seen.report,
                     seen.in_error, where)


def _timeout(device: str, layout: HotFolderLayout, job_id: str, names: Sequence[str],
             elapsed: float, reachable: bool, in_input: Sequence[str],
             in_working: Sequence[str]) -> TransportTimeout:
    head = f"no result from the RIP for job {job_id} after {elapsed:.0f} s"
    if not reachable:
        return TransportTimeout(
            device, f"{head}: the hot folder {layout.input_dir} is not reachable",
            advice="mount the RIP's share again (or check the hotfolder:// path), then look at "
                   "the RIP to see whether it printed the job before resuming")
    taken = [n for n in names if n not in in_input]
    parts = []
    if in_input:
        parts.append(f"{_names(in_input)} still in the input folder {layout.input_dir}: the RIP "
                     f"never picked {'it' if len(in_input) == 1 else 'them'} up")
    if taken:
        where = (f" (now in its working folder {layout.working_dir})" if in_working else "")
        parts.append(f"the RIP took {_names(taken)}{where} and never reported a result")
    if not taken:
        advice = ("check that the RIP is running and that this hot folder is active (not paused) "
                  f"and polls {layout.input_dir}; the files are still there and will be picked "
                  "up once it runs, or delete them to cancel the job; then resume")
    else:
        advice = ("the RIP may have crashed mid-job: look at the RIP (its queue, job log"
                  + (f", {layout.working_dir}" if layout.working_dir else "")
                  + ") to see whether the tile printed before resuming, so that it is neither "
                    "printed twice nor lost")
    return TransportTimeout(device, f"{head}: " + "; ".join(parts), advice=advice)
