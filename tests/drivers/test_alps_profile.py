"""ALPS printer profiles: what the thermal driver cannot print is refused when the profile loads."""

from __future__ import annotations

import pytest

from profiles import ProfileError, load_printer


def _printer(tmp_path, body: str):
    path = tmp_path / "test-p.toml"
    path.write_text('schema = 1\ninherits = "alps-md5500"\nid = "test-p"\nname = "t"\n' + body)
    return load_printer(path)


def test_more_than_seven_passes_is_refused_when_the_profile_loads(tmp_path):
    with pytest.raises(ProfileError, match="make 8 passes per sheet"):
        _printer(tmp_path, '[ribbons]\nwhite_passes = 4\ncolour = ["cyan", "magenta", "yellow", '
                           '"black"]\n')
    assert _printer(tmp_path, "[ribbons]\nwhite_passes = 4\n").passes_per_tile() == 7
