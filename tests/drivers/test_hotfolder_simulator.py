"""The simulated RIP: settle time, what it sees, tickets (Ricoh-style waiting), faults, previews,
reports and ledger; and one real drop -> RIP -> wait round trip."""

from __future__ import annotations

import hashlib
import json
import os

import numpy as np
import pytest
from PIL import Image

from drivers.hotfolder.drop import drop_job, drop_non_atomic
from drivers.hotfolder.simulator import (REJECT_REASON, SLOW_S, Inspection, SimulatedRip,
                                         read_ledger)
from drivers.hotfolder.tickets import make_ticket
from drivers.hotfolder.watch import HotFolderLayout, wait_for_outcome
from drivers.transports.errors import PrinterFault, TransportTimeout


class Clock:
    def __init__(self):
        self.t = 0.0

    def __call__(self):
        return self.t


@pytest.fixture
def hot(tmp_path):
    layout = HotFolderLayout.from_uri_path(tmp_path / "in")
    layout.input_dir.mkdir()
    return layout


def rip(layout, **kw):
    kw.setdefault("settle_s", 0)
    return SimulatedRip(layout, **kw)


def names(folder):
    return sorted(p.name for p in folder.iterdir() if p.is_file()) if folder.exists() else []


def test_settle_time_is_observed_across_polls(hot):
    clock = Clock()
    r = rip(hot, settle_s=5, clock=clock)
    f = hot.input_dir / "a.tif"
    f.write_bytes(b"1" * 100)
    assert r.poll_once() == []                          # first sight at t=0
    clock.t = 3
    with open(f, "ab") as fh:                           # still growing at t=3
        fh.write(b"2" * 100)
    assert r.poll_once() == [] and r.picked == []
    clock.t = 7.9                                       # 4.9 s unchanged: not yet
    assert r.poll_once() == []
    clock.t = 8.0                                       # 5 s unchanged: taken, whole
    assert r.poll_once() == ["a"]
    assert r.picked[0].size == 200 and names(hot.success_dir) == ["a.tif"]


def test_sees_hidden_files_but_not_subfolders(hot):
    (hot.input_dir / ".~a.tif.tmp").write_bytes(b"temp")      # an application's temp file
    sub = hot.input_dir / "sub"
    sub.mkdir()
    (sub / "b.tif").write_bytes(b"b")
    hot.staging_dir.mkdir()
    (hot.staging_dir / ".c.tif.x.part").write_bytes(b"c")
    r = rip(hot)
    assert r.poll_once() == [".~a.tif"]
    assert [p.name for p in r.picked] == [".~a.tif.tmp"]
    assert (sub / "b.tif").exists() and (hot.staging_dir / ".c.tif.x.part").exists()


def test_ticket_mode_waits_for_the_ticket(hot):
    r = rip(hot, ticket="durst")
    drop_job(hot, [("j1.tif", b"data")], None)
    for _ in range(3):
        assert r.poll_once() == []
    assert names(hot.input_dir) == ["j1.tif"] and r.picked == []
    tk = make_ticket("durst", job_id="j1", name="n", file_name="j1.tif", file_url="j1.tif",
                     width_mm=20, height_mm=20)
    drop_job(hot, [], tk)
    assert r.poll_once() == ["j1"]
    assert [p.name for p in r.picked] == ["j1.tif", "j1.xml"]
    assert names(hot.success_dir) == ["j1.tif", "j1.xml"]


def test_ticket_mode_waits_for_every_file_the_ticket_names(hot):
    r = rip(hot, ticket="json")
    tk = make_ticket("json", job_id="j2", name="n", file_name="j2.tif",
                     file_url="file:///srv/in/j2.tif", width_mm=20, height_mm=20)
    drop_job(hot, [], tk)                                # ticket first (wrong order on purpose)
    assert r.poll_once() == [] and r.poll_once() == []
    drop_job(hot, [("j2.tif", b"data")], None)
    assert r.poll_once() == ["j2"]


def test_a_half_written_ticket_fails_the_job(hot):
    r = rip(hot, ticket="printfactory")
    tk = make_ticket("printfactory", job_id="j3", name="n", file_name="j3.tif",
                     file_url="j3.tif", width_mm=20, height_mm=20)
    drop_job(hot, [("j3.tif", b"data")], None)
    drop_non_atomic(hot, [], tk, chunk=len(tk[1]) // 2, pause_s=0,
                    on_chunk=lambda n, w: r.poll_once())
    job = r.finished[0]
    assert job.job_id == "j3" and job.status == "error"
    assert "cannot parse the ticket" in job.problems[0] and "malformed" in job.problems[0]
    assert names(hot.error_dir) == ["j3.xml"] and names(hot.input_dir) == ["j3.tif"]


