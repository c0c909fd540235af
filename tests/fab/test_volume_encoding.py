"""Volume layer images: transmittance <-> RGBA, checked against PIL's own compositing."""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from fab.volume.encoding import (optical_density_to_rgba, rgba_to_transmittance,
                                 transmittance_to_rgba)


def _srgb(linear):
    linear = np.asarray(linear, np.float64)
    return np.where(linear <= 0.0031308, 12.92 * linear, 1.055 * linear ** (1 / 2.4) - 0.055)


def _random_transmittance(seed=3, shape=(64, 48, 3)):
    rng = np.random.default_rng(seed)
    t = rng.uniform(0.0, 1.0, shape) ** 2
    t[:8] = 1.0                       # clear glass
    t[8:12] = rng.uniform(0.0, 1.0, (4, shape[1], 1))   # neutral greys
    return t


def test_the_image_over_white_is_the_transmittance():
    """PIL composites the layer over a white backlight: the result is sRGB(T) to one step."""
    t = _random_transmittance()
    rgba = transmittance_to_rgba(t)
    white = Image.new("RGBA", (t.shape[1], t.shape[0]), (255, 255, 255, 255))
    seen = np.asarray(Image.alpha_composite(white, Image.fromarray(rgba, "RGBA")))[..., :3]
    assert np.abs(seen.astype(float) - _srgb(t) * 255).max() <= 1.6


def test_clear_pixels_have_no_ink_and_dark_ones_full_alpha():
    t = _random_transmittance()
    t[20, :5] = 0.0
    rgba = transmittance_to_rgba(t)
    assert np.all(rgba[:8, :, 3] == 0)
    assert np.all(rgba[20, :5, 3] == 255) and np.all(rgba[20, :5, :3] == 0)
    # alpha is set by the darkest channel
    expect = np.rint((1 - _srgb(t).min(axis=-1)) * 255)
    assert np.abs(rgba[..., 3].astype(float) - expect).max() <= 1


def test_decoding_inverts_encoding_to_within_an_8_bit_step():
    t = _random_transmittance(seed=11)
    back = rgba_to_transmittance(transmittance_to_rgba(t))
    assert back.dtype == np.float32 and back.shape == t.shape
    assert np.abs(_srgb(back) - _srgb(t)).max() <= 1.6 / 255


def test_optical_density_encodes_ten_to_the_minus_od():
    rng = np.random.default_rng(5)
    od = rng.uniform(0.0, 2.5, (40, 30, 3))
    od[0] = 0.0
    via_od = rgba_to_transmittance(optical_density_to_rgba(od))
    assert np.abs(_srgb(via_od) - _srgb(10.0 ** -od)).max() <= 1.6 / 255
    assert np.all(optical_density_to_rgba(od)[0, :, 3] == 0)
    assert np.all(optical_density_to_rgba(np.full((2, 2, 3), 9.0))[..., 3] == 255)


# --- absorbance kept: the stack's layers against the float projection -------------------------

EMRI = Path(__file__).resolve().parents[2] / "examples" / "emri" / "emri_small.dcm"
MNI = (Path(__file__).resolve().parents[3] / "shared" / "data" / "volumes" / "mni152"
       / "mni_icbm152_t1_tal_nlin_sym_09a_converted.nii.gz")


def _float_layers(path: Path, preset: str, resolution: int = 192, layers: int = 17) -> np.ndarray:
    """(L, H, W, 3) float64 optical density of each layer as the projection makes it (clipped
    as compute clips it), before any encoding."""
    from fab.exchange.volumes import load_volume
    from fab.placement import parse_view
    from fab.volume.pipeline import VolumeOptions, prepare_volume
    from fab.volume.resample import iter_projected_layers, layer_weights, pixel_weights
    from fab.volume.transfer import load_transfer
    from profiles import load_tile

    volume = load_volume(path)
    options = VolumeOptions(layers=layers, resolution_px=resolution)
    prepared = prepare_volume(volume.data, volume.index_to_world, load_transfer(preset),
                              parse_view("+z", up="z"), load_tile("acrylic-100mm"), options)
    p = prepared.placement
    wx = pixel_weights(p.centres_mm("x"), p.voxel_size_mm[0], p.width_px, p.pixel_pitch_mm)
    wy = pixel_weights(p.centres_mm("y"), p.voxel_size_mm[1], p.height_px, p.pixel_pitch_mm)
    wz = layer_weights(*p.slab_bounds_mm(), p.z_mm)
    stream = iter_projected_layers(prepared.mu, p.grid.spacing_src_mm[0], wz, wy, wx)
    return np.stack([np.minimum(next(stream), options.max_layer_od).astype(np.float64)
                     for _ in range(layers)])


def _decoded_od(rgba: np.ndarray) -> np.ndarray:
    """Optical density read back from the layer PNG's bytes by the manifest's own rule
    (t = 1 - alpha (1 - rgb), sRGB-decoded), with PIL and the sRGB formula: no project code."""
    buf = io.BytesIO()
    Image.fromarray(rgba, "RGBA").save(buf, format="PNG")
    back = np.asarray(Image.open(io.BytesIO(buf.getvalue())).convert("RGBA"), np.float64) / 255
    t = 1.0 - back[..., 3:] * (1.0 - back[..., :3])
    linear = np.where(t <= 0.04045, t / 12.92, ((t + 0.055) / 1.055) ** 2.4)
    return -np.log10(np.maximum(linear, 1e-12))


@pytest.mark.parametrize("path,preset", [(EMRI, "grey"), (EMRI, "mri-brain"), (MNI, "mri-brain"),
                                         (MNI, "grey")])
def test_the_layers_keep_the_projections_absorbance(path, preset):
    """Total OD within 0.05 % of the float projection; per pixel (every layer pixel and channel
    absorbing at least 1 % of the light, and every straight-on ray) p95 within 0.5 %. With alpha
    rounded to nearest the darkest channel could not reach its value: 0.4-4.5 % of the total and
    up to 100 % of faint pixels were lost."""
    if not path.exists():
        pytest.skip(f"{path} not available")
    od = _float_layers(path, preset)
    back = np.stack([_decoded_od(optical_density_to_rgba(layer.astype(np.float32)))
                     for layer in od])
    assert abs(back.sum() / od.sum() - 1.0) < 5e-4
    seen = od > -np.log10(0.99)
    assert seen.mean() > 0.05
    assert np.percentile(np.abs(back[seen] - od[seen]) / od[seen], 95) < 5e-3
    ray, ray_back = od.sum(axis=0), back.sum(axis=0)
    hit = ray > -np.log10(0.99)
    assert np.percentile(np.abs(ray_back[hit] - ray[hit]) / ray[hit], 95) < 5e-3
