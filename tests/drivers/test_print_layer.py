"""Printing layers through the driver on its own: ``multilayer print-layer`` and ``send_job``.

A 9-layer Spot stack from the surface pipeline, planned with the shipped ALPS MD-5500 profile,
encodes to 9 jobs that the simulated printer (speaking the USB packet link) accepts and prints;
file:// writes bytes the independent decoder reads back to the planned planes; faults end in a
clear message within their deadline.
"""

from __future__ import annotations

import time

import numpy as np
import pytest
from scipy import ndimage

from drivers.alps.decoder import decode_job
from drivers.alps.plan import plan_layer
from drivers.alps.send import send_job
from drivers.alps.simulator import SimulatedAlps
from commands import main
from fab.exchange.stack_folder import read_stack
from profiles import load_printer, load_tile


@pytest.fixture(scope="module")
def stack_dir(tmp_path_factory, spot_path):
    out = tmp_path_factory.mktemp("print") / "spot"
    assert main(["compute", str(spot_path), "--out", str(out), "--layers", "9", "--resolution", "128",
                 "--view", "+x", "--quiet"]) == 0
    return out


def test_a_nine_layer_stack_prints_as_nine_jobs_on_the_simulator(stack_dir):
    stack = read_stack(stack_dir)
    printer, tile = load_printer("alps-md5500"), load_tile(stack.tile["id"])
    sim = SimulatedAlps(render_dpi=100)
    for k, image in enumerate(stack.images):
        plan = plan_layer(image, stack.pixel_pitch_mm, printer, tile, k)
        data = plan.encode()
        outcome = send_job("sim://alps-md5500", data, printer, inks=[p.ink for p in plan.job.passes],
                           tile_id=tile.id, timeout_s=2, print_timeout_s=5, poll_s=0.01, simulator=sim)
        assert outcome.printed and outcome.bytes_sent == len(data)
    assert len(sim.printed) == 9 and not sim.rejected and not sim.failed
    for record in sim.printed:  # the passes as the simulator decoded them (it keeps the planes of the last two)
        inks = record.inks
        assert inks[0] == "white" and inks[1:] == list(printer.colour_inks)
    assert [p.ink for p in sim.printed[-1].decoded.passes] == sim.printed[-1].inks


def test_file_device_writes_a_job_the_decoder_reads_back(stack_dir, tmp_path):
    job = tmp_path / "layer3.rgl"
    assert main(["print-layer", str(stack_dir), "--layer", "3", "--device", f"file://{job}", "--quiet"]) == 0
    stack = read_stack(stack_dir)
    plan = plan_layer(stack.images[3], stack.pixel_pitch_mm, load_printer("alps-md5500"),
                      load_tile(stack.tile["id"]), 3)
    decoded = decode_job(job.read_bytes())
    for p in decoded.passes:
        expected = plan.planes[p.ink]
        np.testing.assert_array_equal(p.plane[: expected.shape[0], : expected.shape[1]], expected)
        assert not p.plane[expected.shape[0]:].any()


def test_print_layer_on_the_simulator_writes_its_picture(stack_dir, tmp_path, capsys):
    out = tmp_path / "sim"
    code = main(["print-layer", str(stack_dir), "--layer", "2", "--quiet",
                 "--device", f"sim://alps-md5500?out={out}&render_dpi=75&polls_per_pass=1"])
    assert code == 0
    assert "printed" in capsys.readouterr().out
    assert sorted(p.suffix for p in out.iterdir()) == [".jsonl", ".png", ".png"]   # + the ledger


def test_print_a_png_layer(tmp_path):
    from PIL import Image

    rgba = np.zeros((64, 64, 4), np.uint8)
    rgba[16:48, 16:48] = (200, 40, 40, 255)
    Image.fromarray(rgba).save(tmp_path / "square.png")
    job = tmp_path / "square.rgl"
    assert main(["print-layer", str(tmp_path / "square.png"), "--tile", "borosilicate-4in",
                 "--device", f"file://{job}", "--quiet"]) == 0
    decoded = decode_job(job.read_bytes())
    white = next(p.plane for p in decoded.passes if p.ink == "white")
    # the square covers the middle half of a 4 in tile: 1200 x 1200 dots at 600 dpi, less the
    # 2-dot choke on every side; the registration marks are separate small components
    labels, n = ndimage.label(white)
    sizes = np.bincount(labels.ravel())[1:]
    assert sizes.max() == pytest.approx((1200 - 2 * 2) ** 2, rel=0.01)


@pytest.mark.parametrize("args,message", [
    (["STACK", "--layer", "9"], "out of range"),
    (["missing-folder"], "missing-folder"),
    (["STACK", "--printer", "no-such-printer"], "no-such-printer"),
    (["STACK", "--device", "carrier-pigeon://x"], "carrier-pigeon"),
    (["STACK", "--tile", "acrylic-100mm"], "acrylic-100mm"),
])
def test_bad_input_exits_2(stack_dir, capsys, args, message):
    args = [str(stack_dir) if a == "STACK" else a for a in args]
    assert main(["print-layer", *args, "--quiet"]) == 2
    assert message in capsys.readouterr().err


def test_a_printer_that_stops_answering_fails_within_its_deadline(stack_dir, capsys):
    start = time.monotonic()
    code = main(["print-layer", str(stack_dir), "--layer", "1", "--timeout", "0.3", "--quiet",
                 "--device", "sim://alps-md5500?fault=no_answer_after_misfeed&after=1"])
    assert code == 1
    assert time.monotonic() - start < 5
    err = capsys.readouterr().err
    assert "power" in err.lower()


def test_a_missing_ribbon_is_named_before_anything_is_sent(stack_dir, capsys):
    code = main(["print-layer", str(stack_dir), "--layer", "1", "--quiet",
                 "--device", "sim://alps-md5500?cassettes=cyan,magenta,yellow,black"])
    assert code == 1
    assert "white" in capsys.readouterr().err