def test_report_and_ledger_contents(hot, tmp_path):
    out = tmp_path / "out"
    r = rip(hot, out=out, ticket="durst")
    data = b"tile bytes"
    tk = make_ticket("durst", job_id="j4", name="n", file_name="j4.tif", file_url="j4.tif",
                     width_mm=20, height_mm=20)
    drop_job(hot, [("j4.tif", data)], tk)
    r.poll_once()
    report = json.loads((hot.report_dir / "j4.json").read_text())
    assert report["job_id"] == "j4" and report["status"] == "printed"
    assert report["files"] == ["j4.tif", "j4.xml"] and report["problems"] == []
    assert report["sha256"]["j4.tif"] == hashlib.sha256(data).hexdigest()
    assert report["utc"].endswith("Z") and report["reason"] == "printed"
    (line,) = read_ledger(out)
    assert line["job_id"] == "j4" and line["status"] == "printed"
    assert line["files"][0] == {"name": "j4.tif", "size": len(data),
                                "sha256": hashlib.sha256(data).hexdigest()}


def test_validator_problems_and_previews(hot, tmp_path):
    preview = np.zeros((4, 6, 3), np.uint8)
    preview[1, 2] = (255, 128, 7)
    seen = []

    def validator(path, ticket):
        seen.append((path.parent.name, ticket.job_id if ticket else None))
        if path.name.startswith("bad"):
            return Inspection(["channel 5 has no spot name", "no resolution"])
        return Inspection([], preview)

    out = tmp_path / "out"
    r = rip(hot, validator=validator, out=out)
    drop_job(hot, [("good.tif", b"g")], None)
    drop_job(hot, [("bad.tif", b"b")], None)
    assert sorted(r.poll_once()) == ["bad", "good"]
    assert seen == [("working", None)] * 2              # inspected in the working folder
    good, bad = sorted(r.finished, key=lambda j: j.job_id, reverse=True)
    assert good.preview == out / "good.png"
    assert np.array_equal(np.asarray(Image.open(out / "good.png")), preview)
    assert bad.status == "error" and bad.preview is None and not (out / "bad.png").exists()
    report = json.loads((hot.report_dir / "bad.json").read_text())
    assert report["status"] == "error" and report["reason"] == "channel 5 has no spot name"
    assert report["problems"] == ["channel 5 has no spot name", "no resolution"]
    assert names(hot.error_dir) == ["bad.tif"] and names(hot.success_dir) == ["good.tif"]
    assert all(p.complete for p in r.picked)          # problems, but none says "truncated"


def test_a_failing_validator_fails_the_job(hot):
    def boom(path, ticket):
        raise RuntimeError("cannot open TIFF")

    r = rip(hot, validator=boom)
    drop_job(hot, [("x.tif", b"x")], None)
    r.poll_once()
    assert r.finished[0].status == "error"
    assert "the validator failed: RuntimeError: cannot open TIFF" in r.finished[0].problems[0]


def test_reject_fault_after_n_jobs(hot):
    r = rip(hot, faults="reject", after=1)
    for k in range(3):
        drop_job(hot, [(f"r{k}.tif", b"x")], None)
    r.poll_once()
    assert [(j.job_id, j.status) for j in r.finished] == [
        ("r0", "printed"), ("r1", "error"), ("r2", "error")]
    assert json.loads((hot.report_dir / "r1.json").read_text())["reason"] == REJECT_REASON
    assert REJECT_REASON == "rejected by the simulated RIP (fault=reject)"
    with pytest.raises(PrinterFault, match="fault=reject") as info:
        wait_for_outcome(hot, "r2", ["r2.tif"], deadline_s=0)
    assert info.value.condition == "rip-rejected"


def test_crash_fault_leaves_the_job_in_working_and_stops(hot):
    r = rip(hot, faults=["crash"], after=1)
    for k in range(3):
        drop_job(hot, [(f"c{k}.tif", b"x")], None)
    assert r.poll_once() == ["c0"]
    assert r.crashed
    assert names(r.working_dir) == ["c1.tif"] and names(hot.input_dir) == ["c2.tif"]
    assert not (hot.report_dir / "c1.json").exists()
    assert r.poll_once() == [] and names(hot.input_dir) == ["c2.tif"]   # does nothing more
    with pytest.raises(TransportTimeout, match="took c1.tif") as info:
        wait_for_outcome(hot, "c1", ["c1.tif"], deadline_s=0)
    assert "crashed" in info.value.advice


