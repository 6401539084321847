"""The axis of a body that turns about itself, from its silhouette (tube, wire, fibre).

When the specimen is a body of revolution turning about (nearly) its own axis — NanoNeRF's
nanotube turns about f ≈ y with the tube along y — no surface point stays in view: the
texture round the tube streams across the image by r·Δθ per step (≈ 2.6 px per degree for
a 60 µm tube at 1000×), so a template that follows it walks off the anchor across the axis
(measured: 47 px in 40 steps). The silhouette, however, is the same at every angle: the
anchor on the axis lies midway between the outline's two edges. This module measures that
midline; the sensor (:mod:`semrecon.acquire.sensing`) takes the anchor's position *across*
the axis from it and its position *along* the axis — which a turn about the axis does not
change for any material point — from the template.

Only the edges beside the anchor, on the body's side of it and clear of its end, are used
(the broken end itself changes with the angle), each found column by column at the half-way
level between vacuum and body with linear sub-pixel interpolation, then fitted by a
straight line and evaluated at the anchor's column.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from semrecon.tracking.anchor import TrackingError

__all__ = ["AXIS_COLUMNS_PX", "AxisMidline", "body_side", "silhouette_midline"]

#: Columns beside the anchor the edges are measured in (px towards the body). They start
#: clear of the broken end (the nanotube's tilted, rough fracture and its chip reach ~50 px
#: along the tube at 1000×); measured on 20 views of the nanotube (default noise, 20-frame
#: averages) the midline's error from the true axis was 0.15 px RMS with (60, 240) against
#: 0.38 px with (40, 120).
AXIS_COLUMNS_PX = (60, 240)


@dataclass(frozen=True)
class AxisMidline:
    """The silhouette's two edges and their midline at one column.

    Attributes
    ----------
    v_mid_px : float
        Midline row at the requested column (px).
    v_top_px, v_bottom_px : float
        The upper and lower edge at that column (px).
    residual_px : float
        RMS residual of the two edge lines (px): large when the outline is not straight.
    columns : int
        Columns both edges were found in.
    """

    v_mid_px: float
    v_top_px: float
    v_bottom_px: float
    residual_px: float
    columns: int


def _level(image: np.ndarray) -> float:
    """Half-way between the vacuum (dark) and the body (bright) grey levels."""
    low, high = np.percentile(image, [5.0, 95.0])
    if not high - low > 1e-3:
        raise TrackingError("the silhouette has no contrast: the window is blank or uniform.")
    return float(0.5 * (low + high))


def body_side(image, anchor_px, *, reach_px: int = 60) -> int:
    """+1 when the body lies towards +u of the anchor (its broken end faces −u), else −1."""
    image = np.asarray(image, dtype=np.float32)
    u = round(float(anchor_px[0]))
    level = _level(image)
    right = image[:, u + 1:u + 1 + reach_px]
    left = image[:, max(u - reach_px, 0):u]
    fraction = [float(np.mean(part > level)) if part.size else 0.0 for part in (left, right)]
    return 1 if fraction[1] >= fraction[0] else -1


def _crossing(profile: np.ndarray, level: float, rising: bool) -> float | None:
    """Sub-pixel index of the first crossing of ``level`` (rising or falling)."""
    above = profile > level
    steps = np.flatnonzero(above[1:] & ~above[:-1]) if rising else \
        np.flatnonzero(~above[1:] & above[:-1])
    if steps.size == 0:
        return None
    i = int(steps[0])
    a, b = float(profile[i]), float(profile[i + 1])
    return i + (level - a) / (b - a)


def silhouette_midline(image, u_px: float, *, side: int, columns_px=AXIS_COLUMNS_PX,
                       smooth_sigma_px: float = 1.5, min_columns: int = 8) -> AxisMidline:
    """Midline of the body's outline at column ``u_px``, from the columns beside it.

    Parameters
    ----------
    image : array_like, shape (H, W)
        Grey image in [0, 1] whose rows span the whole body (both edges with vacuum
        beyond them; a column whose first or last row is not vacuum is skipped).
    u_px : float
        The column to evaluate at (the anchor's, px).
    side : {+1, -1}
        Where the body lies from ``u_px`` (:func:`body_side`).
    columns_px : (int, int)
        The columns used, as distances from ``u_px`` towards the body (px).
    smooth_sigma_px : float
        Gaussian smoothing before the edges are found (px).
    min_columns : int
        Fewest columns with both edges found.

    Raises
    ------
    TrackingError
        When too few columns show both edges (the body leaves the window).
    """
    image = np.asarray(image, dtype=np.float32)
    if side not in (1, -1):
        raise ValueError(f"side must be +1 or -1, got {side!r}.")
    smooth = ndimage.gaussian_filter(image, smooth_sigma_px) if smooth_sigma_px > 0 else image
    level = _level(smooth)
    near, far = columns_px
    start = round(float(u_px))
    columns = np.arange(start + side * near, start + side * far, side)
    columns = columns[(columns >= 0) & (columns < image.shape[1])]
    found_u, tops, bottoms = [], [], []
    for column in columns:
        profile = smooth[:, column]
        if profile[0] > level or profile[-1] > level:  # an edge lies outside the window
            continue
        top = _crossing(profile, level, rising=True)
        bottom = _crossing(profile[::-1], level, rising=True)
        if top is None or bottom is None:
            continue
        bottom = profile.size - 1 - bottom
        if bottom - top < 4:
            continue
        found_u.append(float(column))
        tops.append(top)
        bottoms.append(bottom)
    if len(found_u) < min_columns:
        raise TrackingError(f"the body's outline shows both edges in only {len(found_u)} of "
                            f"{columns.size} columns beside the anchor (need {min_columns}): "
                            "it has left the scanned window.")
    u = np.array(found_u)
    fits, residuals = [], []
    for edge in (np.array(tops), np.array(bottoms)):
        keep = np.ones(u.size, bool)
        for _ in range(2):  # drop outliers (debris on the edge) once
            coef = np.polyfit(u[keep], edge[keep], 1)
            residual = edge - np.polyval(coef, u)
            scale = 1.4826 * np.median(np.abs(residual[keep])) + 0.1
            keep = np.abs(residual) < 3.0 * scale
        fits.append(float(np.polyval(coef, u_px)))
        residuals.append(residual[keep])
    top, bottom = fits
    residual = float(np.sqrt(np.mean(np.concatenate(residuals) ** 2)))
    return AxisMidline(0.5 * (top + bottom), top, bottom, residual, int(u.size))
