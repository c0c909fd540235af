"""Occlusion by the flattened layers in front: mean visible view direction and ambient occlusion.

Both are correlations of the flattened occluder ``B`` (max opacity of the layers already printed,
collapsed onto the plane one spacing in front, paper 3.1.2) with a fixed kernel
(:mod:`fab.surface.kernels`), computed with real FFTs. An :class:`OcclusionPlan` holds the kernels'
transforms, computed once per stack (they depend only on the image size, D and theta_max).

Directions use image axes: x along columns, y along rows, z towards the viewer. In stack
coordinates (z into the stack) the direction from a pixel towards the viewer is
``(v_x, v_y, -v_z)``.
"""

from __future__ import annotations

import functools
import math

import numpy as np
import scipy.fft as sfft

from fab.surface.kernels import check_cone_kernel, cone_kernel, cone_kernel_radius, cosine_kernel

__all__ = ["OcclusionPlan", "mean_view_direction", "ambient_occlusion"]

_WORKERS = -1  # scipy.fft: use every core


def _wrapped(kernel: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """Place a centred (2R+1, 2R+1, ...) kernel on a periodic grid with its centre at (0, 0)."""
    radius = kernel.shape[0] // 2
    out = np.zeros(shape + kernel.shape[2:], dtype=np.float64)
    offs = np.arange(-radius, radius + 1)
    rows = np.mod(offs, shape[0])
    cols = np.mod(offs, shape[1])
    out[np.ix_(rows, cols)] = kernel
    return out


class OcclusionPlan:
    """Kernel transforms for one stack geometry, reused for every layer.

    Parameters
    ----------
    shape : (H, W)
        Layer image size in pixels.
    distance_px : float
        Layer spacing D in pixels.
    theta_max_rad : float
        Viewing-cone half angle inside the medium, radians.
    ao_radius_factor : float
        The cosine kernel is truncated at this many D (8 keeps 98.5% of its weight).
    """

    def __init__(self, shape: tuple[int, int], distance_px: float, theta_max_rad: float,
                 ao_radius_factor: float = 8.0):
        self.shape = (int(shape[0]), int(shape[1]))
        self.distance_px = float(distance_px)
        self.theta_max_rad = float(theta_max_rad)
        self._ao_radius = int(math.ceil(ao_radius_factor * distance_px))
        self._cone_fft = None  # each kernel's transform is made on first use, then kept
        self._ao_fft = None

    def _cone(self) -> None:
        """Tabulate and self-check the cone kernel and keep its transform."""
        if self._cone_fft is not None:
            return
        g = cone_kernel(self.distance_px, self.theta_max_rad)
        check_cone_kernel(g, self.theta_max_rad)
        radius = cone_kernel_radius(self.distance_px, self.theta_max_rad)
        self._cone_fft_shape = tuple(sfft.next_fast_len(n + radius, real=True) for n in self.shape)
        wrapped = _wrapped(g, self._cone_fft_shape)
        # correlation = convolution with the flipped kernel: multiply by the conjugate transform
        self._cone_fft = np.conj(sfft.rfft2(wrapped, axes=(0, 1), workers=_WORKERS)).astype(np.complex64)
        self._cone_total = float(g[..., 2].sum())

    @property
    def cone_total(self) -> float:
        """Sum of the tabulated kernel's z components (about pi sin^2 theta_max)."""
        self._cone()
        return self._cone_total

    def _correlate(self, image: np.ndarray, kernel_fft: np.ndarray, fft_shape) -> np.ndarray:
        spec = sfft.rfft2(image.astype(np.float32), s=fft_shape, workers=_WORKERS)
        if kernel_fft.ndim == 3:
            spec = spec[..., None] * kernel_fft
            out = sfft.irfft2(spec, s=fft_shape, axes=(0, 1), workers=_WORKERS)
        else:
            out = sfft.irfft2(spec * kernel_fft, s=fft_shape, workers=_WORKERS)
        return out[: self.shape[0], : self.shape[1]]

    def _check(self, opacity: np.ndarray) -> np.ndarray:
        opacity = np.asarray(opacity)
        if opacity.shape != self.shape:
            raise ValueError(f"opacity has shape {opacity.shape}, plan was made for {self.shape}")
        return opacity

    def mean_view(self, opacity: np.ndarray) -> np.ndarray:
        """Mean visible view direction through ``opacity`` one spacing in front.

        Parameters
        ----------
        opacity : (H, W) float in [0, 1]
            The flattened occluder; outside the image counts as clear.

        Returns
        -------
        (H, W, 3) float32
            Unit vectors (x along columns, y along rows, z towards the viewer); (0, 0, 1) where
            every direction in the cone is blocked.
        """
        opacity = self._check(opacity)
        if not np.any(opacity):
            out = np.zeros(self.shape + (3,), np.float32)
            out[..., 2] = 1.0
            return out
        self._cone()
        blocked = self._correlate(opacity, self._cone_fft, self._cone_fft_shape)
        vx = -blocked[..., 0]
        vy = -blocked[..., 1]
        vz = self.cone_total - blocked[..., 2]
        norm = np.sqrt(vx * vx + vy * vy + vz * vz)
        open_ = norm > 1e-6 * self.cone_total
        scale = np.where(open_, 1.0 / np.maximum(norm, 1e-30), 0.0)
        out = np.empty(self.shape + (3,), np.float32)
        out[..., 0] = vx * scale
        out[..., 1] = vy * scale
        out[..., 2] = np.where(open_, vz * scale, 1.0)
        return out

    def ambient_occlusion(self, opacity: np.ndarray) -> np.ndarray:
        """Cosine-weighted fraction of the front hemisphere not blocked by ``opacity``.

        Parameters
        ----------
        opacity : (H, W) float in [0, 1]

        Returns
        -------
        (H, W) float32 in [0, 1]
            1 where nothing is in front.
        """
        opacity = self._check(opacity)
        if not np.any(opacity):
            return np.ones(self.shape, np.float32)
        if self._ao_fft is None:
            k = cosine_kernel(self.distance_px, self._ao_radius)
            self._ao_fft_shape = tuple(sfft.next_fast_len(n + self._ao_radius, real=True) for n in self.shape)
            self._ao_fft = np.conj(sfft.rfft2(_wrapped(k, self._ao_fft_shape), workers=_WORKERS)).astype(np.complex64)
        occluded = self._correlate(opacity, self._ao_fft, self._ao_fft_shape)
        return np.clip(1.0 - occluded, 0.0, 1.0).astype(np.float32)


@functools.lru_cache(maxsize=8)
def _plan(shape: tuple[int, int], distance_px: float, theta_max_rad: float) -> OcclusionPlan:
    return OcclusionPlan(shape, distance_px, theta_max_rad)


def mean_view_direction(opacity: np.ndarray, distance_px: float, theta_max_rad: float) -> np.ndarray:
    """Mean visible view direction at every pixel of a layer (paper 3.1.2, DESIGN 4.2).

    Parameters
    ----------
    opacity : (H, W) float in [0, 1]
        Flattened occluder one layer spacing in front of the layer.
    distance_px : float
        That spacing, in pixels.
    theta_max_rad : float
        Viewing-cone half angle, radians.

    Returns
    -------
    (H, W, 3) float32
        Unit vectors, x along columns, y along rows, z towards the viewer; (0, 0, 1) where every
        direction is blocked.

    Examples
    --------
    >>> import numpy as np
    >>> v = mean_view_direction(np.zeros((4, 4)), 3.0, np.radians(40))
    >>> v[0, 0].tolist()
    [0.0, 0.0, 1.0]
    """
    opacity = np.asarray(opacity, dtype=np.float32)
    return _plan(tuple(opacity.shape), float(distance_px), float(theta_max_rad)).mean_view(opacity)


def ambient_occlusion(opacity: np.ndarray, distance_px: float) -> np.ndarray:
    """Ambient occlusion (cosine-weighted visibility) under a flat occluder D pixels in front.

    Returns
    -------
    (H, W) float32 in [0, 1]
    """
    opacity = np.asarray(opacity, dtype=np.float32)
    # AO does not depend on the viewing cone; the angle only keys the cached plan, whose cone
    # kernel is never built for this call
    return _plan(tuple(opacity.shape), float(distance_px), math.radians(45.0)).ambient_occlusion(opacity)
