"""Tests for the tile profiles: every shipped file, the loader's errors, and user overrides."""

from __future__ import annotations

import importlib.resources
import json
import math
import tomllib
from pathlib import Path

import pytest

from profiles import ProfileError, TileProfile, list_tiles, load_tile, tile_search_path
from profiles.loader import user_profile_dir

SHIPPED = Path(str(importlib.resources.files("profiles") / "tiles"))
SHIPPED_FILES = sorted(p for p in SHIPPED.glob("*.toml") if not p.name.startswith("_"))
EXPECTED_IDS = {"borosilicate-4in", "polycarbonate-6in", "leadfree-glass-6in", "acrylic-100mm"}

GOOD = """\
schema = 1
id = "{id}"
name = "Test tile"
[geometry]
width_mm = 100.0
height_mm = 80.0
thickness_mm = 3.0
margin_mm = 2.0
[optics]
refractive_index = 1.5
[film]
thickness_mm = 0.0
[cost]
per_tile = 1.0
currency = "EUR"
[airlight]
calibrated = false
A = [0.5, 0.5, 0.5]
sigma_per_mm = [0.02, 0.02, 0.02]
beta_per_mm = [0.02, 0.02, 0.02]
source = "test"
"""


@pytest.fixture(autouse=True)
def _empty_user_dir(tmp_path, monkeypatch):
    """Keep the developer's own ~/.config profiles out of every test."""
    user = tmp_path / "user-profiles"
    monkeypatch.setenv("MULTILAYER_PROFILE_DIR", str(user))
    return user


def write(folder: Path, stem: str, text: str) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"{stem}.toml"
    path.write_text(text, encoding="utf-8")
    return path


def error_of(path_or_id) -> str:
    with pytest.raises(ProfileError) as info:
        load_tile(path_or_id)
    return str(info.value)


# --- every shipped file ------------------------------------------------------------------------

def test_all_four_tiles_are_shipped():
    assert {p.stem for p in SHIPPED_FILES} == EXPECTED_IDS
    assert {t.id for t in list_tiles()} == EXPECTED_IDS


@pytest.mark.parametrize("path", SHIPPED_FILES, ids=lambda p: p.stem)
def test_shipped_file_loads(path):
    tile = load_tile(path.stem)
    assert isinstance(tile, TileProfile)
    assert tile.id == path.stem
    assert Path(tile.path) == path.resolve()
    assert tile.printable_width_mm > 0 and tile.printable_height_mm > 0
    assert tile.layer_spacing_mm == pytest.approx(tile.thickness_mm + tile.film_thickness_mm)
    assert 1.4 < tile.refractive_index < 1.7
    json.dumps(tile.to_manifest())  # JSON-able


@pytest.mark.parametrize("path", SHIPPED_FILES, ids=lambda p: p.stem)
def test_shipped_file_layout_is_exact(path):
    """Other code may read the raw tables: keep exactly the documented layout."""
    data = tomllib.loads(path.read_text(encoding="utf-8"))
    assert set(data) == {"schema", "id", "name", "geometry", "optics", "film", "cost", "airlight"}
    assert data["schema"] == 1
    assert set(data["geometry"]) == {"width_mm", "height_mm", "thickness_mm", "margin_mm"}
    assert set(data["airlight"]) == {"calibrated", "A", "sigma_per_mm", "beta_per_mm", "source"}


@pytest.mark.parametrize("path", SHIPPED_FILES, ids=lambda p: p.stem)
def test_nominal_airlight_follows_fresnel(path):
    """sigma = -ln(T)/(thickness + film), T = (1-R)^2 per tile, times acetate's if there is film."""
    tile = load_tile(path)
    a = tile.airlight
    assert a.calibrated is False and a.source.startswith("nominal")

    def fresnel(n: float) -> float:
        return (1 - ((n - 1) / (n + 1)) ** 2) ** 2

    t = fresnel(tile.refractive_index) * (fresnel(1.48) if tile.film_thickness_mm > 0 else 1.0)
    sigma = -math.log(t) / (tile.thickness_mm + tile.film_thickness_mm)
    assert a.sigma_per_mm == pytest.approx((sigma,) * 3, rel=1e-3)
    assert a.beta_per_mm == a.sigma_per_mm
    assert a.A == (0.5, 0.5, 0.5)


def test_paper_numbers():
    boro, pc = load_tile("borosilicate-4in"), load_tile("polycarbonate-6in")
    glass, acr = load_tile("leadfree-glass-6in"), load_tile("acrylic-100mm")
    assert (boro.width_mm, boro.thickness_mm, boro.cost_per_tile) == (101.6, 3.175, 8.0)
    assert (pc.width_mm, pc.thickness_mm, pc.cost_per_tile) == (152.4, 5.994, 2.6)
    assert boro.film_thickness_mm == pc.film_thickness_mm == pytest.approx(0.127)
    assert glass.film_thickness_mm == acr.film_thickness_mm == 0.0
    assert (glass.width_mm, glass.cost_per_tile) == (152.4, 18.0)
    assert (acr.width_mm, acr.height_mm, acr.thickness_mm, acr.cost_per_tile) == (100, 100, 3, 2.8)
    assert "ASSUMPTION" in Path(glass.path).read_text(encoding="utf-8")


