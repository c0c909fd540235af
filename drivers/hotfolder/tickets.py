"""Job tickets for RIP hot folders: Durst XML, PrintFactory XML, a small JSON ticket, or none.

Facts (``shared/specs/hotfolder.md``, with the vendors' pages it cites):

* **Durst Workflow** (en.help.durst-group.com/a/1063412): ``<HotfolderJob>`` holding
  ``<ProductionJob name=.. externalId=..>`` (``externalId`` correlates results with our job)
  holding ``<PrintItem unit width height numberOfCopies url>``; ``unit`` is ``mm`` or ``inch``,
  ``url`` is ``smb:``, ``https:`` or ``file:``. We also give the PrintItem a ``name`` (the file
  name), as Durst's examples do.
* **PrintFactory** (help.printfactory.cloud/knowledge-base/job-xml/): a case-sensitive ``<Job>``
  with ``GUID``, ``Name``, ``User``, ``JobType``, ``Print`` and ``PDFJob/InputJobs/FilePath
  Copies=..``; every other element is optional and overrides the queue; dimensions are floats in
  units of 1/18 inch (1 in = 18 units; PrintFactory rounds to 5 decimals). The minimal ticket
  carries no size: PrintFactory takes the image size from the file. We add ``<MediaSize
  Width=.. Height=..>`` in 1/18-inch units (``MediaSize`` is a child of ``Job`` in PrintFactory's
  schema 2.0; on a flatbed the tile is the media) so that the RIP and our simulator know the
  intended size. Its attribute form is not in the sources we have: check it against the RIP, and
  leave it out with ``extra={"MediaSize": ""}`` if the RIP refuses it. ``JobType`` is
  ``Regular`` and ``Print`` ``true`` as in PrintFactory's example. The ``GUID`` is
  ``uuid5(NAMESPACE_URL, "multilayer:hotfolder-job:<job_id>")``: deterministic, so a resumed job
  keeps its GUID, and unique as long as job ids are (:func:`drivers.hotfolder.drop.drop_job`
  refuses to reuse one).
* **JSON** (ours, for RIPs with JSON ticket hot folders and for the simulator)::

      {"format": "multilayer-hotfolder-ticket", "version": 1, "job_id": "job-0001",
       "name": "...", "user": "multilayer",
       "files": [{"name": "job-0001.tif", "url": "file:///..."}],
       "width_mm": 20.0, "height_mm": 20.0, "copies": 1, "extra": {}}

The ticket is named ``<job_id>.xml`` (Durst, PrintFactory) or ``<job_id>.json``. XML is built
with :mod:`xml.etree.ElementTree` (text and attributes are escaped), UTF-8 with an XML
declaration. :func:`read_ticket` is an independent parser for the simulated RIP: it reads what a
RIP reads and raises :class:`TicketError` naming the ticket and what is missing or malformed.

``extra`` (string -> string) goes where each format has room for it: Durst -> additional
attributes of ``<ProductionJob>`` (``comment``, ``productionDate``...); PrintFactory ->
additional child elements of ``<Job>`` (``<QueueName>..</QueueName>``; an empty value for
``MediaSize`` removes that element); JSON -> the ``extra`` object.

Public objects: :data:`TICKETS`, :data:`TICKET_SUFFIX`, :data:`UNITS_PER_INCH`,
:class:`TicketInfo`, :class:`TicketError`, :func:`make_ticket`, :func:`read_ticket`,
:func:`ticket_kind_for`, :func:`job_guid`, :func:`check_job_id`, :func:`mm_to_pf_units`,
:func:`pf_units_to_mm`, :func:`url_base_name`, :data:`JSON_FORMAT`.
"""

from __future__ import annotations

import json
import math
import re
import uuid
import xml.etree.ElementTree as ET
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import PurePosixPath
from urllib.parse import unquote, urlsplit

__all__ = ["TICKETS", "TICKET_SUFFIX", "UNITS_PER_INCH", "TicketInfo", "TicketError",
           "make_ticket", "read_ticket", "ticket_kind_for", "job_guid", "check_job_id",
           "mm_to_pf_units", "pf_units_to_mm", "url_base_name", "JSON_FORMAT"]

