"""Do the scans belong together? Checks that name the scan that does not fit.

A scan of another chart (one printed with another seed: the same fiducials, the patches
elsewhere), or two scans whose tile counts were swapped, still fit *something*: the least
squares just bend A, sigma and beta until the rms residual is 30 times the usual and held-out
patches are off by dE00 40. So, before the fit and after it:

1. **Same chart** (no model). Every scan of one chart is, patch for patch and per channel, an
   affine function of every other scan (``K'(d) = K exp(-sigma d) + A (1 - exp(-beta d))`` is
   affine in K), so the patch values of two scans correlate almost perfectly (> 0.999 on
   synthetic scans); a chart with the patches elsewhere correlates at about 0. The scans are
   grouped by agreement (correlation >= :data:`SAME_CHART_R`); any scan outside the largest
   group is named. The group is also checked against the nominal colours of chart.json (a
   printer distorts colour but keeps its order: >= :data:`LAYOUT_R`), which catches a whole set
   of scans of another chart.
2. **Tile counts** (no model). Against the depth-0 scan, scan j's patches have slope
   ``s_j = exp(-sigma N_j t)`` per channel (t: tile spacing), so ``-ln s_j`` must grow with N_j
   and be proportional to it. A scan whose attenuation is out of order is named (two that would
   be in order if their N were swapped are reported as swapped), and so is one whose attenuation
   says another tile count (``N_eff`` from the median attenuation per tile of all scans, off by
   more than half a tile and 4 standard errors).
3. **Against the fitted model**: each scan under tiles is predicted by the model fitted to the
   other scans; one whose rms residual is above ``max(`` :data:`RESIDUAL_FLOOR` ``, 4 x`` that
   fit's own ``)`` is named (with only 3 depths: the full fit's residual per scan against 4 x the
   median scan's).

Each check returns human messages that name the scan; ``[]`` means the scans agree.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["ScanValues", "same_chart_problems", "tile_count_problems", "fit_problems",
           "SAME_CHART_R", "LAYOUT_R", "RESIDUAL_FLOOR"]

SAME_CHART_R = 0.9     # scans of one chart: > 0.999 measured; another seed: |r| < 0.1
LAYOUT_R = 0.5         # depth-0 scan against chart.json's nominal colours
RESIDUAL_FLOOR = 0.01  # linear; a consistent set of synthetic scans: 0.0006-0.001 per scan


@dataclass(frozen=True)
class ScanValues:
    """One scan's patch measurements.

    Attributes
    ----------
    label : str
        How the user knows the scan (its file name).
    tiles : int
        N, the number of tiles over the chart the user said.
    depth_mm : float
    values : (P, 3) float
        Linear patch means in layout order (NaN where a patch fell outside the scan).
    """

    label: str
    tiles: int
    depth_mm: float
    values: np.ndarray

    def name(self) -> str:
        return f"{self.label} (N = {self.tiles})"


def _min_corr(a: np.ndarray, b: np.ndarray) -> float:
    """Smallest per-channel Pearson correlation of two (P, 3) arrays over rows finite in both.
    A channel with no spread in either carries no evidence and counts as 1."""
    ok = np.isfinite(a).all(1) & np.isfinite(b).all(1)
    if ok.sum() < 3:
        return 1.0
    rs = []
    for c in range(a.shape[1]):
        x, y = a[ok, c] - a[ok, c].mean(), b[ok, c] - b[ok, c].mean()
        den = np.sqrt((x @ x) * (y @ y))
        rs.append(1.0 if den < 1e-12 else float(x @ y / den))
    return min(rs)


def _main_group(scans: list[ScanValues]) -> tuple[list[int], np.ndarray]:
    """Indices of the largest group of mutually agreeing scans (ties: the one holding the
    shallowest scan), and the correlation matrix."""
    n = len(scans)
    C = np.ones((n, n))
    for i in range(n):
        for j in range(i + 1, n):
            C[i, j] = C[j, i] = _min_corr(scans[i].values, scans[j].values)
    agree = C >= SAME_CHART_R
    best: list[int] = []
    for i in sorted(range(n), key=lambda k: scans[k].depth_mm):
        group = [j for j in range(n) if agree[i, j]]
        if len(group) > len(best):
            best = group
    return best, C


def same_chart_problems(scans: list[ScanValues], nominal_linear: np.ndarray | None = None,
                        layout_name: str = "chart.json") -> list[str]:
    """Check 1: every scan shows the same chart, and that chart is the layout's.

    Parameters
    ----------
    scans : ScanValues, any order
    nominal_linear : (P, 3), optional
        The layout's nominal patch colours, linear.
    layout_name : str
        Names the layout in the message.
    """
    if len(scans) < 2:
        return []
    group, C = _main_group(scans)
    problems = []
    if len(group) < 2:
        return ["the scans do not show one chart: no two of them have patch colours that "
                f"follow each other (correlations {_fmt_r(C[np.triu_indices(len(scans), 1)])}); "
                "are they all scans of the chart in this folder?"]
    others = ", ".join(scans[j].label for j in group)
    for i, s in enumerate(scans):
        if i in group:
            continue
        r = float(np.median(C[i, group]))
        problems.append(f"{s.name()} does not show the same chart as {others}: its patch colours "
                        f"do not follow theirs (correlation {r:.2f}; scans of one chart: above "
                        f"{SAME_CHART_R}); a chart printed with another --seed, or another chart?")
    if nominal_linear is not None:
        first = min(group, key=lambda j: scans[j].depth_mm)
        r = _min_corr(scans[first].values, np.asarray(nominal_linear, float))
        if r < LAYOUT_R:
            problems.append(f"{scans[first].name()} does not show the chart in {layout_name}: its "
                            f"patch colours do not follow that layout (correlation {r:.2f}); was "
                            "the chart printed from another chart.json or --seed?")
    return problems


def _fmt_r(values) -> str:
    return ", ".join(f"{v:.2f}" for v in values)


def _log_slopes(ref: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per channel ln(slope) of y on ref (least squares) and its standard error."""
    ok = np.isfinite(ref).all(1) & np.isfinite(y).all(1)
    ls, se = np.full(3, np.nan), np.full(3, np.inf)
    for c in range(3):
        x, v = ref[ok, c], y[ok, c]
        if len(x) < 4 or np.ptp(x) < 1e-6:
            continue
        X = np.c_[x, np.ones_like(x)]
        coef, *_ = np.linalg.lstsq(X, v, rcond=None)
        r = v - X @ coef
        s2 = float(r @ r) / max(len(x) - 2, 1)
        var = s2 * np.linalg.inv(X.T @ X)[0, 0]
        if coef[0] > 0:
            ls[c] = np.log(coef[0])
            se[c] = np.sqrt(var) / coef[0]
    return ls, se


