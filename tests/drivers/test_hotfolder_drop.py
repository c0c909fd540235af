"""Atomic drops into a hot folder: exact bytes, data before ticket, nothing left on failure,
refusals; and the race of an impatient RIP against the atomic and the naive writer."""

from __future__ import annotations

import errno
import hashlib
import os
import threading
import zlib

import numpy as np
import pytest

from drivers.hotfolder.drop import JobAlreadyDropped, drop_job, drop_non_atomic
from drivers.hotfolder.simulator import Inspection, SimulatedRip
from drivers.hotfolder.watch import HotFolderLayout
from drivers.jobs.errors import STOP, classify
from drivers.transports.errors import DeviceNotFound, PermissionDenied, TransportError
from drivers.transports.file import file_mode


@pytest.fixture
def hot(tmp_path):
    layout = HotFolderLayout.from_uri_path(tmp_path / "in")
    layout.input_dir.mkdir()
    return layout


def job_files(tag="a", n=2, size=5000):
    rng = np.random.default_rng(zlib.crc32(tag.encode()))
    return [(f"{tag}-{k}.tif", rng.bytes(size)) for k in range(n)]


def staged(layout):
    """Temp files left in the staging folder (tombstones of withdrawn files do not count)."""
    names = os.listdir(layout.staging_dir) if layout.staging_dir.exists() else []
    return [n for n in names if not n.endswith(".withdrawn")]


def tombstones(layout):
    """{name: size} of the tombstones an abandoned drop left (the record that it cannot print)."""
    if not layout.staging_dir.exists():
        return {}
    return {n[:-len(".withdrawn")]: (layout.staging_dir / n).stat().st_size
            for n in os.listdir(layout.staging_dir) if n.endswith(".withdrawn")}


def test_files_appear_complete_with_exact_bytes(hot):
    files = job_files()
    tk = ("a.xml", b"<HotfolderJob/>")
    paths = drop_job(hot, files, tk)
    assert paths == [hot.input_dir / n for n, _ in files] + [hot.input_dir / "a.xml"]
    for (name, data) in files + [tk]:
        assert (hot.input_dir / name).read_bytes() == data
        assert (os.stat(hot.input_dir / name).st_mode & 0o777) == file_mode()  # RIP can read
    assert staged(hot) == []
    assert sorted(os.listdir(hot.input_dir)) == sorted(
        [n for n, _ in files] + ["a.xml", hot.STAGING])


def test_ticket_is_renamed_last_and_every_file_is_complete_when_renamed(hot, monkeypatch):
    files = job_files(n=3)
    tk = ("a.json", b"{}")
    expected = dict(files + [tk])
    log, real_rename = [], os.rename

    def logging_rename(src, dst):
        assert os.path.dirname(src) == str(hot.staging_dir)          # staged on the same volume
        assert open(src, "rb").read() == expected[os.path.basename(dst)]
        log.append(os.path.basename(dst))
        real_rename(src, dst)

    monkeypatch.setattr(os, "rename", logging_rename)
    drop_job(hot, files, tk)
    assert log == ["a-0.tif", "a-1.tif", "a-2.tif", "a.json"]


def test_a_failed_write_leaves_nothing_behind(hot, monkeypatch):
    calls, real_fsync = [], os.fsync

    def failing_fsync(fd):
        calls.append(fd)
        if len(calls) == 2:                                  # the second file's fsync
            raise OSError(errno.EIO, "Input/output error")
        real_fsync(fd)

    monkeypatch.setattr(os, "fsync", failing_fsync)
    with pytest.raises(TransportError) as info:
        drop_job(hot, job_files(n=2), ("a.xml", b"<x/>"))
    assert str(hot.input_dir) in info.value.message
    assert staged(hot) == []
    assert os.listdir(hot.input_dir) == [hot.STAGING]       # nothing of the job is visible
    assert set(tombstones(hot)) == {"a-0.tif", "a-1.tif", "a.xml"}   # and it cannot print


