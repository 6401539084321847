"""Ding et al.'s "multihole cube": an SU-8 micro-cube of 47.0 µm edge with cavities.

Ding et al. (Ultramicroscopy 2019, Sec. 4.2, Fig. 9–11) reconstructed a standard cube written
in SU-8 by two-photon lithography (Nanoscribe Photonic Professional GT), 47.0 µm on a side,
whose "three-dimensional cavity structure" their depth images recovered; they measured the
distances between its vertices A–G (four on top, three at the base). The paper gives no
drawing of the holes, so this model chooses a layout with the features the paper relies on —
sharp outer edges and vertices, blind holes seen from above, through-holes in the side faces:

* a 2 × 2 array of square blind holes in the top face (``top_hole_um`` wide,
  ``top_hole_depth_um`` deep, centred at ±edge/4);
* two square tunnels (``tunnel_um``) through the side faces at mid-height, along x and y,
  crossing in the middle;
* a round shaft (``shaft_um`` across) from the top face's centre down into the crossing.

Placement in {W} (µm): the origin is the **centre of the cube's base**, on the substrate's top
surface; the cube fills |x|, |y| ≤ edge/2, 0 ≤ z ≤ edge. The substrate (optional) is a silicon
wafer piece of ``substrate_um`` (x, y) under z = 0, large enough to fill Ding's 640 × 480 field
at 0.397 µm/px (254 × 191 µm) throughout a 65 µm linear path.
"""

from __future__ import annotations

import numpy as np

from semrecon.core.errors import ConfigError
from semrecon.sem.specimens.base import SpecimenInfo
from semrecon.sem.specimens.composite import CompositeSpecimen, check_positive
from semrecon.sem.specimens.materials import SILICON_WAFER, SU8
from semrecon.sem.specimens.sdf import box, vertical_cylinder

__all__ = ["MultiholeCubeSpecimen"]

#: How far (µm) the cutting boxes of the cavities reach beyond the cube's faces (plus a margin).
CAVITY_OVERHANG_UM = 2.5


