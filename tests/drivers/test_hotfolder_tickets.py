"""Hot-folder job tickets: element/attribute names as the vendors spell them, units, escaping,
and the independent parser the simulated RIP uses."""

from __future__ import annotations

import json
import uuid
import xml.etree.ElementTree as ET

import pytest

from drivers.hotfolder.tickets import (TICKETS, TicketError, make_ticket, read_ticket,
                                       ticket_kind_for, url_base_name)

URL = "smb://rip-host/hot/job-0007.tif"


def ticket(kind, **kw):
    args = dict(job_id="job-0007", name="Spot tile 7", file_name="job-0007.tif", file_url=URL,
                width_mm=152.4, height_mm=50.8, copies=3)
    args.update(kw)
    return make_ticket(kind, **args)


@pytest.mark.parametrize("kind", ["durst", "printfactory", "json"])
def test_each_kind_round_trips(kind):
    name, data = ticket(kind, name="Tile <7> & \"front\" – grün")
    assert name == "job-0007" + (".json" if kind == "json" else ".xml")
    info = read_ticket(kind, data, source=name)
    assert info.job_id == "job-0007"
    assert info.name == "Tile <7> & \"front\" – grün"
    assert info.files == ["job-0007.tif"] and info.urls == [URL]
    assert info.width_mm == pytest.approx(152.4, abs=1e-4)
    assert info.height_mm == pytest.approx(50.8, abs=1e-4)
    assert info.copies == 3 and info.kind == kind


def test_none_is_no_ticket():
    assert ticket("none") is None
    assert TICKETS == ("durst", "printfactory", "json", "none")
    with pytest.raises(ValueError, match="unknown ticket kind"):
        ticket("fiery")


def test_durst_names_as_the_spec_spells_them():
    _, data = ticket("durst")
    assert data.startswith(b'<?xml version="1.0" encoding="UTF-8"?>')
    root = ET.fromstring(data)
    assert root.tag == "HotfolderJob"
    jobs = root.findall("ProductionJob")
    assert len(jobs) == 1
    assert jobs[0].get("externalId") == "job-0007" and jobs[0].get("name") == "Spot tile 7"
    items = jobs[0].findall("PrintItem")
    assert len(items) == 1
    item = items[0]
    assert item.get("unit") == "mm"
    assert float(item.get("width")) == 152.4 and float(item.get("height")) == 50.8
    assert item.get("numberOfCopies") == "3"
    assert item.get("url") == URL


def test_printfactory_names_units_and_guid():
    _, data = ticket("printfactory", user="op")
    assert data.startswith(b'<?xml version="1.0" encoding="UTF-8"?>')
    root = ET.fromstring(data)
    assert root.tag == "Job"
    for tag, text in (("Name", "Spot tile 7"), ("User", "op"), ("JobType", "Regular"),
                      ("Print", "true")):
        assert root.find(tag).text == text, tag
    guid = root.find("GUID").text
    assert str(uuid.UUID(guid)) == guid                       # a valid GUID, canonical form
    paths = root.findall("PDFJob/InputJobs/FilePath")
    assert len(paths) == 1 and paths[0].text == URL and paths[0].get("Copies") == "3"
    # 1/18 inch units, by hand: 152.4 mm = 6 in = 108 units; 50.8 mm = 2 in = 36 units
    media = root.find("MediaSize")
    assert float(media.get("Width")) == 108.0 and float(media.get("Height")) == 36.0
    # 20 mm = 0.787401... in = 14.17323 units (5 decimals, PrintFactory's rounding)
    _, small = ticket("printfactory", width_mm=20, height_mm=20)
    assert ET.fromstring(small).find("MediaSize").get("Width") == "14.17323"


def test_printfactory_guid_is_deterministic_per_job_id():
    def guid(job_id):
        return ET.fromstring(ticket("printfactory", job_id=job_id,
                                    file_name="x.tif", file_url="x.tif")[1]).find("GUID").text
    assert guid("job-1") == guid("job-1") != guid("job-2")


