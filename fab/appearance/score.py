"""Scoring looks over a set of views against the mesh: the figures behind the appearance targets.

For each view the mesh is ray-cast once (:func:`fab.evaluate.render_mesh`) and reused for every
stack judged against it. Two figures per view and stack:

* the **look error**: raw and adapted CIEDE2000 of the look through the medium against the mesh
  albedo (:func:`fab.appearance.judge.look_errors`), over pixels both cover;
* the **geometry floor**: the same for the *uncorrected* stack's printed colours seen through
  clear air, i.e. what misregistration at oblique views costs before any light or medium. The
  error the medium and the light add is the look error less the floor.

The hue check compares the adapted look with the colour each stack pixel was meant to show (the
uncorrected printed colour along the same ray), so that misregistration, which no colour
correction can remove, does not count as a hue error.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fab.absorption import AirlightModel
from fab.appearance.judge import LookErrors, hue_difference_deg, lab, look_errors
from fab.appearance.look import Room, render_look
from fab.appearance.refine import ViewTarget
from fab.colour import srgb_to_linear
from fab.evaluate import render_mesh

__all__ = ["ViewTarget", "mesh_views", "ViewLook", "score_looks", "hue_error_p99"]


def mesh_views(mesh_in_stack, shape: tuple[int, int], pitch_mm: float, z0_mm: float, views) -> list[ViewTarget]:
    """Ray-cast the mesh for each (theta, phi) in ``views`` on an (H, W) grid of ``pitch_mm``."""
    out = []
    for theta, phi in views:
        rgb, covered = render_mesh(mesh_in_stack, shape[0], shape[1], pitch_mm, z0_mm, theta, phi)
        out.append(ViewTarget(float(theta), float(phi), srgb_to_linear(rgb), covered))
    return out


@dataclass
class ViewLook:
    """One view's figures: the look's errors, and optionally the hue check and the floor."""

    theta_deg: float
    phi_deg: float
    errors: LookErrors
    hue_p99_deg: float
    coverage_px: int


def hue_error_p99(adapted: np.ndarray, intended: np.ndarray, mask: np.ndarray, chroma_min: float = 10.0) -> float:
    """99th percentile of the hue difference (degrees) between the adapted look and the intended
    colour, over ``mask`` pixels whose intended colour has CIE chroma above ``chroma_min``."""
    a, b = lab(adapted[mask]), lab(intended[mask])
    chromatic = np.hypot(b[:, 1], b[:, 2]) > chroma_min
    if not chromatic.any():
        return float("nan")
    return float(np.percentile(hue_difference_deg(a[chromatic], b[chromatic]), 99))


def score_looks(colour: np.ndarray, alpha: np.ndarray, lit: np.ndarray, z_mm, pitch_mm: float,
                meshes: list[ViewTarget], model: AirlightModel | None, room: Room | None = None,
                intended: np.ndarray | None = None) -> list[ViewLook]:
    """The look of a stack from every view of ``meshes``, judged against the mesh.

    Parameters
    ----------
    colour : (L, H, W, 3) float
        Printed linear colour.
    alpha : (L, H, W) float
        Coverage.
    lit : (L, H, W) float
        Lit fraction (ones for no shadows).
    z_mm : (L,) float
    pitch_mm : float
    meshes : list of ViewTarget
    model : AirlightModel or None
        The medium (None: clear air).
    room : Room, optional
    intended : (L, H, W, 3) float, optional
        The colour each pixel was meant to show (the uncorrected print): the reference of the
        hue check. Without it the hue check is against the mesh.

    Returns
    -------
    list of ViewLook
    """
    out = []
    for mv in meshes:
        look, coverage = render_look(colour, alpha, lit, z_mm, pitch_mm, mv.theta_deg, mv.phi_deg, model, room)
        mask = mv.covered & (coverage >= 0.5)
        errors, maps = look_errors(look, mv.albedo, mask)
        hue = errors.hue_p99_deg
        if intended is not None and mask.any():
            want, _ = render_look(intended, alpha, np.ones_like(alpha), z_mm, pitch_mm, mv.theta_deg,
                                  mv.phi_deg, None)
            hue = hue_error_p99(maps["adapted_look"], want, mask)
        out.append(ViewLook(mv.theta_deg, mv.phi_deg, errors, hue, int(mask.sum())))
    return out
