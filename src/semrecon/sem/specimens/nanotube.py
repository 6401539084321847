"""NanoNeRF's "carbon nanotube": a carbon tube of 60 µm outer diameter with a fractured tip.

NanoNeRF (Sec. III-A, Fig. 6 right) states only that "the nanotube has a diameter of 60 µm,
with a cut fracture on its tip", imaged at 1000× (≈ 200 nm/px) in 640 × 480 frames
(128 × 96 µm) while turning about f ≈ y. This model takes a hollow tube (10 µm wall, an
assumption: the paper gives no bore) whose end is a brittle fracture, not a clean cut:

* the fracture surface is y = g(x, z) = tan(cut_tilt)·z + h(x, z), h a self-affine random
  height map (Hurst exponent 0.8, the "universal" roughness exponent of brittle fracture
  surfaces, Bouchaud 1997) of ``fracture_rms_um`` RMS;
* a chip is broken out of the rim (a ball of ``chip_radius_um`` removed where the wall meets
  the fracture), as is common where a brittle tube is snapped.

The outer surface carries drawing striations along the axis (roughness correlated over
5 µm along y, 0.6 µm around it).

Placement in {W} (µm): the tube's **axis is the y axis**; the tube runs from the fracture
(y ≈ 0) to y = ``length_um``; the **origin** (the anchor) is where the axis meets the mean
fracture surface, i.e. g(0, 0) = 0.
"""

from __future__ import annotations

import numpy as np

from semrecon.core.errors import ConfigError
from semrecon.sem.specimens.base import SpecimenInfo
from semrecon.sem.specimens.composite import CompositeSpecimen, check_positive
from semrecon.sem.specimens.materials import CARBON
from semrecon.sem.specimens.sdf import at_least, at_most, constant, select, sphere
from semrecon.sem.specimens.texture import HeightField

__all__ = ["NanotubeSpecimen"]


