"""The tile-by-tile print flow: runner states, error dispositions, Ctrl-C, resume, faults, dry run.

Unit tests drive :class:`drivers.jobs.runner.JobRunner` with a scripted operator and a fake
driver, or the ALPS driver on an in-process simulated printer; the fault tests run
``multilayer print`` in-process against ``sim://`` faults and resume on a device without the
fault; the dry-run test prints the bundled example on the simulator and checks the pictures.
"""

from __future__ import annotations

import json

import pytest

from drivers.alps.simulator import SimulatedAlps
from drivers.jobs import runner as runner_mod
from drivers.jobs.errors import HOLD, RETRY_LATER, RETRY_NOW, STOP, RetryPolicy, classify
from drivers.jobs.journal import Journal
from drivers.jobs.runner import (EXIT_DECISION, EXIT_DONE, EXIT_INPUT, EXIT_INTERRUPTED,
                                 EXIT_PRINTER, AutoOperator, JobRunner, resolve_on_resume)
from drivers.jobs.tile_driver import AlpsTileDriver, PreparedTile, TileOutcome, TileStatus
from drivers.transports.errors import (DeviceBusy, DeviceNotFound, Disconnected,
                                       MissingDependency, PermissionDenied, PrinterFault,
                                       ProtocolError, ShortWrite, TransportTimeout)
from commands import main
from fab.exchange.stack_folder import read_stack
from jobs_testing import ledger_counts
from profiles import load_printer, load_tile

INKS = ("white", "cyan", "magenta")


class ScriptedOperator:
    """Answers from lists; records what it was told. ``interrupt_at``: raise on that confirm."""

    def __init__(self, confirms=(), choices=(), interactive=True, interrupt_at=None):
        self.confirms, self.choices = list(confirms), list(choices)
        self.interactive, self.interrupt_at = interactive, interrupt_at
        self.asked: list[str] = []
        self.said: list[str] = []

    def confirm(self, prompt):
        self.asked.append(prompt)
        if self.interrupt_at is not None and len(self.asked) == self.interrupt_at:
            raise KeyboardInterrupt
        return self.confirms.pop(0) if self.confirms else True

    def choose(self, prompt, options):
        self.asked.append(prompt)
        answer = self.choices.pop(0)
        assert answer in options
        return answer

    def say(self, text):
        self.said.append(text)

    def progress(self, label, fraction, detail=""):
        pass

    @property
    def text(self):
        return "\n".join(self.said)


