"""Tests for the tile profiles: every shipped file, the loader's errors, user overrides, and the
nominal airlight derived from the way the stack is assembled."""

from __future__ import annotations

import importlib.resources
import json
import math
import tomllib
from pathlib import Path

import numpy as np
import pytest

from profiles import ProfileError, TileProfile, list_tiles, load_tile, tile_search_path
from profiles.loader import user_profile_dir

SHIPPED = Path(str(importlib.resources.files("profiles") / "tiles"))
SHIPPED_FILES = sorted(p for p in SHIPPED.glob("*.toml") if not p.name.startswith("_"))
EXPECTED_IDS = {"borosilicate-4in", "borosilicate-4in-laminated", "polycarbonate-6in",
                "leadfree-glass-6in", "acrylic-100mm", "acrylic-300mm"}
#: How each shipped tile is assembled: (assembly, film mounting).
ASSEMBLED = {"borosilicate-4in": ("air-gap", "loose"), "borosilicate-4in-laminated": ("laminated", "bonded"),
             "polycarbonate-6in": ("air-gap", "loose"), "leadfree-glass-6in": ("air-gap", None),
             "acrylic-100mm": ("air-gap", None), "acrylic-300mm": ("air-gap", None)}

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

def test_the_shipped_tiles():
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
    """Other code may read the raw tables: keep exactly the documented layout. The nominal
    airlight numbers are not in the files: the loader derives them."""
    data = tomllib.loads(path.read_text(encoding="utf-8"))
    assert data["schema"] == 1
    assert data["airlight"] == {"calibrated": False}
    if "inherits" in data:  # the laminated variant: the 4 in tile, bonded
        assert path.stem == "borosilicate-4in-laminated" and data["inherits"] == "borosilicate-4in"
        assert set(data) == {"schema", "id", "inherits", "name", "assembly", "film", "airlight"}
        assert data["assembly"] == "laminated" and data["film"] == {"mounting": "bonded"}
        return
    assert set(data) == {"schema", "id", "name", "assembly", "geometry", "optics", "film", "cost",
                         "airlight"}
    assert set(data["geometry"]) == {"width_mm", "height_mm", "thickness_mm", "margin_mm"}
    assert set(data["film"]) == ({"thickness_mm", "mounting"} if data["film"]["thickness_mm"] > 0
                                 else {"thickness_mm"})


@pytest.mark.parametrize("path", SHIPPED_FILES, ids=lambda p: p.stem)
def test_derived_airlight_is_the_nominal_medium_of_its_assembly(path):
    """Every shipped tile is uncalibrated: its numbers are nominal_airlight of its own assembly,
    grey, with that derivation's source."""
    from profiles.nominal_medium import Assembly, nominal_airlight

    tile = load_tile(path)
    assert (tile.assembly, tile.film_mounting) == ASSEMBLED[path.stem]
    want = nominal_airlight(Assembly(tile.assembly, tile.refractive_index, tile.layer_spacing_mm,
                                     tile.film_mounting, 1.48, 0.5 * min(tile.width_mm, tile.height_mm)))
    a = tile.airlight
    assert a.calibrated is False and a.source == want.source and a.source.startswith("nominal")
    assert a.A == (want.A,) * 3
    assert a.sigma_per_mm == (want.sigma_per_mm,) * 3
    assert a.beta_per_mm == (want.beta_per_mm,) * 3


def _veil_and_transmittance(tile, layer: int) -> tuple[float, float]:
    """Straight on, from the tile's airlight model: the veil A (1 - exp(-beta d)) over black ink
    and the transmittance exp(-sigma d) of layer ``layer`` (d = layer spacings)."""
    a, d = tile.airlight, layer * tile.layer_spacing_mm
    return a.A[0] * (1 - math.exp(-a.beta_per_mm[0] * d)), math.exp(-a.sigma_per_mm[0] * d)


