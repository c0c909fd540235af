"""Tests for the printer profiles: the shipped ALPS file, the loader's errors, user overrides."""

from __future__ import annotations

import hashlib
import importlib.resources
import json
import subprocess
import sys
from pathlib import Path

import pytest

from profiles import PrinterProfile, ProfileError, list_printers, load_printer, printer_search_path

SHIPPED = Path(str(importlib.resources.files("profiles") / "printers"))
ALPS = SHIPPED / "alps-md5500.toml"
ALPS_TEXT = ALPS.read_text(encoding="utf-8")


@pytest.fixture(autouse=True)
def _empty_user_dir(tmp_path, monkeypatch):
    """Keep the developer's own ~/.config profiles out of every test."""
    user = tmp_path / "user-profiles"
    monkeypatch.setenv("MULTILAYER_PROFILE_DIR", str(user))
    return user


def variant(folder: Path, *edits: tuple[str, str], stem: str = "bad") -> Path:
    """Write the shipped file to folder with ``id`` = ``stem`` and each (old, new) replacement."""
    text = ALPS_TEXT.replace('id = "alps-md5500"', f'id = "{stem}"')
    for old, new in edits:
        assert old in text, old
        text = text.replace(old, new)
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"{stem}.toml"
    path.write_text(text, encoding="utf-8")
    return path


def error_of(path_or_id) -> str:
    with pytest.raises(ProfileError) as info:
        load_printer(path_or_id)
    return str(info.value)


def bad(tmp_path, *edits) -> tuple[str, Path]:
    path = variant(tmp_path, *edits)
    msg = error_of(path)
    assert msg.startswith(f"{path.resolve()}: "), msg
    return msg, path


# --- the shipped file -----------------------------------------------------------------------------

def test_shipped_file_loads():
    p = load_printer("alps-md5500")
    assert isinstance(p, PrinterProfile) and Path(p.path) == ALPS.resolve()
    assert (p.driver, p.usb_vendor_id, p.usb_product_id) == ("alps-rgl", 0x044E, 0x2002)
    assert (p.usb_model, p.link, p.default_uri) == ("MD-5500_T-03", "packet", "usb://044e:2002")
    assert (p.dpi, p.halftone, p.media, p.paper) == (600, "blue-noise", "ohp", "a4")
    assert p.mirror is False and p.registration_marks is True and p.based_white_code is None
    assert p.ribbons_installed == ("white", "cyan", "magenta", "yellow", "black")
    assert p.colour_inks == ("cyan", "magenta", "yellow")
    assert (p.white_passes, p.choke_dots, p.passes_per_tile()) == (1, 2, 4)
    assert p.max_media_thickness_mm == 0.2
    assert [q.id for q in list_printers()] == ["alps-md5500", "dcs-directjet-1309",
                                                "durst-rho-uv"]
    assert printer_search_path()[-1] == SHIPPED


def test_manifest():
    p = load_printer("alps-md5500")
    m = json.loads(json.dumps(p.to_manifest()))
    assert m["schema"] == 1 and m["id"] == "alps-md5500" and "path" not in m
    assert m["sha256"] == hashlib.sha256(ALPS.read_bytes()).hexdigest()
    assert m["colour_inks"] == ["cyan", "magenta", "yellow"] and m["passes_per_tile"] == 4
    assert m["tile_seconds"] == {"borosilicate-4in": 30.0, "borosilicate-4in-laminated": 30.0,
                                 "polycarbonate-6in": 120.0}


def test_estimate_seconds():
    p = load_printer("alps-md5500")
    assert p.estimate_seconds("borosilicate-4in") == 30.0      # paper: ~30 s per tile
    assert p.estimate_seconds("polycarbonate-6in") == 120.0    # paper: ~2 min per tile
    assert p.estimate_seconds("acrylic-100mm") == 4 * 6.0      # (1 white + 3 colour) passes


def test_profiles_import_does_not_import_drivers():
    code = "import sys, profiles; print('drivers' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "False"


# --- user overrides ------------------------------------------------------------------------------

def test_user_dir_overrides_shipped_id(_empty_user_dir):
    path = variant(_empty_user_dir / "printers", ("white_passes = 1", "white_passes = 4"),
                   stem="alps-md5500")
    p = load_printer("alps-md5500")
    assert Path(p.path) == path.resolve() and p.white_passes == 4
    assert p.estimate_seconds("acrylic-100mm") == 7 * 6.0
    assert [q.white_passes for q in list_printers() if q.id == "alps-md5500"] == [4]


def test_user_override_can_inherit_the_shipped_file(_empty_user_dir):
    folder = _empty_user_dir / "printers"
    folder.mkdir(parents=True)
    (folder / "alps-md5500.toml").write_text(
        'id = "alps-md5500"\ninherits = "alps-md5500"\n[device]\nlink = "raw"\n'
        '[timing]\nseconds_per_pass = 9.0\n', encoding="utf-8")
    p = load_printer("alps-md5500")
    assert (p.link, p.seconds_per_pass, p.usb_model) == ("raw", 9.0, "MD-5500_T-03")
    assert [Path(f).name for f, _ in p.inherited] == ["alps-md5500.toml"]


# --- bad input -----------------------------------------------------------------------------------