class MultiholeCubeSpecimen(CompositeSpecimen):
    """Ding's 47.0 µm SU-8 micro-cube with blind holes, tunnels and a shaft, on a substrate.

    Parameters
    ----------
    edge_um : float
        Cube edge (47.0 µm in Ding et al.).
    top_hole_um, top_hole_depth_um : float
        Width and depth of the four square blind holes in the top face.
    tunnel_um : float
        Width (and height) of the two square through-tunnels at mid-height.
    shaft_um : float
        Diameter of the round shaft from the top centre into the tunnels' crossing.
    edge_rounding_um : float
        Radius of the cube's outer edges (two-photon writing rounds them by a few 100 nm).
    substrate : bool
        Stand the cube on a silicon substrate (otherwise it floats in vacuum).
    substrate_um : tuple of 2 floats
        Substrate size along x and y.
    substrate_thickness_um : float
    seed, texture
        Texture seed and strength (1 = realistic SU-8 and wafer surfaces, 0 = smooth).
    """

    def __init__(self, *, edge_um: float = 47.0, top_hole_um: float = 9.0,
                 top_hole_depth_um: float = 20.0, tunnel_um: float = 12.0,
                 shaft_um: float = 8.0, edge_rounding_um: float = 0.3, substrate: bool = True,
                 substrate_um: tuple[float, float] = (400.0, 300.0),
                 substrate_thickness_um: float = 10.0, seed: int = 0,
                 texture: float = 1.0) -> None:
        check_positive(edge_um=edge_um, top_hole_um=top_hole_um,
                       top_hole_depth_um=top_hole_depth_um, tunnel_um=tunnel_um,
                       shaft_um=shaft_um, substrate_thickness_um=substrate_thickness_um)
        quarter = 0.25 * edge_um
        if top_hole_um >= 0.5 * edge_um - 2.0 or top_hole_depth_um >= edge_um:
            raise ConfigError(f"specimen parameters top_hole_um ({top_hole_um}) and "
                              f"top_hole_depth_um ({top_hole_depth_um}) do not fit in a "
                              f"{edge_um} µm cube.")
        if tunnel_um >= 0.6 * edge_um or shaft_um >= 0.6 * edge_um:
            raise ConfigError(f"specimen parameters tunnel_um ({tunnel_um}) and shaft_um "
                              f"({shaft_um}) must be below 60 % of the edge ({edge_um} µm).")
        if not 0 <= edge_rounding_um < 0.1 * edge_um:
            raise ConfigError(f"specimen parameter edge_rounding_um must be in [0, "
                              f"{0.1 * edge_um}) µm, got {edge_rounding_um!r}.")
        sub_x, sub_y = (float(v) for v in substrate_um)
        if substrate and (sub_x <= edge_um or sub_y <= edge_um):
            raise ConfigError(f"specimen parameter substrate_um {tuple(substrate_um)} must be "
                              f"larger than the cube ({edge_um} µm).")
        self.edge_um = float(edge_um)
        half = 0.5 * edge_um
        self._cube = ((0.0, 0.0, half), (half, half, half), float(edge_rounding_um))
        hole_half = 0.5 * top_hole_um
        self._hole = ((quarter, quarter, edge_um - 0.5 * top_hole_depth_um + 1.0),
                      (hole_half, hole_half, 0.5 * top_hole_depth_um + 1.0))
        self._tunnel = ((0.0, 0.0, half), (half + 2.0, 0.5 * tunnel_um, 0.5 * tunnel_um))
        self._shaft = (0.5 * shaft_um, half, edge_um + 1.0)
        self.substrate = bool(substrate)
        self.substrate_um = (sub_x, sub_y, float(substrate_thickness_um))
        dimensions = {"edge": self.edge_um, "top_hole": top_hole_um,
                      "top_hole_depth": top_hole_depth_um, "tunnel": tunnel_um,
                      "tunnel_height_centre": half, "shaft_diameter": shaft_um,
                      "edge_rounding": edge_rounding_um}
        if self.substrate:
            dimensions.update(substrate_x=sub_x, substrate_y=sub_y,
                              substrate_thickness=substrate_thickness_um)
        info = SpecimenInfo(
            "multihole_cube",
            "Ding et al.'s SU-8 micro-cube (47.0 µm) with blind holes, tunnels and a shaft, "
            "on a silicon substrate; origin at the centre of its base",
            dimensions)
        finishes = (SU8, SILICON_WAFER) if self.substrate else (SU8,)
        self._setup(info, finishes, seed=seed, texture=texture, correlation_um=0.8, parameters={
            "edge_um": edge_um, "top_hole_um": top_hole_um,
            "top_hole_depth_um": top_hole_depth_um, "tunnel_um": tunnel_um,
            "shaft_um": shaft_um, "edge_rounding_um": edge_rounding_um,
            "substrate": self.substrate, "substrate_um": (sub_x, sub_y),
            "substrate_thickness_um": substrate_thickness_um, "seed": seed, "texture": texture})

    #: Measured per 640×480 frame (one band): its pixel rays march faster by segment
    #: tracing (no separate approach), its sub-pixel rays faster by plain sphere tracing.
    segment_tracing_subpixel = False

    def part_sdfs(self, x, y, z):
        center, half, rounding = self._cube
        cube = box(x, y, z, center, half, rounding)
        # The cavities reach at most CAVITY_OVERHANG_UM beyond the cube's faces, so farther
        # out max(cube, −cavities) = cube exactly: evaluate them only closer in.
        inner = np.flatnonzero(cube < CAVITY_OVERHANG_UM)
        if inner.size:
            cube[inner] = np.maximum(cube[inner], -self._cavities(x[inner], y[inner], z[inner]))
        parts = [cube]
        if self.substrate:
            sx, sy, thickness = self.substrate_um
            parts.append(box(x, y, z, (0.0, 0.0, -0.5 * thickness),
                             (0.5 * sx, 0.5 * sy, 0.5 * thickness)))
        return parts

    def corners_um(self) -> np.ndarray:
        """The cube's 8 outer vertices (µm, {W}), shape (8, 3): the top face's four
        counter-clockwise seen from above starting at (−x, −y), then the base's in the same
        order — the points Ding et al. pick (A–G) are among them."""
        half, edge = 0.5 * self.edge_um, self.edge_um
        square = [(-half, -half), (half, -half), (half, half), (-half, half)]
        return np.array([(x, y, edge) for x, y in square] + [(x, y, 0.0) for x, y in square])

    def _cavities(self, x, y, z):
        """SDF of the union of the blind holes, the two tunnels and the shaft."""
        # The four blind holes are mirror images: fold x and y onto the first quadrant.
        holes = box(np.abs(x), np.abs(y), z, *self._hole)
        tunnel_center, tunnel_half = self._tunnel
        tunnels = np.minimum(box(x, y, z, tunnel_center, tunnel_half),
                             box(y, x, z, tunnel_center, tunnel_half))
        radius, bottom, top = self._shaft
        shaft = vertical_cylinder(x, y, z, 0.0, 0.0, radius, bottom, top)
        return np.minimum(np.minimum(holes, tunnels), shaft)

    def part_segment_lipschitz(self, x, y, z, ux, uy, uz, length):
        """|∇d·u| bounds along segments: |u_x| + |u_y| where no z face can act, else 1.

        The cube is max(box, −holes, −tunnels, −shaft) — axis-aligned boxes and a vertical
        cylinder — so at any point its gradient is that of one of these components (the
        largest), and a box's gradient is a unit vector whose z component is non-zero only
        outside the box's z slab (exterior: q₊/|q₊|, q_k = |p_k − c_k| − h_k) or where its
        z face is the nearest (interior: the axis of the largest q_k); the cylinder's is
        made of ρ̂ (horizontal) and the z axis alike. Without a z component, |∇d·u| ≤
        |u_x| + |u_y| (≥ |ρ̂·u|): about 0.01 for the near-vertical rays that graze the walls
        under Ding's camera. Over a segment, the ranges of x, y and z (its bounding box)
        bound every q_k. The bound must hold only outside the textured solid, where
        d ≥ −m (m the texture's reach):

        * the rounded cube box acts there only outside its core (the box shrunk by the
          rounding r > m), so it has a z component only if the segment leaves the core's z
          slab [r, edge − r];
        * a cavity j (component −d_j) can act only where d_j < m: not if the segment stays
          more than m beyond one of its faces (max_k min q_k > m, as d_j ≥ max_k q_k); else
          it has no z component if the segment stays inside its z slab with a side face
          nearer than its z faces (max q_z ≤ 0 and max q_z < max(min q_x, min q_y)). The
          four blind holes are one box in |x|, |y| (the fold keeps |u_k|).

        Elsewhere, and without rounding beyond the texture's reach, the bound is 1. The
        substrate's box keeps its bound 1 (the rays meet its top face head-on).
        """
        ones = np.ones_like(x)
        parts = [ones, ones] if self.substrate else [ones]
        rounding = self._cube[2]
        reach = self._margins[0] if self._textured else 0.0
        if rounding <= reach:
            return parts
        dtype = x.dtype.type
        ends = (x + length * ux, y + length * uy, z + length * uz)
        (x_lo, y_lo, z_lo), (x_hi, y_hi, z_hi) = ([f(a, b) for a, b in zip((x, y, z), ends,
                                                                          strict=True)]
                                                  for f in (np.minimum, np.maximum))
        vertical = (z_lo < dtype(rounding)) | (z_hi > dtype(self.edge_um - rounding))
        (low_x, low_y, low_z), (high_x, high_y, high_z) = self._cavity_extent()
        margin = dtype(reach)
        near = np.flatnonzero((x_hi > low_x - margin) & (x_lo < high_x + margin)
                              & (y_hi > low_y - margin) & (y_lo < high_y + margin)
                              & (z_hi > low_z - margin) & (z_lo < high_z + margin))
        if near.size:
            ranges = [a[near] for a in (x_lo, x_hi, y_lo, y_hi, z_lo, z_hi)]
            vertical[near] |= self._cavity_z_faces(*ranges, margin)
        lateral = np.abs(ux) + np.abs(uy)
        parts[0] = np.minimum(np.where(vertical, lateral + np.abs(uz), lateral), 1)
        return parts

    def _cavity_components(self):
        """The cavities as (kind, centre (3), half sizes (3)): "box", "folded" (a box in
        |x|, |y|: the four blind holes) or "cylinder" (half sizes: radius, radius, half
        height)."""
        hole_center, hole_half = self._hole
        tunnel_center, tunnel_half = self._tunnel
        radius, bottom, top = self._shaft
        swapped = (tunnel_half[1], tunnel_half[0], tunnel_half[2])
        return [("folded", hole_center, hole_half), ("box", tunnel_center, tunnel_half),
                ("box", tunnel_center, swapped),
                ("cylinder", (0.0, 0.0, 0.5 * (bottom + top)),
                 (radius, radius, 0.5 * (top - bottom)))]

    def _cavity_extent(self):
        """Box (2, 3) holding every cavity (µm)."""
        low, high = np.full(3, np.inf), np.full(3, -np.inf)
        for kind, center, half in self._cavity_components():
            center, half = np.asarray(center, dtype=float), np.asarray(half, dtype=float)
            if kind == "folded":  # mirrored into all four quadrants
                center = np.array([0.0, 0.0, center[2]])
                half = np.array([abs(c) + h for c, h in zip(self._hole[0][:2], half[:2],
                                                            strict=True)] + [half[2]])
            low, high = np.minimum(low, center - half), np.maximum(high, center + half)
        return low, high

    def _cavity_z_faces(self, x_lo, x_hi, y_lo, y_hi, z_lo, z_hi, reach):
        """Whether some cavity may act on each segment (given by its ranges) with a
        gradient that has a z component (see :meth:`part_segment_lipschitz`)."""
        dtype = x_lo.dtype.type

        def folded(lo, hi):  # range of |t| over [lo, hi]
            magnitude_lo, magnitude_hi = np.abs(lo), np.abs(hi)
            return (np.where(lo * hi <= 0, dtype(0), np.minimum(magnitude_lo, magnitude_hi)),
                    np.maximum(magnitude_lo, magnitude_hi))

        def q_min(lo, hi, c, h):  # min over [lo, hi] of |t − c| − h
            c = dtype(c)
            return np.maximum(np.maximum(lo - c, c - hi), dtype(0)) - dtype(h)

        result = np.zeros(x_lo.shape, dtype=bool)
        folded_x, folded_y = folded(x_lo, x_hi), folded(y_lo, y_hi)
        for kind, (cx, cy, cz), (hx, hy, hz) in self._cavity_components():
            xs, ys = (folded_x, folded_y) if kind == "folded" else ((x_lo, x_hi), (y_lo, y_hi))
            if kind == "cylinder":  # the radial q: the box's distance from the axis − radius
                dx = np.maximum(np.maximum(xs[0] - dtype(cx), dtype(cx) - xs[1]), dtype(0))
                dy = np.maximum(np.maximum(ys[0] - dtype(cy), dtype(cy) - ys[1]), dtype(0))
                side = np.sqrt(dx * dx + dy * dy) - dtype(hx)
            else:
                side = np.maximum(q_min(*xs, cx, hx), q_min(*ys, cy, hy))
            qz_low = q_min(z_lo, z_hi, cz, hz)
            qz_high = np.maximum(np.abs(z_lo - dtype(cz)), np.abs(z_hi - dtype(cz))) - dtype(hz)
            inactive = np.maximum(side, qz_low) > reach
            sideways = (qz_high <= 0) & (qz_high < side)
            result |= ~(inactive | sideways)
        return result

    def part_bounds(self):
        """The cube's box and, if present, the substrate's (the flat, wide slab would
        otherwise stretch the cube's box over the whole field)."""
        half = 0.5 * self.edge_um
        boxes = [[[-half, -half, 0.0], [half, half, self.edge_um]]]
        if self.substrate:
            sx, sy, thickness = self.substrate_um
            boxes.append([[-0.5 * sx, -0.5 * sy, -thickness], [0.5 * sx, 0.5 * sy, 0.0]])
        return np.array(boxes, dtype=np.float64)

    def shape_bounds(self):
        half = 0.5 * self.edge_um
        low = np.array([-half, -half, 0.0])
        high = np.array([half, half, self.edge_um])
        if self.substrate:
            sx, sy, thickness = self.substrate_um
            low = np.array([-0.5 * sx, -0.5 * sy, -thickness])
            high[:2] = (0.5 * sx, 0.5 * sy)
        return np.stack([low, high])
