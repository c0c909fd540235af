"""The nominal airlight model of a tile, derived from Fresnel reflection for the way the stack is
assembled (DESIGN 4.6, 4.8).

Until a tile is calibrated, its airlight parameters (``K' = K exp(-sigma d) + A (1 - exp(-beta
d))``, per channel, d in mm) come from here. Clear glass and acrylic absorb little (an internal
transmittance of 0.95-0.999 per tile), so what a viewer sees over a deep layer is set by the
faces in front of it: each air/glass face mirrors about 4% of the room at normal incidence and
passes the rest, on the way in to the ink and again on the way out.

**Faces in front of layer k** (k spacings behind the front ink plane; layer 0 is seen directly):

* ``air-gap``: separate tiles with air between them. Every tile has two faces; a *loose* film
  (an acetate sheet laid between the tiles, as thermal-transfer printers print on) adds two more
  of its own, a film *bonded* to its tile (or no film, when the ink goes on the tile) none. So
  layer k sees ``2k`` or ``4k`` faces.
* ``laminated``: tiles bonded with an index-matched adhesive. Only the stack's front face is in
  front of layers 1 and deeper (the back face is behind every layer).

**A pile of faces** (Stokes 1862). Light meeting m parallel faces of reflectance r, with every
inter-reflection between them counted (incoherently), is reflected ``m r / (1 + (m - 1) r)`` and
transmitted ``(1 - r) / (1 + (m - 1) r)``. This is done per polarisation with Fresnel's r at the
angle of the light, and a loose film's faces (index ``n_film``) in series with the tile's.

**The look of ink K on layer k** in a room of uniform radiance (the room the glass mirrors as
bright as the light falling on the stack, ``surround`` 1)::

    K' = R_v + T_in T_v K / (1 - rho K)

* ``R_v``, ``T_v``: the pile's reflectance and transmittance along the view (the veil, and the
  ink's light on its way out);
* ``T_in``: its transmittance for the room's diffuse light (cosine-weighted over the hemisphere),
  the ink's light on its way in;
* ``rho = 1 - T_in``: the pile's reflectance for the ink's own diffuse light, which it sends back
  to the ink.

In a laminated stack the ink of layers 1 and deeper is immersed: the adhesive replaces the ink's
own surface to air by the stack's front face, which plays the same part for the light that gets
in and out (Saunderson's correction, with the same index). A printed colour K is what the ink
looks like in air, through its own surface: ``K = c0 R / (1 - rho_ink R)`` with R the
reflectance under that surface, ``c0 = (1 - r_d)(1 - r_v) / n^2`` the light's way in and out of
it (``r_d``: the face's reflectance for the room's diffuse light) and ``rho_ink`` the share of
R's light the surface sends back by total internal reflection. Behind the front face at depth d
the ink looks like ``R_v + c0 R / (1 - rho(d) R)``: the same, but the light the front face sends
back returns ``2 d tan(theta)`` from where it left, and beyond the tile's half-width
(:attr:`Assembly.half_width_mm`) it is lost at the edges. So ``rho(d)`` counts only the
directions whose first return falls inside the tile: deep laminated layers look darker, not
hazier.

**To the airlight model.** The response bends upwards (``rho K`` in the denominator). Per layer
the line through the veil that fits it best over K in [0, 1] (least squares) gives the layer's
airlight ``a_k = R_v`` and transmittance ``t_k``. Over layers 1 to :data:`FIT_LAYERS`, ``A`` and
``beta`` are then fitted to ``a_k = A (1 - exp(-beta d_k))`` and ``sigma`` to ``t_k = exp(-sigma
d_k)`` (least squares, in log for sigma), straight on. The model is grey: Fresnel hardly depends
on wavelength in clear glass.

**At an angle.** The airlight model is fitted straight on. Seen at theta inside the medium, the
faces mirror and pass a different share (Fresnel at the angle in air, per polarisation): at 30
deg inside glass less veil than straight on, towards the critical angle much more. A path
length ``d / cos(theta)``, right for a scattering medium, gets this wrong both ways.
:func:`oblique_law` tabulates ``linear_terms`` at each angle over its straight-on value, for
every depth; the look model scales the fitted (or calibrated) terms by it.

Pure numpy; no I/O. :func:`nominal_airlight` and :func:`oblique_law` are what the tile loader
calls.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass

import numpy as np

__all__ = ["ASSEMBLIES", "FILM_MOUNTINGS", "FIT_LAYERS", "Assembly", "fresnel_reflectance", "pile",
           "LayerOptics", "layer_optics", "layer_response", "linear_terms", "NominalAirlight",
           "nominal_airlight", "OBLIQUE_STEP_DEG", "OBLIQUE_LAYERS", "oblique_law"]

#: How the tiles of a stack are put together.
ASSEMBLIES = ("air-gap", "laminated")
#: How a film is held: laid loose between the tiles, or bonded to its tile.
FILM_MOUNTINGS = ("loose", "bonded")
#: Depths, in spacings (layers 1..FIT_LAYERS), the exponential forms are fitted over.
FIT_LAYERS = 12
#: Directions of the hemisphere quadrature (Gauss-Legendre in cos theta).
_QUADRATURE = 256
#: Angle step of the oblique law's table, degrees inside the medium.
OBLIQUE_STEP_DEG = 0.5
#: Depths of the oblique law's table, in spacings (0..OBLIQUE_LAYERS); held beyond.
OBLIQUE_LAYERS = 24


@dataclass(frozen=True)
class Assembly:
    """How a stack of tiles is built, as far as its faces are concerned.

    Attributes
    ----------
    kind : {"air-gap", "laminated"}
    n_tile : float
        Refractive index of the tile.
    spacing_mm : float
        Distance between consecutive ink planes (tile plus film), mm.
    film : {"loose", "bonded"} or None
        None when there is no film.
    n_film : float
        Refractive index of the film (acetate 1.48).
    half_width_mm : float
        Half the tile's smaller side: how far light trapped in a laminated block may travel
        before the edges take it (inf: an endless tile).
    """

    kind: str
    n_tile: float
    spacing_mm: float
    film: str | None = None
    n_film: float = 1.48
    half_width_mm: float = math.inf

    def __post_init__(self):
        if self.kind not in ASSEMBLIES:
            raise ValueError(f"assembly must be one of {', '.join(ASSEMBLIES)}, got {self.kind!r}")
        if self.film is not None and self.film not in FILM_MOUNTINGS:
            raise ValueError(f"film mounting must be one of {', '.join(FILM_MOUNTINGS)}, got {self.film!r}")
        if self.kind == "laminated" and self.film == "loose":
            raise ValueError("a laminated stack bonds its films: the film mounting must be 'bonded'")
        if not (1.0 < self.n_tile < 3.0 and 1.0 < self.n_film < 3.0):
            raise ValueError(f"refractive indices must be in (1, 3), got {self.n_tile}, {self.n_film}")
        if not self.spacing_mm > 0:
            raise ValueError(f"layer spacing must be > 0 mm, got {self.spacing_mm}")
        if not self.half_width_mm > 0:
            raise ValueError(f"tile half-width must be > 0 mm, got {self.half_width_mm}")

    def faces(self, k: int) -> tuple[int, int]:
        """(tile faces, film faces) between the viewer and layer k's ink."""
        if k <= 0:
            return 0, 0
        if self.kind == "laminated":
            return 1, 0
        return 2 * k, (2 * k if self.film == "loose" else 0)

    def describe(self) -> str:
        """One phrase for messages and records."""
        if self.kind == "laminated":
            return "laminated (index-matched adhesive: the front and back faces only)"
        film = {None: "no film", "loose": "loose film", "bonded": "bonded film"}[self.film]
        return f"air gaps between tiles, {film}"


