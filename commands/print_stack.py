"""``multilayer print`` (a whole stack, tile by tile, as a crash-safe job) and ``multilayer jobs``.

``multilayer print STACK --printer ID`` creates a job folder (:mod:`drivers.jobs.folder`: the
stack's digest, copies of the printer and tile profiles) under the jobs root, shows what will
happen (tiles, passes, time, cost, which face is up, which corner is marked), asks to go on, and
prints every tile through :class:`drivers.jobs.runner.JobRunner`, journalling each step.
``--resume JOB`` continues a stopped job; ``--dry-run`` prints on the simulated printer
(``sim://<model>?out=<job>/dry-run/sheets``) and then writes what the stack would look like
(:func:`drivers.jobs.dryrun.write_dry_run_pictures`) into ``<job>/dry-run/``. The device URI of a
dry run is stored without its ``out`` folder and completed from the job folder at run time. On a
flatbed's simulated RIP a dry run removes each tile's print file once the RIP's verdict is in
(``--keep-dry-run-files`` keeps them).

The device is checked (the driver is made) before the job folder is created, so a bad device is
exit 2 with no job left behind. The job folder is created with its first journal in one atomic
step; the job then always has a journal, and a folder without one is refused as damaged.

Exit codes: 0 every tile done (or skipped); 1 stopped on a printer error (a tile held or
failed: the message says what to do, then resume); 2 bad input (stack, profile, arguments,
unusable job or journal); 3 an operator decision is needed (interrupted tiles without
``--reprint/--skip/--printed``, or no terminal and no ``--yes``); 130 interrupted.
"""

from __future__ import annotations

import argparse
import contextlib
import fcntl
import json
import sys
from datetime import datetime
from pathlib import Path
from urllib.parse import quote

__all__ = ["add_parser", "add_jobs_parser", "run", "run_jobs", "dry_run_uri"]

_DRY_RUN_QUERY = "render_dpi=100&polls_per_pass=1"


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "print", help="print a whole stack tile by tile (a resumable job)",
        description="Print every layer of a stack folder, one tile at a time, as a crash-safe job "
                    "that can be resumed. Exit codes: 0 done, 1 a printer error stopped it (held "
                    "or failed tile), 2 bad input, 3 an operator decision is needed, "
                    "130 interrupted.")
    p.add_argument("stack", nargs="?", help="stack folder (not with --resume)")
    p.add_argument("--printer", help="printer profile id or .toml path (required for a new job)")
    p.add_argument("--tile", help="tile profile (default: the stack's)")
    p.add_argument("--device", help="device URI (default: the printer profile's default_uri; "
                                     "with --resume: the job's)")
    p.add_argument("--jobs-dir", dest="jobs_dir", help="jobs root (default $MULTILAYER_JOBS_DIR "
                                                       "or ~/.local/share/multilayer/jobs)")
    p.add_argument("--dry-run", dest="dry_run", action="store_true",
                   help="print on the simulated printer and write pictures of the result")
    p.add_argument("--yes", action="store_true", help="do not ask (automation): go on, and "
                                                      "confirm that held tiles were fixed")
    p.add_argument("--json", action="store_true", help="a JSON summary on stdout at the end")
    p.add_argument("--resume", metavar="JOB", help="continue a stopped job (id or folder)")
    for flag, what, which in (
            ("reprint", "print tile N again", "an interrupted, held or failed tile"),
            ("skip", "leave tile N out", "an interrupted, held or failed tile"),
            ("printed", "tile N printed completely: keep it", "an interrupted or held tile")):
        p.add_argument(f"--{flag}", type=int, action="append", default=[], metavar="N",
                       help=f"on resume, for {which}: {what}")
    p.add_argument("--timeout", type=float, default=10.0,
                   help="deadline per transfer, seconds (default 10)")
    p.add_argument("--keep-dry-run-files", dest="keep_files", action="store_true",
                   help="dry runs on a flatbed: keep each tile's print file (TIFF) in the "
                        "simulated RIP's folders (by default it is removed once the RIP's "
                        "verdict is in; its report stays)")
    p.add_argument("--allow-unverified-white", dest="allow_unverified", action="store_true",
                   help="ESC/P2 flatbeds: send to a real printer although the profile's white "
                        "channel byte is unverified")
    p.set_defaults(func=run)
    return p


