"""A simulated RIP polling a hot folder: settle time, tickets, working/success/error, reports.

It behaves like the RIPs of ``shared/specs/hotfolder.md``:

* it polls ``input_dir`` **non-recursively** (subfolders, including the drop's staging folder
  and its own ``working`` folder, are invisible) but considers **every** regular file in it,
  hidden or not (Caldera picks up temp files);
* a file is taken once its size and mtime have been unchanged for ``settle_s`` seconds, observed
  across polls (Caldera's settle timeout, default 5 s); ``settle_s=0`` takes a file on first
  sight: the "impatient RIP" that catches non-atomic writers;
* ``ticket="none"``: each file is its own job, job id = the file's stem. Otherwise (``durst``,
  ``printfactory``, ``json``) a job starts only when its ticket (``*.xml`` / ``*.json``) has
  settled and every file it names is present and settled (Ricoh ProcessDirector); data files
  without a ticket wait; a ticket that does not parse is a failed job (its problem says why).
  The job id is the ticket's (Durst ``externalId``, JSON ``job_id``; PrintFactory: the ticket's
  file stem) when it is a safe file name, else the ticket's file stem;
* taking a job moves its files (ticket included) into the working folder
  (``layout.working_dir``, default ``input_dir/working``; Kodak's ``Working/``), hashes them
  (:attr:`SimulatedRip.picked`) and runs the validator on each print file; after the processing
  time a printable job's files move to ``success_dir`` (deleted when None, as Caldera does),
  a failed job's to ``error_dir`` (deleted when None).

**Validator.** ``validator(path, ticket_info_or_None) -> Inspection(problems, preview)``; None
accepts anything. A validator that raises counts as a problem. :attr:`PickRecord.complete` is
False when the file's inspection has a problem starting with ``truncated``, ``incomplete``,
``cannot read`` or ``cannot parse`` (:data:`TRUNCATION_PREFIXES`): validators should word a
short file that way. Without a validator ``complete`` is True (nothing looked).

**Results**, in this order, when a job finishes: the preview PNG ``out/<job_id>.png`` (printed
jobs whose first print file's inspection has a preview; further files' previews are
``out/<job_id>-<n>.png``), the ledger line, the report ``report_dir/<job_id>.json`` (format in
:mod:`drivers.hotfolder.watch`), then the files leave the working folder. So whoever sees the
report finds the preview and ledger line already written, and whoever sees the files gone from
the working folder finds the report.

**Ledger.** With ``out``, each finished job appends one fsynced JSON line to ``out/rip.jsonl``
(:data:`LEDGER_NAME`): ``{"index", "job_id", "status", "reason", "problems", "files": [{"name",
"size", "sha256"}], "preview", "utc"}`` (:func:`read_ledger`).

Faults (``faults=`` names or a comma-separated string; ``after=N``):

==========  =====================================================================================
``reject``  every job after the first N is rejected: problem and reason
            ``"rejected by the simulated RIP (fault=reject)"`` (:data:`REJECT_REASON`)
``crash``   the RIP takes job N+1 into the working folder and stops for good: the thread ends,
            :meth:`~SimulatedRip.poll_once` does nothing more; the files stay in working, no
            report is written (:attr:`~SimulatedRip.crashed`)
``silent``  never picks anything up (a stopped RIP or a paused hot folder)
``slow``    each job stays in the working folder ``process_s`` seconds (:data:`SLOW_S` when
            ``process_s`` is 0); ``process_s`` applies without the fault too
==========  =====================================================================================

Public objects: :class:`SimulatedRip`, :class:`Inspection`, :class:`PickRecord`,
:class:`JobRecord`, :data:`Validator`, :data:`FAULTS`, :data:`LEDGER_NAME`, :data:`SLOW_S`,
:data:`REJECT_REASON`, :data:`TRUNCATION_PREFIXES`, :func:`read_ledger`, :func:`main`.
"""

from __future__ import annotations

import errno as _errno
import hashlib
import importlib
import os
import shutil
import threading
import time
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

from drivers.sim_support import (append_jsonl, parse_faults, query_options, read_jsonl,
                                  seconds, whole_number, write_png_atomic)


from .tickets import (TICKET_SUFFIX, TICKETS, TicketError, TicketInfo, check_job_id,
                      read_ticket)
from .watch import HotFolderLayout, write_report