def fresnel_reflectance(cos_air: np.ndarray, n: float) -> tuple[np.ndarray, np.ndarray]:
    """Fresnel reflectance (s, p) of an air/medium face for light at ``cos_air`` in air.

    The same values hold from inside for the refracted angle (reciprocity), so a face reflects
    the same share of a ray whichever way it crosses.
    """
    ci = np.clip(np.asarray(cos_air, np.float64), 0.0, 1.0)
    si = np.sqrt(1.0 - ci * ci)
    ct = np.sqrt(np.maximum(0.0, 1.0 - (si / n) ** 2))
    rs = ((ci - n * ct) / (ci + n * ct)) ** 2
    rp = ((ct - n * ci) / (ct + n * ci)) ** 2
    return rs, rp


def pile(r: np.ndarray, m: int) -> tuple[np.ndarray, np.ndarray]:
    """(R, T) of m parallel lossless faces of reflectance r each, every inter-reflection
    counted (Stokes): ``R = m r / (1 + (m - 1) r)``, ``T = 1 - R``."""
    r = np.asarray(r, np.float64)
    if m <= 0:
        return np.zeros_like(r), np.ones_like(r)
    t = (1.0 - r) / (1.0 + (m - 1) * r)
    return 1.0 - t, t


def _series(R1, T1, R2, T2):
    """Two lossless piles one behind the other, inter-reflections counted."""
    t = T1 * T2 / (1.0 - R1 * R2)
    return 1.0 - t, t