class FakeDriver:
    """Tiles of a few bytes; ``script[tile]``: per send, None or (stage, exception)."""

    device = "fake://printer"

    def __init__(self, n=3, needs_hands=False, script=None):
        self.n_tiles, self.needs_hands = n, needs_hands
        self.script = {k: list(v) for k, v in (script or {}).items()}
        self.printed: list[int] = []

    def inks(self, index):
        return list(INKS)

    def estimate_seconds(self, index):
        return 1.0

    def prepare(self, index):
        return PreparedTile(index, bytes([index]) * 100, list(INKS), f"tile {index}", 1.0)

    def send(self, prepared, progress=None, on_status=None):
        steps = self.script.get(prepared.index, [])
        stage, exc = (steps.pop(0) if steps else None) or (None, None)
        total = len(prepared.data)
        progress(total // 2, total)
        if stage == "sending":
            raise exc
        progress(total, total)
        if stage == "sent":
            raise exc
        for k in range(len(INKS)):
            on_status(TileStatus(k, len(INKS), False, f"printing {INKS[k]}"))
            if stage == f"pass{k}":
                raise exc
        on_status(TileStatus(len(INKS) - 1, len(INKS), True, "done"))
        self.printed.append(prepared.index)
        return TileOutcome(self.device, True, total, 0.01)

    def operator_instructions(self, index, n):
        return f"load film for tile {index}"

    def after_print_instructions(self, index, n):
        return f"lay film {index} on tile {index}"

    def setup_notes(self):
        return []


def new_journal(tmp_path, n=3):
    journal = Journal.new("job-1", n, [list(INKS)] * n)
    path = tmp_path / "journal.json"
    journal.save(path)
    return journal, path


def make_runner(tmp_path, driver, operator=None, n=3, **kw):
    journal, path = new_journal(tmp_path, n)
    return JobRunner(journal, path, driver, operator or ScriptedOperator(), sleep=kw.pop(
        "sleep", lambda s: None), **kw), path


# ---------------------------------------------------------------------------- the happy path
def test_five_tiles_on_the_simulator_print_once_each_with_every_step_journalled(
        tmp_path, tiny_stack, tiny_profiles, tiny_job_sha, monkeypatch):
    printer, tile = load_printer(tiny_profiles[0]), load_tile(tiny_profiles[1])
    sim = SimulatedAlps(out=tmp_path / "sim", render=False)
    driver = AlpsTileDriver(printer, tile, read_stack(tiny_stack), "sim://alps-md5500",
                            simulator=sim)
    assert not driver.needs_hands and driver.inks(0) == ["white", "cyan", "magenta", "yellow"]
    snapshots = []
    real_save = runner_mod.save_journal

    def spy(journal, path):
        real_save(journal, path)
        snapshots.append([(t.index, t.state, [p.state for p in t.passes]) for t in journal.tiles])

    monkeypatch.setattr(runner_mod, "save_journal", spy)
    journal, path = Journal.new("job-1", 5, [driver.inks(k) for k in range(5)]), tmp_path / "j.json"
    operator = ScriptedOperator()
    runner = JobRunner(journal, path, driver, operator)
    result = runner.run()
    assert (result.outcome, result.exit_code, result.printed) == ("done", EXIT_DONE, [0, 1, 2, 3, 4])
    assert ledger_counts(tmp_path / "sim") == {sha: 1 for sha in tiny_job_sha}
    saved = Journal.load(path)
    assert [t.state for t in saved.tiles] == ["done"] * 5 and not saved.recovered_from_backup
    assert all(p.state == "done" for t in saved.tiles for p in t.passes)
    assert [h["to"] for h in saved.tile(2).history] == ["sending", "sent", "done"]
    # per tile: sending, sent, one save per pass on the head, done
    assert len(snapshots) == 5 * (3 + 4)
    tile1 = [s[1] for s in snapshots]
    assert (1, "sent", ["done", "done", "printing", "pending"]) in tile1
    assert not operator.asked                  # a simulated printer needs no hands
    assert "an operator would: Tile 0 (1 of 5, layer 0): load one sheet of OHP film" in operator.text


def test_a_printer_that_needs_hands_asks_before_each_tile_and_says_where_the_film_goes(tmp_path):
    operator = ScriptedOperator(confirms=[True, True, False])
    runner, path = make_runner(tmp_path, FakeDriver(needs_hands=True), operator)
    result = runner.run()
    assert (result.outcome, result.exit_code, result.tile) == ("stopped", EXIT_INTERRUPTED, 2)
    assert [t.state for t in Journal.load(path).tiles] == ["done", "done", "pending"]
    assert "load film for tile 0" in operator.asked[0]
    assert "lay film 1 on tile 1" in operator.text
    assert "multilayer print --resume job-1" in result.message


# ---------------------------------------------------------------------------- errors
def test_short_writes_are_retried_now_and_the_tile_prints(tmp_path):
    err = ShortWrite("fake://printer", 10, 100)
    driver = FakeDriver(script={1: [("sending", err), ("sending", err)]})
    runner, path = make_runner(tmp_path, driver)
    assert runner.run().exit_code == EXIT_DONE
    t = Journal.load(path).tile(1)
    assert t.state == "done" and t.attempts == 3 and driver.printed == [0, 1, 2]
    assert [h["to"] for h in t.history] == ["sending", "pending", "sending", "pending",
                                            "sending", "sent", "done"]


def test_a_nak_storm_exhausts_its_retries_and_holds_the_tile(tmp_path):
    err = ProtocolError("sim://x", "chunk 2/2 (32764 of 50000 bytes acknowledged before it) "
                        "refused (NAK) 4 times", advice="switch it off and on")
    operator = ScriptedOperator()
    runner, path = make_runner(tmp_path, FakeDriver(script={1: [("sending", err)] * 3}), operator)
    result = runner.run()
    assert (result.outcome, result.exit_code, result.tile) == ("held", EXIT_PRINTER, 1)
    t = Journal.load(path).tile(1)
    assert t.state == "held" and t.attempts == 3
    assert "still failing after 2 retries" in t.message and "what to do: switch it off and on" in t.message
    assert "multilayer print --resume job-1" in operator.text


def test_busy_waits_between_retries_and_every_wait_is_bounded(tmp_path):
    waits = []
    err = DeviceBusy("usb://044e:2002", "resource busy (errno 16)")
    driver = FakeDriver(script={0: [("sending", err)] * 4})
    runner, path = make_runner(tmp_path, driver, sleep=waits.append,
                               policy=RetryPolicy(later_retries=3, later_wait_s=7.0))
    result = runner.run()
    assert waits == [7.0, 7.0, 7.0] and result.outcome == "held"
    assert "usblp" in Journal.load(path).tile(0).message


@pytest.mark.parametrize("stage", ["sent", "pass1"])
def test_a_fault_after_the_bytes_went_out_holds_with_the_pass_that_failed(tmp_path, stage):
    err = PrinterFault("sim://x", "ribbon out: the cyan ribbon ran out",
                       advice="replace the cyan cassette, then print the sheet again")
    runner, path = make_runner(tmp_path, FakeDriver(script={0: [(stage, err)]}))
    assert runner.run().outcome == "held"
    t = Journal.load(path).tile(0)
    assert t.state == "held" and "replace the cyan cassette" in t.message
    assert [p.state for p in t.passes] == (["pending"] * 3 if stage == "sent"
                                           else ["done", "failed", "pending"])


def test_no_automatic_retry_once_the_printer_has_the_whole_sheet(tmp_path):
    driver = FakeDriver(script={0: [("sent", ShortWrite("fake://printer", 1, 2))]})
    runner, path = make_runner(tmp_path, driver)
    assert runner.run().outcome == "held"
    t = Journal.load(path).tile(0)
    assert t.attempts == 1 and "may have printed it" in t.message


def test_a_stop_error_fails_the_tile_and_says_how_to_fix_it(tmp_path):
    err = PermissionDenied.for_usb("usb://044e:2002", 0x044E, 0x2002, "opening the device")
    operator = ScriptedOperator()
    runner, path = make_runner(tmp_path, FakeDriver(script={0: [("sending", err)]}), operator)
    result = runner.run()
    assert (result.outcome, result.exit_code) == ("failed", EXIT_PRINTER)
    assert Journal.load(path).tile(0).state == "failed"
    assert "60-multilayer.rules" in operator.text and "--resume job-1" in operator.text


@pytest.mark.parametrize("exc, action, rule, words", [
    (ProtocolError("d", "chunk 1/3 (0 of 9 bytes acknowledged before it) refused (NAK) 4 times"),
     RETRY_NOW, "nak-storm", "fresh link"),
    (ShortWrite("d", 1, 2), RETRY_NOW, "short-write", "retry 1 of 2"),
    (DeviceBusy("d", "busy"), RETRY_LATER, "busy", "in 30 s"),
    (PrinterFault("d", "ribbon missing or empty: white"), HOLD, "ribbon-out", "cassette"),
    (PrinterFault("d", "ribbon out: the cyan ribbon ran out"), HOLD, "ribbon-out", "cassette"),
    (PrinterFault("d", "paper out: no film sheet"), HOLD, "media-missing", "load the film"),
    (PrinterFault("d", "tile missing on the bed"), HOLD, "media-missing", "tile"),
    (PrinterFault("d", "cover open"), HOLD, "cover-open", "close"),
    (PrinterFault("d", "the printer rejected the job (it did not decode)"), STOP, "job-rejected",
     "resume"),
    (TransportTimeout("d", "no ACK for chunk 2/2"), HOLD, "no-answer", "off and on"),
    (Disconnected("d", "device disconnected during a write"), HOLD, "disconnected", "cable"),
    (PermissionDenied.for_tty("d", "opening"), STOP, "permission", "dialout"),
    (DeviceNotFound("d", "no device 044e:2002", connected=[]), STOP, "not-found", "cable"),
    (MissingDependency("d", "pyusb"), STOP, "missing-package", "pip install"),
    (ProtocolError("d", "the printer answered 'unsupported' (04)"), STOP, "protocol", "resume"),
    (OSError(28, "No space left on device"), STOP, "os-error", "disk"),
    (RuntimeError("boom"), STOP, "unexpected", "bug"),
])
def test_every_driver_error_has_a_disposition_with_advice(exc, action, rule, words):
    d = classify(exc)
    assert (d.action, d.rule) == (action, rule) and words in d.advice and d.message


def test_retry_budgets_turn_into_a_hold():
    exc = ShortWrite("d", 1, 2)
    assert [classify(exc, k).action for k in range(4)] == [RETRY_NOW, RETRY_NOW, HOLD, HOLD]
    assert classify(exc, 2).rule == "short-write-exhausted"
    assert classify(DeviceBusy("d", "b"), 0, RetryPolicy(max_retry_s=5), retry_s=6).action == HOLD


# ---------------------------------------------------------------------------- Ctrl-C
@pytest.mark.parametrize("stage, state, words", [
    ("sending", "sending", "tile 1 was being sent: the printer may have printed part of it"),
    ("pass1", "sent", "tile 1 had been sent completely"),
])
def test_ctrl_c_stops_after_saving_and_says_what_the_tile_is(tmp_path, stage, state, words):
    operator = ScriptedOperator()
    runner, path = make_runner(tmp_path, FakeDriver(script={1: [(stage, KeyboardInterrupt())]}),
                               operator)
    result = runner.run()
    assert (result.outcome, result.exit_code, result.tile) == ("interrupted", EXIT_INTERRUPTED, 1)
    assert [t.state for t in Journal.load(path).tiles] == ["done", state, "pending"]
    assert words in result.message and "on resume you will be asked" in result.message
    assert "--resume job-1" in operator.text


def test_ctrl_c_at_the_load_prompt_leaves_the_tile_pending(tmp_path):
    operator = ScriptedOperator(interrupt_at=2)
    runner, path = make_runner(tmp_path, FakeDriver(needs_hands=True), operator)
    result = runner.run()
    assert result.exit_code == EXIT_INTERRUPTED
    assert [t.state for t in Journal.load(path).tiles] == ["done", "pending", "pending"]
    assert "tile 1 was not started: nothing was sent" in result.message


# ---------------------------------------------------------------------------- resume
def interrupted_journal(tmp_path):
    journal, path = new_journal(tmp_path, 4)
    for to in ("sending", "sent", "done"):
        journal.transition(0, to)
    journal.transition(1, "sending")
    journal.transition(2, "sending")
    journal.transition(2, "sent")
    journal.save(path)
    return journal, path


def test_resume_without_a_terminal_needs_flags_and_changes_nothing(tmp_path):
    journal, path = interrupted_journal(tmp_path)
    before = path.read_bytes()
    result = resolve_on_resume(journal, path, AutoOperator(yes=True, quiet=True), {})
    assert (result.outcome, result.exit_code) == ("needs-decision", EXIT_DECISION)
    assert "tile 1 was being sent" in result.message and "tile 2 had been sent" in result.message
    assert "--printed N" in result.message and "--reprint 1 --reprint 2" in result.message
    assert path.read_bytes() == before


def test_resume_applies_the_flags_and_the_job_completes(tmp_path):
    journal, path = interrupted_journal(tmp_path)
    assert resolve_on_resume(journal, path, AutoOperator(quiet=True),
                             {1: "reprint", 2: "printed"}) is None
    saved = Journal.load(path)
    assert [t.state for t in saved.tiles] == ["done", "pending", "done", "pending"]
    driver = FakeDriver(n=4)
    assert JobRunner(saved, path, driver, ScriptedOperator()).run().exit_code == EXIT_DONE
    assert driver.printed == [1, 3]


def test_resume_on_a_terminal_asks_the_operator(tmp_path):
    journal, path = interrupted_journal(tmp_path)
    operator = ScriptedOperator(choices=["skip"])
    assert resolve_on_resume(journal, path, operator, {2: "reprint"}) is None
    assert [t.state for t in Journal.load(path).tiles] == ["done", "skipped", "pending", "pending"]
    assert len(operator.asked) == 1 and "Look at the printer and the film of tile 1" in operator.asked[0]


def test_a_held_tile_goes_back_to_pending_only_when_the_fix_is_confirmed(tmp_path):
    journal, path = new_journal(tmp_path)
    journal.transition(0, "held", note="ribbon out\n  what to do: replace the cyan cassette")
    journal.save(path)
    before = path.read_bytes()
    for operator in (ScriptedOperator(choices=["wait"]), AutoOperator(yes=False, quiet=True)):
        result = resolve_on_resume(journal, path, operator, {})
        assert (result.outcome, result.exit_code) == ("held", EXIT_PRINTER)
        assert path.read_bytes() == before and "--printed 0" in result.message
    operator = ScriptedOperator(choices=["reprint"])             # on a terminal: asked
    assert resolve_on_resume(Journal.load(path), path, operator, {}) is None
    assert "replace the cyan cassette" in operator.asked[0] and "printed" in operator.asked[0]
    assert Journal.load(path).tile(0).state == "pending"


def test_a_held_tile_the_operator_says_printed_is_kept_on_a_terminal(tmp_path):
    journal, path = new_journal(tmp_path)
    journal.transition(0, "held", note="no result from the RIP")
    journal.save(path)
    assert resolve_on_resume(journal, path, ScriptedOperator(choices=["printed"]), {}) is None
    t = Journal.load(path).tile(0)
    assert t.state == "done" and [p.state for p in t.passes] == ["done"] * len(INKS)


@pytest.mark.parametrize("decisions, words", [
    ({7: "reprint"}, "tiles 0 to 3"),
    ({0: "reprint"}, "tile 0 is done"),
    ({3: "skip"}, "tile 3 is pending"),
])
def test_decisions_that_do_not_apply_are_bad_input(tmp_path, decisions, words):
    journal, path = interrupted_journal(tmp_path)
    result = resolve_on_resume(journal, path, AutoOperator(quiet=True), decisions)
    assert result.exit_code == EXIT_INPUT and words in result.message


def test_printed_is_accepted_for_a_held_tile_and_refused_for_a_failed_one(tmp_path):
    """``--help`` offers --printed N for a held tile (a RIP verdict that came after the deadline):
    it keeps the tile as printed; a failed tile did not print."""
    journal, path = new_journal(tmp_path)
    journal.transition(0, "held", note="no result from the RIP after 600 s")
    journal.transition(1, "sending")
    journal.transition(1, "failed", note="permission denied")
    journal.save(path)
    result = resolve_on_resume(journal, path, AutoOperator(quiet=True), {1: "printed"})
    assert result.exit_code == EXIT_INPUT and "--reprint 1 or --skip 1" in result.message
    assert resolve_on_resume(journal, path, AutoOperator(quiet=True),
                             {0: "printed", 1: "skip"}) is None
    back = Journal.load(path)
    assert [t.state for t in back.tiles][:2] == ["done", "skipped"]
    assert [p.state for p in back.tile(0).passes] == ["done"] * len(INKS)
    assert "operator on a held tile: printed" in back.tile(0).history[-1]["note"]


# ---------------------------------------------------------------------------- faults, end to end
def sim_uri(out, extra=""):
    return f"sim://alps-md5500?out={out}&polls_per_pass=1&render=0" + (f"&{extra}" if extra else "")


def print_json(argv, capsys):
    code = main(argv)
    return code, json.loads(capsys.readouterr().out)


@pytest.mark.parametrize("fault, tile, advice", [
    ("fault=nak_always&after=3", 1, "switch it off and on"),
    ("fault=no_answer_after_misfeed&after=3", 1, "power-cycled"),
    ("fault=ribbon_out&ink=magenta", 0, "load a magenta cassette"),
    ("fault=cable_pulled&after=5", 2, "plug the printer's cable back in"),
])
def test_each_simulated_fault_holds_a_tile_and_the_job_resumes_on_a_fixed_printer(
        tmp_path, capsys, tiny_stack, tiny_profiles, tiny_job_sha, fault, tile, advice):
    out, jobs = tmp_path / "sim", tmp_path / "jobs"
    common = ["--jobs-dir", str(jobs), "--yes", "--json", "--timeout", "0.5"]
    code, s = print_json(["print", str(tiny_stack), "--printer", str(tiny_profiles[0]), "--tile",
                          str(tiny_profiles[1]), "--device", sim_uri(out, fault)] + common, capsys)
    assert (code, s["outcome"]) == (EXIT_PRINTER, "held")
    states = [t["state"] for t in s["tiles"]]
    assert states == ["done"] * tile + ["held"] + ["pending"] * (4 - tile)
    message = s["tiles"][tile]["message"]
    assert "what to do:" in message and advice in message and "resume" in message
    code, s = print_json(["print", "--resume", s["job_id"], "--device", sim_uri(out)] + common,
                         capsys)
    assert (code, s["outcome"], s["state"]) == (EXIT_DONE, "done", "done")
    assert s["printed_this_run"] == list(range(tile, 5))
    assert ledger_counts(out) == {sha: 1 for sha in tiny_job_sha}


# ---------------------------------------------------------------------------- dry run
def test_dry_run_of_the_bundled_example_writes_tile_pictures_and_assembled_views(
        tmp_path, capsys, spot_path):
    stack = tmp_path / "spot"
    assert main(["compute", str(spot_path), "--out", str(stack), "--layers", "2", "--resolution",
                 "48", "--quiet"]) == 0
    capsys.readouterr()
    code, s = print_json(["print", str(stack), "--printer", "alps-md5500", "--dry-run", "--yes",
                          "--json", "--jobs-dir", str(tmp_path / "jobs")], capsys)
    assert (code, s["outcome"], s["dry_run"]) == (EXIT_DONE, "done", True)
    assert s["device"].startswith("sim://alps-md5500?")
    folder = tmp_path / "jobs" / s["job_id"] / "dry-run"
    names = {p.name for p in folder.iterdir()}
    assert {"tile_00.png", "tile_01.png", "assembled_t00_p000.png", "assembled_sheet.png"} <= names
    assert any(n.startswith("assembled_t30") for n in names)
    assert {str(folder / n) for n in ("tile_00.png", "assembled_sheet.png")} <= set(s["pictures"])
    sheets = {p.name for p in (folder / "sheets").iterdir()}
    assert {"job-000-film.png", "job-001-reflected.png", "printed.jsonl"} <= sheets


def test_the_terminal_operator_reads_answers_and_stops_at_end_of_input():
    import io

    from drivers.jobs.operator import TerminalOperator, progress_bar

    out = io.StringIO()
    op = TerminalOperator(out, io.StringIO("maybe\n\nn\nre\nx\ns\n"))
    assert op.confirm("Loaded?") is True and op.confirm("Again?") is False
    assert op.choose("Tile 3:", ["reprint", "skip", "printed"]) == "reprint"
    assert op.choose("Tile 4:", ["reprint", "skip", "printed"]) == "skip"
    assert "please answer y or n" in out.getvalue() and "[reprint/skip/printed]" in out.getvalue()
    assert "please answer one of reprint, skip, printed" in out.getvalue()
    with pytest.raises(KeyboardInterrupt):
        op.confirm("More?")
    assert progress_bar(0.5, 8) == "[####    ]" and progress_bar(2.0, 4) == "[####]"


# ---------------------------------------------------------------------------- devices with records
class RecordingDriver(FakeDriver):
    """A FakeDriver whose device keeps records, like a hot folder: each send has a name, and
    ``records[job_id]`` is what the device shows of it ("printed", "withdrawn"...)."""

    def __init__(self, journal_path, **kw):
        super().__init__(**kw)
        self.journal_path, self.records, self.sends = journal_path, {}, 0
        self.fail_begin: Exception | None = None

    def begin_send(self, prepared):
        if self.fail_begin is not None:
            raise self.fail_begin
        self.sends += 1
        return {"job_id": f"job-{prepared.index}-{self.sends}", "files": ["a.tif", "a.xml"]}

    def send(self, prepared, progress=None, on_status=None, *, device_job):
        # the name of this send is on disk before anything reaches the device
        assert Journal.load(self.journal_path).tile(prepared.index).device_job == device_job
        self.records[device_job["job_id"]] = "unknown"
        return super().send(prepared, progress, on_status)

    def settle_send(self, device_job):
        from drivers.jobs.tile_driver import SendVerdict

        found = self.records.get(device_job["job_id"], "unknown")
        return SendVerdict(found, f"the device shows {device_job['job_id']} {found}")


def test_a_send_is_named_in_the_journal_and_ctrl_c_settles_it_from_the_device(tmp_path):
    journal, path = new_journal(tmp_path)
    driver = RecordingDriver(path, script={1: [("sent", KeyboardInterrupt())]})

    def withdraw_on_interrupt(device_job):                   # as the hot folder does
        driver.records[device_job["job_id"]] = "withdrawn"
        return RecordingDriver.settle_send(driver, device_job)
    driver.settle_send = withdraw_on_interrupt
    operator = ScriptedOperator()
    result = JobRunner(journal, path, driver, operator).run()
    assert (result.outcome, result.exit_code) == ("interrupted", EXIT_INTERRUPTED)
    t = Journal.load(path).tile(1)
    assert t.state == "pending" and t.device_job["job_id"] == "job-1-2"
    assert "nothing of it can print" in operator.text and "job-1-2 withdrawn" in operator.text


def test_resume_settles_sent_and_held_tiles_from_the_device_without_asking(tmp_path):
    journal, path = new_journal(tmp_path)
    for i, final in ((0, "sent"), (1, "held")):
        journal.transition(i, "sending")
        journal.record_device_job(i, {"job_id": f"job-{i}", "files": ["x.tif"]})
        journal.transition(i, final, note="no result from the RIP")
    journal.save(path)
    driver = RecordingDriver(path)
    driver.records.update({"job-0": "printed", "job-1": "printed"})
    operator = ScriptedOperator(interactive=False)
    assert resolve_on_resume(journal, path, operator, {}, driver=driver) is None
    assert operator.asked == []                                # nobody was asked
    back = Journal.load(path)
    assert [t.state for t in back.tiles] == ["done", "done", "pending"]
    assert "device: the device shows job-1 printed" in back.tile(1).history[-1]["note"]
    # a flag that contradicts the records is refused, one that agrees is fine
    (tmp_path / "b").mkdir()
    journal2, path2 = new_journal(tmp_path / "b")
    journal2.transition(0, "sending")
    journal2.record_device_job(0, {"job_id": "job-0", "files": ["x.tif"]})
    journal2.save(path2)
    result = resolve_on_resume(journal2, path2, operator, {0: "reprint"}, driver=driver)
    assert result.exit_code == EXIT_INPUT and "job-0 printed" in result.message


def test_a_device_that_cannot_name_a_send_stops_before_the_journal_changes(tmp_path):
    journal, path = new_journal(tmp_path)
    driver = RecordingDriver(path)
    driver.fail_begin = OSError("cannot create the simulated RIP's folder")
    before = path.read_bytes()
    result = JobRunner(journal, path, driver, ScriptedOperator()).run()
    assert result.exit_code == EXIT_INPUT and "cannot create" in result.message
    assert path.read_bytes() == before and driver.printed == []