def test_acrylic_critical_angle():
    tile = load_tile("acrylic-100mm")
    expected = math.degrees(math.asin(1 / tile.refractive_index))
    assert tile.critical_angle_deg == pytest.approx(expected)
    assert abs(tile.critical_angle_deg - 42.1) < 0.3


def test_manifest_hashes_the_file_bytes():
    import hashlib

    tile = load_tile("acrylic-100mm")
    m = tile.to_manifest()
    assert m["sha256"] == hashlib.sha256(Path(tile.path).read_bytes()).hexdigest()
    assert m["id"] == "acrylic-100mm" and m["airlight"]["A"] == [0.5, 0.5, 0.5]
    assert m["critical_angle_deg"] == pytest.approx(tile.critical_angle_deg)


# --- lookup --------------------------------------------------------------------------------------

def test_shipped_folder_comes_from_importlib_resources(monkeypatch, tmp_path):
    assert tile_search_path()[-1] == SHIPPED
    fake = tmp_path / "fake-package"
    write(fake / "tiles", "only-tile", GOOD.format(id="only-tile"))
    monkeypatch.setattr(importlib.resources, "files", lambda pkg: fake)
    assert tile_search_path()[-1] == fake / "tiles"
    assert [t.id for t in list_tiles()] == ["only-tile"]


def test_user_profile_dir_env(monkeypatch, tmp_path):
    monkeypatch.setenv("MULTILAYER_PROFILE_DIR", str(tmp_path / "x"))
    assert user_profile_dir() == tmp_path / "x"
    assert tile_search_path()[0] == tmp_path / "x" / "tiles"
    monkeypatch.delenv("MULTILAYER_PROFILE_DIR")
    monkeypatch.setenv("XDG_CONFIG_HOME", str(tmp_path / "cfg"))
    assert user_profile_dir() == tmp_path / "cfg" / "multilayer" / "profiles"
    monkeypatch.delenv("XDG_CONFIG_HOME")
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert user_profile_dir() == tmp_path / "home" / ".config" / "multilayer" / "profiles"


def test_user_dir_overrides_shipped_id(_empty_user_dir):
    text = GOOD.format(id="acrylic-100mm").replace("per_tile = 1.0", "per_tile = 9.5")
    user_file = write(_empty_user_dir / "tiles", "acrylic-100mm", text)
    tile = load_tile("acrylic-100mm")
    assert Path(tile.path) == user_file.resolve() and tile.cost_per_tile == 9.5
    assert {t.id: t.cost_per_tile for t in list_tiles()}["acrylic-100mm"] == 9.5


def test_user_override_can_inherit_the_shipped_file(_empty_user_dir):
    write(_empty_user_dir / "tiles", "acrylic-100mm", 'inherits = "acrylic-100mm"\n'
          'id = "acrylic-100mm"\n[airlight]\ncalibrated = true\nA = [0.8, 0.82, 0.85]\n')
    tile = load_tile("acrylic-100mm")
    assert tile.airlight.calibrated and tile.airlight.A == (0.8, 0.82, 0.85)
    assert tile.thickness_mm == 3.0 and tile.airlight.sigma_per_mm[0] == pytest.approx(0.02607)
    assert [Path(p).name for p, _ in tile.inherited] == ["acrylic-100mm.toml"]


def test_abstract_parent_merges_key_by_key(tmp_path):
    base = GOOD.replace('id = "{id}"\n', "").replace("per_tile = 1.0\n", "")
    write(tmp_path, "_base", base)
    child = write(tmp_path, "child", 'schema = 1\nid = "child"\ninherits = "_base"\n'
                  "[cost]\nper_tile = 4.5\n[geometry]\nthickness_mm = 5.0\n")
    tile = load_tile(child)
    assert (tile.cost_per_tile, tile.currency) == (4.5, "EUR")
    assert (tile.thickness_mm, tile.width_mm) == (5.0, 100.0)
    assert "abstract" in error_of(tmp_path / "_base.toml")


# --- bad input -----------------------------------------------------------------------------------

def test_typo_key(tmp_path):
    path = write(tmp_path, "bad", GOOD.format(id="bad").replace("width_mm", "widht_mm"))
    msg = error_of(path)
    assert msg.startswith(str(path.resolve()))
    assert "'geometry.widht_mm'" in msg and "did you mean 'width_mm'" in msg


def test_typo_table(tmp_path):
    path = write(tmp_path, "bad", GOOD.format(id="bad").replace("[optics]", "[optic]"))
    msg = error_of(path)
    assert msg.startswith(str(path.resolve())) and "'optic'" in msg and "'optics'" in msg