def test_the_derived_media_order_as_their_faces_do():
    """Layer 8 of a loose-film air-gap stack is behind 32 faces, of a bare air-gap stack 16, of a
    laminated one 1: the veils follow (Stokes: 32 faces of ~3.6% reflect ~54%, 16 ~37%). The
    laminated layer 8 loses light at the tile's edges instead (its transmittance about 0.57)."""
    boro, lam = load_tile("borosilicate-4in"), load_tile("borosilicate-4in-laminated")
    acr = load_tile("acrylic-100mm")
    veil_boro, t_boro = _veil_and_transmittance(boro, 8)
    veil_acr, t_acr = _veil_and_transmittance(acr, 8)
    veil_lam, t_lam = _veil_and_transmittance(lam, 8)
    assert 0.45 < veil_boro < 0.65 and 0.28 < veil_acr < 0.45
    assert veil_lam < 0.05 and 0.45 < t_lam < 0.7
    assert veil_lam < veil_acr < veil_boro and t_boro < t_acr < t_lam


def test_a_laminated_ink_on_an_endless_tile_looks_as_it_does_in_air():
    """The front face takes the part of the ink's own surface: without edges, ink K behind it
    looks like K plus the one face's veil."""
    from profiles.nominal_medium import Assembly, layer_optics, layer_response

    a = Assembly("laminated", 1.473, 3.302, "bonded")
    K = np.linspace(0.0, 0.95, 20)
    for k in (1, 4, 8):
        np.testing.assert_allclose(layer_response(a, k, K), layer_optics(a, k).veil + K, atol=1e-9)


def test_the_light_a_laminated_block_keeps_is_what_returns_inside_the_tile():
    """rho(d) against a seeded Monte Carlo of a Lambertian emitter in the glass: a direction is
    sent back with Fresnel's reflectance inside the critical cone and wholly beyond it (total
    internal reflection), and only when its first return, 2 d tan(theta) away, is on the tile."""
    from profiles.nominal_medium import Assembly, fresnel_reflectance, layer_optics

    n, w = 1.473, 50.8
    a = Assembly("laminated", n, 3.302, "bonded", half_width_mm=w)
    rng = np.random.default_rng(2)
    sin_t = np.sqrt(rng.random(400_000))           # cosine-weighted: sin^2 theta uniform
    cos_t = np.sqrt(1 - sin_t ** 2)
    sin_air = n * sin_t
    cos_air = np.sqrt(np.clip(1 - sin_air ** 2, 0, 1))
    rs, rp = fresnel_reflectance(cos_air, n)
    r = np.where(sin_air >= 1, 1.0, 0.5 * (rs + rp))
    for k in (1, 2, 4, 8):
        d = k * 3.302
        mc = float(np.mean(np.where(2 * d * sin_t / cos_t <= w, r, 0.0)))
        assert layer_optics(a, k).rho == pytest.approx(mc, abs=0.005)
    assert layer_optics(a, 1).rho_ink == pytest.approx(float(np.mean(r)), abs=0.005)


def test_the_laminated_tile_is_the_4in_tile_bonded():
    boro, lam = load_tile("borosilicate-4in"), load_tile("borosilicate-4in-laminated")
    assert (lam.assembly, lam.film_mounting) == ("laminated", "bonded")
    for key in ("width_mm", "height_mm", "thickness_mm", "margin_mm", "refractive_index",
                "film_thickness_mm", "cost_per_tile", "currency"):
        assert getattr(lam, key) == getattr(boro, key), key
    assert [Path(p).name for p, _ in lam.inherited] == ["borosilicate-4in.toml"]
    veil, _ = _veil_and_transmittance(lam, 8)
    assert veil < 0.05  # the front face alone: ((n-1)/(n+1))^2 ~ 3.6%
    m = lam.to_manifest()
    assert m["assembly"] == "laminated" and m["film_mounting"] == "bonded"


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
    assert m["id"] == "acrylic-100mm" and m["airlight"]["A"] == list(tile.airlight.A)
    assert m["airlight"]["source"] == tile.airlight.source and m["airlight"]["calibrated"] is False
    assert m["critical_angle_deg"] == pytest.approx(tile.critical_angle_deg)
    assert m["assembly"] == "air-gap" and m["film_mounting"] is None
    assert load_tile("borosilicate-4in").to_manifest()["film_mounting"] == "loose"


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


CALIBRATED = ('[airlight]\ncalibrated = true\nA = [0.8, 0.82, 0.85]\nsigma_per_mm = [0.03, 0.031, 0.032]\n'
              'beta_per_mm = [0.04, 0.041, 0.042]\nsource = "measured"\n')


