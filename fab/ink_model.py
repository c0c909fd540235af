"""What a printer's inks do: a Yule-Nielsen modified Neugebauer model with dot gain.

A halftone of ``n`` inks at area coverages ``a`` (the fractions of dots the driver asks for) is
seen, averaged over its dots, as (linear RGB reflectance, on the white underbase)::

    a_eff_i = g_i(a_i)                                  dot gain: a monotone curve per ink
    w_p     = prod_i (a_eff_i if ink i in p else 1 - a_eff_i)    Demichel weights, 2**n primaries
    R       = (sum_p w_p P_p ** (1 / n_yn) + C(a)) ** n_yn     Yule-Nielsen n (1: plain Neugebauer)

The 2**n Neugebauer primaries ``P_p`` are the colours of the solid overprints: bare underbase,
each ink alone, each pair, all three. Real ribbons absorb out of their band (a cyan that takes
some green), their dots spread (dot gain) and light that enters the white between dots leaves
through a dot (the Yule-Nielsen effect); overprints trap (a second ribbon sticks less well on the
first), so a pair's primary is not the product of its inks. The model carries all four, and a
smooth measured correction ``C(a)`` (degree-2 Bernstein polynomials in the coverages, fitted to
the chart's grid) takes what is left: trapping inside halftones, dots that merge.

Primary index ``p`` is a bit set: bit ``k`` set means ink ``k`` of :attr:`InkModel.inks` is
present, so ``P[0]`` is the bare white and ``P[2**n - 1]`` all inks together.

The driver's assumed ribbons are this model too (:func:`drivers.raster.inks.nominal_inks`). A
measured model comes from ``multilayer calibrate inks fit`` and is stored as ``inks.toml``
(:mod:`drivers.raster.inks_file`). Pure computation: arrays in, arrays out.

:meth:`InkModel.separate` inverts the model: the coverages whose reflectance is nearest a wanted
colour in CIE Lab (exact inside the gamut), solved per distinct colour.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from fab.colour import linear_to_lab, srgb_decode_exact

__all__ = ["InkModel", "demichel_weights", "bernstein_basis", "IDENTITY_GAIN_KNOTS"]

#: Coverage knots of an identity dot-gain curve.
IDENTITY_GAIN_KNOTS = (0.0, 1.0)
#: Side of the sRGB grid of the inverse table (33 ** 3 colours).
INVERSE_GRID = 33
#: Most colours :meth:`InkModel.separate` solves one by one (10 000 take about 0.4 s).
DIRECT_SOLVES = 200_000


def demichel_weights(coverage: np.ndarray) -> np.ndarray:
    """Demichel weights of independent halftones: (..., n) coverages -> (..., 2**n) weights.

    Weight ``p`` is the fraction of the area where exactly the inks of bit set ``p`` lie; the
    weights sum to 1.
    """
    a = np.asarray(coverage, np.float64)
    w = np.ones(a.shape[:-1] + (1,))
    for k in range(a.shape[-1]):
        ak = a[..., k:k + 1]
        w = np.concatenate([w * (1.0 - ak), w * ak], axis=-1)   # bit k: + 2**k
    return w


def bernstein_basis(coverage: np.ndarray, degree: int) -> np.ndarray:
    """Tensor Bernstein polynomials of ``degree`` in each coverage: (..., n) -> (..., (d+1)**n),
    the first ink's index varying slowest. They are non-negative and sum to 1."""
    from math import comb

    a = np.clip(np.asarray(coverage, np.float64), 0.0, 1.0)
    out = np.ones(a.shape[:-1] + (1,))
    for k in range(a.shape[-1]):
        x = a[..., k:k + 1]
        b = np.concatenate([comb(degree, i) * x ** i * (1.0 - x) ** (degree - i) for i in range(degree + 1)], axis=-1)
        out = (out[..., :, None] * b[..., None, :]).reshape(a.shape[:-1] + (-1,))
    return out