def test_missing_key(tmp_path):
    path = write(tmp_path, "bad", GOOD.format(id="bad").replace("refractive_index = 1.5\n", ""))
    msg = error_of(path)
    assert msg.startswith(str(path.resolve())) and "missing key 'optics.refractive_index'" in msg


def test_not_a_number(tmp_path):
    path = write(tmp_path, "bad", GOOD.format(id="bad").replace("thickness_mm = 3.0",
                                                              'thickness_mm = "abc"'))
    msg = error_of(path)
    assert msg.startswith(str(path.resolve()))
    assert "'geometry.thickness_mm' must be a number > 0, got 'abc'" in msg


@pytest.mark.parametrize("old, new, key", [
    ("thickness_mm = 3.0", "thickness_mm = 0", "geometry.thickness_mm"),
    ("refractive_index = 1.5", "refractive_index = 3.2", "optics.refractive_index"),
    ("refractive_index = 1.5", "refractive_index = true", "optics.refractive_index"),
    ("A = [0.5, 0.5, 0.5]", "A = [0.5, 1.5, 0.5]", "airlight.A"),
    ("sigma_per_mm = [0.02, 0.02, 0.02]", "sigma_per_mm = [0.02, -0.1, 0.02]",
     "airlight.sigma_per_mm"),
    ("beta_per_mm = [0.02, 0.02, 0.02]", "beta_per_mm = [0.02, nan, 0.02]", "airlight.beta_per_mm"),
    ("margin_mm = 2.0", "margin_mm = 40.0", "geometry.margin_mm"),
    ('currency = "EUR"', 'currency = "euro"', "cost.currency"),
    ("schema = 1", "schema = 2", "schema"),
])
def test_out_of_range(tmp_path, old, new, key):
    path = write(tmp_path, "bad", GOOD.format(id="bad").replace(old, new))
    msg = error_of(path)
    assert msg.startswith(str(path.resolve())) and f"'{key}'" in msg


def test_bad_toml_syntax(tmp_path):
    path = write(tmp_path, "bad", GOOD.format(id="bad").replace("width_mm = 100.0", "width_mm 100"))
    msg = error_of(path)
    assert msg.startswith(str(path.resolve())) and "not valid TOML (line 5" in msg


def test_wrong_list_length(tmp_path):
    path = write(tmp_path, "bad", GOOD.format(id="bad").replace("A = [0.5, 0.5, 0.5]",
                                                              "A = [0.5, 0.5]"))
    msg = error_of(path)
    assert msg.startswith(str(path.resolve())) and "'airlight.A'" in msg and "3 numbers" in msg


def test_id_must_match_stem(tmp_path):
    path = write(tmp_path, "bad", GOOD.format(id="other"))
    msg = error_of(path)
    assert msg.startswith(str(path.resolve())) and "'id'" in msg and "'bad'" in msg


def test_inheritance_cycle(tmp_path):
    a = write(tmp_path, "a", 'inherits = "b"\n' + GOOD.format(id="a"))
    write(tmp_path, "b", 'inherits = "a"\nid = "b"\n')
    msg = error_of(a)
    assert msg.startswith(str(a.resolve())) and "'inherits'" in msg and "cycle" in msg
    assert "a.toml -> b.toml -> a.toml" in msg


def test_inherits_unknown_parent(tmp_path):
    path = write(tmp_path, "c", 'inherits = "nowhere"\n' + GOOD.format(id="c"))
    msg = error_of(path)
    assert msg.startswith(str(path.resolve())) and "'inherits'" in msg and "'nowhere'" in msg


def test_bad_value_in_parent_blames_the_parent(tmp_path):
    parent = write(tmp_path, "_p", "[optics]\nrefractive_index = 0.5\n")
    child = write(tmp_path, "c", 'inherits = "_p"\n' +
                  GOOD.format(id="c").replace("refractive_index = 1.5\n", ""))
    assert error_of(child).startswith(f"{parent.resolve()}: 'optics.refractive_index'")


def test_unknown_id():
    msg = error_of("acrylic-100")
    assert msg.startswith("acrylic-100: unknown tile id")
    assert "did you mean 'acrylic-100mm'" in msg
    for known in EXPECTED_IDS:
        assert known in msg


def test_missing_file(tmp_path):
    path = tmp_path / "nope.toml"
    assert error_of(path).startswith(f"{path.resolve()}: cannot read")


def test_shipped_profiles_are_found_from_an_installed_package(tmp_path):
    """Run from a folder outside the checkout, so only the installed package can answer."""
    import os
    import subprocess
    import sys

    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "MULTILAYER_PROFILE_DIR")}
    env["HOME"] = str(tmp_path)  # no user profiles either
    code = ("import profiles; from profiles import list_tiles; "
            "print(sorted(t.id for t in list_tiles()))")
    out = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=env, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    for tile in ("acrylic-100mm", "borosilicate-4in", "leadfree-glass-6in", "polycarbonate-6in"):
        assert tile in out.stdout
