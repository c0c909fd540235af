"""Tile (media) profiles: TOML data shipped in the package plus user overrides.

See ``docs/profiles.md`` for the file format and :mod:`profiles.loader` for the loader.
"""

from .loader import (SCHEMA_VERSION, Airlight, ProfileError, TileProfile, list_tiles, load_tile,
                     tile_search_path, user_profile_dir)

__all__ = ["Airlight", "TileProfile", "ProfileError", "SCHEMA_VERSION", "load_tile",
           "list_tiles", "tile_search_path", "user_profile_dir"]
