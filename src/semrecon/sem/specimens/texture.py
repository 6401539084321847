"""Band-limited noise fixed to the specimen: roughness fields, height maps, grains, specks.

Everything here is a deterministic function of the point in {W} and a seed, so texture moves
with the specimen and never with the image.

* :class:`PeriodicNoise` — a periodic 3-D Gaussian random field of unit RMS on a grid,
  sampled trilinearly; its exact maximum and gradient bound keep sphere tracing safe.
* :class:`HeightField` — the same in 2-D for surfaces z = h(x, y) (fracture faces).
* :func:`grain_pattern` and :func:`speck_pattern` — cellular patterns from an integer hash
  (no grid, no periodicity): per-grain yield variation and small contamination spots.
"""

from __future__ import annotations

import functools

import numpy as np

__all__ = [
    "HeightField",
    "PeriodicNoise",
    "grain_pattern",
    "hash64",
    "hash_uniform",
    "speck_pattern",
    "trilinear_axis_gradient_bounds",
    "trilinear_gradient_bound",
]


def _spectral_field(seed: int, shape: tuple[int, ...], spacing_um: tuple[float, ...],
                    correlation_um: tuple[float, ...], hurst: float | None,
                    cutoff_um: float | None) -> np.ndarray:
    """A periodic Gaussian random field of unit RMS, by filtering white noise in Fourier space.

    With ``hurst=None`` the spectrum is Gaussian: correlation ∝ exp(−Σ (r_i/ℓ_i)²). With a
    Hurst exponent H the spectrum is self-affine, PSD ∝ (1 + (kℓ)²)^−(H + d/2), rolled off
    below ``cutoff_um`` wavelengths (the shortest scale kept).
    """
    rng = np.random.default_rng(seed)
    white = rng.standard_normal(shape)
    axes = [np.fft.fftfreq(n, d=h) for n, h in zip(shape, spacing_um, strict=True)]
    axes[-1] = np.fft.rfftfreq(shape[-1], d=spacing_um[-1])  # rfftn's half spectrum
    grids = np.meshgrid(*axes, indexing="ij", sparse=True)
    if hurst is None:
        # Amplitude filter whose square is the PSD of a Gaussian correlation exp(-(r/l)^2).
        exponent = sum((np.pi * f * length) ** 2 for f, length in
                       zip(grids, correlation_um, strict=True))
        amplitude = np.exp(-0.5 * exponent)
    else:
        k2 = sum((2 * np.pi * f * length) ** 2 for f, length in
                 zip(grids, correlation_um, strict=True))
        amplitude = (1.0 + k2) ** (-(hurst + len(shape) / 2) / 2)
        if cutoff_um:
            frequency2 = sum(f * f for f in grids)
            amplitude = amplitude * np.exp(-0.5 * frequency2 * cutoff_um ** 2 * 4.0)
    field = np.fft.irfftn(np.fft.rfftn(white) * amplitude, s=shape, axes=range(len(shape)))
    field -= field.mean()
    field /= field.std()
    return field


@functools.lru_cache(maxsize=32)
def _cached_noise(seed: int, size: int, cell_um: tuple[float, float, float],
                  correlation_um: tuple[float, float, float]) -> tuple[np.ndarray, float, float]:
    field = _spectral_field(seed, (size,) * 3, cell_um, correlation_um, None, None)
    padded = np.pad(field, ((0, 1),) * 3, mode="wrap").astype(np.float32)
    padded.setflags(write=False)
    return padded, float(np.abs(padded).max()), trilinear_gradient_bound(padded, cell_um)


def trilinear_gradient_bound(values: np.ndarray, spacing_um) -> float:
    """Upper bound of |∇| of the trilinear interpolant of a 3-D grid of samples.

    Inside a cell, ∂f/∂x is a bilinear blend of the cell's four x-edge differences divided by
    the spacing, so |∂f/∂x| ≤ (max |edge difference|) / h; the bound is the largest
    √(Σ_axis max²) over cells.
    """
    bounds = []
    for axis, spacing in enumerate(spacing_um):
        difference = np.abs(np.diff(values, axis=axis)) / spacing
        # Max over the 4 edges of each cell that run along `axis`.
        others = [a for a in range(3) if a != axis]
        for other in others:
            difference = np.maximum(np.take(difference, range(difference.shape[other] - 1),
                                            axis=other),
                                    np.take(difference, range(1, difference.shape[other]),
                                            axis=other))
        shape = [n - 1 for n in values.shape]
        bounds.append(difference[: shape[0], : shape[1], : shape[2]])
    return float(np.sqrt(bounds[0] ** 2 + bounds[1] ** 2 + bounds[2] ** 2).max())


