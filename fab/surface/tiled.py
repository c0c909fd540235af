"""The surface pipeline at print resolution: coarse decisions, fine pixels, bounded memory.

What needs a whole layer is decided once on a *working grid* of at most ``working_px`` pixels on
the long side, an integer ``factor`` coarser than the print grid (:func:`coarse_factor`):

- the mean visible view direction of every layer (the FFT convolution with the cone kernel);
- which layer carries what (the min-cut of :func:`fab.surface.projection.project_mean_view`);
- the lit fraction, and the look correction's targets chosen by the judge
  (:func:`fab.surface.pipeline.choose_look`).

The print pixels are then made band by band (full-width rows, about :data:`BAND_PX` pixels
of every layer, front to back; :func:`render_band`), each band on its own, so bands run in
parallel in worker processes (``jobs``; threads waited on the GIL, :func:`_band_pool`) and memory is bounded by the
bands in flight:

1. the straight-on silhouette of the band (one ray per pixel);
2. per layer, the coarse view directions interpolated bilinearly to the print pixels, and one
   line cast along them through every pixel that can print there (one of its four working cells
   is kept on the layer; every pixel of the silhouette on the last layer) (:meth:`fab.surface.raycast.SurfaceCaster.nearest_facing`),
   with the same silhouette fill and reach as the whole-layer method;
3. the labels: where the coarse cut is the same on all four working cells around a pixel the
   pixel takes it; on a label boundary (cells that disagree) it takes the nearest-layer rule of
   its own hit, so that boundaries follow the print pixels;
4. the printed colour aimed at the layer's target in the light that reaches it
   (:func:`fab.appearance.correct.correct_layer_to_target`), and 8-bit sRGB + alpha.

Every band is a pure function of the coarse plan and its rows, so the result does not depend on
the band height or the number of workers (tested). When the print grid is no larger than the
working grid (``factor`` 1) the fine pass reproduces the whole-layer pipeline pixel for pixel.

Public objects: :class:`Tiling`, :class:`CoarsePlan`, :func:`coarse_factor`, :func:`plan_coarse`,
:func:`render_band`, :func:`compute_surface_tiled`, :class:`MemorySink`.
"""

from __future__ import annotations

import math
import os
import pickle
import tempfile
import time
from collections import deque
import warnings
from concurrent.futures import BrokenExecutor, ThreadPoolExecutor
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Callable, Protocol

import numpy as np

from fab.appearance.correct import LookCorrection, correct_layer_to_target
from fab.appearance.lit import LitFraction, linear_weights
from fab.appearance.targets import LayerTargets
from fab.colour import linear_to_srgb, to_uint8
from fab.cores import available_cores
from fab.mesh import ColoredMesh, sample_albedo
from fab.surface.graphcut import threshold_layer
from fab.surface.projection import Geometry, ProjectionOptions, project_mean_view
from fab.surface.raycast import SurfaceCaster

__all__ = ["Tiling", "CoarsePlan", "TiledResult", "coarse_factor", "coarse_geometry", "plan_coarse",
           "render_band", "compute_surface_tiled", "MemorySink", "LayerSink", "tiling_supports"]

Progress = Callable[[str, int, int], None]


