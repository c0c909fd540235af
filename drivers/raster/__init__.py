"""Printer-independent rasterisation: colour separation into ink coverage, halftoning to dot
planes, and placing a layer on the printer's sheet (registration marks, mirror, choke)."""
