"""Printing volume stacks: flatbeds print the transmittance with no white; thermal is refused."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy import ndimage

from drivers.jobs.tile_driver import printer_for_stack
from commands import main
from fab.exchange.stack_folder import read_stack
from flatbed_testing import blocks, tiff_facts, write_flatbed_profile
from profiles import load_printer


@pytest.fixture(scope="module")
def volume_stack(tmp_path_factory, tiny_profiles):
    """A smooth blob as 3 volume layers of 48 px on the 20 mm tiny tile."""
    folder = tmp_path_factory.mktemp("volume")
    rng = np.random.default_rng(1)
    data = ndimage.gaussian_filter(rng.uniform(0, 1, (16, 16, 16)), 3.0).astype(np.float32)
    np.savez(folder / "blob.npz", data=data, spacing_mm=np.array([1.0, 1.0, 1.0]))
    out = folder / "stack"
    assert main(["compute", str(folder / "blob.npz"), "--out", str(out), "--layers", "3",
                 "--resolution", "48", "--tile", str(tiny_profiles[1]), "--transfer", "grey",
                 "--peak-od", "2.5", "--quiet"]) == 0
    return out


def test_flatbed_prints_each_volume_layer_as_its_transmittance_without_white(
        tmp_path, capsys, volume_stack, tiny_profiles):
    printer = write_flatbed_profile(tmp_path / "printers", mode="under", timeout=1.5)
    rip = tmp_path / "rip"
    code = main(["print", str(volume_stack), "--printer", str(printer), "--tile",
                 str(tiny_profiles[1]), "--device", f"sim://rip?out={rip}", "--jobs-dir",
                 str(tmp_path / "jobs"), "--yes", "--json"])
    out = capsys.readouterr()
    assert code == 0, out.err
    assert json.loads(out.out)["outcome"] == "done"
    stack = read_stack(volume_stack)
    tiffs = sorted((rip / "hotfolder" / "success").glob("*.tif"))
    assert len(tiffs) == 3
    rows = cols = int(round(20.0 / 25.4 * 360))
    for k, path in enumerate(tiffs):
        facts = tiff_facts(path)
        assert facts["names"] == [] and facts["samples"] == 3      # no white spot channel
        image = stack.images[k].astype(float) / 255.0
        over_white = 1.0 - image[..., 3:] * (1.0 - image[..., :3])  # what the tile transmits
        expected = np.stack([blocks(over_white[..., c], rows, cols, stack.pixel_pitch_mm, 360)
                             for c in range(3)], axis=-1)
        printed = facts["array"][..., :3] / 65535.0
        assert np.abs(printed - expected).mean() < 0.01            # bilinear vs nearest sampling
        assert np.abs(printed - expected).max() < 0.06
        assert printed.min() < 0.9                                  # the layer has ink on it


def test_thermal_transfer_printer_refuses_a_volume_stack(tmp_path, capsys, volume_stack,
                                                          tiny_profiles):
    code = main(["print", str(volume_stack), "--printer", str(tiny_profiles[0]), "--tile",
                 str(tiny_profiles[1]), "--device", "sim://md5500", "--jobs-dir",
                 str(tmp_path / "jobs"), "--yes"])
    err = capsys.readouterr().err
    assert code == 2
    assert "volume" in err and "semi-transparent" in err and "flatbed" in err


def test_printer_for_stack_turns_white_off_only_for_volumes():
    printer = load_printer("dcs-directjet-1309")
    assert printer.white_mode != "none"
    volume = type("S", (), {"kind": "volume"})()
    surface = type("S", (), {"kind": "surface"})()
    assert printer_for_stack(printer, volume).white_mode == "none"
    assert printer_for_stack(printer, surface) is printer
    with pytest.raises(ValueError, match="semi-transparent"):
        printer_for_stack(load_printer("alps-md5500"), volume)


def test_dry_run_assembles_the_printed_tiles_backlit(tmp_path, capsys, volume_stack,
                                                     tiny_profiles):
    """The dry run's assembled view of a volume stack is the product of the printed tiles'
    transmittances: straight on it is the stack's own backlit view."""
    from PIL import Image

    from fab.colour import linear_to_srgb
    from fab.volume.render import backlit_view

    printer = write_flatbed_profile(tmp_path / "printers", mode="under", timeout=5.0)
    jobs = tmp_path / "jobs"
    code = main(["print", str(volume_stack), "--printer", str(printer), "--tile",
                 str(tiny_profiles[1]), "--dry-run", "--yes", "--json", "--jobs-dir", str(jobs)])
    out = capsys.readouterr()
    assert code == 0, out.err
    [folder] = [p for p in jobs.iterdir() if p.is_dir()]
    seen = np.asarray(Image.open(folder / "dry-run" / "assembled_t00_p000.png"), float) / 255.0
    stack = read_stack(volume_stack)
    expected = linear_to_srgb(backlit_view(stack.images, stack.z_mm, stack.pixel_pitch_mm, 0, 0))
    assert seen.shape == expected.shape
    assert np.abs(seen - expected).mean() < 0.01
    assert expected.min() < 0.8                       # the stack does absorb


def test_print_layer_refuses_a_volume_stack(capsys, volume_stack, tiny_profiles):
    code = main(["print-layer", str(volume_stack), "--layer", "0", "--printer",
                 str(tiny_profiles[0]), "--device", "sim://md5500"])
    err = capsys.readouterr().err
    assert code == 2 and "semi-transparent" in err
