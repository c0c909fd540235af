"""The tile-by-tile print flow: load, send, wait, record; errors, Ctrl-C and resume.

Per tile (DESIGN section 8; the journal is saved after every step, and a step that acts on the
printer only starts once the save before it has returned):

1. the operator loads the film (``Operator.confirm``; a simulated or file device needs no hands:
   the runner only says what the operator would do);
2. journal ``sending`` + save; the bytes go out with a progress bar;
3. all bytes acknowledged: ``sent`` + save;
4. while the printer prints, each pass the status shows on the head: earlier passes ``done``,
   this one ``printing`` + save;
5. the printer reports the sheet done: every pass ``done``, tile ``done`` + save.

**Errors** go through :func:`drivers.jobs.errors.classify`: RETRY_NOW / RETRY_LATER put the
tile back to ``pending`` and send it again within the :class:`~drivers.jobs.errors.RetryPolicy`
budgets (never once the tile is ``sent``: the printer has the whole sheet, so that is a HOLD);
HOLD journals it ``held`` with the message and the advice, STOP ``failed``; either way
the run stops and the operator is told what to do and to resume with ``multilayer print --resume
JOB``. **Ctrl-C** stops after saving and says what state the tile is in and what that means at
the printer.

**Devices with records.** When the driver names each send (``begin_send``: a hot folder's job id
and file names), the name is journalled in the same save as ``sending``, before anything reaches
the device. On Ctrl-C, and again on resume, the driver's ``settle_send`` reads the device's records
(the RIP's success and error folders, its reports; files it has not taken are withdrawn first):
a tile the RIP printed becomes ``done``, one it rejected ``held``, one whose files were withdrawn
``pending``, all without asking; only what the records cannot tell goes to the operator.

**Resume** (:func:`resolve_on_resume`): tiles left ``sending``/``sent`` by a crash, and after a
fallback to the journal's backup the first tile that is not finished (the lost save may have
started it), are decided by the operator (asked on a terminal; otherwise ``--reprint``/``--skip``/
``--printed``, and without them no decision is applied and the result is
:data:`EXIT_DECISION`); held tiles are printed again once the operator confirms the fix, or kept
as printed (``--printed``: e.g. the RIP's verdict came after the deadline), or skipped; failed
tiles are printed again or skipped.

**Test hook.** With the environment variable ``MULTILAYER_TEST_KILL_AFTER_SAVE=N`` the process
SIGKILLs itself right after its N-th journal save (counted per process by :func:`count_save`,
which :func:`save_journal`, every save of the print flow, calls; the first journal is written
with the job folder, which counts as save 1). ``tests/drivers/test_print_crash.py`` uses it to
kill a print at every state transition; it has no other use.

Public objects: :class:`JobRunner`, :class:`RunResult`, :func:`resolve_on_resume`,
:func:`save_journal`, :func:`count_save`, :data:`KILL_ENV`, the exit codes :data:`EXIT_DONE` (0), :data:`EXIT_PRINTER`
(1), :data:`EXIT_INPUT` (2), :data:`EXIT_DECISION` (3), :data:`EXIT_INTERRUPTED` (130), and the
operators :class:`Operator`, :class:`TerminalOperator`, :class:`AutoOperator`.
"""

from __future__ import annotations

import os
import signal
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

from .errors import HOLD, RETRY_LATER, RETRY_NOW, Disposition, RetryPolicy, classify
from .journal import VERDICTS, Journal, JournalError
from .operator import AutoOperator, Operator, TerminalOperator
from .tile_driver import PreparedTile, SendVerdict, TileDriver, TileStatus

__all__ = ["JobRunner", "RunResult", "resolve_on_resume", "save_journal", "count_save",
           "settle_tile", "KILL_ENV",
           "EXIT_DONE", "EXIT_PRINTER", "EXIT_INPUT", "EXIT_DECISION", "EXIT_INTERRUPTED",
           "DECISIONS", "Operator", "TerminalOperator", "AutoOperator", "describe_tile_state"]

EXIT_DONE, EXIT_PRINTER, EXIT_INPUT, EXIT_DECISION, EXIT_INTERRUPTED = 0, 1, 2, 3, 130
KILL_ENV = "MULTILAYER_TEST_KILL_AFTER_SAVE"
DECISIONS = ("reprint", "skip", "printed")

_saves = 0


