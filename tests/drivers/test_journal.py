"""The print journal: transitions, strict reading, CUPS-style saving, recovery and crash safety."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from drivers.jobs import journal as jmod
from drivers.jobs.journal import PASS_STATES, TILE_STATES, Journal, JournalError

INKS = [["white", "cyan", "magenta", "yellow"], ["white", "cyan"], ["cyan"]]
ALLOWED = {
    "pending": {"sending", "skipped", "held"},
    "sending": {"sent", "failed", "held", "pending"},
    "sent": {"done", "failed", "held"},
    "failed": {"pending", "skipped"},
    "held": {"pending", "skipped"},
    "done": set(),
    "skipped": set(),
}
# a way to bring a pending tile into each state with allowed transitions
PATH_TO = {"pending": [], "sending": ["sending"], "sent": ["sending", "sent"],
           "failed": ["sending", "failed"], "held": ["held"],
           "done": ["sending", "sent", "done"], "skipped": ["skipped"]}


def fresh(n: int = 3) -> Journal:
    return Journal.new("20250101-000000-abcdef12", n, INKS[:n])


def brought_to(state: str, index: int = 1) -> Journal:
    j = fresh()
    for s in PATH_TO[state]:
        j.transition(index, s, f"to {s}")
    assert j.tile(index).state == state
    return j


def saved_pair(tmp_path: Path) -> tuple[Path, Journal, Journal]:
    """journal.json holds ``new`` (seq 2), journal.json.bak holds ``old`` (seq 1)."""
    path = tmp_path / "journal.json"
    j = fresh()
    j.save(path)
    old = Journal.load(path)
    j.transition(0, "sending")
    j.set_pass(0, 0, "printing")
    j.save(path)
    return path, old, Journal.load(path)


# --- transitions ---------------------------------------------------------------------------------

@pytest.mark.parametrize("src", TILE_STATES)
@pytest.mark.parametrize("dst", TILE_STATES)
def test_every_transition_is_allowed_or_refused_by_the_table(src, dst):
    j = brought_to(src)
    if dst in ALLOWED[src]:
        j.transition(1, dst, "why")
        t = j.tile(1)
        assert t.state == dst
        assert t.history[-1]["from"] == src and t.history[-1]["to"] == dst
        assert t.history[-1]["note"] == "why" and t.history[-1]["t"].endswith("Z")
    else:
        with pytest.raises(JournalError) as exc:
            j.transition(1, dst)
        msg = str(exc.value)
        assert "tile 1" in msg and repr(src) in msg and repr(dst) in msg
        assert j.tile(1).state == src  # unchanged


def test_unknown_state_and_unknown_tile_are_refused():
    j = fresh()
    with pytest.raises(JournalError, match="unknown state 'printed'"):
        j.transition(0, "printed")
    with pytest.raises(JournalError, match="no tile 3"):
        j.transition(3, "sending")
    with pytest.raises(JournalError, match="no tile -1"):
        j.tile(-1)


def test_forbidden_moves_out_of_an_interrupted_tile_point_to_resolve_interrupted():
    j = brought_to("sent")
    for dst in ("pending", "skipped"):
        with pytest.raises(JournalError, match="resolve_interrupted"):
            j.transition(1, dst)
    j = brought_to("sending")
    with pytest.raises(JournalError, match="resolve_interrupted"):
        j.transition(1, "done")


def test_attempts_messages_and_pass_reset():
    j = fresh()
    j.transition(0, "sending")
    j.set_pass(0, 0, "done")
    j.set_pass(0, 1, "printing")
    j.transition(0, "failed", "ribbon end")
    t = j.tile(0)
    assert (t.attempts, t.message) == (1, "ribbon end")
    j.transition(0, "pending", "operator: reprint")
    assert [p.state for p in t.passes] == ["pending"] * 4
    assert t.message == "ribbon end"  # the last error stays until the next one
    j.transition(0, "sending")
    j.transition(0, "held", "load tile 0")
    assert (t.attempts, t.message) == (2, "load tile 0")
    assert [h["to"] for h in t.history] == ["sending", "failed", "pending", "sending", "held"]


def test_set_pass_checks_state_and_index():
    j = fresh()
    for state in PASS_STATES:
        j.set_pass(2, 0, state)
        assert j.tile(2).passes[0].state == state
    with pytest.raises(JournalError, match="unknown pass state 'sent'"):
        j.set_pass(2, 0, "sent")
    with pytest.raises(JournalError, match="no pass 1"):
        j.set_pass(2, 1, "done")


@pytest.mark.parametrize("src", ["sending", "sent"])
@pytest.mark.parametrize("decision, dst", [("reprint", "pending"), ("skip", "skipped"),
                                           ("printed", "done")])
def test_resolve_interrupted(src, decision, dst):
    j = brought_to(src)
    j.set_pass(1, 0, "printing")
    assert j.interrupted() == [1]
    j.resolve_interrupted(1, decision, "looked at the tile")
    t = j.tile(1)
    assert t.state == dst and j.interrupted() == []
    assert t.message == "looked at the tile"
    assert decision in t.history[-1]["note"] and t.history[-1]["from"] == src
    if dst == "pending":
        assert {p.state for p in t.passes} == {"pending"}
    if dst == "done":
        assert {p.state for p in t.passes} == {"done"}


def test_resolve_interrupted_refuses_other_tiles_and_decisions():
    j = brought_to("sent")
    with pytest.raises(JournalError, match="not interrupted"):
        j.resolve_interrupted(0, "printed")  # tile 0 is pending
    with pytest.raises(JournalError, match="unknown decision 'retry'"):
        j.resolve_interrupted(1, "retry")
    assert j.tile(1).state == "sent"


def test_summary_states():
    j = fresh()
    assert j.summary()["state"] == "pending"
    j.transition(0, "skipped")
    assert j.summary()["state"] == "in-progress"
    j.transition(1, "sending")
    s = j.summary()
    assert s["state"] == "needs-operator" and s["interrupted"] == [1]
    j.transition(1, "sent")
    j.transition(1, "done")
    j.transition(2, "held", "load tile 2")
    assert j.summary()["state"] == "needs-operator"
    j.transition(2, "pending")
    assert j.summary()["state"] == "in-progress"
    for s in ("sending", "sent", "done"):
        j.transition(2, s)
    s = j.summary()
    assert s["state"] == "done" and s["n_tiles"] == 3 and s["recovered_from_backup"] is False
    assert s["counts"] == {"pending": 0, "sending": 0, "sent": 0, "done": 2, "failed": 0,
                           "held": 0, "skipped": 1}
    assert brought_to("failed").summary()["state"] == "needs-operator"


def test_new_checks_its_arguments():
    with pytest.raises(JournalError, match="2 ink lists given for 3 tiles"):
        Journal.new("job", 3, INKS[:2])
    with pytest.raises(JournalError, match="n_tiles must be >= 1"):
        Journal.new("job", 0, [])
    with pytest.raises(JournalError, match="job_id"):
        Journal.new("", 1, [["cyan"]])
    with pytest.raises(JournalError, match="tile 0: inks"):
        Journal.new("job", 1, [["cyan", ""]])
    j = fresh()
    assert [[p.ink for p in t.passes] for t in j.tiles] == INKS
    assert all(t.state == "pending" and t.attempts == 0 for t in j.tiles) and j.seq == 0


# --- strict reading ------------------------------------------------------------------------------

def _body() -> dict:
    j = brought_to("failed")
    return j.to_dict()


@pytest.mark.parametrize("mutate, match", [
    (lambda d: d["tiles"][1].update(state="printed"), "tile 1: unknown state 'printed'"),
    (lambda d: d["tiles"][1]["passes"][0].update(state="sent"), "tile 1 pass 0: unknown state"),
    (lambda d: d["tiles"][1].update(attempts="1"), "tile 1: attempts"),
    (lambda d: d["tiles"][1].update(attempts=True), "tile 1: attempts"),
    (lambda d: d["tiles"][1].update(message=None), "tile 1: message"),
    (lambda d: d["tiles"][2].update(index=3), "tile #2: index is 3, expected 2"),
    (lambda d: d["tiles"].pop(1), "n_tiles is 3 but 2 tiles"),
    (lambda d: d.update(n_tiles=4), "n_tiles is 4 but 3 tiles"),
    (lambda d: d.update(seq=-1), "seq"),
    (lambda d: d.update(version=3), "version 3 is not supported"),
    (lambda d: d["tiles"][1].update(device_job={"files": [1]}), "tile 1: device_job"),
    (lambda d: d.update(job_id=7), "job_id"),
    (lambda d: d.update(extra=1), "unknown key"),
    (lambda d: d["tiles"][0].pop("history"), "tile #0: missing history"),
    (lambda d: d["tiles"][1]["history"][0].update(to="nowhere"), "tile 1 history 0"),
    (lambda d: d["tiles"][1].update(passes={}), "tile 1: passes must be a list"),
    (lambda d: d.update(tiles="abc"), "tiles must be a list"),
])
def test_from_dict_is_strict(mutate, match):
    data = _body()
    mutate(data)
    with pytest.raises(JournalError, match=match) as exc:
        Journal.from_dict(data, "somewhere/journal.json")
    assert str(exc.value).startswith("somewhere/journal.json: ")


def test_from_dict_round_trip():
    j = brought_to("held")
    assert Journal.from_dict(json.loads(json.dumps(j.to_dict())), "x") == j


# --- saving and loading --------------------------------------------------------------------------

def test_save_load_round_trip(tmp_path):
    path = tmp_path / "journal.json"
    j = brought_to("sent")
    j.tile(1).message = "ünïcode note"
    j.save(path)
    assert j.seq == 1 and not (tmp_path / "journal.json.bak").exists()
    back = Journal.load(path)
    assert back == j and back.seq == 1
    assert (back.recovered_from_backup, back.recovery_note) == (False, "")
    j.transition(1, "done")
    j.save(path)
    assert Journal.load(path) == j and Journal.load(path).seq == 2
    assert Journal.load(tmp_path / "journal.json.bak").seq == 1  # one backup kept
    assert sorted(p.name for p in tmp_path.iterdir()) == ["journal.json", "journal.json.bak"]
    text = path.read_text(encoding="utf-8")
    doc = json.loads(text)
    assert list(doc) == ["format", "journal", "sha256"]  # sorted keys
    assert doc["format"] == "multilayer-print-journal" and len(doc["sha256"]) == 64
    assert text == json.dumps(doc, sort_keys=True, indent=1, ensure_ascii=False) + "\n"


def test_truncated_journal_at_every_length_recovers_the_backup(tmp_path):
    path, old, new = saved_pair(tmp_path)
    good = path.read_bytes()
    for cut in range(0, len(good) - 1):  # len - 1 only drops the final newline
        path.write_bytes(good[:cut])
        j = Journal.load(path)
        assert j == old and j.seq == 1 and j.recovered_from_backup, cut
        assert "journal.json" in j.recovery_note and "journal.json.bak" in j.recovery_note


@pytest.mark.parametrize("bit", [0x01, 0x04, 0x80])
def test_a_flipped_bit_anywhere_is_detected(tmp_path, bit):
    path, old, new = saved_pair(tmp_path)
    good = path.read_bytes()
    for pos in range(len(good)):
        path.write_bytes(good[:pos] + bytes([good[pos] ^ bit]) + good[pos + 1:])
        j = Journal.load(path)
        assert j == old and j.recovered_from_backup, (pos, good[pos:pos + 1])


def test_a_changed_value_is_caught_by_the_checksum(tmp_path):
    path, old, new = saved_pair(tmp_path)
    doc = json.loads(path.read_text())
    doc["journal"]["tiles"][0]["state"] = "done"  # still valid JSON, valid states
    path.write_text(json.dumps(doc, sort_keys=True, indent=1))
    j = Journal.load(path)
    assert j == old and "checksum mismatch" in j.recovery_note


@pytest.mark.parametrize("content", [b"", b"\x00\xff\xfe garbage", b"not json", b"[]", b"{}",
                                     b'{"format": "x", "journal": {}, "sha256": ""}',
                                     b"[" * 100000, b"\n"])
def test_garbage_or_empty_falls_back_to_the_backup(tmp_path, content):
    path, old, new = saved_pair(tmp_path)
    path.write_bytes(content)
    j = Journal.load(path)
    assert j == old and j.recovered_from_backup and j.recovery_note


def test_a_valid_checksum_over_an_invalid_body_falls_back(tmp_path):
    path, old, new = saved_pair(tmp_path)
    body = new.to_dict()
    body["tiles"][0]["state"] = "exploded"
    doc = {"format": "multilayer-print-journal", "journal": body,
           "sha256": jmod.hashlib.sha256(jmod._canonical(body)).hexdigest()}
    path.write_text(json.dumps(doc))
    j = Journal.load(path)
    assert j == old and "unknown state 'exploded'" in j.recovery_note


def test_missing_journal_with_a_good_backup(tmp_path):
    path, old, new = saved_pair(tmp_path)
    path.unlink()
    j = Journal.load(path)
    assert j == old and j.recovered_from_backup
    assert "missing" in j.recovery_note and "journal.json.bak" in j.recovery_note


@pytest.mark.parametrize("live, bak", [(b"garbage", b""), (None, b"{"), (b"", None), (None, None)])
def test_both_unusable_is_an_error_never_a_fresh_journal(tmp_path, live, bak):
    path = tmp_path / "journal.json"
    for p, content in ((path, live), (tmp_path / "journal.json.bak", bak)):
        if content is not None:
            p.write_bytes(content)
    before = sorted(tmp_path.iterdir())
    with pytest.raises(JournalError) as exc:
        Journal.load(path)
    msg = str(exc.value)
    assert "both unusable" in msg and "NOT restarted silently" in msg
    assert f"inspect {tmp_path}" in msg and "new job" in msg
    assert sorted(tmp_path.iterdir()) == before  # nothing created or changed


@pytest.mark.parametrize("stale", [b"garbage", b"", None])
def test_a_stale_new_file_is_ignored_and_reported(tmp_path, stale):
    path, old, new = saved_pair(tmp_path)
    newer = Journal.load(path)
    newer.transition(0, "sent")
    newer.seq += 5
    newer_text = json.dumps({"format": "multilayer-print-journal", "journal": newer.to_dict(),
                             "sha256": jmod.hashlib.sha256(
                                 jmod._canonical(newer.to_dict())).hexdigest()})
    (tmp_path / "journal.json.new").write_bytes(stale if stale is not None else newer_text.encode())
    j = Journal.load(path)
    assert j == new and not j.recovered_from_backup  # even a valid, newer .new is not used
    assert "journal.json.new" in j.recovery_note
    path.unlink()  # crash between the two renames: the backup is the last complete save
    j = Journal.load(path)
    assert j == old and j.recovered_from_backup and "interrupted" in j.recovery_note


def test_save_refuses_another_jobs_journal_and_a_newer_copy(tmp_path):
    path, old, new = saved_pair(tmp_path)
    with pytest.raises(JournalError, match="belongs to job"):
        Journal.new("another-job", 1, [["cyan"]]).save(path)
    with pytest.raises(JournalError, match="reload it"):
        old.save(path)  # seq 1, the file has seq 2: someone saved since
    with pytest.raises(JournalError, match="reload it"):
        fresh().save(path)  # a fresh journal never replaces a job's journal
    assert Journal.load(path) == new


def test_saving_after_a_recovery_keeps_the_good_backup(tmp_path):
    path, old, new = saved_pair(tmp_path)
    path.write_bytes(b"damaged")
    j = Journal.load(path)
    assert j.recovered_from_backup
    j.transition(1, "skipped")
    j.save(path)
    assert Journal.load(path) == j
    assert Journal.load(tmp_path / "journal.json.bak") == old  # not replaced by the damaged file


# --- crash safety --------------------------------------------------------------------------------

class Crash(BaseException):
    """Stands for the process dying: not an Exception, so no handler swallows it."""


def crash_at(monkeypatch, k: int, names=("replace", "fsync")) -> list[str]:
    """Make the k-th call (1-based) to any of os.<names> raise Crash; return the call log."""
    calls: list[str] = []
    for name in names:
        real = getattr(os, name)

        def fake(*args, _real=real, _name=name, **kw):
            calls.append(_name)
            if len(calls) == k:
                raise Crash(_name)
            return _real(*args, **kw)
        monkeypatch.setattr(os, name, fake)
    return calls


def state(j: Journal) -> tuple:
    return j.seq, [(t.state, t.attempts, t.message, [p.state for p in t.passes]) for t in j.tiles]


@pytest.mark.parametrize("earlier_saves", [0, 1, 2])
@pytest.mark.parametrize("names", [("replace", "fsync"), ("replace",), ("fsync",)])
def test_a_crash_at_any_step_of_save_leaves_the_old_or_the_new_journal(tmp_path, monkeypatch,
                                                                       earlier_saves, names):
    steps = 4 if earlier_saves else 3  # fsync .new, [live -> .bak], .new -> live, fsync dir
    for k in range(1, steps + 2):
        folder = tmp_path / f"k{k}"
        folder.mkdir()
        path = folder / "journal.json"
        j = fresh()
        for _ in range(earlier_saves):
            j.save(path)
        old = state(j) if earlier_saves else None
        j.transition(2, "sending")
        j.set_pass(2, 0, "printing")
        with monkeypatch.context() as m:
            calls = crash_at(m, k, names)
            try:
                j.save(path)
                crashed = False
            except Crash:
                crashed = True
        assert crashed == (k <= len(calls)), (k, calls)
        new = state(j)
        if not earlier_saves and crashed and not path.exists():
            with pytest.raises(JournalError, match="both unusable"):  # never saved: no journal
                Journal.load(path)
            continue
        got = state(Journal.load(path))
        assert got in (old, new), (k, calls)
        if not crashed:
            assert got == new


def test_a_crash_between_any_two_transitions_loses_nothing_and_duplicates_nothing(
        tmp_path, monkeypatch):
    """Replay a whole job with a crash injected at every save step: after each crash the
    journal on disk is exactly the state after the last save that returned, or the one after."""
    script = [(0, "sending"), (0, "sent"), (0, "done"), (1, "sending"), (1, "failed"),
              (1, "pending"), (1, "sending"), (1, "sent"), (1, "done"), (2, "held"),
              (2, "pending"), (2, "sending"), (2, "sent"), (2, "done")]

    def run(folder: Path, k: int | None) -> tuple[list, int]:
        path, j, snaps = folder / "journal.json", fresh(), []
        with monkeypatch.context() as m:
            if k is not None:
                crash_at(m, k)
            try:
                j.save(path)
                snaps.append(state(j))
                for index, to in script:
                    j.transition(index, to, "note")
                    j.save(path)
                    snaps.append(state(j))
            except Crash:
                return snaps, j.seq
        return snaps, -1

    (tmp_path / "ref").mkdir()
    full, _ = run(tmp_path / "ref", None)
    assert len(full) == len(script) + 1
    k = 1
    while True:
        folder = tmp_path / f"k{k}"
        folder.mkdir()
        snaps, crashed_seq = run(folder, k)
        if crashed_seq == -1:
            break
        if not snaps and not (folder / "journal.json").exists():
            k += 1
            continue
        got = state(Journal.load(folder / "journal.json"))
        assert got in full[max(0, len(snaps) - 1):len(snaps) + 1], k
        k += 1
    assert k > 4 * len(script)  # every step of every save was tried


_CHILD = """
import sys
from drivers.jobs.journal import Journal
path = sys.argv[1]
j = Journal.new("kill-test", 200, [["white", "cyan"]] * 200)
j.save(path)
print("ready", flush=True)
for k in range(200):
    for to in ("sending", "sent", "done"):
        j.transition(k, to, "x" * 50)
        j.save(path)
"""


def test_killing_a_writer_at_random_moments_always_leaves_a_loadable_journal(tmp_path):
    root = Path(__file__).resolve().parents[2]
    env = {**os.environ, "PYTHONPATH": str(root)}
    for round_ in range(6):
        path = tmp_path / f"r{round_}" / "journal.json"
        path.parent.mkdir()
        proc = subprocess.Popen([sys.executable, "-c", _CHILD, str(path)], env=env,
                                stdout=subprocess.PIPE)
        assert proc.stdout.readline().strip() == b"ready"
        time.sleep(0.02 + 0.03 * round_)
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        proc.stdout.close()
        j = Journal.load(path)
        done = [t.index for t in j.tiles if t.state == "done"]
        assert done == list(range(len(done)))  # tiles in order, none lost
        assert len(j.interrupted()) <= 1
        assert j.seq == 1 + 3 * len(done) + {"pending": 0, "sending": 1, "sent": 2}[
            j.tiles[len(done)].state if len(done) < 200 else "pending"]