TICKETS = ("durst", "printfactory", "json", "none")
#: Ticket file suffix per kind.
TICKET_SUFFIX = {"durst": ".xml", "printfactory": ".xml", "json": ".json"}
#: PrintFactory's measurement unit: 1/18 inch.
UNITS_PER_INCH = 18.0
MM_PER_INCH = 25.4
JSON_FORMAT = "multilayer-hotfolder-ticket"
_GUID_PREFIX = "multilayer:hotfolder-job:"
_JOB_ID = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]{0,127}")
_XML_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9._-]*")
_BAD_XML_CHARS = re.compile(r"[\x00-\x08\x0b\x0c\x0e-\x1f\ufffe\uffff]")
#: Durst ``unit`` values -> mm per unit.
_DURST_UNITS = {"mm": 1.0, "cm": 10.0, "inch": MM_PER_INCH, "in": MM_PER_INCH}


class TicketError(ValueError):
    """A ticket that cannot be read: ``.source`` names it, the message says what is wrong."""

    def __init__(self, source: str, message: str):
        self.source = source
        super().__init__(f"{source or 'ticket'}: {message}")


@dataclass
class TicketInfo:
    """What a RIP reads from a ticket.

    Attributes
    ----------
    job_id : str
        Durst ``externalId``, JSON ``job_id``; PrintFactory has none: the ticket's file stem
        (``source``), else its GUID.
    name : str
        The job name.
    files : list of str
        Base names of the print files the ticket names (decoded from their urls/paths).
    width_mm, height_mm : float or None
        The print size, mm (None when the ticket gives none).
    copies : int
        Copies of the first print file.
    kind : str
        The ticket kind (:data:`TICKETS`).
    urls : list of str
        The urls/paths as written.
    user, guid : str
        PrintFactory ``User`` / ``GUID`` (and JSON ``user``); empty where absent.
    """

    job_id: str
    name: str
    files: list[str]
    width_mm: float | None
    height_mm: float | None
    copies: int = 1
    kind: str = ""
    urls: list[str] = field(default_factory=list)
    user: str = ""
    guid: str = ""


# ---------------------------------------------------------------------------- helpers
def check_job_id(job_id: str) -> str:
    """``job_id`` if it is safe as a file name on any RIP share (else ValueError).

    1 to 128 characters of ``A-Z a-z 0-9 . _ -``, not starting with ``.``, ``_`` or ``-``
    (Caldera warns against ``$`` and other special characters in hot-folder names).
    """
    if not isinstance(job_id, str) or not _JOB_ID.fullmatch(job_id):
        raise ValueError(f"bad job id {job_id!r}: use 1-128 letters, digits, '.', '_' or '-', "
                         f"starting with a letter or digit")
    return job_id


def job_guid(job_id: str) -> str:
    """The PrintFactory GUID of ``job_id``:
    ``uuid5(NAMESPACE_URL, "multilayer:hotfolder-job:<job_id>")``."""
    return str(uuid.uuid5(uuid.NAMESPACE_URL, _GUID_PREFIX + job_id))


def mm_to_pf_units(mm: float) -> float:
    """Millimetres -> PrintFactory units (1/18 inch), rounded to 5 decimals as PrintFactory does."""
    return round(float(mm) / MM_PER_INCH * UNITS_PER_INCH, 5)


def pf_units_to_mm(units: float) -> float:
    """PrintFactory units (1/18 inch) -> millimetres, rounded to 0.1 um (the units carry 5
    decimals, i.e. 1.4e-5 mm)."""
    return round(float(units) / UNITS_PER_INCH * MM_PER_INCH, 4)


def url_base_name(url: str) -> str:
    """The file name at the end of a url or path: ``smb://h/s/a%20b.tif`` -> ``a b.tif``;
    ``C:\\jobs\\x.tif`` -> ``x.tif``."""
    text = url.strip()
    if re.match(r"[A-Za-z][A-Za-z0-9+.-]+:", text) and not re.match(r"[A-Za-z]:[\\/]", text):
        text = unquote(urlsplit(text).path)
    text = text.replace("\\", "/")
    return PurePosixPath(text).name if text else ""