def count_save() -> None:
    """Count one journal save; under the test hook (:data:`KILL_ENV` = N) SIGKILL at save N."""
    global _saves
    _saves += 1
    limit = os.environ.get(KILL_ENV, "").strip()
    if limit and _saves == int(limit):
        os.kill(os.getpid(), signal.SIGKILL)


def save_journal(journal: Journal, path: Path) -> None:
    """``journal.save(path)``, then :func:`count_save`."""
    journal.save(path)
    count_save()


def forget_send(driver: object, device_job: dict) -> None:
    """Let the driver drop the device records of a send the journal no longer needs (a hot
    folder's tombstones: see :meth:`drivers.flatbed.tile_driver.HotFolderTileDriver.forget_send`).
    Called only after the journal that stops referring to it is saved; a cleanup that fails
    leaves records behind and changes nothing else."""
    forget = getattr(driver, "forget_send", None)
    if forget is None:
        return
    try:
        forget(device_job)
    except Exception:  # noqa: BLE001 - leftover records are harmless
        pass


def settle_tile(journal: Journal, index: int, driver: object) -> SendVerdict | None:
    """Ask the driver's device what became of tile ``index``'s last send and apply a conclusive
    answer (:meth:`Journal.settle`). None when the driver keeps no records or the tile has no
    journalled send, else the verdict (``unknown``, or one that did not apply, changes nothing).
    The journal is not saved here."""
    look = getattr(driver, "settle_send", None)
    t = journal.tile(index)
    if look is None or t.device_job is None or t.state not in ("sending", "sent", "held"):
        return None
    try:
        verdict = look(t.device_job)
    except Exception as exc:  # noqa: BLE001 - a look that fails tells nothing
        return SendVerdict("unknown", f"could not read the device's records ({exc})")
    if verdict.verdict in VERDICTS:
        journal.settle(index, verdict.verdict, verdict.text)
    return verdict


@dataclass
class RunResult:
    """How a run (or a resume check) ended.

    ``outcome``: ``done``, ``held``, ``failed``, ``interrupted``, ``stopped`` (the operator said
    no), ``needs-decision`` or ``bad-input``; ``exit_code`` the command's; ``tile`` where it
    stopped; ``printed`` the tiles printed in this run; ``seconds`` per printed tile.
    """

    outcome: str
    exit_code: int
    message: str = ""
    tile: int | None = None
    printed: list[int] = field(default_factory=list)
    seconds: dict[int, float] = field(default_factory=dict)


def describe_tile_state(journal: Journal, index: int, *, stopping: bool = True,
                        device: str = "") -> str:
    """What tile ``index``'s journal state means at the printer, for the operator.

    ``stopping``: said when the run stops (adds what happens on resume); ``device``: what the
    device's records say about it (:func:`settle_tile`), added when given.
    """
    t = journal.tile(index)
    passes = ", ".join(f"{p.ink} {p.state}" for p in t.passes)
    ask = "; on resume you will be asked whether it printed" if stopping else ""
    seen = f" ({device})" if device else ""
    if t.state == "pending" and index in journal.uncertain():
        return (f"tile {index} is pending in the journal's backup, but the backup is one save "
                f"older than the damaged journal: that lost save may have started sending it, "
                f"so the printer may have printed part of it (or nothing)")
    if t.state in ("sending", "sent") and seen:
        what = "was being sent" if t.state == "sending" else "had been sent completely"
        return f"tile {index} {what}{seen}{ask}"
    if t.state == "sending":
        return (f"tile {index} was being sent: the printer may have printed part of it (or "
                f"nothing){ask}")
    if t.state == "sent":
        return (f"tile {index} had been sent completely: the printer had all of it and went on "
                f"printing it by itself (passes journalled: {passes}){ask}")
    if t.state == "pending":
        return f"tile {index} was not started: nothing was sent; it is printed on resume"
    return f"tile {index} is {t.state}"


