"""Background segmentation and nulling (NanoNeRF Sec. II-B).

The paper: "coarse background segmentation is performed using the Canny operator to detect
the edge and separate the images into foreground and background regions. The remaining
background region is then manually removed", and the background grey values are nullified
(volume density zero, Sec. IV-B).

:func:`segment_foreground` with ``method="canny"`` is that step: Canny edges (thresholds
set from the measured noise level) → morphological closing → hole filling → the largest
connected components. Four additions a faithful version needs in practice:

* Contours that leave the image (a cantilever chip beyond the frame) are closed along the
  image border, so hole filling works: each side is cut where edges reach it and a piece
  between cuts is closed when most of it is brighter than the background.
* Against a vacuum, a bright region that the edges outline but the fill mostly missed (a gap
  in the outline let it leak out) is kept (:func:`_leaked_regions`), and so is a bright
  band that touches the mask outside the filled outline (a saturated limb between two
  edges whose outer one broke; :func:`_grow_into_bright`).
* ``refine_boundary=True`` (default) moves the boundary from the Canny edge pixels to the
  local half maximum between the background and the nearby peak (a ±2 px band), which
  removes the ≈1 px bias of taking edge pixels (or the blurred bright rim) as the boundary;
  where that peak is saturated the level moves towards the clip level (the true rim is
  brighter than the clipped peak, so half of it would put the boundary outside the edge).

The paper's manual removal is a user-supplied mask (:func:`combine_with_user_mask`): it is
intersected with the automatic result, or replaces it when segmentation is off.
``method="threshold"`` (Otsu + the same clean-up) is kept as a simple comparison.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from scipy import ndimage
from skimage import feature, filters, morphology

from semrecon.core.errors import ConfigError, SemreconError, ShapeError

__all__ = [
    "SEGMENT_METHODS",
    "SegmentationError",
    "canny_thresholds",
    "combine_with_user_mask",
    "mask_iou",
    "null_background",
    "segment_foreground",
]

SEGMENT_METHODS = ("canny", "threshold", "none")

#: Canny hysteresis thresholds in units of the noise's gradient standard deviation: a noise
#: pixel passes the high one with probability exp(−4.5²/2) ≈ 4e-5 (Rayleigh tail).
HIGH_THRESHOLD_NOISE = 4.5
LOW_THRESHOLD_NOISE = 2.5
#: ... and at least this share of the 99.5th percentile of the gradient magnitude (the
#: specimen's outline), with the low threshold this fraction of the high one.
STRONG_EDGE_SHARE = 0.2
LOW_TO_HIGH = 0.4


class SegmentationError(SemreconError, ValueError):
    """No usable foreground: an empty mask, a blank image, or a mask of the wrong size."""


def _where(frame) -> str:
    return "image" if frame is None else f"frame {frame}"


def _check_image(image, frame) -> np.ndarray:
    image = np.asarray(image, dtype=np.float32)
    if image.ndim != 2:
        raise ShapeError(f"{_where(frame)}: expected a 2-D grey image, got shape {image.shape}.")
    if not np.all(np.isfinite(image)):
        raise ShapeError(f"{_where(frame)}: the image has non-finite pixels.")
    if float(np.ptp(image)) < 1e-6:
        raise SegmentationError(f"{_where(frame)}: the image is blank (every pixel is "
                                f"{float(image.flat[0]):.3g}), so there is no specimen to "
                                "segment.")
    return image


def _gradient_noise_scale(sigma_px: float) -> float:
    """Std of one Sobel component of Gaussian-smoothed unit white noise (measured once)."""
    noise = np.random.default_rng(0).standard_normal((256, 256))
    smoothed = ndimage.gaussian_filter(noise, sigma_px)
    return float(np.std(ndimage.sobel(smoothed, axis=1)[8:-8, 8:-8]))


def canny_thresholds(noise_sigma: float, sigma_px: float) -> tuple[float, float]:
    """(low, high) Canny thresholds on the gradient magnitude for a given noise level."""
    scale = max(noise_sigma, 1e-4) * _gradient_noise_scale(sigma_px)
    return LOW_THRESHOLD_NOISE * scale, HIGH_THRESHOLD_NOISE * scale


#: How far (px) from the image border an edge may end and still split the border there
#: (Canny's smoothing stops edges a pixel or two short of it).
BORDER_REACH_PX = 3


def _close_along_border(edges: np.ndarray, bright: np.ndarray) -> np.ndarray:
    """Close contours that leave the image along the image border.

    Each side of the border is cut where edges reach it (within ``BORDER_REACH_PX``); a
    piece between two cuts lies inside the specimen or outside it as a whole, so it is
    marked as edge when most of its pixels are bright. Marking bright pixels one by one
    left gaps wherever the specimen meets the border in a dark part (a shadowed chip at
    the nanotube's rim: the fill then leaked in and the whole tube was lost).
    """
    closed = edges.copy()
    reach = BORDER_REACH_PX
    sides = ((np.s_[0, :], edges[:reach].any(0)), (np.s_[-1, :], edges[-reach:].any(0)),
             (np.s_[:, 0], edges[:, :reach].any(1)), (np.s_[:, -1], edges[:, -reach:].any(1)))
    for index, cuts in sides:
        line = bright[index]
        piece = np.cumsum(cuts)  # pieces between (runs of) cuts; cut pixels stay edges
        free = ~cuts
        bright_share = (np.bincount(piece[free], weights=line[free], minlength=piece[-1] + 1)
                        / np.maximum(np.bincount(piece[free], minlength=piece[-1] + 1), 1))
        closed[index] |= free & (bright_share[piece] > 0.5)
        closed[index] |= cuts & line
    return closed


def _above_background(smoothed: np.ndarray, otsu_level: float) -> tuple[float, float]:
    """The dark background's grey level, and a level clearly above it (for closing
    contours at the border).

    Otsu's level can fall between two specimen faces (a bright and a grey one); the
    background itself is the population below it: its median, and above it that median
    plus a margin of six noise σ or a tenth of the range up to the brightest pixels,
    whichever is larger.
    """
    dark = smoothed[smoothed <= otsu_level]
    background = float(np.median(dark))
    spread = 1.4826 * float(np.median(np.abs(dark - background)))
    top = float(np.percentile(smoothed, 99.5))
    return background, min(otsu_level,
                           background + max(6.0 * spread, 0.1 * (top - background)))


#: Share of a bright region's outline that edges must follow for it to count as outlined,
#: and the share of it the edge fill must miss for the fill to count as leaked.
OUTLINED_SHARE = 0.5
LEAKED_SHARE = 0.5


def _leaked_regions(bright: np.ndarray, edges: np.ndarray, filled: np.ndarray) -> np.ndarray:
    """Bright regions that the edges outline but the edge fill mostly missed.

    A component of ``bright`` counts as outlined when at least ``OUTLINED_SHARE`` of its
    boundary (away from the image border) lies within 2 px of an edge — pure noise has a
    ragged bright half that no edges follow — and as leaked when the fill covers less than
    ``LEAKED_SHARE`` of it: a gap in the outline let the fill run out. Elsewhere the fill's
    own (edge-accurate) boundary stands.
    """
    labels, count = ndimage.label(bright)
    if count == 0:
        return bright
    near_edge = ndimage.binary_dilation(edges, iterations=2)
    boundary = bright & ~ndimage.binary_erosion(bright, border_value=1)
    index = np.arange(1, count + 1)
    outline = ndimage.sum(boundary, labels, index)
    followed = ndimage.sum(boundary & near_edge, labels, index)
    covered = ndimage.sum(filled, labels, index) / ndimage.sum(bright, labels, index)
    chosen = index[(followed >= OUTLINED_SHARE * np.maximum(outline, 1))
                   & (covered < LEAKED_SHARE)]
    return np.isin(labels, chosen)


#: Half the least width (px) of a bright band that :func:`_grow_into_bright` adds.
BAND_MIN_HALF_PX = 2


def _grow_into_bright(mask: np.ndarray, smoothed: np.ndarray, background: float) -> np.ndarray:
    """Add the clearly bright pixels that touch the mask (against a vacuum).

    A band that is flat at the detector's clip level between two edges (the nanotube's
    saturated lower limb seen edge-on) is outlined only on its inner side when its outer
    edge breaks: the fill stops at the inner edge and the band is lost, and
    :func:`_leaked_regions` does not see it because the bright component it belongs to is
    mostly covered. Pixels at least half-way from the background to the mask's median grey
    level that connect to the mask through such pixels are specimen; the beam blur carries
    that level a pixel or two past an edge, so only bands at least
    ``2·BAND_MIN_HALF_PX + 1`` px wide are added.
    """
    if not mask.any():
        return mask
    level = background + 0.5 * (float(np.median(smoothed[mask])) - background)
    grown = ndimage.binary_propagation(mask, mask=mask | (smoothed > level))
    # Only bands: the 1–2 px the smoothing spreads a bright rim past its edge stay out.
    return mask | ndimage.binary_opening(grown & ~mask, morphology.disk(BAND_MIN_HALF_PX))


def _keep_components(mask: np.ndarray, keep: int, min_fraction: float) -> np.ndarray:
    """The ``keep`` largest components, dropping any below ``min_fraction`` of the largest."""
    labels, count = ndimage.label(mask)
    if count == 0:
        return mask
    areas = np.bincount(labels.ravel())[1:]
    order = np.argsort(areas)[::-1][:keep]
    chosen = [i + 1 for i in order if areas[i] >= min_fraction * areas[order[0]]]
    return np.isin(labels, chosen)


#: Share of an image's pixels that must sit at 1.0 for it to count as saturated there.
SATURATED_SHARE = 1e-3


def _saturation_level(image: np.ndarray) -> float | None:
    """1.0 if the image is clipped there (≥ 0.1 % of its pixels at 1.0), else None."""
    return 1.0 if np.count_nonzero(image >= 1.0) >= SATURATED_SHARE * image.size else None


def _refine_boundary(smoothed: np.ndarray, mask: np.ndarray, band_px: int,
                     clip: float | None = None) -> np.ndarray:
    """Re-threshold a ±``band_px`` band around the boundary at the local half maximum.

    The background level comes from a ring beyond the band (``band_px`` to ``3·band_px``
    outside), the peak from the brightest pixel within 2 px (a 5×5 window): a step edge
    then splits at its half-way level, and an SE edge with its bright rim at the half
    maximum of the rim's outer flank — in both cases where the specimen ends, not where the
    beam blur has spread its light.

    Where the peak is clipped (``clip``, the detector's saturation level), the edge's true
    brightness B is unknown, only B ≥ clip, and half of the clipped peak puts the boundary
    too far out: the beam blur spreads a bright rim's light beyond the edge. A pixel whose
    centre lies on the edge reads b + B/2; for B ≥ 2·clip every pixel inside is saturated,
    for B = clip hardly any is. The level therefore runs from the half maximum to the clip
    level with the share of the window's above-half pixels that are saturated (0 … 1).
    """
    # Erosion and dilation by disks of radius band_px and 3·band_px (outside the image
    # counting as background), as Euclidean distances: the same pixels, at a cost that does
    # not grow with the band (a 20 px band took 5.5 s on a 1200² frame with the disks).
    if not mask.any():
        return mask
    to_background = ndimage.distance_transform_edt(np.pad(mask, 1))[1:-1, 1:-1]
    to_mask = ndimage.distance_transform_edt(~mask)
    eroded, dilated = to_background > band_px, to_mask <= band_px
    outside = (to_mask <= 3 * band_px) & ~dilated
    if not outside.any() or not eroded.any():
        return mask
    background = float(np.median(smoothed[outside]))
    peak = ndimage.maximum_filter(np.where(dilated, smoothed, -np.inf), size=5)
    band = dilated & ~eroded
    level = 0.5 * (peak + background)
    if clip is not None:
        saturated = smoothed >= clip
        above_half = ndimage.uniform_filter((smoothed > level).astype(np.float64), 5)
        share = np.clip(ndimage.uniform_filter(saturated.astype(np.float64), 5)
                        / np.maximum(above_half, 1e-6), 0.0, 1.0)
        clipped_level = background + (clip - background) * (0.5 + 0.5 * share) - 1e-3
        level = np.where(peak >= clip, clipped_level, level)
    refined = mask.copy()
    refined[band] = smoothed[band] > level[band]
    # Keep the topology of the coarse mask: fill holes, drop specks the band created.
    return ndimage.binary_fill_holes(refined)


def segment_foreground(
    image,
    *,
    method: Literal["canny", "threshold"] = "canny",
    sigma_px: float = 1.5,
    noise_sigma: float | None = None,
    closing_radius_px: int = 2,
    keep_components: int = 1,
    min_component_fraction: float = 0.05,
    refine_boundary: bool = True,
    region: np.ndarray | None = None,
    refine_band_px: int = 2,
    frame: int | None = None,
) -> np.ndarray:
    """Foreground (specimen) mask of one SEM image.

    Parameters
    ----------
    image : array_like, shape (H, W)
        Grey image in [0, 1] (denoised or not).
    method : {"canny", "threshold"}
        The paper's Canny-based segmentation or Otsu thresholding (for comparison).
    sigma_px : float
        Gaussian smoothing of the Canny detector (px).
    noise_sigma : float, optional
        Noise standard deviation of ``image`` (grey units); estimated if omitted.
    closing_radius_px : int
        Disk radius of the closing that bridges gaps in the edge map (px).
    keep_components : int
        How many of the largest connected components to keep.
    min_component_fraction : float
        Drop kept components smaller than this fraction of the largest.
    refine_boundary : bool
        Move the boundary to the local half maximum (see the module notes).
    region : ndarray of bool, optional
        Where the specimen may be (the user's mask): edges outside it are dropped and its
        outline closes contours like the image border does, so a specimen on a textured
        substrate is filled within the drawn region.
    refine_band_px : int
        Half-width of the band about the boundary that ``refine_boundary`` re-thresholds
        (px): wider where a region's outline lies further from the specimen's edge.
    frame : int, optional
        Names the frame in error messages.

    Returns
    -------
    ndarray of bool, shape (H, W)

    Raises
    ------
    SegmentationError
        If the image is blank or nothing is found.
    """
    from semrecon.preprocess.denoise import estimate_noise_sigma

    image = _check_image(image, frame)
    if method not in ("canny", "threshold"):
        raise ConfigError(f"segment method must be 'canny' or 'threshold', got {method!r}.")
    if closing_radius_px < 0 or keep_components < 1:
        raise ConfigError("closing_radius_px must be ≥ 0 and keep_components ≥ 1, got "
                          f"{closing_radius_px!r} and {keep_components!r}.")
    smoothed = ndimage.gaussian_filter(image.astype(np.float64), sigma_px)
    level = filters.threshold_otsu(smoothed)
    if method == "canny":
        noise = estimate_noise_sigma(image) if noise_sigma is None else float(noise_sigma)
        low, high = canny_thresholds(noise, sigma_px)
        # A denoised image's residual noise is blotchy, not white, and its σ estimate is
        # far too low: also require a fair share of the image's strongest gradients.
        magnitude = np.hypot(ndimage.sobel(smoothed, axis=0), ndimage.sobel(smoothed, axis=1))
        strong = STRONG_EDGE_SHARE * float(np.percentile(magnitude, 99.5))
        high = max(high, strong)
        low = max(low, LOW_TO_HIGH * high)
        edges = feature.canny(image.astype(np.float64), sigma=sigma_px, low_threshold=low,
                              high_threshold=high)
        background, above = _above_background(smoothed, level)
        bright = smoothed > above
        edges = _close_along_border(edges, bright)
        if region is not None:
            region = np.asarray(region, dtype=bool)
            outline = region & ~ndimage.binary_erosion(region)
            edges = (edges & region) | outline
        if closing_radius_px:
            edges = ndimage.binary_closing(edges, morphology.disk(closing_radius_px),
                                           border_value=0) | edges
        mask = ndimage.binary_fill_holes(edges)
        if region is None:
            # Against a vacuum, a region clearly brighter than the background that the
            # outline's edges run along is specimen, even where a gap in the outline let
            # the fill leak out (a broken silhouette edge lost the whole nanotube in 8 of
            # 360 frames; see _leaked_regions).
            mask |= _leaked_regions(ndimage.binary_fill_holes(bright), edges, mask)
        # Lone edge curves (texture, noise) are not regions: open them away.
        mask = ndimage.binary_opening(mask, morphology.disk(max(closing_radius_px, 1)))
        if region is None:
            mask = _grow_into_bright(mask, smoothed, background)
    else:
        mask = ndimage.binary_fill_holes(smoothed > level)
    if region is not None:
        mask &= region
    mask = _keep_components(mask, keep_components, min_component_fraction)
    if refine_boundary and mask.any():
        # On the image itself: any smoothing widens the rim and moves the half maximum out
        # (measured on the simulated cantilever; denoise first where noise is heavy).
        mask = _refine_boundary(image.astype(np.float64), mask, int(refine_band_px),
                                clip=_saturation_level(image))
        if region is not None:
            mask &= region
        mask = _keep_components(mask, keep_components, min_component_fraction)
    if not mask.any():
        raise SegmentationError(f"{_where(frame)}: background segmentation found no "
                                "foreground (no closed contour); supply a mask or lower "
                                "sigma_px.")
    return mask


def combine_with_user_mask(automatic: np.ndarray | None, user: np.ndarray, *,
                           frame: int | None = None, source: str = "user mask") -> np.ndarray:
    """The paper's manual step: keep only what the user's mask allows.

    Parameters
    ----------
    automatic : ndarray of bool or None
        The automatic segmentation (``None`` when segmentation is off).
    user : ndarray of bool
        True where the specimen may be.
    source : str
        How messages name the user's mask (e.g. its file).

    Raises
    ------
    SegmentationError
        If the user's mask is empty, has the wrong shape, or leaves nothing of the
        automatic mask.
    """
    user = np.asarray(user, dtype=bool)
    if automatic is not None and user.shape != automatic.shape:
        raise SegmentationError(f"{_where(frame)}: {source} is {user.shape[1]}×{user.shape[0]} "
                                f"px but the image is {automatic.shape[1]}×"
                                f"{automatic.shape[0]} px.")
    if not user.any():
        raise SegmentationError(f"{_where(frame)}: {source} is empty (no foreground pixel); "
                                "a mask must mark where the specimen is.")
    if automatic is None:
        return user.copy()
    combined = automatic & user
    if not combined.any():
        raise SegmentationError(f"{_where(frame)}: {source} and the automatic segmentation do "
                                "not overlap, so no foreground is left.")
    return combined


def null_background(image, mask, *, value: float = 0.0) -> np.ndarray:
    """Set the background (``~mask``) to ``value``: the paper's nullified grey levels."""
    image = np.asarray(image, dtype=np.float32)
    mask = np.asarray(mask, dtype=bool)
    if mask.shape != image.shape:
        raise ShapeError(f"mask shape {mask.shape} does not match the image's {image.shape}.")
    return np.where(mask, image, np.float32(value)).astype(np.float32)


def mask_iou(predicted, truth) -> float:
    """Intersection over union of two boolean masks (1 when both are empty)."""
    predicted, truth = np.asarray(predicted, bool), np.asarray(truth, bool)
    union = np.count_nonzero(predicted | truth)
    return 1.0 if union == 0 else np.count_nonzero(predicted & truth) / union
