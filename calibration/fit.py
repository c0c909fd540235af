"""Fit the medium's airlight model to patch measurements at several depths (issue 5).

Per channel, every patch i seen through depth d looks like (``fab.absorption``)::

    K'_i(d) = K_i exp(-sigma d) + A (1 - exp(-beta d))

``K_i`` is what the printer actually put down, which is not the chart's nominal colour (the
printer's gamut and dot gain sit in between), so the scan at depth 0 is required: it pins every
``K_i``. The ``K_i`` of the training patches are fitted jointly with ``A, sigma, beta`` (the
depth-0 scan is noisy too), starting from the depth-0 measurement; held-out patches take their
``K`` straight from their depth-0 measurement and the model predicts them at every other depth.
The nominal colours are only used for the check that patches span enough of the range.

Decision (issue 5 left it open): no depth-0 scan -> :class:`CalibrationError`. Using the nominal
K instead would fold the printer's own colour error into A, sigma and beta.

Bounded least squares (:func:`scipy.optimize.least_squares`, trust region reflective), bounds
``A`` in [0, 1], ``sigma, beta`` in [0, 5] /mm. Uncertainties are one standard deviation from
the Jacobian at the solution, ``cov = s^2 (J^T J)^-1`` with ``s^2 = SSR / (m - p)``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np

__all__ = ["CalibrationError", "AirlightFit", "fit_airlight", "BOUNDS", "CHANNELS"]

CHANNELS = ("r", "g", "b")
BOUNDS = {"A": (0.0, 1.0), "sigma_per_mm": (0.0, 5.0), "beta_per_mm": (0.0, 5.0)}
MIN_DEPTHS = 3


class CalibrationError(ValueError):
    """The measurements cannot be fitted, or the fit is not trustworthy; the message says why."""


@dataclass(frozen=True)
class AirlightFit:
    """Result of :func:`fit_airlight`. Arrays are per channel [r, g, b] unless said otherwise."""

    A: np.ndarray
    sigma_per_mm: np.ndarray
    beta_per_mm: np.ndarray
    A_std: np.ndarray
    sigma_std: np.ndarray
    beta_std: np.ndarray
    depths_mm: tuple[float, ...]
    K: np.ndarray                    # (N, 3) printed colour per patch (fitted or depth-0 measured)
    holdout: np.ndarray              # (N,) bool
    rms_residual: np.ndarray         # (3,) linear RGB, training patches, all depths
    max_residual: np.ndarray         # (3,)
    n_train: int
    n_holdout: int
    dE00: dict[str, float]           # mean, median, p95, max over held-out patches, depths > 0
    dE00_per_depth: dict[float, dict[str, float]]
    worst: list[dict[str, Any]]      # 5 worst held-out (patch, depth) pairs
    nfev: tuple[int, int, int]
    names: tuple[str, ...] = field(default=())

    def model(self):
        """The fitted parameters as a :class:`fab.absorption.AirlightModel`."""
        from fab.absorption import AirlightModel

        return AirlightModel(np.asarray(self.A, float), np.asarray(self.sigma_per_mm, float),
                             np.asarray(self.beta_per_mm, float))

    def predict(self, depth_mm: float, K: np.ndarray | None = None) -> np.ndarray:
        """Apparent linear colour at ``depth_mm`` of ``K`` (default: every patch's K), (N, 3)."""
        from fab.absorption import apparent_colour

        return apparent_colour(self.model(), self.K if K is None else K, depth_mm)

    def summary(self) -> str:
        """Human-readable parameters with uncertainties and the held-out CIEDE2000 table."""
        lines = ["channel  A                 sigma /mm           beta /mm            rms resid"]
        for c, name in enumerate(CHANNELS):
            lines.append(f"{name:>7}  {self.A[c]:.4f} ± {self.A_std[c]:.4f}   "
                         f"{self.sigma_per_mm[c]:.5f} ± {self.sigma_std[c]:.5f}   "
                         f"{self.beta_per_mm[c]:.5f} ± {self.beta_std[c]:.5f}   "
                         f"{self.rms_residual[c]:.4f}")
        lines.append(f"held-out CIEDE2000 ({self.n_holdout} patches held out, {self.n_train} fitted):")
        lines.append("  depth mm    mean  median     p95     max")
        for d, s in self.dE00_per_depth.items():
            lines.append(f"  {d:8.3f}  {s['mean']:6.3f}  {s['median']:6.3f}  {s['p95']:6.3f}  {s['max']:6.3f}")
        s = self.dE00
        lines.append(f"       all  {s['mean']:6.3f}  {s['median']:6.3f}  {s['p95']:6.3f}  {s['max']:6.3f}")
        lines.append("worst held-out patches:")
        for w in self.worst:
            lines.append(f"  {w['name']:<24} depth {w['depth_mm']:7.3f} mm  dE00 {w['dE00']:.3f}  "
                         f"measured {_fmt(w['measured_srgb'])}  predicted {_fmt(w['predicted_srgb'])}")
        return "\n".join(lines)


def _fmt(rgb: Sequence[float]) -> str:
    return "(" + ", ".join(f"{int(round(255 * v)):3d}" for v in rgb) + ")"


def _stats(values: np.ndarray) -> dict[str, float]:
    v = np.asarray(values, float)
    return {"mean": float(v.mean()), "median": float(np.median(v)),
            "p95": float(np.percentile(v, 95)), "max": float(v.max())}


def _check_inputs(nominal: np.ndarray, measurements: dict[float, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    nominal = np.asarray(nominal, float)
    if nominal.ndim != 2 or nominal.shape[1] != 3 or len(nominal) < 5:
        raise CalibrationError(f"nominal colours must be (N, 3) with N >= 5, got {nominal.shape}")
    depths = sorted({float(d) for d in measurements})
    if len(depths) != len(measurements):
        raise CalibrationError(f"depths must be distinct, got {sorted(measurements)}")
    if len(depths) < MIN_DEPTHS:
        raise CalibrationError(f"need scans at {MIN_DEPTHS} or more depths, got {len(depths)} "
                               f"({', '.join(f'{d:g} mm' for d in depths) or 'none'})")
    if any(not np.isfinite(d) or d < 0 for d in depths):
        raise CalibrationError(f"depths must be finite and >= 0 mm, got {depths}")
    if depths[0] != 0.0:
        raise CalibrationError(f"need a scan at depth 0 (the chart with no tile over it): it pins "
                               f"the printed colours K; got depths {', '.join(f'{d:g}' for d in depths)} mm")
    data = []
    for d in depths:
        m = np.asarray(measurements[d] if d in measurements else
                       next(v for k, v in measurements.items() if float(k) == d), float)
        if m.shape != nominal.shape:
            raise CalibrationError(f"measurements at {d:g} mm have shape {m.shape}, expected {nominal.shape}")
        if not np.isfinite(m).all():
            raise CalibrationError(f"measurements at {d:g} mm contain NaN or infinite values")
        data.append(m)
    return np.asarray(depths), np.stack(data)  # (D,), (D, N, 3)


def _choose_holdout(n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    k = max(1, int(round(0.2 * n)))
    mask = np.zeros(n, bool)
    mask[rng.choice(n, size=k, replace=False)] = True
    return mask


def _initial(depths: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Rough (A, sigma, beta) for one channel from per-depth line fits of K'(d) against K'(0)."""
    k0 = y[0]
    slopes, icepts = [], []
    for j in range(1, len(depths)):
        s, c = np.polyfit(k0, y[j], 1)
        slopes.append(min(max(s, 1e-4), 0.9999))
        icepts.append(c)
    sig = float(np.median(-np.log(slopes) / depths[1:]))
    sig = min(max(sig, 1e-3), 4.0)
    beta = sig
    frac = 1 - np.exp(-beta * depths[1:])
    A = float(np.clip(np.median(np.asarray(icepts) / frac), 0.02, 0.98))
    return np.array([A, sig, beta])


def _fit_channel(depths: np.ndarray, y: np.ndarray):
    """y (D, n) measurements of the training patches. Parameters: A, sigma, beta, then K (n)."""
    from scipy.optimize import least_squares

    D, n = y.shape
    p0 = np.concatenate([_initial(depths, y), y[0]])
    lo = np.concatenate([[BOUNDS["A"][0], BOUNDS["sigma_per_mm"][0], BOUNDS["beta_per_mm"][0]],
                         np.full(n, -0.5)])
    hi = np.concatenate([[BOUNDS["A"][1], BOUNDS["sigma_per_mm"][1], BOUNDS["beta_per_mm"][1]],
                         np.full(n, 2.0)])
    p0 = np.clip(p0, lo + 1e-9, hi - 1e-9)
    d = depths[:, None]

    def residual(p):
        A, s, b, K = p[0], p[1], p[2], p[3:]
        return (K[None, :] * np.exp(-s * d) + A * (1 - np.exp(-b * d)) - y).ravel()

    def jac(p):
        A, s, b, K = p[0], p[1], p[2], p[3:]
        es, eb = np.exp(-s * d), np.exp(-b * d)
        J = np.zeros((D, n, 3 + n))
        J[:, :, 0] = 1 - eb
        J[:, :, 1] = -d * K[None, :] * es
        J[:, :, 2] = A * d * eb
        idx = np.arange(n)
        J[:, idx, 3 + idx] = es
        return J.reshape(D * n, 3 + n)

    res = least_squares(residual, p0, jac=jac, bounds=(lo, hi), method="trf",
                        x_scale="jac", xtol=1e-12, ftol=1e-12, gtol=1e-12, max_nfev=2000)
    return res, lo, hi


def fit_airlight(nominal_linear: np.ndarray, measurements: dict[float, np.ndarray], *,
                 holdout: np.ndarray | None = None, seed: int = 0,
                 names: Sequence[str] | None = None) -> AirlightFit:
    """Fit ``A, sigma, beta`` per channel to patch measurements at several depths.

    Parameters
    ----------
    nominal_linear : (N, 3)
        The chart's nominal patch colours, linear RGB (for shape checks and the range check).
    measurements : dict depth_mm -> (N, 3)
        Sampled linear RGB of every patch at each depth; depth 0 is required, 3+ depths.
    holdout : (N,) bool, optional
        Patches left out of the fit and used to report CIEDE2000; default ~20 % chosen with
        ``seed``.
    names : N str, optional
        Patch names for the worst-patch list.

    Raises
    ------
    CalibrationError
        Fewer than 3 depths, no depth 0, bad shapes, a fit that did not converge, or a parameter
        on a bound.
    """
    from fab.colour import delta_e_2000, linear_to_srgb

    nominal = np.asarray(nominal_linear, float)
    depths, data = _check_inputs(nominal, measurements)
    n = len(nominal)
    holdout = _choose_holdout(n, seed) if holdout is None else np.asarray(holdout, bool)
    if holdout.shape != (n,):
        raise CalibrationError(f"holdout must be (N,) = ({n},) booleans, got {holdout.shape}")
    train = ~holdout
    if train.sum() < 5:
        raise CalibrationError(f"need at least 5 patches in the fit, got {int(train.sum())}")
    if holdout.sum() < 1:
        raise CalibrationError("need at least one held-out patch to report CIEDE2000")
    spread = np.ptp(data[0][train], axis=0)
    if (spread < 0.2).any():
        raise CalibrationError(f"the depth-0 patches span too little of the range to separate "
                               f"K from A (per-channel spread {np.round(spread, 3).tolist()})")

    params = np.zeros((3, 3))
    stds = np.zeros((3, 3))
    K = data[0].copy()
    rms, mx, nfev = np.zeros(3), np.zeros(3), []
    names_p = ("A", "sigma_per_mm", "beta_per_mm")
    for c, ch in enumerate(CHANNELS):
        y = data[:, train, c]
        res, lo, hi = _fit_channel(depths, y)
        if not res.success or res.status <= 0:
            raise CalibrationError(f"channel {ch}: the fit did not converge ({res.message})")
        p = res.x
        for j, pname in enumerate(names_p):
            span = hi[j] - lo[j]
            if p[j] - lo[j] < 1e-6 * span or hi[j] - p[j] < 1e-6 * span:
                side = "lower" if p[j] - lo[j] < 1e-6 * span else "upper"
                raise CalibrationError(
                    f"channel {ch}: {pname} = {p[j]:.6g} sits on its {side} bound "
                    f"[{lo[j]:g}, {hi[j]:g}]: the scans do not determine it (more or deeper "
                    f"depths, or check the scans' exposure)")
        m, npar = res.fun.size, p.size
        s2 = float(res.fun @ res.fun) / max(m - npar, 1)
        J = res.jac
        try:
            cov = s2 * np.linalg.inv(J.T @ J)
            std = np.sqrt(np.clip(np.diag(cov)[:3], 0, None))
        except np.linalg.LinAlgError:
            raise CalibrationError(f"channel {ch}: the fit is degenerate (singular Jacobian): "
                                   f"A, sigma and beta cannot be told apart from these depths") from None
        params[c], stds[c] = p[:3], std
        K[train, c] = p[3:]
        rms[c] = float(np.sqrt(np.mean(res.fun ** 2)))
        mx[c] = float(np.abs(res.fun).max())
        nfev.append(int(res.nfev))

    A, sig, beta = params[:, 0], params[:, 1], params[:, 2]
    # held-out prediction: K from the depth-0 measurement, the model at every other depth
    hidx = np.flatnonzero(holdout)
    names = tuple(names) if names is not None else tuple(f"patch {i}" for i in range(n))
    all_de, per_depth, pairs = [], {}, []
    for j, d in enumerate(depths):
        if d == 0:
            continue
        pred = data[0][hidx] * np.exp(-sig * d) + A * (1 - np.exp(-beta * d))
        ps, ms = linear_to_srgb(pred), linear_to_srgb(data[j][hidx])
        de = np.atleast_1d(delta_e_2000(ms, ps))
        per_depth[float(d)] = _stats(de)
        all_de.append(de)
        for k, i in enumerate(hidx):
            pairs.append((float(de[k]), int(i), float(d), ms[k], ps[k]))
    pairs.sort(key=lambda t: -t[0])
    worst = [{"index": i, "name": names[i], "depth_mm": d, "dE00": e,
              "measured_srgb": [float(v) for v in m], "predicted_srgb": [float(v) for v in p]}
             for e, i, d, m, p in pairs[:5]]
    return AirlightFit(A=A, sigma_per_mm=sig, beta_per_mm=beta, A_std=stds[:, 0],
                       sigma_std=stds[:, 1], beta_std=stds[:, 2],
                       depths_mm=tuple(float(d) for d in depths), K=K, holdout=holdout,
                       rms_residual=rms, max_residual=mx, n_train=int(train.sum()),
                       n_holdout=int(holdout.sum()), dE00=_stats(np.concatenate(all_de)),
                       dE00_per_depth=per_depth, worst=worst, nfev=tuple(nfev), names=names)