class JobRunner:
    """Print the pending tiles of one journal, in order, through ``driver``.

    Parameters
    ----------
    journal : Journal
        Loaded or new; saved to ``journal_path`` after every change.
    driver : TileDriver
    operator : Operator
    resume_hint : str
        The command that resumes this job (told on every stop).
    policy : RetryPolicy, optional
    sleep, clock : callables
        ``time.sleep`` / ``time.monotonic`` (tests replace them).
    """

    def __init__(self, journal: Journal, journal_path: Path, driver: TileDriver,
                 operator: Operator, *, resume_hint: str = "", policy: RetryPolicy | None = None,
                 sleep: Callable[[float], None] = time.sleep,
                 clock: Callable[[], float] = time.monotonic):
        self.journal, self.journal_path = journal, Path(journal_path)
        self.driver, self.operator = driver, operator
        self.resume_hint = resume_hint or f"multilayer print --resume {journal.job_id}"
        self.policy = policy or RetryPolicy()
        self.sleep, self.clock = sleep, clock
        self.prepared: dict[int, PreparedTile] = {}
        self._tile: int | None = None
        self._pass: int | None = None
        self._began = False
        self._started = self._last_seconds = 0.0

    # ------------------------------------------------------------------ helpers
    def save(self) -> None:
        save_journal(self.journal, self.journal_path)

    def _progress(self, label: str, fraction: float, detail: str = "") -> None:
        draw = getattr(self.operator, "progress", None)
        if draw is not None:
            draw(label, fraction, detail)

    def _stop_text(self) -> str:
        return f"The job is saved. Resume it with: {self.resume_hint}"

    # ------------------------------------------------------------------ the run
    def run(self) -> RunResult:
        """Print every pending tile; stop at the first hold, failure, refusal or Ctrl-C."""
        result = RunResult("done", EXIT_DONE)
        n = len(self.journal.tiles)
        for t in self.journal.tiles:
            if t.state in ("done", "skipped"):
                continue
            if t.state != "pending":
                return RunResult("needs-decision", EXIT_DECISION,
                                 f"tile {t.index} is {t.state}: resume the job to decide about "
                                 f"it ({self.resume_hint})", t.index, result.printed,
                                 result.seconds)
            step = self._print_tile(t.index, n)
            if step is not None:
                step.printed, step.seconds = result.printed, result.seconds
                return step
            result.printed.append(t.index)
            result.seconds[t.index] = self._last_seconds
        for t in self.journal.tiles:             # settled for good: nothing asks about them again
            if t.device_job is not None:
                forget_send(self.driver, t.device_job)
        done = sum(t.state == "done" for t in self.journal.tiles)
        skipped = sum(t.state == "skipped" for t in self.journal.tiles)
        result.message = (f"all {n} tiles finished: {done} printed"
                          + (f", {skipped} skipped" if skipped else ""))
        return result

    def _prepare(self, index: int) -> PreparedTile:
        if index not in self.prepared:
            self.prepared[index] = self.driver.prepare(index)
        return self.prepared[index]

    def _print_tile(self, i: int, n: int) -> RunResult | None:
        """Print tile ``i``; None when it is done, else why the run stops."""
        self._tile, self._pass, self._began = i, None, False
        try:
            try:
                prepared = self._prepare(i)
            except (ValueError, OSError) as exc:
                return RunResult("bad-input", EXIT_INPUT, f"cannot prepare tile {i}: {exc}", i)
            journalled = [p.ink for p in self.journal.tile(i).passes]
            if prepared.inks != journalled:
                return RunResult("bad-input", EXIT_INPUT,
                                 f"tile {i} now prints {' -> '.join(prepared.inks)} but the job "
                                 f"was started with {' -> '.join(journalled)}; print it as a new "
                                 f"job", i)
            self.operator.say(f"tile {i}: {prepared.description}")
            text = self.driver.operator_instructions(i, n)
            if self.driver.needs_hands:
                if not self.operator.confirm(f"{text}\nReady to print tile {i}?"):
                    return RunResult("stopped", EXIT_INTERRUPTED,
                                     f"stopped before tile {i}: nothing of it was sent. "
                                     f"{self._stop_text()}", i)
            else:
                self.operator.say(f"  (no hands needed on this device; an operator would: "
                                  f"{text})")
            tries: dict[str, int] = {}
            first_try = self.clock()
            begin = getattr(self.driver, "begin_send", None)
            while True:
                self._began = False
                try:
                    job = begin(prepared) if begin is not None else None
                except (ValueError, OSError) as exc:
                    return RunResult("bad-input", EXIT_INPUT, f"cannot send tile {i}: {exc}", i)
                earlier = self.journal.tile(i).device_job
                self.journal.transition(i, "sending", note=f"to {self.driver.device}")
                self.journal.record_device_job(i, job)   # journalled before anything is sent
                self.save()
                if earlier is not None and earlier != job:
                    forget_send(self.driver, earlier)    # no longer in the journal: never asked again
                self._pass, self._started = None, self.clock()
                extra = {} if job is None else {"device_job": job}
                try:
                    self._began = True           # from here on bytes may reach the printer
                    outcome = self.driver.send(prepared, self._on_progress, self._on_status,
                                               **extra)
                except Exception as exc:  # noqa: BLE001 - every error is classified
                    if isinstance(exc, JournalError):
                        raise
                    first = classify(exc, 0, self.policy)
                    d = classify(exc, tries.get(first.rule, 0), self.policy,
                                 self.clock() - first_try)
                    if self.journal.tile(i).state == "sent" and d.action in (RETRY_NOW,
                                                                            RETRY_LATER):
                        # the printer has the whole sheet: sending it again could print it twice
                        d = Disposition(HOLD, d.message, "the printer had the whole sheet and may "
                                        "have printed it: look at it, then resume the job",
                                        f"{d.rule}-after-sent")
                    if d.action in (RETRY_NOW, RETRY_LATER):
                        tries[first.rule] = tries.get(first.rule, 0) + 1
                        self._back_to_pending(i, f"{d.message}; {d.advice}")
                        self.save()
                        self.operator.say(f"tile {i}: {d.message}\n  {d.advice}")
                        if d.wait_s:
                            self.sleep(d.wait_s)
                        continue
                    return self._give_up(i, d)
                break
            t = self.journal.tile(i)
            if t.state == "sending":             # a driver that never reported the last block
                self.journal.transition(i, "sent", note="all bytes sent")
            for k in range(len(t.passes)):
                self.journal.set_pass(i, k, "done")
            self._last_seconds = self.clock() - self._started
            what = "printed" if outcome.printed else f"written to {outcome.device}"
            self.journal.transition(i, "done", note=f"{what} in {self._last_seconds:.1f} s")
            self.save()
            self._progress("printing", 1.0, f"tile {i} done in {self._last_seconds:.1f} s")
            if self.driver.needs_hands:
                self.operator.say(self.driver.after_print_instructions(i, n))
            return None
        except KeyboardInterrupt:
            return self._interrupted(i)

    def _on_progress(self, sent: int, total: int) -> None:
        i = self._tile
        self._progress("sending", sent / max(total, 1), f"{sent / 1e6:6.2f} / {total / 1e6:.2f} MB")
        if sent >= total and self.journal.tile(i).state == "sending":
            self.journal.transition(i, "sent", note=f"{total} bytes acknowledged")
            self.save()

    def _on_status(self, status: TileStatus) -> None:
        i, k = self._tile, status.pass_index
        t = self.journal.tile(i)
        if k is not None and k != self._pass and 0 <= k < len(t.passes):
            for j in range(k):
                if t.passes[j].state != "done":
                    self.journal.set_pass(i, j, "done")
            self.journal.set_pass(i, k, "printing")
            self._pass = k
            self.save()
        if k is not None:
            ink = t.passes[k].ink if 0 <= k < len(t.passes) else "?"
            elapsed = self.clock() - self._started
            self._progress("printing", k / max(status.n_passes, 1),
                           f"pass {k + 1}/{status.n_passes} ({ink}) {elapsed:5.1f} s")

    def _back_to_pending(self, i: int, note: str) -> None:
        self.journal.transition(i, "pending", note="retry: " + note.split("\n")[0])

    def _mark_pass_failed(self, i: int) -> None:
        if self._pass is not None:
            self.journal.set_pass(i, self._pass, "failed")

    def _give_up(self, i: int, d) -> RunResult:
        self._mark_pass_failed(i)
        held = d.action == HOLD
        self.journal.transition(i, "held" if held else "failed", note=d.text)
        self.save()
        what = "held: the printer needs you" if held else "failed"
        self.operator.say(f"\ntile {i} {what}.\n  {d.message}\n  what to do: {d.advice}\n"
                          f"{self._stop_text()}")
        return RunResult("held" if held else "failed", EXIT_PRINTER,
                         f"tile {i} {'held' if held else 'failed'}: {d.text}", i)

    def _interrupted(self, i: int) -> RunResult:
        seen = ""
        if self.journal.tile(i).state == "sending" and not self._began:
            # Ctrl-C after the save but before send() was called: not a byte went out.
            self.journal.transition(i, "pending", note="interrupted before sending")
        else:
            verdict = settle_tile(self.journal, i, self.driver)
            seen = verdict.text if verdict is not None else ""
        self.save()
        state = self.journal.tile(i).state
        if seen and state in ("done", "held", "pending"):
            then = {"done": "it is done", "held": "it is held",
                    "pending": "nothing of it can print; it is printed on resume"}[state]
            what = f"tile {i}: {seen}: {then}"
        else:
            what = describe_tile_state(self.journal, i, device=seen)
        text = f"interrupted: {what}. {self._stop_text()}"
        self.operator.say("\n" + text)
        return RunResult("interrupted", EXIT_INTERRUPTED, text, i)


