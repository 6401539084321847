"""Specimens made of parts (materials), each with a surface finish: the textured SDF.

A subclass describes its solid as a few *parts* — the cube and its substrate, the
cantilever — each an untextured 1-Lipschitz SDF with a :class:`SurfaceFinish`. This base
class adds the texture:

* **roughness**: part i's surface is displaced by ``a_i · n(p)``, ``n`` a unit-RMS periodic
  random field (:class:`PeriodicNoise`), ``a_i`` its RMS roughness × ``texture``. Far from the
  surface the displacement fades into a constant shift ``∓ a_i·max|n|`` (towards the surface,
  so the result stays a conservative bound) and the field is not sampled at all; that keeps
  the SDF cheap on most of the renderer's points. With d the part's SDF, the fade
  t = clip((|d| − B₀)/W, 0, 1) and m = a·max|n|:

      T(p) = d + (1 − t)·a·n(p) − t·m·sign(d)
      |∇T| ≤ 1 + a·max|∇n| + 2m/W   (= :attr:`lipschitz`)

* **material yield**: the part whose SDF is smallest decides the base δ₀; slow patches,
  grains and contamination specks modulate it (:meth:`material_yield`).
"""

from __future__ import annotations

from abc import abstractmethod

import numpy as np

from semrecon.core.errors import ConfigError
from semrecon.sem.specimens.base import Specimen, SpecimenInfo
from semrecon.sem.specimens.materials import SurfaceFinish
from semrecon.sem.specimens.sdf import (
    as_points,
    at_least,
    at_most,
    constant,
    copysign_scalar,
    union,
)
from semrecon.sem.specimens.texture import PeriodicNoise, grain_pattern, speck_pattern

__all__ = ["CompositeSpecimen", "check_pair", "check_positive"]

#: Contamination specks: cubes of this edge (µm) hold a speck with this probability.
SPECK_SPACING_UM = 3.0
SPECK_PROBABILITY = 0.3
SPECK_RADIUS_UM = (0.15, 0.6)
#: Correlation length (µm) of the slow yield patches.
PATCH_CORRELATION_UM = 5.0


#: Points per block: NumPy's temporaries for ~32 k points stay in the CPU caches, which
#: makes a 300 k-point call about twice as fast as one pass over all of them.
BLOCK_POINTS = 32_768


def _in_blocks(function, points: np.ndarray) -> np.ndarray:
    """Apply ``function`` (points (n, 3) → values (n,)) block by block.

    Rows with a NaN or infinite coordinate give NaN (they never reach the lookups, whose
    integer casts would warn and index out of range).
    """
    # One finiteness test of x + y + z (NaN or ±inf if any coordinate is): a reduction over
    # the (N, 3) array's rows would cost more than a whole analytic SDF.
    finite = np.isfinite(points[:, 0] + points[:, 1] + points[:, 2])
    bad = None
    if not finite.all():
        bad = ~finite
        points = np.where(finite[:, None], points, 0).astype(points.dtype)
    if len(points) <= BLOCK_POINTS:
        result = function(points)
    else:
        first = function(points[:BLOCK_POINTS])
        result = np.empty(len(points), dtype=first.dtype)
        result[:BLOCK_POINTS] = first
        for start in range(BLOCK_POINTS, len(points), BLOCK_POINTS):
            result[start:start + BLOCK_POINTS] = function(points[start:start + BLOCK_POINTS])
    if bad is not None:
        result[bad] = np.nan
    return result


def check_positive(**values: float) -> None:
    """Raise :class:`ConfigError` naming the first value that is not a finite number > 0."""
    for name, value in values.items():
        if not isinstance(value, int | float) or not np.isfinite(value) or value <= 0:
            raise ConfigError(f"specimen parameter {name} must be a positive number (µm), "
                              f"got {value!r}.")


