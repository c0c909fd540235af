"""Flatbed UV / Direct Jet printers: the print file (TIFF with a white spot channel), layer planning,
the RIP-side checks, and the print-job tile drivers (hot folder and ESC/P2)."""
