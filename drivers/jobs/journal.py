"""The print journal: per-tile, per-pass states of one print job, saved crash-safely.

The tile is the checkpoint (DESIGN section 8): each goes ``pending -> sending -> sent -> done``
(or ``failed``, ``held``, ``skipped``). A tile a crash left in ``sending``/``sent`` waits for the
operator (:meth:`Journal.resolve_interrupted`). ``journal.json`` is ``{"format", "journal": body,
"sha256": of the canonical body}``, saved CUPS-style (``.new``, fsync, old -> ``.bak``, rename);
:meth:`Journal.load` falls back to ``.bak`` and never starts a job afresh on its own.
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
VERSION = 1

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
_KEYS = {"journal": {"job_id", "version", "seq", "n_tiles", "tiles"},
         "tile": {"index", "state", "attempts", "passes", "message", "history"},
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
    """One tile: its state, send attempts, passes, last error or operator note, and history."""

    index: int
    state: str = "pending"
    attempts: int = 0
    passes: list[PassRecord] = field(default_factory=list)
    message: str = ""
    history: list[dict] = field(default_factory=list)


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


def _tile_from(t: Any, pos: int, source: str) -> TileRecord:
    _obj(t, "tile", source, f"tile #{pos}")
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
    return TileRecord(pos, t["state"], t["attempts"], passes, t["message"],
                      [dict(h) for h in t["history"]])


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

    def resolve_interrupted(self, index: int, decision: str, note: str = "") -> None:
        """Apply the operator's decision for a tile in ``sending``/``sent`` after a crash.

        ``decision``: ``"reprint"`` -> pending (passes reset), ``"skip"`` -> skipped,
        ``"printed"`` -> done (passes done). ``note`` goes to the history and ``message``.
        """
        t = self.tile(index)
        if t.state not in _INTERRUPTED:
            raise self._fail(f"tile {index} is {t.state!r}, not interrupted (sending/sent)")
        if decision not in _DECISIONS:
            raise self._fail(f"tile {index}: unknown decision {decision!r} "
                             f"(known: {', '.join(_DECISIONS)})")
        self._move(t, _DECISIONS[decision],
                   f"operator after interruption: {decision}" + (f": {note}" if note else ""))
        if decision == "printed":
            for p in t.passes:
                p.state = "done"
        if note:
            t.message = note

    def summary(self) -> dict:
        """``{"state", "n_tiles", "counts" (all states), "interrupted", "recovered_from_backup"}``.

        ``state``: ``"done"`` (all done/skipped), ``"needs-operator"`` (any held, failed,
        sending or sent), ``"pending"`` (nothing started) or ``"in-progress"``."""
        counts = {s: 0 for s in TILE_STATES}
        for t in self.tiles:
            counts[t.state] += 1
        n, interrupted = len(self.tiles), self.interrupted()
        if counts["done"] + counts["skipped"] == n:
            state = "done"
        elif counts["held"] or counts["failed"] or interrupted:
            state = "needs-operator"
        else:
            state = "pending" if counts["pending"] == n else "in-progress"
        return {"state": state, "n_tiles": n, "counts": counts, "interrupted": interrupted,
                "recovered_from_backup": self.recovered_from_backup}

    def to_dict(self) -> dict:
        """The journal body as plain JSON-able data (without the recovery attributes)."""
        return {"job_id": self.job_id, "version": self.version, "seq": self.seq,
                "n_tiles": len(self.tiles),
                "tiles": [{"index": t.index, "state": t.state, "attempts": t.attempts,
                           "message": t.message, "history": [dict(h) for h in t.history],
                           "passes": [{"ink": p.ink, "state": p.state} for p in t.passes]}
                          for t in self.tiles]}

    @classmethod
    def from_dict(cls, data: Any, source: str) -> "Journal":
        """Build a journal from :meth:`to_dict` data; JournalError naming ``source`` and the
        fault for unknown keys or states, wrong types, index gaps or a wrong tile count."""
        _obj(data, "journal", source, "journal")
        _need(type(data["version"]) is int and data["version"] == VERSION, source,
              f"version {data['version']!r} is not supported (this program reads {VERSION})")
        _need(isinstance(data["job_id"], str) and data["job_id"] != "", source,
              "job_id must be a non-empty string")
        _need(_nat(data["seq"]), source, "seq must be an integer >= 0")
        n, tiles = data["n_tiles"], data["tiles"]
        _need(type(n) is int and n >= 1, source, f"n_tiles must be an integer >= 1, got {n!r}")
        _need(isinstance(tiles, list), source, "tiles must be a list")
        _need(len(tiles) == n, source, f"n_tiles is {n} but {len(tiles)} tiles are listed")
        return cls(data["job_id"], [_tile_from(t, k, source) for k, t in enumerate(tiles)],
                   data["version"], data["seq"])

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

    @classmethod
    def load(cls, path: str | Path) -> "Journal":
        """Read ``path``, else ``<path>.bak`` (``recovered_from_backup``, ``recovery_note``).

        A stale ``.new`` is ignored. JournalError if both are unusable: never a fresh journal.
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
                raise JournalError(
                    f"{path}: the print journal and its backup are both unusable ({err}; "
                    f"{bak_err}). The job is NOT restarted silently: inspect {path.parent}; "
                    "to start over, print the stack as a new job.") from None
            journal.recovered_from_backup = True
            if not path.exists() and new.exists():
                notes.append(f"{err} (a save was interrupted); loaded {bak.name}, the last "
                             f"complete save (seq {journal.seq})")
            else:
                notes.append(f"{err}; loaded the backup {bak.name} (seq {journal.seq}), which "
                             "lacks the last change if the live file was damaged after a save")
        if new.exists():
            notes.append(f"ignored {new.name}, left by a save that did not finish")
        journal.recovery_note = "; ".join(notes)
        return journal
