"""The print journal: per-tile, per-pass states of one print job, saved crash-safely.

The tile is the checkpoint (DESIGN section 8): each goes ``pending -> sending -> sent -> done``
(or ``failed``, ``held``, ``skipped``). A tile a crash left in ``sending``/``sent`` waits for the
operator (:meth:`Journal.resolve`), unless the device itself can tell what became of it
(:meth:`Journal.settle`: a RIP's success or error folder). Each tile keeps the device's name for
its last send (``device_job``: a hot folder's job id and file names), journalled with the
``sending`` save, i.e. before anything reaches the device. ``journal.json`` is ``{"format",
"journal": body, "sha256": of the canonical body}``, saved CUPS-style (``.new``, fsync, old ->
``.bak``, rename); :meth:`Journal.load` falls back to ``.bak`` and never starts a job afresh on
its own. After such a fallback the journal is one save older than what happened, so the first
tile that is not finished may have been started by the lost save (:meth:`Journal.uncertain`):
it is decided by the operator like an interrupted tile.

Format versions: 2 adds ``device_job`` to every tile; version 1 journals are read (without it).
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

from fab.exchange.atomic import atomic_replace_with_backup

__all__ = ["TILE_STATES", "PASS_STATES", "JournalError", "PassRecord", "TileRecord", "Journal"]

TILE_STATES = ("pending", "sending", "sent", "done", "failed", "held", "skipped")
PASS_STATES = ("pending", "printing", "done", "failed")
FORMAT = "multilayer-print-journal"
VERSION = 2
READABLE_VERSIONS = (1, 2)

_ALLOWED: dict[str, tuple[str, ...]] = {
    "pending": ("sending", "skipped", "held"),
    "sending": ("sent", "failed", "held", "pending"),  # pending: retry before any byte was sent
    "sent": ("done", "failed", "held"),
    "failed": ("pending", "skipped"),
    "held": ("pending", "skipped"),
    "done": (),
    "skipped": (),
}
_INTERRUPTED = ("sending", "sent")
_DECISIONS = {"reprint": "pending", "skip": "skipped", "printed": "done"}
#: What the device's own evidence makes of a tile (:meth:`Journal.settle`).
VERDICTS = {"printed": "done", "rejected": "held", "withdrawn": "pending"}
_TILE_V1 = {"index", "state", "attempts", "passes", "message", "history"}
_KEYS = {"journal": {"job_id", "version", "seq", "n_tiles", "tiles"},
         "tile": _TILE_V1 | {"device_job"}, "tile-v1": _TILE_V1,
         "pass": {"ink", "state"}, "history": {"t", "from", "to", "note"}}


class JournalError(Exception):
    """A journal that cannot be used or a change it refuses; the message says where and why."""


@dataclass
class PassRecord:
    """One ribbon pass of a tile (``ink`` is the opcode-table name, e.g. ``"white"``)."""

    ink: str
    state: str = "pending"


@dataclass
class TileRecord:
    """One tile: its state, send attempts, passes, last error or operator note, history, and
    the device's name for its last send (``device_job``, a flat JSON object, or None)."""

    index: int
    state: str = "pending"
    attempts: int = 0
    passes: list[PassRecord] = field(default_factory=list)
    message: str = ""
    history: list[dict] = field(default_factory=list)
    device_job: dict | None = None


def _now() -> str:
    return datetime.now(timezone.utc).strftime("%Y-%m-%dT%H:%M:%S.%fZ")


def _canonical(body: Any) -> bytes:
    return json.dumps(body, sort_keys=True, separators=(",", ":"), ensure_ascii=False).encode()


def _need(ok: bool, source: str, what: str) -> None:
    if not ok:
        raise JournalError(f"{source}: {what}")


def _nat(v: Any) -> bool:
    return type(v) is int and v >= 0


def _obj(d: Any, kind: str, source: str, where: str) -> None:
    _need(isinstance(d, dict), source, f"{where}: expected an object, got {type(d).__name__}")
    missing, extra = _KEYS[kind] - set(d), set(d) - _KEYS[kind]
    _need(not missing, source, f"{where}: missing {', '.join(sorted(missing))}")
    _need(not extra, source, f"{where}: unknown key(s) {', '.join(sorted(extra))}")


def _device_job_ok(d: Any) -> bool:
    """None, or an object of string keys whose values are strings or lists of strings."""
    return d is None or (isinstance(d, dict) and all(
        isinstance(k, str) and (isinstance(v, str) or (
            isinstance(v, list) and all(isinstance(x, str) for x in v))) for k, v in d.items()))