def add_jobs_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser("jobs", help="list print jobs and their state",
                              description="List the print jobs under the jobs root, newest first.")
    p.add_argument("--jobs-dir", dest="jobs_dir", help="jobs root (as for print)")
    p.add_argument("--json", action="store_true", help="JSON on stdout")
    p.set_defaults(func=run_jobs)
    return p


def dry_run_uri(printer, folder: Path | None = None) -> str:
    """The simulated device of a dry run (``out`` in the job folder when ``folder`` is given).

    ALPS printers: ``sim://<model>``; flatbeds: the simulated RIP (``sim://rip``) when they have
    a hot folder, else the simulated ESC/P2 printer (``sim://escp2``).
    """
    if getattr(printer, "driver", "") == "flatbed":
        model, sub = ("rip", "rip") if "hotfolder" in printer.connections else ("escp2", "prints")
        uri = f"sim://{model}"
        if folder is not None:
            uri += "?out=" + quote(str(Path(folder) / "dry-run" / sub), safe="/")
        return uri
    from drivers.alps.simulator import MODELS

    model = printer.id if printer.id in MODELS else (
        "alps-md5000" if getattr(printer, "link", "packet") == "raw" else "alps-md5500")
    uri = f"sim://{model}?{_DRY_RUN_QUERY}"
    if folder is not None:
        uri += "&out=" + quote(str(Path(folder) / "dry-run" / "sheets"), safe="/")
    return uri


class _Fail(Exception):
    """Stop the command with an exit code and a message."""

    def __init__(self, code: int, message: str):
        super().__init__(message)
        self.code, self.message = code, message


@contextlib.contextmanager
def _job_lock(folder: Path):
    """One process per job: a second ``print --resume`` of a running job is refused."""
    fh = open(folder / ".lock", "a")
    try:
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise _Fail(2, f"{folder}: this job is being printed by another process right now") \
                from None
        yield
    finally:
        fh.close()


def _operator(args):
    from drivers.jobs.operator import AutoOperator, TerminalOperator

    if args.yes:
        return AutoOperator(yes=True, bars=sys.stderr.isatty())
    if sys.stdin.isatty():
        return TerminalOperator()
    return AutoOperator(yes=False)


def _decisions(args) -> dict[int, str]:
    out: dict[int, str] = {}
    for name in ("reprint", "skip", "printed"):
        for n in getattr(args, name):
            if n in out and out[n] != name:
                raise _Fail(2, f"tile {n}: --{out[n]} and --{name} contradict each other")
            out[n] = name
    if out and not args.resume:
        raise _Fail(2, "--reprint, --skip and --printed decide tiles of a stopped job: use them "
                       "with --resume JOB")
    return out


def _tile_seconds(t) -> float | None:
    """Seconds from the last ``sending`` to ``done`` in a tile's history."""
    start = end = None
    for h in t.history:
        if h["to"] == "sending":
            start = h["t"]
        elif h["to"] == "done" and h["from"] == "sent" and not h["note"].startswith("operator"):
            end = h["t"]                # not a tile the operator declared printed on resume
    if not (start and end) or end < start:
        return None
    parse = lambda s: datetime.strptime(s, "%Y-%m-%dT%H:%M:%S.%fZ")  # noqa: E731
    return round((parse(end) - parse(start)).total_seconds(), 3)


def _plan_text(driver, printer, tile, tiles: list[int], n: int, dry: bool) -> str:
    from drivers.jobs.operator import format_duration

    k = len(tiles)
    inks = driver.inks(tiles[0]) if tiles else []
    secs = printer.estimate_seconds(tile.id) * k
    cost = tile.cost_per_tile * k
    money = (f"none: a dry run (on the real printer {cost:.2f} {tile.currency})" if dry
             else f"{cost:.2f} {tile.currency} ({k} x {tile.cost_per_tile:.2f} {tile.currency} per "
                  f"tile, {tile.id})")
    which = "all" if k == n else f"{k} of {n}:"
    per = printer.estimate_seconds(tile.id)
    lines = [f"tiles: {which} {', '.join(map(str, tiles))}" if k != n else f"tiles: {n} (0 to {n - 1})",
             f"passes per tile: {len(inks)} ({' -> '.join(inks)})",
             f"estimated time: {format_duration(secs)} "
             f"({per:.3g} s per tile on {printer.id}, from its profile)",
             f"cost: {money}", f"device: {driver.device}"]
    lines += driver.setup_notes()
    return "\n".join("  " + line for line in lines)


