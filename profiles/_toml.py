"""Helpers shared by the tile and printer loaders: reading, inheritance, checking, lookup.

A *spec* maps table -> key -> (description, check); ``""`` is the top level. Every key listed is
required unless named (dotted) in ``optional``. Errors are :class:`ProfileError` messages that
start with the file at fault, then name the key.
"""

from __future__ import annotations

import difflib
import hashlib
import importlib.resources
import math
import os
import re
import tomllib
from pathlib import Path
from typing import Any, Callable

SCHEMA_VERSION = 1
ID_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]*$")

Check = tuple[str, Callable[[Any], bool]]
Spec = dict[str, dict[str, Check]]
Sources = list[tuple[str, str]]


class ProfileError(ValueError):
    """A profile is missing or invalid; the message starts with the file path, then the key."""


def is_num(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


STR: Check = ("a non-empty string", lambda v: isinstance(v, str) and v.strip() != "")
POS: Check = ("a number > 0", lambda v: is_num(v) and v > 0)
NONNEG: Check = ("a number >= 0", lambda v: is_num(v) and v >= 0)
BOOL: Check = ("true or false", lambda v: isinstance(v, bool))
HEADER: dict[str, Check] = {
    "schema": (f"the integer {SCHEMA_VERSION} (no other version exists yet)",
               lambda v: type(v) is int and v == SCHEMA_VERSION),
    "id": ("a string of letters, digits, '.', '_' or '-'",
           lambda v: isinstance(v, str) and bool(ID_RE.match(v))),
    "name": STR,
}


class Choice(tuple):
    """A :data:`Check` accepting one string of ``choices``; :func:`validate` adds a
    did-you-mean hint to its error."""

    choices: tuple[str, ...]

    def __new__(cls, choices: tuple[str, ...]) -> "Choice":
        desc = "one of " + ", ".join(repr(c) for c in choices)
        self = super().__new__(cls, (desc, lambda v: isinstance(v, str) and v in choices))
        self.choices = tuple(choices)
        return self


def hint(key: str, choices: set[str] | list[str]) -> str:
    close = difflib.get_close_matches(key, sorted(choices), n=1)
    return f" (did you mean {close[0]!r}?)" if close else ""


def check_keys(data: dict[str, Any], path: Path, spec: Spec) -> None:
    """Reject unknown keys and non-table sections in one raw (unmerged) file."""
    top = set(spec[""]) | {"inherits"} | (set(spec) - {""})
    for key, value in data.items():
        if key not in top:
            raise ProfileError(f"{path}: unknown key {key!r}{hint(key, top)}")
        if key in spec and key != "":
            if not isinstance(value, dict):
                raise ProfileError(f"{path}: {key!r} must be a table, got {value!r}")
            for sub in value:
                if sub not in spec[key]:
                    raise ProfileError(f"{path}: unknown key '{key}.{sub}'"
                                       f"{hint(sub, set(spec[key]))}")
    if "inherits" in data and not (isinstance(data["inherits"], str) and data["inherits"]):
        raise ProfileError(f"{path}: 'inherits' must be a profile id, got {data['inherits']!r}")


def read(path: Path) -> tuple[dict[str, Any], str]:
    """Parse one TOML file; return its data and the sha256 of its bytes."""
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise ProfileError(f"{path}: cannot read ({exc.strerror or exc})") from None
    try:
        data = tomllib.loads(raw.decode("utf-8"))
    except UnicodeDecodeError as exc:
        raise ProfileError(f"{path}: not valid TOML (not UTF-8: {exc.reason})") from None
    except tomllib.TOMLDecodeError as exc:
        msg = str(exc)
        m = re.search(r"\s*\(at line (\d+), column (\d+)\)$", msg)
        where = f"line {m[1]}: {msg[:m.start()]}, column {m[2]}" if m else msg
        raise ProfileError(f"{path}: not valid TOML ({where})") from None
    return data, hashlib.sha256(raw).hexdigest()


def find_parent(parent_id: str, child: Path, search_path: list[Path]) -> Path:
    """Find the file an ``inherits`` id names: the child's folder first, then the search path.

    A file inheriting its own id (a user override building on the shipped file) is resolved
    only in the folders after its own on the search path.
    """
    search = [d.resolve() for d in search_path]
    if parent_id == child.stem:
        here = child.parent.resolve()
        dirs = search[search.index(here) + 1:] if here in search else search
    else:
        dirs = [child.parent.resolve()] + search
    for d in dirs:
        candidate = d / f"{parent_id}.toml"
        if candidate.is_file() and candidate.resolve() != child:
            return candidate.resolve()
    raise ProfileError(f"{child}: 'inherits' names unknown profile {parent_id!r} "
                       f"(searched {', '.join(map(str, dirs))})")


def resolve(path: Path, spec: Spec, search_path: list[Path], chain: tuple[Path, ...] = ()
            ) -> tuple[dict[str, Any], dict[str, Path], Sources]:
    """Read ``path`` and everything it inherits, merged table by table, key by key.

    Returns the merged data, the file each dotted key came from, and (path, sha256) per file,
    the file itself first.
    """
    if path in chain:
        cycle = " -> ".join(p.name for p in (*chain, path))
        raise ProfileError(f"{chain[0]}: 'inherits' forms a cycle ({cycle})")
    data, digest = read(path)
    check_keys(data, path, spec)
    merged: dict[str, Any] = {}
    origin: dict[str, Path] = {}
    sources = [(str(path), digest)]
    if "inherits" in data:
        parent, parent_origin, parent_sources = resolve(
            find_parent(data["inherits"], path, search_path), spec, search_path, (*chain, path))
        merged = {k: v for k, v in parent.items() if k not in ("id", "inherits")}
        origin = {k: v for k, v in parent_origin.items() if k != "id"}
        sources += parent_sources
    for key, value in data.items():
        if isinstance(value, dict) and isinstance(merged.get(key), dict):
            merged[key] = {**merged[key], **value}
        else:
            merged[key] = value
        for sub in value if isinstance(value, dict) else ():
            origin[f"{key}.{sub}"] = path
        origin[key] = path
    return merged, origin, sources


def validate(data: dict[str, Any], origin: dict[str, Path], path: Path, spec: Spec,
             optional: frozenset[str] = frozenset()) -> None:
    """Check presence, types and ranges of every key of a merged profile, and id == file stem."""
    for table, keys in spec.items():
        section = data if table == "" else data.get(table, {})
        for key, entry in keys.items():
            desc, check = entry
            dotted = f"{table}.{key}" if table else key
            if key not in section:
                if dotted in optional:
                    continue
                raise ProfileError(f"{path}: missing key {dotted!r}")
            value = section[key]
            if not check(value):
                close = (hint(value, list(entry.choices))
                         if isinstance(entry, Choice) and isinstance(value, str) else "")
                raise ProfileError(f"{origin.get(dotted, path)}: {dotted!r} must be {desc}, "
                                   f"got {value!r}{close}")
    if data["id"] != path.stem:
        raise ProfileError(f"{path}: 'id' must equal the file name stem {path.stem!r}, "
                           f"got {data['id']!r}")


def load_merged(path: Path, spec: Spec, search_path: list[Path],
                optional: frozenset[str] = frozenset()
                ) -> tuple[dict[str, Any], dict[str, Path], Sources]:
    """Resolve and validate one concrete profile file (abstract ``_*.toml`` files are refused)."""
    if path.name.startswith("_"):
        raise ProfileError(f"{path}: abstract profile (name starts with '_'): it can only be "
                           "inherited, not loaded")
    data, origin, sources = resolve(path, spec, search_path)
    validate(data, origin, path, spec, optional)
    return data, origin, sources


# --- lookup --------------------------------------------------------------------------------------

def user_profile_dir() -> Path:
    """Return the user's profile folder (it need not exist).

    ``$MULTILAYER_PROFILE_DIR`` if set, else ``$XDG_CONFIG_HOME/multilayer/profiles`` (when
    that is an absolute path), else ``~/.config/multilayer/profiles``. Tiles live in
    ``<dir>/tiles/*.toml``, printers in ``<dir>/printers/*.toml``; they override shipped
    profiles with the same id.
    """
    env = os.environ.get("MULTILAYER_PROFILE_DIR")
    if env:
        return Path(env).expanduser()
    xdg = os.environ.get("XDG_CONFIG_HOME")
    base = Path(xdg) if xdg and os.path.isabs(xdg) else Path.home() / ".config"
    return base / "multilayer" / "profiles"


def shipped_dir(kind: str) -> Path:
    """The folder ``kind`` (``"tiles"``, ``"printers"``) shipped inside the package."""
    res = importlib.resources.files("profiles") / kind
    return res if isinstance(res, Path) else Path(str(res))


def search_path(kind: str) -> list[Path]:
    """The folders for ``kind``, highest priority first: the user's, then the shipped one."""
    return [user_profile_dir() / kind, shipped_dir(kind)]


def index(folders: list[Path]) -> dict[str, Path]:
    """Map each concrete id to its file; earlier folders win."""
    found: dict[str, Path] = {}
    for d in reversed(folders):
        if d.is_dir():
            found.update({p.stem: p for p in d.glob("*.toml") if not p.name.startswith("_")})
    return dict(sorted(found.items()))


def locate(name_or_path: str | os.PathLike[str], kind: str, folders: list[Path]) -> Path:
    """A path as given (if it looks like one), else the file of that id on ``folders``.

    ``kind`` (``"tile"``, ``"printer"``) names the profile kind in the unknown-id error.
    """
    text = os.fspath(name_or_path)
    if text.endswith(".toml") or os.sep in text or "/" in text:
        return Path(text).expanduser().resolve()
    found = index(folders)
    if text not in found:
        raise ProfileError(f"{text}: unknown {kind} id{hint(text, set(found))}; known ids: "
                           f"{', '.join(found) or '(none)'} "
                           f"(searched {', '.join(map(str, folders))})")
    return found[text].resolve()
