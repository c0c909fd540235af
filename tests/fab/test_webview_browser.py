"""The 3D preview page in a real headless Chromium, against the Python renderers of the same view.

The page reads its view from the URL; with ``face=1&ui=0`` it draws the front face one stack
pixel per screen pixel, which is the projection of ``fab.evaluate`` and ``fab.appearance``, so a
screenshot compares pixel for pixel with ``composite_stack`` (printed colours), ``render_look``
(the look through the medium, fed the same lit fraction the page carries), ``render_mesh`` and
``backlit_view`` (volumes). Needs Debian's ``chromium`` (``.ci/run`` installs it); skipped when
no Chromium is found.
"""

from __future__ import annotations

import http.server
import math
import os
import shutil
import subprocess
import threading
from pathlib import Path

import numpy as np
import pytest
from PIL import Image
from scipy import ndimage

CHROMIUM = os.environ.get("MULTILAYER_CHROMIUM") or shutil.which("chromium") or shutil.which("chromium-browser")
if CHROMIUM is None and os.environ.get("MULTILAYER_REQUIRE_BROWSER"):
    raise RuntimeError("MULTILAYER_REQUIRE_BROWSER is set but no chromium is on PATH")
pytestmark = pytest.mark.skipif(CHROMIUM is None, reason="no chromium on PATH (.ci/run installs Debian's)")

FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync",
         "--force-device-scale-factor=1", "--hide-scrollbars", "--mute-audio"]


def chromium(tmp: Path, *args: str, timeout: float = 120) -> subprocess.CompletedProcess:
    profile = tmp / "chromium-profile"
    profile.mkdir(exist_ok=True)
    return subprocess.run([CHROMIUM, *FLAGS, f"--user-data-dir={profile}", *args],
                          capture_output=True, text=True, timeout=timeout)


def screenshot(tmp: Path, page: Path, fragment: str, size: tuple[int, int]) -> np.ndarray:
    """(H, W, 3) uint8 screenshot of ``page#fragment`` in a window of ``size`` (w, h)."""
    out = tmp / f"shot_{abs(hash(fragment))}.png"
    result = chromium(tmp, f"--window-size={size[0]},{size[1]}", f"--screenshot={out}",
                      f"{page.resolve().as_uri()}#{fragment}")
    assert out.is_file(), result.stderr[-2000:]
    with Image.open(out) as im:
        return np.asarray(im.convert("RGB"))[: size[1], : size[0]]


def dom_root(tmp: Path, url: str) -> str:
    """The page's root element as the browser has it after the load event."""
    result = chromium(tmp, "--dump-dom", url)
    start = result.stdout.find("<html")
    return result.stdout[start: result.stdout.find(">", start) + 1]


@pytest.fixture(scope="module")
def spot_page(tmp_path_factory, spot_path):
    """A real stack (Spot, 9 layers, 256 px), its page with the mesh, and what the page embeds."""
    from commands import main
    from commands.preview_html import page_stack
    from fab.evaluate import mesh_in_stack_coordinates
    from fab.exchange.mesh_files import load_mesh
    from fab.exchange.stack_folder import read_stack
    from fab.webview.page import build_page

    tmp = tmp_path_factory.mktemp("webview")
    folder = tmp / "spot"
    assert main(["compute", str(spot_path), "--out", str(folder), "--layers", "9", "--resolution", "256",
                 "--view", "+x", "--quiet"]) == 0
    stack = read_stack(folder)
    mesh = mesh_in_stack_coordinates(stack, load_mesh(spot_path))
    ps = page_stack(stack)
    page = tmp / "page" / "stack.html"
    page.parent.mkdir()
    page.write_text(build_page(ps, mesh), encoding="utf-8")
    return tmp, page, ps, mesh


VIEWS = [(0.0, 0.0), (30.0, 0.0), (40.0, 90.0), (35.0, 225.0)]


def _srgb_linear(u8):
    from fab.colour import srgb_to_linear

    return srgb_to_linear(np.asarray(u8, np.float32) / 255.0)


def _mean_de(a_u8, b_srgb, mask):
    from fab.colour import delta_e_2000

    return float(np.mean(delta_e_2000(np.asarray(a_u8, np.float64)[mask] / 255.0, np.asarray(b_srgb)[mask])))


def _silhouettes_agree(a: np.ndarray, b: np.ndarray, px: int = 2) -> bool:
    disc = ndimage.generate_binary_structure(2, 1)
    grow = lambda m: ndimage.binary_dilation(m, disc, iterations=px)  # noqa: E731
    return bool(np.all(a <= grow(b)) and np.all(b <= grow(a)))


@pytest.mark.slow
@pytest.mark.parametrize("theta, phi", VIEWS)
def test_page_draws_the_stack_as_the_python_renderers_do(spot_page, theta, phi):
    from fab.appearance.look import render_look
    from fab.colour import linear_to_srgb
    from fab.evaluate import composite_stack

    tmp, page, ps, _ = spot_page
    h, w = ps.layers[0].shape[:2]
    rgba = np.stack(ps.layers)
    base = f"theta={theta}&phi={phi}&face=1&ui=0"
    # silhouette: the page's coverage against composite_stack's
    cover = screenshot(tmp, page, base + "&mode=coverage", (w, h))[..., 0] > 127
    ref = composite_stack(rgba, ps.z_mm, ps.pitch_mm, theta, phi)
    assert cover.sum() > 2000
    assert _silhouettes_agree(cover, ref[..., 3] >= 0.5)
    both = cover & (ref[..., 3] >= 0.999)
    # printed colours
    printed = screenshot(tmp, page, base + "&mode=printed", (w, h))
    assert _mean_de(printed, ref[..., :3], both) < 2.0
    # the look through the medium, fed the lit fraction the page carries (8-bit, bilinear)
    from fab.absorption import AirlightModel
    from fab.appearance.lit import LitFraction

    lit8 = np.rint(ps.lit * 255) / 255
    lit = LitFraction(lit8.astype(np.float32), (h, w), 0).resampled()
    colour = _srgb_linear(rgba[..., :3])
    alpha = rgba[..., 3] / 255.0
    from fab.absorption import ObliqueLaw

    assert ps.airlight["oblique"] is not None   # the tile's faces, carried to the page
    model = AirlightModel(*(np.asarray(ps.airlight[k]) for k in ("A", "sigma_per_mm", "beta_per_mm")),
                          ObliqueLaw.from_record(ps.airlight["oblique"]))
    look_ref, coverage = render_look(colour, alpha, lit, ps.z_mm, ps.pitch_mm, theta, phi, model)
    look = screenshot(tmp, page, base + "&mode=look", (w, h))
    assert _mean_de(look, linear_to_srgb(look_ref), cover & (coverage >= 0.999)) < 2.0


