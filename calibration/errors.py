"""Errors shared by the calibration modules (kept apart so that no two modules import each other)."""

from __future__ import annotations

__all__ = ["ScanError"]


class ScanError(ValueError):
    """A scan cannot be used; the message names the file and the problem."""
