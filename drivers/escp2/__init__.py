"""Epson ESC/P2 raster subset for Epson-engine UV flatbeds: opcode table, encoder, decoder,
render and simulated printer (facts: ``shared/specs/escp2.md``; the white channel byte is
unverified and always comes from the printer profile)."""