__all__ = ["SimulatedRip", "Inspection", "PickRecord", "JobRecord", "Validator", "FAULTS",
           "LEDGER_NAME", "SLOW_S", "REJECT_REASON", "TRUNCATION_PREFIXES", "read_ledger",
           "main"]

FAULTS = ("reject", "crash", "silent", "slow")
LEDGER_NAME = "rip.jsonl"
#: Processing time of the ``slow`` fault when ``process_s`` is 0, s.
SLOW_S = 2.0
REJECT_REASON = "rejected by the simulated RIP (fault=reject)"
#: Problems that mean "the file was not complete" (lower case prefixes).
TRUNCATION_PREFIXES = ("truncated", "incomplete", "cannot read", "cannot parse")


@dataclass
class Inspection:
    """What a validator says about one print file.

    ``problems``: empty = printable; ``preview``: an (H, W, 3|4) uint8 image of what would be
    printed (or None).
    """

    problems: list[str]
    preview: np.ndarray | None = None


#: ``validator(print file path, its ticket or None) -> Inspection``.
Validator = Callable[[Path, "TicketInfo | None"], Inspection]


@dataclass
class PickRecord:
    """One file the RIP picked up: ``time`` is the wall-clock pick-up time (``time.time()``)."""

    name: str
    size: int
    sha256: str
    time: float
    complete: bool
    job_id: str = ""


@dataclass
class JobRecord:
    """One finished job: ``status`` ``"printed"`` or ``"error"``; ``preview`` the PNG written."""

    job_id: str
    status: str
    problems: list[str]
    files: list[str]
    preview: Path | None = None
    reason: str = ""
    report: Path | None = None
    index: int = 0
    sha256: dict[str, str] = field(default_factory=dict)


@dataclass
class _Job:
    index: int
    job_id: str
    names: list[str]
    ticket: TicketInfo | None
    due: float
    problems: list[str]
    previews: list[np.ndarray]
    sha256: dict[str, str]
    sizes: dict[str, int]


def read_ledger(out: str | os.PathLike) -> list[dict]:
    """The lines of ``out/rip.jsonl`` (empty if none); a torn last line is ignored."""
    return read_jsonl(Path(out) / LEDGER_NAME)


def _move(src: Path, dst: Path) -> None:
    dst.parent.mkdir(parents=True, exist_ok=True)
    try:
        os.replace(src, dst)
    except OSError as exc:
        if exc.errno != _errno.EXDEV:
            raise
        shutil.move(os.fspath(src), os.fspath(dst))


