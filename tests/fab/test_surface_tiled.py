"""The tiled surface pipeline (coarse decisions, fine pixels) against the whole-layer one.

- With a working grid as fine as the print grid, the fine pass must reproduce the whole-layer
  pipeline pixel for pixel (an independent path: the projection, the look choice and the
  correction of whole layers).
- With a coarser working grid, the result must not depend on how the print rows are cut into
  bands or how many worker processes make them: at 2400^2 (the ALPS's 9 tiles) one band of every row is
  the whole-layer path, compared with 256-row bands in two workers.
- The geometry of the tiled stack (cracks, ghosts), judged by the independent renderer, must
  stay that of the whole-layer stack at the same print resolution.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from testdata import placed
from fab.absorption import AirlightModel
from fab.evaluate import score_view
from fab.surface.pipeline import SurfaceOptions, compute_surface_layers
from fab.surface.tiled import MemorySink, Tiling, coarse_factor, compute_surface_tiled, tiling_supports
from profiles import load_tile


def _options(**kw) -> SurfaceOptions:
    return SurfaceOptions(airlight=AirlightModel.from_profile(load_tile("borosilicate-4in").airlight), **kw)


def _tiled(mesh, geometry, options, tiling) -> tuple[np.ndarray, object]:
    sink = MemorySink(len(geometry.z_mm), geometry.height_px, geometry.width_px)
    result = compute_surface_tiled(mesh, geometry, options, sink, tiling)
    return np.stack(sink.images), result


@pytest.mark.parametrize("view, options", [
    ("+x", {}),
    ("+x", {"targets": "uniform", "shadow_correction": False}),
    ("-z", {"absorption": False}),
])
def test_fine_pass_on_the_working_grid_is_the_whole_layer_pipeline(spot_path, view, options):
    mesh, geometry, _ = placed(spot_path, view, 160)
    opts = _options(**options)
    whole = np.stack(compute_surface_layers(mesh, geometry, opts).images)
    tiled, result = _tiled(mesh, geometry, opts, Tiling(working_px=160, band_rows=23, jobs=2))
    assert result.tiling["factor"] == 1 and result.tiling["bands"] == 7
    np.testing.assert_array_equal(tiled, whole)
    assert result.stats["kept_px"] == [int((im[..., 3] > 0).sum()) for im in whole]


def test_bands_and_workers_do_not_change_the_pixels(spot_path):
    mesh, geometry, _ = placed(spot_path, "+x", 450)
    opts = _options()
    one, r1 = _tiled(mesh, geometry, opts, Tiling(working_px=150, band_rows=450, jobs=1))
    many, r2 = _tiled(mesh, geometry, opts, Tiling(working_px=150, band_rows=41, jobs=2))
    assert r1.tiling["factor"] == 3 and r2.tiling["bands"] == 11
    np.testing.assert_array_equal(many, one)
    assert json.dumps(r1.notes, sort_keys=True) == json.dumps(r2.notes, sort_keys=True)


@pytest.mark.slow
def test_alps_stack_at_2400_px_is_the_same_in_bands_as_whole(spot_path):
    """The issue's check: identical, or within one 8-bit level on 99.9% of pixels."""
    mesh, geometry, _ = placed(spot_path, "+x", 2400)
    opts = _options()
    whole, _ = _tiled(mesh, geometry, opts, Tiling(band_rows=2400, jobs=1))
    banded, result = _tiled(mesh, geometry, opts, Tiling(band_rows=256, jobs=2))
    assert result.tiling["factor"] == coarse_factor(2400, 2400, 1024) == 3
    diff = np.abs(banded.astype(int) - whole.astype(int)).max(axis=-1)
    assert (diff <= 1).mean() >= 0.999
    np.testing.assert_array_equal(banded, whole)


def test_tiled_geometry_is_that_of_the_whole_layers(spot_path):
    """Cracks and ghosts from oblique views (independent renderer) at a print grid twice the
    working grid stay within a small margin of the whole-layer stack's."""
    mesh, geometry, _ = placed(spot_path, "+x", 400)
    opts = _options(shadow_correction=False, absorption=False)
    whole = np.stack(compute_surface_layers(mesh, geometry, opts).images).astype(np.float32) / 255
    tiled, _ = _tiled(mesh, geometry, opts, Tiling(working_px=200, band_rows=64, jobs=2))
    tiled = tiled.astype(np.float32) / 255
    for theta, phi in ((0, 0), (30, 0), (30, 180), (40, 90), (40, 270)):
        a = score_view(whole, geometry.z_mm, geometry.pixel_pitch_mm, mesh, theta, phi)[0]
        b = score_view(tiled, geometry.z_mm, geometry.pixel_pitch_mm, mesh, theta, phi)[0]
        assert b.crack_fraction <= max(1.2 * a.crack_fraction, a.crack_fraction + 0.002), (theta, phi)
        assert b.ghost_fraction <= max(1.2 * a.ghost_fraction, a.ghost_fraction + 0.002), (theta, phi)
        assert b.delta_e_mean <= a.delta_e_mean + 1.0, (theta, phi)


def test_what_the_tiled_pipeline_does_not_make_is_refused(spot_path):
    mesh, geometry, _ = placed(spot_path, "+x", 64)
    for kw, why in (({"method": "nearest"}, "nearest"), ({"corrections": "paper"}, "paper"),
                    ({"optimise": "views"}, "optimise")):
        opts = _options(**kw)
        assert why in tiling_supports(opts)
        with pytest.raises(ValueError, match="whole-layer pipeline"):
            _tiled(mesh, geometry, opts, Tiling())
    for bad in (0, -1, 1.5, True):
        with pytest.raises(ValueError, match="positive whole number"):
            Tiling(jobs=bad)


def test_lit_window_is_the_rows_of_the_layer():
    from fab.appearance.lit import lit_fraction

    rng = np.random.default_rng(3)
    alpha = (rng.random((4, 90, 70)) > 0.5).astype(np.float32)
    lit = lit_fraction(alpha, np.arange(4) * 2.0, 0.2, np.radians(40)).with_fill(0.15)
    for k in range(4):
        full = lit.layer(k)
        for r0, r1 in ((0, 13), (13, 90), (40, 41)):
            np.testing.assert_array_equal(lit.window(k, r0, r1), full[r0:r1])


def test_the_workers_run_with_one_blas_thread_and_the_callers_environment_is_kept(monkeypatch):
    """The band workers' BLAS is single-threaded (its threads in every worker oversubscribed the
    cores), and the caller's own variables come back as they were."""
    import os

    from fab.surface.tiled import _band_pool

    monkeypatch.setenv("OMP_NUM_THREADS", "3")
    monkeypatch.delenv("OPENBLAS_NUM_THREADS", raising=False)
    pool, kind = _band_pool(2)
    try:
        assert kind == "processes"
        seen = pool.submit(os.getenv, "OPENBLAS_NUM_THREADS").result()
        assert seen == "1" and pool.submit(os.getenv, "OMP_NUM_THREADS").result() == "1"
    finally:
        pool.shutdown()
    assert os.environ["OMP_NUM_THREADS"] == "3" and "OPENBLAS_NUM_THREADS" not in os.environ