def _pile_transmittance(assembly: Assembly, k: int, cos_air: np.ndarray) -> np.ndarray:
    """Unpolarised transmittance of the faces in front of layer k, per direction in air."""
    tile_faces, film_faces = assembly.faces(k)
    out = 0.0
    for pol in (0, 1):  # s, p: each polarisation through the whole pile, then the mean
        R, T = pile(fresnel_reflectance(cos_air, assembly.n_tile)[pol], tile_faces)
        if film_faces:
            Rf, Tf = pile(fresnel_reflectance(cos_air, assembly.n_film)[pol], film_faces)
            R, T = _series(R, T, Rf, Tf)
        out = out + 0.5 * T
    return np.asarray(out, np.float64)


@dataclass(frozen=True)
class LayerOptics:
    """What the faces in front of one layer do (surround 1).

    Attributes
    ----------
    veil : float
        Share of the room they mirror towards the viewer (``R_v``).
    t_view, t_in : float
        Transmittance along the view, and for the room's diffuse light.
    rho : float
        Share of the ink's own diffuse light they send back to it (for an immersed ink: the
        front face's, within the tile).
    immersed : bool
        The ink is bonded into glass (laminated): its own surface is replaced by the front face.
    rho_ink : float
        Immersed inks: the share the ink's own surface to air sends back (an endless plane).
    """

    veil: float
    t_view: float
    t_in: float
    rho: float
    immersed: bool
    rho_ink: float = 0.0


