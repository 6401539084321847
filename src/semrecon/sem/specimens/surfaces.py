"""Ding et al.'s database specimens: pillar arrays and surface particles on a wafer.

Ding et al. (2019, Table 1 and Fig. 5–8) reconstructed "regular pillar", "irregular pillar"
and "surface particle" samples (and a copper fracture surface, :mod:`.fracture`) at
200–2000× without giving their dimensions; these models choose plausible MEMS-scale ones and
document them. All stand on a flat wafer piece whose top is the plane z = 0 of {W}, origin at
the centre of the pattern, sized to fill Ding's 640 × 480 field at 0.397 µm/px
(254 × 191 µm) over a linear path.
"""

from __future__ import annotations

import numpy as np

from semrecon.core.errors import ConfigError
from semrecon.sem.specimens.base import SpecimenInfo
from semrecon.sem.specimens.composite import CompositeSpecimen, check_pair, check_positive
from semrecon.sem.specimens.materials import OXIDE_PARTICLE, SILICON, SILICON_WAFER
from semrecon.sem.specimens.scatter import BinnedPrimitives
from semrecon.sem.specimens.sdf import (
    as_points,
    at_least,
    at_most,
    box,
    capped_cone,
    constant,
    select,
    smooth_union,
)
from semrecon.sem.specimens.texture import hash_uniform

__all__ = [
    "IrregularPillarsSpecimen",
    "ParticlesSpecimen",
    "PillarsSpecimen",
]


def _substrate(x, y, z, half_x: float, half_y: float, thickness: float):
    return box(x, y, z, (0.0, 0.0, -0.5 * thickness), (half_x, half_y, 0.5 * thickness))


def _count(value, name: str) -> int:
    if isinstance(value, bool) or int(value) != value or value < 1:
        raise ConfigError(f"specimen parameter {name} must be a positive integer, got {value!r}.")
    return int(value)