def ticket_kind_for(name: str, data: bytes | None = None) -> str | None:
    """The ticket kind of a file: ``.json`` -> ``"json"``; ``.xml`` -> ``"durst"`` or
    ``"printfactory"`` by its root element (``data`` needed; None without it or for other XML);
    anything else -> None."""
    lower = str(name).lower()
    if lower.endswith(".json"):
        return "json"
    if not lower.endswith(".xml") or data is None:
        return None
    try:
        root = ET.fromstring(data)
    except ET.ParseError:
        return None
    tag = root.tag.rpartition("}")[2]
    return {"HotfolderJob": "durst", "Job": "printfactory"}.get(tag)


def _num(value: float, decimals: int) -> str:
    text = f"{value:.{decimals}f}".rstrip("0")
    return text + "0" if text.endswith(".") else text


def _clean_text(what: str, value: str) -> str:
    value = str(value)
    if _BAD_XML_CHARS.search(value):
        raise ValueError(f"{what} {value!r} holds control characters that XML cannot carry")
    return value


def _xml_bytes(root: ET.Element) -> bytes:
    ET.indent(root, space="  ")
    return (b'<?xml version="1.0" encoding="UTF-8"?>\n'
            + ET.tostring(root, encoding="unicode").encode("utf-8") + b"\n")


# ---------------------------------------------------------------------------- writing
def make_ticket(kind: str, *, job_id: str, name: str, file_name: str, file_url: str,
                width_mm: float, height_mm: float, copies: int = 1, user: str = "multilayer",
                extra: Mapping[str, str] | None = None) -> tuple[str, bytes] | None:
    """The ticket of a one-file job, or None for ``kind="none"``.

    Parameters
    ----------
    kind : str
        One of :data:`TICKETS`.
    job_id : str
        Our job id (:func:`check_job_id`); names the ticket ``<job_id>.xml|.json``.
    name : str
        Job name shown by the RIP (any text; escaped).
    file_name : str
        The print file's name in the hot folder.
    file_url : str
        Where the RIP reads it (``smb://``, ``file://``, a path as the RIP sees it...); its last
        component must be ``file_name``. Empty: ``file_name`` itself (relative to the folder).
    width_mm, height_mm : float
        Print size, mm.
    copies : int
        Number of copies (>= 1).
    user : str
        PrintFactory ``User`` (and JSON ``user``).
    extra : mapping, optional
        Format-specific additions (module docstring).

    Returns
    -------
    (str, bytes) or None
        Ticket file name and bytes.
    """
    if kind not in TICKETS:
        raise ValueError(f"unknown ticket kind {kind!r}: use one of {', '.join(TICKETS)}")
    if kind == "none":
        return None
    check_job_id(job_id)
    file_url = str(file_url or file_name)
    if not file_name or url_base_name(file_url) != file_name:
        raise ValueError(f"the ticket's url {file_url!r} must end in the print file's name "
                         f"{file_name!r} (the RIP waits for the files a ticket names)")
    width_mm, height_mm = float(width_mm), float(height_mm)
    for what, v in (("width_mm", width_mm), ("height_mm", height_mm)):
        if not (math.isfinite(v) and v > 0):
            raise ValueError(f"{what} must be a positive size in mm, not {v!r}")
    if isinstance(copies, bool) or int(copies) != copies or copies < 1:
        raise ValueError(f"copies must be a whole number >= 1, not {copies!r}")
    copies = int(copies)
    extra = {str(k): str(v) for k, v in (extra or {}).items()}
    name = _clean_text("job name", name)
    user = _clean_text("user", user)
    _clean_text("file url", file_url)
    if kind == "json":
        body = {"format": JSON_FORMAT, "version": 1, "job_id": job_id, "name": name,
                "user": user, "files": [{"name": file_name, "url": file_url}],
                "width_mm": width_mm, "height_mm": height_mm, "copies": copies, "extra": extra}
        return f"{job_id}.json", (json.dumps(body, indent=2, ensure_ascii=False) + "\n").encode()
    for key, value in extra.items():
        if not _XML_NAME.fullmatch(key) or key.lower().startswith("xml"):
            raise ValueError(f"extra key {key!r} is not a usable XML name")
        _clean_text(f"extra {key}", value)
    if kind == "durst":
        root = ET.Element("HotfolderJob")
        attrs = {"name": name, "externalId": job_id}
        for key, value in extra.items():
            if key in attrs:
                raise ValueError(f"extra key {key!r} would replace the ticket's own {key}")
            attrs[key] = value
        job = ET.SubElement(root, "ProductionJob", attrs)
        ET.SubElement(job, "PrintItem", {"name": file_name, "unit": "mm",
                                         "width": _num(width_mm, 4), "height": _num(height_mm, 4),
                                         "numberOfCopies": str(copies), "url": file_url})
        return f"{job_id}.xml", _xml_bytes(root)
    # printfactory
    root = ET.Element("Job")
    for tag, text in (("GUID", job_guid(job_id)), ("Name", name), ("User", user),
                      ("JobType", "Regular"), ("Print", "true")):
        if tag in extra:
            raise ValueError(f"extra key {tag!r} would replace a required element")
        ET.SubElement(root, tag).text = text
    if extra.pop("MediaSize", None) != "":
        ET.SubElement(root, "MediaSize", {"Width": _num(mm_to_pf_units(width_mm), 5),
                                          "Height": _num(mm_to_pf_units(height_mm), 5)})
    inputs = ET.SubElement(ET.SubElement(root, "PDFJob"), "InputJobs")
    ET.SubElement(inputs, "FilePath", {"Copies": str(copies)}).text = file_url
    for key, value in extra.items():
        if key in ("PDFJob",):
            raise ValueError(f"extra key {key!r} would replace the ticket's input files")
        ET.SubElement(root, key).text = value
    return f"{job_id}.xml", _xml_bytes(root)