def check_pair(value, name: str, *, allow_zero: bool = False, ordered: bool = True):
    """Validate a (low, high) pair of non-negative numbers; return it as floats."""
    try:
        low, high = (float(v) for v in value)
    except (TypeError, ValueError):
        raise ConfigError(f"specimen parameter {name} must be two numbers, "
                          f"got {value!r}.") from None
    if (low < 0 or high <= 0 or (not allow_zero and low == 0) or (ordered and low > high)
            or not np.isfinite(low + high)):
        raise ConfigError(f"specimen parameter {name} must be two positive numbers"
                          f"{' (min, max)' if ordered else ''}, got {value!r}.")
    return low, high


def check_texture(texture: float, seed: int) -> None:
    """Validate the two overrides every specimen has."""
    if not isinstance(texture, int | float) or not np.isfinite(texture) or texture < 0:
        raise ConfigError(f"specimen parameter texture must be a number ≥ 0 (1 = realistic), "
                          f"got {texture!r}.")
    if not isinstance(seed, int | np.integer) or isinstance(seed, bool) or seed < 0:
        raise ConfigError(f"specimen parameter seed must be a non-negative integer, got {seed!r}.")


class CompositeSpecimen(Specimen):
    """A specimen of one or more parts, each an untextured SDF with a surface finish.

    Subclasses call :meth:`_setup` at the end of ``__init__`` and implement
    :meth:`part_sdfs` and :meth:`shape_bounds`.

    Attributes
    ----------
    finishes : tuple of SurfaceFinish
        One per part, in the order :meth:`part_sdfs` returns them.
    parameters : dict
        The constructor's arguments (what ``dataset.json`` records as the specimen).
    texture : float
        Strength of all texture (1 = the realistic default, 0 = smooth and uniform).
    seed : int
    """

    finishes: tuple[SurfaceFinish, ...]
    parameters: dict
    texture: float
    seed: int

    #: Whether the sub-pixel rays of pixel-area integration march by segment tracing too
    #: (where :attr:`segment_tracing`). False where plain sphere tracing takes them in fewer
    #: NumPy calls: its crawling rays take batched look-ahead samples, and on small batches
    #: the calls' fixed cost, not the SDF evaluations, decides (the multihole cube).
    segment_tracing_subpixel: bool = True

    #: Lipschitz bound of each part's untextured SDF (1 for analytic shapes; a sampled grid
    #: may set more before calling :meth:`_setup`).
    part_lipschitz: tuple[float, ...] | None = None

    @abstractmethod
    def part_sdfs(self, x: np.ndarray, y: np.ndarray, z: np.ndarray) -> list[np.ndarray]:
        """Untextured SDF of each part (µm) at points given as columns; 1-Lipschitz each."""

    @abstractmethod
    def shape_bounds(self) -> np.ndarray:
        """Box (2, 3) in µm holding the untextured solid."""

    def part_bounds(self) -> np.ndarray:
        """Boxes (B, 2, 3) in µm that together hold the untextured solid (tighter than
        :meth:`shape_bounds` where parts differ in size: they end shadow rays sooner).
        By default the one box of :meth:`shape_bounds`."""
        return np.asarray(self.shape_bounds(), dtype=np.float64)[None]

    def _setup(self, info: SpecimenInfo, finishes: tuple[SurfaceFinish, ...], *, seed: int,
               texture: float, correlation_um=0.6, parameters: dict) -> None:
        check_texture(texture, seed)
        self.info = info
        self.finishes = tuple(finishes)
        self.parameters = dict(parameters)
        self.texture = float(texture)
        self.seed = int(seed)
        self._amplitudes = [texture * f.roughness_um for f in finishes]
        self._textured = any(a > 0 for a in self._amplitudes)
        margin = 0.0
        part_lipschitz = getattr(self, "part_lipschitz", None) or (1.0,) * len(finishes)
        lipschitz = max(part_lipschitz)
        if self._textured:
            self._noise = PeriodicNoise(seed, correlation_um)
            self._margins = [a * self._noise.max_abs for a in self._amplitudes]
            margin = max(self._margins)
            self._band_start = 2.0 * margin
            self._band_width = max(20.0 * margin, 1.0)
            self._band_end = self._band_start + self._band_width
            lipschitz = max(
                scale * (1.0 + 2.0 * m / self._band_width) + a * self._noise.gradient_bound
                for scale, a, m in zip(part_lipschitz, self._amplitudes, self._margins,
                                       strict=True))
        self.lipschitz = float(lipschitz)
        self.texture_margin_um = float(margin)
        bounds = np.array(self.shape_bounds(), dtype=np.float64)
        bounds[0] -= margin + 1e-3
        bounds[1] += margin + 1e-3
        bounds.setflags(write=False)
        self.bounds_um = bounds
        self._patches = PeriodicNoise(seed + 7919, PATCH_CORRELATION_UM, size=32)

    # -- geometry ---------------------------------------------------------------------------

    def shape_sdf(self, points_um: np.ndarray) -> np.ndarray:
        """SDF of the untextured solid (the CAD shape), shape (N,)."""
        points = as_points(points_um)
        return union(*self.part_sdfs(points[:, 0], points[:, 1], points[:, 2]))

    def coarse_sdf(self, points_um: np.ndarray) -> np.ndarray:
        """The untextured SDF shrunk towards 0 by the texture's reach m: sign(d)·max(|d| − m, 0).

        The textured surface lies within m of the untextured one, so this is a conservative
        bound of the textured distance (as Lipschitz as the untextured parts: 1 for analytic
        shapes) that skips the roughness lookup; it is 0 in the shell |d| ≤ m.
        """
        return _in_blocks(self._coarse_block, as_points(points_um))

    def _coarse_block(self, points: np.ndarray) -> np.ndarray:
        d = union(*self.part_sdfs(points[:, 0], points[:, 1], points[:, 2]))
        margin = d.dtype.type(self.texture_margin_um)
        if margin:
            d = np.copysign(np.maximum(np.abs(d) - margin, 0), d)
        return d.astype(points.dtype, copy=False)

    def sdf(self, points_um: np.ndarray) -> np.ndarray:
        """Textured signed distance (µm), shape (N,); dtype follows the input's."""
        return _in_blocks(self._sdf_block, as_points(points_um))

    def _sdf_block(self, points: np.ndarray) -> np.ndarray:
        x, y, z = points[:, 0], points[:, 1], points[:, 2]
        return self._textured_parts(x, y, z, self.part_sdfs(x, y, z))[0]

    def _textured_parts(self, x, y, z, parts: list[np.ndarray]):
        """The textured SDF (min over the parts) and each part's textured distance T_i."""
        if not self._textured:
            return union(*parts).astype(x.dtype, copy=False), parts
        distances = [np.abs(d) for d in parts]
        near = distances[0] < self._band_end
        for distance in distances[1:]:
            near |= distance < self._band_end
        index = np.flatnonzero(near)
        if index.size == near.size:  # all near: no gathers
            noise = self._noise(x, y, z).astype(x.dtype, copy=False)
        else:
            noise = np.zeros_like(x)
            if index.size:  # np.take gathers faster than x[index]
                noise[index] = self._noise(np.take(x, index), np.take(y, index),
                                           np.take(z, index))
        result = None
        dtype = x.dtype.type
        textured_parts = []
        for d, distance, amplitude, margin in zip(parts, distances, self._amplitudes,
                                                  self._margins, strict=True):
            if amplitude > 0:
                # clip((|d| − B₀)/W, 0, 1), the clamps against constant arrays (sdf.at_least)
                fade = distance - dtype(self._band_start)
                fade *= dtype(1 / self._band_width)
                at_least(fade, 0.0, out=fade)
                at_most(fade, 1.0, out=fade)
                textured = d + (1 - fade) * (noise * dtype(amplitude))
                textured -= fade * copysign_scalar(float(dtype(margin)), d)
            else:
                textured = d
            textured_parts.append(textured)
            result = textured if result is None else np.minimum(result, textured)
        return result.astype(x.dtype, copy=False), textured_parts

    # -- segment tracing ------------------------------------------------------------------

    def part_segment_lipschitz(self, x, y, z, ux, uy, uz, length) -> list[np.ndarray] | None:
        """Bounds of |∇d_i·u| of each untextured part along segments, or None.

        For segments from the points (columns x, y, z, µm) along unit directions (ux, uy,
        uz) over ``length`` (µm): per part an array (N,) no smaller than |∇d_i · u| at any
        point of the segment outside the textured solid (where every part's textured
        distance is ≥ 0: the points a tracer passes before the first crossing; they lie
        no deeper than the texture's reach inside any untextured part). A part may give
        its Lipschitz bound where it knows no better.
        ``None`` (the default): no directional bounds, :meth:`segment_sdf` is not offered.
        """
        return None

    @property
    def segment_tracing(self) -> bool:
        """Whether :meth:`segment_sdf` has directional bounds (a subclass implements
        :meth:`part_segment_lipschitz`)."""
        return type(self).part_segment_lipschitz is not CompositeSpecimen.part_segment_lipschitz

    def segment_sdf(self, points_um: np.ndarray, directions: np.ndarray,
                    length_um: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Textured SDF and a certified free distance along each ray (segment tracing).

        Segment tracing (Galin et al. 2020, "Segment Tracing Using Local Lipschitz Bounds",
        eq. 5): if |dT/ds| ≤ λ on the segment [p, p + Δ·u], no surface lies within
        min(T(p)/λ, Δ) of p along u. Here, for each part i with untextured distance d_i,
        directional bound λ_d,i = :meth:`part_segment_lipschitz` and texture amplitude a_i,
        reach m_i and fade width W (module docstring),

            |dT_i/ds| ≤ λ_d,i · (1 + 2 m_i / W) + a_i · Σ_k |u_k| G_k = λ_i

        with G_k the noise's per-axis gradient bounds over the cells the segment may cross
        (:meth:`PeriodicNoise.local_axis_gradient_bounds`), and the free distance is
        min(Δ, min_i max(T_i, 0) / λ_i) — or, where it is larger, (d_i − m_i) / λ_d,i, as
        T_i ≥ d_i − m_i. Were there a crossing s_r below it, the segment up to s_r would
        lie outside the solid, where the λ_i hold, so the part crossing there would have
        T_i(s_r) ≥ T_i(0) − λ_i·s_r > 0: a contradiction. Beside a wall seen edge-on λ_d
        is the sine of the angle between ray and wall, far below the isotropic bound
        :attr:`lipschitz`.

        Parameters
        ----------
        points_um : ndarray, shape (N, 3)
        directions : ndarray, shape (N, 3)
            Unit directions (float32 or float64, as the points).
        length_um : ndarray, shape (N,)
            Δ: segment length (µm) over which the bounds are taken.

        Returns
        -------
        values : ndarray, shape (N,)
            :meth:`sdf` at the points (the same numbers).
        free : ndarray, shape (N,)
            Distance along each direction (µm, ≤ Δ) with no surface.
        """
        if not self.segment_tracing:
            raise NotImplementedError(f"{type(self).__name__} has no directional bounds "
                                      "(part_segment_lipschitz).")
        points = as_points(points_um)
        directions = np.asarray(directions, dtype=points.dtype)
        length = np.asarray(length_um, dtype=points.dtype)
        finite = np.isfinite(points[:, 0] + points[:, 1] + points[:, 2])
        if finite.all():
            if len(points) <= BLOCK_POINTS:  # one block: no copies
                return self._segment_block(points, directions, length)
            finite = None
        else:  # as :func:`_in_blocks`: NaN value, nothing free
            points = np.where(finite[:, None], points, 0).astype(points.dtype)
        values = np.empty(len(points), dtype=points.dtype)
        free = np.empty(len(points), dtype=points.dtype)
        for start in range(0, len(points), BLOCK_POINTS):
            block = slice(start, start + BLOCK_POINTS)
            values[block], free[block] = self._segment_block(points[block], directions[block],
                                                             length[block])
        if finite is not None:
            values[~finite] = np.nan
            free[~finite] = 0
        return values, free

    def _segment_block(self, points, directions, length):
        x, y, z = points[:, 0], points[:, 1], points[:, 2]
        ux, uy, uz = directions[:, 0], directions[:, 1], directions[:, 2]
        untextured = self.part_sdfs(x, y, z)
        values, parts = self._textured_parts(x, y, z, untextured)
        bounds = self.part_segment_lipschitz(x, y, z, ux, uy, uz, length)
        dtype = x.dtype.type
        texture = None
        if self._textured:
            along = [np.abs(ux), np.abs(uy), np.abs(uz)]
            gx, gy, gz = self._noise.local_axis_gradient_bounds(
                x, y, z, [length * component for component in along])
            texture = along[0] * gx + along[1] * gy + along[2] * gz
        free = length.copy()
        with np.errstate(divide="ignore", invalid="ignore"):
            for index, (part, d, bound) in enumerate(zip(parts, untextured, bounds,
                                                         strict=True)):
                positive = at_least(part, 0.0)
                if texture is not None and self._amplitudes[index] > 0:
                    margin = self._margins[index]
                    stretch = dtype(1.0 + 2.0 * margin / self._band_width)
                    slope = bound * stretch + texture * dtype(self._amplitudes[index])
                    # T_i ≥ d_i − m_i: beyond the texture's reach the shape alone decides
                    reach = positive / slope
                    beyond = d - dtype(margin)
                    at_least(beyond, 0.0, out=beyond)
                    beyond /= bound
                    np.maximum(reach, beyond, out=reach)
                else:
                    reach = positive / bound
                # NaN (0/0, inf/inf) certifies nothing: fmax(NaN, 0) = 0, as np.where did
                np.fmax(reach, constant(0.0, reach), out=reach)
                np.minimum(free, reach, out=free)
        return values, free

    # -- material ---------------------------------------------------------------------------

    def part_index(self, points_um: np.ndarray) -> np.ndarray:
        """Which part (index into :attr:`finishes`) each point belongs to, shape (N,)."""
        points = as_points(points_um)
        parts = self.part_sdfs(points[:, 0], points[:, 1], points[:, 2])
        if len(parts) == 1:
            return np.zeros(len(points), dtype=np.intp)
        return np.argmin(np.stack(parts), axis=0)

    def material_yield(self, points_um: np.ndarray) -> np.ndarray:
        """Relative SE yield δ₀ (N,) at surface points: material × patches × grains × specks."""
        return _in_blocks(self._yield_block, as_points(points_um))

    def _yield_block(self, points: np.ndarray) -> np.ndarray:
        x, y, z = points[:, 0], points[:, 1], points[:, 2]
        part = self.part_index(points)
        finishes = self.finishes
        base = np.array([f.yield_rel for f in finishes])[part]
        if self.texture == 0:
            return base.astype(np.float32)
        strength = self.texture
        patch = np.array([f.patch_contrast for f in finishes])[part] * strength
        factor = 1.0 + patch * self._patches(x, y, z).astype(np.float64)
        for i, finish in enumerate(finishes):
            if finish.grain_um > 0 and finish.grain_contrast > 0:
                members = np.flatnonzero(part == i)
                if members.size:
                    value, gap = grain_pattern(x[members], y[members], z[members],
                                               finish.grain_um, self.seed + 31 * i)
                    groove = np.clip(1.0 - gap / 0.4, 0.0, 1.0)  # ~0.2 µm wide boundary groove
                    factor[members] *= (1.0 + strength * finish.grain_contrast * value
                                        - 0.5 * strength * finish.grain_contrast * groove)
        specks = speck_pattern(x, y, z, SPECK_SPACING_UM, SPECK_PROBABILITY, SPECK_RADIUS_UM,
                               self.seed + 104729)
        speck = np.array([f.speck_contrast for f in finishes])[part] * strength
        factor *= 1.0 + speck * specks
        return np.clip(base * factor, 0.05, None).astype(np.float32)

    def __repr__(self) -> str:
        shown = ", ".join(f"{k}={v!r}" for k, v in self.parameters.items())
        return f"{type(self).__name__}({shown})"