@pytest.mark.slow
@pytest.mark.parametrize("theta, phi", VIEWS[1:3])
def test_page_draws_the_mesh_as_the_judge_sees_it(spot_page, theta, phi):
    from fab.evaluate import render_mesh

    tmp, page, ps, mesh = spot_page
    h, w = ps.layers[0].shape[:2]
    shot = screenshot(tmp, page, f"theta={theta}&phi={phi}&face=1&ui=0&mesh=only", (w, h))
    ref, covered = render_mesh(mesh, h, w, ps.pitch_mm, float(ps.z_mm[0]), theta, phi)
    drawn = shot.max(axis=2) > 0
    assert _silhouettes_agree(drawn, covered)
    inner = ndimage.binary_erosion(covered & drawn, iterations=1)
    assert _mean_de(shot, ref, inner) < 2.0


@pytest.mark.slow
def test_page_opens_without_errors_and_reports_ready(spot_page):
    tmp, page, _, _ = spot_page
    root = dom_root(tmp, page.resolve().as_uri() + "#theta=30&phi=90&mesh=1&overlay=1")
    assert 'data-state="ready"' in root and 'data-errors=""' in root


@pytest.mark.slow
def test_page_makes_no_network_request(spot_page):
    """Served from a folder holding only the page, the page asks the server for nothing else."""
    tmp, page, _, _ = spot_page
    folder = tmp / "served"
    folder.mkdir(exist_ok=True)
    shutil.copy(page, folder / "stack.html")
    asked = []

    class Handler(http.server.SimpleHTTPRequestHandler):
        def __init__(self, *a, **k):
            super().__init__(*a, directory=str(folder), **k)

        def log_message(self, fmt, *args):
            asked.append(self.path)

    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Handler)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        url = f"http://127.0.0.1:{server.server_address[1]}/stack.html#theta=30&phi=0&mesh=1"
        root = dom_root(tmp, url)
    finally:
        server.shutdown()
    assert 'data-state="ready"' in root
    assert [p for p in asked if p != "/favicon.ico"] == ["/stack.html"], asked
    text = page.read_text(encoding="utf-8")
    assert "http://" not in text and "https://" not in text


@pytest.mark.slow
def test_volume_page_is_backlit_like_the_python_renderer(tmp_path):
    from commands import main
    from commands.preview_html import write_stack_page
    from fab.colour import linear_to_srgb
    from fab.exchange.stack_folder import read_stack
    from fab.volume.render import backlit_view
    from testdata import ROOT

    folder = tmp_path / "emri"
    assert main(["compute", str(ROOT / "examples" / "emri" / "emri_small.dcm"), "--layers", "10",
                 "--resolution", "160", "--out", str(folder), "--quiet"]) == 0
    stack = read_stack(folder)
    page = write_stack_page(stack, tmp_path)
    h, w = stack.height_px, stack.width_px
    for theta, phi in [(0.0, 0.0), (30.0, 90.0)]:
        shot = screenshot(tmp_path, page, f"theta={theta}&phi={phi}&face=1&ui=0", (w, h))
        ref = linear_to_srgb(backlit_view(stack.images, stack.z_mm, stack.pixel_pitch_mm, theta, phi))
        absorbs = ref.min(axis=2) < 0.98
        assert absorbs.sum() > 500
        assert _mean_de(shot, ref, np.ones((h, w), bool)) < 2.0


@pytest.mark.slow
def test_dragging_turns_the_stack_within_its_viewing_cone(spot_page):
    """Pointer events on the canvas (as a mouse or a finger sends them) turn the view; a drag far
    past the edge of the cone stops at it; the outside angle follows Snell's law."""
    import re

    tmp, page, ps, _ = spot_page
    n = ps.tile["refractive_index"]
    seen = {}
    for drag in ("-150,0", "0,120", "-5000,0"):
        root = dom_root(tmp, page.resolve().as_uri() + f"#theta=0&phi=0&selftest=drag:{drag}")
        match = re.search(r'data-view="([-\d.]+),([-\d.]+),([-\d.]+)"', root)
        assert match, root
        seen[drag] = tuple(float(v) for v in match.groups())
    theta, phi, out = seen["-150,0"]
    assert 5.0 < theta <= ps.theta_max_deg and abs(phi) < 1e-6  # dragging left looks from +x
    assert math.sin(math.radians(out)) == pytest.approx(n * math.sin(math.radians(theta)), abs=1e-3)
    assert seen["0,120"][1] == pytest.approx(270.0)  # dragging down looks from -y (above)
    far = seen["-5000,0"]
    assert far[0] == pytest.approx(min(ps.theta_max_deg, math.degrees(math.asin(math.sin(math.radians(85)) / n))),
                                   abs=0.05)
    assert far[0] > theta
