"""What one view's rays meet: the specimen (and an optional substrate), traced and shaded.

Speed without changing the answer where it matters:

* The SDF is evaluated on float32 points. Rays are marched in float64 relative to their box
  entry, and only the point handed to the SDF is rounded: coordinates in {W} are a few
  hundred µm, where float32 resolves 0.015 nm — far below the 1e-3 px the depth must hold
  (the tests check it in float64).
* A specimen with ``shape_sdf`` and ``texture_margin_um`` (its untextured solid and the
  largest displacement of its texture) gives a cheap bound, ``shape_sdf − margin``, that
  rays march on until they are near the surface; the textured SDF decides the hit.
* The edge term and the detector shadows average over the interaction radius (~0.75 µm at
  10 kV) and the penumbra; a specimen that offers ``shape_sdf`` (its untextured solid, as
  :class:`~semrecon.sem.specimens.composite.CompositeSpecimen` does) has them evaluated on
  it. Its roughness (5–50 nm RMS) is far below that scale and still shows where SE contrast
  is sharpest: in the normals, hence the secant law.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np

from semrecon.core.records import Camera, Pose
from semrecon.core.units import NM_PER_UM
from semrecon.geometry import generate_rays
from semrecon.sem import marching
from semrecon.sem.imaging import (
    SurfaceSample,
    detector_direction_world,
    secondary_electron_yield,
)
from semrecon.sem.render import SdfFunction, SurfaceHits, trace_primary_rays
from semrecon.sem.settings import SemSettings
from semrecon.sem.specimens.base import Specimen
from semrecon.sem.threads import map_in_bands, render_threads

__all__ = ["SDF_CHUNK", "ShadedRays", "ViewScene", "float32_sdf", "float32_segment_sdf",
           "segment_tracing_enabled"]

#: Substrate planes are traced analytically but shade like the specimen; their shadow
#: rays need a box, which reaches this far below the plane (µm).
_SUBSTRATE_SHADOW_MARGIN_UM = 1.0

#: Step of the normals' differences (µm): 5 nm keeps float32 rounding (~1e-5 µm) below 0.1°
#: and stays on the face the ray entered next to an edge.
_NORMAL_STEP_UM = 5e-3

#: Tetrahedral differences: ∇f ∝ Σ k f(p + h k) over the four corners k of a tetrahedron,
#: second-order accurate like central differences with 4 SDF calls instead of 6.
_TETRAHEDRON = np.array([[1.0, -1.0, -1.0], [-1.0, -1.0, 1.0], [-1.0, 1.0, -1.0],
                         [1.0, 1.0, 1.0]])
_NORMAL_OFFSETS = _TETRAHEDRON * _NORMAL_STEP_UM


#: Fewer rays than this are shaded in one band (the bands' overhead would dominate).
_THREAD_MIN_RAYS = 4096

#: Points per SDF call: large batches are memory-bound (4× slower at millions of points
#: than in cache-sized chunks on this machine).
SDF_CHUNK = 1 << 16


def float32_sdf(sdf: SdfFunction) -> SdfFunction:
    """Wrap an SDF so it sees float32 points, in cache-sized chunks; returns float64."""

    def wrapped(points_um: np.ndarray) -> np.ndarray:
        points = np.asarray(points_um, dtype=np.float32)
        if len(points) <= SDF_CHUNK:
            return np.asarray(sdf(points), dtype=np.float64)
        result = np.empty(len(points))
        for start in range(0, len(points), SDF_CHUNK):
            result[start:start + SDF_CHUNK] = sdf(points[start:start + SDF_CHUNK])
        return result

    return wrapped


def float32_segment_sdf(segment) -> marching.SegmentFunction:
    """Wrap a specimen's ``segment_sdf`` like :func:`float32_sdf`: float32 points and
    directions in cache-sized chunks (results float32, as the tracer keeps them)."""

    def wrapped(points_um, directions, length_um):
        points = np.asarray(points_um, dtype=np.float32)
        directions = np.asarray(directions, dtype=np.float32)
        length = np.asarray(length_um, dtype=np.float32)
        if len(points) <= SDF_CHUNK:
            return segment(points, directions, length)
        values = np.empty(len(points), dtype=np.float32)
        free = np.empty(len(points), dtype=np.float32)
        for start in range(0, len(points), SDF_CHUNK):
            chunk = slice(start, start + SDF_CHUNK)
            values[chunk], free[chunk] = segment(points[chunk], directions[chunk],
                                                 length[chunk])
        return values, free

    return wrapped


def segment_tracing_enabled() -> bool:
    """Segment tracing where a specimen offers it, unless ``SEMRECON_SEGMENT_TRACING=0``
    (plain sphere tracing, for comparison)."""
    return os.environ.get("SEMRECON_SEGMENT_TRACING", "1") != "0"


def _with_substrate(sdf: SdfFunction, substrate_z_um: float | None) -> SdfFunction:
    """``sdf`` united with the half-space below z = ``substrate_z_um`` (if any)."""
    if substrate_z_um is None:
        return sdf

    def scene(points_um: np.ndarray) -> np.ndarray:
        return np.minimum(sdf(points_um), points_um[:, 2] - substrate_z_um)

    return scene


def _substrate_hits(origins_nm, directions, z_um: float) -> np.ndarray:
    """Ray parameter (nm) where rays meet the plane z = z_um from above; inf where not."""
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (z_um * NM_PER_UM - origins_nm[:, 2]) / directions[:, 2]
    valid = (directions[:, 2] < 0) & (t > 0)
    return np.where(valid, t, np.inf)


@dataclass(frozen=True)
class ShadedRays:
    """Per-ray result of tracing and shading.

    Attributes
    ----------
    signal : ndarray, shape (N,)
        Normalised SE yield Y (0 in vacuum).
    kind : ndarray of int8, shape (N,)
        0 vacuum, 1 specimen, 2 substrate.
    on_specimen : ndarray of bool, shape (N,)
    t_nm : ndarray, shape (N,)
        Ray parameter of the specimen hit (nm), NaN elsewhere.
    surface_t_nm : ndarray, shape (N,)
        Ray parameter of whatever surface the ray meets (specimen or substrate), NaN in
        vacuum.
    normals : ndarray, shape (N, 3)
        Specimen normals in {W}, NaN elsewhere.
    sdf_evaluations : int
        Points the specimen SDF was evaluated at while tracing.
    safe_start_nm : ndarray, shape (2, N) or None
        Empty-cone start of each ray, valid within the scene's sub-pixel reach (see
        :attr:`semrecon.sem.render.SurfaceHits.safe_start_nm`).
    """

    signal: np.ndarray
    kind: np.ndarray
    on_specimen: np.ndarray
    t_nm: np.ndarray
    surface_t_nm: np.ndarray
    normals: np.ndarray
    sdf_evaluations: int
    safe_start_nm: np.ndarray | None = None


class ViewScene:
    """The specimen (and substrate) seen by one view, ready to trace and shade rays."""

    def __init__(self, specimen: Specimen, camera: Camera, pose: Pose,
                 settings: SemSettings, *, anchor_px=None):
        self.specimen = specimen
        # How far (origin nm, direction) a ray half a pixel off a pixel centre strays: the
        # cones are widened by it so their empty start also serves sub-pixel rays.
        uv = np.array([[0.0, 0.0], [0.5, 0.0], [0.0, 0.5]])
        origins, directions = generate_rays(camera, pose, uv, anchor_px=anchor_px)
        self.cone_reach = (float(np.max(np.linalg.norm(origins[1:] - origins[0], axis=1))),
                           float(np.max(np.linalg.norm(directions[1:] - directions[0], axis=1))))
        self.settings = settings
        self.pixel_um = camera.pixel_size_nm / NM_PER_UM
        self.tolerance_um = settings.hit_tolerance_px * self.pixel_um
        self.bounds_um = np.asarray(specimen.bounds_um, dtype=np.float64)
        self.lipschitz = float(specimen.lipschitz)
        self.trace_sdf = float32_sdf(specimen.sdf)
        # Directional bounds along rays, where the specimen has them (segment tracing).
        self.segment_sdf = (float32_segment_sdf(specimen.segment_sdf)
                            if getattr(specimen, "segment_tracing", False)
                            and segment_tracing_enabled() else None)
        self.segment_subpixel = bool(getattr(specimen, "segment_tracing_subpixel", True))
        shape = getattr(specimen, "shape_sdf", None)
        smooth = float32_sdf(shape) if callable(shape) else self.trace_sdf
        self.substrate_z = None
        # Boxes holding what casts shadows: the untextured parts' where the shading runs on
        # them, else the specimen's box.
        part_bounds = getattr(specimen, "part_bounds", None)
        self.occluders = (np.asarray(part_bounds(), dtype=np.float64).reshape(-1, 2, 3)
                          if callable(shape) and callable(part_bounds)
                          else self.bounds_um[None].copy())
        if settings.background == "substrate":
            self.substrate_z = (self.bounds_um[0, 2] if settings.substrate_z_um is None
                                else float(settings.substrate_z_um))
            plane = self.bounds_um.copy()  # the plane under the specimen's footprint
            plane[0, 2] = self.substrate_z - _SUBSTRATE_SHADOW_MARGIN_UM
            plane[1, 2] = self.substrate_z
            self.occluders = np.concatenate([self.occluders, plane[None]])
        self.shading_sdf = _with_substrate(smooth, self.substrate_z)
        part_lipschitz = getattr(specimen, "part_lipschitz", None) or (1.0,)
        self.shading_lipschitz = float(max(part_lipschitz)) if callable(shape) else self.lipschitz
        # A cheap conservative distance for the approach: the untextured shape minus the
        # texture's largest displacement (CompositeSpecimen: |textured − shape| ≤ margin).
        margin = getattr(specimen, "texture_margin_um", None)
        self.bound_sdf = None
        if callable(shape) and margin is not None and np.isfinite(margin) and margin >= 0:
            def bound(points_um: np.ndarray, margin=float(margin)) -> np.ndarray:
                return smooth(points_um) - margin

            self.bound_sdf = bound
        self.detector = detector_direction_world(camera, pose, settings)
        # analytic normals where a specimen provides them, else batched tetrahedral differences
        self._own_normals = type(specimen).normals is not Specimen.normals

    def normals(self, points_um: np.ndarray) -> np.ndarray:
        """Unit outward normals (N, 3) of the (textured) specimen surface."""
        if self._own_normals:
            return np.asarray(self.specimen.normals(points_um), dtype=np.float64)
        # (3, N, 4) rows: each specimen column is contiguous (see semrecon.sem.marching)
        queries = points_um.T[:, :, None] + _NORMAL_OFFSETS.T[:, None, :]
        queries = queries.reshape(3, -1).astype(np.float32).T
        values = self.trace_sdf(queries).reshape(len(points_um), 4)
        # Σ_k f_k·k, written out: a BLAS product here would start threads that spin
        # against the render threads
        gradient = np.empty((len(values), 3))
        for axis in range(3):
            corner = _TETRAHEDRON[:, axis]
            gradient[:, axis] = (corner[0] * values[:, 0] + corner[1] * values[:, 1]
                                 + corner[2] * values[:, 2] + corner[3] * values[:, 3])
        norm = np.linalg.norm(gradient, axis=1, keepdims=True)
        return gradient / np.maximum(norm, 1e-12)

    def shade(self, origins: np.ndarray, directions: np.ndarray, grid: tuple[int, int], *,
              tile: int = 8, start_nm: np.ndarray | None = None,
              banded: bool = True, subpixel: bool = False) -> ShadedRays:
        """Trace rays (N = rows·cols of ``grid``, row-major) and compute their SE yield.

        ``start_nm`` gives known safe ray parameters (sub-pixel rays: their pixel's
        :attr:`ShadedRays.safe_start_nm`). Large grids are shaded in interleaved bands, one
        per render band (:mod:`semrecon.sem.threads`): band j takes the rows of cone tiles
        j, j + B, j + 2B, … (or rays j, j + B, … of a column of sub-pixel rays), which
        spreads the specimen's costly rays evenly over the bands. Every ray and every cone
        tile is independent, so the result does not depend on the banding. ``banded=False``
        shades them here in one pass (for a caller that is itself one band of a job).
        ``subpixel``: the rays are pixel-area integration's sub-pixel rays (they march by
        segment tracing only where the specimen's ``segment_tracing_subpixel`` says so).
        """
        rows, cols = grid
        bands = render_threads() if banded else 1
        unit = 1 if cols == 1 else tile  # whole cone tiles per band
        if bands == 1 or rows * cols < _THREAD_MIN_RAYS or -(-rows // unit) < bands:
            return self._shade(origins, directions, grid, tile=tile, start_nm=start_nm,
                               subpixel=subpixel)
        band_of_row = (np.arange(rows) // unit) % bands
        # a partial last tile row stays last in its band (its tiles are padded at the end)
        rays = [(np.flatnonzero(band_of_row == band)[:, None] * cols
                 + np.arange(cols)).ravel() for band in range(bands)]

        def shade_band(index):
            return self._shade(origins[index], directions[index], (len(index) // cols, cols),
                               tile=tile, subpixel=subpixel,
                               start_nm=None if start_nm is None else start_nm[:, index])

        parts = map_in_bands(shade_band, rays)
        order = np.concatenate(rays)

        def joined(name: str) -> np.ndarray:
            values = np.concatenate([getattr(part, name) for part in parts], axis=-1)
            result = np.empty_like(values)
            result[..., order] = values
            return result

        fields = {name: joined(name) for name in ("signal", "kind", "on_specimen", "t_nm",
                                                  "surface_t_nm")}
        normals = np.empty((rows * cols, 3))
        normals[order] = np.concatenate([part.normals for part in parts])
        safe = (None if any(part.safe_start_nm is None for part in parts)
                else joined("safe_start_nm"))
        return ShadedRays(**fields, normals=normals,
                          sdf_evaluations=sum(p.sdf_evaluations for p in parts),
                          safe_start_nm=safe)

    def _shade(self, origins: np.ndarray, directions: np.ndarray, grid: tuple[int, int], *,
               tile: int, start_nm: np.ndarray | None, subpixel: bool = False) -> ShadedRays:
        settings = self.settings
        segment_sdf = None if subpixel and not self.segment_subpixel else self.segment_sdf
        hits: SurfaceHits = trace_primary_rays(
            self.trace_sdf, origins.reshape(*grid, 3), directions.reshape(*grid, 3),
            self.bounds_um * NM_PER_UM, tolerance_um=self.tolerance_um,
            lipschitz=self.lipschitz, max_steps=settings.max_steps, tile=tile,
            bound_sdf=self.bound_sdf, bound_lipschitz=self.shading_lipschitz,
            start_nm=start_nm, cone_reach=self.cone_reach, segment_sdf=segment_sdf)
        on_specimen = hits.hit.copy()
        normals = np.full((len(on_specimen), 3), np.nan)
        points = hits.points_um.copy()
        if on_specimen.any():
            normals[on_specimen] = self.normals(points[on_specimen])
        surface = on_specimen.copy()
        surface_t = np.where(on_specimen, hits.t_nm, np.nan)
        if self.substrate_z is not None:
            t_plane = _substrate_hits(origins, directions, self.substrate_z)
            on_plane = np.isfinite(t_plane) & ~(on_specimen & (hits.t_nm <= t_plane))
            on_specimen &= ~on_plane
            plane = np.flatnonzero(on_plane)
            points[plane] = (origins[plane] + t_plane[plane, None] * directions[plane]) / NM_PER_UM
            normals[plane] = [0.0, 0.0, 1.0]
            surface |= on_plane
            surface_t[plane] = t_plane[plane]
        signal = np.zeros(len(on_specimen))
        shade = np.flatnonzero(surface)
        if shade.size:
            material = np.full(shade.size, float(settings.substrate_yield))
            part = on_specimen[shade]
            if part.any():
                material[part] = self.specimen.material_yield(points[shade[part]])
            sample = SurfaceSample(points_um=points[shade], normals=normals[shade],
                                   ray_directions=directions[shade], material_yield=material)
            signal[shade] = secondary_electron_yield(
                self.shading_sdf, sample, self.detector, self.occluders, settings,
                pixel_size_um=self.pixel_um, lipschitz=self.shading_lipschitz)
        normals[~on_specimen] = np.nan
        kind = np.where(on_specimen, 1, np.where(surface, 2, 0)).astype(np.int8)
        return ShadedRays(signal=signal, kind=kind, on_specimen=on_specimen,
                          t_nm=np.where(on_specimen, hits.t_nm, np.nan),
                          surface_t_nm=surface_t, normals=normals,
                          sdf_evaluations=hits.sdf_evaluations,
                          safe_start_nm=hits.safe_start_nm)
