"""Refinement over views (the paper's future work): printed colours that make the stack look like
the model from a whole set of directions across the cone, not only from the design angle.

For fixed coverage the look is linear in the printed colour. Seen from view v, pixel q of layer k
reaches the output pixel ``p = q - s_k(v)`` (the nearest-pixel shift of
:func:`fab.evaluate.layer_offsets`) with visibility ``w = (1 - coverage in front) alpha_k(q)`` and
looks like ``c K + d`` with ``c = E_k(q) t_k(v)`` and ``d = a_k(v)`` (:mod:`fab.appearance.look`).
The target there is the model seen from v, aimed at like every other pixel of layer k:
``T_v(p) = offset_k + gain_k * albedo_v(p)`` (:class:`fab.appearance.targets.LayerTargets`). Minimising

    lambda * (c_d K + d_d - T_own)^2  +  sum_v w (c K + d - T_v(p))^2

per pixel and channel (``T_own``: the pixel's own target at the design angle, which also holds
pixels no view sees) is a one-unknown least-squares problem with the closed form
``K = (lambda c_d (T_own - d_d) + sum_v w c (T_v - d)) / (lambda c_d^2 + sum_v w c^2)``. Its
look at the design angle is then brought into the layer's box in Oklab
(:func:`fab.appearance.gamut.map_into_box`) rather than clipped per channel.

Layers are solved front to back, one at a time, with the coverage in front of each ray kept per
view, so memory is one layer's sums plus one coverage image per view.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fab.absorption import AirlightModel
from fab.appearance.correct import LookCorrection, layer_box, print_for_look, uniform_targets
from fab.appearance.targets import LayerTargets
from fab.appearance.lit import LitFraction
from fab.evaluate import layer_offsets, overlap_slices

__all__ = ["ViewTarget", "RefineOptions", "refine_over_views", "refinement_views", "view_targets"]


@dataclass
class ViewTarget:
    """The model seen from one view on the print grid.

    Attributes
    ----------
    theta_deg, phi_deg : float
        View inside the medium, degrees.
    albedo : (H, W, 3) float
        Linear RGB of the model along each ray (0 where it misses).
    covered : (H, W) bool
        Where the ray hits the model.
    """

    theta_deg: float
    phi_deg: float
    albedo: np.ndarray
    covered: np.ndarray


@dataclass(frozen=True)
class RefineOptions:
    """Parameters of the refinement.

    Attributes
    ----------
    own_weight : float
        Weight lambda of each pixel's own target at the design angle against one view.
    thetas_deg : tuple of float
        Oblique view angles inside the medium (each at ``azimuths`` azimuths), plus straight on.
    azimuths : int
        Azimuths per oblique angle.
    """

    own_weight: float = 1.0
    thetas_deg: tuple = (20.0, 35.0)
    azimuths: int = 4


def refinement_views(options: RefineOptions, theta_max_deg: float) -> list[tuple[float, float]]:
    """(theta, phi) of the views the refinement targets: straight on, then each angle (at most
    ``theta_max_deg``) at ``azimuths`` evenly spaced azimuths, offset by half a step per angle."""
    views = [(0.0, 0.0)]
    for i, theta in enumerate(options.thetas_deg):
        theta = min(float(theta), float(theta_max_deg))
        if theta <= 0:
            continue
        step = 360.0 / options.azimuths
        views += [(theta, (j + 0.5 * (i % 2)) * step % 360.0) for j in range(options.azimuths)]
    return views


def view_targets(caster, shape: tuple[int, int], pitch_mm: float, z0_mm: float,
                 views) -> list[ViewTarget]:
    """The model seen from each (theta, phi) of ``views`` along the rays of the stack's views.

    Output pixel (r, c) of a view is the ray through the front plane at that pixel's centre along
    the view direction (:func:`fab.evaluate.view_direction`); the first surface hit, whatever
    way it faces, is what a viewer sees there.

    Parameters
    ----------
    caster : fab.surface.raycast.SurfaceCaster
        The placed mesh (stack millimetres).
    shape : (H, W)
    pitch_mm, z0_mm : float
    views : sequence of (theta_deg, phi_deg)

    Returns
    -------
    list of ViewTarget
    """
    from fab.mesh import sample_albedo

    H, W = shape
    lo = caster.mesh.vertices.min(axis=0)
    cols, rows = np.meshgrid((np.arange(W) + 0.5) * pitch_mm, (np.arange(H) + 0.5) * pitch_mm)
    out = []
    for theta, phi in views:
        th, ph = np.radians(theta), np.radians(phi)
        d = np.array([np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), np.cos(th)])
        back = (max(z0_mm - lo[2], 0.0) + 1.0 + 0.01 * caster.diagonal) / d[2]
        origins = np.stack([cols.ravel() - back * d[0], rows.ravel() - back * d[1],
                            np.full(H * W, z0_mm - back * d[2])], axis=1)
        hits = caster.first_hits(origins, np.broadcast_to(d, origins.shape))
        albedo = np.zeros((H * W, 3), np.float32)
        hit = hits.hit
        if hit.any():
            albedo[hit] = sample_albedo(caster.mesh, hits.face[hit], np.clip(hits.bary[hit], 0.0, 1.0))
        out.append(ViewTarget(float(theta), float(phi), albedo.reshape(H, W, 3), hit.reshape(H, W)))
    return out


def refine_over_views(albedo: np.ndarray, alpha: np.ndarray, lit: LitFraction | None, z_mm, pitch_mm: float,
                      model: AirlightModel | None, params: LookCorrection, targets: list[ViewTarget],
                      options: RefineOptions = RefineOptions(),
                      layer_targets: LayerTargets | None = None) -> np.ndarray:
    """Printed colours that best match the model over ``targets`` (see the module docstring).

    Parameters
    ----------
    albedo : (L, H, W, 3) float
        Each pixel's own wanted colour (the projection's), linear RGB.
    alpha : (L, H, W) float
        Coverage.
    lit : LitFraction or None
        Lit fraction (None or ``params.shadows`` off: fully lit).
    z_mm : (L,) float
    pitch_mm : float
    model : AirlightModel or None
    params : LookCorrection
        The design angle and switches; also the one target for every layer when
        ``layer_targets`` is not given (as :func:`fab.appearance.correct.correct_for_look`).
    targets : list of ViewTarget
        The model from each view, on the print grid.
    options : RefineOptions
    layer_targets : LayerTargets, optional
        What each layer is aimed at (the depth-graded targets).

    Returns
    -------
    (L, H, W, 3) float32
        Linear RGB to print, in [0, 1].
    """
    albedo = np.asarray(albedo, np.float32)
    alpha = np.asarray(alpha, np.float32)
    L, H, W = alpha.shape
    z = np.asarray(z_mm, np.float64)
    medium = model if params.medium else None
    aims = layer_targets if layer_targets is not None else uniform_targets(params, z, model)
    front = [np.zeros((H, W), np.float32) for _ in targets]  # coverage in front, per view, output grid
    shifts = [layer_offsets(z, pitch_mm, t.theta_deg, t.phi_deg) for t in targets]
    out = np.array(albedo, np.float32, copy=True)
    lam = np.float32(options.own_weight)
    for k in range(L):
        e = lit.layer(k) if (lit is not None and params.shadows) else np.ones((H, W), np.float32)
        lo_d, reach_d = layer_box(e, z[k] - z[0], medium, params.design_theta_deg)
        own = aims.look(k, albedo[k])
        num = lam * reach_d * (own - lo_d)
        den = lam * reach_d * reach_d
        for v, t in enumerate(targets):
            dr, dc = shifts[v][k]
            rows, cols = overlap_slices(H, int(dr)), overlap_slices(W, int(dc))
            if rows is None or cols is None:
                continue
            a_k = alpha[k, rows[1], cols[1]]
            w = (1.0 - front[v][rows[0], cols[0]]) * a_k
            w = np.where(t.covered[rows[0], cols[0]], w, 0.0).astype(np.float32)
            lo_v, reach_v = layer_box(e[rows[1], cols[1]], z[k] - z[0], medium, t.theta_deg)
            resid = aims.look(k, t.albedo[rows[0], cols[0]]) - lo_v.astype(np.float32)
            num[rows[1], cols[1]] += (w[..., None] * reach_v) * resid
            den[rows[1], cols[1]] += w[..., None] * reach_v * reach_v
            front[v][rows[0], cols[0]] += (1.0 - front[v][rows[0], cols[0]]) * a_k
        inked = alpha[k] > 0
        if not inked.any():
            continue
        K = num[inked] / np.maximum(den[inked], 1e-12)
        out[k][inked] = print_for_look(lo_d + K * reach_d[inked], lo_d, reach_d[inked])
    return out
