"""Session fixtures shared by every test folder (helpers live in tests/testdata.py)."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))  # make tests/testdata.py importable

from testdata import EXAMPLE_SPOT, shared  # noqa: E402


@pytest.fixture(scope="session")
def spot_path() -> Path:
    return EXAMPLE_SPOT


@pytest.fixture(scope="session")
def bob_path() -> Path:
    return shared("meshes", "bob", "bob_tri.obj")