class NanotubeSpecimen(CompositeSpecimen):
    """A 60 µm carbon tube along y with a rough, tilted fracture at its tip (y ≈ 0).

    Parameters
    ----------
    outer_diameter_um : float
        60 µm in NanoNeRF.
    wall_um : float
        Wall thickness (the bore is outer diameter − 2 × wall).
    length_um : float
        Length from the fracture to the far (flat) end.
    cut_tilt_deg : float
        Tilt of the mean fracture plane from the cross-section (about x).
    fracture_rms_um : float
        RMS height of the fracture surface's roughness (along y).
    chip_radius_um : float
        Radius of the chip broken out of the rim (0: none).
    seed, texture
        Seed of the fracture and texture; texture strength (1 = realistic).
    """

    def __init__(self, *, outer_diameter_um: float = 60.0, wall_um: float = 10.0,
                 length_um: float = 250.0, cut_tilt_deg: float = 12.0,
                 fracture_rms_um: float = 1.5, chip_radius_um: float = 9.0, seed: int = 0,
                 texture: float = 1.0) -> None:
        check_positive(outer_diameter_um=outer_diameter_um, wall_um=wall_um,
                       length_um=length_um)
        if wall_um >= 0.5 * outer_diameter_um:
            raise ConfigError(f"specimen parameter wall_um must be below the radius "
                              f"({0.5 * outer_diameter_um} µm), got {wall_um!r}.")
        if not 0 <= cut_tilt_deg <= 45:
            raise ConfigError(f"specimen parameter cut_tilt_deg must be in [0, 45]°, got "
                              f"{cut_tilt_deg!r}.")
        if not 0 <= fracture_rms_um <= 0.1 * outer_diameter_um:
            raise ConfigError(f"specimen parameter fracture_rms_um must be in [0, "
                              f"{0.1 * outer_diameter_um}] µm, got {fracture_rms_um!r}.")
        if not 0 <= chip_radius_um <= 0.5 * outer_diameter_um:
            raise ConfigError(f"specimen parameter chip_radius_um must be in [0, "
                              f"{0.5 * outer_diameter_um}] µm, got {chip_radius_um!r}.")
        self.outer_radius_um = 0.5 * outer_diameter_um
        self.inner_radius_um = self.outer_radius_um - wall_um
        self.length_um = float(length_um)
        self._tilt = float(np.tan(np.radians(cut_tilt_deg)))
        radius = self.outer_radius_um
        self._fracture = None
        slope = self._tilt
        if fracture_rms_um > 0:
            self._fracture = HeightField(seed + 17, 2 * radius + 8.0, 0.25, fracture_rms_um,
                                         correlation_um=0.3 * radius, hurst=0.8, cutoff_um=0.6)
            slope += self._fracture.slope_bound
            self._fracture_offset = float(self._fracture(np.zeros(1), np.zeros(1))[0])
        self._cut_scale = 1.0 / np.hypot(1.0, slope)
        low_g, high_g = self._g_range()
        self._g_low, self._g_high = low_g, high_g
        # The chip: a ball centred on the rim at the fracture, on the side facing +x.
        self._chip = None
        if chip_radius_um > 0:
            self._chip = (radius * float(np.cos(np.radians(20))), float(self._g_at(radius, 0.0)[0]),
                          radius * float(np.sin(np.radians(20))), float(chip_radius_um))
        dimensions = {"outer_diameter": float(outer_diameter_um), "wall": float(wall_um),
                      "inner_diameter": 2 * self.inner_radius_um, "length": self.length_um,
                      "cut_tilt_deg": float(cut_tilt_deg),
                      "fracture_rms": float(fracture_rms_um),
                      "chip_radius": float(chip_radius_um)}
        info = SpecimenInfo(
            "nanotube",
            "NanoNeRF's carbon tube, 60 µm across, with a rough tilted fracture at its tip; "
            "axis along y, origin on the axis in the fracture",
            dimensions)
        self._setup(info, (CARBON,), seed=seed, texture=texture,
                    correlation_um=(1.0, 6.0, 1.0), parameters={
                        "outer_diameter_um": outer_diameter_um, "wall_um": wall_um,
                        "length_um": length_um, "cut_tilt_deg": cut_tilt_deg,
                        "fracture_rms_um": fracture_rms_um, "chip_radius_um": chip_radius_um,
                        "seed": seed, "texture": texture})

    def _g_at(self, x, z):
        """The fracture surface's axial position y = g(x, z)."""
        x = np.atleast_1d(np.asarray(x, dtype=np.float64))
        z = np.atleast_1d(np.asarray(z, dtype=np.float64))
        g = self._tilt * z
        if self._fracture is not None:
            g = g + self._fracture(x, z) - self._fracture_offset
        return g

    def _g_range(self) -> tuple[float, float]:
        radius = self.outer_radius_um
        spread = self._tilt * radius
        if self._fracture is None:
            return -spread, spread
        return (-spread + self._fracture.min_um - self._fracture_offset,
                spread + self._fracture.max_um - self._fracture_offset)

    def part_sdfs(self, x, y, z):
        radial = np.sqrt(x * x + z * z)
        middle = 0.5 * (self.outer_radius_um + self.inner_radius_um)
        half_wall = 0.5 * (self.outer_radius_um - self.inner_radius_um)
        wall = np.abs(radial - middle) - half_wall
        far_end = y - self.length_um
        solid = np.maximum(np.maximum(wall, far_end), self._cut_sdf(x, y, z))
        if self._chip is not None:
            cx, cy, cz, r = self._chip
            solid = np.maximum(solid, -sphere(x, y, z, (cx, cy, cz), r))
        return [solid]

    def part_segment_lipschitz(self, x, y, z, ux, uy, uz, length):
        """Bound of |∇d·u| along segments (segment tracing; see the composite's docstring).

        The tube is the intersection (max) of the wall |ρ − ρ_mid| − w/2 (ρ the distance to
        the y axis), the far end y − length, the fracture's half-space and the chip's
        complement; along a segment, |∇d·u| is at most the largest bound of the components
        that may be the maximum there. The wall's gradient is ±ρ̂ (in the xz plane), and
        |ρ̂·u| is largest at an end of the segment (the angle between the radius and a line
        changes monotonically along it), so the wall gives max over both ends of
        |q·u_xz| / |q| (q = (x, z)). The other components matter only where they may be the
        maximum at a point outside the textured solid (d > −m, m the texture's reach): the
        fracture (slope ≤ √(1 + (tan tilt + max|∇h|)²) · its scale, but ≥ |u_y|) only for
        y < g_high + m, the far end (|u_y|) only for y > length − m, the chip (1) only
        within its radius + m of its centre.
        """
        dtype = x.dtype.type
        reach = dtype(self._margins[0] if self._textured else 0.0)
        end_x, end_y, end_z = x + length * ux, y + length * uy, z + length * uz
        lateral = np.sqrt(ux * ux + uz * uz)
        with np.errstate(divide="ignore", invalid="ignore"):
            start = np.abs(x * ux + z * uz) / np.sqrt(x * x + z * z)
            end = np.abs(end_x * ux + end_z * uz) / np.sqrt(end_x * end_x + end_z * end_z)
        finite = np.isfinite(start)
        finite &= np.isfinite(end)
        # np.where's numbers, branch-free (sdf.select)
        bound = select(finite, np.maximum(start, end), lateral)
        y_low, y_high = np.minimum(y, end_y), np.maximum(y, end_y)
        cut_slope = dtype(self._cut_scale * (self._tilt + (
            self._fracture.slope_bound if self._fracture is not None else 0.0)))
        cut = np.maximum(cut_slope * lateral + dtype(self._cut_scale) * np.abs(uy), np.abs(uy))
        bound = select(y_low < dtype(self._g_high) + reach, np.maximum(bound, cut), bound)
        bound = select(y_high > dtype(self.length_um) - reach,
                       np.maximum(bound, np.abs(uy)), bound)
        if self._chip is not None:
            cx, cy, cz, radius = (dtype(v) for v in self._chip)
            # distance from the chip's centre to the segment
            along = np.minimum(at_least((cx - x) * ux + (cy - y) * uy + (cz - z) * uz, 0.0),
                               length)
            px, py, pz = x + along * ux - cx, y + along * uy - cy, z + along * uz - cz
            near = px * px + py * py + pz * pz <= (radius + reach) ** 2
            bound = select(near, constant(1.0, bound), bound)
        return [at_most(bound, 1.0)]

    def _cut_sdf(self, x, y, z):
        """SDF of the half-space y ≥ g(x, z) beyond the fracture: (g − y)/√(1 + max|∇g|²).

        Outside the fracture's axial range [g_low, g_high] the axial distance to that range
        is the better bound; where it wins for every possible g the height map is skipped.
        """
        dtype = x.dtype.type
        scale = dtype(self._cut_scale)
        before, beyond = dtype(self._g_low) - y, dtype(self._g_high) - y
        # before > 0, else beyond < 0, else 0 (before ≤ beyond: at most one term is not 0)
        cut = at_least(before, 0.0)
        cut += at_most(beyond, 0.0)
        cut = cut.astype(x.dtype, copy=False)
        sample = np.flatnonzero((beyond * scale > before) & (before * scale < beyond))
        if sample.size:
            xs, ys, zs = x[sample], y[sample], z[sample]
            g = self._tilt * zs
            if self._fracture is not None:
                g = g + self._fracture(xs, zs) - dtype(self._fracture_offset)
            cut[sample] = np.minimum(np.maximum((g - ys) * scale, before[sample]),
                                     beyond[sample])
        return cut

    def shape_bounds(self):
        r = self.outer_radius_um
        return np.array([[-r, self._g_low, -r], [r, self.length_um, r]])
