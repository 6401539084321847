"""Vectorised sphere tracing of specimen SDFs along the SEM's own rays.

The rays come from :func:`semrecon.geometry.generate_rays` (nm, {W}); the specimen's SDF
takes µm. Precision matters: the central camera's pivot lies ~26 mm from the specimen, yet
the EPI method needs projections good to ~0.001 px (physics.md §4). So every ray is
re-based at its box entry point (float64, nm → µm once) and marched by the distance ``s``
from there; the depth is ``near + s``. A ray hits only once a sample lies inside the
material; the crossing is then refined by regula falsi inside that bracket, to far below a
pixel (the loops are in :mod:`semrecon.sem.marching`).

Accelerations, none of which changes the result:

* rays start at the specimen box (``ray_box_bounds``) and rays that miss it cost nothing;
* *cone tiles*: one ray per 8×8 tile marches first with steps shrunk by the tile's radius,
  a conservative bound (Lipschitz), and hands its safe distance to the tile's rays;
* a cheap bound of the distance (the untextured shape) carries rays up to the surface;
* every primary ray also reports how far its own spheres, shrunk by half a pixel, leave
  space empty: where the sub-pixel rays of pixel-area integration may start;
* active-ray compaction: each step evaluates the SDF only on rays still marching;
* rays that crawl beside walls finish with several certified samples per SDF call;
* where the specimen bounds its slope along rays, rays march by segment tracing instead
  (:func:`semrecon.sem.marching.segment_trace`): beside walls seen edge-on, steps grow by
  the inverse sine of the grazing angle.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from semrecon.core.units import NM_PER_UM
from semrecon.geometry import ray_box_bounds
from semrecon.sem import marching
from semrecon.sem.shadow import soft_shadow

__all__ = [
    "SdfFunction",
    "SurfaceHits",
    "approach_surface",
    "refine_crossings",
    "soft_shadow",
    "sphere_trace",
    "trace_primary_rays",
]

#: A signed distance function: points (N, 3) in µm → distances (N,) in µm.
SdfFunction = Callable[[np.ndarray], np.ndarray]

#: Regula falsi stops a ray within this share of the hit tolerance of the surface
#: (1e-4 px by default), after at most _REFINE_ITERATIONS.
_REFINE_PRECISION = 2e-3
_REFINE_ITERATIONS = 4

#: Segment tracing's steps per ray; rays still marching then (crawling beside a surface
#: within the texture's reach) go on with :func:`semrecon.sem.marching.trace`, whose
#: batched samples cost less per step once few rays are left.
_SEGMENT_STEPS = 96


@dataclass(frozen=True)
class SurfaceHits:
    """Where primary rays meet the surface.

    Attributes
    ----------
    t_nm : ndarray, shape (N,)
        Ray parameter of the hit: distance along the unit ray from its origin (nm); NaN for
        rays that miss.
    hit : ndarray of bool, shape (N,)
    points_um : ndarray, shape (N, 3)
        Hit points in {W} (µm, float64); NaN for misses.
    sdf_evaluations : int
        Number of points the SDF was evaluated at (for profiling).
    safe_start_nm : ndarray, shape (2, N) or None
        Per ray: where its tile's cone began and how far it found space empty, also for any
        ray within the ``cone_reach`` (NaN where no cone ran; None without cones). A nearby
        ray may start at the second value if it enters the box no earlier than the first.
    """

    t_nm: np.ndarray
    hit: np.ndarray
    points_um: np.ndarray
    sdf_evaluations: int
    safe_start_nm: np.ndarray | None = None


def _rows(array: np.ndarray) -> np.ndarray:
    """(N, 3) → contiguous (3, N) float64."""
    return np.ascontiguousarray(np.asarray(array, dtype=np.float64).T)


def sphere_trace(
    sdf: SdfFunction,
    base_um: np.ndarray,
    directions: np.ndarray,
    length_um: np.ndarray,
    *,
    tolerance_um: float,
    lipschitz: float = 1.0,
    max_steps: int = 256,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, int]:
    """March rays from ``base_um`` along ``directions`` until they enter the material.

    See :func:`semrecon.sem.marching.trace`: steps of ``max(sdf / lipschitz, tolerance)``
    (over-relaxed beside surfaces, secant-capped near them; the smallest step grows for rays
    that crawl for long), and a ray stops only once its SDF is ≤ 0. The last outside and
    the first inside sample bracket the surface.

    Parameters
    ----------
    sdf : callable
        Signed distance (µm) of points (N, 3) in µm.
    base_um : ndarray, shape (N, 3)
        Start points (µm, float64).
    directions : ndarray, shape (N, 3)
        Unit directions.
    length_um : ndarray, shape (N,)
        How far each ray may march (µm); rays with length ≤ 0 are not traced.
    tolerance_um : float
        Smallest step (µm); the bracket of a hit is at most this wide, or one SDF step.
    lipschitz : float
        Upper bound of |∇sdf|: steps are sdf / lipschitz.
    max_steps : int

    Returns
    -------
    s_um : ndarray, shape (N,)
        Secant estimate of the crossing, as distance from the base (µm); for misses, how far
        the ray got.
    hit : ndarray of bool, shape (N,)
    bracket_um : ndarray, shape (N, 2)
        (last outside, first inside) distances of each hit.
    bracket_sdf : ndarray, shape (N, 2)
        The SDF at those two distances (µm).
    evaluations : int
        SDF evaluations spent.
    """
    s, hit, bracket, bracket_sdf, evaluations, _ = marching.trace(
        sdf, _rows(base_um), _rows(directions), np.asarray(length_um, dtype=np.float64),
        tolerance=tolerance_um, lipschitz=lipschitz, max_steps=max_steps)
    return s, hit, bracket, bracket_sdf, evaluations


def refine_crossings(
    sdf: SdfFunction,
    base_um: np.ndarray,
    directions: np.ndarray,
    bracket_um: np.ndarray,
    bracket_sdf: np.ndarray,
    *,
    iterations: int = 3,
    precision_um: float | None = None,
) -> tuple[np.ndarray, int]:
    """Locate ``sdf = 0`` inside each ray's bracket by the Illinois (regula falsi) method.

    Derivative-free and always inside the bracket, so it cannot run off at a sharp edge;
    it converges superlinearly on smooth surfaces. With ``precision_um`` a ray stops once a
    guess lies that close to the surface (after at most ``iterations``).

    Returns
    -------
    s_um : ndarray, shape (N,)
        The crossing as distance from the base (µm).
    evaluations : int
    """
    return marching.refine(sdf, _rows(base_um), _rows(directions), bracket_um, bracket_sdf,
                           iterations=iterations, precision=precision_um)


def approach_surface(
    bound: SdfFunction,
    base_um: np.ndarray,
    directions: np.ndarray,
    length_um: np.ndarray,
    *,
    tolerance_um: float,
    lipschitz: float = 1.0,
    max_steps: int = 256,
) -> tuple[np.ndarray, int]:
    """March rays by a cheap lower bound of the distance to the surface until it is small.

    ``bound`` must never exceed the true distance (e.g. an untextured shape's SDF minus the
    texture's largest displacement). Where it drops below ``tolerance_um`` the exact SDF
    takes over, so the result is that of tracing the exact SDF alone.

    Returns
    -------
    s_um : ndarray, shape (N,)
        Safe distance from the base (µm); ≥ ``length_um`` for rays that leave their segment.
    evaluations : int
    """
    s, evaluations, _ = marching.approach(
        bound, _rows(base_um), _rows(directions), np.asarray(length_um, dtype=np.float64),
        tolerance=tolerance_um, lipschitz=lipschitz, max_steps=max_steps)
    return s, evaluations


def _tile_view(array: np.ndarray, tile: int) -> tuple[np.ndarray, int, int]:
    """Pad an (H, W, ...) array by edge replication to a multiple of ``tile``; tile it."""
    height, width = array.shape[:2]
    rows, cols = -(-height // tile), -(-width // tile)
    pad = [(0, rows * tile - height), (0, cols * tile - width)] + [(0, 0)] * (array.ndim - 2)
    padded = np.pad(array, pad, mode="edge")
    shape = (rows, tile, cols, tile, *array.shape[2:])
    tiled = padded.reshape(shape).swapaxes(1, 2).reshape(rows * cols, tile * tile,
                                                         *array.shape[2:])
    return tiled, rows, cols


def _untile(values: np.ndarray, rows: int, cols: int, tile: int, height: int,
            width: int) -> np.ndarray:
    """Inverse of :func:`_tile_view` for one value per tile: expand to (H, W)."""
    grid = values.reshape(rows, cols)
    return np.repeat(np.repeat(grid, tile, axis=0), tile, axis=1)[:height, :width]


def _cone_tiles(
    sdf: SdfFunction,
    origins_nm: np.ndarray,
    directions: np.ndarray,
    near_nm: np.ndarray,
    far_nm: np.ndarray,
    *,
    tile: int,
    lipschitz: float,
    max_steps: int,
    reach: tuple[float, float] = (0.0, 0.0),
) -> tuple[np.ndarray, np.ndarray, int]:
    """A safe start (nm) for every ray of an (H, W) grid from one cone per tile.

    The rays of a tile stay within ``a + b·t`` of the tile's centre ray at equal ``t``
    (a = largest origin offset, b = largest direction difference), so marching the centre
    ray by ``(sdf/lipschitz − a − b·t)/(1 + b)`` never steps past a surface of any of them.
    ``reach`` = (Δa nm, Δb) widens the cones so the start also holds for rays that far from
    the grid's rays (sub-pixel rays) — provided they enter the box no earlier than the cone
    began, the second array returned (NaN where no ray of the tile meets the box).
    """
    height, width = near_nm.shape
    o_tiles, rows, cols = _tile_view(origins_nm, tile)
    d_tiles, _, _ = _tile_view(directions, tile)
    near_tiles, _, _ = _tile_view(np.where(near_nm <= far_nm, near_nm, np.inf), tile)
    far_tiles, _, _ = _tile_view(np.where(near_nm <= far_nm, far_nm, -np.inf), tile)
    centre_o = o_tiles.mean(axis=1)
    centre_d = d_tiles.mean(axis=1)
    centre_d /= np.linalg.norm(centre_d, axis=1, keepdims=True)
    spread_o = np.max(np.linalg.norm(o_tiles - centre_o[:, None], axis=2), axis=1) + reach[0]
    spread_d = np.max(np.linalg.norm(d_tiles - centre_d[:, None], axis=2), axis=1) + reach[1]
    t_start = np.min(near_tiles, axis=1)
    t_end = np.max(far_tiles, axis=1)
    t = np.where(np.isfinite(t_start), t_start, 0.0)
    base_um = (centre_o + t[:, None] * centre_d) / NM_PER_UM
    s = np.zeros(len(t))  # µm from base
    active = np.flatnonzero(np.isfinite(t_start) & (t_end > t_start))
    evaluations = 0
    for _ in range(max_steps):
        if active.size == 0:
            break
        points = base_um[active] + s[active, None] * centre_d[active]
        bound = np.asarray(sdf(points), dtype=np.float64) / lipschitz
        evaluations += active.size
        t_here = t[active] + s[active] * NM_PER_UM
        radius_um = (spread_o[active] + spread_d[active] * t_here) / NM_PER_UM
        step = (bound - radius_um) / (1.0 + spread_d[active])
        # Stop when the cone touches a surface: the tile's rays take over from here.
        stalled = step < 0.25 * np.maximum(radius_um, 1e-6)
        advance = np.where(stalled, 0.0, step)
        s[active] += advance
        done = stalled | (t[active] + s[active] * NM_PER_UM >= t_end[active])
        active = active[~done]
    safe_nm = t + s * NM_PER_UM
    safe_nm[~np.isfinite(t_start)] = np.inf  # no ray of the tile meets the box
    began = np.where(np.isfinite(t_start), t_start, np.nan)
    return (_untile(safe_nm, rows, cols, tile, height, width),
            _untile(began, rows, cols, tile, height, width), evaluations)


def trace_primary_rays(
    sdf: SdfFunction,
    origins_nm: np.ndarray,
    directions: np.ndarray,
    bounds_nm: np.ndarray,
    *,
    tolerance_um: float,
    lipschitz: float = 1.0,
    max_steps: int = 256,
    tile: int = 8,
    bound_sdf: SdfFunction | None = None,
    bound_lipschitz: float = 1.0,
    start_nm: np.ndarray | None = None,
    cone_reach: tuple[float, float] = (0.0, 0.0),
    segment_sdf: marching.SegmentFunction | None = None,
) -> SurfaceHits:
    """First intersection of a grid of rays with the surface ``sdf = 0`` inside a box.

    Parameters
    ----------
    sdf : callable
        Signed distance (µm) of points (N, 3) in µm.
    origins_nm, directions : ndarray, shape (H, W, 3)
        Rays of :func:`semrecon.geometry.generate_rays`, reshaped to the pixel grid.
    bounds_nm : array_like, shape (2, 3)
        Box in {W} that holds the surface (nm).
    tolerance_um : float
        Smallest sphere-tracing step (µm); the crossing is then refined within its bracket.
    lipschitz : float
        Upper bound of |∇sdf|.
    max_steps : int
        Per ray, and again for the tile cones.
    tile : int
        Cone tile edge (px); 1 switches the cones off.
    bound_sdf : callable, optional
        A cheaper function that never exceeds the distance to the surface; the cones and
        the approach to the surface march on it (see :func:`approach_surface`).
    bound_lipschitz : float
        Upper bound of |∇bound_sdf|.
    start_nm : ndarray, shape (2, N), optional
        (valid from, safe start) per ray, e.g. a pixel's :attr:`SurfaceHits.safe_start_nm`
        for its sub-pixel rays: a ray entering the box at or after the first value has no
        surface before the second.
    cone_reach : (float, float)
        Widen the cones by (nm, direction difference) so that the returned
        ``safe_start_nm`` also holds for rays that far from the grid's.
    segment_sdf : callable, optional
        ``sdf`` with a free distance along each ray from directional bounds
        (:data:`semrecon.sem.marching.SegmentFunction`): rays advance by segment tracing
        (:func:`semrecon.sem.marching.segment_trace`) instead of the bound's approach and
        plain sphere tracing; ``safe_start_nm`` then holds the cones' starts alone.

    Returns
    -------
    SurfaceHits
        Flattened in row-major order (N = H·W).
    """
    height, width = origins_nm.shape[:2]
    origins = origins_nm.reshape(-1, 3)
    dirs = directions.reshape(-1, 3)
    near, far = ray_box_bounds(origins, dirs, bounds_nm)
    evaluations = 0
    start = near.copy()
    if start_nm is not None:
        valid_from, safe = start_nm
        usable = np.isfinite(valid_from) & (near >= valid_from)
        start = np.where(usable, np.maximum(near, safe), near)
    safe_start = None
    if tile > 1 and height * width >= 4 * tile * tile:
        cone_sdf, cone_lipschitz = ((sdf, lipschitz) if bound_sdf is None
                                    else (bound_sdf, bound_lipschitz))
        safe, began, evaluations = _cone_tiles(
            cone_sdf, origins_nm, directions, near.reshape(height, width),
            far.reshape(height, width), tile=tile, lipschitz=cone_lipschitz,
            max_steps=max_steps, reach=cone_reach)
        safe = safe.reshape(-1)
        start = np.maximum(start, safe)
        safe_start = np.stack([began.reshape(-1), safe])
    length_um = (far - start) / NM_PER_UM
    length_um[~np.isfinite(length_um)] = -1.0
    marched = length_um > 0
    begin = np.where(np.isfinite(start), start, 0.0)
    dirs_rows = np.ascontiguousarray(dirs.T)
    base_rows = (origins.T + begin * dirs_rows) / NM_PER_UM
    # How far rays within the sub-pixel reach of each ray stray from it (µm), for the empty
    # space its own spheres certify; only where they continue the tile's empty cone.
    reach = None
    if safe_start is not None and (cone_reach[0] > 0 or cone_reach[1] > 0):
        reach = ((cone_reach[0] + cone_reach[1] * begin) / NM_PER_UM, float(cone_reach[1]))
    own_safe = None
    if segment_sdf is not None:  # directional steps beat the bound's; no own_safe then
        reach = None
    if bound_sdf is not None and segment_sdf is None:
        ahead, spent, own_safe = marching.approach(
            bound_sdf, base_rows, dirs_rows, length_um, tolerance=tolerance_um,
            lipschitz=bound_lipschitz, max_steps=max_steps, reach=reach)
        evaluations += spent
        ahead = np.minimum(ahead, np.maximum(length_um, 0.0))
        begin = begin + ahead * NM_PER_UM
        base_rows = base_rows + ahead * dirs_rows
        length_um = length_um - ahead
        if own_safe is not None:
            own_safe = (begin - ahead * NM_PER_UM) + own_safe * NM_PER_UM
        reach = None
    traced_safe = None
    if segment_sdf is not None:
        s, hit, bracket, bracket_sdf, spent, pending = marching.segment_trace(
            segment_sdf, base_rows, dirs_rows, length_um, tolerance=tolerance_um,
            max_steps=min(max_steps, _SEGMENT_STEPS))
        evaluations += spent
        if pending.any():  # long crawlers: on with plain marching (batched samples)
            rest = np.flatnonzero(pending)
            more = marching.trace(
                sdf, base_rows[:, rest] + s[rest] * dirs_rows[:, rest], dirs_rows[:, rest],
                length_um[rest] - s[rest], tolerance=tolerance_um, lipschitz=lipschitz,
                max_steps=max_steps)
            s[rest] += more[0]
            hit[rest] = more[1]
            bracket[rest] = more[2] + s[rest, None] - more[0][:, None]
            bracket_sdf[rest] = more[3]
            evaluations += more[4]
    else:
        s, hit, bracket, bracket_sdf, spent, traced_safe = marching.trace(
            sdf, base_rows, dirs_rows, length_um, tolerance=tolerance_um,
            lipschitz=lipschitz, max_steps=max_steps, reach=reach)
        evaluations += spent
    if traced_safe is not None:
        own_safe = begin + traced_safe * NM_PER_UM
    if own_safe is not None:
        # rays that entered the box after the tile's cone ended leave a gap: tile start
        continuous = marched & (near <= safe_start[1])
        safe_start[1] = np.where(continuous, np.maximum(safe_start[1], own_safe),
                                 safe_start[1])
    if hit.any():
        index = np.flatnonzero(hit)
        s[index], spent = marching.refine(
            sdf, base_rows[:, index], dirs_rows[:, index], bracket[index], bracket_sdf[index],
            iterations=_REFINE_ITERATIONS, precision=_REFINE_PRECISION * tolerance_um)
        evaluations += spent
    t_nm = np.where(hit, begin + s * NM_PER_UM, np.nan)
    points = np.full((len(t_nm), 3), np.nan)
    points[hit] = (base_rows[:, hit] + s[hit] * dirs_rows[:, hit]).T
    return SurfaceHits(t_nm=t_nm, hit=hit, points_um=points, sdf_evaluations=evaluations,
                       safe_start_nm=safe_start)