def test_user_override_can_inherit_the_shipped_file(_empty_user_dir):
    write(_empty_user_dir / "tiles", "acrylic-100mm", 'inherits = "acrylic-100mm"\n'
          'id = "acrylic-100mm"\n' + CALIBRATED)
    tile = load_tile("acrylic-100mm")
    assert tile.airlight.calibrated and tile.airlight.A == (0.8, 0.82, 0.85)
    assert tile.airlight.sigma_per_mm == (0.03, 0.031, 0.032) and tile.airlight.source == "measured"
    assert tile.thickness_mm == 3.0 and tile.assembly == "air-gap"
    assert [Path(p).name for p, _ in tile.inherited] == ["acrylic-100mm.toml"]


def test_a_calibrated_tile_gives_all_its_numbers(_empty_user_dir):
    """The shipped file's numbers are derived, not written: a calibrated override cannot take
    some of them and derive the rest."""
    path = write(_empty_user_dir / "tiles", "acrylic-100mm", 'inherits = "acrylic-100mm"\n'
                 'id = "acrylic-100mm"\n[airlight]\ncalibrated = true\nA = [0.8, 0.82, 0.85]\n')
    msg = error_of("acrylic-100mm")
    assert msg.startswith(f"{path.resolve()}: missing key 'airlight.sigma_per_mm'") and "\n" not in msg


def test_a_calibrated_override_of_the_laminated_tile_keeps_its_assembly(_empty_user_dir):
    write(_empty_user_dir / "tiles", "borosilicate-4in-laminated",
          'schema = 1\nid = "borosilicate-4in-laminated"\ninherits = "borosilicate-4in-laminated"\n' + CALIBRATED)
    tile = load_tile("borosilicate-4in-laminated")
    assert tile.airlight.calibrated and tile.airlight.beta_per_mm == (0.04, 0.041, 0.042)
    assert (tile.assembly, tile.film_mounting) == ("laminated", "bonded")
    assert tile.to_manifest()["assembly"] == "laminated"


@pytest.mark.parametrize("parent, change, want", [
    ("acrylic-100mm", 'assembly = "laminated"\n', ("laminated", None)),
    ("borosilicate-4in-laminated", 'assembly = "air-gap"\n', ("air-gap", "bonded")),
    ("borosilicate-4in", '[film]\nmounting = "bonded"\n', ("air-gap", "bonded")),
    ("borosilicate-4in", '[geometry]\nthickness_mm = 6.0\n', ("air-gap", "loose")),
])
def test_a_child_gets_numbers_derived_for_its_own_assembly(tmp_path, parent, change, want):
    """The parent's numbers are derived, never inherited as values: a child that changes how
    the stack is built (or its spacing) gets the numbers of its own build."""
    from profiles.nominal_medium import Assembly, nominal_airlight

    top = change if not change.startswith("[") else ""
    table = change if change.startswith("[") else ""
    path = write(tmp_path, "child", f'schema = 1\nid = "child"\ninherits = "{parent}"\n{top}{table}')
    tile, base = load_tile(path), load_tile(parent)
    assert (tile.assembly, tile.film_mounting) == want
    expect = nominal_airlight(Assembly(*want[:1], tile.refractive_index, tile.layer_spacing_mm, want[1], 1.48,
                                       0.5 * min(tile.width_mm, tile.height_mm)))
    assert tile.airlight.A == (expect.A,) * 3 and tile.airlight.beta_per_mm == (expect.beta_per_mm,) * 3
    assert tile.airlight.sigma_per_mm == (expect.sigma_per_mm,) * 3
    assert tile.airlight.A != base.airlight.A


def test_an_uncalibrated_tile_may_give_its_own_numbers(tmp_path):
    """A user's own nominal estimate is used as given, whatever the assembly."""
    path = write(tmp_path, "own", GOOD.format(id="own").replace('name = "Test tile"\n',
                                                                'name = "Test tile"\nassembly = "laminated"\n'))
    tile = load_tile(path)
    assert tile.airlight.A == (0.5, 0.5, 0.5) and tile.airlight.sigma_per_mm == (0.02,) * 3
    assert tile.airlight.source == "test" and not tile.airlight.calibrated
    assert tile.assembly == "laminated" and tile.film_mounting is None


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


DERIVED = "\n".join(line for line in GOOD.splitlines()
                    if not line.startswith(("A =", "sigma_per_mm", "beta_per_mm", "source"))) + "\n"