@functools.lru_cache(maxsize=4)
def _gauss_legendre(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Gauss-Legendre nodes and weights on [-1, 1], computed once (numpy's eigen-solve of a
    256 x 256 matrix is slow when BLAS threads compete for a busy machine)."""
    x, w = np.polynomial.legendre.leggauss(n)
    x.setflags(write=False)
    w.setflags(write=False)
    return x, w


def layer_optics(assembly: Assembly, k: int, theta_deg: float = 0.0) -> LayerOptics:
    """The faces in front of layer k, seen at ``theta_deg`` inside the medium (see the module
    docstring)."""
    if k <= 0:
        return LayerOptics(0.0, 1.0, 1.0, 0.0, False)
    sin_air = assembly.n_tile * math.sin(math.radians(theta_deg))
    if sin_air >= 1.0:
        raise ValueError(f"{theta_deg} deg inside the medium is beyond its critical angle")
    cos_view = math.sqrt(1.0 - sin_air * sin_air)
    t_view = float(_pile_transmittance(assembly, k, np.array([cos_view]))[0])
    x, w = _gauss_legendre(_QUADRATURE)
    mu = 0.5 * (x + 1.0)  # cos theta in (0, 1); cosine-weighted hemisphere: 2 mu d mu
    t_in = float(np.sum(0.5 * w * 2.0 * mu * _pile_transmittance(assembly, k, mu)))
    if assembly.kind != "laminated":
        return LayerOptics(1.0 - t_view, t_view, t_in, 1.0 - t_in, False)
    depth = k * assembly.spacing_mm
    return LayerOptics(1.0 - t_view, t_view, t_in, _returned_inside(assembly, depth), True,
                       _returned_inside(assembly, 0.0))


def _returned_inside(assembly: Assembly, depth_mm: float) -> float:
    """Share of a Lambertian emitter's light inside the glass that the front face sends back to
    within the tile: Fresnel's internal reflectance, and total internal reflection beyond the
    critical angle, over the directions whose first return lies within the half-width
    (``2 depth tan(theta) <= half_width``; every direction for depth 0, the ink's own surface)."""
    n = assembly.n_tile
    x, w = _gauss_legendre(_QUADRATURE)
    cos_in = 0.5 * (x + 1.0)                      # cos theta inside, over the hemisphere
    sin_in = np.sqrt(1.0 - cos_in ** 2)
    sin_air = n * sin_in
    cos_air = np.sqrt(np.clip(1.0 - sin_air ** 2, 0.0, 1.0))
    rs, rp = fresnel_reflectance(cos_air, n)      # reciprocity: the same from inside
    r = np.where(sin_air >= 1.0, 1.0, 0.5 * (rs + rp))
    if depth_mm > 0 and math.isfinite(assembly.half_width_mm):
        tan_in = sin_in / np.maximum(cos_in, 1e-12)
        r = np.where(2.0 * depth_mm * tan_in <= assembly.half_width_mm, r, 0.0)
    return float(np.sum(0.5 * w * 2.0 * cos_in * r))


def layer_response(assembly: Assembly, k: int, K: np.ndarray, theta_deg: float = 0.0,
                   surround: float = 1.0) -> np.ndarray:
    """What ink of reflectance K (any shape, linear, as it looks in air) on layer k looks like
    through the faces in front, relative to the room's light (the module docstring)."""
    return _response(assembly, layer_optics(assembly, k, theta_deg), K, surround)


def _response(assembly: Assembly, o: LayerOptics, K: np.ndarray, surround: float = 1.0) -> np.ndarray:
    K = np.asarray(K, np.float64)
    if o.immersed:
        c0 = o.t_in * o.t_view / assembly.n_tile ** 2
        under = np.clip(K / (c0 + o.rho_ink * K), 0.0, 1.0)   # the reflectance under the ink's surface
        return surround * o.veil + c0 * under / (1.0 - o.rho * under)
    return surround * o.veil + o.t_in * o.t_view * K / (1.0 - o.rho * K)


def linear_terms(assembly: Assembly, k: int, theta_deg: float = 0.0) -> tuple[float, float]:
    """(airlight, transmittance) of layer k: the veil and the slope of the line through it that
    fits :func:`layer_response` best over K in [0, 1] (surround 1)."""
    return _line(assembly, layer_optics(assembly, k, theta_deg))


def _line(assembly: Assembly, o: LayerOptics) -> tuple[float, float]:
    K = np.linspace(0.0, 1.0, 101)
    rise = _response(assembly, o, K) - o.veil
    return o.veil, float(np.dot(K, rise) / np.dot(K, K))


@dataclass(frozen=True)
class NominalAirlight:
    """The fitted nominal airlight model and how well it fits.

    Attributes
    ----------
    A, sigma_per_mm, beta_per_mm : float
        Grey airlight parameters.
    veil, transmittance : (FIT_LAYERS,) float
        The per-layer values they were fitted to (layers 1..FIT_LAYERS).
    worst_relative_error : float
        Largest relative misfit of either over those layers.
    source : str
        One line for the profile's ``airlight.source``.
    """

    A: float
    sigma_per_mm: float
    beta_per_mm: float
    veil: np.ndarray
    transmittance: np.ndarray
    worst_relative_error: float
    source: str


def _fit_saturating(d: np.ndarray, a: np.ndarray) -> tuple[float, float]:
    """A, beta of ``a ~ A (1 - exp(-beta d))`` by least squares (A in closed form per beta, a
    golden-section search over log beta)."""
    def best_a(beta):
        f = 1.0 - np.exp(-beta * d)
        amp = float(np.dot(f, a) / np.dot(f, f))
        return amp, float(np.sum((amp * f - a) ** 2))

    lo, hi = math.log(1e-4), math.log(50.0)
    g = (math.sqrt(5.0) - 1.0) / 2.0
    x1, x2 = hi - g * (hi - lo), lo + g * (hi - lo)
    f1, f2 = best_a(math.exp(x1))[1], best_a(math.exp(x2))[1]
    for _ in range(100):
        if f1 < f2:
            hi, x2, f2 = x2, x1, f1
            x1 = hi - g * (hi - lo)
            f1 = best_a(math.exp(x1))[1]
        else:
            lo, x1, f1 = x1, x2, f2
            x2 = lo + g * (hi - lo)
            f2 = best_a(math.exp(x2))[1]
    beta = math.exp(0.5 * (lo + hi))
    return min(1.0, best_a(beta)[0]), beta


def nominal_airlight(assembly: Assembly) -> NominalAirlight:
    """The grey airlight model of a tile stacked as ``assembly`` (the module docstring)."""
    ks = np.arange(1, FIT_LAYERS + 1)
    d = ks * assembly.spacing_mm
    terms = np.array([linear_terms(assembly, int(k)) for k in ks])
    veil, t = terms[:, 0], terms[:, 1]
    A, beta = _fit_saturating(d, veil)
    sigma = max(0.0, float(-np.dot(d, np.log(t)) / np.dot(d, d)))
    fit_veil = A * (1.0 - np.exp(-beta * d))
    fit_t = np.exp(-sigma * d)
    worst = float(max(np.max(np.abs(fit_veil - veil) / np.maximum(veil, 1e-9)),
                      np.max(np.abs(fit_t - t) / t)))
    source = (f"nominal: derived from Fresnel for the assembly ({assembly.describe()}; n {assembly.n_tile:g}"
              + (f", film n {assembly.n_film:g}" if assembly.film == "loose" else "")
              + "): Stokes' pile of the faces in front of each layer, light counted on its way in "
              "and out, a uniform room (surround 1), fitted over layers 1-"
              f"{FIT_LAYERS} (worst misfit {100 * worst:.0f}%); bulk absorption ignored")
    return NominalAirlight(float(A), sigma, float(beta), veil, t, worst, source)


def oblique_law(assembly: Assembly) -> dict:
    """The assembly's oblique law, as the record :class:`fab.absorption.ObliqueLaw` is made from:
    ``theta_deg`` (T,), ``depth_mm`` (D,), ``veil_ratio`` and ``transmit_ratio`` (T, D): the veil
    and transmittance of layer k at each view angle over their straight-on values, k =
    0..:data:`OBLIQUE_LAYERS`, angles every :data:`OBLIQUE_STEP_DEG` from 0 to just inside the
    critical angle (then held), and its ``source``."""
    critical = math.degrees(math.asin(1.0 / assembly.n_tile))
    thetas = np.arange(0.0, critical - 1e-6, OBLIQUE_STEP_DEG)
    thetas = np.append(thetas, critical - 0.05) if critical - thetas[-1] > 0.1 else thetas
    ks = np.arange(OBLIQUE_LAYERS + 1)
    sin_air = assembly.n_tile * np.sin(np.radians(thetas))
    cos_view = np.sqrt(np.clip(1.0 - sin_air ** 2, 0.0, 1.0))
    veil = np.ones((thetas.size, ks.size))
    transmit = np.ones((thetas.size, ks.size))
    for j, k in enumerate(ks[1:], start=1):
        straight = layer_optics(assembly, int(k))    # the light's way in does not change with the view
        v0, t0 = _line(assembly, straight)
        t_view = _pile_transmittance(assembly, int(k), cos_view)
        for i in range(1, thetas.size):
            v, t = _line(assembly, dataclasses.replace(straight, veil=1.0 - float(t_view[i]),
                                                       t_view=float(t_view[i])))
            veil[i, j] = v / v0 if v0 > 0 else 1.0
            transmit[i, j] = t / t0
    source = (f"Fresnel at each view angle for the assembly ({assembly.describe()}; n "
              f"{assembly.n_tile:g}): the pile's veil and transmittance over their straight-on values")
    return {"theta_deg": thetas, "depth_mm": ks * assembly.spacing_mm, "veil_ratio": veil,
            "transmit_ratio": transmit, "source": source}
