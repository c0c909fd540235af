"""Waiting for a RIP's result: success/error folders, reports (also half-written), removal,
deadlines; with a fake clock, so nothing really sleeps."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

from drivers.hotfolder.watch import HotFolderLayout, wait_for_outcome
from drivers.jobs.errors import HOLD, classify
from drivers.transports.errors import PrinterFault, TransportTimeout

NAMES = ["j1.tif", "j1.xml"]


class FakeTime:
    """clock/sleep pair; ``at(t, fn)`` runs fn once the clock reaches t (as a RIP would act)."""

    def __init__(self):
        self.t = 0.0
        self.events: list[tuple[float, object]] = []
        self.sleeps = 0

    def at(self, t, fn):
        self.events.append((t, fn))
        self.events.sort(key=lambda e: e[0])

    def clock(self):
        return self.t

    def sleep(self, s):
        assert s > 0
        self.sleeps += 1
        self.t += s
        while self.events and self.events[0][0] <= self.t + 1e-9:
            self.events.pop(0)[1]()


@pytest.fixture
def hot(tmp_path):
    layout = HotFolderLayout.from_uri_path(tmp_path / "in")
    for d in (layout.input_dir, layout.success_dir, layout.error_dir, layout.report_dir,
              layout.working_dir):
        d.mkdir(parents=True)
    return layout


def put(folder: Path, names=NAMES):
    for n in names:
        (folder / n).write_bytes(b"x")


def move(src: Path, dst: Path, names=NAMES):
    def go():
        for n in names:
            os.replace(src / n, dst / n)
    return go


def wait(layout, ft, **kw):
    kw.setdefault("deadline_s", 30)
    kw.setdefault("poll_s", 1.0)
    return wait_for_outcome(layout, "j1", NAMES, clock=ft.clock, sleep=ft.sleep, **kw)


def test_layout_from_uri_path(tmp_path):
    lay = HotFolderLayout.from_uri_path(f"hotfolder://{tmp_path}/in", success="../done",
                                        error="", reports="/var/rip/reports")
    assert lay.input_dir == tmp_path / "in"
    assert lay.success_dir == tmp_path / "in" / ".." / "done"
    assert lay.error_dir is None and lay.report_dir == Path("/var/rip/reports")
    default = HotFolderLayout.from_uri_path(tmp_path)
    assert (default.success_dir, default.error_dir, default.report_dir) == (
        tmp_path / "success", tmp_path / "error", tmp_path / "reports")
    assert default.staging_dir == tmp_path / ".multilayer-staging"
    assert HotFolderLayout.STAGING == ".multilayer-staging"


def test_printed_when_every_file_is_in_success_with_status_changes(hot):
    ft, said = FakeTime(), []
    put(hot.input_dir)
    ft.at(2, move(hot.input_dir, hot.working_dir))
    ft.at(5, move(hot.working_dir, hot.success_dir))
    out = wait(hot, ft, on_status=said.append)
    assert out.state == "printed" and out.where == hot.success_dir / "j1.tif"
    assert out.seconds == 5 and out.report is None
    assert said == ["waiting for the RIP to pick up j1.tif, j1.xml",
                    "RIP is processing j1.tif, j1.xml"]       # each once, although polled often
    assert ft.sleeps == 5


def test_one_file_in_success_is_not_yet_printed(hot):
    ft = FakeTime()
    put(hot.success_dir, NAMES[:1])
    put(hot.working_dir, NAMES[1:])
    ft.at(3, move(hot.working_dir, hot.success_dir, NAMES[1:]))
    assert wait(hot, ft).seconds == 3


def test_error_folder_and_report_raise_a_rejected_fault(hot):
    ft = FakeTime()
    put(hot.input_dir)

    def rip_rejects():
        move(hot.input_dir, hot.error_dir)()
        (hot.report_dir / "j1.json").write_text(json.dumps(
            {"job_id": "j1", "status": "error", "reason": "channel 5 has no spot name",
             "files": NAMES, "utc": "", "problems": ["channel 5 has no spot name", "x"]}))
    ft.at(4, rip_rejects)
    with pytest.raises(PrinterFault) as info:
        wait(hot, ft)
    fault = info.value
    assert fault.condition == "rip-rejected"
    assert "channel 5 has no spot name" in fault.message and "j1" in fault.message
    assert str(hot.report_dir / "j1.json") in fault.advice
    assert fault.where == hot.error_dir / "j1.tif" and fault.report["problems"][1] == "x"
    d = classify(fault)
    assert (d.action, d.rule) == (HOLD, "rip-rejected")
    assert d.advice.startswith(fault.advice)                # our advice reaches the operator


def test_error_folder_without_report_still_rejects(hot):
    ft = FakeTime()
    put(hot.error_dir, NAMES[:1])
    with pytest.raises(PrinterFault, match="moved j1.tif to its error folder") as info:
        wait(hot, ft)
    assert info.value.condition == "rip-rejected"


@pytest.mark.parametrize("status, printed", [("printed", True), ("ok", True),
                                             ("rejected", False), ("error", False)])
def test_report_alone_decides(tmp_path, status, printed):
    lay = HotFolderLayout.from_uri_path(tmp_path, success="", error="")
    lay.report_dir.mkdir()
    (lay.report_dir / "j1.json").write_text(json.dumps({"job_id": "j1", "status": status,
                                                        "reason": "why"}))
    ft = FakeTime()
    if printed:
        out = wait(lay, ft)
        assert out.state == "printed" and out.where == lay.report_dir / "j1.json"
        assert out.report["status"] == "printed"
    else:
        with pytest.raises(PrinterFault, match="rejected job j1: why"):
            wait(lay, ft)


def test_half_written_report_is_retried(hot):
    ft = FakeTime()
    put(hot.working_dir)
    report = hot.report_dir / "j1.json"
    full = json.dumps({"job_id": "j1", "status": "error", "reason": "bad", "files": NAMES})
    report.write_text(full[:20])                       # torn: must not raise, must not decide
    ft.at(3, lambda: report.write_text(full))
    with pytest.raises(PrinterFault, match="bad"):
        wait(hot, ft)
    assert ft.t == 3


def test_report_of_another_job_is_ignored(hot):
    ft = FakeTime()
    (hot.report_dir / "j1.json").write_text(json.dumps({"job_id": "other", "status": "error"}))
    put(hot.input_dir)
    with pytest.raises(TransportTimeout):
        wait(hot, ft, deadline_s=2)


def test_removed_when_no_folders_can_show_the_job(tmp_path):
    lay = HotFolderLayout.from_uri_path(tmp_path, success="", error="", reports="")
    ft = FakeTime()
    put(lay.input_dir)
    ft.at(2, lambda: [os.unlink(tmp_path / n) for n in NAMES])
    out = wait(lay, ft)
    assert (out.state, out.where, out.seconds) == ("removed", None, 2)


def test_files_in_working_are_not_removed(tmp_path):
    lay = HotFolderLayout.from_uri_path(tmp_path, success="", error="", reports="")
    lay.working_dir.mkdir()
    ft = FakeTime()
    put(lay.working_dir)
    ft.at(6, lambda: [os.unlink(lay.working_dir / n) for n in NAMES])
    assert wait(lay, ft).seconds == 6


def test_deadline_with_files_never_picked_up(hot):
    ft = FakeTime()
    put(hot.input_dir)
    with pytest.raises(TransportTimeout) as info:
        wait(hot, ft, deadline_s=10, poll_s=3)
    err = info.value
    assert ft.t == 10                                      # polled at 0, 3, 6, 9 and at 10
    assert "after 10 s" in err.message and "j1.tif, j1.xml still in the input folder" in \
        err.message and "never picked them up" in err.message
    assert "running" in err.advice and "paused" in err.advice
    d = classify(err)
    assert (d.action, d.rule) == (HOLD, "rip-no-answer")
    assert err.device == f"hotfolder://{hot.input_dir}"


def test_deadline_after_the_rip_took_the_files(hot):
    ft = FakeTime()
    put(hot.input_dir)
    ft.at(1, move(hot.input_dir, hot.working_dir))
    with pytest.raises(TransportTimeout) as info:
        wait(hot, ft, deadline_s=5)
    assert "took j1.tif, j1.xml" in info.value.message
    assert "never reported" in info.value.message
    assert "crashed" in info.value.advice and "before resuming" in info.value.advice


def test_taken_without_working_folder_keeps_waiting_when_success_is_configured(tmp_path):
    lay = HotFolderLayout.from_uri_path(tmp_path, working="")
    ft = FakeTime()
    said = []
    with pytest.raises(TransportTimeout, match="never reported"):
        wait(lay, ft, deadline_s=3, on_status=said.append)
    assert said == ["RIP took j1.tif, j1.xml; waiting for its result"]


def test_unreachable_input_folder(tmp_path):
    lay = HotFolderLayout.from_uri_path(tmp_path / "gone")
    ft = FakeTime()
    with pytest.raises(TransportTimeout, match="not reachable") as info:
        wait(lay, ft, deadline_s=2)
    assert "mount" in info.value.advice