WITH_FILM = DERIVED.replace("thickness_mm = 0.0", "thickness_mm = 0.1")


@pytest.mark.parametrize("text, key, words", [
    (DERIVED.replace('name = "Test tile"\n', 'name = "Test tile"\nassembly = "airgap"\n'), "assembly",
     ["one of 'air-gap', 'laminated'", "got 'airgap'", "did you mean 'air-gap'"]),
    (DERIVED.replace('name = "Test tile"\n', 'name = "Test tile"\nassembly = "glued"\n'), "assembly",
     ["one of 'air-gap', 'laminated'", "got 'glued'"]),
    (DERIVED.replace('name = "Test tile"\n', 'name = "Test tile"\nassembly = 2\n'), "assembly",
     ["one of 'air-gap', 'laminated'", "got 2"]),
    (WITH_FILM.replace("thickness_mm = 0.1\n", 'thickness_mm = 0.1\nmounting = "bonder"\n'), "film.mounting",
     ["one of 'loose', 'bonded'", "got 'bonder'", "did you mean 'bonded'"]),
    (DERIVED.replace("thickness_mm = 0.0\n", 'thickness_mm = 0.0\nmounting = "loose"\n'), "film.mounting",
     ["'film.thickness_mm' is 0", "no film"]),
    (WITH_FILM.replace('name = "Test tile"\n', 'name = "Test tile"\nassembly = "laminated"\n'), "film.mounting",
     ["'loose' (the default when there is a film)", "laminated stack bonds its films", 'mounting = "bonded"']),
    (WITH_FILM.replace('name = "Test tile"\n', 'name = "Test tile"\nassembly = "laminated"\n')
     .replace("thickness_mm = 0.1\n", 'thickness_mm = 0.1\nmounting = "loose"\n'), "film.mounting",
     ["laminated stack bonds its films"]),
    (DERIVED.replace("calibrated = false", "calibrated = true"), "airlight.A", ["missing key", "calibrated"]),
    (DERIVED + 'A = [0.5, 0.5, 0.5]\n', "airlight.sigma_per_mm", ["missing key", "together, or none"]),
    (DERIVED + 'A = [0.5, 0.5, 0.5]\nsigma_per_mm = [0.1, 0.1, 0.1]\nbeta_per_mm = [0.1, 0.1, 0.1]\n',
     "airlight.source", ["missing key"]),
    (DERIVED + 'source = "my guess"\n', "airlight.source", ["without A, sigma_per_mm and beta_per_mm"]),
    (DERIVED.replace('name = "Test tile"\n', 'name = "Test tile"\nasembly = "air-gap"\n'), "asembly",
     ["unknown key", "did you mean 'assembly'"]),
    (WITH_FILM.replace("thickness_mm = 0.1\n", 'thickness_mm = 0.1\nmountng = "loose"\n'), "film.mountng",
     ["unknown key", "did you mean 'mounting'"]),
])
def test_bad_assembly_and_airlight_are_one_line_naming_file_and_key(tmp_path, text, key, words):
    path = write(tmp_path, "bad", text.format(id="bad"))
    msg = error_of(path)
    assert msg.startswith(f"{path.resolve()}: ") and f"'{key}'" in msg and "\n" not in msg, msg
    for word in words:
        assert word in msg, (word, msg)


def test_a_conflict_blames_the_file_nearest_the_one_loaded(tmp_path):
    """A child that laminates an inherited loose-film tile is the file at fault, not its parent."""
    write(tmp_path, "_loose", WITH_FILM.replace('id = "{id}"\n', "").replace(
        "thickness_mm = 0.1\n", 'thickness_mm = 0.1\nmounting = "loose"\n'))
    child = write(tmp_path, "child", 'schema = 1\nid = "child"\ninherits = "_loose"\nassembly = "laminated"\n')
    assert error_of(child).startswith(f"{child.resolve()}: 'film.mounting' is 'loose'")
    # a film made 0 thick under an inherited mounting: the child again
    child2 = write(tmp_path, "child2", 'schema = 1\nid = "child2"\ninherits = "_loose"\n[film]\nthickness_mm = 0.0\n')
    assert error_of(child2).startswith(f"{child2.resolve()}: 'film.mounting' is given")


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