def test_a_failed_ticket_rename_withdraws_the_data(hot, monkeypatch):
    real_rename = os.rename

    def rename(src, dst):
        if str(dst).endswith(".xml"):
            raise OSError(errno.ENOSPC, "No space left on device")
        real_rename(src, dst)

    monkeypatch.setattr(os, "rename", rename)
    with pytest.raises(TransportError, match="No space left") as info:
        drop_job(hot, job_files(n=2), ("a.xml", b"<x/>"))
    assert "free space" in info.value.advice
    assert staged(hot) == [] and os.listdir(hot.input_dir) == [hot.STAGING]
    assert tombstones(hot) == {"a-0.tif": 0, "a-1.tif": 0, "a.xml": 0}   # withdrawn, emptied


def test_reused_job_id_is_refused(hot):
    files = job_files()
    drop_job(hot, files, None)
    with pytest.raises(JobAlreadyDropped) as info:
        drop_job(hot, files, None)
    err = info.value
    assert isinstance(err, FileExistsError) and isinstance(err, TransportError)
    assert "a-0.tif already exists in the input folder" in err.message
    assert classify(err).action == STOP
    hot.success_dir.mkdir()
    (hot.success_dir / "b-0.tif").write_bytes(b"old")
    with pytest.raises(JobAlreadyDropped, match="success folder") as info:
        drop_job(hot, job_files("b", n=1), None)
    assert "new job id" in info.value.advice
    assert not (hot.input_dir / "b-0.tif").exists() and staged(hot) == []


def test_missing_folder_is_a_clear_error(tmp_path):
    lay = HotFolderLayout.from_uri_path(tmp_path / "not-mounted")
    with pytest.raises(DeviceNotFound) as info:
        drop_job(lay, job_files(n=1), None)
    err = info.value
    assert str(tmp_path / "not-mounted") in err.message and "does not exist" in err.message
    assert "mount" in err.advice and "create" in err.advice
    assert err.device == f"hotfolder://{tmp_path / 'not-mounted'}"
    assert classify(err).rule == "not-found"


def test_unwritable_folder_is_permission_denied(hot, monkeypatch):
    import tempfile

    def denied(*a, **k):
        raise PermissionError(errno.EACCES, "Permission denied")

    monkeypatch.setattr(tempfile, "mkstemp", denied)   # works when the tests run as root too
    with pytest.raises(PermissionDenied) as info:
        drop_job(hot, job_files(n=1), None)
    assert str(hot.input_dir) in info.value.message and "write permission" in info.value.advice
    assert os.listdir(hot.input_dir) == [hot.STAGING]


@pytest.mark.parametrize("name", ["../x.tif", "sub/x.tif", ".hidden", "a$b.tif", ""])
def test_bad_names_are_refused(hot, name):
    with pytest.raises(ValueError):
        drop_job(hot, [(name, b"x")], None)


def test_duplicate_names_are_refused(hot):
    with pytest.raises(ValueError, match="same name"):
        drop_job(hot, [("a.tif", b"x"), ("a.tif", b"y")], None)


def test_a_staged_file_taken_by_a_recursive_poller_is_explained(hot, monkeypatch):
    real_rename = os.rename

    def snatched(src, dst):
        os.unlink(src)                                  # a RIP polling subfolders took it
        real_rename(src, dst)

    monkeypatch.setattr(os, "rename", snatched)
    with pytest.raises(TransportError, match="vanished") as info:
        drop_job(hot, job_files(n=1), None)
    assert "subfolders" in info.value.advice


# ---------------------------------------------------------------------------- the race
MAGIC = b"MLT1"


def framed(seed: int, size: int) -> bytes:
    """A file whose end can be checked: magic, length, payload, sha256(payload)."""
    payload = np.random.default_rng(seed).bytes(size)
    return MAGIC + len(payload).to_bytes(8, "big") + payload + hashlib.sha256(payload).digest()


