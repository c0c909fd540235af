"""Settling a job from the hot folder's own folders: withdraw, tombstones, verdicts, discard.

Each case lays the folders out by hand the way a RIP (or a crash) leaves them, with plain file
operations, and checks what :func:`drivers.hotfolder.settle.settle_job` makes of it.
"""

from __future__ import annotations

import json
import os

import pytest

from drivers.hotfolder.settle import (discard_finished, settle_job, tombstone_path, withdraw)
from drivers.hotfolder.watch import HotFolderLayout, write_report

FILES = ["job-1.tif", "job-1.xml"]
WATCH = ["job-1.tif"]


@pytest.fixture
def hot(tmp_path):
    layout = HotFolderLayout.from_uri_path(tmp_path / "in", "success", "error", "reports")
    layout.input_dir.mkdir()
    return layout


def put(folder, name, data=b"data"):
    folder.mkdir(parents=True, exist_ok=True)
    (folder / name).write_bytes(data)


def test_files_still_in_the_input_are_withdrawn_ticket_first_and_leave_tombstones(
        hot, monkeypatch):
    for name in FILES:
        put(hot.input_dir, name, b"x" * 1000)
    order, real = [], os.rename
    monkeypatch.setattr(os, "rename", lambda a, b: (order.append(os.path.basename(a)),
                                                    real(a, b)))
    found = settle_job(hot, "job-1", FILES, WATCH)
    assert found.state == "withdrawn" and found.final and "withdrew" in found.text
    assert order == ["job-1.xml", "job-1.tif"]                   # the ticket first
    assert not any((hot.input_dir / n).exists() for n in FILES)
    assert [tombstone_path(hot, n).stat().st_size for n in FILES] == [0, 0]
    again = settle_job(hot, "job-1", FILES, WATCH)                # a later process still knows
    assert again.state == "withdrawn" and again.text == found.text


def test_success_folder_or_report_means_printed(hot):
    put(hot.success_dir, "job-1.tif")
    assert settle_job(hot, "job-1", FILES, WATCH).state == "printed"
    (hot.success_dir / "job-1.tif").unlink()
    write_report(hot, "job-1", "printed", files=FILES)
    assert settle_job(hot, "job-1", FILES, WATCH).state == "printed"


def test_error_folder_or_report_means_rejected_with_the_reason(hot):
    write_report(hot, "job-1", "error", reason="no spot channel named 'Spot 1'", files=FILES)
    found = settle_job(hot, "job-1", FILES, WATCH)
    assert found.state == "rejected" and "no spot channel" in found.text


def test_working_folder_means_busy_and_nothing_is_decided(hot):
    put(hot.working_dir, "job-1.tif")
    found = settle_job(hot, "job-1", FILES, WATCH)
    assert found.state == "busy" and not found.final and str(hot.working_dir) in found.text


def test_a_drop_killed_while_staging_never_reached_the_folder(hot):
    put(hot.staging_dir, ".job-1.tif.abc123.part")
    found = settle_job(hot, "job-1", FILES, WATCH)
    assert found.state == "withdrawn" and "never reached" in found.text
    assert os.listdir(hot.staging_dir) == []


def test_gone_without_trace_is_not_a_verdict(hot, tmp_path):
    assert settle_job(hot, "job-1", FILES, WATCH).state == "missing"
    bare = HotFolderLayout.from_uri_path(tmp_path / "bare", None, None)   # no success/error
    bare.input_dir.mkdir()
    assert settle_job(bare, "job-1", FILES, WATCH).state == "taken"
    gone = HotFolderLayout.from_uri_path(tmp_path / "unmounted", "success", "error")
    assert settle_job(gone, "job-1", FILES, WATCH).state == "unreachable"


def test_withdraw_reports_a_file_the_rip_takes_meanwhile(hot, monkeypatch):
    put(hot.input_dir, "job-1.tif")
    real = os.rename

    def rip_was_faster(src, dst):
        os.unlink(src)                                            # the RIP took it just now
        real(src, dst)

    monkeypatch.setattr(os, "rename", rip_was_faster)
    assert withdraw(hot, FILES) == ([], ["job-1.tif"])
    assert not tombstone_path(hot, "job-1.tif").exists()


def test_discard_finished_needs_the_report(hot):
    put(hot.success_dir, "job-1.tif")
    put(hot.success_dir, "job-1.xml")
    assert discard_finished(hot, "job-1", FILES) == []            # no report: keep the evidence
    write_report(hot, "job-1", "printed", files=FILES)
    removed = discard_finished(hot, "job-1", FILES)
    assert sorted(p.name for p in removed) == FILES and os.listdir(hot.success_dir) == []
    report = json.loads((hot.report_dir / "job-1.json").read_text())
    assert report["status"] == "printed"
    assert settle_job(hot, "job-1", FILES, WATCH).state == "printed"   # still settled
