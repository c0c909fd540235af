"""Shared test fixtures: where the real data lives, and placed meshes at test resolution."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SHARED_DATA = ROOT.parent / "shared" / "data"
MESHES = SHARED_DATA / "meshes"
EXAMPLE_SPOT = ROOT / "examples" / "spot" / "spot_triangulated.obj"


def shared(*parts: str) -> Path:
    """Path into ../shared/data; skips the test when that folder is not beside the checkout."""
    path = SHARED_DATA.joinpath(*parts)
    if not path.exists():
        pytest.skip(f"{path} not available")
    return path


@pytest.fixture(scope="session")
def spot_path() -> Path:
    return EXAMPLE_SPOT


@pytest.fixture(scope="session")
def bob_path() -> Path:
    return shared("meshes", "bob", "bob_tri.obj")


def placed(mesh_path: Path, view: str, resolution: int, layers: int = 9, tile: str = "borosilicate-4in"):
    """(mesh in stack mm, Geometry, Placement) for a mesh file."""
    from fab.exchange.mesh_files import load_mesh
    from fab.placement import parse_view, place_on_tile
    from fab.projection import Geometry
    from profiles import load_tile

    t = load_tile(tile)
    mesh = load_mesh(mesh_path)
    placement = place_on_tile(mesh.vertices, parse_view(view), t, layers, resolution)
    geometry = Geometry.from_placement(placement, math.radians(t.critical_angle_deg))
    return mesh.transformed(placement.model_to_stack), geometry, placement