def resolve_on_resume(journal: Journal, journal_path: Path, operator: Operator,
                      decisions: Mapping[int, str] | None = None, *,
                      resume_hint: str = "", driver: object = None) -> RunResult | None:
    """Settle the tiles a crash or a fault left behind, before a resumed job continues.

    Parameters
    ----------
    decisions : mapping tile -> "reprint" | "skip" | "printed"
        From ``--reprint N`` / ``--skip N`` / ``--printed N``. Tiles to decide (``sending``,
        ``sent``, and the :meth:`~Journal.uncertain` tile after a fallback to the backup) and
        held tiles take any of the three; failed tiles ``reprint`` or ``skip``.
    driver : TileDriver, optional
        When it keeps device records (``settle_send``), every tile with a journalled send that
        is ``sending``, ``sent`` or ``held`` is first settled from them (:func:`settle_tile`)
        and the journal saved; a decision for a tile the records settled as printed is refused.

    Returns
    -------
    None when the job may continue (the journal was saved if anything changed), else a
    RunResult: ``bad-input`` (a decision that does not apply, exit 2), ``needs-decision``
    (tiles to decide that nobody decided, exit 3: no decision applied), ``held`` (the operator
    did not confirm a fix, exit 1) or ``interrupted`` (Ctrl-C at a question).
    """
    decisions = dict(decisions or {})
    hint = resume_hint or f"multilayer print --resume {journal.job_id}"
    seen, settled = _settle_from_device(journal, journal_path, operator, driver)
    to_decide = sorted(journal.interrupted() + journal.uncertain())
    open_tiles = {t.index: t.state for t in journal.tiles if t.state in ("held", "failed")}
    refused = _refused_decision(journal, decisions, seen, settled, to_decide)
    if refused is not None:
        return refused
    unchanged = "no decision was applied" + (" (the device's records settled "
                                             f"tile{'s' if len(settled) > 1 else ''} "
                                             f"{', '.join(map(str, settled))})" if settled else "")

    def described(i: int) -> str:
        return describe_tile_state(journal, i, stopping=False,
                                   device=seen[i].text if i in seen else "")
    plan: dict[int, str] = {}
    try:
        undecided = [i for i in to_decide if i not in decisions]
        if undecided and not operator.interactive:
            lines = "\n".join(f"  {described(i)}" for i in undecided)
            example = " ".join(f"--reprint {i}" for i in undecided)
            return RunResult(
                "needs-decision", EXIT_DECISION,
                f"job {journal.job_id} stopped while printing; look at the printer and decide "
                f"each of these tiles ({unchanged}):\n{lines}\nthen resume with one flag "
                f"per tile: --printed N (it printed completely: keep it), --reprint N (print it "
                f"again), --skip N (leave it out), e.g.\n  {hint} {example}", undecided[0])
        for i in to_decide:
            if i in decisions:
                plan[i] = decisions[i]
                continue
            plan[i] = operator.choose(
                f"{described(i)}.\nLook at the printer and the film of tile "
                f"{i}: printed = it printed completely (keep it), reprint = print it again "
                f"(discard any partial film), skip = leave it out. Tile {i}:", list(DECISIONS))
            if plan[i] not in DECISIONS:
                return RunResult("needs-decision", EXIT_DECISION,
                                 f"no decision for tile {i}; {unchanged}", i)
        for i, state in sorted(open_tiles.items()):
            if i in decisions:
                plan[i] = decisions[i]
                continue
            answer = _ask_open_tile(journal, i, state, operator)
            if answer not in DECISIONS:
                return RunResult("held", EXIT_PRINTER,
                                 f"tile {i} stays {state}; {unchanged}. Fix it, then resume "
                                 f"({hint}), or leave the tile out with --skip {i}"
                                 + (f" (or keep it with --printed {i} if it did print)"
                                    if state == "held" else ""), i)
            plan[i] = answer
    except KeyboardInterrupt:
        return RunResult("interrupted", EXIT_INTERRUPTED,
                         f"interrupted; {unchanged}. Resume with: {hint}")
    for i, d in sorted(decisions.items()):
        if i in settled and journal.tile(i).state == "pending" and d == "skip":
            plan[i] = "skip"
    for i, d in sorted(plan.items()):
        if journal.tile(i).state == "pending" and i not in to_decide:
            journal.transition(i, "skipped", note="operator on resume: skip")   # withdrawn tile
        else:
            journal.resolve(i, d)
        operator.say(f"tile {i}: {d}" + (" (back in the queue)" if d == "reprint" else ""))
    if plan:
        save_journal(journal, journal_path)
    return None


