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


def nlm_sure(
    values: np.ndarray,
    shapes=DEFAULT_SHAPES,
    *,
    search_radius: int = 6,
    h: float = 1.0,
    sigma: float = 1.0,
    centre_weight: float = 1.0,
    noise_share: np.ndarray | None = None,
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
    padded = cv2.copyMakeBorder(z, pad, pad, pad, pad, cv2.BORDER_REFLECT)
    rows, cols = height + 2 * reach, width + 2 * reach
    reference = padded[radius:radius + rows, radius:radius + cols]
    count = len(shapes)
    numerator = np.zeros((count, height, width), np.float32)
    denominator = np.zeros_like(numerator)
    div_a = np.zeros_like(numerator)   # Σ_j y_j ∂w_ij/∂y_i  (without the shape's factor)
    div_b = np.zeros_like(numerator)   # Σ_j ∂w_ij/∂y_i
    variance = np.float32(sigma * sigma)
    scale = np.float32(-1.0 / (h * h * variance))
    offset = np.float32(2.0 * variance)
    inner = np.s_[reach:reach + height, reach:reach + width]
    share = None
    if noise_share is not None:
        # Σ over the patch of the pixels' noise shares, for every pixel of the padded image.
        share_padded = cv2.copyMakeBorder(np.ascontiguousarray(noise_share, np.float32),
                                          pad, pad, pad, pad, cv2.BORDER_REFLECT)
        share = [cv2.boxFilter(share_padded, -1, shape.size, anchor=(-shape.left, -shape.top),
                               normalize=True, borderType=cv2.BORDER_CONSTANT) * variance
                 for shape in shapes]
    weight = np.empty((height, width), np.float32)
    active = np.empty((height, width), np.float32)
    for drow in range(-radius, radius + 1):
        for dcol in range(-radius, radius + 1):
            if drow == 0 and dcol == 0:
                continue
            moved = padded[radius + drow:radius + drow + rows, radius + dcol:radius + dcol + cols]
            difference = reference - moved                  # y_i − y_{i+δ}
            squared = difference * difference
            neighbour = moved[inner]                          # y_{i+δ}
            centre_term = difference[inner]
            back = None
            if max(abs(drow), abs(dcol)) <= reach:            # y_i is also a pixel of patch j
                back = (padded[pad - drow:pad - drow + height, pad - dcol:pad - dcol + width]
                        - z)                                   # y_{i−δ} − y_i
            for s, shape in enumerate(shapes):
                distance = cv2.boxFilter(squared, -1, shape.size,
                                         anchor=(-shape.left, -shape.top), normalize=True,
                                         borderType=cv2.BORDER_CONSTANT)[inner]
                if share is None:
                    distance -= offset
                else:   # the expected noise of both patches
                    distance -= share[s][pad:pad + height, pad:pad + width]
                    distance -= share[s][pad + drow:pad + drow + height,
                                         pad + dcol:pad + dcol + width]
                np.greater(distance, 0, out=active, casting="unsafe")
                np.maximum(distance, 0, out=distance)
                distance *= scale
                np.exp(distance, out=weight)
                numerator[s] += weight * neighbour
                denominator[s] += weight
                gradient = (centre_term - back if back is not None
                            and shape.contains(-drow, -dcol) else centre_term)
                weight *= active
                weight *= gradient
                div_a[s] += weight * neighbour
                div_b[s] += weight
    estimates = np.empty_like(numerator)
    risks = np.empty_like(numerator)
    for s, shape in enumerate(shapes):
        # ∂w/∂y_i = −w/(hσ)² · (2/n) · gradient, where the weight is below one.
        factor = np.float32(scale * 2.0 / (shape.size[0] * shape.size[1]))
        total = denominator[s] + np.float32(centre_weight)
        estimate = (numerator[s] + np.float32(centre_weight) * z) / total
        divergence = (np.float32(centre_weight) + factor * (div_a[s] - estimate * div_b[s]))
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
                      noise_share=noise_share) for strength in strengths]
    estimates = pairs[0][0] if len(pairs) == 1 else np.concatenate([e for e, _ in pairs])
    risks = pairs[0][1] if len(pairs) == 1 else np.concatenate([r for _, r in pairs])
    for s in range(len(risks)):
        risks[s] = cv2.boxFilter(risks[s], -1, (risk_window, risk_window),
                                 borderType=cv2.BORDER_REFLECT)
    risks -= risks.min(axis=0, keepdims=True)
    weights = np.exp(risks * np.float32(-1.0 / (temperature * sigma * sigma)))
    return (np.sum(weights * estimates, axis=0) / np.sum(weights, axis=0)).astype(np.float32)