class PillarsSpecimen(CompositeSpecimen):
    """A regular array of round silicon micropillars on a silicon wafer.

    Pillars are slightly tapered (wider at the foot, as deep reactive-ion etching leaves them)
    with rounded top edges, ``columns`` along x and ``rows`` along y at ``pitch_um``, centred
    on the origin. The default 5 × 4 array (140 × 108 µm) fits Ding's 254 × 191 µm field;
    ``columns=9`` (268 µm) is wider than it, for the stitching benchmark.

    Parameters
    ----------
    rows, columns : int
    pitch_um, diameter_um, height_um : float
        Centre spacing, top diameter and height of the pillars.
    taper_deg : float
        Side-wall angle from the vertical.
    top_rounding_um : float
    substrate_margin_um : float
        How far the substrate reaches beyond the outermost pillars.
    substrate_thickness_um : float
    seed, texture
    """

    def __init__(self, *, rows: int = 4, columns: int = 5, pitch_um: float = 32.0,
                 diameter_um: float = 12.0, height_um: float = 20.0, taper_deg: float = 1.0,
                 top_rounding_um: float = 1.0, substrate_margin_um: float = 80.0,
                 substrate_thickness_um: float = 10.0, seed: int = 0,
                 texture: float = 1.0) -> None:
        self.rows, self.columns = _count(rows, "rows"), _count(columns, "columns")
        check_positive(pitch_um=pitch_um, diameter_um=diameter_um, height_um=height_um,
                       substrate_margin_um=substrate_margin_um,
                       substrate_thickness_um=substrate_thickness_um)
        if not 0 <= taper_deg < 20:
            raise ConfigError(f"specimen parameter taper_deg must be in [0, 20)°, got "
                              f"{taper_deg!r}.")
        foot = 0.5 * diameter_um + height_um * float(np.tan(np.radians(taper_deg)))
        if 2 * foot >= pitch_um:
            raise ConfigError(f"specimen parameter pitch_um ({pitch_um}) must exceed the pillars' "
                              f"foot diameter ({2 * foot:.3g} µm).")
        if not 0 <= top_rounding_um < 0.5 * min(diameter_um, height_um):
            raise ConfigError(f"specimen parameter top_rounding_um must be in [0, "
                              f"{0.5 * min(diameter_um, height_um)}) µm, got {top_rounding_um!r}.")
        self.pitch_um = float(pitch_um)
        self._cone = (float(foot), 0.5 * float(diameter_um), float(height_um),
                      float(top_rounding_um))
        self._half = (float(0.5 * (self.columns - 1) * pitch_um + foot + substrate_margin_um),
                      float(0.5 * (self.rows - 1) * pitch_um + foot + substrate_margin_um))
        self._thickness = float(substrate_thickness_um)
        width = (self.columns - 1) * pitch_um + diameter_um
        depth = (self.rows - 1) * pitch_um + diameter_um
        info = SpecimenInfo(
            "pillars",
            f"{self.columns} × {self.rows} array of round silicon micropillars on a wafer "
            "(Ding's 'regular pillar'); origin at the array's centre on the substrate",
            {"pitch": float(pitch_um), "diameter": float(diameter_um),
             "height": float(height_um), "foot_diameter": float(2 * foot),
             "array_width": float(width), "array_depth": float(depth),
             "substrate_x": 2 * self._half[0], "substrate_y": 2 * self._half[1]})
        self._setup(info, (SILICON, SILICON_WAFER), seed=seed, texture=texture,
                    correlation_um=1.0, parameters={
                        "rows": rows, "columns": columns, "pitch_um": pitch_um,
                        "diameter_um": diameter_um, "height_um": height_um,
                        "taper_deg": taper_deg, "top_rounding_um": top_rounding_um,
                        "substrate_margin_um": substrate_margin_um,
                        "substrate_thickness_um": substrate_thickness_um, "seed": seed,
                        "texture": texture})

    def part_sdfs(self, x, y, z):
        # Limited domain repetition: fold each point into its nearest pillar's cell (exact,
        # the pillars being identical and mirror-symmetric about their cells' walls).
        _, local_x, _, local_y = self._cells(x, y)
        radial = np.sqrt(local_x * local_x + local_y * local_y)
        foot, top, height, rounding = self._cone
        pillars = capped_cone(radial, z, -1.0, height - rounding, foot - rounding,
                              top - rounding) - rounding
        return [pillars, _substrate(x, y, z, *self._half, self._thickness)]

    #: Margin (µm) of the shortcut in :meth:`shape_sdf`, far above float32 rounding.
    _SHAPE_SKIP_MARGIN_UM = 0.01

    def shape_sdf(self, points_um: np.ndarray) -> np.ndarray:
        """The untextured SDF, min(pillar, substrate), with the pillar's frustum evaluated
        only where it may be the smaller: a pillar lies within ρ ≤ r_foot of its axis, so
        its distance is at least ρ − r_foot, and where that exceeds the substrate's (by a
        margin far above float32 rounding) the minimum is the substrate's. The same numbers
        as the union of :meth:`part_sdfs`, in about half the time on the edge term's and
        the shadow rays' points (most lie over the substrate between the pillars)."""
        points = as_points(points_um)
        x, y, z = points[:, 0], points[:, 1], points[:, 2]
        substrate = _substrate(x, y, z, *self._half, self._thickness)
        _, local_x, _, local_y = self._cells(x, y)
        radial = np.sqrt(local_x * local_x + local_y * local_y)
        foot, top, height, rounding = self._cone
        need = np.flatnonzero(radial - foot <= substrate + self._SHAPE_SKIP_MARGIN_UM)
        if need.size == 0:
            return substrate
        pillars = capped_cone(np.take(radial, need), np.take(z, need), -1.0, height - rounding,
                              foot - rounding, top - rounding) - rounding
        substrate[need] = np.minimum(pillars, np.take(substrate, need))
        return substrate

    def _cells(self, x, y, *, reuse: bool = False):
        """Cell indices (column, row) and the point's offset from its cell's centre.

        ``reuse``: the result of the last call for these very arrays (``x`` and ``y`` the
        same objects), if any: :meth:`part_segment_lipschitz` needs the cells of the points
        :meth:`part_sdfs` has just folded (the cache holds the arrays, so their ids stay
        theirs).
        """
        if reuse:
            cached = getattr(self, "_cell_cache", None)
            self._cell_cache = None  # one use
            if cached is not None and cached[0] is x and cached[1] is y:
                return cached[2]
        pitch = self.pitch_um
        result = []
        for column, count in ((x, self.columns), (y, self.rows)):
            centre = 0.5 * (count - 1)
            cell = column * (1.0 / pitch)
            cell += centre
            np.rint(cell, out=cell)  # np.round's numbers
            at_least(cell, 0.0, out=cell)
            at_most(cell, float(count - 1), out=cell)
            local = cell - centre
            local *= pitch
            np.subtract(column, local, out=local)
            result += [cell, local]
        self._cell_cache = (x, y, result)
        return result

    def part_segment_lipschitz(self, x, y, z, ux, uy, uz, length):
        """|∇d·u| bounds along segments beside the pillars' walls, else 1 (segment tracing).

        A pillar is a frustum ("core": foot radius r₀ at z₀ = −1 µm, top radius r₁ at z₁)
        grown by the rounding, so outside the core its distance's gradient g is the unit
        vector from the nearest core point, and |∇d·u| ≤ |u_xy| + |g_z|·|u_z| (g_ρ ≤ 1).
        In the (ρ, z) half-plane, with k the unit vector up the side (k_ρ ≤ 0) and
        q = (ρ − r₀)·k_ρ + (z − z₀)·k_z: where q ≥ 0 and ρ > r₁ the nearest core point is
        on the side (g_z = −k_ρ = sin taper) or the top corner (g_z = (z − z₁)/|p − corner|
        ≤ (z − z₁)/(ρ − r₁)), so |g_z| ≤ max(|k_ρ|, (z − z₁)⁺/(ρ − r₁)): about sin(taper)
        for the near-vertical rays that graze the walls. A segment qualifies when both ends
        lie in one cell of the array (a cell is convex, and inside it the nearest pillar is
        the cell's own, :meth:`part_sdfs`), and the bound is taken over the segment's
        ranges of ρ (from its distance to the axis up to the larger end; q falls with ρ)
        and z (q rises with z). It must hold only outside the textured solid, where a
        point is more than rounding − texture reach (≈ 0.9 µm) from the core — which
        excludes points inside the core (the textured solid's outside starts only 0.9 µm
        beyond it). Without rounding beyond that reach no directional bound is given. The
        substrate's box keeps its bound 1.
        """
        ones = np.ones_like(x)
        foot, top, height, rounding = self._cone
        reach = self._margins[0] if self._textured else 0.0
        if rounding <= reach:
            return [ones, ones]
        end_x, end_y, end_z = x + length * ux, y + length * uy, z + length * uz
        column0, lx0, row0, ly0 = self._cells(x, y, reuse=True)
        column1, lx1, row1, ly1 = self._cells(end_x, end_y)
        same = column0 == column1
        same &= row0 == row1
        rho2_0 = lx0 * lx0
        rho2_0 += ly0 * ly0
        rho2_1 = lx1 * lx1
        rho2_1 += ly1 * ly1
        rho_max = np.sqrt(np.maximum(rho2_0, rho2_1, out=rho2_0), out=rho2_0)
        # distance of the (horizontal projection of the) segment to the axis
        dx, dy = lx1 - lx0, ly1 - ly0
        span2 = dx * dx
        span2 += dy * dy
        with np.errstate(divide="ignore", invalid="ignore"):
            along = lx0 * dx
            along += ly0 * dy
            np.negative(along, out=along)
            along /= span2
        # clip to [0, 1] (fmax: 0/0 → 0), and 0 for a vertical segment
        np.fmax(along, constant(0.0, along), out=along)
        at_most(along, 1.0, out=along)
        along = select(span2 > 0, along, constant(0.0, along))
        dx *= along
        dx += lx0
        dy *= along
        dy += ly0
        dx *= dx
        dy *= dy
        dx += dy
        rho_min = np.sqrt(dx, out=dx)
        r0, z0, r1, z1 = foot - rounding, -1.0, top - rounding, height - rounding
        side = float(np.hypot(r1 - r0, z1 - z0))
        k_rho, k_z = (r1 - r0) / side, (z1 - z0) / side
        dtype = x.dtype.type
        z_low, z_high = np.minimum(z, end_z), np.maximum(z, end_z)
        q_low = (rho_max - dtype(r0)) * dtype(k_rho) + (z_low - dtype(z0)) * dtype(k_z)
        clear = rho_min - dtype(r1)
        beside = q_low >= 0
        beside &= same
        beside &= clear > 0
        with np.errstate(divide="ignore", invalid="ignore"):
            corner = z_high - dtype(z1)
            at_least(corner, 0.0, out=corner)
            corner /= clear
        g_z = at_least(corner, float(dtype(abs(k_rho))), out=corner)
        at_most(g_z, 1.0, out=g_z)
        slope = ux * ux
        slope += uy * uy
        np.sqrt(slope, out=slope)
        g_z *= np.abs(uz)
        slope += g_z
        at_most(slope, 1.0, out=slope)
        return [select(beside, slope, constant(1.0, slope)), ones]

    def shape_bounds(self):
        hx, hy = self._half
        return np.array([[-hx, -hy, -self._thickness], [hx, hy, self._cone[2]]])


