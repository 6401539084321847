"""The axis of a body that turns about itself, from its silhouette (tube, wire, fibre).

When the specimen is a body of revolution turning about (nearly) its own axis — NanoNeRF's
nanotube turns about f ≈ y with the tube along y — no surface point stays in view: the
texture round the tube streams across the image by r·Δθ per step (≈ 2.6 px per degree for
a 60 µm tube at 1000×), so a template that follows it walks off the anchor across the axis
(measured: 47 px in 40 steps). The silhouette, however, is the same at every angle: the
anchor on the axis lies midway between the outline's two edges. This module measures that
midline; the sensor (:mod:`semrecon.acquire.sensing`) takes the anchor's position *across*
the axis from it. Along the axis a template drifts too (its key frames carry their errors
on: 1.1 px RMS and −2.6 px after 80° on the nanotube), so once J and f are calibrated the
anchor's column comes from the outline's free end (:func:`outline_end`), the furthest point
of the solid along the axis — a material point whose small orbit about the slightly tilted
axis (:class:`EndOrbit`) is fitted to the end's rows, which the midline measures
drift-free.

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

__all__ = ["AXIS_COLUMNS_PX", "AxisMidline", "EndOrbit", "OutlineEnd", "body_side", "outline_end",
           "silhouette_midline"]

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


@dataclass(frozen=True)
class OutlineEnd:
    """The outline's extreme point towards the body's free end.

    Attributes
    ----------
    u_px, v_px : float
        The extreme point (px): the outline's furthest column towards the free end and the
        row it is reached at.
    rows : int
        Rows the end was found in.
    """

    u_px: float
    v_px: float
    rows: int


def outline_end(image, *, side: int, smooth_sigma_px: float = 1.5,
                min_rows: int = 8) -> OutlineEnd:
    """The extreme point of the body's outline towards its free end (``−side`` in u).

    Under a turn about the body's own axis the furthest point of the solid along that axis
    is (to first order) one material point, so its image moves with the anchor but for the
    small orbit of :class:`EndOrbit`; unlike a texture template it cannot drift. Each row
    whose profile starts (on the free side) in vacuum and reaches the body gives one
    crossing of the half-way level (linear sub-pixel interpolation, after smoothing along
    the rows); the end is the furthest of them. (A parabola fitted round the furthest
    crossings did worse: on 90 views of the nanotube its frame-to-frame scatter was
    0.11–0.26 px against 0.09 px for the furthest crossing itself.)

    Parameters
    ----------
    image : array_like, shape (H, W)
        Grey image in [0, 1] showing the body's free end against vacuum.
    side : {+1, -1}
        Where the body lies (:func:`body_side`); its free end faces ``−side``.
    smooth_sigma_px : float
        Gaussian smoothing along the rows before the crossings are found (px).
    min_rows : int
        Fewest rows in which the end must be found.

    Raises
    ------
    TrackingError
        When the end is found in too few rows (it lies outside the window).
    """
    image = np.asarray(image, dtype=np.float32)
    if side not in (1, -1):
        raise ValueError(f"side must be +1 or -1, got {side!r}.")
    # along the rows only: smoothing across them would round the end off (a 2-D Gaussian
    # pulls a convex end's furthest crossing inwards by an amount that depends on its
    # curvature, which changes with the angle)
    smooth = (ndimage.gaussian_filter1d(image, smooth_sigma_px, axis=1)
              if smooth_sigma_px > 0 else image)
    level = _level(smooth)
    oriented = smooth if side == 1 else smooth[:, ::-1]  # the free end towards column 0
    width = oriented.shape[1]
    rows, depths = [], []
    for row in range(oriented.shape[0]):
        profile = oriented[row]
        if profile[0] > level:  # the row starts inside the body: its end is not in view
            continue
        crossing = _crossing(profile, level, rising=True)
        if crossing is None or crossing > width - 4:
            continue
        rows.append(row)
        depths.append(crossing)
    if len(rows) < min_rows:
        raise TrackingError(f"the body's free end shows in only {len(rows)} rows (need "
                            f"{min_rows}): it has left the scanned window.")
    best = int(np.argmin(depths))
    u_end, v_end = float(depths[best]), float(rows[best])
    if side == -1:
        u_end = width - 1 - u_end
    return OutlineEnd(u_end, v_end, len(rows))


class EndOrbit:
    """Offset of the outline's end from the anchor, as a material point turning about f.

    The end (:func:`outline_end`) is a point q (nm, relative to the anchor at the reference
    angle θ₀); at angle θ it appears at ``Δ(θ) = J₂ R(f, θ − θ₀) q`` px from the anchor (the
    affine SEM of eq. 8, the rotation of eq. 2; J₂ the Jacobian's image rows). Across the
    axis the anchor is measured drift-free (the silhouette's midline), so every view's row
    offset Δv is an observation of q; the column offset at θ₀ (where the anchor is defined)
    adds the component along the axis. q is the least-squares fit to all of them (a robust
    refit drops gross outliers), and the anchor's column in any view is the end's column
    minus the predicted Δu(θ). The prediction needs J and f only through the small tilt
    between the axis and the image's rows: for NanoNeRF's axis ≈ 2° that is Δu varying by
    ≈ 4 % of Δv.

    Parameters
    ----------
    jacobian_px_per_nm : array_like, shape (2, 3) or (3, 3)
        J (only its two image rows are used).
    axis : array_like, shape (3,)
        The calibrated rotation axis f.
    reference : (float, float, float)
        (θ₀ in degrees, Δu₀, Δv₀ in px): the end's offset from the anchor where it is known.
    observations : dict, optional
        Row offsets Δv (px) by angle (degrees) observed so far; used as given, not copied
        (the sensor keeps them with its state), and extended by :meth:`add`.
    """

    def __init__(self, jacobian_px_per_nm, axis, reference, observations=None) -> None:
        from semrecon.geometry import normalize_axis

        self.jacobian = np.asarray(jacobian_px_per_nm, dtype=np.float64)[:2]
        self.axis = normalize_axis(axis, name="axis")
        self.reference = tuple(float(x) for x in reference)
        self.observations: dict[float, float] = {} if observations is None else observations
        self._q: np.ndarray | None = None

    def _rows(self, angle_deg: float) -> np.ndarray:
        from semrecon.geometry import rotation_about_axis

        turn = np.deg2rad(angle_deg - self.reference[0])
        return self.jacobian @ rotation_about_axis(self.axis, turn)

    @staticmethod
    def angle_key(angle_deg: float) -> float:
        """The observations' key for an angle: one entry per angle to 1e-4°."""
        return round(float(angle_deg), 4)

    def add(self, angle_deg: float, dv_px: float) -> None:
        """An observed row offset Δv (px) of the end from the anchor at ``angle_deg``."""
        self.observations[self.angle_key(angle_deg)] = float(dv_px)
        self._q = None

    def offset_nm(self) -> np.ndarray:
        """q, the end relative to the anchor at θ₀ (nm), fitted to the observations."""
        if self._q is not None:
            return self._q
        angles = [self.reference[0], *self.observations]
        rows = [self._rows(self.reference[0])[0]] + [self._rows(a)[1] for a in angles]
        values = [self.reference[1], self.reference[2], *self.observations.values()]
        system, target = np.array(rows), np.array(values)
        weight = np.ones(len(values))
        for _ in range(2):
            # The reference column defines the anchor: a constraint, not one observation
            # among hundreds (else the rows' small dependence on q's axial part pulls it).
            weight[0] = 1e3 * np.sqrt(len(values))
            q, *_ = np.linalg.lstsq(system * weight[:, None], target * weight, rcond=None)
            residual = np.abs(system @ q - target)
            scale = 1.4826 * np.median(residual[1:]) if residual.size > 3 else np.inf
            weight = (residual <= max(3.0 * scale, 1.0)).astype(float)
            weight[1] = 1.0
        self._q = q
        return q

    def du_px(self, angle_deg: float) -> float:
        """Predicted column offset Δu (px) of the end from the anchor at ``angle_deg``."""
        return float(self._rows(angle_deg)[0] @ self.offset_nm())

    def refresh(self) -> None:
        """Refit on the next prediction (after the observations were changed directly)."""
        self._q = None
