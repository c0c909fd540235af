"""Optimisation over the viewing cone: where every layer prints and what it prints, together.

The look from view v (:mod:`fab.appearance.look`) composites the layers front to back. With the
nearest-pixel shift ``s_k(v)`` of :func:`fab.evaluate.layer_offsets`, output pixel p sees pixel
``q = p + s_k`` of layer k with coverage ``a_k = alpha_k(q)`` and colour
``c_k = K_k(q) E_k(q) t_k(v) + d_k(v)`` (printed colour K, lit fraction E, the medium's
transmittance t and airlight d at that depth and angle)::

    out(p) = sum_k T_k a_k c_k + T_L B,     T_k = prod_{j<k} (1 - a_j)

with B what is seen behind the last tile. The objective, summed over a set of views weighted as
a viewer walks around the stack, is

    sum_v w_v / N_v sum_p [ covered: |f(out) - f(target)|^2 + mu_c (1 - acc)^2 ;
                            outside the silhouette: mu_g acc^2 ]

with ``f(x) = (x + eps)^(1/3)`` per channel (a lightness-like scale, so that a dark slot weighs
what the eye sees of it), ``acc = 1 - T_L`` the coverage met along the ray, and the target of a
covered pixel what the ray should show (the stack's own intended look from that view, or the
mesh's colour: :func:`optimise_stack`) brought into the starting look's light level and contrast
by a grey gain and offset (:func:`judged_aims`). The crack term keeps every ray that meets
the mesh on printed pixels; the ghost term keeps ink off rays that miss it.

**Gradients** are analytic. Front to back gives ``T_k``; back to front the light seen behind
layer k, ``S_{k+1}`` (``S_L = B``, ``S_k = a_k c_k + (1 - a_k) S_{k+1}``), so that
``d out / d a_k = T_k (c_k - S_{k+1})`` and ``d out / d c_k = T_k a_k``. The lit fraction depends
on the coverage in front: its adjoint (:mod:`fab.appearance.lit_adjoint`) carries the gradient in
the light each layer receives back to the coverage of the layers in front, so the optimiser sees
that thinning a front layer lights the ones behind. L-BFGS-B keeps every coverage and colour in
[0, 1].
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np
from scipy import ndimage, optimize

from fab.absorption import AirlightModel
from fab.appearance.look import back_depth_mm, medium_terms
from fab.appearance.refine import ViewTarget
from fab.appearance.lit_adjoint import LitWithAdjoint
from fab.evaluate import band_px, layer_offsets, silhouette_bands

__all__ = ["OptimiseOptions", "OptimisedStack", "optimisation_views", "judged_aims", "grey_gain_offset", "ViewAim",
           "StackObjective",
           "optimise_over_views", "optimise_stack", "fill_unprinted", "salient_pixels",
           "OPTIMISE_MODES", "COVERAGES"]

#: ``--optimise``: over a set of views across the cone, or not at all.
OPTIMISE_MODES = ("views", "none")
#: What coverage the optimiser may give the printers.
COVERAGES = ("binary", "continuous")

LitFunction = Callable[[np.ndarray], "LitWithAdjoint"]
Progress = Callable[[str, int, int], None]


@dataclass(frozen=True)
class OptimiseOptions:
    """Parameters of the optimisation over views.

    Attributes
    ----------
    rings : tuple of (theta_deg, azimuths, weight)
        Oblique views: each angle at ``azimuths`` evenly spaced azimuths (offset by half a step
        from one ring to the next), the ring's ``weight`` shared among them. Straight on is
        always a view.
    straight_on_weight : float
        Weight of the straight-on view.
    crack_weight, ghost_weight : float
        mu_c and mu_g of the objective.
    iterations : int
        L-BFGS-B iterations.
    directions, px_per_spacing : int, float
        Directions and working-grid cells per layer spacing of the lit fraction inside the
        optimisation (coarser than the judge's: the solve needs the trend; the result is judged
        with the full lit fraction).
    colour : bool
        Optimise the printed colour as well as the coverage.
    eps : float
        Offset of the lightness-like scale f.
    coverage : {"binary", "continuous"}
        What the printers are given. ``"binary"`` (what the drivers print today: ink where
        coverage is at least 0.5): the solve is pushed towards 0 or 1 by ``binary_weight``, the
        coverage is then thresholded and the colour solved again on it. ``"continuous"`` keeps
        partial coverage, which only a driver that halftones the white underbase can print.
    binary_weight : float
        Weight of ``mean alpha (1 - alpha)`` over the inked region in the binary solve.
    polish_iterations : int
        L-BFGS-B iterations of the colour on the thresholded coverage.
    keep_salient : bool
        Hold the coverage of salient pixels (:func:`salient_pixels`), so that salient seams are
        no more than the min-cut left.
    """

    rings: tuple = ((15.0, 4, 1.0), (30.0, 4, 1.0), (40.0, 4, 1.0))
    straight_on_weight: float = 1.5
    crack_weight: float = 0.3
    ghost_weight: float = 0.3
    iterations: int = 60
    directions: int = 128
    px_per_spacing: float = 6.0
    colour: bool = True
    eps: float = 0.02
    coverage: str = "binary"
    binary_weight: float = 0.05
    polish_iterations: int = 30
    keep_salient: bool = True


def optimisation_views(options: OptimiseOptions, theta_max_deg: float) -> list[tuple[float, float, float]]:
    """(theta, phi, weight) of the views optimised over: straight on, then every ring (angles
    clipped to ``theta_max_deg``)."""
    views = [(0.0, 0.0, float(options.straight_on_weight))]
    for i, (theta, azimuths, weight) in enumerate(options.rings):
        theta = min(float(theta), float(theta_max_deg))
        if theta <= 0 or azimuths < 1 or weight <= 0:
            continue
        step = 360.0 / azimuths
        views += [(theta, ((j + 0.5 * (i % 2)) * step) % 360.0, float(weight) / azimuths) for j in range(azimuths)]
    return views


@dataclass
class ViewAim:
    """What one view should look like on the output grid.

    Attributes
    ----------
    theta_deg, phi_deg, weight : float
    target : (H, W, 3) float32
        Linear RGB wanted where the mesh is hit.
    covered : (H, W) bool
        Where the ray meets the mesh.
    outside : (H, W) bool
        Where ink would be a ghost: outside the silhouette dilated by one layer spacing's shift.
    """

    theta_deg: float
    phi_deg: float
    weight: float
    target: np.ndarray
    covered: np.ndarray
    outside: np.ndarray


def grey_gain_offset(look: np.ndarray, albedo: np.ndarray) -> tuple[float, float]:
    """One gain and one offset for all three channels (least squares, linear RGB) that bring
    ``look`` (N, 3) closest to ``albedo`` (N, 3): ``albedo ~ gain * look + offset``. Grey, so
    that a target derived from it keeps the albedo's hue (a per-channel fit would forgive, and
    so aim at, a tinted look)."""
    x = np.asarray(look, np.float64).ravel()
    y = np.asarray(albedo, np.float64).ravel()
    if x.size == 0 or float(np.var(x)) < 1e-12:
        return 1.0, float(np.mean(y - x)) if x.size else 0.0
    gain = float(np.mean((x - x.mean()) * (y - y.mean()))) / float(np.var(x))
    gain = gain if gain > 1e-3 else 1.0
    return gain, float(y.mean() - gain * x.mean())


def judged_aims(meshes: list[ViewTarget], weights, looks, coverages, spacing_px: float) -> list[ViewAim]:
    """Each view's target: the look that a grey adaptation of the starting stack's look (one
    gain and one offset, :func:`grey_gain_offset`, fitted where the stack covers the mesh) maps
    onto the mesh's colour exactly, ``(albedo - offset) / gain``.

    Aiming there leaves the starting look's light level and contrast as they are (the judge
    forgives them, and the depth-graded targets chose them) and spends the optimisation on what the
    judge does not forgive: each pixel's difference from the mesh once the view is adapted.

    Parameters
    ----------
    meshes : list of ViewTarget
        The mesh from each view.
    weights : sequence of float
        One per view.
    looks : sequence of (H, W, 3) float
        The starting stack's look from each view (:func:`fab.appearance.look.render_look`).
    coverages : sequence of (H, W) float
        Its accumulated coverage along each ray.
    spacing_px : float
        Layer spacing in pixels: ink beyond the silhouette dilated by the judge's band
        (:func:`fab.evaluate.band_px`) is a ghost.
    """
    out = []
    for mesh, weight, look, coverage in zip(meshes, weights, looks, coverages):
        mask = mesh.covered & (np.asarray(coverage) >= 0.5)
        gain, offset = grey_gain_offset(np.asarray(look)[mask], mesh.albedo[mask])
        target = np.where(mesh.covered[..., None], (mesh.albedo - offset) / gain, 0.0)
        _, dilated = silhouette_bands(mesh.covered, band_px(spacing_px, mesh.theta_deg))
        out.append(ViewAim(mesh.theta_deg, mesh.phi_deg, float(weight),
                           np.clip(target, 0.0, None).astype(np.float32), mesh.covered.copy(), ~dilated))
    return out


class StackObjective:
    """The objective of the module docstring and its gradient in the coverage, the printed colour
    and the lit fraction.

    Parameters
    ----------
    aims : list of ViewAim
    z_mm : (L,) float
    pitch_mm : float
    model : AirlightModel or None
    shape : (L, H, W)
    options : OptimiseOptions
    """

    def __init__(self, aims: list[ViewAim], z_mm, pitch_mm: float, model: AirlightModel | None,
                 shape: tuple[int, int, int], options: OptimiseOptions):
        self.aims = aims
        self.z = np.asarray(z_mm, np.float64)
        self.options = options
        self.L, self.H, self.W = shape
        self.shifts = [layer_offsets(self.z, pitch_mm, a.theta_deg, a.phi_deg) for a in aims]
        self.terms = []
        for a in aims:
            per_layer = [medium_terms(model, self.z[k] - self.z[0], a.theta_deg) for k in range(self.L)]
            t_back, air_back = medium_terms(model, back_depth_mm(self.z), a.theta_deg)
            self.terms.append(([p[0].astype(np.float32) for p in per_layer],
                               [p[1].astype(np.float32) for p in per_layer], air_back.astype(np.float32)))
        total = sum(a.weight for a in aims)
        self.norm = [a.weight / total / max(int(a.covered.sum()), 1) for a in aims]
        eps = np.float32(options.eps)
        self.f_target = [np.cbrt(a.target + eps) for a in aims]

    def _box(self, v: int, alpha: np.ndarray) -> tuple[int, int, int, int]:
        """Output rows and columns [r0, r1) x [c0, c1) of view v where anything can matter: the
        silhouette dilated by the ghost band, and every pixel that sees ink now (ink elsewhere
        has no gradient, so it cannot grow there)."""
        keep = ~self.aims[v].outside
        rows, cols = [np.flatnonzero(keep.any(axis=1))], [np.flatnonzero(keep.any(axis=0))]
        for k in range(self.L):
            inked = alpha[k] > 0
            if not inked.any():
                continue
            dr, dc = self.shifts[v][k]
            rows.append(np.flatnonzero(inked.any(axis=1)) - int(dr))
            cols.append(np.flatnonzero(inked.any(axis=0)) - int(dc))
        rows, cols = np.concatenate(rows), np.concatenate(cols)
        if rows.size == 0 or cols.size == 0:
            return 0, 0, 0, 0
        r0, r1 = max(int(rows.min()), 0), min(int(rows.max()) + 1, self.H)
        c0, c1 = max(int(cols.min()), 0), min(int(cols.max()) + 1, self.W)
        return r0, max(r1, r0), c0, max(c1, c0)

    @staticmethod
    def _span(lo: int, hi: int, n: int, shift: int):
        """(box-relative output slice, layer slice) of output indices [lo, hi) that see layer
        index ``i + shift`` inside [0, n), or None."""
        a, b = max(lo, -shift), min(hi, n - shift)
        if b <= a:
            return None
        return slice(a - lo, b - lo), slice(a + shift, b + shift)

    def value_and_grad(self, alpha: np.ndarray, colour: np.ndarray,
                       lit: np.ndarray) -> tuple[float, np.ndarray, np.ndarray, np.ndarray]:
        """Objective and its gradient in the coverage (L, H, W), the colour (L, H, W, 3) and the
        lit fraction (L, H, W)."""
        L, H, W = self.L, self.H, self.W
        lit = np.asarray(lit, np.float32)
        g_lit = np.zeros((L, H, W), np.float32)
        eps = np.float32(self.options.eps)
        g_alpha = np.zeros((L, H, W), np.float32)
        g_colour = np.zeros((L, H, W, 3), np.float32)
        mu_c, mu_g = self.options.crack_weight, self.options.ghost_weight
        total = 0.0
        for v, aim in enumerate(self.aims):
            transmit, air, air_back = self.terms[v]
            r0, r1, c0, c1 = self._box(v, alpha)
            h, w = r1 - r0, c1 - c0
            if h == 0 or w == 0:
                continue
            A = np.zeros((L, h, w), np.float32)
            C = np.zeros((L, h, w, 3), np.float32)
            slices = []
            for k in range(L):
                dr, dc = self.shifts[v][k]
                rows, cols = self._span(r0, r1, H, int(dr)), self._span(c0, c1, W, int(dc))
                slices.append((rows, cols))
                if rows is None or cols is None:
                    continue
                A[k, rows[0], cols[0]] = alpha[k, rows[1], cols[1]]
                C[k, rows[0], cols[0]] = (colour[k, rows[1], cols[1]] * lit[k, rows[1], cols[1], None]
                                          * transmit[k] + air[k])
            T = np.empty((L + 1, h, w), np.float32)
            T[0] = 1.0
            for k in range(L):
                T[k + 1] = T[k] * (1.0 - A[k])
            out = np.einsum("khw,khwc->hwc", T[:L] * A, C) + T[L][..., None] * air_back
            acc = 1.0 - T[L]
            cov, outside = aim.covered[r0:r1, c0:c1], aim.outside[r0:r1, c0:c1]
            f_out = np.cbrt(out + eps)
            diff = np.where(cov[..., None], f_out - self.f_target[v][r0:r1, c0:c1], 0.0)
            crack = np.where(cov, 1.0 - acc, 0.0)
            ghost = np.where(outside, acc, 0.0)
            n = self.norm[v]
            total += n * float(np.sum(diff * diff) + mu_c * np.sum(crack * crack) + mu_g * np.sum(ghost * ghost))
            # rays outside the box see no ink: their ghost and crack terms are constants
            total += n * mu_c * float(np.count_nonzero(aim.covered) - np.count_nonzero(cov))
            g_out = (n * 2.0 * diff / (3.0 * f_out * f_out)).astype(np.float32)
            # d acc / d a_k = T_k prod_{j>k}(1 - a_j): carried as R back to front
            g_acc = (n * 2.0 * (mu_g * ghost - mu_c * crack)).astype(np.float32)
            S = np.empty((h, w, 3), np.float32)
            S[...] = air_back
            R = np.ones((h, w), np.float32)  # prod_{j>k} (1 - a_j)
            for k in range(L - 1, -1, -1):
                rows, cols = slices[k]
                if rows is None or cols is None:
                    S *= (1.0 - A[k])[..., None]
                    S += A[k][..., None] * C[k]
                    R *= 1.0 - A[k]
                    continue
                out_r, out_c, lay_r, lay_c = rows[0], cols[0], rows[1], cols[1]
                Ck, Sk, gk = C[k, out_r, out_c], S[out_r, out_c], g_out[out_r, out_c]
                gA = np.einsum("hwc,hwc->hw", gk, Ck) - np.einsum("hwc,hwc->hw", gk, Sk)
                gA += g_acc[out_r, out_c] * R[out_r, out_c]
                gA *= T[k, out_r, out_c]
                g_alpha[k, lay_r, lay_c] += gA
                seen = gk * ((T[k, out_r, out_c] * A[k, out_r, out_c])[..., None] * transmit[k])
                g_colour[k, lay_r, lay_c] += seen * lit[k, lay_r, lay_c, None]
                g_lit[k, lay_r, lay_c] += np.einsum("hwc,hwc->hw", seen, colour[k, lay_r, lay_c])
                S *= (1.0 - A[k])[..., None]
                S += A[k][..., None] * C[k]
                R *= 1.0 - A[k]
        return total, g_alpha, g_colour, g_lit


@dataclass
class OptimisedStack:
    """The stack after the optimisation, and what it cost.

    Attributes
    ----------
    alpha : (L, H, W) float32
    colour : (L, H, W, 3) float32
        Linear RGB to print.
    lit : (L, H, W) float32
        The lit fraction of the final coverage.
    record : dict
        JSON-able: views, the objective per round, iterations, seconds.
    """

    alpha: np.ndarray
    colour: np.ndarray
    lit: np.ndarray
    record: dict = field(default_factory=dict)


def fill_unprinted(colour: np.ndarray, alpha: np.ndarray) -> np.ndarray:
    """(L, H, W, 3) float32: the colour with every unprinted pixel given the colour of the nearest
    printed pixel of its layer, so that coverage grown there starts from a colour its
    neighbourhood shows (the gradient in coverage sees what printing there would add)."""
    out = np.array(colour, np.float32, copy=True)
    for k in range(alpha.shape[0]):
        inked = alpha[k] > 0
        if inked.all() or not inked.any():
            continue
        _, (rows, cols) = ndimage.distance_transform_edt(~inked, return_indices=True)
        out[k] = out[k][rows, cols]
    return out


def optimise_over_views(alpha: np.ndarray, colour: np.ndarray, aims: list[ViewAim], z_mm, pitch_mm: float,
                        model: AirlightModel | None, lit_of: LitFunction,
                        options: OptimiseOptions = OptimiseOptions(),
                        progress: Progress | None = None, frozen: np.ndarray | None = None) -> OptimisedStack:
    """Coverage and colour that minimise the objective over ``aims``, from the given stack.

    Parameters
    ----------
    alpha : (L, H, W) float
        Starting coverage (mean-view's).
    colour : (L, H, W, 3) float
        Starting printed colour, linear RGB (the look correction's).
    aims : list of ViewAim
    z_mm : (L,) float
    pitch_mm : float
    model : AirlightModel or None
    lit_of : callable
        Coverage (L, H, W) -> :class:`fab.appearance.lit_adjoint.LitWithAdjoint`, the lit fraction
        as the look uses it and its adjoint.
    options : OptimiseOptions
    progress : callable(stage, done, total), optional
        Called after every L-BFGS-B iteration.
    frozen : (H, W) bool, optional
        Pixels whose coverage stays as given on every layer (the salient features the min-cut
        kept on one layer).

    Returns
    -------
    OptimisedStack
    """
    a = np.clip(np.asarray(alpha, np.float32), 0.0, 1.0).copy()
    K = fill_unprinted(np.clip(np.asarray(colour, np.float32), 0.0, 1.0), a)
    t_start = time.perf_counter()
    objective = StackObjective(aims, z_mm, pitch_mm, model, a.shape, options)
    n_inked = max(int(np.count_nonzero(a)), 1)
    record: dict = {"views": [[round(x.theta_deg, 2), round(x.phi_deg, 2), round(x.weight, 4)] for x in aims],
                    "coverage": options.coverage, "stages": []}
    if options.coverage not in COVERAGES:
        raise ValueError(f"unknown coverage {options.coverage!r}: expected one of {', '.join(COVERAGES)}")
    binary = options.coverage == "binary"
    total = int(options.iterations) + (int(options.polish_iterations) if binary else 0)
    counter = _Steps(progress, total)
    fixed = None if frozen is None else np.broadcast_to(np.asarray(frozen, bool), a.shape)
    a, K, stage = _solve(objective, lit_of, a, K, True, options.colour, options.iterations,
                         options.binary_weight if binary else 0.0, n_inked, counter, fixed)
    record["stages"].append({"name": "coverage and colour", **stage})
    if binary:
        a = (a >= 0.5).astype(np.float32)
        a, K, stage = _solve(objective, lit_of, a, K, False, True, options.polish_iterations, 0.0, n_inked,
                             counter, None)
        record["stages"].append({"name": "colour on the binarised coverage", **stage})
    record["seconds"] = round(time.perf_counter() - t_start, 2)
    counter.finish()
    return OptimisedStack(a, K, lit_of(a).lit, record)


class _Steps:
    """Counts L-BFGS-B iterations across the stages for the progress bar."""

    def __init__(self, progress: Progress | None, total: int):
        self.progress, self.total, self.done = progress, max(int(total), 1), 0

    def step(self, *_):
        self.done = min(self.done + 1, self.total - 1)
        if self.progress is not None:
            self.progress("optimisation over views", self.done, self.total)

    def finish(self):
        if self.progress is not None:
            self.progress("optimisation over views", self.total, self.total)


def _solve(objective: StackObjective, lit_of: LitFunction, a: np.ndarray, K: np.ndarray, free_alpha: bool,
           free_colour: bool, iterations: int, binary_weight: float, n_inked: int, counter: "_Steps",
           fixed: np.ndarray | None):
    """One L-BFGS-B solve over the free variables (coverage held where ``fixed``); (alpha, colour,
    record of the stage)."""
    L, H, W = a.shape
    n_a = a.size if free_alpha else 0
    evaluations = 0

    def unpack(x):
        aa = x[:n_a].reshape(L, H, W).astype(np.float32) if free_alpha else a
        kk = x[n_a:].reshape(L, H, W, 3).astype(np.float32) if free_colour else K
        return aa, kk

    def fun(x):
        nonlocal evaluations
        evaluations += 1
        aa, kk = unpack(x)
        light = lit_of(aa)
        value, ga, gk, gl = objective.value_and_grad(aa, kk, light.lit)
        parts = []
        if free_alpha:
            ga += light.coverage_gradient(gl)
            if binary_weight:
                value += float(binary_weight * np.sum(aa * (1.0 - aa))) / n_inked
                ga += np.float32(binary_weight / n_inked) * (1.0 - 2.0 * aa)
            parts.append(ga.ravel())
        if free_colour:
            parts.append(gk.ravel())
        return value, np.concatenate(parts).astype(np.float64)

    x0 = np.concatenate(([a.ravel()] if free_alpha else []) + ([K.ravel()] if free_colour else [])).astype(np.float64)
    if x0.size == 0 or iterations <= 0:
        return a, K, {"iterations": 0, "evaluations": 0}
    start = fun(x0)[0]
    lower, upper = np.zeros_like(x0), np.ones_like(x0)
    if free_alpha and fixed is not None:
        held = np.flatnonzero(fixed.ravel())
        lower[held] = upper[held] = x0[held]
    result = optimize.minimize(fun, x0, jac=True, method="L-BFGS-B", bounds=optimize.Bounds(lower, upper),
                               callback=counter.step,
                               options={"maxiter": int(iterations), "maxcor": 10, "ftol": 1e-12, "gtol": 1e-12})
    a, K = unpack(result.x)
    return a.copy(), K.copy(), {"start": round(float(start), 6), "end": round(float(result.fun), 6),
                                "iterations": int(result.nit), "evaluations": evaluations}


def salient_pixels(alpha: np.ndarray, straight_on: ViewTarget, quantile: float = 0.9) -> np.ndarray:
    """(H, W) bool: the pixels whose coverage the optimisation holds, so that no layer boundary
    moves onto a salient feature. Salient as :func:`fab.surface.seams.salient_seams` counts it (the top
    ``1 - quantile`` of the straight-on image's saliency over the covered pixels), grown by one
    pixel: a seam pixel is one whose neighbour shows another layer."""
    from fab.colour import linear_to_srgb
    from fab.surface.graphcut import saliency
    from fab.surface.seams import front_layer_index

    covered = front_layer_index(alpha) >= 0
    if not covered.any():
        return np.zeros(covered.shape, bool)
    sal = saliency(linear_to_srgb(straight_on.albedo).astype(np.float32), covered, (5.0, 1.0))
    salient = covered & (sal >= float(np.quantile(sal[covered], quantile)))
    return ndimage.binary_dilation(salient, np.ones((3, 3), bool))


def _upsample_bilinear(image: np.ndarray, height: int, width: int) -> np.ndarray:
    """(h, w, ...) -> (height, width, ...) by bilinear interpolation between cell centres."""
    from fab.appearance.lit import linear_weights

    h, w = image.shape[:2]
    wy, wx = linear_weights(height, h, h / height), linear_weights(width, w, w / width)
    flat = image.reshape(h, w, -1)
    out = np.stack([np.asarray(wy @ (wx @ flat[..., c].T).T, np.float32) for c in range(flat.shape[2])], axis=-1)
    return out.reshape((height, width) + image.shape[2:])


def _judged_views(aims: list[ViewAim], meshes: list[ViewTarget], looks) -> list[dict]:
    """Per view: the judge's adapted CIEDE2000 and contrast kept of each look."""
    from fab.appearance.judge import look_errors

    out = []
    for aim, mesh, (look, coverage) in zip(aims, meshes, looks):
        mask = mesh.covered & (coverage >= 0.5)
        errors, _ = look_errors(look, mesh.albedo, mask, hue=False, raw=False)
        out.append({"theta_deg": round(aim.theta_deg, 2), "phi_deg": round(aim.phi_deg, 2),
                    "adapted_error": (None if not np.isfinite(errors.adapted_mean)
                                      else round(errors.adapted_mean, 3)),
                    "contrast_kept": None if not np.isfinite(errors.contrast_kept) else round(errors.contrast_kept, 3)})
    return out


def optimise_stack(alpha: np.ndarray, colour: np.ndarray, mesh_in_stack, z_mm, pitch_mm: float,
                   model: AirlightModel | None, cone_rad: float, fill: float, theta_max_deg: float,
                   options: OptimiseOptions = OptimiseOptions(), max_px: int = 512,
                   progress: Progress | None = None,
                   intended: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, dict]:
    """The whole step on a stack: views, aims, the solve, and the result on the print grid.

    Stacks larger than ``max_px`` on their long side are optimised on an area-averaged grid of
    that size (coarse decisions): print pixels then take the optimised coverage (nearest cell)
    only where a cell's coverage changed, and the colour change is interpolated onto them.

    Parameters
    ----------
    alpha : (L, H, W) float
        Coverage (mean-view's).
    colour : (L, H, W, 3) float
        Printed colour after the look correction, linear RGB.
    mesh_in_stack : fab.mesh.ColoredMesh
        The placed mesh, stack millimetres.
    z_mm : (L,) float
    pitch_mm : float
    model : AirlightModel or None
    cone_rad : float
        The room light's cone inside the medium.
    fill : float
        Inter-reflection fill of the lit fraction.
    theta_max_deg : float
        The stack's viewing cone: no view beyond it.
    options : OptimiseOptions
    max_px : int
        Longest side of the grid the solve runs on.
    progress : callable(stage, done, total), optional
    intended : (L, H, W, 3) float, optional
        The colour each pixel was meant to show (the projection's albedo, linear RGB). Each view
        is then aimed, where the stack covers the ray, at the stack's own intended look from
        that view (these colours, fully lit, in clear air) rather than at the mesh: the
        misregistration no colour can undo is not asked of the colour, so the views do not pull
        a pixel's colour towards different parts of the mesh. Without it, at the mesh.

    Returns
    -------
    alpha : (L, H, W) float32
    colour : (L, H, W, 3) float32
    record : dict
        JSON-able: views, the stages of the solve, the judge's figures per view before and after,
        the grid and seconds.
    """
    from fab.appearance.look import render_look
    from fab.appearance.lit_adjoint import lit_with_adjoint
    from fab.appearance.score import mesh_views
    from fab.appearance.stack_look import LookLayers

    t0 = time.perf_counter()
    alpha = np.asarray(alpha, np.float32)
    colour = np.asarray(colour, np.float32)
    L, H, W = alpha.shape
    z = np.asarray(z_mm, np.float64)
    base = LookLayers(colour, alpha, float(pitch_mm), 1.0).reduced(int(max_px))
    a0, k0, pitch = base.alpha, base.colour, base.pitch_mm
    h, w = a0.shape[1:]
    views = optimisation_views(options, theta_max_deg)
    meshes = mesh_views(mesh_in_stack, (h, w), pitch, float(z[0]), [(t, p) for t, p, _ in views])

    def lit_of(a):
        return lit_with_adjoint(a, z, pitch, cone_rad, fill, directions=options.directions,
                                px_per_spacing=options.px_per_spacing)

    lit0 = lit_of(a0).lit
    looks0 = [render_look(k0, a0, lit0, z, pitch, t, p, model) for t, p, _ in views]
    spacing_px = float(np.mean(np.diff(z))) / pitch if L > 1 else 0.0
    wanted = meshes
    if intended is not None:
        k_int = LookLayers(np.asarray(intended, np.float32), alpha, float(pitch_mm), 1.0).reduced(int(max_px)).colour
        wanted = []
        for (t, p, _), mesh, (_, cov) in zip(views, meshes, looks0):
            own, _ = render_look(k_int, a0, np.ones_like(lit0), z, pitch, t, p, None)
            albedo = np.where((cov >= 0.5)[..., None], own, mesh.albedo).astype(np.float32)
            wanted.append(ViewTarget(mesh.theta_deg, mesh.phi_deg, albedo, mesh.covered))
    aims = judged_aims(wanted, [wt for *_, wt in views], [lk for lk, _ in looks0], [c for _, c in looks0],
                       spacing_px)
    frozen = salient_pixels(a0, meshes[0]) if options.keep_salient else None
    result = optimise_over_views(a0, k0, aims, z, pitch, model, lit_of, options, progress, frozen)
    looks1 = [render_look(result.colour, result.alpha, result.lit, z, pitch, t, p, model) for t, p, _ in views]
    record = dict(result.record)
    record["grid_px"] = [int(h), int(w)]
    record["aims"] = "the stack's intended look" if intended is not None else "the mesh"
    record["salient_px_held"] = 0 if frozen is None else int(frozen.sum())
    record["before"] = _judged_views(aims, meshes, looks0)
    record["after"] = _judged_views(aims, meshes, looks1)
    if (h, w) == (H, W):
        out_alpha, out_colour = result.alpha, result.colour
    else:
        changed = (result.alpha >= 0.5) != (a0 >= 0.5)
        rows = np.minimum((np.arange(H) + 0.5) * h / H, h - 1).astype(np.int64)
        cols = np.minimum((np.arange(W) + 0.5) * w / W, w - 1).astype(np.int64)
        out_alpha = alpha.copy()
        out_colour = colour.copy()
        for k in range(L):
            fine_changed = changed[k][np.ix_(rows, cols)]
            out_alpha[k][fine_changed] = result.alpha[k][np.ix_(rows, cols)][fine_changed]
            delta = _upsample_bilinear(result.colour[k] - k0[k], H, W)
            fresh = fine_changed & (alpha[k] < 0.5)
            out_colour[k] = np.where(fresh[..., None], result.colour[k][np.ix_(rows, cols)], colour[k] + delta)
        np.clip(out_colour, 0.0, 1.0, out=out_colour)
    record["seconds"] = round(time.perf_counter() - t0, 2)
    return out_alpha, out_colour, record