class IrregularPillarsSpecimen(CompositeSpecimen):
    """Irregular silicon pillars: jittered sites, random sizes, tapers and slanted tops.

    Sites on a ``columns × rows`` grid of ``pitch_um`` are jittered by up to ``jitter`` × pitch;
    each site holds a pillar with probability 1 − ``missing``; diameters, heights and side-wall
    tapers are uniform in the given ranges; each top is cut by a plane tilted by up to
    ``top_tilt_deg`` (broken or unevenly etched tops, Ding's "irregular pillar").
    """

    def __init__(self, *, rows: int = 4, columns: int = 5, pitch_um: float = 32.0,
                 diameter_um: tuple[float, float] = (6.0, 16.0),
                 height_um: tuple[float, float] = (8.0, 26.0),
                 taper_deg: tuple[float, float] = (0.0, 6.0), top_tilt_deg: float = 15.0,
                 jitter: float = 0.2, missing: float = 0.1, substrate_margin_um: float = 80.0,
                 substrate_thickness_um: float = 10.0, seed: int = 0,
                 texture: float = 1.0) -> None:
        self.rows, self.columns = _count(rows, "rows"), _count(columns, "columns")
        check_positive(pitch_um=pitch_um, substrate_margin_um=substrate_margin_um,
                       substrate_thickness_um=substrate_thickness_um)
        d_range = check_pair(diameter_um, "diameter_um")
        h_range = check_pair(height_um, "height_um")
        t_range = check_pair(taper_deg, "taper_deg", allow_zero=True)
        if not 0 <= jitter <= 0.4 or not 0 <= missing < 1:
            raise ConfigError(f"specimen parameters jitter (in [0, 0.4]) and missing (in [0, 1)) "
                              f"got {jitter!r} and {missing!r}.")
        if not 0 <= top_tilt_deg <= 40 or t_range[1] >= 20:
            raise ConfigError(f"specimen parameters top_tilt_deg must be in [0, 40]° and "
                              f"taper_deg below 20°, got {top_tilt_deg!r} and {taper_deg!r}.")
        rng = np.random.default_rng([seed, 4242])
        sites = [((i - 0.5 * (self.columns - 1)) * pitch_um, (j - 0.5 * (self.rows - 1)) * pitch_um)
                 for i in range(self.columns) for j in range(self.rows)]
        pillars = []
        for sx, sy in sites:
            draw = rng.random(9)
            if draw[0] < missing:
                continue
            top_radius = 0.5 * (d_range[0] + (d_range[1] - d_range[0]) * draw[1])
            height = h_range[0] + (h_range[1] - h_range[0]) * draw[2]
            taper = np.radians(t_range[0] + (t_range[1] - t_range[0]) * draw[3])
            foot = top_radius + height * np.tan(taper)
            cx = sx + jitter * pitch_um * (2 * draw[4] - 1)
            cy = sy + jitter * pitch_um * (2 * draw[5] - 1)
            tilt = np.radians(top_tilt_deg) * draw[6]
            azimuth = 2 * np.pi * draw[7]
            normal = np.array([np.sin(tilt) * np.cos(azimuth), np.sin(tilt) * np.sin(azimuth),
                               np.cos(tilt)])
            pillars.append((cx, cy, foot, top_radius, height, *normal))
        if not pillars:
            raise ConfigError("specimen pillars_irregular: missing removed every pillar; lower "
                              "it or use more rows/columns.")
        self._pillars = np.array(pillars)
        self._field_cache: dict[str, list[np.ndarray]] = {}
        extra_height = np.tan(np.radians(top_tilt_deg)) * self._pillars[:, 2]
        # The cone reaches above the top plane so that the plane alone shapes the top.
        self._cone_top = self._pillars[:, 4] + extra_height + 1.0
        self._top_radius_at_cone_top = self._pillars[:, 3] - (
            (self._pillars[:, 2] - self._pillars[:, 3]) / self._pillars[:, 4]) * (
            self._cone_top - self._pillars[:, 4])
        self._top_radius_at_cone_top = np.maximum(self._top_radius_at_cone_top, 0.05)
        span = 0.5 * np.array([self.columns, self.rows]) * pitch_um
        self._bins = BinnedPrimitives(self._pillars[:, :2], self._pillars[:, 2], bin_um=8.0,
                                      reach_um=4.0, low_xy=-span - 10, high_xy=span + 10,
                                      top_um=float(self._cone_top.max()))
        self._half = (float(span[0] + substrate_margin_um), float(span[1] + substrate_margin_um))
        self._thickness = float(substrate_thickness_um)
        self._max_height = float(self._cone_top.max())
        info = SpecimenInfo(
            "pillars_irregular",
            f"{len(pillars)} irregular silicon pillars (jittered, random sizes, slanted tops) "
            "on a wafer (Ding's 'irregular pillar'); origin at the pattern's centre on the "
            "substrate",
            {"pitch": float(pitch_um),
             "diameter_min": d_range[0], "diameter_max": d_range[1],
             "height_min": h_range[0], "height_max": h_range[1],
             "substrate_x": 2 * self._half[0], "substrate_y": 2 * self._half[1]})
        self._setup(info, (SILICON, SILICON_WAFER), seed=seed, texture=texture,
                    correlation_um=1.0, parameters={
                        "rows": rows, "columns": columns, "pitch_um": pitch_um,
                        "diameter_um": d_range, "height_um": h_range, "taper_deg": t_range,
                        "top_tilt_deg": top_tilt_deg, "jitter": jitter, "missing": missing,
                        "substrate_margin_um": substrate_margin_um,
                        "substrate_thickness_um": substrate_thickness_um, "seed": seed,
                        "texture": texture})

    def part_sdfs(self, x, y, z):
        pillars = self._bins.cap(x, y, z)
        candidates = self._bins.candidates(x, y)
        rows = np.flatnonzero(candidates[:, 0] >= 0)  # lists are packed to the left
        if rows.size:
            candidates = candidates[rows]
            valid = candidates >= 0
            index = np.where(valid, candidates, 0)
            fields = [np.take(column, index) for column in self._fields(x.dtype)]
            cx, cy, foot, top_z, nx, ny, nz, cone_top, cone_radius = fields
            dx = x[rows, None] - cx
            dy = y[rows, None] - cy
            zz = z[rows, None]
            cone = capped_cone(np.sqrt(dx * dx + dy * dy), zz, -1.0, cone_top, foot,
                               cone_radius)
            plane = dx * nx + dy * ny + (zz - top_z) * nz
            nearest = np.where(valid, np.maximum(cone, plane), np.inf).min(axis=1)
            pillars[rows] = np.minimum(pillars[rows], nearest)
        return [pillars, _substrate(x, y, z, *self._half, self._thickness)]

    def _fields(self, dtype) -> list[np.ndarray]:
        """Per-pillar columns in ``dtype``: centre, foot radius, top, top normal, cone top."""
        key = np.dtype(dtype).name
        if key not in self._field_cache:
            table = self._pillars
            self._field_cache[key] = [np.ascontiguousarray(c, dtype=dtype) for c in (
                table[:, 0], table[:, 1], table[:, 2], table[:, 4], table[:, 5], table[:, 6],
                table[:, 7], self._cone_top, self._top_radius_at_cone_top)]
        return self._field_cache[key]

    def shape_bounds(self):
        hx, hy = self._half
        return np.array([[-hx, -hy, -self._thickness], [hx, hy, self._max_height]])


