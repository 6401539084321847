"""Non-local means with shape-adaptive patches, aggregated by Stein's unbiased risk.

Plain NLM (Buades, Coll & Morel 2005) averages the pixels of a search window, each weighted
by how alike the square patches around it and around the pixel being denoised are. At the
edge of an SEM specimen — a bright rim against the dark vacuum, thirty noise σ of contrast —
a square patch straddles the edge and finds no twin whose edge lies at the same sub-pixel
position, so the edge keeps its noise. Deledalle, Duval & Salmon (2012, "Non-local methods
with shape-adaptive patches (NLM-SAP)", J. Math. Imaging Vis. 43) run NLM with several patch
shapes — here a 5×5 and a 3×3 square and the four 5×3 half-patches that lie on one side of
the pixel — and combine the estimates pixel by pixel with weights from each one's local
risk, estimated without the noise-free image by Stein's unbiased risk estimate (SURE; Van
De Ville & Kocher 2009 "SURE-based non-local means"): a half-patch that stays inside the
face matches the whole face and wins there.

For a denoiser x̂(y) of y = x + N(0, σ²), per pixel,
``SURE_i = (y_i − x̂_i)² − σ² + 2σ² ∂x̂_i/∂y_i`` has the expectation of (x̂_i − x_i)². For NLM,
``x̂_i = (c·y_i + Σ_j w_ij y_j) / (c + Σ_j w_ij)`` with ``w_ij = exp(−max(d_ij − 2σ², 0)/h²)``
and d_ij the mean squared difference of the patches, so
``∂x̂_i/∂y_i = (c + Σ_j (y_j − x̂_i) ∂w_ij/∂y_i) / (c + Σ_j w_ij)``, where y_i enters d_ij at
the patch centre and, when j − i lies in the patch, as a pixel of patch j.
:func:`nlm_sure` returns both; ``tests/preprocess`` checks the divergence against finite
differences.

The loop runs over the search offsets (Darbon et al. 2008): per offset one image of squared
differences, one box filter per patch shape (OpenCV, with the shape's anchor), one weight
image — O(pixels · offsets · shapes), no per-pixel Python.

Half-pixel candidates (``half_pixel=True``): besides the pixels of the search window, the
window's points half a pixel down, right and diagonally (Keys' cubic interpolation) are
candidates. A straight edge at an oblique angle has a twin of a patch only where the edge
crosses the patch at the same sub-pixel position; sampling the window at half-pixel steps
quadruples the candidates and so the twins along SEM specimen edges. An interpolated
candidate carries less noise (Σα²·σ², α the interpolation weights), so its expected patch
distance subtracts (1 + Σα²)σ² instead of 2σ², and its kernel is narrowed in proportion
(h² scaled by (1 + Σα²)/2, so h keeps its meaning relative to the distance's noise; +0.05 dB
over the unscaled h). The SURE stays exact: y_i now also enters
the candidate values and the candidate patches through the interpolation stencils, and
:func:`nlm_sure` adds those terms to the divergence (checked against finite differences).
Measured on the simulated tip crops (``benchmarks/bench_preprocess.py``): +0.7 dB over
whole-pixel candidates at about four times the cost; bilinear instead of cubic candidates
(which smooth the texture away) gain only +0.46 dB, third-pixel steps less than halves.

Several filtering strengths ``h`` (:func:`denoise_nlm_sap` with a sequence) add one estimate
per shape and strength to the blend, so SURE also picks the strength locally — small h on
texture, large h on flat faces (Duval, Aujol & Gousseau 2011, "A bias-variance approach for
the nonlocal means", SIAM J. Imaging Sci. 4, choose h per pixel by SURE the same way).
Measured on the virtual SEM's cantilever tip crops (``benchmarks/bench_preprocess.py``):
h = (1, 2) gains ≈ 0.2 dB over h = 1 at twice the cost, so it is an option, not the default.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from semrecon.core.errors import ConfigError

__all__ = ["DEFAULT_SHAPES", "PatchShape", "denoise_nlm_sap", "nlm_sure"]


@dataclass(frozen=True)
class PatchShape:
    """A rectangular patch: rows ``top..bottom`` and columns ``left..right`` around the pixel.

    Offsets are relative to the pixel being compared (which the patch must contain).
    """

    name: str
    top: int
    bottom: int
    left: int
    right: int

    def __post_init__(self) -> None:
        if not (self.top <= 0 <= self.bottom and self.left <= 0 <= self.right):
            raise ConfigError(f"patch shape {self.name!r} must contain its centre pixel, got "
                              f"rows {self.top}..{self.bottom}, columns {self.left}..{self.right}.")

    @property
    def size(self) -> tuple[int, int]:
        """(width, height) in pixels."""
        return self.right - self.left + 1, self.bottom - self.top + 1

    @property
    def reach(self) -> int:
        return max(-self.top, self.bottom, -self.left, self.right)

    def contains(self, drow: int, dcol: int) -> bool:
        return self.top <= drow <= self.bottom and self.left <= dcol <= self.right


#: The 5×5 square of plain NLM, a 3×3 square for fine detail, and four 5×3 half-patches.
DEFAULT_SHAPES = (
    PatchShape("square5", -2, 2, -2, 2),
    PatchShape("square3", -1, 1, -1, 1),
    PatchShape("upper", -2, 0, -2, 2),
    PatchShape("lower", 0, 2, -2, 2),
    PatchShape("left", -2, 2, -2, 0),
    PatchShape("right", -2, 2, 0, 2),
)


#: Keys' cubic convolution (a = −1/2) at half a pixel: y(m + ½) ≈ Σ_k α_k y(m + k). Bilinear
#: interpolation (½, ½) smooths the candidates' texture away and measured 0.2 dB worse on the
#: simulated tip crops; Lanczos-3 measured like the cubic at 1.5 times its cost.
_HALF_PIXEL_TAPS = ((-1, -1.0 / 16), (0, 9.0 / 16), (1, 9.0 / 16), (2, -1.0 / 16))
#: The candidate images: stencils ((row, col) offset, weight α) of ỹ_m = Σ α·y_{m+s} — the
#: image itself and its samples half a pixel down, right and diagonally.
_HALF_PIXEL_STENCILS = (
    (((0, 0), 1.0),),
    tuple(((k, 0), w) for k, w in _HALF_PIXEL_TAPS),
    tuple(((0, k), w) for k, w in _HALF_PIXEL_TAPS),
    tuple(((r, c), wr * wc) for r, wr in _HALF_PIXEL_TAPS for c, wc in _HALF_PIXEL_TAPS),
)
#: Largest stencil offset (px) of a candidate image.
_STENCIL_REACH = 2


def _candidate_images(z: np.ndarray, pad: int, noise_share, half_pixel: bool):
    """The images whose pixels are candidates: y itself and, with ``half_pixel``, y sampled
    half a pixel down, right and both (bilinear: the mean of 2 or 4 pixels).

    Returns (stencil, image, noise share, noise variance as a share of y's) per candidate
    image, each padded by ``pad`` (reflected) like the reference.
    """
    extra = _STENCIL_REACH
    wide = cv2.copyMakeBorder(z, pad + extra, pad + extra, pad + extra, pad + extra,
                              cv2.BORDER_REFLECT)
    share = None if noise_share is None else cv2.copyMakeBorder(
        np.ascontiguousarray(noise_share, np.float32), pad + extra, pad + extra, pad + extra,
        pad + extra,
        cv2.BORDER_REFLECT)
    out = []
    for stencil in _HALF_PIXEL_STENCILS if half_pixel else _HALF_PIXEL_STENCILS[:1]:
        image = sum(np.float32(alpha) * wide[extra + srow:wide.shape[0] - extra + srow,
                                             extra + scol:wide.shape[1] - extra + scol]
                    for (srow, scol), alpha in stencil)
        noise = None if share is None else np.ascontiguousarray(sum(
            np.float32(alpha * alpha) * share[extra + srow:share.shape[0] - extra + srow,
                                              extra + scol:share.shape[1] - extra + scol]
            for (srow, scol), alpha in stencil))
        out.append((stencil, np.ascontiguousarray(image, np.float32), noise,
                    float(sum(alpha * alpha for _, alpha in stencil))))
    return out


def nlm_sure(
    values: np.ndarray,
    shapes=DEFAULT_SHAPES,
    *,
    search_radius: int = 6,
    h: float = 1.0,
    sigma: float = 1.0,
    centre_weight: float = 1.0,
    noise_share: np.ndarray | None = None,
    half_pixel: bool = False,
) -> tuple[np.ndarray, np.ndarray]:
    """NLM for every patch shape, and each estimate's per-pixel SURE.

    Parameters
    ----------
    values : ndarray, shape (H, W)
        Image with (approximately) white Gaussian noise of standard deviation ``sigma``
        (e.g. after variance stabilisation, σ = 1).
    shapes : sequence of PatchShape
    search_radius : int
        The search window is (2·radius + 1)² pixels.
    h : float
        Filtering parameter in units of ``sigma``: weights exp(−max(d − 2σ², 0) / (hσ)²).
    sigma : float
        Noise standard deviation of ``values``.
    centre_weight : float
        Weight of the pixel itself (a constant keeps the estimate differentiable).
    noise_share : ndarray (H, W), optional
        Each pixel's noise variance as a share of σ² (default all 1). A saturated pixel is
        noise-free (share 0): the 2σ² that patch distances subtract is then the patches'
        actual expected noise, so patches of clipped pixels are not taken as alike when
        their noisy pixels differ.
    half_pixel : bool
        Also take the search window's half-pixel points as candidates (see the module
        notes; three times the work).

    Returns
    -------
    estimates, risks : ndarray, shape (S, H, W), float32
        One denoised image per shape, and its SURE per pixel (σ² units of ``values``).
    """
    z = np.ascontiguousarray(values, dtype=np.float32)
    height, width = z.shape
    reach = max(shape.reach for shape in shapes)
    radius = int(search_radius)
    pad = radius + reach
    candidates = _candidate_images(z, pad, noise_share, half_pixel)
    padded = candidates[0][1]
    rows, cols = height + 2 * reach, width + 2 * reach
    reference = padded[radius:radius + rows, radius:radius + cols]
    count = len(shapes)
    numerator = np.zeros((count, height, width), np.float32)
    denominator = np.zeros_like(numerator)
    direct = np.zeros_like(numerator)  # Σ_j w_ij ∂ỹ_j/∂y_i (a half-pixel candidate holds y_i)
    div_a = np.zeros_like(numerator)   # Σ_j ỹ_j ∂w_ij/∂y_i  (without the shape's factor)
    div_b = np.zeros_like(numerator)   # Σ_j ∂w_ij/∂y_i
    variance = np.float32(sigma * sigma)
    scale = np.float32(-1.0 / (h * h * variance))
    inner = np.s_[reach:reach + height, reach:reach + width]
    here = np.s_[pad:pad + height, pad:pad + width]

    def patch_noise(share_image):
        """Σ over each shape's patch of the pixels' noise (mean, σ² units · σ²)."""
        return [cv2.boxFilter(share_image, -1, shape.size, anchor=(-shape.left, -shape.top),
                              normalize=True, borderType=cv2.BORDER_CONSTANT) * variance
                for shape in shapes]

    reference_noise = None if noise_share is None else patch_noise(candidates[0][2])
    weight = np.empty((height, width), np.float32)
    active = np.empty((height, width), np.float32)
    for index, (stencil, source, source_share, source_variance) in enumerate(candidates):
        source_noise = None if noise_share is None else (
            reference_noise if index == 0 else patch_noise(source_share))
        offset = np.float32((1.0 + source_variance) * variance)
        # The same h relative to the patch distance's own noise, ∝ (1 + Σα²)σ²: a less noisy
        # candidate gets a proportionally narrower kernel (1 for whole pixels).
        narrowing = np.float32(2.0 / (1.0 + source_variance))
        for drow in range(-radius, radius + 1):
            for dcol in range(-radius, radius + 1):
                if index == 0 and drow == 0 and dcol == 0:
                    continue
                moved = source[radius + drow:radius + drow + rows,
                               radius + dcol:radius + dcol + cols]
                difference = reference - moved              # D(p) = y_p − ỹ_{p+δ}
                squared = difference * difference
                neighbour = moved[inner]                      # ỹ_{i+δ}
                centre_term = difference[inner]
                # ỹ_{i+δ} holds y_i with weight α where δ = −s for a stencil offset s.
                holds_centre = sum(alpha for (srow, scol), alpha in stencil
                                   if (srow, scol) == (-drow, -dcol))
                for s, shape in enumerate(shapes):
                    distance = cv2.boxFilter(squared, -1, shape.size,
                                             anchor=(-shape.left, -shape.top), normalize=True,
                                             borderType=cv2.BORDER_CONSTANT)[inner]
                    if noise_share is None:
                        distance -= offset
                    else:   # the expected noise of both patches
                        distance -= reference_noise[s][here]
                        distance -= source_noise[s][pad + drow:pad + drow + height,
                                                    pad + dcol:pad + dcol + width]
                    np.greater(distance, 0, out=active, casting="unsafe")
                    np.maximum(distance, 0, out=distance)
                    distance *= scale * narrowing
                    np.exp(distance, out=weight)
                    numerator[s] += weight * neighbour
                    denominator[s] += weight
                    if holds_centre:
                        direct[s] += np.float32(holds_centre) * weight
                    # ∂d/∂y_i · n/2: the reference's centre, and every pixel of patch j
                    # whose candidate value holds y_i (at i − δ − s, weight α).
                    gradient = centre_term
                    for (srow, scol), alpha in stencil:
                        if shape.contains(-drow - srow, -dcol - scol):
                            back = difference[reach - drow - srow:reach - drow - srow + height,
                                              reach - dcol - scol:reach - dcol - scol + width]
                            gradient = gradient - np.float32(alpha) * back
                    weight *= active
                    weight *= gradient
                    if narrowing != 1:
                        weight *= narrowing
                    div_a[s] += weight * neighbour
                    div_b[s] += weight
    estimates = np.empty_like(numerator)
    risks = np.empty_like(numerator)
    for s, shape in enumerate(shapes):
        # ∂w/∂y_i = −w/(hσ)² · (2/n) · gradient, where the weight is below one.
        factor = np.float32(scale * 2.0 / (shape.size[0] * shape.size[1]))
        total = denominator[s] + np.float32(centre_weight)
        estimate = (numerator[s] + np.float32(centre_weight) * z) / total
        divergence = (np.float32(centre_weight) + direct[s]
                      + factor * (div_a[s] - estimate * div_b[s]))
        divergence /= total
        estimates[s] = estimate
        local = variance if noise_share is None else variance * noise_share
        risks[s] = (z - estimate) ** 2 - local + 2.0 * local * divergence
    return estimates, risks


def denoise_nlm_sap(
    values: np.ndarray,
    *,
    shapes=DEFAULT_SHAPES,
    search_radius: int = 6,
    h: float | tuple[float, ...] = 1.0,
    sigma: float = 1.0,
    risk_window: int = 5,
    temperature: float = 0.3,
    noise_share: np.ndarray | None = None,
    half_pixel: bool = False,
) -> np.ndarray:
    """NLM-SAP: the shape-wise NLM estimates blended by their local SURE.

    Parameters
    ----------
    values : ndarray, shape (H, W)
        Image with white Gaussian noise of standard deviation ``sigma``.
    shapes, search_radius, sigma
        See :func:`nlm_sure`.
    h : float or sequence of float
        Filtering parameter(s) in units of ``sigma`` (see :func:`nlm_sure`); with several,
        every shape is run with every strength and SURE blends all the estimates.
    risk_window : int
        Side of the square over which each estimate's SURE is averaged (px): one pixel's
        SURE is as noisy as the pixel itself.
    temperature : float
        Aggregation weights exp(−(risk − smallest risk) / (temperature·σ²)); → 0 picks the
        best shape per pixel (Deledalle et al. found soft weights slightly better).
    noise_share : ndarray (H, W), optional
        See :func:`nlm_sure`.
    half_pixel : bool
        See :func:`nlm_sure`.

    Returns
    -------
    ndarray, shape (H, W), float32
    """
    if not shapes:
        raise ConfigError("NLM-SAP needs at least one patch shape.")
    strengths = tuple(np.atleast_1d(np.asarray(h, dtype=np.float64)).tolist())
    if (search_radius < 1 or not strengths or min(strengths) <= 0 or sigma <= 0
            or risk_window < 1 or temperature <= 0):
        raise ConfigError(f"NLM-SAP needs search_radius ≥ 1, h (each), sigma and temperature "
                          f"> 0 and risk_window ≥ 1; got {search_radius}, {h}, {sigma}, "
                          f"{temperature} and {risk_window}.")
    pairs = [nlm_sure(values, shapes, search_radius=search_radius, h=strength, sigma=sigma,
                      noise_share=noise_share, half_pixel=half_pixel) for strength in strengths]
    estimates = pairs[0][0] if len(pairs) == 1 else np.concatenate([e for e, _ in pairs])
    risks = pairs[0][1] if len(pairs) == 1 else np.concatenate([r for _, r in pairs])
    for s in range(len(risks)):
        risks[s] = cv2.boxFilter(risks[s], -1, (risk_window, risk_window),
                                 borderType=cv2.BORDER_REFLECT)
    risks -= risks.min(axis=0, keepdims=True)
    weights = np.exp(risks * np.float32(-1.0 / (temperature * sigma * sigma)))
    return (np.sum(weights * estimates, axis=0) / np.sum(weights, axis=0)).astype(np.float32)