def _load_new(args):
    from drivers.jobs.tile_driver import check_stack_fits_tile
    from fab.exchange.stack_folder import read_stack
    from commands.common import stack_tile
    from profiles import load_printer

    if not args.stack:
        raise _Fail(2, "give a stack folder to print, or --resume JOB")
    if not args.printer:
        raise _Fail(2, "--printer ID is required (e.g. --printer alps-md5500)")
    if args.dry_run and args.device:
        raise _Fail(2, "--dry-run prints on the simulated printer: leave out --device (or give "
                       "--device sim://... without --dry-run)")
    printer = load_printer(args.printer)
    stack = read_stack(args.stack, lazy="auto")  # a large tile's layers: one at a time
    tile = stack_tile(stack, args.stack, args.tile)
    check_stack_fits_tile(stack, tile, str(args.stack))
    return printer, tile, stack


def _driver(printer, tile, stack, device: str, args, *, dry: bool):
    """The job's TileDriver; every device check happens here, so a bad device is exit 2 before
    a job is created (or a resumed one is changed)."""
    from drivers.jobs.registry import make_tile_driver

    options = {"timeout_s": args.timeout}
    if getattr(printer, "driver", "") == "flatbed":
        options["allow_unverified"] = bool(getattr(args, "allow_unverified", False))
        options["keep_files"] = bool(getattr(args, "keep_files", False)) or not dry
    try:
        driver = make_tile_driver(printer, tile, stack, device, **options)
        args.open_drivers = getattr(args, "open_drivers", []) + [driver]
        return driver
    except (ValueError, OSError) as exc:
        raise _Fail(2, str(exc)) from None


#: Longer side of the dry run's pictures, pixels (larger stacks are shown area-averaged).
DRY_RUN_PX = 1024


def _dry_run_pictures(folder, driver, runner, journal, stack) -> list[str]:
    from drivers.jobs.dryrun import write_dry_run_pictures
    import numpy as np

    from fab.appearance.stack_look import preview_grid

    layers, labels = [], []
    # the pictures are bounded (a large tile's printed layers are area-averaged onto them)
    shape = preview_grid(stack.height_px, stack.width_px, DRY_RUN_PX)
    pitch_mm = stack.pixel_pitch_mm * stack.width_px / shape[1]
    for t in journal.tiles:
        if t.state == "done":
            prepared = runner.prepared.get(t.index) or driver.prepare(t.index)
            layers.append(driver.printed_layer(prepared, shape))
            labels.append(f"tile {t.index:02d}")
        else:
            layers.append(np.zeros(shape + (4,), np.float32))
            labels.append(f"tile {t.index:02d} ({t.state})")
    paths = write_dry_run_pictures(folder.path / "dry-run", layers, stack.z_mm,
                                   pitch_mm, stack.theta_max_deg, tile_labels=labels,
                                   kind=stack.kind)
    return [str(p) for p in paths]


def _summary(folder, journal, result, device: str, dry: bool, pictures: list[str]) -> dict:
    tiles = []
    for t in journal.tiles:
        tiles.append({"index": t.index, "state": t.state, "attempts": t.attempts,
                      "seconds": _tile_seconds(t), "message": t.message,
                      "passes": [{"ink": p.ink, "state": p.state} for p in t.passes]})
    return {"job_id": journal.job_id, "folder": str(folder.path), "device": device,
            "dry_run": dry, "outcome": result.outcome, "exit_code": result.exit_code,
            "message": result.message, "state": journal.summary()["state"],
            "printed_this_run": result.printed,
            "seconds": round(sum(t["seconds"] or 0.0 for t in tiles), 3), "tiles": tiles,
            "pictures": pictures}


