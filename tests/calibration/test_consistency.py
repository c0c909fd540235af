"""Scans that do not belong together are named (calibration.consistency), on analytic data.

The measurements are made here from the airlight model with known parameters (not by the code
under test); a scan of another chart is the same patches in another order (what another chart
seed prints), a wrong N is a scan made at another depth.
"""

from __future__ import annotations

import numpy as np
import pytest

from calibration.consistency import (ScanValues, fit_problems, same_chart_problems,
                                     tile_count_problems)
from calibration.fit import fit_airlight

A = np.array([0.55, 0.60, 0.68])
SIGMA = np.array([0.040, 0.050, 0.060])
BETA = np.array([0.030, 0.036, 0.045])
T = 3.302  # mm per tile


def _K(n=80, seed=0):
    rng = np.random.default_rng(seed)
    K = rng.uniform(0, 1, (n, 3))
    K[:4], K[4:8] = 0.0, 1.0
    return K


def _seen(K, tiles, rng, noise=0.001):
    d = tiles * T
    return K * np.exp(-SIGMA * d) + A * (1 - np.exp(-BETA * d)) + rng.normal(0, noise, K.shape)


def _scans(made_at, said=None, K=None, other=None, seed=1):
    """ScanValues for scans made at ``made_at`` tiles, labelled with ``said`` tile counts;
    ``other``: index of a scan that shows the patches in another order."""
    K = _K() if K is None else K
    said = made_at if said is None else said
    rng = np.random.default_rng(seed)
    out = []
    for i, (m, s) in enumerate(zip(made_at, said)):
        k = K[np.random.default_rng(99).permutation(len(K))] if i == other else K
        out.append(ScanValues(f"scan_{i}.png", s, s * T, _seen(k, m, rng)))
    return out


def test_consistent_scans_pass():
    scans = _scans((0, 1, 2, 4, 8))
    assert same_chart_problems(scans, _K()) == []
    assert tile_count_problems(scans) == []
    fit = fit_airlight(_K(), {s.depth_mm: s.values for s in scans}, seed=0)
    assert fit_problems(fit, scans) == []


@pytest.mark.parametrize("other", [0, 3])
def test_another_chart_is_named(other):
    scans = _scans((0, 1, 2, 4, 8), other=other)
    problems = same_chart_problems(scans, _K())
    assert len(problems) == 1 and problems[0].startswith(f"scan_{other}.png (N = {scans[other].tiles}) "
                                                        "does not show the same chart"), problems


def test_all_scans_of_another_chart_do_not_match_the_layout():
    K = _K()
    scans = _scans((0, 1, 2, 4), K=K[np.random.default_rng(5).permutation(len(K))])
    problems = same_chart_problems(scans, K, "cal/chart.json")
    assert len(problems) == 1 and "does not show the chart in cal/chart.json" in problems[0]


@pytest.mark.parametrize("made,said,pair", [
    ((0, 1, 4, 2, 8), (0, 1, 2, 4, 8), ("scan_2.png (N = 2)", "scan_3.png (N = 4)")),
    ((0, 2, 1, 4, 8), (0, 1, 2, 4, 8), ("scan_1.png (N = 1)", "scan_2.png (N = 2)")),
    ((0, 8, 2, 4, 1), (0, 1, 2, 4, 8), ("scan_1.png (N = 1)", "scan_4.png (N = 8)")),
    ((0, 2, 1), (0, 1, 2), ("scan_1.png (N = 1)", "scan_2.png (N = 2)")),
])
def test_swapped_tile_counts_are_named(made, said, pair):
    problems = tile_count_problems(_scans(made, said))
    assert len(problems) == 1 and "look swapped" in problems[0], problems
    assert problems[0].startswith(f"{pair[0]} and {pair[1]}")


def test_a_wrong_tile_count_is_named():
    problems = tile_count_problems(_scans((0, 1, 2, 3, 8), (0, 1, 2, 4, 8)))
    assert len(problems) == 1 and problems[0].startswith("scan_3.png (N = 4) is attenuated like N = 3.0")


def test_fit_residual_check_names_a_scan_the_model_does_not_explain():
    """A scan 8 % too bright everywhere (another exposure) is still the same chart in the right
    order, so only the model can tell."""
    scans = _scans((0, 1, 2, 4, 8))
    bright = ScanValues(scans[2].label, 2, 2 * T, np.clip(scans[2].values * 1.08 + 0.03, 0, None))
    scans[2] = bright
    fit = fit_airlight(_K(), {s.depth_mm: s.values for s in scans}, seed=0)
    problems = fit_problems(fit, scans, _K())
    assert any(p.startswith("scan_2.png (N = 2) does not follow the model fitted to the other scans") for p in problems), problems
