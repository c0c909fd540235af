"""Where the real test data lives, and meshes placed at test resolution (imported by tests)."""

from __future__ import annotations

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


def placed(mesh_path: Path, view: str, resolution: int, layers: int = 9, tile: str = "borosilicate-4in"):
    """(mesh in stack mm, Geometry, Placement) for a mesh file on a tile profile."""
    from fab.exchange.mesh_files import load_mesh
    from fab.surface.pipeline import place_surface
    from fab.placement import parse_view
    from profiles import load_tile

    p = place_surface(load_mesh(mesh_path), parse_view(view), load_tile(tile), layers, resolution)
    return p.mesh, p.geometry, p.placement