class ParticlesSpecimen(CompositeSpecimen):
    """Oxide particles scattered on a silicon wafer, singly and in small aggregates, and fine
    debris between them.

    Radii are log-normal (median ``median_radius_um``, log-σ ``radius_spread``); a fraction
    ``clustering`` of the particles is placed touching an earlier one (aggregates); each sinks
    into the surface by up to ``sink`` × its radius, and a fillet of ``neck_um`` joins it to
    the substrate (the contact neck of adhered particles). Each particle's SE yield varies by
    ±10 % (composition, charging).

    Real particles are not perfect spheres (the pollen images' substrate shows lumpy, flattened
    and elongated ones, and much fine debris): each particle's radius varies with direction u
    by ``R(u) = r·(1 + lumpiness·g(u))``, g a sum of three random low-order waves on the unit
    sphere with max |g| ≤ 1 (:meth:`_lump`); ``debris_count`` small particles (radii
    log-uniform in ``debris_radius_um``) lie scattered over the region.
    """

    def __init__(self, *, region_um: tuple[float, float] = (160.0, 120.0), count: int = 90,
                 median_radius_um: float = 1.5, radius_spread: float = 0.5,
                 clustering: float = 0.3, sink: float = 0.2, neck_um: float = 0.15,
                 lumpiness: float = 0.2, debris_count: int = 400,
                 debris_radius_um: tuple[float, float] = (0.1, 0.4),
                 substrate_margin_um: float = 80.0, substrate_thickness_um: float = 10.0,
                 seed: int = 0, texture: float = 1.0) -> None:
        count = _count(count, "count")
        if isinstance(debris_count, bool) or int(debris_count) != debris_count \
                or debris_count < 0:
            raise ConfigError(f"specimen parameter debris_count must be an integer ≥ 0, got "
                              f"{debris_count!r}.")
        debris_radius = check_pair(debris_radius_um, "debris_radius_um")
        if not 0 <= lumpiness <= 0.3:
            raise ConfigError(f"specimen parameter lumpiness must be in [0, 0.3], got "
                              f"{lumpiness!r}.")
        region = check_pair(region_um, "region_um", ordered=False)
        check_positive(median_radius_um=median_radius_um,
                       substrate_margin_um=substrate_margin_um,
                       substrate_thickness_um=substrate_thickness_um)
        if not 0 <= radius_spread <= 1.5 or not 0 <= clustering <= 1 or not 0 <= sink < 0.9:
            raise ConfigError(f"specimen parameters radius_spread (in [0, 1.5]), clustering (in "
                              f"[0, 1]) and sink (in [0, 0.9)) got {radius_spread!r}, "
                              f"{clustering!r}, {sink!r}.")
        if not 0 <= neck_um <= median_radius_um:
            raise ConfigError(f"specimen parameter neck_um must be in [0, {median_radius_um}] "
                              f"µm, got {neck_um!r}.")
        rng = np.random.default_rng([seed, 777])
        half = 0.5 * np.asarray(region)
        spheres: list[tuple[float, float, float, float]] = []
        for _ in range(count):
            radius = float(np.clip(median_radius_um * np.exp(radius_spread * rng.normal()),
                                   0.25 * median_radius_um, 4 * median_radius_um))
            for _attempt in range(30):
                if spheres and rng.random() < clustering:
                    cx, cy, _cz, cr = spheres[rng.integers(len(spheres))]
                    angle = rng.uniform(0, 2 * np.pi)
                    distance = 0.95 * (cr + radius)
                    x, y = cx + distance * np.cos(angle), cy + distance * np.sin(angle)
                else:
                    x, y = rng.uniform(-half, half)
                z = radius * (1 - sink * rng.random())
                if all((x - sx) ** 2 + (y - sy) ** 2 + (z - sz) ** 2 > (0.9 * (radius + sr)) ** 2
                       for sx, sy, sz, sr in spheres) and abs(x) < half[0] and abs(y) < half[1]:
                    spheres.append((x, y, z, radius))
                    break
        # Fine debris: anywhere in the region, possibly on or against a particle.
        log_low, log_high = np.log(debris_radius)
        for _ in range(int(debris_count)):
            radius = float(np.exp(rng.uniform(log_low, log_high)))
            x, y = rng.uniform(-half, half)
            spheres.append((float(x), float(y), radius * (1 - sink * rng.random()), radius))
        self._spheres = np.array(spheres)
        self._lumpiness = float(lumpiness)
        # Lumps: three wave vectors shared by all particles (|ω| in [1.5, 2.5] on the unit
        # sphere: one or two bulges each), per-particle amplitudes (Σ|a| = 1) and phases.
        lump_rng = np.random.default_rng([seed, 778])
        directions = lump_rng.normal(size=(3, 3))
        directions /= np.linalg.norm(directions, axis=1, keepdims=True)
        self._lump_waves = directions * lump_rng.uniform(1.5, 2.5, (3, 1))
        amplitudes = lump_rng.uniform(0.2, 1.0, (len(spheres), 3))
        self._lump_amplitudes = amplitudes / amplitudes.sum(axis=1, keepdims=True)
        self._lump_phases = lump_rng.uniform(0, 2 * np.pi, (len(spheres), 3))
        # |∇f| of f = |d| − r − r·ε·g(u)·s(|d|), s = min(1, |d| / (r(1 − ε))): radial
        # ≤ 1 + ε/(1 − ε), tangential ≤ ε·W/(1 − ε) with W = max |ω| ≥ |∇_u g|.
        epsilon = self._lumpiness
        wave = float(np.linalg.norm(self._lump_waves, axis=1).max())
        self.part_lipschitz = (float(np.hypot(1 + epsilon / (1 - epsilon),
                                              epsilon * wave / (1 - epsilon))), 1.0)
        outer = self._spheres[:, 3] * (1 + epsilon)  # no particle reaches beyond
        self._column_cache: dict[str, list[np.ndarray]] = {}
        self._neck = float(neck_um)
        reach = 2.0 * median_radius_um
        self._bins = BinnedPrimitives(self._spheres[:, :2], outer,
                                      bin_um=max(2.0 * median_radius_um, 2.0), reach_um=reach,
                                      low_xy=-half - 10, high_xy=half + 10,
                                      top_um=float((self._spheres[:, 2] + outer).max()))
        self._top = float((self._spheres[:, 2] + outer).max())
        self._half = (float(half[0] + substrate_margin_um), float(half[1] + substrate_margin_um))
        self._thickness = float(substrate_thickness_um)
        radii = self._spheres[:len(spheres) - int(debris_count), 3]
        info = SpecimenInfo(
            "particles",
            f"{len(radii)} lumpy oxide particles, single and aggregated, and "
            f"{int(debris_count)} debris grains on a silicon wafer (Ding's 'surface particle'); "
            "origin at the centre of the patch on the substrate",
            {"region_x": float(region[0]), "region_y": float(region[1]),
             "median_radius": float(np.median(radii)),
             "max_radius": float(radii.max()), "max_height": self._top,
             "debris_radius_min": debris_radius[0], "debris_radius_max": debris_radius[1],
             "substrate_x": 2 * self._half[0], "substrate_y": 2 * self._half[1]})
        self._setup(info, (OXIDE_PARTICLE, SILICON_WAFER), seed=seed, texture=texture,
                    correlation_um=0.6, parameters={
                        "region_um": tuple(region), "count": count,
                        "median_radius_um": median_radius_um, "radius_spread": radius_spread,
                        "clustering": clustering, "sink": sink, "neck_um": neck_um,
                        "lumpiness": lumpiness, "debris_count": debris_count,
                        "debris_radius_um": tuple(debris_radius),
                        "substrate_margin_um": substrate_margin_um,
                        "substrate_thickness_um": substrate_thickness_um, "seed": seed,
                        "texture": texture})

    def _nearest_particle(self, x, y, z):
        """Distance (N,) to the nearest listed particle (inf if none) and its index (or −1)."""
        distance = np.full(len(x), np.inf, dtype=x.dtype)
        which = np.full(len(x), -1, dtype=np.int64)
        candidates = self._bins.candidates(x, y)
        rows = np.flatnonzero(candidates[:, 0] >= 0)  # lists are packed to the left
        if rows.size == 0:
            return distance, which
        candidates = candidates[rows]
        valid = candidates >= 0
        index = np.where(valid, candidates, 0)
        key = np.dtype(x.dtype).name
        if key not in self._column_cache:
            table = np.column_stack([self._spheres, self._lump_amplitudes, self._lump_phases])
            self._column_cache[key] = [np.ascontiguousarray(table[:, i], dtype=x.dtype)
                                       for i in range(table.shape[1])]
        columns = self._column_cache[key]
        cx, cy, cz, radius = (np.take(column, index) for column in columns[:4])
        dx, dy, dz = x[rows, None] - cx, y[rows, None] - cy, z[rows, None] - cz
        length = np.sqrt(dx * dx + dy * dy + dz * dz)
        surface = radius
        if self._lumpiness > 0:
            surface = radius + radius * self._lump(dx, dy, dz, length, radius, index, columns)
        candidate = np.where(valid, length - surface, np.inf)
        best = np.argmin(candidate, axis=1)
        picked = np.arange(len(rows))
        distance[rows] = candidate[picked, best]
        which[rows] = np.where(valid[picked, best], index[picked, best], -1)
        return distance, which

    def _lump(self, dx, dy, dz, length, radius, index, columns):
        """ε·g(u)·s(|d|): the relative change of each candidate particle's radius towards
        the point (offsets d = (dx, dy, dz), |d| = ``length``), faded to 0 at the centre."""
        dtype = dx.dtype.type
        epsilon = dtype(self._lumpiness)
        inverse = 1 / np.maximum(length, dtype(1e-9))
        ux, uy, uz = dx * inverse, dy * inverse, dz * inverse
        lump = np.zeros_like(dx)
        for k, (wx, wy, wz) in enumerate(self._lump_waves.astype(dx.dtype)):
            amplitude = np.take(columns[4 + k], index)
            phase = np.take(columns[7 + k], index)
            lump += amplitude * np.cos(ux * wx + uy * wy + uz * wz + phase)
        fade = np.minimum(length / (radius * (1 - epsilon)), dtype(1))
        return epsilon * lump * fade

    def part_sdfs(self, x, y, z):
        particles, _ = self._nearest_particle(x, y, z)
        particles = np.minimum(particles, self._bins.cap(x, y, z))
        substrate = _substrate(x, y, z, *self._half, self._thickness)
        if self._neck > 0:
            # The neck fillet joins each particle to the wafer and belongs to the particle:
            # the smooth union, kept only within 2 × neck of a particle (where it differs
            # from the substrate); both parts stay 1-Lipschitz and their min is the union.
            neck = x.dtype.type(self._neck)
            particles = np.maximum(smooth_union(particles, substrate, neck),
                                   particles - 2 * neck)
        return [particles, substrate]

    def _yield_block(self, points):
        """The composite yield, times each particle's own ±10 % (composition, charging)."""
        base = super()._yield_block(points)
        if self.texture == 0:
            return base
        x, y, z = (points[:, i].astype(np.float64) for i in range(3))
        _distance, index = self._nearest_particle(x, y, z)
        on_particle = (index >= 0) & (self.part_index(points) == 0)
        variation = 0.1 * self.texture * (2 * hash_uniform(
            index, np.zeros_like(index), np.zeros_like(index), self.seed, 5) - 1)
        return np.where(on_particle, base * (1 + variation), base).astype(np.float32)

    def shape_bounds(self):
        hx, hy = self._half
        return np.array([[-hx, -hy, -self._thickness], [hx, hy, self._top]])
