"""Registration of a real tilt (or rotation) series: find the anchor in every frame.

A non-eucentric stage moves the specimen in the image as it tilts. Poses from the tilt
angles (eq. 5, ``rotation_series_pose``) turn the camera about an axis through the
anchor, the origin of {W}; eq. 9 then needs, per frame, the pixel (u₀, v₀) where that
anchor appears. "Registered" here means exactly that: every frame's ``anchor_px`` is the
anchor's measured position, and an anchor-centred crop (:func:`registered_boxes`) puts it
at the same pixel of every image (up to the sub-pixel part, which ``anchor_px`` keeps).
The foreshortening a tilt causes is *not* removed — it is what the poses explain.

Two ways to find the anchor:

``"template"``
    Track a surface point with :func:`semrecon.tracking.track_series`, outward
    from a reference frame. Right for an anchor that is a surface feature (a tip apex).
``"circle"``
    For a round specimen (a pollen grain, a bead) whose anchor is its *centre*: a surface
    feature would shift by parallax (R·ΔT: ~20 px per 3° for a 25 µm grain at 56 nm/px),
    but under the affine projection the centre of a sphere projects to the centre of its
    outline. Found per frame by a Hough circle on a 4× reduced image, refined by a robust
    least-squares circle (Kåsa) through the outline's edge on 720 radial profiles: on each,
    the outermost edge at least half as strong as the profile's strongest within ±20 % of
    the radius. Edges are local, so the fit does not depend on what else the field holds:
    on the pollen series it gives the same centre in a full frame and in a 1200 px crop of
    it to 0.05 px, where the boundary of the textured region (local standard deviation
    above Otsu's level, the first version) moved by up to 12.8 px and took the debris field
    above the grain in (``docs/preprocessing.md``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import cv2
import numpy as np
from scipy import ndimage

from semrecon.core.errors import ConfigError, SemreconError, ShapeError
from semrecon.preprocess.crop import anchor_centred_box
from semrecon.tracking import TrackingConfig, track_series

__all__ = [
    "REGISTRATION_METHODS",
    "CircleFit",
    "Registration",
    "RegistrationError",
    "drift_table",
    "fit_round_outline",
    "register_series",
    "registered_boxes",
]

REGISTRATION_METHODS = ("template", "circle")


class RegistrationError(SemreconError, ValueError):
    """The anchor could not be found in a frame of the series."""


@dataclass(frozen=True)
class CircleFit:
    """A circle fitted to a round specimen's outline.

    Attributes
    ----------
    centre_uv : (float, float)
        Centre (px).
    radius_px : float
    rms_px : float
        RMS distance of the outline points used from the circle.
    points : int
        Outline points used (one per radial profile at most).
    coverage : float
        Fraction of the circumference (5° sectors) that has outline points.
    """

    centre_uv: tuple[float, float]
    radius_px: float
    rms_px: float
    points: int
    coverage: float


@dataclass(frozen=True)
class Registration:
    """Where the anchor is in every frame of a series.

    Attributes
    ----------
    anchors_px : ndarray, shape (N, 2)
        (u, v) of the anchor per frame.
    confidence : ndarray, shape (N,)
        Template ZNCC (``"template"``) or circle coverage (``"circle"``) per frame.
    method : str
    reference : int
        The frame the search started from.
    details : list of dict
        Per-frame diagnostics (JSON-ready).
    """

    anchors_px: np.ndarray
    confidence: np.ndarray
    method: str
    reference: int
    details: list[dict]


def _kasa_circle(x: np.ndarray, y: np.ndarray) -> tuple[float, float, float]:
    """Algebraic least-squares circle (Kåsa 1976): x² + y² = a x + b y + c."""
    design = np.stack([x, y, np.ones_like(x)], axis=1)
    (a, b, c), *_ = np.linalg.lstsq(design, x * x + y * y, rcond=None)
    cx, cy = a / 2.0, b / 2.0
    return float(cx), float(cy), float(np.sqrt(max(c + cx * cx + cy * cy, 0.0)))


#: Radial profiles of the outline fit, how far they reach (fraction of the radius) and the
#: smoothing they are read on (px).
OUTLINE_RAYS = 720
OUTLINE_REACH = 0.2
OUTLINE_SMOOTH_PX = 2.0


def _outline_points(smooth: np.ndarray, centre, radius: float) -> np.ndarray:
    """(M, 2) outline points: on each radial profile the outermost strong edge.

    An edge is a peak of |d I / d r| at least half the profile's strongest (either sign: a
    bright grain on a dark substrate or the reverse), sub-pixel by a parabola through the
    peak; samples outside the image count as no edge.
    """
    angles = np.linspace(0.0, 2.0 * np.pi, OUTLINE_RAYS, endpoint=False)
    radii = np.arange((1 - OUTLINE_REACH) * radius, (1 + OUTLINE_REACH) * radius, 0.5)
    u = centre[0] + np.cos(angles)[:, None] * radii[None]
    v = centre[1] + np.sin(angles)[:, None] * radii[None]
    height, width = smooth.shape
    inside = (u >= 0) & (u <= width - 1) & (v >= 0) & (v <= height - 1)
    profiles = ndimage.map_coordinates(smooth, [v, u], order=1, mode="nearest")
    strength = np.abs(np.gradient(profiles, axis=1)) * inside
    points = []
    for ray in range(OUTLINE_RAYS):
        line = strength[ray]
        strongest = line.max()
        if strongest <= 0:
            continue
        j = int(np.nonzero(line >= 0.5 * strongest)[0].max())
        while j > 0 and line[j - 1] > line[j]:  # inwards to that edge's peak
            j -= 1
        offset = 0.0
        if 0 < j < len(line) - 1:
            a, b, c = line[j - 1], line[j], line[j + 1]
            curvature = a - 2.0 * b + c
            offset = 0.5 * (a - c) / curvature if curvature < 0 else 0.0
        r = radii[j] + 0.5 * offset
        points.append((centre[0] + np.cos(angles[ray]) * r,
                       centre[1] + np.sin(angles[ray]) * r))
    return np.array(points).reshape(-1, 2)


def fit_round_outline(image, *, min_radius_fraction: float = 0.1,
                      max_radius_fraction: float = 0.5, frame: int | None = None) -> CircleFit:
    """Centre and radius of the largest round object in an SEM image.

    A Hough circle on a 4× reduced image gives the start; then, four times, the outline
    points on radial profiles about the current circle (:func:`_outline_points`) are fitted
    by a least-squares circle (Kåsa) that drops points more than 2.5 robust standard
    deviations (at least 1 px) off it.

    Parameters
    ----------
    image : array_like, shape (H, W)
    min_radius_fraction, max_radius_fraction : float
        Radius search range as fractions of the image's smaller side.

    Raises
    ------
    RegistrationError
        If no circle is found or too little of its outline is seen.
    """
    where = "image" if frame is None else f"frame {frame}"
    image = np.asarray(image, dtype=np.float32)
    if image.ndim != 2:
        raise ShapeError(f"{where}: expected a 2-D grey image, got shape {image.shape}.")
    if float(np.ptp(image)) < 1e-6:
        raise RegistrationError(f"{where}: the image is blank, there is no specimen to find.")
    factor = 4
    small = cv2.resize(image, (image.shape[1] // factor, image.shape[0] // factor),
                       interpolation=cv2.INTER_AREA)
    small8 = cv2.GaussianBlur(np.round(np.clip(small, 0, 1) * 255).astype(np.uint8), (0, 0), 2)
    side = min(small.shape)
    circles = cv2.HoughCircles(small8, cv2.HOUGH_GRADIENT, dp=1, minDist=side / 4,
                               param1=60, param2=30,
                               minRadius=int(min_radius_fraction * side),
                               maxRadius=int(max_radius_fraction * side))
    if circles is None:
        raise RegistrationError(f"{where}: no round specimen was found (Hough transform).")
    cx, cy, radius = (float(c) * factor for c in circles[0][0])
    smooth = ndimage.gaussian_filter(image.astype(np.float64), OUTLINE_SMOOTH_PX)
    for _ in range(4):
        points = _outline_points(smooth, (cx, cy), radius)
        if len(points) < 20:
            raise RegistrationError(f"{where}: the round specimen's outline was not found "
                                    "(fewer than 20 edge points about the Hough circle).")
        selected = np.ones(len(points), dtype=bool)
        for _ in range(5):
            cx, cy, radius = _kasa_circle(points[selected, 0], points[selected, 1])
            residual = np.hypot(points[:, 0] - cx, points[:, 1] - cy) - radius
            kept = residual[selected]
            scale = 1.4826 * float(np.median(np.abs(kept - np.median(kept))))
            selected = np.abs(residual) < 2.5 * max(scale, 1.0)
            if np.count_nonzero(selected) < 20:
                raise RegistrationError(f"{where}: the round specimen's outline was not "
                                        "found (fewer than 20 edge points agree on a circle).")
    residual = np.hypot(points[selected, 0] - cx, points[selected, 1] - cy) - radius
    angles = np.degrees(np.arctan2(points[selected, 1] - cy, points[selected, 0] - cx))
    coverage = len(np.unique(np.floor(angles / 5.0))) / 72.0
    return CircleFit((cx, cy), radius, float(np.sqrt(np.mean(residual ** 2))),
                     int(np.count_nonzero(selected)), float(coverage))


def register_series(
    stack,
    *,
    method: Literal["template", "circle"] = "template",
    anchor_px: tuple[float, float] | None = None,
    reference: int | None = None,
    tracking: TrackingConfig | None = None,
) -> Registration:
    """Find the anchor in every frame of a series.

    Parameters
    ----------
    stack : array (N, H, W)
        The images in series order (e.g. by tilt).
    method : {"template", "circle"}
        See the module notes.
    anchor_px : (float, float), optional
        ``"template"``: the anchor in the reference frame (required).
    reference : int, optional
        The frame to start from (default: the middle one, e.g. 0° tilt). Tracking runs
        from it outwards in both directions, so neighbours — the most alike — are matched.
    tracking : TrackingConfig, optional
        Options of the template tracker.
    """
    images = np.asarray(stack, dtype=np.float32)
    if images.ndim != 3 or len(images) == 0:
        raise ShapeError(f"the series must be a stack (N, H, W), got shape {images.shape}.")
    count = len(images)
    reference = count // 2 if reference is None else int(reference)
    if not 0 <= reference < count:
        raise ConfigError(f"reference frame must lie in 0…{count - 1}, got {reference}.")
    if method not in REGISTRATION_METHODS:
        raise ConfigError(f"registration method must be one of {REGISTRATION_METHODS}, got "
                          f"{method!r}.")
    anchors = np.zeros((count, 2))
    confidence = np.zeros(count)
    details: list[dict] = [{} for _ in range(count)]
    if method == "circle":
        for index in range(count):
            fit = fit_round_outline(images[index], frame=index)
            anchors[index] = fit.centre_uv
            confidence[index] = fit.coverage
            details[index] = {"radius_px": fit.radius_px, "rms_px": fit.rms_px,
                              "points": fit.points, "coverage": fit.coverage}
        return Registration(anchors, confidence, method, reference, details)
    if anchor_px is None:
        raise ConfigError("template registration needs the anchor's (u, v) in the reference "
                          "frame (anchor_px).")
    config = tracking or TrackingConfig()
    for order in (range(reference, count), range(reference, -1, -1)):
        indices = list(order)
        results = track_series(images[indices], anchor_px, config)
        for index, result in zip(indices, results, strict=True):
            anchors[index] = result.uv
            confidence[index] = result.confidence
            details[index] = {"confidence": result.confidence, "peak_ncc": result.peak_ncc,
                              "deformation": list(result.deformation),
                              "template_updated": result.template_updated}
    return Registration(anchors, confidence, method, reference, details)


def drift_table(anchors_px, pixel_size_nm: float, angles_deg=None) -> list[dict]:
    """Per-frame drift of the anchor: from the previous frame and from the first (px, µm)."""
    anchors = np.asarray(anchors_px, dtype=np.float64)
    rows = []
    for index, (u, v) in enumerate(anchors):
        step = anchors[index] - anchors[index - 1] if index else np.zeros(2)
        total = anchors[index] - anchors[0]
        rows.append({
            "frame": index,
            "angle_deg": None if angles_deg is None else float(angles_deg[index]),
            "u_px": float(u), "v_px": float(v),
            "step_du_px": float(step[0]), "step_dv_px": float(step[1]),
            "step_px": float(np.hypot(*step)),
            "step_um": float(np.hypot(*step) * pixel_size_nm / 1000.0),
            "total_px": float(np.hypot(*total)),
            "total_um": float(np.hypot(*total) * pixel_size_nm / 1000.0),
        })
    return rows


def registered_boxes(anchors_px, size: tuple[int, int],
                     image_size: tuple[int, int]) -> list[tuple[int, int, int, int]]:
    """One crop box per frame putting the anchor at the same pixel, all of ``size``."""
    return [anchor_centred_box(anchor, size, image_size, frame=index)
            for index, anchor in enumerate(np.asarray(anchors_px))]
