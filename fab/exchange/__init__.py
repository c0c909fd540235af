"""File formats: reading meshes, reading and writing stack folders. The only part of ``fab`` that
touches files."""