def _order_if_swapped(idx: list[int], i: int, j: int, a: np.ndarray, clear) -> bool:
    """Would the attenuations be in N order (no clear inversion) if scans i and j swapped N?"""
    order = list(idx)
    pi, pj = order.index(i), order.index(j)
    order[pi], order[pj] = j, i
    return not any(clear(order[p], order[q]) for p in range(len(order))
                   for q in range(p + 1, len(order)))


def tile_count_problems(scans: list[ScanValues]) -> list[str]:
    """Check 2: each scan's attenuation against the depth-0 scan agrees with its N.

    Scans of another chart should be left out first (:func:`same_chart_problems`).
    """
    zero = [s for s in scans if s.tiles == 0]
    deep = sorted((s for s in scans if s.tiles > 0), key=lambda s: s.tiles)
    if len(zero) != 1 or len(deep) < 2:
        return []
    ref = zero[0].values
    att, err = [], []
    for s in deep:
        ls, se = _log_slopes(ref, s.values)
        att.append(-ls)      # attenuation per channel, > 0 under tiles
        err.append(se)
    att, err = np.array(att), np.array(err)           # (D, 3)
    ok = np.isfinite(att).all(1)
    if ok.sum() < 2:
        return []
    a = att.mean(axis=1)                               # mean over channels
    e = np.sqrt((err ** 2).mean(axis=1)) / np.sqrt(3)
    problems: list[str] = []
    named: set[int] = set()

    # order: more tiles must attenuate more (beyond 3 combined standard errors)
    idx = [i for i in range(len(deep)) if ok[i]]
    by_att = sorted(idx, key=lambda i: a[i])
    if by_att != idx:
        def clear(i, j):  # i before j in N order but clearly more attenuated
            return a[i] - a[j] > 3 * np.hypot(e[i], e[j])
        bad = sorted({k for i in idx for j in idx if i < j and clear(i, j) for k in (i, j)})
        swaps = [(i, j) for i in idx for j in idx if i < j and _order_if_swapped(idx, i, j, a, clear)]
        if len(swaps) == 1:
            i, j = swaps[0]
            problems.append(f"{deep[i].name()} and {deep[j].name()} look swapped: "
                            f"{deep[i].label} is attenuated like N = {deep[j].tiles} and "
                            f"{deep[j].label} like N = {deep[i].tiles}")
            named.update(bad)
        elif bad:
            problems.append("the attenuation of " + ", ".join(deep[k].name() for k in bad) +
                            " does not grow with N: are the tile counts right?")
            named.update((i, j))

    # proportional: -ln(slope) = sigma N t, so attenuation per tile is the same in every scan
    per_tile = att / np.array([s.tiles for s in deep], float)[:, None]
    keep = [i for i in idx if i not in named]
    if len(keep) >= 2:
        ref_rate = np.median(per_tile[keep], axis=0)
        if (ref_rate > 0).all():
            for i in keep:
                n_eff = float(np.mean(att[i] / ref_rate))
                se_n = float(np.sqrt(np.mean((err[i] / ref_rate) ** 2)))
                n = deep[i].tiles
                if abs(n_eff - n) > max(0.5, 4 * se_n):
                    problems.append(f"{deep[i].name()} is attenuated like N = {n_eff:.1f}, not "
                                    f"{n}: is its tile count right?")
    return problems


