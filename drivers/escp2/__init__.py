"""Epson ESC/P2 raster subset for Epson-engine UV flatbeds: opcode table, encoder, decoder,
render, simulated printer and the white-byte caveats (facts: ``shared/specs/escp2.md``; the
decoder also reads what other drivers such as Gutenprint send; the white channel byte is
unverified and always comes from the printer profile, see :mod:`drivers.escp2.white`)."""
