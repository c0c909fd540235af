"""The interactive 3D preview: one self-contained HTML page that shows a stack in the browser.

Everything the page shows is embedded in it: the layer images (PNG data URIs), the lit fraction
of every layer (for the look through the medium), the mesh (base64 arrays and its textures) and
the WebGL2 viewer (``viewer.js``, inline). It makes no network request and works from disk.
Pure: arrays in, a string out; :mod:`commands.preview_html` writes the file.

The page reads its view from the URL: ``#theta=30&phi=90`` (theta inside the medium;
``theta_out`` for the angle outside), ``mode=look|printed``, ``mesh=1`` (the mesh beside the stack)
or ``mesh=only``, ``overlay=1`` (cracks and ghosts), ``layer=K`` (one layer alone), ``zoom=2``,
and for tests ``face=1`` (the front face unforeshortened, one stack pixel per screen pixel: the
projection of ``multilayer preview``) and ``ui=0``. When it has drawn the view it sets
``data-state="ready"`` on the root element (``"error"`` and ``data-errors`` otherwise).
"""

from __future__ import annotations

import base64
import io
import json
from dataclasses import dataclass
from importlib import resources

import numpy as np

__all__ = ["PageStack", "build_page", "png_data_uri", "mesh_payload", "MAX_PAGE_PX", "MAX_MESH_FACES"]

#: Longer side of the layer images the page carries, pixels (larger stacks are area-averaged).
MAX_PAGE_PX = 1024
#: Longer side of a mesh texture the page carries, pixels.
MAX_TEXTURE_PX = 1024
#: Meshes with more faces are not embedded (the page says so).
MAX_MESH_FACES = 400_000


@dataclass
class PageStack:
    """What the page shows, on the page's grid.

    Attributes
    ----------
    kind : {"surface", "volume"}
    layers : list of (h, w, 4) uint8
        RGBA layer images as in a stack folder (sRGB colour and coverage; volumes: transmittance
        over white).
    pitch_mm : float
        Cell size of those images, mm.
    z_mm : (L,) float
    theta_max_deg : float
    tile : dict
        At least ``id``; ``refractive_index`` and ``name`` when known.
    airlight : dict or None
        ``A``, ``sigma_per_mm``, ``beta_per_mm`` (3 each) of the medium, as the look uses it (the
        tile's airlight scaled to the room's surround).
    lit : (L, lh, lw) float or None
        Lit fraction of each layer (surfaces), including any inter-reflection fill.
    light, background : (3,) float
        Room light and background albedo, linear RGB.
    title : str
    medium : str
        What the look assumes of the medium (the stack's assembly and the surround), shown in the
        page's info line; empty: nothing shown.
    """

    kind: str
    layers: list
    pitch_mm: float
    z_mm: np.ndarray
    theta_max_deg: float
    tile: dict
    airlight: dict | None = None
    lit: np.ndarray | None = None
    light: tuple = (1.0, 1.0, 1.0)
    background: tuple = (0.0, 0.0, 0.0)
    title: str = "multilayer stack"
    medium: str = ""


def png_data_uri(image: np.ndarray) -> str:
    """A uint8 (h, w), (h, w, 3) or (h, w, 4) image as a ``data:image/png;base64,`` URI."""
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(np.ascontiguousarray(image)).save(buf, format="PNG", optimize=False, compress_level=3)
    return "data:image/png;base64," + base64.b64encode(buf.getvalue()).decode("ascii")


def _b64(array: np.ndarray) -> str:
    return base64.b64encode(np.ascontiguousarray(array, np.float32).tobytes()).decode("ascii")


def mesh_payload(mesh) -> dict | None:
    """The mesh (stack millimetres) as the page draws it: per-corner positions, linear tints and
    UVs (base64 float32), one group of corners per material with its factor and texture.

    Returns None for a mesh with more than :data:`MAX_MESH_FACES` faces.
    """
    from fab.area_resample import area_resize
    from fab.colour import linear_to_srgb, to_uint8

    faces = np.asarray(mesh.faces)
    if len(faces) == 0 or len(faces) > MAX_MESH_FACES:
        return None
    order = np.argsort(mesh.face_material, kind="stable")
    corners = mesh.vertices[faces[order]].reshape(-1, 3)
    tints = np.asarray(mesh.corner_colour)[order].reshape(-1, 3)
    uvs = (np.asarray(mesh.corner_uv)[order].reshape(-1, 2) if mesh.corner_uv is not None
           else np.zeros((len(corners), 2), np.float32))
    groups = []
    materials = np.asarray(mesh.face_material)[order]
    for index, material in enumerate(mesh.materials):
        picked = np.flatnonzero(materials == index)
        if picked.size == 0:
            continue
        texture = None
        if material.texture is not None and mesh.corner_uv is not None:
            tex = np.asarray(material.texture, np.float32)
            h, w = tex.shape[:2]
            f = max(1.0, max(h, w) / MAX_TEXTURE_PX)
            if f > 1.0:
                tex = area_resize(tex, max(1, int(round(h / f))), max(1, int(round(w / f))))
            texture = png_data_uri(to_uint8(linear_to_srgb(tex)))
        groups.append({"first": int(picked[0]) * 3, "count": int(picked.size) * 3,
                       "factor": [float(v) for v in np.asarray(material.factor)[:3]], "texture": texture})
    return {"positions": _b64(corners), "tints": _b64(tints), "uvs": _b64(uvs), "groups": groups,
            "faces": int(len(faces))}


def _viewer_asset(name: str) -> str:
    return resources.files("fab.webview").joinpath(name).read_text(encoding="utf-8")


def build_page(stack: PageStack, mesh=None) -> str:
    """The HTML of the viewer for ``stack`` (and ``mesh`` in stack millimetres, optional).

    Returns
    -------
    str
        A complete, self-contained HTML document.
    """
    h, w = stack.layers[0].shape[:2]
    lit = None
    if stack.lit is not None:
        lit = [png_data_uri(np.clip(np.rint(np.asarray(e, np.float32) * 255), 0, 255).astype(np.uint8))
               for e in stack.lit]
    payload = {
        "kind": stack.kind,
        "width": int(w), "height": int(h), "pitch_mm": float(stack.pitch_mm),
        "z_mm": [float(z) for z in np.asarray(stack.z_mm, np.float64)],
        "theta_max_deg": float(stack.theta_max_deg),
        "tile": {"id": str(stack.tile.get("id", "")), "name": str(stack.tile.get("name", "")),
                 "refractive_index": float(stack.tile.get("refractive_index") or 1.5)},
        "airlight": stack.airlight,
        "medium": str(stack.medium or ""),
        "light": [float(v) for v in stack.light], "background": [float(v) for v in stack.background],
        "layers": [png_data_uri(np.asarray(im, np.uint8)) for im in stack.layers],
        "lit": lit,
        "lit_size": None if stack.lit is None else [int(stack.lit.shape[1]), int(stack.lit.shape[2])],
        "mesh": None if mesh is None else mesh_payload(mesh),
    }
    data = json.dumps(payload, separators=(",", ":")).replace("</", "<\\/")
    html = _viewer_asset("viewer.html")
    mesh_note = "" if mesh is not None and payload["mesh"] is not None else (
        "no mesh in this page" if mesh is None else "mesh too large to embed")
    title = stack.title.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")
    return (html.replace("{{TITLE}}", title).replace("{{MESH_NOTE}}", mesh_note)
            .replace("{{DATA}}", data).replace("{{SCRIPT}}", _viewer_asset("viewer.js")))
