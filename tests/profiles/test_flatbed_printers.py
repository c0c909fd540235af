"""The flatbed printer profiles: shipped files, the paper's numbers, and the loader's errors."""

from __future__ import annotations

import importlib.resources
from pathlib import Path

import pytest

from profiles import FlatbedProfile, ProfileError, list_printers, load_printer, load_tile

SHIPPED = Path(str(importlib.resources.files("profiles") / "printers"))
DCS_TEXT = (SHIPPED / "dcs-directjet-1309.toml").read_text(encoding="utf-8")


@pytest.fixture(autouse=True)
def _empty_user_dir(tmp_path, monkeypatch):
    monkeypatch.setenv("MULTILAYER_PROFILE_DIR", str(tmp_path / "user-profiles"))


def variant(tmp_path, *edits, stem="bad"):
    text = DCS_TEXT.replace('id = "dcs-directjet-1309"', f'id = "{stem}"')
    for old, new in edits:
        assert old in text, old
        text = text.replace(old, new)
    path = tmp_path / f"{stem}.toml"
    path.write_text(text, encoding="utf-8")
    return path


def error_of(path) -> str:
    with pytest.raises(ProfileError) as info:
        load_printer(path)
    msg = str(info.value)
    assert msg.startswith(str(Path(path).resolve())), msg
    return msg


def test_shipped_flatbeds_load_with_the_papers_numbers():
    durst, dcs = load_printer("durst-rho-uv"), load_printer("dcs-directjet-1309")
    assert isinstance(durst, FlatbedProfile) and isinstance(dcs, FlatbedProfile)
    assert durst.tiles == ("leadfree-glass-6in", "acrylic-300mm") and dcs.tiles == ("acrylic-100mm",)
    assert 180 <= durst.estimate_seconds("leadfree-glass-6in") <= 240       # 3-4 min per layer
    assert 16 * dcs.estimate_seconds("acrylic-100mm") <= 20 * 60 <= 20 * dcs.estimate_seconds(
        "acrylic-100mm") + 1e-9                                          # ~20 min for 16-20
    assert load_tile("leadfree-glass-6in").cost_per_tile == 18.0
    assert load_tile("acrylic-100mm").cost_per_tile == 2.80
    assert durst.connections == ("hotfolder",) and durst.escp2 is None
    assert durst.hotfolder["ticket"] == "durst" and durst.default_uri.startswith("hotfolder://")
    assert dcs.connections == ("hotfolder", "escp2")
    assert dcs.escp2["white_code_verified"] is False                      # marked unverified
    ids = [p.id for p in list_printers()]
    assert {"alps-md5500", "durst-rho-uv", "dcs-directjet-1309"} <= set(ids)


def test_manifest_is_plain_json():
    import json

    m = load_printer("dcs-directjet-1309").to_manifest()
    assert json.loads(json.dumps(m)) == m and m["driver"] == "flatbed" and "path" not in m


@pytest.mark.parametrize("edit,words", [
    (("mode = \"under\"", "mode = \"undr\""), "'white.mode' must be one of"),
    (("[white]", "[whyte]"), "unknown key 'whyte'"),
    (("choke_mm = 0.1", "chokemm = 0.1"), "unknown key 'white.chokemm'"),
    (("dpi = 720", "dpi = 700"), "'raster.dpi' must be one of"),
    (("dot_bits = 2", "dot_bits = 3"), "'escp2.dot_bits'"),
    (("white_channel_code = 0x40\n", ""), "'escp2.white_channel_code' is missing"),
    (('connections = ["hotfolder", "escp2"]', 'connections = ["hotfolder"]'),
     "'escp2' is given but"),
    (('default_uri = "hotfolder:///mnt/directjet-rip/multilayer-acrylic"',
      'default_uri = "usb://1234:5678"'), None),
])
def test_errors_name_the_file_and_key(tmp_path, edit, words):
    path = variant(tmp_path, edit)
    if words is None:
        assert load_printer(path).default_uri == "usb://1234:5678"     # escp2 is listed: fine
        return
    assert words in error_of(path)


def test_default_uri_needs_its_connection(tmp_path):
    path = variant(tmp_path, ('connections = ["hotfolder", "escp2"]', 'connections = ["escp2"]'),
                   ("[hotfolder]", "[hotfolder_unused]"))
    assert "unknown key 'hotfolder_unused'" in error_of(path)
    text = DCS_TEXT.replace('id = "dcs-directjet-1309"', 'id = "only-escp2"').replace(
        'connections = ["hotfolder", "escp2"]', 'connections = ["escp2"]')
    head, _, rest = text.partition("[hotfolder]")
    text = head + "[escp2]" + rest.partition("[escp2]")[2]
    (tmp_path / "only-escp2.toml").write_text(text, encoding="utf-8")
    assert "'device.default_uri'" in error_of(tmp_path / "only-escp2.toml")


def test_inheriting_a_flatbed_keeps_its_schema(tmp_path):
    child = tmp_path / "my-dcs.toml"
    child.write_text('schema = 1\ninherits = "dcs-directjet-1309"\nid = "my-dcs"\n'
                     'name = "our DCS"\n[white]\nchoke_mm = 0.3\n', encoding="utf-8")
    p = load_printer(child)
    assert isinstance(p, FlatbedProfile) and p.white_choke_mm == 0.3 and p.dpi == 720
    assert p.choke_dots() == round(0.3 * 720 / 25.4)
