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
the printer. **Resume** (:func:`resolve_on_resume`): tiles left ``sending``/``sent`` by a crash
are decided by the operator (asked on a terminal; otherwise ``--reprint``/``--skip``/``--printed``,
and without them nothing changes and the result is :data:`EXIT_DECISION`), held and failed
tiles go back to ``pending`` once the operator confirms the fix.

**Test hook.** With the environment variable ``MULTILAYER_TEST_KILL_AFTER_SAVE=N`` the process
SIGKILLs itself right after its N-th journal save (counted per process, by :func:`save_journal`,
which every save of the print flow goes through). ``tests/drivers/test_print_crash.py`` uses it to
kill a print at every state transition; it has no other use.

Public objects: :class:`JobRunner`, :class:`RunResult`, :func:`resolve_on_resume`,
:func:`save_journal`, :data:`KILL_ENV`, the exit codes :data:`EXIT_DONE` (0), :data:`EXIT_PRINTER`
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
from .journal import Journal, JournalError
from .operator import AutoOperator, Operator, TerminalOperator
from .tile_driver import PreparedTile, TileDriver, TileStatus

__all__ = ["JobRunner", "RunResult", "resolve_on_resume", "save_journal", "KILL_ENV",
           "EXIT_DONE", "EXIT_PRINTER", "EXIT_INPUT", "EXIT_DECISION", "EXIT_INTERRUPTED",
           "DECISIONS", "Operator", "TerminalOperator", "AutoOperator", "describe_tile_state"]

EXIT_DONE, EXIT_PRINTER, EXIT_INPUT, EXIT_DECISION, EXIT_INTERRUPTED = 0, 1, 2, 3, 130
KILL_ENV = "MULTILAYER_TEST_KILL_AFTER_SAVE"
DECISIONS = ("reprint", "skip", "printed")

_saves = 0


def save_journal(journal: Journal, path: Path) -> None:
    """``journal.save(path)``; under the test hook (:data:`KILL_ENV` = N) SIGKILL after save N."""
    global _saves
    journal.save(path)
    _saves += 1
    limit = os.environ.get(KILL_ENV, "").strip()
    if limit and _saves == int(limit):
        os.kill(os.getpid(), signal.SIGKILL)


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


def describe_tile_state(journal: Journal, index: int, *, stopping: bool = True) -> str:
    """What tile ``index``'s journal state means at the printer, for the operator.

    ``stopping``: said when the run stops (adds what happens on resume).
    """
    t = journal.tile(index)
    passes = ", ".join(f"{p.ink} {p.state}" for p in t.passes)
    ask = "; on resume you will be asked whether it printed" if stopping else ""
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
            while True:
                self._began = False
                self.journal.transition(i, "sending", note=f"to {self.driver.device}")
                self.save()
                self._pass, self._started = None, self.clock()
                try:
                    self._began = True           # from here on bytes may reach the printer
                    outcome = self.driver.send(prepared, self._on_progress, self._on_status)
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
        if self.journal.tile(i).state == "sending" and not self._began:
            # Ctrl-C after the save but before send() was called: not a byte went out.
            self.journal.transition(i, "pending", note="interrupted before sending")
        self.save()
        text = f"interrupted: {describe_tile_state(self.journal, i)}. {self._stop_text()}"
        self.operator.say("\n" + text)
        return RunResult("interrupted", EXIT_INTERRUPTED, text, i)


