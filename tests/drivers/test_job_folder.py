"""Job folders: ids, job.json, profile copies, opening, stack changes and listing."""

from __future__ import annotations

import hashlib
import json
import shutil
from datetime import datetime, timedelta, timezone
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from drivers.jobs import folder as fmod
from drivers.jobs import journal as jmod
from drivers.jobs.folder import JobFolder, jobs_root, list_jobs, stack_digest
from drivers.jobs.journal import Journal, JournalError
from profiles import load_printer, load_tile

T0 = datetime(2025, 3, 4, 5, 6, 7, 123456, tzinfo=timezone.utc)


@pytest.fixture(autouse=True)
def no_user_profiles(tmp_path, monkeypatch):
    monkeypatch.setenv("MULTILAYER_PROFILE_DIR", str(tmp_path / "user-profiles"))


@pytest.fixture
def clock(monkeypatch):
    """Freeze the job folder's clock; ``clock.t`` may be moved by the test."""
    class Clock(datetime):
        t = T0

        @classmethod
        def now(cls, tz=None):
            return cls.t
    monkeypatch.setattr(fmod, "datetime", Clock)
    return Clock


def make_stack(folder: Path, n: int = 3) -> Path:
    folder.mkdir(parents=True)
    rng = np.random.default_rng(1)
    layers = []
    for k in range(n):
        Image.fromarray(rng.integers(0, 255, (8, 10, 4), dtype=np.uint8), "RGBA").save(
            folder / f"layer_{k:02d}.png")
        layers.append({"index": k, "z_mm": 3.0 * k, "image": f"layer_{k:02d}.png"})
    manifest = {"format": "multilayer-stack", "version": 1, "kind": "surface", "width_px": 10,
                "height_px": 8, "pixel_pitch_mm": 0.5, "layers": layers[::-1]}  # any order
    (folder / "stack.json").write_text(json.dumps(manifest))
    return folder


@pytest.fixture
def stack(tmp_path):
    return make_stack(tmp_path / "stack")


@pytest.fixture
def profiles():
    return load_printer("alps-md5500"), load_tile("borosilicate-4in")


INKS = ["white", "cyan"]


def create(root, stack, profiles, **kw):
    printer, tile = profiles
    n = len(json.loads((Path(stack) / "stack.json").read_text())["layers"])
    return JobFolder.create(root, stack, printer, tile, kw.pop("device", "sim://alps"),
                            dry_run=kw.pop("dry_run", False), inks_per_tile=[INKS] * n)


def test_jobs_root(monkeypatch, tmp_path):
    monkeypatch.delenv("MULTILAYER_JOBS_DIR", raising=False)
    monkeypatch.delenv("XDG_DATA_HOME", raising=False)
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert jobs_root() == tmp_path / "home" / ".local" / "share" / "multilayer" / "jobs"
    monkeypatch.setenv("XDG_DATA_HOME", "relative/ignored")
    assert jobs_root() == tmp_path / "home" / ".local" / "share" / "multilayer" / "jobs"
    monkeypatch.setenv("XDG_DATA_HOME", str(tmp_path / "xdg"))
    assert jobs_root() == tmp_path / "xdg" / "multilayer" / "jobs"
    monkeypatch.setenv("MULTILAYER_JOBS_DIR", str(tmp_path / "env"))
    assert jobs_root() == tmp_path / "env"
    assert jobs_root(str(tmp_path / "explicit")) == tmp_path / "explicit"


def test_stack_digest_covers_the_manifest_and_every_layer_in_order(tmp_path, stack):
    d = stack_digest(stack)
    assert len(d) == 64 and stack_digest(stack) == d
    (stack / "preview.png").write_bytes(b"not a layer")
    assert stack_digest(stack) == d  # only stack.json and its layers count
    other = make_stack(tmp_path / "copy")
    assert stack_digest(other) == d  # content, not location
    a, b = (other / "layer_00.png").read_bytes(), (other / "layer_01.png").read_bytes()
    (other / "layer_00.png").write_bytes(b)
    (other / "layer_01.png").write_bytes(a)
    assert stack_digest(other) != d  # swapped layers are a different stack
    with pytest.raises(JournalError, match="not found"):
        stack_digest(tmp_path / "nowhere")
    (other / "layer_02.png").unlink()
    with pytest.raises(JournalError, match="layer_02.png: cannot read"):
        stack_digest(other)
    (other / "stack.json").write_text("{")
    with pytest.raises(JournalError, match="cannot list the layer images"):
        stack_digest(other)