# ---------------------------------------------------------------------------- reading
def _float(source: str, what: str, text: str | None, *, required: bool = True) -> float | None:
    if text is None or str(text).strip() == "":
        if required:
            raise TicketError(source, f"{what} is missing")
        return None
    try:
        value = float(text)
    except (TypeError, ValueError):
        raise TicketError(source, f"{what} {text!r} is not a number") from None
    if not (math.isfinite(value) and value > 0):
        raise TicketError(source, f"{what} {text!r} is not a positive size")
    return value


def _copies(source: str, what: str, value) -> int:
    if value is None or value == "":
        return 1
    try:
        n = int(str(value).strip())
    except ValueError:
        raise TicketError(source, f"{what} {value!r} is not a whole number") from None
    if n < 1:
        raise TicketError(source, f"{what} {value!r} must be at least 1")
    return n


def _parse_xml(source: str, data: bytes) -> ET.Element:
    try:
        return ET.fromstring(data)
    except ET.ParseError as exc:
        raise TicketError(source, f"malformed XML ({exc}); a half-written ticket reads like "
                                  f"this") from None


def _local(tag: str) -> str:
    return tag.rpartition("}")[2]


def _child(elem: ET.Element, tag: str) -> ET.Element | None:
    for c in elem:
        if _local(c.tag) == tag:
            return c
    return None


def _read_durst(data: bytes, source: str) -> TicketInfo:
    root = _parse_xml(source, data)
    if _local(root.tag) != "HotfolderJob":
        raise TicketError(source, f"the root element is <{_local(root.tag)}>, not <HotfolderJob>")
    job = _child(root, "ProductionJob")
    if job is None:
        raise TicketError(source, "<ProductionJob> is missing")
    job_id = job.get("externalId")
    if not job_id:
        raise TicketError(source, "<ProductionJob externalId=..> is missing")
    items = [c for c in job if _local(c.tag) == "PrintItem"]
    if not items:
        raise TicketError(source, "no <PrintItem> in <ProductionJob>")
    urls, width, height, copies = [], None, None, 1
    for k, item in enumerate(items):
        url = item.get("url")
        if not url:
            raise TicketError(source, f"<PrintItem> {k + 1} has no url")
        urls.append(url)
        if k == 0:
            unit = (item.get("unit") or "").strip().lower()
            if unit not in _DURST_UNITS:
                raise TicketError(source, f"<PrintItem unit={item.get('unit')!r}> is not one of "
                                          f"{', '.join(_DURST_UNITS)}")
            scale = _DURST_UNITS[unit]
            width = round(_float(source, "<PrintItem width>", item.get("width")) * scale, 4)
            height = round(_float(source, "<PrintItem height>", item.get("height")) * scale, 4)
            copies = _copies(source, "<PrintItem numberOfCopies>", item.get("numberOfCopies"))
    return TicketInfo(job_id, job.get("name") or "", [url_base_name(u) for u in urls], width,
                      height, copies, "durst", urls)