def framed_validator(path, ticket):
    data = path.read_bytes()
    if len(data) < 12 or data[:4] != MAGIC:
        return Inspection([f"truncated: {len(data)} bytes, no complete header"])
    n = int.from_bytes(data[4:12], "big")
    if len(data) != 12 + n + 32:
        return Inspection([f"truncated: {len(data)} of {12 + n + 32} bytes"])
    if hashlib.sha256(data[12:12 + n]).digest() != data[12 + n:]:
        return Inspection(["cannot parse: checksum mismatch"])
    return Inspection([])


def test_impatient_rip_never_sees_a_partial_atomic_drop(hot):
    jobs = {f"job{i:02d}.bin": framed(i, 1_500_000 + 37 * i) for i in range(20)}
    want = {n: hashlib.sha256(d).hexdigest() for n, d in jobs.items()}
    rip = SimulatedRip(hot, validator=framed_validator, settle_s=0, poll_s=0.0005)
    rip.start()
    try:
        for name, data in jobs.items():
            drop_job(hot, [(name, data)], None)
        assert rip.wait_finished(20, timeout_s=20)
    finally:
        rip.stop()
    assert not rip.errors
    assert sorted(p.name for p in rip.picked) == sorted(jobs)   # each taken once, nothing else
    assert {p.name: p.sha256 for p in rip.picked} == want
    assert all(p.complete and p.size == len(jobs[p.name]) for p in rip.picked)
    assert [j.status for j in rip.finished] == ["printed"] * 20
    for name, data in jobs.items():
        assert (hot.success_dir / name).read_bytes() == data


def test_rip_polling_at_every_step_of_the_atomic_writer(hot, monkeypatch):
    """Deterministic interleaving: the RIP polls before and after every fsync and rename."""
    rip = SimulatedRip(hot, validator=framed_validator, settle_s=0)
    inside = threading.local()
    polls = []

    def wrap(real):
        def step(*args):
            if getattr(inside, "on", False):
                return real(*args)
            inside.on = True
            try:
                polls.append(rip.poll_once())
                result = real(*args)
                polls.append(rip.poll_once())
            finally:
                inside.on = False
            return result
        return step

    monkeypatch.setattr(os, "fsync", wrap(os.fsync))
    monkeypatch.setattr(os, "rename", wrap(os.rename))
    jobs = {f"s{i}.bin": framed(100 + i, 200_000) for i in range(3)}
    for name, data in jobs.items():
        drop_job(hot, [(name, data)], None)
    rip.poll_once()
    assert len(polls) > 12
    assert {p.name: p.sha256 for p in rip.picked} == {
        n: hashlib.sha256(d).hexdigest() for n, d in jobs.items()}
    assert [j.status for j in rip.finished] == ["printed"] * 3


def test_impatient_rip_catches_the_naive_writer(hot):
    """The same RIP against a writer that writes under the final name: it takes partial files
    (so the tests above could fail)."""
    rip = SimulatedRip(hot, validator=framed_validator, settle_s=0)
    jobs = {f"n{i}.bin": framed(200 + i, 300_000) for i in range(3)}
    for name, data in jobs.items():
        drop_non_atomic(hot, [(name, data)], None, chunk=100_000, pause_s=0,
                        on_chunk=lambda n, w: rip.poll_once())
    partial = [p for p in rip.picked if p.sha256 != hashlib.sha256(jobs[p.name]).hexdigest()]
    assert len(partial) == 3
    assert all(p.size < len(jobs[p.name]) and not p.complete for p in partial)
    assert [j.status for j in rip.finished] == ["error"] * 3
    assert all(j.problems[0].startswith("truncated") for j in rip.finished)


def test_threaded_rip_catches_the_naive_writer_pausing_longer_than_its_poll(hot):
    rip = SimulatedRip(hot, validator=framed_validator, settle_s=0, poll_s=0.001)
    data = framed(7, 400_000)
    rip.start()
    try:
        drop_non_atomic(hot, [("slow.bin", data)], None, chunk=50_000, pause_s=0.03)
        assert rip.wait_finished(1, timeout_s=5)
    finally:
        rip.stop()
    assert rip.picked[0].size < len(data) and not rip.picked[0].complete
    assert rip.finished[0].status == "error"