def test_create_twice_for_the_same_stack_gives_distinct_ids(tmp_path, stack, profiles, clock):
    root = tmp_path / "jobs"
    jobs = [create(root, stack, profiles) for _ in range(3)]
    base = f"20250304-050607-{stack_digest(stack)[:8]}"
    assert [j.job_id for j in jobs] == [base, base + "-2", base + "-3"]
    assert all(j.path == root / j.job_id and j.path.is_dir() for j in jobs)
    clock.t = T0 + timedelta(seconds=1)
    assert create(root, stack, profiles).job_id == f"20250304-050608-{stack_digest(stack)[:8]}"
    assert not [p for p in root.iterdir() if p.name.startswith(".") and p.is_dir()]  # no temps


def test_job_json_and_profile_copies(tmp_path, stack, profiles, clock):
    printer, tile = profiles
    job = create(tmp_path / "jobs", stack, profiles, device="usb://alps", dry_run=True)
    data = json.loads((job.path / "job.json").read_text())
    assert data == job.manifest
    assert data["format"] == "multilayer-print-job" and data["version"] == 1
    assert data["job_id"] == job.job_id and data["created"] == "2025-03-04T05:06:07.123456Z"
    assert data["stack"] == {"path": str(stack.resolve()), "digest": stack_digest(stack)}
    assert Path(data["stack"]["path"]).is_absolute()
    assert data["printer"] == {**printer.to_manifest(), "path": printer.path}
    assert data["tile"] == {**tile.to_manifest(), "path": tile.path}
    assert (data["device"], data["dry_run"], data["n_tiles"]) == ("usb://alps", True, 3)
    assert (job.path / "printer.toml").read_bytes() == Path(printer.path).read_bytes()
    assert (job.path / "tile.toml").read_bytes() == Path(tile.path).read_bytes()
    assert job.journal_path == job.path / "journal.json"
    # the first journal is part of the atomic creation: read back independently of Journal
    doc = json.loads(job.journal_path.read_text())
    body = doc["journal"]
    assert (doc["format"], body["job_id"], body["seq"], body["n_tiles"]) == (
        "multilayer-print-journal", job.job_id, 1, 3)
    assert [t["state"] for t in body["tiles"]] == ["pending"] * 3
    assert [[p["ink"] for p in t["passes"]] for t in body["tiles"]] == [INKS] * 3
    assert sorted(p.name for p in job.path.iterdir()) == ["job.json", "journal.json",
                                                          "printer.toml", "tile.toml"]
    p2, t2 = job.load_profiles()
    assert p2.to_manifest() == printer.to_manifest() and t2.to_manifest() == tile.to_manifest()
    assert (p2.path, t2.path) == (str(job.path / "printer.toml"), str(job.path / "tile.toml"))


def test_profiles_are_resumed_from_the_copies_not_the_users_edits(tmp_path, stack, monkeypatch):
    user = tmp_path / "user-profiles" / "tiles"
    user.mkdir(parents=True)
    shipped = Path(load_tile("borosilicate-4in").path)
    shutil.copyfile(shipped, user / "borosilicate-4in.toml")
    tile = load_tile("borosilicate-4in")
    assert Path(tile.path).parent == user
    job = create(tmp_path / "jobs", stack, (load_printer("alps-md5500"), tile))
    text = (user / "borosilicate-4in.toml").read_text()
    (user / "borosilicate-4in.toml").write_text(text.replace("name = ", "name = 'edited' #", 1))
    assert load_tile("borosilicate-4in").name == "edited"
    _, resumed = job.load_profiles()
    assert resumed.name == tile.name and resumed.sha256 == tile.sha256
    (job.path / "tile.toml").write_text(text.replace("name = ", "name = 'tampered' #", 1))
    with pytest.raises(JournalError, match="tile.toml: no longer gives the tile values"):
        job.load_profiles()