def _settle_from_device(journal: Journal, journal_path: Path, operator: Operator,
                        driver: object) -> tuple[dict[int, SendVerdict], dict[int, SendVerdict]]:
    """Ask the device about every tile with a journalled send (:func:`settle_tile`); save and
    say what it settled. Returns (every verdict seen, those that changed a tile)."""
    seen: dict[int, SendVerdict] = {}
    before = [t.state for t in journal.tiles]
    if driver is not None:
        for t in journal.tiles:
            verdict = settle_tile(journal, t.index, driver)
            if verdict is not None:
                seen[t.index] = verdict
    settled = {i: v for i, v in seen.items() if journal.tile(i).state != before[i]}
    for i, v in sorted(settled.items()):
        operator.say(f"tile {i}: {v.text}: now {journal.tile(i).state} (from the device's "
                     f"records, no decision needed)")
    if settled:
        save_journal(journal, journal_path)
    return seen, settled


def _refused_decision(journal: Journal, decisions: Mapping[int, str],
                      seen: Mapping[int, SendVerdict], settled: Mapping[int, SendVerdict],
                      to_decide: list[int]) -> RunResult | None:
    """The ``bad-input`` result for the first decision that does not apply, else None."""
    for i, d in sorted(decisions.items()):
        if not 0 <= i < len(journal.tiles):
            return RunResult("bad-input", EXIT_INPUT, f"--{d} {i}: the job has tiles 0 to "
                             f"{len(journal.tiles) - 1}", i)
        state = journal.tile(i).state
        if d not in DECISIONS:
            return RunResult("bad-input", EXIT_INPUT, f"unknown decision {d!r} for tile {i}", i)
        if d == "printed" and i in seen and seen[i].verdict == "withdrawn":
            return RunResult("bad-input", EXIT_INPUT,
                             f"--printed {i}: the device's records show that tile {i} cannot "
                             f"have printed: {seen[i].text}; use --reprint {i} or --skip {i}", i)
        if i in settled and state in ("done", "pending"):
            if (state == "pending" and d != "printed") or (state == "done" and d == "printed"):
                continue                 # agrees with the records (a skip is applied later)
            return RunResult("bad-input", EXIT_INPUT,
                             f"--{d} {i}: the device's records settled tile {i}: "
                             f"{settled[i].text}; it is {state}: leave out --{d} {i}", i)
        if state == "failed" and d == "printed":
            return RunResult("bad-input", EXIT_INPUT, f"--printed {i}: tile {i} is failed (it "
                             f"did not print); use --reprint {i} or --skip {i}", i)
        if i not in to_decide and state not in ("held", "failed"):
            return RunResult("bad-input", EXIT_INPUT, f"--{d} {i}: tile {i} is {state}; these "
                             f"flags decide tiles that were interrupted, held or failed", i)
    return None


def _ask_open_tile(journal: Journal, i: int, state: str, operator: Operator) -> str:
    """The operator's decision about a held or failed tile: ``reprint`` once the fix is
    confirmed; on a terminal a held tile may also be kept as printed or skipped. ``""``: none."""
    message = journal.tile(i).message or state
    if state == "held" and operator.interactive:
        answer = operator.choose(
            f"tile {i} is held: {message}\nreprint = you fixed that: print tile {i} again; "
            f"printed = it did print completely after all (keep it); skip = leave it out; "
            f"wait = leave it held for now. Tile {i}:", [*DECISIONS, "wait"])
        return answer if answer in DECISIONS else ""
    if operator.confirm(f"tile {i} is {state}: {message}\nHave you fixed that? "
                        f"(yes: print tile {i} again)"):
        return "reprint"
    return ""