def _report(summary: dict, as_json: bool) -> None:
    out = sys.stderr if as_json else sys.stdout
    print(f"\njob {summary['job_id']}: {summary['outcome']} ({summary['state']})", file=out)
    for t in summary["tiles"]:
        secs = f" ({t['seconds']:.1f} s)" if t["seconds"] is not None else ""
        note = f": {t['message'].splitlines()[0]}" if t["message"] and t["state"] != "done" else ""
        print(f"  tile {t['index']}: {t['state']}{secs}{note}", file=out)
    print(f"  folder: {summary['folder']}", file=out)
    if summary["pictures"]:
        print(f"  dry-run pictures: {Path(summary['pictures'][0]).parent}/ "
              f"({len(summary['pictures'])} files)", file=out)
    if summary["message"]:
        print(summary["message"], file=out)
    if as_json:
        print(json.dumps(summary, indent=1))


def run(args: argparse.Namespace) -> int:
    from drivers.jobs.folder import JobFolder, jobs_root
    from drivers.jobs.journal import JournalError
    from fab.exchange.stack_folder import StackFormatError
    from profiles import ProfileError

    try:
        return _run(args, JobFolder, jobs_root)
    except _Fail as exc:
        return _fail(args, exc.code, exc.message)
    except (ProfileError, StackFormatError, JournalError, ValueError) as exc:
        return _fail(args, 2, str(exc))
    finally:
        for driver in getattr(args, "open_drivers", []):
            _close(driver)


def _close(driver) -> None:
    """Release what a driver holds (a simulated RIP's thread); harmless twice."""
    close = getattr(driver, "close", None)
    if close is not None:
        close()


def _fail(args, code: int, message: str) -> int:
    if code == 2:                             # bad input: one line (an error's advice joined on)
        message = "; ".join(line.strip() for line in message.splitlines() if line.strip())
    print(f"multilayer print: {'error: ' if code == 2 else ''}{message}", file=sys.stderr)
    if args.json:
        outcome = {2: "bad-input", 3: "needs-decision"}.get(code, "stopped")
        print(json.dumps({"outcome": outcome, "exit_code": code, "message": message,
                          "job_id": args.resume}, indent=1))
    return code


def _run(args, JobFolder, jobs_root) -> int:
    from drivers.jobs.runner import (EXIT_DECISION, JobRunner, count_save, resolve_on_resume)
    from fab.exchange.stack_folder import read_stack

    decisions = _decisions(args)
    operator = _operator(args)
    root = jobs_root(args.jobs_dir).absolute()
    if args.resume:
        if args.stack or args.printer or args.tile or args.dry_run:
            raise _Fail(2, "--resume continues a job with its own stack and profiles: leave out "
                           "STACK, --printer, --tile and --dry-run")
        folder = JobFolder.open(args.resume, root)
    else:
        printer, tile, stack = _load_new(args)
        device = dry_run_uri(printer) if args.dry_run else (args.device or printer.default_uri)
        driver = _driver(printer, tile, stack, device, args, dry=args.dry_run)
        n = driver.n_tiles
        operator.say(f"print {args.stack} on {printer.id} ({tile.id}):\n"
                     + _plan_text(driver, printer, tile, list(range(n)), n, args.dry_run))
        inks = [driver.inks(k) for k in range(n)]
        _close(driver)                        # the job's own driver is made below
        if not operator.confirm(f"Print these {n} tiles?"):
            code = EXIT_DECISION if not operator.interactive else 130
            raise _Fail(code, "not started: nothing was printed"
                        + ("; pass --yes when there is no terminal" if code == 3 else ""))
        folder = JobFolder.create(root, Path(args.stack), printer, tile, device,
                                  dry_run=args.dry_run, inks_per_tile=inks)
        count_save()                          # the first journal, written with the folder
    hint = f"multilayer print --resume {folder.job_id}" + (
        f" --jobs-dir {args.jobs_dir}" if args.jobs_dir else "")
    with _job_lock(folder.path):
        dry = bool(folder.manifest["dry_run"])
        jp = folder.journal_path
        if args.resume:
            printer, tile = folder.load_profiles()
            folder.check_stack()
            stack = read_stack(folder.manifest["stack"]["path"], lazy="auto")
            if args.device and dry:
                raise _Fail(2, "a dry-run job prints on the simulator: leave out --device")
        device = (dry_run_uri(printer, folder.path) if dry else
                  args.device or folder.manifest["device"])
        driver = _driver(printer, tile, stack, device, args, dry=dry)
        journal = folder.load_journal()
        if journal.recovery_note:
            operator.say(f"note: the journal was recovered: {journal.recovery_note}")
        if args.resume:
            stop = resolve_on_resume(journal, jp, operator, decisions, resume_hint=hint,
                                     driver=driver)
            if stop is not None:
                return _finish(args, folder, journal, stop, device, dry, [])
            todo = [t.index for t in journal.tiles if t.state == "pending"]
            if todo:
                operator.say(f"resume job {folder.job_id}:\n"
                             + _plan_text(driver, printer, tile, todo, driver.n_tiles, dry))
                if not operator.confirm(f"Print the remaining {len(todo)} tile(s)?"):
                    code = EXIT_DECISION if not operator.interactive else 130
                    raise _Fail(code, f"stopped before the remaining tiles (the decisions above "
                                      f"are saved). Resume later with: {hint}")
        else:
            operator.say(f"job {folder.job_id}: {folder.path}")
        if dry:
            (folder.path / "dry-run").mkdir(exist_ok=True)
            operator.say(f"dry run: the simulated printer's files and the pictures go to "
                         f"{folder.path / 'dry-run'}")
        runner = JobRunner(journal, jp, driver, operator, resume_hint=hint)
        result = runner.run()
        pictures = []
        if dry and result.exit_code == 0:
            pictures = _dry_run_pictures(folder, driver, runner, journal, stack)
        return _finish(args, folder, journal, result, device, dry, pictures)