def test_printfactory_is_case_sensitive():
    _, data = ticket("printfactory")
    lower = data.replace(b"<Job>", b"<job>").replace(b"</Job>", b"</job>")
    with pytest.raises(TicketError, match=r"tickets/j\.xml: .*<job>, not <Job>"):
        read_ticket("printfactory", lower, source="tickets/j.xml")
    no_user = data.replace(b"<User>multilayer</User>", b"")
    with pytest.raises(TicketError, match="<User> is missing"):
        read_ticket("printfactory", no_user, source="j.xml")


def test_special_characters_are_escaped():
    nasty = 'A & B <script> "q" \'s\''
    for kind in ("durst", "printfactory"):
        _, data = ticket(kind, name=nasty)
        assert b"<script>" not in data and b"&amp;" in data and b"&lt;script&gt;" in data
        assert read_ticket(kind, data, source="t.xml").name == nasty
    with pytest.raises(ValueError, match="control characters"):
        ticket("durst", name="bell\x07")


def test_json_ticket_holds_the_documented_facts():
    _, data = ticket("json")
    body = json.loads(data)
    assert body["job_id"] == "job-0007" and body["name"] == "Spot tile 7"
    assert body["files"] == [{"name": "job-0007.tif", "url": URL}]
    assert (body["width_mm"], body["height_mm"], body["copies"]) == (152.4, 50.8, 3)


def test_extra_goes_where_each_format_has_room():
    _, d = ticket("durst", extra={"comment": "glass 2 mm"})
    assert ET.fromstring(d).find("ProductionJob").get("comment") == "glass 2 mm"
    _, p = ticket("printfactory", extra={"QueueName": "UV flatbed"})
    assert ET.fromstring(p).find("QueueName").text == "UV flatbed"
    _, p = ticket("printfactory", extra={"MediaSize": ""})
    assert ET.fromstring(p).find("MediaSize") is None
    assert read_ticket("printfactory", p, source="job-0007.xml").width_mm is None
    with pytest.raises(ValueError, match="XML name"):
        ticket("durst", extra={"bad name": "x"})


def test_url_must_name_the_print_file():
    with pytest.raises(ValueError, match="must end in the print file's name"):
        ticket("durst", file_url="smb://rip/hot/other.tif")
    assert read_ticket("durst", ticket("durst", file_url="")[1]).files == ["job-0007.tif"]


@pytest.mark.parametrize("kind", ["durst", "printfactory", "json"])
def test_half_written_ticket_is_an_error_naming_the_source(kind):
    _, data = ticket(kind)
    with pytest.raises(TicketError, match=r"^in/job-0007\.t: malformed"):
        read_ticket(kind, data[: len(data) // 2], source="in/job-0007.t")


def test_durst_reader_units_and_missing_parts():
    data = (b'<HotfolderJob><ProductionJob name="n" externalId="E1">'
            b'<PrintItem unit="inch" width="6" height="2" numberOfCopies="2" '
            b'url="file:/srv/hot/a%20b.tif"/>'
            b'<PrintItem unit="mm" width="1" height="1" url="https://h/x/c.tif"/>'
            b'</ProductionJob></HotfolderJob>')
    info = read_ticket("durst", data)
    assert info.job_id == "E1" and info.files == ["a b.tif", "c.tif"]
    assert info.width_mm == pytest.approx(152.4) and info.height_mm == pytest.approx(50.8)
    assert info.copies == 2
    with pytest.raises(TicketError, match="externalId"):
        read_ticket("durst", data.replace(b' externalId="E1"', b""), source="s")
    with pytest.raises(TicketError, match="unit"):
        read_ticket("durst", data.replace(b'"inch"', b'"furlong"'), source="s")
    with pytest.raises(TicketError, match="not <HotfolderJob>"):
        read_ticket("durst", b"<Job/>", source="s")


def test_base_names_and_kinds():
    assert url_base_name("smb://h/share/dir/a%20b.tif") == "a b.tif"
    assert url_base_name("C:\\Jobs\\tile 1.tif") == "tile 1.tif"
    assert url_base_name("file:///srv/hot/x.tif") == "x.tif"
    assert url_base_name("x.tif") == "x.tif"
    assert ticket_kind_for("a.JSON") == "json" and ticket_kind_for("a.tif") is None
    assert ticket_kind_for("a.xml", ticket("durst")[1]) == "durst"
    assert ticket_kind_for("a.xml", ticket("printfactory")[1]) == "printfactory"
    assert ticket_kind_for("a.xml") is None