def _tile_from(t: Any, pos: int, source: str, version: int = VERSION) -> TileRecord:
    _obj(t, "tile" if version >= 2 else "tile-v1", source, f"tile #{pos}")
    _need(type(t["index"]) is int and t["index"] == pos, source,
          f"tile #{pos}: index is {t['index']!r}, expected {pos} (tiles are numbered in order)")
    where = f"tile {pos}"
    _need(isinstance(t["state"], str) and t["state"] in TILE_STATES, source,
          f"{where}: unknown state {t['state']!r} (known: {', '.join(TILE_STATES)})")
    _need(_nat(t["attempts"]), source, f"{where}: attempts must be an integer >= 0")
    _need(isinstance(t["message"], str), source, f"{where}: message must be a string")
    _need(isinstance(t["passes"], list), source, f"{where}: passes must be a list")
    passes = []
    for k, p in enumerate(t["passes"]):
        _obj(p, "pass", source, f"{where} pass {k}")
        _need(isinstance(p["ink"], str) and p["ink"] != "", source,
              f"{where} pass {k}: ink must be a non-empty string")
        _need(isinstance(p["state"], str) and p["state"] in PASS_STATES, source,
              f"{where} pass {k}: unknown state {p['state']!r} (known: {', '.join(PASS_STATES)})")
        passes.append(PassRecord(p["ink"], p["state"]))
    _need(isinstance(t["history"], list), source, f"{where}: history must be a list")
    for k, h in enumerate(t["history"]):
        _obj(h, "history", source, f"{where} history {k}")
        _need(all(isinstance(v, str) for v in h.values()) and h["from"] in TILE_STATES
              and h["to"] in TILE_STATES, source, f"{where} history {k}: bad entry {h!r}")
    device_job = t.get("device_job")
    _need(_device_job_ok(device_job), source, f"{where}: device_job must be null or an object of "
                                              f"strings and string lists, got {device_job!r}")
    return TileRecord(pos, t["state"], t["attempts"], passes, t["message"],
                      [dict(h) for h in t["history"]],
                      None if device_job is None else _copy_job(device_job))


def _copy_job(d: dict) -> dict:
    return {k: list(v) if isinstance(v, list) else v for k, v in d.items()}