def test_create_refuses_a_profile_edited_since_it_was_loaded(tmp_path, stack):
    user = tmp_path / "user-profiles" / "tiles"
    user.mkdir(parents=True)
    shutil.copyfile(load_tile("acrylic-100mm").path, user / "acrylic-100mm.toml")
    tile = load_tile("acrylic-100mm")
    (user / "acrylic-100mm.toml").write_text(Path(tile.path).read_text() + "\n# edited\n")
    with pytest.raises(JournalError, match="changed since it was loaded"):
        create(tmp_path / "jobs", stack, (load_printer("alps-md5500"), tile))
    assert not any(p for p in (tmp_path / "jobs").glob("*") if not p.name.startswith("."))


def test_open_by_id_and_by_path(tmp_path, stack, profiles, monkeypatch):
    root = tmp_path / "jobs"
    job = create(root, stack, profiles)
    assert JobFolder.open(job.job_id, root) == job
    assert JobFolder.open(str(job.path)) == job
    monkeypatch.setenv("MULTILAYER_JOBS_DIR", str(root))
    assert JobFolder.open(job.job_id) == job
    monkeypatch.chdir(root)
    assert JobFolder.open(f"./{job.job_id}").manifest == job.manifest
    with pytest.raises(JournalError, match="no such print job"):
        JobFolder.open("20990101-000000-deadbeef", root)
    with pytest.raises(JournalError, match="no such print job"):
        JobFolder.open(str(tmp_path / "missing"))


@pytest.mark.parametrize("content, match", [
    (None, "job.json: missing"), ("{", "job.json: not valid JSON"), ("[]", "a JSON object"),
    ('{"format": "multilayer-print-job"}', "job.json: missing version"),
])
def test_open_a_broken_job_names_job_json(tmp_path, stack, profiles, content, match):
    job = create(tmp_path / "jobs", stack, profiles)
    if content is None:
        (job.path / "job.json").unlink()
    else:
        (job.path / "job.json").write_text(content)
    with pytest.raises(JournalError, match=match):
        JobFolder.open(job.job_id, tmp_path / "jobs")


def test_open_checks_format_and_version(tmp_path, stack, profiles):
    job = create(tmp_path / "jobs", stack, profiles)
    for key, value, match in (("format", "other", "format is 'other'"),
                              ("version", 2, "version 2 is not supported"),
                              ("n_tiles", 0, "bad n_tiles"), ("stack", {}, "stack must have")):
        (job.path / "job.json").write_text(json.dumps({**job.manifest, key: value}))
        with pytest.raises(JournalError, match=match):
            JobFolder.open(str(job.path))


def test_check_stack_detects_a_changed_layer(tmp_path, stack, profiles):
    job = create(tmp_path / "jobs", stack, profiles)
    job.check_stack()
    (stack / "notes.txt").write_text("unrelated file")
    job.check_stack()
    with Image.open(stack / "layer_01.png") as im:
        pixels = np.asarray(im).copy()
    pixels[0, 0, 0] ^= 1
    Image.fromarray(pixels, "RGBA").save(stack / "layer_01.png")
    with pytest.raises(JournalError, match="the stack was recomputed: its layers no longer "
                                           "match the tiles already printed"):
        job.check_stack()
    shutil.rmtree(stack)
    with pytest.raises(JournalError, match="not found"):
        job.check_stack()


def test_list_jobs_newest_first_with_summaries_and_errors(tmp_path, stack, profiles, clock):
    root = tmp_path / "jobs"
    assert list_jobs(root) == []
    jobs = []
    for k in range(5):
        clock.t = T0 + timedelta(minutes=k)
        jobs.append(create(root, stack, profiles))
    clock.t = T0 + timedelta(minutes=4)
    jobs.append(create(root, stack, profiles))  # same second as jobs[4]: "-2", newer
    j0 = jobs[0].load_journal()
    for s in ("sending", "sent", "done"):
        j0.transition(0, s)
    j0.save(jobs[0].journal_path)
    j1 = jobs[1].load_journal()
    j1.transition(2, "held", "load tile 2")
    j1.save(jobs[1].journal_path)
    (jobs[2].journal_path).write_text("{")  # broken journal, no backup (the first save)
    (jobs[3].path / "job.json").write_text("garbage")  # broken job
    j5 = jobs[5].load_journal()
    j5.transition(0, "sending")
    j5.save(jobs[5].journal_path)
    jobs[5].journal_path.write_text("")  # recovered from the backup, one save older
    (root / ".something.partial").mkdir()  # a folder being created
    (root / "stray-file").write_text("x")

    listed = list_jobs(root)
    assert [job.path for job, _ in listed] == [j.path for j in jobs[::-1]]
    summaries = {job.path.name: s for job, s in listed}
    s0, s1 = summaries[jobs[0].job_id], summaries[jobs[1].job_id]
    assert s0["state"] == "in-progress" and s0["counts"]["done"] == 1
    assert s1["state"] == "needs-operator" and s1["counts"]["held"] == 1
    assert "both unusable" in summaries[jobs[2].job_id]["error"]
    assert "job.json: not valid JSON" in summaries[jobs[3].job_id]["error"]
    broken = [job for job, _ in listed if job.path == jobs[3].path][0]
    assert broken.job_id == jobs[3].job_id and broken.manifest == {}
    assert summaries[jobs[4].job_id]["state"] == "pending"      # its journal came with it
    s5 = summaries[jobs[5].job_id]                   # the lost save had tile 0 sending
    assert s5["state"] == "needs-operator" and s5["uncertain"] == [0]
    assert s5["recovered_from_backup"] and "may have started tile 0" in s5["recovery_note"]