def test_typo_key(tmp_path):
    msg, _ = bad(tmp_path, ("colour = [", "colur = ["))
    assert "unknown key 'ribbons.colur'" in msg and "did you mean 'colour'" in msg


def test_typo_table(tmp_path):
    msg, _ = bad(tmp_path, ("[raster]", "[rastr]"))
    assert "unknown key 'rastr'" in msg and "did you mean 'raster'" in msg


def test_missing_key(tmp_path):
    msg, _ = bad(tmp_path, ('usb_model = "MD-5500_T-03"\n', ""))
    assert "missing key 'device.usb_model'" in msg


def test_bad_media_name(tmp_path):
    msg, _ = bad(tmp_path, ('type = "ohp"', 'type = "ohpp"'))
    assert "'media.type'" in msg and "'ohpp'" in msg and "did you mean 'ohp'" in msg


def test_bad_paper_and_ink_names(tmp_path):
    msg, _ = bad(tmp_path, ('paper = "a4"', 'paper = "A4"'))
    assert "'media.paper'" in msg and "'A4'" in msg and "known: custom," in msg
    msg, _ = bad(tmp_path, ('"black"]', '"blak"]'))
    assert "'ribbons.installed'" in msg and "'blak'" in msg and "did you mean 'black'" in msg


def test_colour_ink_not_installed(tmp_path):
    msg, _ = bad(tmp_path, ('colour = ["cyan", "magenta", "yellow"]',
                           'colour = ["cyan", "magenta", "yellow", "metallic-gold"]'))
    assert "'ribbons.colour'" in msg and "'metallic-gold'" in msg and "installed" in msg


def test_white_is_not_a_colour_ink(tmp_path):
    msg, _ = bad(tmp_path, ('colour = ["cyan"', 'colour = ["white", "cyan"'))
    assert "'ribbons.colour'" in msg and "white_passes" in msg


def test_white_passes_need_white_installed(tmp_path):
    msg, _ = bad(tmp_path, ('installed = ["white", ', 'installed = ['))
    assert "'ribbons.white_passes'" in msg and "'white'" in msg
    load_printer(variant(tmp_path, ('installed = ["white", ', 'installed = ['),
                         ("white_passes = 1", "white_passes = 0"), stem="no-white"))


def test_1200_dpi_with_white(tmp_path):
    msg, _ = bad(tmp_path, ("dpi = 600", "dpi = 1200"))
    assert "'raster.dpi'" in msg and "cassette barcode" in msg and "600" in msg
    p = load_printer(variant(tmp_path, ("dpi = 600", "dpi = 1200"),
                             ("white_passes = 1", "white_passes = 0"), stem="colour-only"))
    assert p.dpi == 1200 and p.passes_per_tile() == 3


def test_mirror_without_based_white_code(tmp_path):
    msg, _ = bad(tmp_path, ("mirror = false", "mirror = true"))
    assert "'media.mirror'" in msg and "based_white_code" in msg
    assert "cannot be printed over full colour on OHP" in msg and "unknown" in msg
    p = load_printer(variant(tmp_path, ("mirror = false", "mirror = true"),
                             ("# based_white_code = 0x??", "based_white_code = 0x1C"),
                             stem="mirrored"))
    assert p.mirror and p.based_white_code == 0x1C


@pytest.mark.parametrize("old, new, key", [
    ("usb_vendor_id = 0x044E", "usb_vendor_id = 0x10000", "device.usb_vendor_id"),
    ("usb_product_id = 0x2002", "usb_product_id = -1", "device.usb_product_id"),
    ('link = "packet"', 'link = "serial"', "device.link"),
    ("dpi = 600", "dpi = 720", "raster.dpi"),
    ("dpi = 600", "dpi = 600.0", "raster.dpi"),
    ('halftone = "blue-noise"', 'halftone = "ordered"', "raster.halftone"),
    ("white_passes = 1", "white_passes = -1", "ribbons.white_passes"),
    ("choke_dots = 2", "choke_dots = 1.5", "ribbons.choke_dots"),
    ("# based_white_code = 0x??", "based_white_code = 256", "ribbons.based_white_code"),
    ("mirror = false", 'mirror = "no"', "media.mirror"),
    ("seconds_per_pass = 6.0", "seconds_per_pass = 0", "timing.seconds_per_pass"),
    ('"polycarbonate-6in" = 120.0', '"polycarbonate-6in" = -1', "timing.tile_seconds"),
    ("max_media_thickness_mm = 0.2", "max_media_thickness_mm = 0", "limits.max_media_thickness_mm"),
    ("schema = 1", "schema = 2", "schema"),
])
def test_out_of_range(tmp_path, old, new, key):
    msg, _ = bad(tmp_path, (old, new))
    assert f"'{key}'" in msg


def test_id_must_match_stem(tmp_path):
    path = variant(tmp_path, ('id = "bad"', 'id = "other"'))
    msg = error_of(path)
    assert msg.startswith(str(path.resolve())) and "'id'" in msg and "'bad'" in msg


def test_unknown_id():
    msg = error_of("alps-md550")
    assert msg.startswith("alps-md550: unknown printer id")
    assert "did you mean 'alps-md5500'" in msg and "known ids: alps-md5500" in msg
