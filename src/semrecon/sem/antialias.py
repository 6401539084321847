"""Pixel-area integration of the SE yield across edges, so that edges move continuously.

A pixel records the yield averaged over its area: the beam sweeps along the line (+u)
while the detector integrates, and the spot plus the SE2 spread cover about one line
spacing (v). One ray per pixel would instead quantise every edge to whole pixels and lock
sub-pixel motion — fatal for the EPI method, whose depth lives in ~0.01 px of trace slope
(physics.md §4), and for a radiance field that must explain edges seen from 360 views.

Where the yield is smooth, the pixel-centre sample is the area mean (midpoint rule). Where
a pixel differs from a neighbour in what the beam meets (specimen, substrate, vacuum), in
depth by more than a steep face explains (an occlusion edge: a wall seen edge-on may hide
in between), or in yield by more than a threshold, the mean is integrated across the edge:
along u through the pixel centre if the change runs along u, else along v. For a straight
edge that 1-D integral *is* the area mean (the covered fraction varies linearly across the
pixel). The integral is adaptive: ``samples`` sub-intervals by the trapezoid rule, each
halved while its ends still differ — in kind or depth ``refinements`` times, so a
silhouette is located to ``1 / (samples · 2^refinements)`` px (1/128 px by default); in
yield only, twice (1/16 px).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

__all__ = ["ShadePoints", "integrate_pixels", "pixels_to_integrate"]

#: ``shade(u, v) -> (signal, kind, depth_px)``: yield, kind of surface (0 vacuum,
#: 1 specimen, 2 substrate) and depth along the ray in pixel sizes (NaN in vacuum) at image
#: positions (px, float arrays of one shape).
ShadePoints = Callable[[np.ndarray, np.ndarray],
                       tuple[np.ndarray, np.ndarray, np.ndarray]]

#: Halvings for intervals whose ends differ only in yield (creases, material borders, steep
#: but continuous shading): 1/16 px with 4 samples; silhouettes and occlusion edges, where
#: sub-pixel position matters most, get all ``refinements``.
_YIELD_REFINEMENTS = 2

#: Depth change (pixel sizes) per pixel of lateral distance that a face may show (≈ tan 85°)
#: plus a constant: larger jumps are occlusion edges.
_STEEPEST_SLOPE = 12.0
_DEPTH_SLACK = 2.0

#: Most rays shaded in one call for midpoints of levels still to come (_ShadedAhead).
_AHEAD_RAYS = 16384

#: Fewer pixels than this per band are integrated in one (a band's start-up would
#: dominate).
_MIN_BAND_PIXELS = 256
#: Bands take interleaved blocks of this many pixel rows (or columns).
_BAND_BLOCK_PX = 8


def _depth_jump(depth_a: np.ndarray, depth_b: np.ndarray, width_px) -> np.ndarray:
    """Whether two samples ``width_px`` apart lie on different surfaces (NaN: vacuum)."""
    with np.errstate(invalid="ignore"):
        return np.abs(depth_a - depth_b) > _DEPTH_SLACK + _STEEPEST_SLOPE * width_px


def _changes(signal: np.ndarray, kind: np.ndarray, depth: np.ndarray, threshold: float,
             axis: int) -> np.ndarray:
    """Pixels that differ from a neighbour along ``axis``."""
    first = [slice(None)] * 2
    second = [slice(None)] * 2
    first[axis], second[axis] = slice(None, -1), slice(1, None)
    jump = (np.diff(kind, axis=axis) != 0) | (np.abs(np.diff(signal, axis=axis)) > threshold)
    jump |= _depth_jump(depth[tuple(first)], depth[tuple(second)], 1.0)
    marked = np.zeros(signal.shape, dtype=bool)
    lower = [slice(None)] * 2
    upper = [slice(None)] * 2
    lower[axis], upper[axis] = slice(None, -1), slice(1, None)
    marked[tuple(lower)] |= jump
    marked[tuple(upper)] |= jump
    return marked


def _edge_strength(kind: np.ndarray, depth: np.ndarray, axis: int) -> np.ndarray:
    """How clearly a surface edge (kind change or occlusion edge) crosses each pixel along
    ``axis``: Sobel-weighted count (0–4) of the pixel's column (or row) and its two
    neighbours whose two neighbours along ``axis`` lie on different surfaces."""
    kinds = np.pad(kind, 1, mode="edge")
    depths = np.pad(depth, 1, mode="edge")
    if axis == 1:
        before, after = (slice(None), slice(None, -2)), (slice(None), slice(2, None))
    else:
        before, after = (slice(None, -2), slice(None)), (slice(2, None), slice(None))
    # across the pixel: its neighbours 2 px apart on either side
    split = ((kinds[before] != kinds[after])
             | _depth_jump(depths[before], depths[after], 2.0)).astype(np.int8)
    if axis == 1:  # rows r-1, r, r+1 of the central-difference map (H+2, W)
        return split[:-2] + 2 * split[1:-1] + split[2:]
    return split[:, :-2] + 2 * split[:, 1:-1] + split[:, 2:]


def pixels_to_integrate(signal: np.ndarray, kind: np.ndarray, depth: np.ndarray,
                        threshold: float) -> tuple[np.ndarray, np.ndarray]:
    """Which pixels to integrate, and along which axis.

    A pixel with changes both ways is integrated across the surface edge that runs through
    it: the axis along which its 3 × 3 neighbourhood shows more kind changes or occlusion
    edges (Sobel-weighted), then the larger central difference of the yield. The edge must
    not be judged by the yield alone: a wall seen edge-on at the top edge of a box is a
    bright sliver thinner than a pixel, and the centre rays that happen to land on it differ
    most in yield from their neighbours *along* the edge; integrated that way, the pixel
    would stay on the sliver (yield ≈ 12 instead of its ~0.2-px share) — dashed "edge
    glitter" along every textured top edge.

    Returns
    -------
    along_u, along_v : ndarray of bool, shape (H, W)
        Disjoint masks.
    """
    in_u = _changes(signal, kind, depth, threshold, axis=1)
    in_v = _changes(signal, kind, depth, threshold, axis=0)
    padded = np.pad(signal, 1, mode="edge")
    steep_u = np.abs(padded[1:-1, 2:] - padded[1:-1, :-2])
    steep_v = np.abs(padded[2:, 1:-1] - padded[:-2, 1:-1])
    # the geometric edge dominates; the yield only breaks ties (diagonal edges, texture)
    steep_u = steep_u + 1e3 * _edge_strength(kind, depth, axis=1)
    steep_v = steep_v + 1e3 * _edge_strength(kind, depth, axis=0)
    both = in_u & in_v
    along_u = in_u & ~(both & (steep_v > steep_u))
    along_v = in_v & ~along_u
    return along_u, along_v


def integrate_pixels(
    signal: np.ndarray,
    kind: np.ndarray,
    depth: np.ndarray,
    shade: ShadePoints,
    *,
    samples: int = 4,
    refinements: int = 5,
    threshold: float = 0.15,
    bands: int = 1,
    map_bands: Callable | None = None,
) -> tuple[np.ndarray, int]:
    """Replace the pixel-centre yield by the pixel mean where it matters.

    Parameters
    ----------
    signal : ndarray, shape (H, W)
        Yield at the pixel centres (pixel (r, c) has its centre at (u, v) = (c, r)).
    kind : ndarray of int, shape (H, W)
        Surface kind at the pixel centres.
    depth : ndarray, shape (H, W)
        Depth along the rays in pixel sizes (NaN in vacuum).
    shade : callable
        See :data:`ShadePoints`.
    samples : int
        Even number of initial sub-intervals (the centre sample is reused).
    refinements : int
        Halvings of sub-intervals whose ends still differ.
    threshold : float
        Yield difference that counts as "differ" (a flat face-on surface has yield 1).
    bands : int
        Split the pixels to integrate into this many interleaved sets (pixel i of the list
        goes to set i mod ``bands``), each integrated through all its refinements by one
        call of ``map_bands``. Every pixel's integral depends on its own samples only, so
        the result does not depend on the split; one call per band for the whole adaptive
        integral (instead of one per refinement level) keeps its bookkeeping and its small
        late levels parallel as well.
    map_bands : callable, optional
        ``map_bands(function, items) -> [function(item) for item in items]``, possibly in
        parallel (:func:`semrecon.sem.threads.map_in_bands`); needed for ``bands`` > 1.

    Returns
    -------
    integrated : ndarray, shape (H, W)
    rays : int
        Extra rays shaded.
    """
    if samples < 2 or samples % 2:
        raise ValueError(f"samples must be an even number ≥ 2, got {samples}.")
    along_u, along_v = pixels_to_integrate(signal, kind, depth, threshold)
    result = np.array(signal, dtype=np.float64)
    rows_u, cols_u = np.nonzero(along_u)
    rows_v, cols_v = np.nonzero(along_v)
    rows = np.concatenate([rows_u, rows_v])
    cols = np.concatenate([cols_u, cols_v])
    if rows.size == 0:
        return result, 0
    # the integration axis of each pixel: 1 along u, 0 along v
    axis_u = np.concatenate([np.ones(rows_u.size), np.zeros(rows_v.size)])

    def integrate(part: np.ndarray) -> tuple[np.ndarray, int]:
        return _integrate_selected(signal, kind, depth, shade, rows[part], cols[part],
                                   axis_u[part], samples=samples, refinements=refinements,
                                   threshold=threshold)

    count = max(1, min(int(bands), rows.size // _MIN_BAND_PIXELS))
    # blocks of rows (pixels integrated along u) or of columns (along v), interleaved:
    # neighbours that share an end sample stay in one band, which shades it once
    block = np.where(axis_u == 1, rows, cols) // _BAND_BLOCK_PX
    parts = [np.flatnonzero(block % count == band) for band in range(count)]
    if count == 1 or map_bands is None:
        outcomes = [integrate(part) for part in parts]
    else:
        outcomes = map_bands(integrate, parts)
    rays = 0
    for part, (total, spent) in zip(parts, outcomes, strict=True):
        result[rows[part], cols[part]] = total
        rays += spent
    return result, rays


def _integrate_selected(signal, kind, depth, shade: ShadePoints, rows: np.ndarray,
                        cols: np.ndarray, axis_u: np.ndarray, *, samples: int,
                        refinements: int, threshold: float) -> tuple[np.ndarray, int]:
    """The adaptive integral (module docstring) of the pixels (``rows``, ``cols``), each
    along u where ``axis_u`` is 1, else along v: their means (n,) and the rays shaded."""
    axis_v = 1.0 - axis_u
    offsets = np.arange(samples + 1) / samples - 0.5
    position = offsets[None, :]  # along the axis, relative to the pixel centre
    values = np.empty((rows.size, samples + 1))
    kinds = np.empty((rows.size, samples + 1), dtype=np.int8)
    depths = np.empty((rows.size, samples + 1))
    centre = samples // 2
    values[:, centre] = signal[rows, cols]
    kinds[:, centre] = kind[rows, cols]
    depths[:, centre] = depth[rows, cols]
    others = np.ones(samples + 1, dtype=bool)
    others[centre] = False
    u = cols[:, None] + axis_u[:, None] * position
    v = rows[:, None] + axis_v[:, None] * position
    # The ends of neighbouring pixels integrated along the same axis coincide (u = c + ½
    # of one is u = (c + 1) − ½ of the next): each such point is shaded once.
    u_first, v_first = u[:, others].ravel(), v[:, others].ravel()
    grid = 2 * samples  # the samples lie on a grid of 1 / (2 · samples) px
    key = (np.rint(grid * v_first).astype(np.int64) + grid) * (grid * (signal.shape[1] + 2))
    key += np.rint(grid * u_first).astype(np.int64) + grid
    _, first, inverse = np.unique(key, return_index=True, return_inverse=True)
    shaded = _shade(shade, u_first[first], v_first[first])
    inverse = inverse.reshape(rows.size, samples)
    values[:, others], kinds[:, others], depths[:, others] = (part[inverse] for part in shaded)
    rays = int(first.size)

    pixel = np.repeat(np.arange(rows.size), samples)
    a = np.tile(offsets[:-1], rows.size)
    b = np.tile(offsets[1:], rows.size)
    value_a, value_b = values[:, :-1].ravel(), values[:, 1:].ravel()
    kind_a, kind_b = kinds[:, :-1].ravel(), kinds[:, 1:].ravel()
    depth_a, depth_b = depths[:, :-1].ravel(), depths[:, 1:].ravel()
    total = np.zeros(rows.size)
    ahead = _ShadedAhead(shade, cols, rows, axis_u, samples * 2 ** refinements)
    for level in range(refinements + 1):
        geometric = (kind_a != kind_b) | _depth_jump(depth_a, depth_b, b - a)
        split = geometric.copy()
        if level < _YIELD_REFINEMENTS:  # a yield change alone: creases, material borders
            split |= np.abs(value_a - value_b) > threshold
        if level == refinements:
            split[:] = False
        keep = ~split
        np.add.at(total, pixel[keep], 0.5 * (value_a[keep] + value_b[keep]) * (b[keep] - a[keep]))
        if not split.any():
            break
        owner, a_split, b_split = pixel[split], a[split], b[split]
        middle = 0.5 * (a_split + b_split)
        # Once the levels to come split by kind and depth alone, an interval split for
        # them is a bisection down one path: its later midpoints are shaded now, in this
        # call (_ShadedAhead).
        ahead_levels = np.where(geometric[split] & (level + 1 >= _YIELD_REFINEMENTS),
                                refinements - level, 1)
        value_m, kind_m, depth_m = ahead.midpoints(owner, a_split, b_split, ahead_levels)
        pixel = np.concatenate([owner, owner])
        a, b = np.concatenate([a_split, middle]), np.concatenate([middle, b_split])
        value_a, value_b = (np.concatenate([value_a[split], value_m]),
                            np.concatenate([value_m, value_b[split]]))
        kind_a, kind_b = (np.concatenate([kind_a[split], kind_m]),
                          np.concatenate([kind_m, kind_b[split]]))
        depth_a, depth_b = (np.concatenate([depth_a[split], depth_m]),
                            np.concatenate([depth_m, depth_b[split]]))
    return total, rays + ahead.rays


class _ShadedAhead:
    """Midpoints of refined sub-intervals, shaded a few levels ahead where that is cheap.

    Near a silhouette the last refinements are a bisection: of an interval's two halves
    only the one whose ends still differ splits again. Shaded one level per call, each
    level's few rays crawl the same wall for the whole march again (a call costs its
    ~100 marching iterations, not its rays); so where few intervals split, the midpoints
    of all the levels still to come are shaded in one call (2^k − 1 per interval for k
    levels, as many levels as keep the call within :data:`_AHEAD_RAYS` rays), kept by
    their position, and looked up when their level comes. Only points on the grid of
    1 / ``grid`` px are shaded, and each ray's result does not depend on its companions
    in a call, so the means are the same; only points no level asks for are shaded in
    addition.
    """

    def __init__(self, shade: ShadePoints, cols, rows, axis_u, grid: int):
        self.shade, self.cols, self.rows, self.axis_u = shade, cols, rows, axis_u
        self.grid = grid
        self.keys = np.empty(0, dtype=np.int64)
        self.values = np.empty(0)
        self.kinds = np.empty(0, dtype=np.int8)
        self.depths = np.empty(0)
        self.rays = 0

    def _key(self, owner, offset):
        return owner * (self.grid + 1) + np.rint((offset + 0.5) * self.grid).astype(np.int64)

    def _shade_points(self, owner, offset):
        axis_u = self.axis_u[owner]
        shaded = _shade(self.shade, self.cols[owner] + axis_u * offset,
                        self.rows[owner] + (1.0 - axis_u) * offset)
        self.rays += offset.size
        keys = np.concatenate([self.keys, self._key(owner, offset)])
        order = np.argsort(keys, kind="stable")
        self.keys = keys[order]
        self.values = np.concatenate([self.values, shaded[0]])[order]
        self.kinds = np.concatenate([self.kinds, shaded[1]])[order]
        self.depths = np.concatenate([self.depths, shaded[2]])[order]

    def midpoints(self, owner, a, b, levels):
        """(yield, kind, depth) at the midpoints of intervals [a, b] of pixels ``owner``;
        those not shaded yet are shaded together with the midpoints of up to ``levels``
        (per interval) levels of halves below, within the call's ray budget."""
        middle = 0.5 * (a + b)
        keys = self._key(owner, middle)
        found = np.searchsorted(self.keys, keys)
        known = found < self.keys.size
        known[known] = self.keys[found[known]] == keys[known]
        if not known.all():
            new = np.flatnonzero(~known)
            # the most levels that keep 2^levels − 1 points per interval within the budget
            budget = max(1, int(np.log2(_AHEAD_RAYS / new.size + 1)))
            depth = np.minimum(levels[new], budget)
            owners, offsets = [], []
            for count in np.unique(depth):
                group = new[depth == count]
                parts = 2 ** int(count)  # the interior points of [a, b] cut into `parts`
                fraction = np.arange(1, parts) / parts
                offsets.append((a[group, None] + (b[group] - a[group])[:, None]
                                * fraction[None, :]).ravel())
                owners.append(np.repeat(owner[group], parts - 1))
            self._shade_points(np.concatenate(owners), np.concatenate(offsets))
            found = np.searchsorted(self.keys, keys)
        return self.values[found], self.kinds[found], self.depths[found]


def _shade(shade: ShadePoints, u: np.ndarray, v: np.ndarray):
    shape = u.shape
    value, kind, depth = shade(np.ascontiguousarray(u, dtype=np.float64).ravel(),
                               np.ascontiguousarray(v, dtype=np.float64).ravel())
    return (np.asarray(value, dtype=np.float64).reshape(shape),
            np.asarray(kind, dtype=np.int8).reshape(shape),
            np.asarray(depth, dtype=np.float64).reshape(shape))