def test_list_jobs_reports_a_journal_of_another_job(tmp_path, stack, profiles, clock):
    root = tmp_path / "jobs"
    a = create(root, stack, profiles)
    a.journal_path.unlink()
    Journal.new("someone-else", 3, [["cyan"]] * 3).save(a.journal_path)
    [(_, summary)] = list_jobs(root)
    assert "belongs to job 'someone-else'" in summary["error"]


def test_concurrent_creates_in_the_same_second_get_distinct_intact_folders(tmp_path, stack,
                                                                           profiles, clock):
    from concurrent.futures import ThreadPoolExecutor

    root = tmp_path / "jobs"
    with ThreadPoolExecutor(4) as pool:
        jobs = list(pool.map(lambda _: create(root, stack, profiles), range(12)))
    assert len({j.job_id for j in jobs}) == 12
    opened = sorted(JobFolder.open(str(j.path)).job_id for j in jobs)
    assert opened == sorted(j.job_id for j in jobs)


def test_a_job_folder_without_a_journal_is_damaged_and_refused(tmp_path, stack, profiles):
    """Every job folder is created with its journal, so one without journal.json and .bak was
    damaged: refused by load_journal and listed as an error, never restarted."""
    root = tmp_path / "jobs"
    job = create(root, stack, profiles)
    job.journal_path.unlink()
    with pytest.raises(JournalError, match="damaged") as exc:
        job.load_journal()
    assert "NOT restarted" in str(exc.value)
    [(_, summary)] = list_jobs(root)
    assert "damaged" in summary["error"] and "state" not in summary


def test_only_a_complete_first_save_left_in_new_is_used(tmp_path, stack, profiles):
    """A kill during the very first save of an older job folder leaves job.json and
    journal.json.new: listing and loading agree. A pristine first save starts the job; a .new
    with progress in it is damage."""
    root = tmp_path / "jobs"
    job = create(root, stack, profiles)
    live = job.journal_path
    new = live.with_name("journal.json.new")
    live.rename(new)                                   # as if the rename never happened
    journal = job.load_journal()
    assert journal.seq == 1 and "nothing was sent yet" in journal.recovery_note
    [(_, summary)] = list_jobs(root)
    assert summary["state"] == "pending" and "nothing was sent yet" in summary["recovery_note"]
    journal.transition(0, "sending")
    text = json.loads(new.read_text())
    text["journal"] = journal.to_dict()
    text["sha256"] = hashlib.sha256(jmod._canonical(text["journal"])).hexdigest()
    new.write_text(json.dumps(text))
    with pytest.raises(JournalError, match="damaged"):
        job.load_journal()
    [(_, summary)] = list_jobs(root)
    assert "damaged" in summary["error"]


def test_create_refuses_ink_lists_that_do_not_match_the_layers(tmp_path, stack, profiles):
    printer, tile = profiles
    root = tmp_path / "jobs"
    with pytest.raises(JournalError, match="2 ink lists given for 3 tiles"):
        JobFolder.create(root, stack, printer, tile, "sim://alps", dry_run=False,
                         inks_per_tile=[INKS] * 2)
    assert [p.name for p in root.iterdir()] == [".create.lock"]        # no job, no temp folder