def _finish(args, folder, journal, result, device, dry, pictures) -> int:
    summary = _summary(folder, journal, result, device, dry, pictures)
    _report(summary, args.json)
    return result.exit_code


def run_jobs(args: argparse.Namespace) -> int:
    from drivers.jobs.folder import jobs_root, list_jobs

    root = jobs_root(args.jobs_dir)
    rows = []
    for job, summary in list_jobs(root):
        m = job.manifest
        rows.append({"job_id": job.job_id, "folder": str(job.path),
                     "state": summary.get("state", "broken"), "error": summary.get("error"),
                     "n_tiles": summary.get("n_tiles", m.get("n_tiles")),
                     "counts": summary.get("counts", {}),
                     "interrupted": summary.get("interrupted", []),
                     "uncertain": summary.get("uncertain", []),
                     "recovery_note": summary.get("recovery_note", ""),
                     "printer": m.get("printer", {}).get("id"), "tile": m.get("tile", {}).get("id"),
                     "stack": m.get("stack", {}).get("path"), "device": m.get("device"),
                     "dry_run": m.get("dry_run"), "created": m.get("created")})
    if args.json:
        print(json.dumps({"jobs_dir": str(root), "jobs": rows}, indent=1))
        return 0
    if not rows:
        print(f"no print jobs in {root}")
        return 0
    print(f"{'JOB':<28} {'STATE':<15} {'DONE':>7}  {'PRINTER':<14} {'TILE':<18} STACK")
    for r in rows:
        done = f"{r['counts'].get('done', 0)}/{r['n_tiles']}" if r["counts"] else "-"
        state = r["state"] + (" (dry run)" if r["dry_run"] else "")
        print(f"{r['job_id']:<28} {state:<15} {done:>7}  {r['printer'] or '-':<14} "
              f"{r['tile'] or '-':<18} {r['stack'] or '-'}")
        if r["error"]:
            print(f"  {r['error']}")
        elif r["interrupted"]:
            print(f"  interrupted tiles {r['interrupted']}: resume to decide about them")
        if r["uncertain"]:
            print(f"  tile {r['uncertain'][0]} may have been started by a lost save: resume to "
                  f"decide about it")
        if r["recovery_note"]:
            print(f"  note: the journal was recovered: {r['recovery_note']}")
    return 0
