"""Soft shadows towards the Everhart–Thornley detector (physics.md §6, collection)."""

from __future__ import annotations

import numpy as np

from semrecon.sem.marching import SdfFunction, sample_points
from semrecon.sem.specimens.sdf import at_least

__all__ = ["soft_shadow"]


def _penumbra_end(origins: np.ndarray, direction: np.ndarray, boxes: np.ndarray,
                  spread: float) -> np.ndarray:
    """Ray parameter (3, n origins) beyond which no point of the ray passes within
    ``spread · t`` of any of the boxes (B, 2, 3), so nothing in them can shadow it any more.

    Once the ray has crossed a box's bound along an axis i in its direction of travel (at
    t_i), its distance to that box is at least |l_i|·(t − t_i); where |l_i| > spread that
    exceeds spread · t for all t ≥ |l_i|·t_i / (|l_i| − spread). The earliest such t over
    the axes holds for one box (inf where no axis qualifies), the latest over the boxes for
    all of them.
    """
    end = np.full(origins.shape[1], -np.inf)
    for bounds in boxes:
        box_end = np.full(origins.shape[1], np.inf)
        for axis in range(3):
            component = float(direction[axis])
            if abs(component) <= spread:
                continue
            bound = bounds[1, axis] if component > 0 else bounds[0, axis]
            crossing = (bound - origins[axis]) / component
            box_end = np.minimum(box_end,
                                 abs(component) * crossing / (abs(component) - spread))
        end = np.maximum(end, box_end)
    return end


def soft_shadow(
    sdf: SdfFunction,
    points_um: np.ndarray,
    normals: np.ndarray,
    light_direction: np.ndarray,
    bounds_um: np.ndarray,
    *,
    penumbra_deg: float,
    bias_um: float,
    lipschitz: float = 1.0,
    max_steps: int = 32,
) -> np.ndarray:
    """Visibility of a distant detector from surface points, with soft penumbrae.

    Marches from each point (lifted by ``bias_um`` along its normal) towards the detector
    and keeps ``min(k·h/t)`` (Quilez's soft shadow), ``k = 1/tan(penumbra)``: the share of
    a cone of that half-angle that the nearest passing surface leaves open.

    The march goes on beyond the occluders' boxes until the cone can no longer reach any
    of them (:func:`_penumbra_end`): the penumbra of a top edge lies *above* the box (rays
    that pass over the edge within the cone), and stopping at the box would cut it off
    sharply. Beyond that point every sample would have k·h/t ≥ 1, so the result is that of
    marching on; tight boxes per part (a cube and the wide, flat substrate it stands on)
    only end the march sooner.

    Parameters
    ----------
    points_um, normals : ndarray, shape (N, 3)
    light_direction : ndarray, shape (3,)
        Unit direction towards the detector in {W}.
    bounds_um : ndarray, shape (2, 3) or (B, 2, 3)
        Box(es) of the occluders (nothing outside them casts a shadow).

    Returns
    -------
    ndarray, shape (N,)
        1 where the detector is in plain view, 0 in the umbra.
    """
    count = len(points_um)
    spread = float(np.tan(np.deg2rad(penumbra_deg)))
    light = np.asarray(light_direction, dtype=np.float64)
    boxes = np.asarray(bounds_um, dtype=np.float64).reshape(-1, 2, 3)
    # structure of arrays: (3, n) rows; the ray is origin + t · light
    origin = (np.asarray(points_um, dtype=np.float64)
              + bias_um * np.asarray(normals, dtype=np.float64)).T.copy()
    visibility = np.ones(count)
    end = _penumbra_end(origin, light, boxes, spread)
    index = np.flatnonzero(end > bias_um)
    # Every ray marches on its own, so the rays go in blocks that keep the loop's arrays in
    # the CPU caches (the same numbers as one pass over all of them).
    for start in range(0, index.size, SHADOW_BLOCK_RAYS):
        block = index[start:start + SHADOW_BLOCK_RAYS]
        visibility[block] = _march(sdf, origin[:, block], end[block], light, 1.0 / spread,
                                   bias_um, lipschitz, max_steps)
    visibility = np.clip(visibility, 0.0, 1.0)
    return visibility * visibility * (3.0 - 2.0 * visibility)  # smoothstep


#: Rays per block of the shadow march (:func:`soft_shadow`).
SHADOW_BLOCK_RAYS = 1 << 15


def _march(sdf: SdfFunction, origin: np.ndarray, end: np.ndarray, light: np.ndarray,
           sharpness: float, bias_um: float, lipschitz: float, max_steps: int) -> np.ndarray:
    """min(k·h/t) of rays from ``origin`` (3, n) along ``light`` up to ``end`` (n,)."""
    count = end.size
    result = np.empty(count)
    index = np.arange(count)
    # one array of ray states (origin (3), t, end, seen): finished rays leave in one call
    state = np.empty((6, count))
    state[0:3], state[4] = origin, end
    state[3], state[5] = bias_um, 1.0
    direction = np.broadcast_to(light[:, None], (3, count))
    min_step = 0.25 * bias_um
    for _ in range(max_steps):
        if index.size == 0:
            break
        t, end, seen = state[3], state[4], state[5]
        here = sample_points(state[0:3], direction[:, :index.size], t)
        distance = np.asarray(sdf(here), dtype=np.float64) / lipschitz
        np.minimum(seen, sharpness * distance / t, out=seen)
        t += at_least(distance, min_step, out=distance)
        keep = seen > 1e-3
        keep &= t < end
        if not keep.all():
            gone = ~keep
            result[index[gone]] = seen[gone]
            kept = np.flatnonzero(keep)
            index, state = index[kept], state.take(kept, axis=1)
    result[index] = state[5]
    return result
