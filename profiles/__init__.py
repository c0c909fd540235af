"""Tile (media) and printer profiles: TOML data shipped in the package plus user overrides.

See ``docs/profiles.md`` for the file formats, :mod:`profiles.loader` (tiles) and
:mod:`profiles.printer_loader` (printers) for the loaders.
"""

from .loader import (SCHEMA_VERSION, Airlight, ProfileError, TileProfile, list_tiles, load_tile,
                     tile_search_path, user_profile_dir)
from .flatbed_loader import FlatbedProfile
from .printer_loader import PrinterProfile, list_printers, load_printer, printer_search_path

__all__ = ["Airlight", "TileProfile", "ProfileError", "SCHEMA_VERSION", "load_tile",
           "list_tiles", "tile_search_path", "user_profile_dir", "PrinterProfile",
           "FlatbedProfile", "load_printer", "list_printers", "printer_search_path"]