class SimulatedRip:
    """A RIP polling ``layout.input_dir`` (see the module docstring).

    Parameters
    ----------
    layout : HotFolderLayout
        Its folders (the working folder defaults to ``input_dir/working``).
    validator : Validator, optional
        Inspects each print file (None: everything prints).
    ticket : str
        ``"none"`` or a ticket kind of :data:`drivers.hotfolder.tickets.TICKETS`.
    settle_s : float
        Seconds a file's size and mtime must stay unchanged before it is taken (0: at once).
    poll_s : float
        Poll interval of :meth:`start` / :meth:`serve_forever`, s.
    faults : str or iterable of str
        Names from :data:`FAULTS`.
    after : int
        Jobs handled normally before ``reject`` / ``crash`` strike.
    process_s : float
        Seconds each job stays in the working folder.
    out : path, optional
        Folder for previews and the ledger.
    clock : callable
        Monotonic time source, s (tests pass a fake one).

    Attributes
    ----------
    picked : list of PickRecord
        Every file picked up, in order.
    finished : list of JobRecord
        Every finished job, in order.
    crashed : bool
        The ``crash`` fault struck.
    errors : list of Exception
        Exceptions raised by polls of the background thread (it keeps polling).
    """

    def __init__(self, layout: HotFolderLayout, *, validator: Validator | None = None,
                 ticket: str = "none", settle_s: float = 5.0, poll_s: float = 0.5,
                 faults: str | Iterable[str] = (), after: int = 0, process_s: float = 0.0,
                 out: str | os.PathLike | None = None,
                 clock: Callable[[], float] = time.monotonic):
        if ticket not in TICKETS:
            raise ValueError(f"unknown ticket kind {ticket!r}: use one of {', '.join(TICKETS)}")
        self.layout = layout
        self.working_dir = layout.working_dir or layout.input_dir / "working"
        for name, folder in (("success", layout.success_dir), ("error", layout.error_dir),
                             ("report", layout.report_dir), ("working", self.working_dir)):
            if folder is not None and os.path.abspath(folder) == os.path.abspath(
                    layout.input_dir):
                raise ValueError(f"the {name} folder must not be the input folder "
                                 f"{layout.input_dir}: the RIP would take its own output")
        self.validator = validator
        self.ticket = ticket
        self.settle_s, self.poll_s = float(settle_s), max(float(poll_s), 1e-3)
        self.faults = parse_faults(faults, FAULTS, "RIP fault")
        self.after = int(after)
        self.process_s = float(process_s)
        if self.process_s <= 0 and "slow" in self.faults:
            self.process_s = SLOW_S
        self.out = Path(out) if out else None
        self.clock = clock
        self.picked: list[PickRecord] = []
        self.finished: list[JobRecord] = []
        self.crashed = False
        self.errors: list[Exception] = []
        self._seen: dict[str, tuple[tuple[int, int], float]] = {}
        self._busy: list[_Job] = []
        self._taken = 0
        self._lock = threading.RLock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    @classmethod
    def from_query(cls, layout: HotFolderLayout, query: Mapping[str, str], *,
                   validator: Validator | None = None) -> "SimulatedRip":
        """Build from URI query keys (strings): ``fault`` (comma-separated), ``after``,
        ``settle_s``, ``poll_s``, ``process_s``, ``ticket``, ``out``."""
        kw = query_options(query, {"after": whole_number(0), "settle_s": seconds, "poll_s": seconds,
                                   "process_s": seconds, "ticket": str, "out": str, "fault": str},
                           what="simulated RIP")
        if "fault" in kw:
            kw["faults"] = kw.pop("fault")
        return cls(layout, validator=validator, **kw)

    # ------------------------------------------------------------------ polling
    def poll_once(self) -> list[str]:
        """One scan: finish due jobs, take settled ones; returns the job ids finished."""
        with self._lock:
            if self.crashed or "silent" in self.faults:
                return []
            done = self._finish_due()
            for names, info, problems in self._ready_jobs():
                job = self._take(names, info, problems)
                if self.crashed:
                    return done
                if job is not None:
                    done += self._finish_due()
            return done

    def _scan(self) -> set[str]:
        now = self.clock()
        files: dict[str, tuple[int, int]] = {}
        try:
            with os.scandir(self.layout.input_dir) as it:
                for entry in it:
                    try:
                        if entry.is_file(follow_symlinks=False):
                            st = entry.stat(follow_symlinks=False)
                            files[entry.name] = (st.st_size, st.st_mtime_ns)
                    except FileNotFoundError:
                        continue
        except (FileNotFoundError, NotADirectoryError):
            files = {}
        for name, sig in files.items():
            prev = self._seen.get(name)
            if prev is None or prev[0] != sig:
                self._seen[name] = (sig, now)
        for name in [n for n in self._seen if n not in files]:
            del self._seen[name]
        return {name for name, (_sig, since) in self._seen.items()
                if self.settle_s <= 0 or now - since >= self.settle_s}

    def _ready_jobs(self) -> list[tuple[list[str], TicketInfo | None, list[str]]]:
        settled = self._scan()
        if self.ticket == "none":
            return [([name], None, []) for name in sorted(settled)]
        suffix = TICKET_SUFFIX[self.ticket]
        jobs, claimed = [], set()
        for name in sorted(n for n in settled if n.lower().endswith(suffix)):
            try:
                info = read_ticket(self.ticket, (self.layout.input_dir / name).read_bytes(),
                                   source=name)
            except FileNotFoundError:
                continue
            except (OSError, TicketError) as exc:
                jobs.append(([name], None, [f"cannot parse the ticket: {exc}"]))
                claimed.add(name)
                continue
            needed = [f for f in dict.fromkeys(info.files) if f != name]
            if needed and all(f in settled and f not in claimed for f in needed):
                jobs.append((needed + [name], info, []))
                claimed.update(needed + [name])
        return jobs

    def _take(self, names: list[str], info: TicketInfo | None,
              problems: list[str]) -> _Job | None:
        work = self.working_dir
        work.mkdir(parents=True, exist_ok=True)
        moved = []
        for name in names:
            try:
                os.replace(self.layout.input_dir / name, work / name)
            except FileNotFoundError:          # someone else took it: put the rest back
                for m in moved:
                    os.replace(work / m, self.layout.input_dir / m)
                return None
            moved.append(name)
            self._seen.pop(name, None)
        self._taken += 1
        index = self._taken
        job_id = Path(names[-1]).stem or names[-1]      # the ticket's (or the file's) stem
        if info is not None:
            try:                                          # the ticket's id names the report:
                job_id = check_job_id(info.job_id)        # only if it is a safe file name
            except ValueError:
                pass
        sha, sizes, records = {}, {}, []
        for name in names:
            data = (work / name).read_bytes()
            sha[name], sizes[name] = hashlib.sha256(data).hexdigest(), len(data)
            records.append(PickRecord(name, len(data), sha[name], time.time(), True, job_id))
        self.picked.extend(records)
        if "crash" in self.faults and index == self.after + 1:
            self.crashed = True
            self._stop.set()
            return None
        is_ticket = {r.name: (info is not None and r.name == names[-1]) for r in records}
        previews: list[np.ndarray] = []
        problems = list(problems)
        if problems:                              # a ticket that does not parse
            records[-1].complete = False
        data_records = [r for r in records if not is_ticket[r.name]]
        for record in data_records if not problems else []:
            own = self._inspect(work / record.name, info)
            record.complete = not any(p.strip().lower().startswith(TRUNCATION_PREFIXES)
                                      for p in own.problems)
            prefix = f"{record.name}: " if len(data_records) > 1 else ""
            problems.extend(prefix + p for p in own.problems)
            if own.preview is not None:
                previews.append(own.preview)
        if "reject" in self.faults and index > self.after:
            problems.insert(0, REJECT_REASON)
        job = _Job(index, job_id, list(names), info, self.clock() + self.process_s, problems,
                   previews, sha, sizes)
        self._busy.append(job)
        return job

    def _inspect(self, path: Path, info: TicketInfo | None) -> Inspection:
        if self.validator is None:
            return Inspection([])
        try:
            result = self.validator(path, info)
        except Exception as exc:                  # a validator bug is the job's problem
            return Inspection([f"the validator failed: {type(exc).__name__}: {exc}"])
        if not isinstance(result, Inspection):
            return Inspection([f"the validator returned {type(result).__name__}, not an "
                               f"Inspection"])
        return result

    def _finish_due(self) -> list[str]:
        now = self.clock()
        done = []
        for job in [j for j in self._busy if j.due <= now]:
            self._busy.remove(job)
            self._finish(job)
            done.append(job.job_id)
        return done

    def _finish(self, job: _Job) -> None:
        status = "error" if job.problems else "printed"
        reason = job.problems[0] if job.problems else "printed"
        preview = None
        if self.out is not None:
            self.out.mkdir(parents=True, exist_ok=True)
            if status == "printed":
                for k, image in enumerate(job.previews):
                    path = self.out / (f"{job.job_id}.png" if k == 0 else
                                       f"{job.job_id}-{k + 1}.png")
                    write_png_atomic(path, image)
                    preview = preview or path
            self._write_ledger(job, status, reason, preview)
        report = write_report(self.layout, job.job_id, status, reason=reason, files=job.names,
                              problems=job.problems, sha256=job.sha256)
        dest = self.layout.success_dir if status == "printed" else self.layout.error_dir
        for name in job.names:
            src = self.working_dir / name
            if dest is None:
                src.unlink(missing_ok=True)
            else:
                _move(src, dest / name)
        self.finished.append(JobRecord(job.job_id, status, list(job.problems), list(job.names),
                                       preview, reason, report, job.index, dict(job.sha256)))

    def _write_ledger(self, job: _Job, status: str, reason: str, preview: Path | None) -> None:
        append_jsonl(self.out / LEDGER_NAME, {
            "index": job.index, "job_id": job.job_id, "status": status, "reason": reason,
            "problems": job.problems,
            "files": [{"name": n, "size": job.sizes[n], "sha256": job.sha256[n]}
                      for n in job.names],
            "preview": None if preview is None else preview.name,
            "utc": datetime.now(timezone.utc).strftime("%Y-%m-%dT%H:%M:%S.%fZ")})

    # ------------------------------------------------------------------ running
    def serve_forever(self, stop: threading.Event | None = None) -> None:
        """Poll every ``poll_s`` until ``stop`` is set (or the ``crash`` fault strikes)."""
        stop = stop if stop is not None else self._stop
        while not stop.is_set() and not self.crashed:
            try:
                self.poll_once()
            except Exception as exc:              # keep serving, as a RIP would; keep the error
                self.errors.append(exc)
            stop.wait(self.poll_s)

    def serve_reporting(self, say: Callable[[str], None]) -> int:
        """Poll in this thread, telling ``say`` each finished job, until Ctrl-C (returns 0) or the
        ``crash`` fault strikes (returns 1): the loop of the command-line RIPs."""
        seen = 0
        try:
            while not self.crashed:
                self.poll_once()
                for job in self.finished[seen:]:
                    why = f": {'; '.join(job.problems)}" if job.problems else ""
                    say(f"{job.job_id}: {job.status}{why}")
                seen = len(self.finished)
                time.sleep(self.poll_s)
        except KeyboardInterrupt:
            return 0
        say(f"the simulated RIP crashed (fault=crash): the job it took stays in "
            f"{self.working_dir}")
        return 1

    def start(self) -> None:
        """Poll in a daemon thread until :meth:`stop`."""
        if self._thread is not None and self._thread.is_alive():
            return
        self._stop.clear()
        self._thread = threading.Thread(target=self.serve_forever, args=(self._stop,),
                                        name="simulated-rip", daemon=True)
        self._thread.start()

    def stop(self, timeout_s: float = 5) -> None:
        """Stop the thread of :meth:`start` (waits up to ``timeout_s``)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout_s)
            self._thread = None

    @property
    def running(self) -> bool:
        """The background thread is alive."""
        return self._thread is not None and self._thread.is_alive()

    def wait_finished(self, n: int, timeout_s: float = 10.0) -> bool:
        """Wait until ``n`` jobs have finished (True) or ``timeout_s`` passed (False)."""
        end = time.monotonic() + timeout_s
        while len(self.finished) < n:
            if time.monotonic() >= end or self.crashed:
                return len(self.finished) >= n
            time.sleep(min(self.poll_s, 0.01))
        return True

    def __enter__(self) -> "SimulatedRip":
        self.start()
        return self

    def __exit__(self, *exc) -> None:
        self.stop()


def _load_validator(spec: str) -> Validator:
    module, _, name = spec.partition(":")
    if not module or not name:
        raise ValueError(f"--validator wants MODULE:FUNCTION, not {spec!r}")
    return getattr(importlib.import_module(module), name)


def main(argv: list[str] | None = None) -> int:
    """``python -m drivers.hotfolder.simulator INPUT [options]``: run a simulated RIP."""
    import argparse

    p = argparse.ArgumentParser(prog="python -m drivers.hotfolder.simulator",
                                description="A simulated RIP polling a hot folder.")
    p.add_argument("input", help="the hot folder (relative folders below resolve against it)")
    p.add_argument("--success", default="success")
    p.add_argument("--error", default="error")
    p.add_argument("--reports", default="reports")
    p.add_argument("--working", default="working")
    p.add_argument("--ticket", default="none", choices=TICKETS)
    p.add_argument("--settle-s", type=float, default=5.0)
    p.add_argument("--poll-s", type=float, default=0.5)
    p.add_argument("--process-s", type=float, default=0.0)
    p.add_argument("--fault", default="", help=f"comma-separated: {', '.join(FAULTS)}")
    p.add_argument("--after", type=int, default=0)
    p.add_argument("--out", default=None, help="folder for previews and rip.jsonl")
    p.add_argument("--validator", default=None, help="MODULE:FUNCTION")
    args = p.parse_args(argv)
    layout = HotFolderLayout.from_uri_path(args.input, args.success, args.error, args.reports,
                                           args.working)
    layout.input_dir.mkdir(parents=True, exist_ok=True)
    rip = SimulatedRip(layout, validator=_load_validator(args.validator) if args.validator
                       else None, ticket=args.ticket, settle_s=args.settle_s,
                       poll_s=args.poll_s, faults=args.fault, after=args.after,
                       process_s=args.process_s, out=args.out)
    print(f"simulated RIP polling {layout.input_dir} (ctrl-C to stop)", flush=True)
    return rip.serve_reporting(lambda text: print(text, flush=True))


if __name__ == "__main__":          # pragma: no cover
    raise SystemExit(main())