def trilinear_axis_gradient_bounds(values: np.ndarray, spacing_um) -> np.ndarray:
    """Upper bounds (3,) of |∂f/∂x_k| of the trilinear interpolant of a 3-D grid (1/µm).

    Inside a cell, ∂f/∂x_k is a bilinear blend (weights ≥ 0, summing to 1) of the cell's
    four edge differences along k divided by the spacing, so it never exceeds the largest
    |edge difference| / h_k of the grid. Along a unit direction u, |∇f·u| ≤ Σ_k |u_k|·G_k:
    the directional bound of segment tracing (Galin et al. 2020, Sec. 4).
    """
    return np.array([float(np.abs(np.diff(values, axis=axis)).max()) / float(spacing)
                     for axis, spacing in enumerate(spacing_um)])


def _local_slope_tables(values: np.ndarray, cell_um: tuple[float, float, float],
                        reach: int) -> tuple[np.ndarray, ...]:
    """Per axis, the largest |∂n/∂x_k| bound of the cells within ``reach`` cells of each
    cell (periodic), flattened in (x, y, z) order, float32."""
    from scipy.ndimage import maximum_filter

    size = values.shape[0] - 1
    tables = []
    for axis, cell in enumerate(cell_um):
        edges = np.abs(np.diff(values, axis=axis)) / cell
        # a cell's four edges along `axis`: neighbours along the two other axes
        for other in (a for a in range(3) if a != axis):
            edges = np.maximum(np.take(edges, range(edges.shape[other] - 1), axis=other),
                               np.take(edges, range(1, edges.shape[other]), axis=other))
        cells = edges[:size, :size, :size]
        window = maximum_filter(cells, size=2 * reach + 1, mode="wrap")
        # kept per block of 2 × 2 × 2 cells (the largest of its cells' bounds): 1/8 of the
        # memory, so that the lookups stay in the CPU's cache beside the noise grid
        half = size // 2
        blocks = (window.reshape(half, 2, half, 2, half, 2).max(axis=(1, 3, 5)) if half
                  else window)
        tables.append(np.ascontiguousarray(blocks, dtype=np.float32).ravel())
    return tuple(tables)