def _rms(fit, s: ScanValues) -> float:
    pred = fit.predict(s.depth_mm)
    v = np.asarray(s.values, float)
    return float(np.sqrt(np.nanmean((pred - v) ** 2))) if v.shape == pred.shape else float("nan")


def fit_problems(fit, scans: list[ScanValues], nominal_linear: np.ndarray | None = None,
                 seed: int = 0) -> list[str]:
    """Check 3: scans the model does not explain.

    With 4 or more depths, each scan under tiles is predicted by the model fitted to the *other*
    scans (a bad scan bends the fit that includes it, spreading its error over its neighbours);
    it is named when that prediction's rms residual (all patches) exceeds
    ``max(RESIDUAL_FLOOR, 4 x`` the rms of that fit on its own scans ``)``. (When the full fit
    explains every scan within half the floor there is nothing to look into.) With 3 depths (none
    can be left out) the full ``fit``'s rms per scan is compared with ``max(RESIDUAL_FLOOR, 4 x``
    the median scan's ``)``.
    """
    from .fit import CalibrationError, fit_airlight

    deep = [s for s in scans if s.tiles > 0]
    nominal = fit.K if nominal_linear is None else np.asarray(nominal_linear, float)
    problems = []
    full = np.array([_rms(fit, s) for s in scans])
    if np.nanmax(full) <= RESIDUAL_FLOOR / 2:
        return []        # the full fit explains every scan: nothing to look into
    if len(scans) >= 4:
        for s in deep:
            rest = [r for r in scans if r is not s]
            try:
                loo = fit_airlight(nominal, {r.depth_mm: r.values for r in rest}, seed=seed)
            except CalibrationError:
                continue
            inside = float(np.sqrt(np.mean([_rms(loo, r) ** 2 for r in rest])))
            out = _rms(loo, s)
            limit = max(RESIDUAL_FLOOR, 4 * inside)
            if out > limit:
                problems.append(f"{s.name()} does not follow the model fitted to the other scans: "
                                f"rms residual {out:.4f} (theirs {inside:.4f}; limit {limit:.4f})")
        return problems
    rms = full
    limit = max(RESIDUAL_FLOOR, 4 * float(np.nanmedian(rms)))
    return [f"{s.name()} does not follow the fitted model: rms residual {r:.4f} (limit {limit:.4f})"
            for s, r in zip(scans, rms) if r > limit]