def _read_printfactory(data: bytes, source: str) -> TicketInfo:
    root = _parse_xml(source, data)
    if _local(root.tag) != "Job":
        raise TicketError(source, f"the root element is <{_local(root.tag)}>, not <Job> "
                                  f"(PrintFactory tickets are case-sensitive)")
    texts = {}
    for tag in ("GUID", "Name", "User", "JobType", "Print"):
        elem = _child(root, tag)
        if elem is None or not (elem.text or "").strip():
            raise TicketError(source, f"<{tag}> is missing (PrintFactory requires GUID, Name, "
                                      f"User, JobType, Print and PDFJob/InputJobs/FilePath; "
                                      f"names are case-sensitive)")
        texts[tag] = elem.text.strip()
    try:
        uuid.UUID(texts["GUID"])
    except ValueError:
        raise TicketError(source, f"<GUID> {texts['GUID']!r} is not a valid GUID") from None
    pdf = _child(root, "PDFJob")
    inputs = _child(pdf, "InputJobs") if pdf is not None else None
    paths = [c for c in inputs if _local(c.tag) == "FilePath"] if inputs is not None else []
    if not paths:
        raise TicketError(source, "<PDFJob><InputJobs><FilePath> is missing")
    urls = []
    for k, p in enumerate(paths):
        if not (p.text or "").strip():
            raise TicketError(source, f"<FilePath> {k + 1} is empty")
        urls.append(p.text.strip())
    copies = _copies(source, "<FilePath Copies>", paths[0].get("Copies"))
    width = height = None
    media = _child(root, "MediaSize")
    if media is not None:
        width = pf_units_to_mm(_float(source, "<MediaSize Width>", media.get("Width")))
        height = pf_units_to_mm(_float(source, "<MediaSize Height>", media.get("Height")))
    stem = PurePosixPath(source.replace("\\", "/")).name if source else ""
    job_id = stem[:-4] if stem.lower().endswith(".xml") else texts["GUID"]
    return TicketInfo(job_id, texts["Name"], [url_base_name(u) for u in urls], width, height,
                      copies, "printfactory", urls, texts["User"], texts["GUID"])


def _read_json(data: bytes, source: str) -> TicketInfo:
    try:
        body = json.loads(data.decode("utf-8"))
    except (UnicodeDecodeError, ValueError) as exc:
        raise TicketError(source, f"malformed JSON ({exc}); a half-written ticket reads like "
                                  f"this") from None
    if not isinstance(body, dict):
        raise TicketError(source, "the ticket is not a JSON object")
    job_id = body.get("job_id")
    if not isinstance(job_id, str) or not job_id:
        raise TicketError(source, "job_id is missing")
    files = body.get("files")
    if not isinstance(files, list) or not files:
        raise TicketError(source, "files is missing or empty")
    urls = []
    for k, f in enumerate(files):
        if isinstance(f, str):
            urls.append(f)
        elif isinstance(f, dict) and isinstance(f.get("url") or f.get("name"), str):
            urls.append(f.get("url") or f["name"])
        else:
            raise TicketError(source, f"files[{k}] is neither a name nor {{name, url}}")
    width = _float(source, "width_mm", body.get("width_mm"), required=False)
    height = _float(source, "height_mm", body.get("height_mm"), required=False)
    user = body.get("user") if isinstance(body.get("user"), str) else ""
    return TicketInfo(job_id, str(body.get("name") or ""), [url_base_name(u) for u in urls],
                      width, height, _copies(source, "copies", body.get("copies")), "json", urls,
                      user)


def read_ticket(kind: str, data: bytes, *, source: str = "") -> TicketInfo:
    """Parse a ticket as a RIP would (independent of :func:`make_ticket`).

    Parameters
    ----------
    kind : str
        ``"durst"``, ``"printfactory"`` or ``"json"``.
    data : bytes
        The ticket file's bytes.
    source : str
        Its name or path, for messages (and the PrintFactory job id: the file stem).

    Raises
    ------
    TicketError
        Malformed, wrong root element, or a required part missing.
    """
    readers = {"durst": _read_durst, "printfactory": _read_printfactory, "json": _read_json}
    if kind not in readers:
        raise ValueError(f"cannot read tickets of kind {kind!r}: use one of {', '.join(readers)}")
    info = readers[kind](bytes(data), str(source))
    if not all(info.files):
        raise TicketError(str(source), f"a url names no file: {info.urls}")
    return info