# --- the pile of faces, checked independently ----------------------------------------------------

def _walk_pile(reflectances, photons: int, rng) -> tuple[float, float]:
    """Monte Carlo: photons enter a pile of parallel lossless faces (reflectance ``r_i`` each,
    in that order) from the front and bounce until they leave; (reflected, transmitted)."""
    r = np.asarray(reflectances, np.float64)
    m = len(r)
    gap = np.zeros(photons, np.int64)      # gap g lies in front of face g (g = m: behind the pile)
    step = np.ones(photons, np.int64)      # +1 towards the back
    alive = np.ones(photons, bool)
    reflected = transmitted = 0
    while alive.any():
        idx = np.flatnonzero(alive)
        face = np.where(step[idx] > 0, gap[idx], gap[idx] - 1)
        bounce = rng.random(idx.size) < r[face]
        step[idx[bounce]] *= -1
        gap[idx[~bounce]] += step[idx[~bounce]]
        out_front = (gap[idx] == 0) & (step[idx] < 0)
        out_back = gap[idx] == m
        reflected += int(out_front.sum())
        transmitted += int(out_back.sum())
        alive[idx[out_front | out_back]] = False
    return reflected / photons, transmitted / photons


def _adding(reflectances) -> float:
    """Transmittance of faces added one at a time, every inter-reflection summed as a series."""
    R, T = 0.0, 1.0
    for r in reflectances:
        T = T * (1 - r) / (1 - R * r)
        R = 1 - T
    return T


@pytest.mark.parametrize("m", [1, 2, 8])
def test_stokes_pile_against_a_random_walk_of_photons(m):
    """nominal_medium.pile at normal incidence (glass, n 1.473) against photons bounced between
    m faces (seeded; 200 000 photons: one standard error is ~0.001)."""
    from profiles.nominal_medium import fresnel_reflectance, pile

    rs, rp = fresnel_reflectance(np.array([1.0]), 1.473)
    r = float(rs[0])
    assert r == pytest.approx(float(rp[0])) and r == pytest.approx((0.473 / 2.473) ** 2)
    R, T = pile(np.array([r]), m)
    rng = np.random.default_rng(1862 + m)
    mc_R, mc_T = _walk_pile([r] * m, 200_000, rng)
    assert mc_R + mc_T == pytest.approx(1.0)
    assert float(T[0]) == pytest.approx(mc_T, abs=0.004)
    assert float(R[0]) == pytest.approx(mc_R, abs=0.004)
    assert float(T[0]) == pytest.approx(_adding([r] * m), rel=1e-12)
    # a single face passes 1 - r; many faces far less than (1 - r)^m would say
    if m == 1:
        assert float(T[0]) == pytest.approx(1 - r)


def test_tile_and_film_faces_in_any_order_against_the_random_walk():
    """Layer 2 of a loose-film air-gap stack: 4 glass and 4 film faces, interleaved as they are
    built, against the loader's (tile pile in series with film pile) at normal incidence."""
    from profiles.nominal_medium import Assembly, _pile_transmittance, fresnel_reflectance

    r_glass = float(fresnel_reflectance(np.array([1.0]), 1.473)[0][0])
    r_film = float(fresnel_reflectance(np.array([1.0]), 1.48)[0][0])
    order = [r_film, r_film, r_glass, r_glass] * 2
    T = float(_pile_transmittance(Assembly("air-gap", 1.473, 3.302, "loose"), 2, np.array([1.0]))[0])
    _, mc_T = _walk_pile(order, 200_000, np.random.default_rng(7))
    assert T == pytest.approx(mc_T, abs=0.004)
    assert T == pytest.approx(_adding(order), rel=1e-12)
    assert T == pytest.approx(_adding(sorted(order)), rel=1e-12)


