"""Which TileDriver prints for which printer profile: the one place that knows every kind.

The base classes and the thermal driver live in :mod:`drivers.jobs.tile_driver`; the flatbed
drivers in :mod:`drivers.flatbed.tile_driver` build on them. Keeping the choice here, above both,
means neither of those modules imports the other's.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from drivers.jobs.tile_driver import AlpsTileDriver, TileDriver, printer_for_stack

__all__ = ["TILE_DRIVERS", "make_tile_driver"]


def _flatbed(printer: Any, tile: Any, stack: Any, device_uri: str, **options) -> TileDriver:
    from drivers.flatbed.tile_driver import make_flatbed_driver

    return make_flatbed_driver(printer, tile, stack, device_uri, **options)


#: Printer profile ``driver`` key -> TileDriver factory (class or function).
TILE_DRIVERS: dict[str, Callable[..., TileDriver]] = {"alps-rgl": AlpsTileDriver,
                                                      "flatbed": _flatbed}


def make_tile_driver(printer: Any, tile: Any, stack: Any, device_uri: str, **options) -> TileDriver:
    """The TileDriver for ``printer.driver`` (ValueError naming the known ones, or when the
    printer cannot print this kind of stack: :func:`drivers.jobs.tile_driver.printer_for_stack`)."""
    key = getattr(printer, "driver", "alps-rgl")
    if key not in TILE_DRIVERS:
        raise ValueError(f"printer {printer.id}: no print-job driver for {key!r} (known: "
                         f"{', '.join(sorted(TILE_DRIVERS))})")
    printer = printer_for_stack(printer, stack)
    return TILE_DRIVERS[key](printer, tile, stack, device_uri, **options)