@dataclass
class Journal:
    """The states of every tile of one job. ``seq`` grows by one on every :meth:`save`;
    ``recovered_from_backup`` and ``recovery_note`` are set by :meth:`load`, never saved."""

    job_id: str
    tiles: list[TileRecord]
    version: int = VERSION
    seq: int = 0
    recovered_from_backup: bool = field(default=False, compare=False)
    recovery_note: str = field(default="", compare=False)

    @classmethod
    def new(cls, job_id: str, n_tiles: int, inks_per_tile: list[list[str]]) -> "Journal":
        """A journal with every tile and pass pending; ``inks_per_tile[k]`` lists tile k's
        passes in print order. Nothing is written: call :meth:`save`."""
        src = f"new journal for job {job_id!r}"
        _need(isinstance(job_id, str) and job_id != "", src, "job_id must be a non-empty string")
        _need(type(n_tiles) is int and n_tiles >= 1, src, f"n_tiles must be >= 1, got {n_tiles!r}")
        _need(len(inks_per_tile) == n_tiles, src,
              f"{len(inks_per_tile)} ink lists given for {n_tiles} tiles")
        for k, inks in enumerate(inks_per_tile):
            _need(all(isinstance(i, str) and i for i in inks), src,
                  f"tile {k}: inks must be non-empty strings, got {inks!r}")
        return cls(job_id, [TileRecord(k, passes=[PassRecord(i) for i in inks])
                            for k, inks in enumerate(inks_per_tile)])

    def _fail(self, what: str) -> JournalError:
        return JournalError(f"job {self.job_id}: {what}")

    def tile(self, index: int) -> TileRecord:
        """The record of tile ``index``; JournalError if there is no such tile."""
        if not (type(index) is int and 0 <= index < len(self.tiles)):
            raise self._fail(f"no tile {index!r} (tiles 0..{len(self.tiles) - 1})")
        return self.tiles[index]

    def _move(self, t: TileRecord, to: str, note: str) -> None:
        t.history.append({"t": _now(), "from": t.state, "to": to, "note": note})
        t.state = to
        if to == "sending":
            t.attempts += 1
        if to in ("failed", "held"):
            t.message = note
        if to == "pending":  # a tile is printed from scratch: every pass again
            for p in t.passes:
                p.state = "pending"

    def transition(self, index: int, to: str, note: str = "") -> None:
        """Move tile ``index`` to ``to``, with ``note`` in its history; JournalError (naming
        the tile, from and to) for a transition not allowed.

        ``sending`` counts an attempt; ``failed``/``held`` set ``message`` to ``note``;
        ``pending`` resets every pass. After a crash, use :meth:`resolve_interrupted`.
        """
        t = self.tile(index)
        if to not in TILE_STATES:
            raise self._fail(f"tile {index}: unknown state {to!r} "
                             f"(known: {', '.join(TILE_STATES)})")
        if to not in _ALLOWED[t.state]:
            allowed = ", ".join(_ALLOWED[t.state]) or f"nothing ({t.state!r} is final)"
            extra = (" (after a crash use resolve_interrupted)"
                     if t.state in _INTERRUPTED and to in _DECISIONS.values() else "")
            raise self._fail(f"tile {index}: cannot go from {t.state!r} to {to!r}; "
                             f"allowed: {allowed}{extra}")
        self._move(t, to, note)

    def set_pass(self, index: int, ink_index: int, state: str) -> None:
        """Set the state of pass ``ink_index`` of tile ``index`` (one of PASS_STATES)."""
        t = self.tile(index)
        if state not in PASS_STATES:
            raise self._fail(f"tile {index}: unknown pass state {state!r} "
                             f"(known: {', '.join(PASS_STATES)})")
        if not (type(ink_index) is int and 0 <= ink_index < len(t.passes)):
            raise self._fail(f"tile {index} has no pass {ink_index!r} ({len(t.passes)} passes)")
        t.passes[ink_index].state = state

    def interrupted(self) -> list[int]:
        """Tiles left in ``sending`` or ``sent``: a crash made them ambiguous."""
        return [t.index for t in self.tiles if t.state in _INTERRUPTED]

    def uncertain(self) -> list[int]:
        """After a fallback to the backup (``recovered_from_backup``): the first tile that is not
        finished, when it is ``pending``. The lost save may have started sending it, so it is
        decided like an interrupted tile (:meth:`resolve`). Empty otherwise."""
        if not self.recovered_from_backup:
            return []
        for t in self.tiles:
            if t.state not in ("done", "skipped"):
                return [t.index] if t.state == "pending" else []
        return []

    def record_device_job(self, index: int, device_job: dict | None) -> None:
        """Journal the device's name for this send of tile ``index`` (which must be ``sending``):
        e.g. ``{"job_id", "device", "files"}`` of a hot-folder drop. Save before sending."""
        t = self.tile(index)
        if t.state != "sending":
            raise self._fail(f"tile {index} is {t.state!r}: a device job is recorded when it "
                             f"goes to 'sending'")
        if not _device_job_ok(device_job):
            raise self._fail(f"tile {index}: a device job is a flat object of strings and "
                             f"string lists, not {device_job!r}")
        t.device_job = None if device_job is None else _copy_job(device_job)

    def settle(self, index: int, verdict: str, note: str) -> bool:
        """Apply the device's own evidence about tile ``index``'s last send.

        ``verdict``: ``"printed"`` -> done (passes done), ``"rejected"`` -> held (``note`` is
        the message), ``"withdrawn"`` (its files were taken back before the printer had them)
        -> pending. It applies to interrupted tiles (``sending``/``sent``), and ``printed`` also
        to a ``held`` tile (a verdict that came after the deadline). Returns whether the tile
        changed; a verdict that does not apply changes nothing.
        """
        t = self.tile(index)
        if verdict not in VERDICTS:
            raise self._fail(f"tile {index}: unknown device verdict {verdict!r} "
                             f"(known: {', '.join(VERDICTS)})")
        if not (t.state in _INTERRUPTED or (t.state == "held" and verdict == "printed")):
            return False
        self._move(t, VERDICTS[verdict], f"device: {note}")
        if verdict == "printed":
            for p in t.passes:
                p.state = "done"
        return True

    def resolve(self, index: int, decision: str, note: str = "") -> None:
        """Apply the operator's decision for a tile that needs one.

        ``decision``: ``"reprint"`` -> pending (passes reset), ``"skip"`` -> skipped,
        ``"printed"`` -> done (passes done). It applies to interrupted tiles (``sending``,
        ``sent``), to an :meth:`uncertain` tile, to ``held`` tiles (``printed``: the printer
        did finish it, e.g. the RIP's verdict came late) and to ``failed`` ones (not
        ``printed``: a failed tile did not print). ``note`` goes to the history and ``message``.
        """
        t = self.tile(index)
        if decision not in _DECISIONS:
            raise self._fail(f"tile {index}: unknown decision {decision!r} "
                             f"(known: {', '.join(_DECISIONS)})")
        open_ = t.state in _INTERRUPTED or t.state == "held" or index in self.uncertain()
        if not open_ and not (t.state == "failed" and decision != "printed"):
            raise self._fail(f"tile {index} is {t.state!r}: no decision applies to it")
        why = {"sending": "after interruption", "sent": "after interruption",
               "pending": "after recovery from the backup"}.get(t.state, f"on a {t.state} tile")
        self._move(t, _DECISIONS[decision],
                   f"operator {why}: {decision}" + (f": {note}" if note else ""))
        if decision == "printed":
            for p in t.passes:
                p.state = "done"
        if note:
            t.message = note

    def resolve_interrupted(self, index: int, decision: str, note: str = "") -> None:
        """:meth:`resolve` for a tile in ``sending``/``sent`` after a crash (JournalError for
        any other tile)."""
        t = self.tile(index)
        if t.state not in _INTERRUPTED:
            raise self._fail(f"tile {index} is {t.state!r}, not interrupted (sending/sent)")
        self.resolve(index, decision, note)

    def summary(self) -> dict:
        """``{"state", "n_tiles", "counts" (all states), "interrupted", "uncertain",
        "recovered_from_backup"}``.

        ``state``: ``"done"`` (all done/skipped), ``"needs-operator"`` (any held, failed,
        sending, sent or uncertain), ``"pending"`` (nothing started) or ``"in-progress"``."""
        counts = {s: 0 for s in TILE_STATES}
        for t in self.tiles:
            counts[t.state] += 1
        n, interrupted, uncertain = len(self.tiles), self.interrupted(), self.uncertain()
        if counts["done"] + counts["skipped"] == n:
            state = "done"
        elif counts["held"] or counts["failed"] or interrupted or uncertain:
            state = "needs-operator"
        else:
            state = "pending" if counts["pending"] == n else "in-progress"
        return {"state": state, "n_tiles": n, "counts": counts, "interrupted": interrupted,
                "uncertain": uncertain, "recovered_from_backup": self.recovered_from_backup}

    def to_dict(self) -> dict:
        """The journal body as plain JSON-able data (without the recovery attributes)."""
        return {"job_id": self.job_id, "version": self.version, "seq": self.seq,
                "n_tiles": len(self.tiles),
                "tiles": [{"index": t.index, "state": t.state, "attempts": t.attempts,
                           "message": t.message, "history": [dict(h) for h in t.history],
                           "passes": [{"ink": p.ink, "state": p.state} for p in t.passes],
                           "device_job": (None if t.device_job is None
                                          else _copy_job(t.device_job))}
                          for t in self.tiles]}

    @classmethod
    def from_dict(cls, data: Any, source: str) -> "Journal":
        """Build a journal from :meth:`to_dict` data (or a version 1 body); JournalError naming
        ``source`` and the fault for unknown keys or states, wrong types, index gaps or a wrong
        tile count. A version 1 journal is upgraded: it is saved as version 2."""
        _obj(data, "journal", source, "journal")
        version = data["version"]
        _need(type(version) is int and version in READABLE_VERSIONS, source,
              f"version {version!r} is not supported (this program reads "
              f"{', '.join(map(str, READABLE_VERSIONS))})")
        _need(isinstance(data["job_id"], str) and data["job_id"] != "", source,
              "job_id must be a non-empty string")
        _need(_nat(data["seq"]), source, "seq must be an integer >= 0")
        n, tiles = data["n_tiles"], data["tiles"]
        _need(type(n) is int and n >= 1, source, f"n_tiles must be an integer >= 1, got {n!r}")
        _need(isinstance(tiles, list), source, "tiles must be a list")
        _need(len(tiles) == n, source, f"n_tiles is {n} but {len(tiles)} tiles are listed")
        return cls(data["job_id"], [_tile_from(t, k, source, version)
                                    for k, t in enumerate(tiles)], VERSION, data["seq"])

    @classmethod
    def _read(cls, path: Path) -> "Journal":
        try:
            raw = path.read_bytes()
        except FileNotFoundError:
            raise JournalError(f"{path}: missing") from None
        except OSError as exc:
            raise JournalError(f"{path}: cannot read ({exc.strerror or exc})") from None
        _need(raw != b"", str(path), "empty file")
        try:
            doc = json.loads(raw.decode("utf-8"))
        except (ValueError, RecursionError) as exc:  # bad UTF-8 or JSON
            raise JournalError(f"{path}: not valid JSON, truncated or damaged ({exc})") from None
        _need(isinstance(doc, dict) and set(doc) == {"format", "journal", "sha256"}, str(path),
              "not a print journal (expected the keys format, journal, sha256)")
        _need(doc["format"] == FORMAT, str(path), f"format is {doc['format']!r}, not {FORMAT!r}")
        _need(doc["sha256"] == hashlib.sha256(_canonical(doc["journal"])).hexdigest(), str(path),
              "checksum mismatch: the file was changed or damaged after it was written")
        return cls.from_dict(doc["journal"], str(path))

    def save(self, path: str | Path) -> None:
        """Increment ``seq`` and write ``path`` (``.../journal.json``) crash-safely.

        See :func:`~fab.exchange.atomic.atomic_replace_with_backup`; an unusable live file is
        replaced without rotation, so it never overwrites a good backup. The change is durable
        once ``save`` returns: act on a transition (send bytes) only after that. JournalError
        if the live file belongs to another job or has a higher ``seq`` (another writer).
        """
        path = Path(path)
        backup = True
        if path.exists():
            try:
                current = self._read(path)
            except JournalError:
                backup = False
            else:
                _need(current.job_id == self.job_id, str(path),
                      f"belongs to job {current.job_id!r}, not {self.job_id!r}; not overwritten")
                _need(current.seq <= self.seq, str(path),
                      f"was saved by someone else (seq {current.seq}, this copy has {self.seq}); "
                      "reload it instead of overwriting")
        self.seq += 1
        body = self.to_dict()
        doc = {"format": FORMAT, "journal": body,
               "sha256": hashlib.sha256(_canonical(body)).hexdigest()}
        text = json.dumps(doc, sort_keys=True, indent=1, ensure_ascii=False) + "\n"
        atomic_replace_with_backup(path, text.encode("utf-8"), backup=backup)
        self.recovered_from_backup = False          # the live file now holds this journal

    @classmethod
    def load(cls, path: str | Path) -> "Journal":
        """Read ``path``, else ``<path>.bak`` (``recovered_from_backup``, ``recovery_note``).

        A stale ``.new`` is ignored, with one exception: when neither ``path`` nor the backup
        exists and ``.new`` is a complete first save (seq 1, every tile pending, no history),
        the very first save was interrupted before its rename and nothing was sent yet: that
        journal is used (``recovery_note`` says so). JournalError if nothing usable is left:
        never a fresh journal.
        """
        path = Path(path)
        bak, new = path.with_name(path.name + ".bak"), path.with_name(path.name + ".new")
        notes = []
        try:
            journal = cls._read(path)
        except JournalError as err:
            try:
                journal = cls._read(bak)
            except JournalError as bak_err:
                first = cls._first_save(path, bak, new)
                if first is not None:
                    return first
                gone = not path.exists() and not bak.exists()
                raise JournalError(
                    f"{path}: the print journal and its backup are both unusable ({err}; "
                    f"{bak_err})" + ("; a job folder has a journal from the moment it is "
                                     "created, so this one is damaged" if gone else "")
                    + f". The job is NOT restarted silently: inspect {path.parent}; "
                    "to start over, print the stack as a new job.") from None
            journal.recovered_from_backup = True
            if not path.exists() and new.exists():
                notes.append(f"{err} (a save was interrupted); loaded {bak.name}, the last "
                             f"complete save (seq {journal.seq})")
            else:
                notes.append(f"{err}; loaded the backup {bak.name} (seq {journal.seq}), which "
                             "lacks the last change if the live file was damaged after a save")
            for i in journal.uncertain():
                notes.append(f"the lost save may have started tile {i}: resume asks about it")
        if new.exists():
            notes.append(f"ignored {new.name}, left by a save that did not finish")
        journal.recovery_note = "; ".join(notes)
        return journal

    @classmethod
    def _first_save(cls, path: Path, bak: Path, new: Path) -> "Journal | None":
        """The interrupted very first save in ``new``, if that is all there is (see load)."""
        if path.exists() or bak.exists() or not new.exists():
            return None
        try:
            journal = cls._read(new)
        except JournalError:
            return None
        pristine = journal.seq == 1 and all(
            t.state == "pending" and not t.history and t.attempts == 0 for t in journal.tiles)
        if not pristine:
            return None
        journal.recovery_note = (f"{path.name} was never written: the first save stopped after "
                                 f"writing {new.name}, which is complete; nothing was sent yet, "
                                 "so the job starts from it")
        return journal