@dataclass(frozen=True)
class InkModel:
    """A printer's inks (module docstring).

    Attributes
    ----------
    inks : tuple of str
        Ink names in bit order, e.g. ``("cyan", "magenta", "yellow")``.
    primaries : (2**n, 3) float
        Linear RGB reflectance of every overprint (bit ``k`` = ink ``k``), in (0, 1].
    yule_nielsen_n : float
        >= 1; 1 is the plain Neugebauer model.
    gain_knots : (m,) float
        Increasing coverages from 0 to 1 at which the dot-gain curves are given.
    gain : (n, m) float
        Effective coverage of each ink at the knots: increasing, 0 at 0 and 1 at 1.
    source : str
        Where the values come from (``"nominal"``, or what was measured and when).
    correction : ((d + 1)**n, 3) float or None
        A smooth measured correction of what the model misses (trapping in halftones, dots
        that merge): coefficients of the tensor Bernstein polynomials of degree ``d`` in the
        asked coverages, added to ``sum_p w_p P_p^(1/n)`` per channel. None: no correction.
    correction_degree : int
        ``d``.
    """

    inks: tuple[str, ...]
    primaries: np.ndarray
    yule_nielsen_n: float = 1.0
    gain_knots: np.ndarray = field(default_factory=lambda: np.array(IDENTITY_GAIN_KNOTS))
    gain: np.ndarray | None = None
    source: str = "nominal"
    correction: np.ndarray | None = None
    correction_degree: int = 2

    def __post_init__(self):
        n = len(self.inks)
        prim = np.asarray(self.primaries, np.float64)
        knots = np.asarray(self.gain_knots, np.float64)
        gain = np.tile(knots, (n, 1)) if self.gain is None else np.asarray(self.gain, np.float64)
        object.__setattr__(self, "inks", tuple(self.inks))
        object.__setattr__(self, "primaries", prim)
        object.__setattr__(self, "gain_knots", knots)
        object.__setattr__(self, "gain", gain)
        problems = []
        if n < 1 or len(set(self.inks)) != n:
            problems.append(f"inks must be distinct names, got {list(self.inks)}")
        if prim.shape != (2 ** n, 3) or not np.all(np.isfinite(prim)) or prim.min() <= 0 or prim.max() > 1.5:
            problems.append(f"primaries must be {2 ** n} x 3 reflectances in (0, 1.5], got shape {prim.shape}")
        if not (np.isfinite(self.yule_nielsen_n) and 1.0 <= self.yule_nielsen_n <= 20.0):
            problems.append(f"yule_nielsen_n must be in [1, 20], got {self.yule_nielsen_n}")
        if knots.ndim != 1 or knots.size < 2 or knots[0] != 0 or knots[-1] != 1 or np.any(np.diff(knots) <= 0):
            problems.append("gain_knots must increase from 0 to 1")
        elif gain.shape != (n, knots.size) or not np.all(np.isfinite(gain)) \
                or np.any(np.abs(gain[:, 0]) > 1e-9) or np.any(np.abs(gain[:, -1] - 1) > 1e-9) \
                or np.any(np.diff(gain, axis=1) < -1e-12):
            problems.append(f"gain must be {n} increasing curves from 0 to 1 over the {knots.size} knots")
        if self.correction is not None:
            corr = np.asarray(self.correction, np.float64)
            object.__setattr__(self, "correction", corr)
            d = self.correction_degree
            if not (isinstance(d, int) and 1 <= d <= 4) or corr.shape != ((d + 1) ** n, 3) \
                    or not np.all(np.isfinite(corr)) or np.abs(corr).max() > 1.0:
                problems.append(f"correction must be ({d} + 1)^{n} x 3 numbers in [-1, 1] for degree 1-4")
        if problems:
            raise ValueError("; ".join(problems))

    @property
    def n_inks(self) -> int:
        return len(self.inks)

    def effective(self, coverage: np.ndarray) -> np.ndarray:
        """Dot gain: asked coverages (..., n) in [0, 1] -> effective coverages (..., n)."""
        a = np.clip(np.asarray(coverage, np.float64), 0.0, 1.0)
        return np.stack([np.interp(a[..., k], self.gain_knots, self.gain[k]) for k in range(self.n_inks)],
                        axis=-1)

    def reflectance(self, coverage: np.ndarray) -> np.ndarray:
        """Linear RGB reflectance (..., 3) of halftones of asked coverages (..., n)."""
        w = demichel_weights(self.effective(coverage))
        m = 1.0 / self.yule_nielsen_n
        mixed = w @ self.primaries ** m
        if self.correction is not None:
            mixed = np.maximum(mixed + bernstein_basis(coverage, self.correction_degree) @ self.correction, 1e-9)
        return mixed ** self.yule_nielsen_n

    def white(self) -> np.ndarray:
        """The bare underbase, linear RGB (3,)."""
        return self.primaries[0].copy()

    @cached_property
    def _inverse(self):
        from scipy.interpolate import RegularGridInterpolator

        axis = np.linspace(0.0, 1.0, INVERSE_GRID)
        grid = np.stack(np.meshgrid(axis, axis, axis, indexing="ij"), -1).reshape(-1, 3)
        cov = self.solve(srgb_decode_exact(grid))
        return RegularGridInterpolator((axis, axis, axis), cov.reshape(INVERSE_GRID, INVERSE_GRID,
                                                                       INVERSE_GRID, self.n_inks))

    def separate(self, srgb: np.ndarray) -> np.ndarray:
        """Coverages (..., n) in [0, 1] for sRGB-encoded colours (..., 3) in [0, 1].

        Up to :data:`DIRECT_SOLVES` colours are each solved (:meth:`solve`; give distinct
        colours, :func:`drivers.raster.separation.per_distinct_colour`); more go through an
        inverse table, trilinear between the exact solutions on a 33^3 sRGB grid (0.2 CIEDE2000
        on average, more where a saturating dot gain makes the inverse jump)."""
        if self.n_inks != 3:
            raise ValueError(f"separation of a measured ink model needs 3 inks, got {self.n_inks}")
        x = np.clip(np.asarray(srgb, np.float64), 0.0, 1.0)
        flat = x.reshape(-1, 3)
        out = self.solve(srgb_decode_exact(flat)) if len(flat) <= DIRECT_SOLVES else self._inverse(flat)
        return np.clip(out, 0.0, 1.0).reshape(x.shape[:-1] + (self.n_inks,))

    def _lab(self, coverage: np.ndarray) -> np.ndarray:
        return linear_to_lab(self.reflectance(coverage))

    @cached_property
    def _starts(self):
        """Coverages on a 17^3 grid and their Lab, in a k-d tree: where each solve starts."""
        from scipy.spatial import cKDTree

        axis = np.linspace(0.0, 1.0, 17)
        grid = np.stack(np.meshgrid(axis, axis, axis, indexing="ij"), -1).reshape(-1, 3)
        return grid, cKDTree(self._lab(grid))

    def solve(self, linear: np.ndarray, iterations: int = 40) -> np.ndarray:
        """The coverages (N, 3) whose reflectance is nearest each linear colour (N, 3) in CIE Lab.

        Each solve starts from the nearest of a 17^3 grid of coverages (in Lab: a dot gain that
        saturates makes the model flat near full cover, where a start from the complement
        stalls) and runs Levenberg-Marquardt steps with a numerical Jacobian, projected on
        [0, 1], a step taken only when it lowers the error."""
        if self.n_inks != 3:
            raise ValueError(f"solving a measured ink model needs 3 inks, got {self.n_inks}")
        target = linear_to_lab(linear)
        grid, tree = self._starts
        a = grid[tree.query(target)[1]].copy()
        f = self._lab(a)
        err = np.sum((f - target) ** 2, axis=1)
        lam = np.full(len(a), 1e-3)
        h = 1e-5
        for _ in range(iterations):
            J = np.empty((a.shape[0], 3, 3))
            for k in range(3):
                step = np.where(a[:, k] > 1 - h, -h, h)
                b = a.copy()
                b[:, k] += step
                J[:, :, k] = (self._lab(b) - f) / step[:, None]
            JtJ = np.einsum("nij,nik->njk", J, J)
            g = np.einsum("nij,ni->nj", J, f - target)
            damp = lam[:, None, None] * (np.eye(3) * (np.trace(JtJ, axis1=1, axis2=2)[:, None, None] / 3 + 1e-9))
            delta = np.linalg.solve(JtJ + damp, g[..., None])[..., 0]
            trial = np.clip(a - delta, 0.0, 1.0)
            f_trial = self._lab(trial)
            err_trial = np.sum((f_trial - target) ** 2, axis=1)
            better = err_trial < err
            a[better], f[better], err[better] = trial[better], f_trial[better], err_trial[better]
            lam = np.where(better, lam / 3.0, lam * 10.0)
            if np.all(~better & (lam > 1e6)) or np.max(err) < 1e-10:
                break
        return a