def test_the_table_of_derived_numbers_in_the_docs_is_what_the_loader_derives():
    """docs/profiles.md lists every shipped tile's derived numbers: they must be the loader's."""
    docs = (Path(__file__).resolve().parents[2] / "docs" / "profiles.md").read_text(encoding="utf-8")
    section = docs.split("### The nominal airlight", 1)[1].split("\n\n*The room.*", 1)[0]
    rows = {}
    for line in section.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) == 8 and cells[0].startswith("`"):
            rows[cells[0].strip("`")] = cells
    assert set(rows) == EXPECTED_IDS
    for tile_id, cells in rows.items():
        tile = load_tile(tile_id)
        a = tile.airlight
        veil, t = _veil_and_transmittance(tile, 8)
        assert float(cells[2]) == pytest.approx(a.A[0], abs=6e-4), tile_id
        assert float(cells[3]) == pytest.approx(a.sigma_per_mm[0], abs=6e-5), tile_id
        assert float(cells[4]) == pytest.approx(a.beta_per_mm[0], abs=6e-5), tile_id
        assert float(cells[5].split()[0]) == pytest.approx(veil, abs=6e-4), tile_id
        assert float(cells[6].split()[0]) == pytest.approx(t, abs=6e-4), tile_id


# --- at an angle: the faces, not a longer path ---------------------------------------------------

def _oblique_pile(tile, layer: int, theta_deg: float, rng=None) -> float:
    """Unpolarised transmittance of the faces in front of ``layer`` of a loose-film air-gap tile,
    seen at ``theta_deg`` inside the glass: each polarisation bounced through the 4 k faces
    interleaved as built (a random walk when ``rng`` is given, else the adding method), then the
    mean."""
    n = tile.refractive_index
    sin_air = n * math.sin(math.radians(theta_deg))
    ci = math.sqrt(1 - sin_air ** 2)
    out = 0.0
    for pol in (0, 1):
        def r(n_face):
            ct = math.sqrt(1 - (sin_air / n_face) ** 2)
            return ((ci - n_face * ct) / (ci + n_face * ct)) ** 2 if pol == 0 else \
                ((ct - n_face * ci) / (ct + n_face * ci)) ** 2
        order = [r(1.48), r(1.48), r(n), r(n)] * layer
        out += 0.5 * (_walk_pile(order, 100_000, rng)[1] if rng is not None else _adding(order))
    return out


@pytest.mark.parametrize("theta", [20.0, 30.0, 37.5, 40.0])
def test_the_look_models_oblique_veil_is_the_faces_at_that_angle(theta):
    """Seen at an angle, the look model's veil and transmittance of layer 8 change as the 32 faces
    in front do at that angle (each polarisation through them, independently), not as a path
    ``d / cos(theta)`` would: at 30 deg inside glass less veil than straight on, at 40 deg more.
    The model's straight-on fit carries its own misfit (a few %), so the test compares each
    term's change with the angle."""
    from fab.absorption import AirlightModel
    from fab.appearance.look import medium_terms

    tile = load_tile("borosilicate-4in")
    model = AirlightModel.from_profile(tile.airlight)
    assert model.oblique is not None
    d = 8 * tile.layer_spacing_mm
    t0, v0 = (float(x[0]) for x in medium_terms(model, d, 0.0))
    t, v = (float(x[0]) for x in medium_terms(model, d, theta))
    T0, T = _oblique_pile(tile, 8, 0.0), _oblique_pile(tile, 8, theta)
    assert t / t0 == pytest.approx(T / T0, rel=0.005)
    assert v / v0 == pytest.approx((1 - T) / (1 - T0), rel=0.005)
    if theta == 30.0:   # the walk of photons agrees; the old path law was 14% off the other way
        walked = _oblique_pile(tile, 8, theta, np.random.default_rng(30))
        assert T == pytest.approx(walked, abs=0.005)
        assert v < v0 < float(medium_terms(model.with_oblique(None), d, theta)[1][0])


def test_a_stack_read_back_gets_the_oblique_law_of_its_tile_record():
    """A stack's tile record says how it is assembled: the law read back from it is the tile's,
    and a record that does not say (older stacks) leaves the path law."""
    from profiles.loader import oblique_law_of_record

    tile = load_tile("borosilicate-4in")
    law = oblique_law_of_record(tile.to_manifest())
    assert law is not None
    np.testing.assert_allclose(law["veil_ratio"], tile.airlight.oblique["veil_ratio"])
    record = tile.to_manifest()
    del record["assembly"]
    assert oblique_law_of_record(record) is None
    assert oblique_law_of_record({**tile.to_manifest(), "refractive_index": "glass"}) is None
    lam = load_tile("borosilicate-4in-laminated")
    assert oblique_law_of_record(lam.to_manifest())["source"] != law["source"]