def resolve_on_resume(journal: Journal, journal_path: Path, operator: Operator,
                      decisions: Mapping[int, str] | None = None, *,
                      resume_hint: str = "") -> RunResult | None:
    """Settle the tiles a crash or a fault left behind, before a resumed job continues.

    Parameters
    ----------
    decisions : mapping tile -> "reprint" | "skip" | "printed"
        From ``--reprint N`` / ``--skip N`` / ``--printed N``. Interrupted tiles (``sending``,
        ``sent``) take any of the three; held and failed tiles ``reprint`` or ``skip``.

    Returns
    -------
    None when the job may continue (the journal was saved if anything changed), else a
    RunResult: ``bad-input`` (a decision that does not apply, exit 2), ``needs-decision``
    (interrupted tiles nobody decided, exit 3: nothing changed), ``held`` (the operator did not
    confirm a fix, exit 1: nothing changed) or ``interrupted`` (Ctrl-C at a question).
    """
    decisions = dict(decisions or {})
    hint = resume_hint or f"multilayer print --resume {journal.job_id}"
    interrupted = journal.interrupted()
    open_tiles = {t.index: t.state for t in journal.tiles if t.state in ("held", "failed")}
    for i, d in sorted(decisions.items()):
        if not 0 <= i < len(journal.tiles):
            return RunResult("bad-input", EXIT_INPUT, f"--{d} {i}: the job has tiles 0 to "
                             f"{len(journal.tiles) - 1}", i)
        state = journal.tile(i).state
        if d not in DECISIONS:
            return RunResult("bad-input", EXIT_INPUT, f"unknown decision {d!r} for tile {i}", i)
        if state in ("held", "failed") and d == "printed":
            return RunResult("bad-input", EXIT_INPUT, f"--printed {i}: tile {i} is {state} (it "
                             f"did not finish printing); use --reprint {i} or --skip {i}", i)
        if i not in interrupted and state not in ("held", "failed"):
            return RunResult("bad-input", EXIT_INPUT, f"--{d} {i}: tile {i} is {state}; these "
                             f"flags decide tiles that were interrupted, held or failed", i)
    plan: dict[int, str] = {}
    try:
        undecided = [i for i in interrupted if i not in decisions]
        if undecided and not operator.interactive:
            lines = "\n".join(f"  {describe_tile_state(journal, i, stopping=False)}"
                              for i in undecided)
            example = " ".join(f"--reprint {i}" for i in undecided)
            return RunResult(
                "needs-decision", EXIT_DECISION,
                f"job {journal.job_id} stopped while printing; look at the printer and decide "
                f"each of these tiles (nothing was changed):\n{lines}\nthen resume with one flag "
                f"per tile: --printed N (it printed completely: keep it), --reprint N (print it "
                f"again), --skip N (leave it out), e.g.\n  {hint} {example}", undecided[0])
        for i in interrupted:
            if i in decisions:
                plan[i] = decisions[i]
                continue
            plan[i] = operator.choose(
                f"{describe_tile_state(journal, i, stopping=False)}.\nLook at the printer and the film of tile "
                f"{i}: printed = it printed completely (keep it), reprint = print it again "
                f"(discard any partial film), skip = leave it out. Tile {i}:", list(DECISIONS))
            if plan[i] not in DECISIONS:
                return RunResult("needs-decision", EXIT_DECISION,
                                 f"no decision for tile {i}; nothing was changed", i)
        for i, state in sorted(open_tiles.items()):
            if i in decisions:
                plan[i] = decisions[i]
                continue
            message = journal.tile(i).message or state
            if not operator.confirm(f"tile {i} is {state}: {message}\nHave you fixed that? "
                                    f"(yes: print tile {i} again)"):
                return RunResult("held", EXIT_PRINTER,
                                 f"tile {i} stays {state}; nothing was changed. Fix it, then "
                                 f"resume ({hint}), or leave the tile out with --skip {i}", i)
            plan[i] = "reprint"
    except KeyboardInterrupt:
        return RunResult("interrupted", EXIT_INTERRUPTED,
                         f"interrupted; nothing was changed. Resume with: {hint}")
    for i, d in sorted(plan.items()):
        if i in interrupted:
            journal.resolve_interrupted(i, d)
        else:
            journal.transition(i, {"reprint": "pending", "skip": "skipped"}[d],
                               note=f"operator on resume: {d}")
        operator.say(f"tile {i}: {d}" + (" (back in the queue)" if d == "reprint" else ""))
    if plan:
        save_journal(journal, journal_path)
    return None