def test_crash_ends_the_thread(hot):
    r = rip(hot, faults="crash", poll_s=0.001)
    drop_job(hot, [("t.tif", b"x")], None)
    r.start()
    r._thread.join(5)
    assert not r.running and r.crashed and r.finished == []


def test_silent_fault_never_picks_up(hot):
    r = rip(hot, faults="silent")
    drop_job(hot, [("s.tif", b"x")], None)
    assert r.poll_once() == [] and r.picked == []
    with pytest.raises(TransportTimeout, match="never picked it up"):
        wait_for_outcome(hot, "s", ["s.tif"], deadline_s=0)


def test_slow_fault_keeps_the_job_in_working(hot):
    clock = Clock()
    r = rip(hot, faults="slow", process_s=3, clock=clock)
    drop_job(hot, [("w.tif", b"x")], None)
    assert r.poll_once() == [] and names(r.working_dir) == ["w.tif"]
    clock.t = 2.9
    assert r.poll_once() == []
    clock.t = 3.0
    assert r.poll_once() == ["w"] and names(hot.success_dir) == ["w.tif"]
    assert rip(hot, faults="slow").process_s == SLOW_S


def test_from_query(hot, tmp_path):
    r = SimulatedRip.from_query(hot, {"fault": "reject,slow", "after": "2", "settle_s": "0.5",
                                      "poll_s": "0.1", "process_s": "1", "ticket": "json",
                                      "out": str(tmp_path / "o")})
    assert r.faults == {"reject", "slow"} and r.after == 2 and r.settle_s == 0.5
    assert (r.poll_s, r.process_s, r.ticket, r.out) == (0.1, 1.0, "json", tmp_path / "o")
    with pytest.raises(ValueError, match="unknown simulated RIP option"):
        SimulatedRip.from_query(hot, {"colour": "red"})
    with pytest.raises(ValueError, match="unknown RIP fault"):
        SimulatedRip.from_query(hot, {"fault": "explode"})
    with pytest.raises(ValueError, match="must not be the input folder"):
        SimulatedRip(HotFolderLayout.from_uri_path(hot.input_dir, reports="."))


def test_drop_rip_wait_round_trip(hot, tmp_path):
    """Real threads and clock: drop with a ticket, the RIP settles and prints, the wait sees it."""
    statuses = []
    with rip(hot, ticket="durst", settle_s=0.05, poll_s=0.01, out=tmp_path / "o"):
        tk = make_ticket("durst", job_id="rt", name="n", file_name="rt.tif",
                         file_url=f"file://{hot.input_dir}/rt.tif", width_mm=20, height_mm=20)
        drop_job(hot, [("rt.tif", b"tile")], tk)
        out = wait_for_outcome(hot, "rt", ["rt.tif", "rt.xml"], deadline_s=5, poll_s=0.01,
                               on_status=statuses.append)
    assert out.state == "printed" and out.report["files"] == ["rt.tif", "rt.xml"]
    assert statuses and statuses[0].startswith("waiting for the RIP to pick up")
    assert not os.listdir(hot.staging_dir) and names(hot.input_dir) == []


def test_an_unsafe_ticket_job_id_falls_back_to_the_ticket_stem(hot):
    r = rip(hot, ticket="durst")
    tk = (b'<HotfolderJob><ProductionJob name="n" externalId="../../etc/evil">'
          b'<PrintItem unit="mm" width="1" height="1" url="safe.tif"/></ProductionJob>'
          b'</HotfolderJob>')
    drop_job(hot, [("safe.tif", b"x")], ("safe.xml", tk))
    assert r.poll_once() == ["safe"]
    assert names(hot.report_dir) == ["safe.json"]


@pytest.mark.parametrize("query, named", [({"after": "x"}, "after='x'"), ({"poll_s": "inf"}, "poll_s='inf'"),
                                          ({"settle_s": "-1"}, "settle_s='-1'"),
                                          ({"speed": "1"}, "unknown simulated RIP option")])
def test_rip_values_are_checked_and_the_parameter_named(tmp_path, query, named):
    import re

    from drivers.hotfolder.simulator import SimulatedRip
    from drivers.hotfolder.watch import HotFolderLayout

    with pytest.raises(ValueError, match=re.escape(named)):
        SimulatedRip.from_query(HotFolderLayout.from_uri_path(tmp_path), query)
