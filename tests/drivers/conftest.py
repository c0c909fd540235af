"""Fixtures of the driver tests: the tiny profiles and 5-tile Spot stack of the print-job tests."""

from __future__ import annotations

import pytest

from jobs_testing import tile_job_sha256, write_tiny_profiles


@pytest.fixture(scope="session")
def tiny_profiles(tmp_path_factory):
    """(printer .toml, tile .toml) of the tiny test printer and tile."""
    return write_tiny_profiles(tmp_path_factory.mktemp("profiles"))


@pytest.fixture(scope="session")
def tiny_stack(tmp_path_factory, tiny_profiles, spot_path):
    """Spot computed as 5 layers of 64 px on the 20 mm tiny tile: the 5-tile job of the tests."""
    from commands import main

    out = tmp_path_factory.mktemp("tiny-stack") / "spot"
    assert main(["compute", str(spot_path), "--out", str(out), "--layers", "5", "--resolution",
                 "64", "--tile", str(tiny_profiles[1]), "--quiet"]) == 0
    return out


@pytest.fixture(scope="session")
def tiny_job_sha(tiny_stack, tiny_profiles):
    """sha256 of each of the 5 tiles' job bytes."""
    return tile_job_sha256(tiny_stack, *tiny_profiles)
