"""Measuring a reconstruction: distances between picked points, and Ding's cube check.

Ding et al. (Sec. 4.2, Fig. 11, Table 2) pick the vertices A–G of the micro-cube in the
depth image, compute their 3-D coordinates with eq. 14 and compare the distances between
them with the true 47.0 µm edge. This module does the same for any pixel picks, in two ways:

* ``snap="pixel"`` — the paper's way: a vertex's depth is the median depth of a small
  window at the picked pixel;
* ``snap="plane"`` — a metrologist's way: the depth comes from a robust plane fitted to the
  whole surface segment the pick lies on (pixels linked by depth steps below a jump
  threshold), so thousands of pixels average the depth noise away (physics.md §4).

:func:`measure_cube` finds the cube itself: the raised top face is segmented from the depth
map, its four sides are located to sub-pixel precision at mid-height and intersected into
the top corners A (top-left in the image), B (top-right), C (bottom-left), D (bottom-right);
E, F, G lie vertically below A, C, D on the ground plane. In a top view the bottom corners
are hidden under the top ones, so the vertical edges AE, CF, DG measure the height of the
top face above the ground at the corners, and EF, FG repeat AC, CD at the ground's depth.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np
from scipy import ndimage
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from skimage.filters import threshold_otsu
from skimage.restoration import estimate_sigma

from semrecon.core.errors import ConfigError, ShapeError
from semrecon.core.records import CentralCamera, Pose
from semrecon.geometry.backprojection import points_from_depth

__all__ = [
    "CUBE_EDGES",
    "CubeMeasurement",
    "PlaneFit",
    "edge_errors",
    "fit_parallel_plane",
    "fit_plane",
    "locate_pixel",
    "measure_cube",
    "measure_pairs",
    "pixel_ray",
    "surface_segments",
]

#: Ding's Table 2 edges: six in the image plane, three along the beam.
CUBE_EDGES = {"lateral": ("AB", "AC", "BD", "CD", "EF", "FG"), "vertical": ("AE", "CF", "DG")}


@dataclass(frozen=True)
class PlaneFit:
    """A plane ``normal · x = offset`` fitted to points (nm), with its RMS residual."""

    normal: np.ndarray
    offset: float
    rms_nm: float
    count: int

    def intersect(self, origin, direction) -> np.ndarray:
        """Point where the line ``origin + t·direction`` meets the plane."""
        origin = np.asarray(origin, dtype=np.float64)
        direction = np.asarray(direction, dtype=np.float64)
        denominator = float(self.normal @ direction)
        if abs(denominator) < 1e-12:
            raise ConfigError("the line runs parallel to the fitted plane.")
        return origin + (self.offset - float(self.normal @ origin)) / denominator * direction


def fit_plane(points, *, iterations: int = 10, threshold: float = 2.5,
              initial_normal=(0.0, 0.0, 1.0), along=None) -> PlaneFit:
    """Robust plane of points (N, 3): total least squares, or least squares along ``along``.

    It starts from the plane with normal ``initial_normal`` through the median point (so
    that a minority of outliers on one side — holes in a face — cannot tilt the start),
    then alternates rejecting points beyond ``threshold`` robust standard deviations
    (1.4826 × MAD of the residuals) and refitting the rest.

    ``along`` (a direction) says that the points' errors lie along it — a depth map's, along
    the line of sight: the plane is then the least-squares fit of that coordinate over the
    other two, the maximum-likelihood plane for such errors. Total least squares (the
    default, for errors in every direction) takes the direction of least spread as the
    normal, which turns into the plane when the depth noise exceeds the points' lateral
    spread (a 320×240 depth map with tens of µm of noise over a field of ~100 µm).
    """
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    points = points[np.all(np.isfinite(points), axis=1)]
    if len(points) < 3:
        raise ConfigError(f"a plane needs at least 3 points, got {len(points)}.")
    normal = np.asarray(initial_normal if along is None else along, dtype=np.float64)
    normal = normal / np.linalg.norm(normal)
    if along is not None:
        # Coordinates (p, q, w) with w along the errors: fit w = a p + b q + c.
        basis = np.linalg.svd(normal[None])[2]  # rows: normal, then two perpendiculars
        frame = np.stack([basis[1], basis[2], normal])
    offset = float(np.median(points @ normal))
    keep = np.ones(len(points), dtype=bool)
    for _ in range(iterations):
        residual = points @ normal - offset
        scale = 1.4826 * np.median(np.abs(residual[keep]))
        updated = np.abs(residual) <= threshold * max(scale, 1e-9)
        if updated.sum() < 3:
            break
        keep = updated
        chosen = points[keep]
        centre = chosen.mean(axis=0)
        if along is None:
            _, _, vt = np.linalg.svd(chosen - centre, full_matrices=False)
            fitted = vt[-1] / np.linalg.norm(vt[-1])
        else:
            local = (chosen - centre) @ frame.T
            (a, b), *_ = np.linalg.lstsq(local[:, :2], local[:, 2], rcond=None)
            fitted = frame.T @ np.array([-a, -b, 1.0])
            fitted /= np.linalg.norm(fitted)
        normal = fitted if fitted @ normal >= 0 else -fitted
        previous, offset = offset, float(normal @ centre)
        if abs(offset - previous) < 1e-6 * max(abs(offset), 1.0):
            break
    residual = points[keep] @ normal - offset
    return PlaneFit(normal, offset, float(np.sqrt(np.mean(residual**2))), int(keep.sum()))


def fit_parallel_plane(points, normal, *, iterations: int = 10, threshold: float = 2.5
                       ) -> PlaneFit:
    """Robust plane with a given normal: the offset is the mean of ``normal · p`` after
    rejecting points beyond ``threshold`` robust standard deviations (start: the median)."""
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    points = points[np.all(np.isfinite(points), axis=1)]
    if len(points) < 3:
        raise ConfigError(f"a plane needs at least 3 points, got {len(points)}.")
    normal = np.asarray(normal, dtype=np.float64) / np.linalg.norm(normal)
    heights = points @ normal
    offset = float(np.median(heights))
    keep = np.ones(len(points), dtype=bool)
    for _ in range(iterations):
        scale = 1.4826 * np.median(np.abs(heights[keep] - offset))
        updated = np.abs(heights - offset) <= threshold * max(scale, 1e-9)
        if updated.sum() < 3 or np.array_equal(updated, keep):
            break
        keep = updated
        offset = float(heights[keep].mean())
    residual = heights[keep] - offset
    return PlaneFit(normal, offset, float(np.sqrt(np.mean(residual**2))), int(keep.sum()))


def pixel_ray(camera: CentralCamera, pixel_uv, pose: Pose | None = None
              ) -> tuple[np.ndarray, np.ndarray]:
    """Origin (the pivot) and direction (Z-normalised, z_c = 1) of a pixel's ray.

    In the camera frame unless ``pose`` is given, then in {W}.
    """
    u, v = (float(c) for c in pixel_uv)
    cu, cv = camera.principal_point_px
    direction = np.array([(u - cu) / camera.focal_px, (v - cv) / camera.focal_px, 1.0])
    origin = np.zeros(3)
    if pose is not None:
        origin = pose.translation_nm.copy()
        direction = pose.rotation @ direction
    return origin, direction


def surface_segments(depth_nm: np.ndarray, *, max_jump_nm: float) -> np.ndarray:
    """Label the pixels linked to a 4-neighbour by a depth step ≤ ``max_jump_nm``.

    Returns
    -------
    ndarray of int, shape (H, W)
        Segment label (0, 1, …, largest first), −1 where the depth is unknown.
    """
    depth = np.asarray(depth_nm, dtype=np.float64)
    height, width = depth.shape
    valid = np.isfinite(depth)
    index = np.arange(height * width).reshape(height, width)
    rows, cols = [], []
    for a, b, da, db in ((index[:, :-1], index[:, 1:], depth[:, :-1], depth[:, 1:]),
                         (index[:-1, :], index[1:, :], depth[:-1, :], depth[1:, :])):
        with np.errstate(invalid="ignore"):
            linked = np.isfinite(da) & np.isfinite(db) & (np.abs(da - db) <= max_jump_nm)
        rows.append(a[linked])
        cols.append(b[linked])
    rows, cols = np.concatenate(rows), np.concatenate(cols)
    graph = coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(height * width,) * 2)
    _, labels = connected_components(graph, directed=False)
    labels = labels.reshape(height, width)
    labels[~valid] = -1
    # Renumber by size, largest first.
    found, counts = np.unique(labels[valid], return_counts=True)
    order = found[np.argsort(-counts, kind="stable")]
    renumber = np.full(labels.max() + 2, -1)
    renumber[order] = np.arange(len(order))
    return np.where(valid, renumber[labels], -1)


def _window(array: np.ndarray, pixel_rc, half: int) -> np.ndarray:
    r, c = pixel_rc
    return array[max(r - half, 0): r + half + 1, max(c - half, 0): c + half + 1]


def locate_pixel(
    depth_nm: np.ndarray,
    camera: CentralCamera,
    pixel_uv,
    *,
    pose: Pose | None = None,
    snap: str = "plane",
    window_px: int = 5,
    labels: np.ndarray | None = None,
    max_jump_nm: float | None = None,
    radius_px: float | None = None,
) -> tuple[np.ndarray, dict]:
    """3-D point (nm) of a pixel pick in a depth map.

    Parameters
    ----------
    depth_nm : ndarray, shape (H, W)
        Z from the pivot along the optical axis (nm), NaN where unknown.
    camera : CentralCamera
    pixel_uv : (float, float)
        The pick (u = column, v = row; sub-pixel allowed).
    pose : Pose, optional
        Return the point in {W} (else the camera frame).
    snap : {"plane", "pixel"}
        Depth from a robust plane over the pick's surface segment, or the median of a
        ``window_px`` window (Ding's way).
    labels : ndarray, optional
        Precomputed :func:`surface_segments` labels.
    max_jump_nm : float, optional
        Segmentation threshold when ``labels`` is not given (default: 5 % of the depth
        range of the map, at least 2 µm).
    radius_px : float, optional
        Fit the plane only to segment pixels within this distance of the pick.

    Returns
    -------
    point : ndarray, shape (3,)
    info : dict
        ``depth_nm`` used, and for planes ``plane_rms_nm`` and ``plane_points``.
    """
    depth = np.asarray(depth_nm, dtype=np.float64)
    if depth.shape != (camera.height, camera.width):
        raise ShapeError(f"depth map is {depth.shape[1]}×{depth.shape[0]} px but the camera "
                         f"is {camera.width}×{camera.height} px.")
    u, v = (float(c) for c in pixel_uv)
    rc = (round(v), round(u))
    if not (0 <= rc[0] < depth.shape[0] and 0 <= rc[1] < depth.shape[1]):
        raise ConfigError(f"pick ({u:g}, {v:g}) lies outside the {depth.shape[1]}×"
                          f"{depth.shape[0]} px depth map.")
    origin, direction = pixel_ray(camera, (u, v))
    half = window_px // 2
    if snap == "pixel":
        values = _window(depth, rc, half)
        values = values[np.isfinite(values)]
        if not values.size:
            raise ConfigError(f"no depth within {window_px} px of the pick ({u:g}, {v:g}).")
        z = float(np.median(values))
        point, info = origin + z * direction, {"depth_nm": z}
    elif snap == "plane":
        if labels is None:
            finite = depth[np.isfinite(depth)]
            span = float(np.ptp(finite)) if finite.size else 0.0
            jump = max_jump_nm if max_jump_nm is not None else max(0.05 * span, 2000.0)
            labels = surface_segments(depth, max_jump_nm=jump)
        around = _window(labels, rc, half)
        around = around[around >= 0]
        if not around.size:
            raise ConfigError(f"no surface within {window_px} px of the pick ({u:g}, {v:g}).")
        label = int(np.bincount(around).argmax())
        member = labels == label
        if radius_px is not None:
            rr, cc = np.ogrid[0:depth.shape[0], 0:depth.shape[1]]
            member &= (rr - v) ** 2 + (cc - u) ** 2 <= radius_px**2
        cloud = points_from_depth(np.where(member, depth, np.nan), camera)
        plane = fit_plane(cloud[member])
        point = plane.intersect(origin, direction)
        info = {"depth_nm": float(point[2]), "plane_rms_nm": plane.rms_nm,
                "plane_points": plane.count}
    else:
        raise ConfigError(f"snap must be 'plane' or 'pixel', got {snap!r}.")
    if pose is not None:
        point = pose.apply(point[None])[0]
    return point, info


def measure_pairs(points: dict[str, np.ndarray], pairs) -> dict[str, float]:
    """Distances (nm) between named points; ``pairs`` like ``["AB", "A-C", ("A", "D")]``.

    A string of two one-letter names needs no dash; the result is keyed by the pair as
    written (tuples as ``"AD"`` or ``"NAME-OTHER"``).
    """
    lengths = {}
    for pair in pairs:
        first, second = (pair[0], pair[1:]) if isinstance(pair, str) else pair
        if isinstance(pair, str) and "-" in pair:
            first, second = pair.split("-", 1)
        for name in (first, second):
            if name not in points:
                raise ConfigError(f"pair {pair!r} names the point {name!r}, which was not "
                                  f"picked (picked: {', '.join(sorted(points))}).")
        key = pair if isinstance(pair, str) else (
            f"{first}{second}" if len(first) == len(second) == 1 else f"{first}-{second}")
        lengths[key] = float(np.linalg.norm(np.asarray(points[first], float)
                                            - np.asarray(points[second], float)))
    return lengths


def edge_errors(lengths: dict[str, float], true_length_nm: float,
                groups: dict[str, tuple[str, ...]] | None = None) -> dict:
    """Per-edge relative errors (%) and, per group and overall, mean / min / max.

    Errors are |measured − true| / true × 100 (Ding's Table 2 convention); the signed mean
    is reported beside them as ``mean_signed_pct``.
    """
    if not (np.isfinite(true_length_nm) and true_length_nm > 0):
        raise ConfigError(f"the true length must be positive, got {true_length_nm!r}.")
    groups = {"all": tuple(lengths)} if groups is None else {**groups, "all": tuple(
        name for group in groups.values() for name in group)}
    per_edge = {name: 100.0 * (length - true_length_nm) / true_length_nm
                for name, length in lengths.items()}
    summary = {}
    for group, names in groups.items():
        present = [per_edge[n] for n in names if n in per_edge]
        if not present:
            continue
        absolute = np.abs(present)
        summary[group] = {"mean_pct": float(absolute.mean()), "min_pct": float(absolute.min()),
                          "max_pct": float(absolute.max()),
                          "mean_signed_pct": float(np.mean(present)),
                          "mean_length_nm": float(np.mean([lengths[n] for n in names
                                                            if n in lengths]))}
    return {"signed_pct": per_edge, "groups": summary}


# --------------------------------------------------------------------- the cube check


@dataclass(frozen=True)
class CubeMeasurement:
    """The outcome of :func:`measure_cube`.

    Attributes
    ----------
    vertices_nm : dict
        A–G in the output frame ({W} with a pose, else the camera frame).
    pixels_uv : dict
        Image position of every vertex (E, F, G at their top partners' positions).
    lengths_nm : dict
        The nine edges of :data:`CUBE_EDGES`.
    errors : dict or None
        :func:`edge_errors` against ``true_edge_nm``.
    details : dict
        Plane fits, the mid-height used, side-fit residuals.
    """

    vertices_nm: dict
    pixels_uv: dict
    lengths_nm: dict
    errors: dict | None
    details: dict = field(default_factory=dict)


def _fill_nan(depth: np.ndarray) -> np.ndarray:
    """Replace NaN by the nearest finite value (for smoothing and segmentation only)."""
    finite = np.isfinite(depth)
    if finite.all():
        return depth.copy()
    _, (rows, cols) = ndimage.distance_transform_edt(~finite, return_indices=True)
    return depth[rows, cols]


def _line_fit(points: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """Robust total-least-squares line (centre, unit direction) and RMS distance (px)."""
    keep = np.ones(len(points), dtype=bool)
    for _ in range(6):
        centre = points[keep].mean(axis=0)
        _, _, vt = np.linalg.svd(points[keep] - centre, full_matrices=False)
        direction = vt[0]
        normal = np.array([-direction[1], direction[0]])
        distance = (points - centre) @ normal
        scale = 1.4826 * np.median(np.abs(distance[keep]))
        updated = np.abs(distance) <= 3.0 * max(scale, 1e-3)
        if updated.sum() < 2 or np.array_equal(updated, keep):
            break
        keep = updated
    rms = float(np.sqrt(np.mean(((points[keep] - centre) @ normal) ** 2)))
    return centre, direction, rms


def _intersect_lines(first, second) -> np.ndarray:
    (c1, d1), (c2, d2) = first, second
    matrix = np.array([d1, -d2]).T
    t = np.linalg.solve(matrix, c2 - c1)
    return c1 + t[0] * d1


def _side_points(height_map, start, end, outward, level, reach_px=8.0):
    """Sub-pixel mid-height crossings along a side, probing along its outward normal."""
    length = float(np.linalg.norm(end - start))
    samples = np.linspace(0.15, 0.85, max(int(0.7 * length), 8))
    offsets = np.arange(-reach_px, reach_px + 1e-9, 0.25)
    bases = start[None] + samples[:, None] * (end - start)[None]
    probes = bases[:, None, :] + offsets[None, :, None] * outward[None, None, :]
    values = ndimage.map_coordinates(height_map, [probes[..., 1], probes[..., 0]], order=1,
                                     mode="nearest")
    found = []
    for base_index in range(len(samples)):
        above = values[base_index] >= level
        # last sample inside (above) followed by one outside, walking outwards
        change = np.nonzero(above[:-1] & ~above[1:])[0]
        if not change.size:
            continue
        i = change[-1]
        a, b = values[base_index, i], values[base_index, i + 1]
        t = (a - level) / (a - b) if a != b else 0.5
        found.append(probes[base_index, i] + t * (probes[base_index, i + 1]
                                                  - probes[base_index, i]))
    return np.array(found)


def _canonical_lines(lines: np.ndarray) -> np.ndarray:
    """Hough lines (ρ, θ) as (ρ, θ) with θ ∈ [−π/4, 3π/4) (each line counted once)."""
    rho, theta = lines[:, 0].astype(np.float64), lines[:, 1].astype(np.float64)
    flip = theta >= 0.75 * np.pi
    theta = np.where(flip, theta - np.pi, theta)
    rho = np.where(flip, -rho, rho)
    return np.stack([rho, theta], axis=1)


def _outline_from_image(image: np.ndarray, *, min_separation_px: float = 20.0) -> np.ndarray:
    """Rough corners (4, 2) of the brightest square outline: SE edge brightening.

    The thin bright lines (white top-hat of the lightly smoothed image) vote in a Hough
    transform; the strongest line and the strongest one parallel to it at least
    ``min_separation_px`` away, and the same for the perpendicular direction, bound the top
    face.
    """
    smooth = cv2.GaussianBlur(np.asarray(image, dtype=np.float32), (0, 0), 0.8)
    tophat = cv2.morphologyEx(smooth, cv2.MORPH_TOPHAT, np.ones((7, 7), np.uint8))
    median = float(np.median(tophat))
    spread = 1.4826 * float(np.median(np.abs(tophat - median)))
    ridges = (tophat > median + 6.0 * max(spread, 1e-6)).astype(np.uint8) * 255
    found = cv2.HoughLines(ridges, 1, np.pi / 720, 30)
    if found is None or len(found) < 4:
        raise ConfigError("no bright square outline found in the reference image.")
    lines = _canonical_lines(found[:, 0, :])
    chosen = []
    base_theta = lines[0, 1]
    for family_theta in (base_theta, base_theta + 0.5 * np.pi):
        offset = np.abs((lines[:, 1] - family_theta + 0.5 * np.pi) % np.pi - 0.5 * np.pi)
        family = lines[offset < np.radians(8.0)]
        if not len(family):
            raise ConfigError("the outline in the reference image has no perpendicular sides.")
        aligned = np.cos(family[:, 1] - family_theta) >= 0
        rho = np.where(aligned, family[:, 0], -family[:, 0])
        first = 0
        second = next((i for i in range(1, len(family))
                       if abs(rho[i] - rho[first]) >= min_separation_px), None)
        if second is None:
            raise ConfigError("the outline in the reference image has only one side in one "
                              "direction.")
        chosen += [family[first], family[second]]
    normals = [(np.array([np.cos(t), np.sin(t)]), r) for r, t in chosen]
    corners = []
    for i in (0, 1):
        for j in (2, 3):
            matrix = np.array([normals[i][0], normals[j][0]])
            corners.append(np.linalg.solve(matrix, [normals[i][1], normals[j][1]]))
    corners = np.array(corners)
    centre = corners.mean(axis=0)
    order = np.argsort(np.arctan2(corners[:, 1] - centre[1], corners[:, 0] - centre[0]))
    return corners[order]


def _edge_points(image_smooth, start, end, outward, noise, reach_px=5.0):
    """Sub-pixel edge positions along a side of a raised face in an SE image.

    Each profile along the outward normal runs from the face (inner plateau) to the ground
    (outer plateau). Where the edge-brightening line stands out of both plateaus, the edge
    is its peak (parabola through the brightest sample and its neighbours); where the line
    is missing (a side facing away from the detector) it is the crossing of the level
    halfway between the plateaus.
    """
    length = float(np.linalg.norm(end - start))
    samples = np.linspace(0.1, 0.9, max(int(0.8 * length), 8))
    offsets = np.arange(-reach_px, reach_px + 1e-9, 0.25)
    bases = start[None] + samples[:, None] * (end - start)[None]
    probes = bases[:, None, :] + offsets[None, :, None] * outward[None, None, :]
    values = ndimage.map_coordinates(image_smooth, [probes[..., 1], probes[..., 0]], order=1,
                                     mode="nearest")
    inner = np.median(values[:, :4], axis=1)
    ground = np.median(values[:, -4:], axis=1)
    found = []
    for index in range(len(samples)):
        profile = values[index]
        peak = int(np.argmax(profile))
        line = profile[peak] - max(inner[index], ground[index]) > 5.0 * noise
        if line and 0 < peak < len(profile) - 1:
            a, b, c = profile[peak - 1], profile[peak], profile[peak + 1]
            curvature = a - 2.0 * b + c
            shift = 0.5 * (a - c) / curvature if curvature < 0 else 0.0
            position = offsets[peak] + float(np.clip(shift, -1.0, 1.0)) * 0.25
            found.append(bases[index] + position * outward)
            continue
        if abs(inner[index] - ground[index]) < 5.0 * noise:
            continue  # neither a line nor a step: no edge here
        level = 0.5 * (inner[index] + ground[index])
        above = (profile >= level) if inner[index] > ground[index] else (profile <= level)
        change = np.nonzero(above[:-1] & ~above[1:])[0]
        if not change.size:
            continue
        i = change[-1]
        a, b = profile[i], profile[i + 1]
        t = (a - level) / (a - b) if a != b else 0.5
        found.append(probes[index, i] + t * (probes[index, i + 1] - probes[index, i]))
    return np.array(found)


def _fit_sides(rough: np.ndarray, find_points, failure: str):
    """Fit a line to each side of a rough quadrilateral and intersect neighbouring sides.

    ``find_points(start, end, outward)`` returns the sub-pixel crossings found along one
    side, shape (K, 2) px; ``failure`` (with ``{i}`` for the side) is the error raised when a
    side has fewer than four. Returns the refined corners (4, 2) px and each side's RMS
    residual (px).
    """
    centroid = rough.mean(axis=0)
    lines, side_rms = [], []
    for i in range(4):
        start, end = rough[i], rough[(i + 1) % 4]
        tangent = (end - start) / np.linalg.norm(end - start)
        outward = np.array([tangent[1], -tangent[0]])
        if outward @ (0.5 * (start + end) - centroid) < 0:
            outward = -outward
        found = find_points(start, end, outward)
        if len(found) < 4:
            raise ConfigError(failure.format(i=i))
        centre, direction, rms = _line_fit(found)
        lines.append((centre, direction))
        side_rms.append(rms)
    corners = np.array([_intersect_lines(lines[i - 1], lines[i]) for i in range(4)])
    return corners, side_rms


def _outline_sides_image(image: np.ndarray):
    """Corners of the top face from the bright edge line, each side fitted to sub-pixel."""
    rough = _outline_from_image(image)
    smooth = cv2.GaussianBlur(image, (0, 0), 0.7)
    noise = float(estimate_sigma(np.asarray(image, dtype=np.float64)))
    corners, side_rms = _fit_sides(
        rough, lambda start, end, outward: _edge_points(smooth, start, end, outward, noise),
        "side {i} of the outline could not be located in the image.")
    return corners, side_rms, "image edge"


def _outline_sides_depth(depth: np.ndarray, margin_px: int):
    """Corners of the raised face from the mid-height crossing of the depth map."""
    finite = np.isfinite(depth)
    height_map = -ndimage.median_filter(_fill_nan(depth), size=7, mode="nearest")
    level = float(threshold_otsu(height_map[finite]))
    labels, count = ndimage.label(height_map > level)
    if count == 0:
        raise ConfigError("no raised face found in the depth map.")
    sizes = ndimage.sum(np.ones_like(labels), labels, index=np.arange(1, count + 1))
    footprint = ndimage.binary_fill_holes(labels == 1 + int(np.argmax(sizes)))
    contours, _ = cv2.findContours(footprint.astype(np.uint8), cv2.RETR_EXTERNAL,
                                   cv2.CHAIN_APPROX_NONE)
    contour = max(contours, key=cv2.contourArea).reshape(-1, 2).astype(np.float64)
    rough = cv2.boxPoints(cv2.minAreaRect(contour.astype(np.float32))).astype(np.float64)
    inner = ndimage.binary_erosion(footprint, iterations=margin_px)
    ring = ndimage.binary_dilation(footprint, iterations=6 * margin_px) & ~ \
        ndimage.binary_dilation(footprint, iterations=margin_px) & finite
    if inner.sum() < 10 or ring.sum() < 10:
        raise ConfigError("the raised face is too small (or too close to the border) to "
                          "measure.")
    mid = 0.5 * (np.median(height_map[inner]) + np.median(height_map[ring]))
    corners, side_rms = _fit_sides(
        rough, lambda start, end, outward: _side_points(height_map, start, end, outward, mid),
        "side {i} of the raised face could not be located.")
    return corners, side_rms, "depth mid-height"


def measure_cube(
    depth_nm: np.ndarray,
    camera: CentralCamera,
    *,
    pose: Pose | None = None,
    true_edge_nm: float | None = None,
    snap: str = "plane",
    image: np.ndarray | None = None,
    parallel_faces: bool = True,
    ring_px: tuple[int, int | None] = (8, None),
    pick_offset_px: float = 4.0,
    max_ground_tilt_deg: float = 20.0,
    face_margin_px: int = 6,
) -> CubeMeasurement:
    """Find the raised square top face of a cube in a depth map and measure its edges.

    Parameters
    ----------
    depth_nm : ndarray, shape (H, W)
        Z from the pivot (nm); NaN where unknown.
    camera : CentralCamera
    pose : Pose, optional
        Reference view's pose: vertices in {W} and "vertical" = {W}'s z (else the optical
        axis).
    true_edge_nm : float, optional
        For the error table.
    snap : {"plane", "pixel"}
        Vertex depths from robust plane fits over the top face and over a ring of ground
        around the cube, or (Ding's way) from the median depth of a 5×5 window picked
        ``pick_offset_px`` inside each top corner and outside it on the ground.
    image : ndarray, shape (H, W), optional
        The reference SE image, pixel-aligned with the depth: the top face's outline is then
        found on its bright edge (SE edge brightening) — sharper than any depth edge.
        Without it the outline is the mid-height crossing of the depth map. With it, the
        top face's plane also leaves out what the image shows as holes (darker than the
        face) and edge lines (brighter), grown by ``face_margin_px``.
    parallel_faces : bool
        Fit the top face parallel to the ground (the step-height convention of ISO 5436-1:
        the ground's normal is known from far more pixels than the small face's tilt).
    ring_px : (int, int or None)
        Inner and outer distance (px) of the ground used for the ground plane from the top
        face's outline (None: all the ground beyond the inner distance).
    max_ground_tilt_deg : float
        A ground plane tilted more than this from the vertical of the view is refused: the
        depth map is then too noisy (or too incomplete) to measure the cube on.
    face_margin_px : int
        Distance kept from holes and edge lines on the top face (px): depth estimates
        aggregate over a few pixels and would mix the hole floors in.
    """
    depth = np.asarray(depth_nm, dtype=np.float64)
    if depth.shape != (camera.height, camera.width):
        raise ShapeError(f"depth map is {depth.shape[1]}×{depth.shape[0]} px but the camera "
                         f"is {camera.width}×{camera.height} px.")
    if snap not in ("plane", "pixel"):
        raise ConfigError(f"snap must be 'plane' or 'pixel', got {snap!r}.")
    finite = np.isfinite(depth)
    if finite.mean() < 0.2:
        raise ConfigError(f"only {100 * finite.mean():.0f} % of the depth map is known; "
                          "too little to find a cube.")
    if image is not None:
        if np.asarray(image).shape != depth.shape:
            raise ShapeError(f"the reference image is {np.asarray(image).shape[::-1]} px but "
                             f"the depth map {depth.shape[::-1]} px.")
        corners, side_rms, source = _outline_sides_image(np.asarray(image, np.float32))
    else:
        corners, side_rms, source = _outline_sides_depth(depth, ring_px[0])
    sums, differences = corners.sum(axis=1), corners[:, 0] - corners[:, 1]
    order = {"A": int(np.argmin(sums)), "D": int(np.argmax(sums)),
             "B": int(np.argmax(differences)), "C": int(np.argmin(differences))}
    if len(set(order.values())) != 4:
        raise ConfigError("the raised face is not a quadrilateral the corners A–D can be "
                          "named on.")
    pixels = {name: corners[index] for name, index in order.items()}
    centroid = corners.mean(axis=0)
    footprint = np.zeros(depth.shape, np.uint8)
    cv2.fillPoly(footprint, [np.round(corners[np.argsort(np.arctan2(
        corners[:, 1] - centroid[1], corners[:, 0] - centroid[0]))]).astype(np.int32)], 1)
    footprint = footprint.astype(bool)
    inner = ndimage.binary_erosion(footprint, iterations=ring_px[0]) & finite
    near = ndimage.binary_dilation(footprint, iterations=ring_px[0])
    outer_ring = ~near & finite
    if ring_px[1] is not None:
        outer_ring &= ndimage.binary_dilation(footprint, iterations=ring_px[1])
    if inner.sum() < 10 or outer_ring.sum() < 10:
        raise ConfigError("the raised face is too small (or too close to the border) to "
                          "measure.")

    if image is not None:
        smooth = cv2.GaussianBlur(np.asarray(image, np.float32), (0, 0), 1.0)
        face = smooth[inner]
        centre = float(np.median(face))
        spread = 1.4826 * float(np.median(np.abs(face - centre)))
        odd = (np.abs(smooth - centre) > 3.0 * max(spread, 1e-6)) & footprint
        inner &= ~ndimage.binary_dilation(odd, iterations=face_margin_px)
        if inner.sum() < 10:
            raise ConfigError("no plain part of the top face is left to fit a plane to.")
    cloud = points_from_depth(depth, camera)
    # A depth map's errors lie along the line of sight (the camera's z; the rays are within
    # a fraction of a degree of it at SEM magnifications).
    line_of_sight = np.array([0.0, 0.0, 1.0])
    ground_plane = fit_plane(cloud[outer_ring], along=line_of_sight)
    vertical = np.array([0.0, 0.0, 1.0])
    if pose is not None:
        vertical = pose.rotation.T @ np.array([0.0, 0.0, 1.0])  # {W} z in the camera frame
    tilt = float(np.degrees(np.arccos(min(1.0, abs(float(ground_plane.normal @ vertical))))))
    if tilt > max_ground_tilt_deg:
        raise ConfigError(f"the ground plane fitted to the depth map is tilted by {tilt:.0f}° "
                          f"(more than {max_ground_tilt_deg:g}°): the depth map is too noisy "
                          "or incomplete to measure the cube on.")
    top_plane = (fit_parallel_plane(cloud[inner], ground_plane.normal) if parallel_faces
                 else fit_plane(cloud[inner], along=line_of_sight))
    vertices = {}
    window = 2
    for name in "ABCD":
        origin, direction = pixel_ray(camera, pixels[name])
        if snap == "plane":
            vertices[name] = top_plane.intersect(origin, direction)
        else:
            inward = centroid - pixels[name]
            inward /= np.linalg.norm(inward)
            pick = np.round(pixels[name] + pick_offset_px * inward).astype(int)
            values = _window(depth, (pick[1], pick[0]), window)
            values = values[np.isfinite(values)]
            if not values.size:
                raise ConfigError(f"no depth inside corner {name}.")
            vertices[name] = origin + float(np.median(values)) * direction
    for top, bottom in (("A", "E"), ("C", "F"), ("D", "G")):
        if snap == "plane":
            vertices[bottom] = ground_plane.intersect(vertices[top], vertical)
        else:
            outward = pixels[top] - centroid
            outward /= np.linalg.norm(outward)
            pick = np.round(pixels[top] + (pick_offset_px + 2) * outward).astype(int)
            values = _window(depth, (pick[1], pick[0]), window)
            values = values[np.isfinite(values)]
            if not values.size:
                raise ConfigError(f"no ground depth outside corner {top}.")
            # Drop the top vertex along the vertical to the picked ground depth.
            z = float(np.median(values))
            t = (z - vertices[top][2]) / vertical[2]
            vertices[bottom] = vertices[top] + t * vertical
        pixels[bottom] = pixels[top]
    pairs = CUBE_EDGES["lateral"] + CUBE_EDGES["vertical"]
    lengths = measure_pairs(vertices, pairs)
    if pose is not None:
        vertices = {name: pose.apply(point[None])[0] for name, point in vertices.items()}
    errors = None if true_edge_nm is None else edge_errors(lengths, true_edge_nm, CUBE_EDGES)
    details = {
        "snap": snap, "outline": source, "parallel_faces": parallel_faces,
        "ground_tilt_deg": tilt,
        "top_plane_rms_nm": top_plane.rms_nm, "top_plane_points": top_plane.count,
        "ground_plane_rms_nm": ground_plane.rms_nm, "ground_plane_points": ground_plane.count,
        "side_fit_rms_px": side_rms,
        "top_height_above_ground_nm": float(-(np.median(depth[inner & finite])
                                              - np.median(depth[outer_ring]))),
    }
    return CubeMeasurement({k: np.asarray(v) for k, v in vertices.items()},
                           {k: np.asarray(v) for k, v in pixels.items()}, lengths, errors,
                           details)