@dataclass(frozen=True)
class Tiling:
    """How the print pixels are made.

    Attributes
    ----------
    working_px : int
        Longest side of the working grid the decisions are made on.
    band_rows : int or None
        Print rows per band; None: as many as make :data:`BAND_PX` pixels (at least 16), so that
        a band, and the memory it takes, is the same size on any tile (256 rows of a 2048 px
        tile, 74 of a 7087 px one).
    jobs : int
        Bands made at once (worker processes; 1 makes them in this process).
    """

    working_px: int = 1024
    band_rows: int | None = None
    jobs: int = field(default_factory=available_cores)

    def __post_init__(self):
        for name in ("working_px", "band_rows", "jobs"):
            value = getattr(self, name)
            if value is None and name == "band_rows":
                continue
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
                raise ValueError(f"{name} must be a positive whole number, got {value!r}")

    def rows_per_band(self, width_px: int) -> int:
        """The band height for a layer ``width_px`` pixels wide."""
        if self.band_rows is not None:
            return int(self.band_rows)
        return max(16, BAND_PX // max(int(width_px), 1))


#: Pixels per band of every layer when ``Tiling.band_rows`` is not given.
BAND_PX = 256 * 2048


def coarse_factor(height_px: int, width_px: int, working_px: int) -> int:
    """Print pixels per working cell along each axis: the smallest whole number that brings the
    long side to at most ``working_px``."""
    return max(1, math.ceil(max(height_px, width_px) / working_px))


def coarse_geometry(geometry: Geometry, factor: int) -> Geometry:
    """The working grid: cells of ``factor`` x ``factor`` print pixels from the same corner (the
    last row and column may reach past the tile's edge)."""
    return replace(geometry, height_px=math.ceil(geometry.height_px / factor),
                   width_px=math.ceil(geometry.width_px / factor),
                   pixel_pitch_mm=geometry.pixel_pitch_mm * factor)


def tiling_supports(options) -> str | None:
    """Why ``options`` (a :class:`fab.surface.pipeline.SurfaceOptions`) needs the whole-layer
    pipeline, or None when the tiled one makes it."""
    if options.method != "mean-view":
        return f"the {options.method} baseline"
    if options.corrections != "look":
        return "the paper's corrections"
    if options.refine is not None:
        return "--refine"
    if options.optimise != "none":
        return "--optimise views"
    return None


@dataclass
class CoarsePlan:
    """What the working grid decided, all that a band needs.

    Attributes
    ----------
    factor : int
    geometry : Geometry
        The print grid.
    views : (L, h, w, 3) float32
        Mean visible view directions per working cell (z towards the viewer).
    keep : (L, h, w) float32
        The working grid's labels (1: the layer carries the cell).
    lit : LitFraction or None
        On the working grid's extent in print pixels (``h * factor``, ``w * factor``).
    targets : LayerTargets or None
        None: the albedo is printed as it is.
    look : LookCorrection
    airlight : AirlightModel or None
        The medium, None when it is not compensated.
    projection : ProjectionOptions
    """

    factor: int
    geometry: Geometry
    views: np.ndarray
    keep: np.ndarray
    lit: LitFraction | None
    targets: LayerTargets | None
    look: LookCorrection
    airlight: object
    projection: ProjectionOptions

    @property
    def n_layers(self) -> int:
        return int(self.keep.shape[0])


def plan_coarse(mesh: ColoredMesh, geometry: Geometry, options, factor: int, caster: SurfaceCaster | None = None,
                progress: Progress | None = None) -> tuple[CoarsePlan, dict, dict]:
    """Make the decisions on the working grid.

    Returns
    -------
    plan : CoarsePlan
    seconds : dict
        Stage -> seconds (names prefixed ``working grid``).
    notes : dict
        What the look correction chose, as :func:`fab.surface.pipeline.correct_layers` notes it,
        plus the projection's statistics on the working grid.
    """
    from fab.surface.pipeline import choose_look

    coarse = coarse_geometry(geometry, factor)
    proj = project_mean_view(mesh, coarse, options.projection, caster=caster, progress=progress, keep_views=True)
    seconds = {f"working grid: {k}": v for k, v in proj.seconds.items()}
    notes: dict = {}
    look_seconds: dict = {}
    params, lit, targets = choose_look(proj.alpha, proj.albedo, coarse, options, look_seconds, notes)
    seconds.update({f"working grid: {k}": v for k, v in look_seconds.items()})
    if lit is not None:
        lit = lit.on_grid(coarse.height_px * factor, coarse.width_px * factor)
    plan = CoarsePlan(factor, geometry, proj.views, proj.alpha, lit, targets, params,
                      options.airlight if options.absorption else None, options.projection)
    return plan, seconds, notes


def _upsample(field: np.ndarray, r0: int, r1: int, width: int, factor: int) -> np.ndarray:
    """Bilinear interpolation of a working-grid field (h, w, ...) to print rows r0:r1, all
    ``width`` columns: (r1 - r0, width, ...) float32."""
    h, w = field.shape[:2]
    tail = field.shape[2:]
    wy = linear_weights(r1 - r0, h, 1.0 / factor, start=r0)
    wx = linear_weights(width, w, 1.0 / factor)
    rows = (wy @ field.reshape(h, -1)).reshape((r1 - r0, w) + tail)
    cols = wx @ np.moveaxis(rows, 1, 0).reshape(w, -1)
    return np.moveaxis(cols.reshape((width, r1 - r0) + tail), 0, 1).astype(np.float32)


@dataclass
class Band:
    """One band of print rows, every layer.

    Attributes
    ----------
    r0, r1 : int
        Print rows ``r0:r1``.
    images : list of (r1 - r0, W, 4) uint8
        Front to back.
    kept_px, filled_px : list of int
        Per layer: pixels printed, and of them those filled by the straight-on line.
    """

    r0: int
    r1: int
    images: list[np.ndarray]
    kept_px: list[int]
    filled_px: list[int]


def render_band(plan: CoarsePlan, caster: SurfaceCaster, r0: int, r1: int) -> Band:
    """Make print rows r0:r1 of every layer from the coarse plan (module docstring, steps 1-4)."""
    g, opts, mesh = plan.geometry, plan.projection, caster.mesh
    W, L, n = g.width_px, plan.n_layers, r1 - r0
    p = g.pixel_pitch_mm
    x, y = np.meshgrid((np.arange(W) + 0.5) * p, (np.arange(r0, r1) + 0.5) * p)
    xy = np.stack([x.ravel(), y.ravel()], axis=1)
    inside = np.ones(n * W, bool)
    if opts.silhouette_clip:
        front = np.column_stack([xy, np.full(len(xy), float(mesh.vertices[:, 2].min()) - 1.0)])
        inside = caster.first_hits(front, np.broadcast_to(np.array([0.0, 0.0, 1.0]), front.shape)).hit
    occluder = np.zeros(n * W, bool)
    straight = np.array([0.0, 0.0, -1.0])
    images, kept_px, filled_px = [], [], []
    for k, z in enumerate(g.z_mm):
        last = k == L - 1
        rgba = np.zeros((n * W, 4), np.uint8)
        images.append(rgba.reshape(n, W, 4))
        # a pixel none of whose four working cells this layer carries is not printed on it: only
        # the others are cast (the last layer takes every hit left)
        if last:
            cast = np.flatnonzero(inside)
        else:
            label = _upsample(plan.keep[k], r0, r1, W, plan.factor).ravel()
            cast = np.flatnonzero(inside & (label > 1e-6))
        if cast.size == 0:
            kept_px.append(0)
            filled_px.append(0)
            continue
        points = np.column_stack([xy[cast], np.full(cast.size, float(z))])
        v = _upsample(plan.views[k], r0, r1, W, plan.factor).reshape(-1, 3)[cast].astype(np.float64)
        if plan.factor > 1:  # between cells the interpolated vectors are a little short
            v /= np.maximum(np.linalg.norm(v, axis=1, keepdims=True), 1e-12)
        v[:, 2] = -v[:, 2]  # towards the viewer, in stack coordinates (z into the stack)
        hits = caster.nearest_facing(points, v)
        face, t, bary = hits.face.copy(), hits.t.copy(), hits.bary.copy()
        hit = face >= 0
        filled = np.zeros(cast.size, bool)
        if opts.silhouette_fill:
            candidates = np.flatnonzero(~hit & ~occluder[cast])
            if candidates.size:
                more = caster.nearest_facing(points[candidates], np.broadcast_to(straight, (candidates.size, 3)))
                use = more.hit & ((more.t / g.spacing_mm + opts.cut_bias >= 0) | last)
                idx = candidates[use]
                face[idx], t[idx], bary[idx] = more.face[use], more.t[use], more.bary[use]
                filled[idx] = True
                hit = face >= 0
        if opts.max_reach is not None:
            hit = hit & (np.abs(t) <= opts.max_reach * g.spacing_mm)
        if last:
            keep = hit
        else:
            # where all four cells agree the pixel takes their label; on a label boundary the
            # nearest-layer rule of its own hit
            whole = label[cast] >= 1.0 - 1e-6
            keep = hit & (whole | threshold_layer(hit, t / g.spacing_mm + opts.cut_bias))
        kept = cast[keep]
        kept_px.append(int(kept.size))
        filled_px.append(int((filled & keep).sum()))
        if kept.size == 0:
            continue
        colour = sample_albedo(mesh, face[keep], bary[keep])
        if plan.targets is not None:
            lit = (np.ones(kept.size, np.float32) if plan.lit is None or not plan.look.shadows
                   else plan.lit.window(k, r0, r1)[:, :W].ravel()[kept])
            colour = correct_layer_to_target(k, colour, lit, float(z - g.z_mm[0]), plan.airlight,
                                             plan.targets, plan.look.design_theta_deg, plan.look.medium)
        rgba[kept, 3] = 255
        rgba[kept, :3] = to_uint8(linear_to_srgb(colour))
        occluder[kept] = True
    return Band(r0, r1, images, kept_px, filled_px)


class LayerSink(Protocol):
    """Where the bands go, in row order: ``write(k, rows)`` appends rows to layer k."""

    def write(self, k: int, rows: np.ndarray) -> None: ...


class MemorySink:
    """Gathers the layers whole in memory (for tests, previews and small stacks).

    Attributes
    ----------
    images : list of (H, W, 4) uint8
    """

    def __init__(self, n_layers: int, height: int, width: int):
        self.images = [np.zeros((height, width, 4), np.uint8) for _ in range(n_layers)]
        self._rows = [0] * n_layers

    def write(self, k: int, rows: np.ndarray) -> None:
        r = self._rows[k]
        self.images[k][r:r + rows.shape[0]] = rows
        self._rows[k] = r + rows.shape[0]


@dataclass
class TiledResult:
    """What the tiled pipeline did (the pixels went to the sink).

    Attributes
    ----------
    seconds : dict
        Stage -> seconds.
    notes : dict
        What the look correction chose (as :class:`fab.surface.pipeline.SurfaceResult`'s).
    stats : dict
        ``kept_px``, ``filled_px`` per layer at print resolution.
    tiling : dict
        JSON-able record: working grid, factor, band rows, threads.
    """

    seconds: dict
    notes: dict
    stats: dict
    tiling: dict


def compute_surface_tiled(mesh_in_stack: ColoredMesh, geometry: Geometry, options, sink: LayerSink,
                          tiling: Tiling | None = None, progress: Progress | None = None) -> TiledResult:
    """The surface pipeline coarse then fine (module docstring), the layers written to ``sink``
    band by band in row order.

    Parameters
    ----------
    mesh_in_stack : ColoredMesh
        Placed in stack millimetres.
    geometry : Geometry
        The print grid.
    options : fab.surface.pipeline.SurfaceOptions
        Must be ones the tiled pipeline makes (:func:`tiling_supports`).
    sink : LayerSink
    tiling : Tiling, optional
    progress : callable(stage, done, total), optional

    Raises
    ------
    ValueError
        Options the tiled pipeline does not make.
    """
    tiling = tiling or Tiling()
    why = tiling_supports(options)
    if why is not None:
        raise ValueError(f"the tiled pipeline does not make {why}: use the whole-layer pipeline")
    if not 0 < geometry.theta_max_rad < math.pi / 2:
        raise ValueError(f"theta_max must be in (0, 90) degrees, got {math.degrees(geometry.theta_max_rad):.1f}")
    # the band workers start first, from a thread: they start and import while the working grid
    # is decided (starting them blocks for a third of a second)
    starter = ThreadPoolExecutor(max_workers=1, thread_name_prefix="band-workers")
    starting = starter.submit(_band_pool, tiling.jobs)
    starter.shutdown(wait=False)
    try:
        caster = SurfaceCaster(mesh_in_stack)
        factor = coarse_factor(geometry.height_px, geometry.width_px, tiling.working_px)
        plan, seconds, notes = plan_coarse(mesh_in_stack, geometry, options, factor, caster, progress)
        pool, kind = starting.result()
        t0 = time.perf_counter()
        caster.threads = 1  # the bands are the parallel work
        H, L = geometry.height_px, len(geometry.z_mm)
        rows = tiling.rows_per_band(geometry.width_px)
        bands = [(r, min(r + rows, H)) for r in range(0, H, rows)]
        kept, filled = [0] * L, [0] * L
        pending: deque = deque()
        done = 0
        with tempfile.TemporaryDirectory(prefix="multilayer-bands-") as work:
            def local(r0: int, r1: int):
                return _Done(render_band(plan, caster, r0, r1))

            submit = local
            if pool is not None:
                plan_file = _save_plan(plan, mesh_in_stack, Path(work))

                def submit(r0: int, r1: int):
                    return pool.submit(_render_band_in_worker, str(plan_file), r0, r1)

            def result(future, r0: int, r1: int):
                try:
                    return future.result()
                except BrokenExecutor:
                    # a worker died (out of memory, or a caller's unguarded __main__ that the
                    # workers re-run): the rest is made here
                    warnings.warn("band workers stopped: making the remaining bands in this process",
                                  RuntimeWarning, stacklevel=3)
                    nonlocal submit
                    submit = local
                    return render_band(plan, caster, r0, r1)

            for r0, r1 in bands:  # at most jobs + 1 bands in flight: memory bounded by them
                pending.append((submit(r0, r1), r0, r1))
                if len(pending) > tiling.jobs:
                    done = _drain(result(*pending.popleft()), sink, kept, filled, done, len(bands), progress)
            while pending:
                done = _drain(result(*pending.popleft()), sink, kept, filled, done, len(bands), progress)
    finally:
        pool = starting.result()[0]  # (waits for the start when the working grid failed first)
        if pool is not None:
            pool.shutdown(wait=True, cancel_futures=True)
    seconds["print pixels"] = time.perf_counter() - t0
    record = {"working_px": tiling.working_px, "factor": factor,
              "working_grid_px": [math.ceil(geometry.width_px / factor), math.ceil(geometry.height_px / factor)],
              "band_rows": rows, "bands": len(bands), "jobs": tiling.jobs, "workers": kind}
    return TiledResult(seconds, notes, {"kept_px": kept, "filled_px": filled}, record)


class _Done:
    """A band made in this process, with the face of a future."""

    def __init__(self, band: "Band"):
        self._band = band

    def result(self) -> "Band":
        return self._band


def _band_pool(jobs: int):
    """(executor, "processes") for ``jobs`` > 1, else (None, "this process").

    Processes, not threads: a band is many NumPy operations on a few hundred thousand pixels,
    and with threads they wait on the GIL (2 threads gave 1.2x on 2 cores, 2 processes 1.9x).
    The workers come from a fork server (clean processes, whatever threads this one runs) and
    read the plan once from a file."""
    if jobs <= 1:
        return None, "this process"
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    method = "forkserver" if "forkserver" in multiprocessing.get_all_start_methods() else "spawn"
    context = multiprocessing.get_context(method)
    if method == "forkserver":
        # the server imports this module (and so NumPy, SciPy, Embree) once and forks the workers
        # from it; not the caller's __main__, which a script need not guard
        context.set_forkserver_preload([__name__])
    # one BLAS thread per worker: the bands' small matrix products (colour conversions) with
    # OpenBLAS's own threads in every worker ran 4x slower, its threads spinning against each other
    saved = {name: os.environ.get(name) for name in _BLAS_THREADS}
    os.environ.update({name: "1" for name in _BLAS_THREADS})
    try:
        pool = ProcessPoolExecutor(max_workers=jobs, mp_context=context, initializer=_end_with_parent,
                                   initargs=(os.getpid(),))
        for _ in range(jobs):  # start every worker now (the pool would wait for the first bands)
            pool.submit(int)
        return pool, "processes"
    except (OSError, ValueError):  # no process pool here (sandboxes without semaphores)
        return ThreadPoolExecutor(max_workers=jobs), "threads"
    finally:
        for name, value in saved.items():
            if value is None:
                os.environ.pop(name, None)
            else:
                os.environ[name] = value


def _end_with_parent(parent_pid: int) -> None:
    """In a worker: end when the process that asked for the bands ends (it may be killed): a
    daemon thread looks for it every half second."""
    import threading

    def watch() -> None:
        while True:
            time.sleep(0.5)
            try:
                os.kill(parent_pid, 0)
            except ProcessLookupError:
                os._exit(1)
            except OSError:  # alive, but not ours to signal
                pass

    threading.Thread(target=watch, name="parent-watch", daemon=True).start()


#: The thread-count variables of the BLAS libraries NumPy may use (set to 1 in the workers).
_BLAS_THREADS = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")

#: The plan a worker process last read: (plan file, CoarsePlan, SurfaceCaster).
_WORKER_PLAN: list = []


def _save_plan(plan: CoarsePlan, mesh: ColoredMesh, folder: Path) -> str:
    """Write the plan for the workers: its two large arrays as ``.npy`` files the workers map
    (their pages shared between them), the rest pickled."""
    np.save(folder / "views.npy", plan.views)
    np.save(folder / "keep.npy", plan.keep)
    path = folder / "plan.pickle"
    with open(path, "wb") as fh:
        pickle.dump((replace(plan, views=None, keep=None), mesh), fh, protocol=pickle.HIGHEST_PROTOCOL)
    return str(path)


def _render_band_in_worker(plan_file: str, r0: int, r1: int) -> "Band":
    """:func:`render_band` in a worker process, the plan read from its files once."""
    if not _WORKER_PLAN or _WORKER_PLAN[0] != plan_file:
        folder = Path(plan_file).parent
        with open(plan_file, "rb") as fh:
            plan, mesh = pickle.load(fh)
        plan = replace(plan, views=np.load(folder / "views.npy", mmap_mode="r"),
                       keep=np.load(folder / "keep.npy", mmap_mode="r"))
        _WORKER_PLAN[:] = [plan_file, plan, SurfaceCaster(mesh, threads=1)]
    return render_band(_WORKER_PLAN[1], _WORKER_PLAN[2], r0, r1)


def _drain(band: Band, sink: LayerSink, kept: list, filled: list, done: int, total: int,
           progress: Progress | None) -> int:
    for k, rows in enumerate(band.images):
        sink.write(k, rows)
        kept[k] += band.kept_px[k]
        filled[k] += band.filled_px[k]
    if progress:
        progress("print pixels", done + 1, total)
    return done + 1
