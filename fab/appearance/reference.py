"""Fitting the reference look of one stack: which veil and light level the stack is built on.

Every layer can show only a box of colours per pixel: from the airlight of its depth (the veil)
up to the veil plus the light that reaches it times the medium's transmittance
(:func:`fab.appearance.correct.layer_box`). A reference look ``M(c) = veil + gain * c`` with a grey veil
and a grey gain (:class:`fab.appearance.targets.ReferenceLook`) trades two things against each
other:

* *Uniformity.* Pixels whose target lies outside their box cannot show it, and then differ from
  the rest of the object: deep pixels cannot show dark colours through their veil, shaded ones
  cannot show light colours. A higher veil and a lower gain leave fewer of them out.
* *Contrast.* A higher veil and a lower gain also compress the object's lightness. The eye does
  not stretch lost contrast back or see through a veil.

The fit is done on the pixels a viewer sees (:mod:`fab.appearance.visible`), straight on and
from 30 degrees, with a cheap stand-in for the judge (:func:`surrogate`):

* what each pixel shows is its target lifted above its veil and cut at its light, channel by
  channel;
* *error*: 100 x the Oklab distance from the albedo after the per-channel gain and offset that
  fit best (the judge's adapted error, :mod:`fab.appearance.judge`), 8-bit steps included;
* *contrast kept*: the spread of the shown lightness over the albedo's (95th less 5th
  percentile of L*);
The veil is kept grey, as the medium's own airlight is. A tinted one (a higher floor in the
channels the deep layers cannot bring low) scores better under the per-channel adaptation, which
forgives any per-channel offset, but it colours the object's greys and turns its hues: on Bob,
the hue error's 99th percentile went from 5 to over 100 degrees.

For each contrast level ``kappa`` of a path (:func:`fit_reference_path`) the veil and gain
minimise the error subject to keeping at least ``kappa`` of the contrast (a steep penalty below
it). A grid of veils and gains is evaluated once for all levels; each level starts from its best
grid point and is refined by Nelder-Mead. The
levels then go to the judge proper (:mod:`fab.appearance.choose`), which picks one.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize

from fab.absorption import AirlightModel
from fab.appearance.gamut import linear_to_oklab
from fab.appearance.judge import CONTRAST_PERCENTILES, fit_gain_offset, lightness
from fab.appearance.look import medium_terms
from fab.appearance.targets import LayerTargets, ReferenceLook
from fab.appearance.visible import VisiblePixels
from fab.colour import from_uint8, linear_to_srgb, srgb_to_linear, to_uint8

__all__ = ["Samples", "gather_samples", "surrogate", "fit_reference_path", "DEFAULT_KAPPAS"]

#: Contrast levels of the path tried per stack.
DEFAULT_KAPPAS = (0.2, 0.3, 0.4, 0.5, 0.58, 0.66, 0.75, 0.85, 0.95)
#: Pixels the surrogate is evaluated on.
SAMPLE_PIXELS = 2000
#: Penalty per unit of contrast kept below the level asked for.
_SHORTFALL = 300.0


@dataclass
class Samples:
    """Visible pixels the reference look is fitted on.

    Attributes
    ----------
    layer : (N,) int
    albedo : (N, 3) float64
        Wanted linear colour.
    lo, hi : (N, 3) float64
        What each can show at the design angle.
    """

    layer: np.ndarray
    albedo: np.ndarray
    lo: np.ndarray
    hi: np.ndarray

    def __post_init__(self):
        self.oklab = linear_to_oklab(self.albedo)
        self.l_star = lightness(self.albedo)
        lo, hi = np.percentile(self.l_star, CONTRAST_PERCENTILES) if self.l_star.size else (0.0, 0.0)
        self.spread = float(hi - lo)

    @property
    def size(self) -> int:
        return int(self.layer.size)

    def of_layer(self, k: int) -> "Samples":
        sel = self.layer == k
        return Samples(self.layer[sel], self.albedo[sel], self.lo[sel], self.hi[sel])


def gather_samples(seen: list[tuple[VisiblePixels, float]], albedo: np.ndarray, lit: np.ndarray, z_mm,
                   model: AirlightModel | None, theta_deg: float = 0.0, n: int = SAMPLE_PIXELS,
                   seed: int = 0) -> Samples:
    """Visible pixels of several views, drawn in proportion to the views' weights.

    Parameters
    ----------
    seen : list of (VisiblePixels, weight)
    albedo : (L, H, W, 3) float
        Wanted colour per layer.
    lit : (L, H, W) float
        Lit fraction per layer (ones for no shadows).
    z_mm : (L,) float
    model : AirlightModel or None
    theta_deg : float
        Design angle: the boxes are those of the straight-on design.
    n : int
        Pixels drawn (all of them when there are fewer).
    seed : int

    Returns
    -------
    Samples
    """
    z = np.asarray(z_mm, np.float64)
    ks, rs, cs, ws = [], [], [], []
    for view, weight in seen:
        hit = view.hit
        count = int(hit.sum())
        if not count:
            continue
        ks.append(view.layer[hit])
        rs.append(view.rows[hit])
        cs.append(view.cols[hit])
        ws.append(np.full(count, float(weight) / count))
    if not ks:
        empty = np.zeros((0, 3))
        return Samples(np.zeros(0, np.int64), empty, empty, empty)
    k, r, c, w = (np.concatenate(v) for v in (ks, rs, cs, ws))
    if k.size > n:
        pick = np.random.default_rng(seed).choice(k.size, n, replace=False, p=w / w.sum())
        k, r, c = k[pick], r[pick], c[pick]
    lo = np.empty((k.size, 3))
    hi = np.empty((k.size, 3))
    for layer in np.unique(k):
        sel = k == layer
        t, a = medium_terms(model, z[layer] - z[0], theta_deg)
        lo[sel] = a
        hi[sel] = a + np.asarray(lit[layer, r[sel], c[sel]], np.float64)[:, None] * t
    return Samples(k, np.asarray(albedo[k, r, c], np.float64), lo, hi)


def surrogate(reference: ReferenceLook, samples: Samples, targets: LayerTargets | None = None) -> tuple[float, float]:
    """(error, contrast kept) of a reference look on the samples (module docstring).

    Parameters
    ----------
    reference : ReferenceLook
    samples : Samples
    targets : LayerTargets, optional
        Per-layer targets to show instead of the reference look itself.
    """
    if samples.size == 0:
        return 0.0, 1.0
    c = samples.albedo
    if targets is None:
        wanted = reference(c)
    else:
        wanted = targets.offset[samples.layer] + targets.gain[samples.layer] * c
    shown = np.minimum(np.maximum(wanted, samples.lo), samples.hi)
    shown = srgb_to_linear(from_uint8(to_uint8(linear_to_srgb(shown)))).astype(np.float64)
    gain, offset = fit_gain_offset(shown, c)
    adapted = np.clip(shown * gain + offset, 0.0, 1.0)
    error = 100.0 * float(np.mean(np.linalg.norm(linear_to_oklab(adapted) - samples.oklab, axis=1)))
    lo, hi = np.percentile(lightness(shown), CONTRAST_PERCENTILES)
    kept = float(hi - lo) / samples.spread if samples.spread > 1e-6 else 1.0
    return error, kept


def _unpack(x: np.ndarray) -> ReferenceLook:
    """(veil, gain) -> ReferenceLook, both clipped to [0, 1]."""
    x = np.clip(np.asarray(x, np.float64), 0.0, 1.0)
    return ReferenceLook(np.full(3, x[0]), float(max(x[1], 1e-3)))


def fit_reference_path(samples: Samples, kappas=DEFAULT_KAPPAS,
                       max_evaluations: int = 50) -> list[tuple[float, ReferenceLook, tuple[float, float]]]:
    """The reference look for each contrast level (module docstring).

    Parameters
    ----------
    samples : Samples
    kappas : sequence of float in (0, 1]
        Contrast levels.
    max_evaluations : int
        Nelder-Mead evaluations per level, after the grid.

    Returns
    -------
    list of (kappa, ReferenceLook, (error, kept)), in increasing kappa.
    """
    grid = [(np.array([veil, gain]), surrogate(_unpack([veil, gain]), samples))
            for veil in np.linspace(0.0, 0.5, 11) for gain in np.linspace(0.2, 1.0, 9) if veil + gain <= 1.0 + 1e-9]

    def objective(x, kappa):
        error, kept = surrogate(_unpack(x), samples)
        over = max(0.0, float(np.clip(x[0], 0, 1) + np.clip(x[1], 0, 1) - 1.0))
        return error + _SHORTFALL * max(0.0, kappa - kept) + 1e3 * over

    out = []
    for kappa in sorted(float(k) for k in kappas):
        x0 = min(grid, key=lambda g: g[1][0] + _SHORTFALL * max(0.0, kappa - g[1][1]))[0]
        simplex = np.vstack([x0, x0 + [0.025, 0.0], x0 + [0.0, 0.05]])
        result = minimize(objective, x0, args=(kappa,), method="Nelder-Mead",
                          options={"xatol": 1e-3, "fatol": 1e-3, "maxfev": int(max_evaluations),
                                   "initial_simplex": simplex})
        x = result.x if result.fun <= objective(x0, kappa) else x0
        reference = _unpack(x)
        out.append((kappa, reference, surrogate(reference, samples)))
    return out