class PeriodicNoise:
    """A smooth random field n(p) of unit RMS, Gaussian-correlated, periodic on a grid.

    Parameters
    ----------
    seed : int
        Random seed (the same seed gives the same field).
    correlation_um : float or 3 floats
        Correlation length ℓ per axis (µm): the field's correlation is exp(−Σ (Δ_i/ℓ_i)²).
    size : int
        Grid cells per axis (a power of two); the period is ``size · cell``.
    cells_per_correlation : float
        Grid resolution relative to ℓ (3 resolves the spectrum to < 1 % amplitude error).

    Attributes
    ----------
    max_abs : float
        Exact maximum of |n| (the trilinear interpolant never exceeds its grid values).
    gradient_bound : float
        Upper bound of |∇n| (1/µm).
    axis_gradient_bounds : ndarray, shape (3,)
        Upper bounds G_k of |∂n/∂x_k| (1/µm), so that |∇n·u| ≤ Σ_k |u_k|·G_k along a unit
        direction u (:func:`trilinear_axis_gradient_bounds`).
    period_um : ndarray, shape (3,)
    """

    def __init__(self, seed: int, correlation_um, *, size: int = 64,
                 cells_per_correlation: float = 3.0) -> None:
        if size & (size - 1):
            raise ValueError(f"size must be a power of two, got {size}")
        correlation = np.broadcast_to(np.asarray(correlation_um, dtype=np.float64), (3,))
        cell = correlation / cells_per_correlation
        self.size = size
        self.cell_um = cell
        self.period_um = cell * size
        self._values, self.max_abs, self.gradient_bound = _cached_noise(
            int(seed), size, tuple(float(c) for c in cell),
            tuple(float(c) for c in correlation))
        self._flat = self._values.ravel()
        self.axis_gradient_bounds = trilinear_axis_gradient_bounds(self._values, cell)
        self._local = None  # per-cell slope bounds, built on first use
        self._pairs = None  # (node, +z neighbour) pairs for the gathers, built on first use
        self._local_merged = None  # the three local tables as rows of 4, built on first use
        self._cells_cache = None  # the last sample's points and cells

    _pairs = None
    _local_merged = None
    _cells_cache = None

    #: :meth:`local_axis_gradient_bounds` covers segments reaching this many cells.
    LOCAL_REACH_CELLS = 2

    def local_axis_gradient_bounds(self, x, y, z, extent):
        """Bounds (3 arrays, 1/µm) of |∂n/∂x_k| over segments from the points (columns x, y,
        z, µm) that reach no further than ``extent`` (3 arrays, µm) along each axis.

        Each cell's bound is its largest |edge difference| / h_k along k (as
        :func:`trilinear_axis_gradient_bounds`, cell by cell), taken as a maximum over the
        (2R + 1)³ cells around it (R = :attr:`LOCAL_REACH_CELLS`): a segment whose extent
        along each axis is at most R cells never leaves them. The tables keep the largest
        such bound of each block of 2 × 2 × 2 cells. Longer segments get the global
        :attr:`axis_gradient_bounds`.
        """
        if self._local is None:
            self._local = _local_slope_tables(self._values, tuple(float(c) for c in self.cell_um),
                                              self.LOCAL_REACH_CELLS)
            # whether 0 ≤ every entry ≤ the float32 global bound (for the max form below)
            self._local_within = [bool(np.all(table >= 0) and np.all(
                table <= np.float32(overall))) for table, overall in zip(
                    self._local, self.axis_gradient_bounds, strict=True)]
        dtype = x.dtype if x.dtype in (np.float32, np.float64) else np.float64
        mask, half = self.size - 1, max(self.size // 2, 1)
        # the cells of the points this field was just sampled at (the same arrays), if any
        cached = self._cells_cache
        cells = (cached[3] if cached is not None and cached[0] is x and cached[1] is y
                 and cached[2] is z else None)
        self._cells_cache = None  # one use
        index = None
        for axis, (column, cell) in enumerate(zip((x, y, z), self.cell_um, strict=True)):
            if cells is None:
                cell_index = np.floor(column * dtype.type(1.0 / cell)).astype(np.int32)
                cell_index &= mask
                cell_index >>= 1  # the block of 2 × 2 × 2 cells
            else:
                cell_index = cells[axis] >> 1
            index = cell_index if index is None else index * half + cell_index
        if index.ndim == 1 and index.size >= _SMALL:  # the three tables side by side: one
            # 16-byte gather per point
            merged = self._local_merged
            if merged is None:
                table = np.zeros((self._local[0].size, 4), dtype=np.float32)
                for axis in range(3):
                    table[:, axis] = self._local[axis]
                merged = self._local_merged = table.view(np.complex128).ravel()
            gathered = np.take(merged, index).view(np.float32)
            locals_ = [gathered[axis::4] for axis in range(3)]
        else:
            locals_ = [np.take(table, index) for table in self._local]
        result = []
        for axis, (local, cell, reach, overall) in enumerate(zip(
                locals_, self.cell_um, extent, self.axis_gradient_bounds, strict=True)):
            short = reach <= dtype.type((self.LOCAL_REACH_CELLS - 0.01) * cell)  # rounding
            if (dtype == np.float32 and local.ndim == 1 and local.size >= _SMALL
                    and self._local_within[axis]):
                # np.where(short, local, G) as max(local, G·¬short): 0 ≤ local ≤ G
                long = np.logical_not(short, out=short).astype(np.float32)
                long *= np.float32(overall)
                result.append(np.maximum(local, long, out=long))
            else:
                result.append(np.where(short, local, dtype.type(overall)))
        return result

    def __call__(self, x, y, z) -> np.ndarray:
        """Trilinear sample at the points (columns x, y, z in µm); dtype follows ``x``."""
        dtype = x.dtype if x.dtype in (np.float32, np.float64) else np.float64
        mask = self.size - 1
        stride = self.size + 1
        weights, cells = [], []
        large = x.ndim == 1 and x.size >= _SMALL  # small calls: the plain form's fewer calls
        index = None
        for column, cell, step in zip((x, y, z), self.cell_um, (stride * stride, stride, 1),
                                      strict=True):
            scaled = column * dtype.type(1.0 / cell)
            floor = np.floor(scaled)
            weights.append((scaled - floor).astype(dtype, copy=False))
            cell_index = floor.astype(np.int32)  # the grid has < 2^31 nodes
            cell_index &= mask
            if large:
                cells.append(cell_index.copy())
            cell_index *= step
            index = cell_index if index is None else index + cell_index
        if large:  # for local_axis_gradient_bounds at the same points (held: ids stay theirs)
            self._cells_cache = (x, y, z, cells)
        wx, wy, wz = weights
        flat, take = self._flat, np.take  # np.take gathers ~3× faster than flat[index]
        s1, s2 = stride, stride * stride
        if flat.dtype == np.float32 and large:
            # each gather fetches a node and its +z neighbour as one 8-byte pair: half the
            # gathers, the same numbers
            pairs = self._pairs
            if pairs is None:
                table = np.empty((flat.size, 2), dtype=np.float32)
                table[:, 0] = flat
                table[:-1, 1] = flat[1:]
                table[-1, 1] = 0.0  # never read: the last node has no +z neighbour
                pairs = self._pairs = table.view(np.complex64).ravel()
            corners = []
            for offset in (0, s1, s2, s2 + s1):
                both = take(pairs, index + offset if offset else index).view(np.float32)
                low = both[0::2].copy()
                low += (both[1::2] - low) * wz
                corners.append(low)
            c00, c01, c10, c11 = corners
            c00 += (c01 - c00) * wy
            c10 += (c11 - c10) * wy
            c00 += (c10 - c00) * wx
            return c00.astype(dtype, copy=False)
        c00 = take(flat, index)
        c00 += (take(flat, index + 1) - c00) * wz
        c01 = take(flat, index + s1)
        c01 += (take(flat, index + s1 + 1) - c01) * wz
        c10 = take(flat, index + s2)
        c10 += (take(flat, index + s2 + 1) - c10) * wz
        c11 = take(flat, index + s2 + s1)
        c11 += (take(flat, index + s2 + s1 + 1) - c11) * wz
        c00 += (c01 - c00) * wy
        c10 += (c11 - c10) * wy
        c00 += (c10 - c00) * wx
        return c00.astype(dtype, copy=False)


class HeightField:
    """A periodic random height map h(x, y) (µm), sampled bilinearly.

    Parameters
    ----------
    seed : int
    extent_um : float
        Period along x and y (rounded up to whole grid cells; make it at least the
        specimen's extent).
    spacing_um : float
        Grid spacing.
    rms_um : float
        RMS height.
    correlation_um : float
        Lateral correlation length ℓ: the spectrum is flat below 1/ℓ.
    hurst : float or None
        Self-affine roughness exponent H (fracture surfaces: ≈ 0.8, Bouchaud 1997); ``None``
        for a Gaussian spectrum.
    cutoff_um : float, optional
        Shortest wavelength kept (self-affine spectrum only).

    Attributes
    ----------
    values : ndarray, shape (n + 1, n + 1)
        Heights on the grid (periodic padding included).
    slope_bound : float
        Upper bound of |∇h| of the bilinear interpolant.
    min_um, max_um : float
        Height range.
    """

    def __init__(self, seed: int, extent_um: float, spacing_um: float, rms_um: float,
                 correlation_um: float, *, hurst: float | None = None,
                 cutoff_um: float | None = None) -> None:
        count = int(np.ceil(extent_um / spacing_um))
        self.spacing_um = float(spacing_um)
        self.count = count
        field = _spectral_field(seed, (count, count), (self.spacing_um,) * 2,
                                (correlation_um,) * 2, hurst, cutoff_um) * rms_um
        self.values = np.pad(field, ((0, 1), (0, 1)), mode="wrap").astype(np.float32)
        self._update()

    def _update(self) -> None:
        values = self.values
        dx = np.abs(np.diff(values, axis=0)) / self.spacing_um
        dy = np.abs(np.diff(values, axis=1)) / self.spacing_um
        mx = np.maximum(dx[:, :-1], dx[:, 1:])
        my = np.maximum(dy[:-1, :], dy[1:, :])
        self.slope_bound = float(np.sqrt(mx * mx + my * my).max())
        self.min_um = float(values.min())
        self.max_um = float(values.max())
        self._flat = values.ravel()

    def add(self, heights: np.ndarray) -> None:
        """Add a height map on the same (unpadded, ``count × count``) grid, e.g. dimples."""
        self.values[:-1, :-1] += heights.astype(np.float32)
        self.values[-1, :] = self.values[0, :]
        self.values[:, -1] = self.values[:, 0]
        self._update()

    def grid_coordinates(self) -> np.ndarray:
        """Coordinates (µm) of the unpadded grid's nodes along x (and y), shape (count,)."""
        return np.arange(self.count) * self.spacing_um

    def __call__(self, x, y) -> np.ndarray:
        """Bilinear sample at columns ``x, y`` (µm), periodic; dtype follows ``x``."""
        dtype = x.dtype if x.dtype in (np.float32, np.float64) else np.float64
        inverse = dtype.type(1.0 / self.spacing_um)
        stride = self.count + 1
        sx, sy = x * inverse, y * inverse
        fx, fy = np.floor(sx), np.floor(sy)
        wx, wy = (sx - fx).astype(dtype), (sy - fy).astype(dtype)
        ix = _periodic_index(fx, self.count)
        iy = _periodic_index(fy, self.count)
        index = ix * stride + iy
        flat, take = self._flat, np.take
        c0 = take(flat, index)
        c0 += (take(flat, index + 1) - c0) * wy
        c1 = take(flat, index + stride)
        c1 += (take(flat, index + stride + 1) - c1) * wy
        c0 += (c1 - c0) * wx
        return c0.astype(dtype, copy=False)


def _periodic_index(floor: np.ndarray, count: int) -> np.ndarray:
    """``np.mod(floor.astype(np.int64), count)`` for whole-number floats ``floor``: by
    v − c·⌊v / c⌋ in float64, exact for |v| < 2³¹ and c < 2²⁰ (v / c is then never within
    float64 rounding of the next integer), ~10× faster than NumPy's int64 modulo."""
    if floor.size < _SMALL or count >= 1 << 20:  # small: fewer NumPy calls win
        return np.mod(floor.astype(np.int64), count)
    low, high = floor.min(), floor.max()
    if -count <= low and high < 2 * count:
        # within one period either side (the usual case): int32 and two conditional
        # shifts by the period, from the sign bits
        index = floor.astype(np.int32)
        index += (index >> 31) & np.int32(count)
        index -= ((np.int32(count - 1) - index) >> 31) & np.int32(count)
        return index.astype(np.int64)
    values = floor.astype(np.float64)
    if not (np.abs(low) < 2.0 ** 31 and np.abs(high) < 2.0 ** 31):
        return np.mod(floor.astype(np.int64), count)
    quotient = values / count
    np.floor(quotient, out=quotient)
    quotient *= count
    values -= quotient
    return values.astype(np.int64)


#: Below this many points the forms with fewer NumPy calls are used (the per-call cost
#: decides there): as :data:`semrecon.sem.specimens.sdf._SMALL`.
_SMALL = 2048


_PRIMES = (np.uint64(0x9E3779B185EBCA87), np.uint64(0xC2B2AE3D27D4EB4F),
           np.uint64(0x165667B19E3779F9))


def hash64(ix, iy, iz, seed: int, salt: int) -> np.ndarray:
    """A 64-bit hash of integer cell coordinates (SplitMix64 finaliser), as uint64."""
    h = (ix.astype(np.uint64) * _PRIMES[0]) ^ (iy.astype(np.uint64) * _PRIMES[1])
    h ^= iz.astype(np.uint64) * _PRIMES[2]
    h ^= np.uint64((seed * 0x632BE59BD9B4E019 + salt * 0x85EBCA77C2B2AE63) % 2 ** 64)
    h ^= h >> np.uint64(30)
    h *= np.uint64(0xBF58476D1CE4E5B9)
    h ^= h >> np.uint64(27)
    h *= np.uint64(0x94D049BB133111EB)
    h ^= h >> np.uint64(31)
    return h


def hash_uniform(ix, iy, iz, seed: int, salt: int) -> np.ndarray:
    """Uniform [0, 1) numbers from integer cell coordinates.

    The same (cell, seed, salt) always gives the same number; nearby cells are uncorrelated.
    """
    return (hash64(ix, iy, iz, seed, salt) >> np.uint64(11)).astype(np.float64) * (1.0 / 2 ** 53)


def _fields(h: np.ndarray, count: int) -> list[np.ndarray]:
    """``count`` (≤ 6) uniform [0, 1) numbers with 10 bits each, cut from one 64-bit hash."""
    return [((h >> np.uint64(10 * i)) & np.uint64(1023)).astype(np.float64) * (1.0 / 1024)
            + 1.0 / 2048 for i in range(count)]


def grain_pattern(x, y, z, grain_um: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Voronoi grains of mean size ``grain_um``: a random value per grain and the boundary gap.

    Returns
    -------
    value : ndarray (N,)
        Uniform in [−1, 1], constant within a grain.
    gap : ndarray (N,)
        F2 − F1 (µm): the distance difference to the two nearest grain centres, ≈ 0 on a
        grain boundary (where real polycrystals have grooves).

    Notes
    -----
    One jittered centre per cubic cell; the 8 cells nearest to the point are searched (the
    classic 2×2×2 approximation of Worley noise, exact except for rare far-jittered centres).
    """
    px, py, pz = (np.asarray(c, dtype=np.float64) / grain_um for c in (x, y, z))
    base = [np.floor(c - 0.5).astype(np.int64) for c in (px, py, pz)]
    best = np.full(px.shape, np.inf)
    second = np.full(px.shape, np.inf)
    value = np.zeros(px.shape)
    for ox in (0, 1):
        for oy in (0, 1):
            for oz in (0, 1):
                cx, cy, cz = base[0] + ox, base[1] + oy, base[2] + oz
                fx, fy, fz, grain = _fields(hash64(cx, cy, cz, seed, 1), 4)
                d = np.sqrt((px - cx - 0.15 - 0.7 * fx) ** 2 + (py - cy - 0.15 - 0.7 * fy) ** 2
                            + (pz - cz - 0.15 - 0.7 * fz) ** 2)
                closer = d < best
                second = np.where(closer, best, np.minimum(second, d))
                value = np.where(closer, grain * 2 - 1, value)
                best = np.minimum(best, d)
    return value, (second - best) * grain_um


def speck_pattern(x, y, z, spacing_um: float, probability: float, radius_um: tuple[float, float],
                  seed: int) -> np.ndarray:
    """Contamination specks: small spots where the SE yield is higher or lower.

    Space is cut into cubes of ``spacing_um``; each holds a speck with ``probability``, a ball
    of random radius in ``radius_um`` at a random position that keeps it inside its cube, so
    each point needs only its own cube. Where a surface passes through a ball it shows a spot.

    Returns
    -------
    ndarray (N,)
        Signed speck strength in [−1, 1]: +1 at the centre of a bright speck (carbonaceous
        dust, charged debris), −1 of a dark one (one in four), 0 away from specks; the
        profile falls off as 1 − (d/r)².
    """
    px, py, pz = (np.asarray(c, dtype=np.float64) for c in (x, y, z))
    cx, cy, cz = (np.floor(c * (1.0 / spacing_um)).astype(np.int64) for c in (px, py, pz))
    h = hash64(cx, cy, cz, seed, 11)
    (chance,) = _fields(h, 1)
    result = np.zeros(px.shape)
    hit = np.flatnonzero(chance < probability)
    if hit.size == 0:
        return result
    _, size, ux, uy, uz, tone = _fields(h[hit], 6)
    r_min, r_max = radius_um
    radius = r_min + (r_max - r_min) * size
    free = spacing_um - 2 * radius
    d2 = ((px[hit] - cx[hit] * spacing_um - radius - free * ux) ** 2
          + (py[hit] - cy[hit] * spacing_um - radius - free * uy) ** 2
          + (pz[hit] - cz[hit] * spacing_um - radius - free * uz) ** 2)
    profile = np.clip(1.0 - d2 / (radius * radius), 0.0, 1.0)
    result[hit] = np.where(tone < 0.25, -profile, profile)
    return result
