"""Non-local-means denoising (NanoNeRF Sec. II-B: "we employ NLM to denoise the images").

SEM noise is Poisson shot noise plus Gaussian amplifier noise, ``var = a·x + b``
(:mod:`semrecon.preprocess.noise`), so a bright specimen on the dark vacuum carries ten
times the background's noise: one σ for the whole image — what
``skimage.restoration.estimate_sigma`` returns, dominated by the background — leaves the
specimen almost untouched. The default (``"nlm"``) therefore

1. estimates (a, b) and the black level from the image itself
   (:func:`~semrecon.preprocess.noise.estimate_noise_model`),
2. applies the generalised Anscombe transform, after which the noise is ≈ N(0, 1), so
   one filtering strength fits the vacuum, the faces and the bright rims alike,
3. denoises there by NLM with shape-adaptive patches (NLM-SAP,
   :mod:`semrecon.preprocess.nlm_sap`: 5×5, 3×3 and four half-patches, 13×13 search window,
   h = 1.0 σ, blended per pixel by their SURE) — the half-patches are what denoises the
   specimen's edges, where square patches find no twins,
4. transforms back with the exact unbiased inverse (Mäkitalo & Foi 2013) and undoes the
   bias that averaging leaves next to saturated (clipped) pixels.

Other methods, kept for comparison (``benchmarks/bench_preprocess.py`` prints them all):
``"nlm_subpixel"`` — the default with half-pixel candidates as well (the search window
sampled at half-pixel steps by cubic interpolation; :mod:`~semrecon.preprocess.nlm_sap`):
more twins along oblique specimen edges, ≈ 0.7 dB more than ``"nlm"`` on the simulated tip
crops (6.0 dB, issue 5's target) at about four times the time;
``"nlm_hsure"`` — the default with two filtering strengths, h = 1 and 2 σ, every shape run
with both and SURE choosing among all twelve estimates per pixel (small h keeps texture,
large h flattens faces): ≈ 0.2 dB more than ``"nlm"`` on the simulated tip crops at twice
the time;
``"nlm_vst"`` — steps 1, 2, 4 with scikit-image's fast NLM (5×5 patches, 13×13 search,
h = 0.8 σ) in step 3, about twenty times faster than ``"nlm"``; ``"nlm_plain"`` — the
paper's step as usually implemented: scikit-image NLM on the raw grey levels with one σ
from ``estimate_sigma``; ``"nlm_opencv"`` — OpenCV's ``fastNlMeansDenoising`` on the
stabilised image quantised to 8 bit (7×7 patches, 21×21 search, h = 1.0 σ).
"""

from __future__ import annotations

from typing import Literal

import cv2
import numpy as np
from skimage.restoration import denoise_nl_means, estimate_sigma

from semrecon.core.errors import ConfigError
from semrecon.preprocess.nlm_sap import denoise_nlm_sap
from semrecon.preprocess.noise import NoiseModel, check_image, estimate_noise_model

__all__ = [
    "DENOISE_METHODS",
    "NoiseModel",
    "denoise_image",
    "denoise_nlm",
    "estimate_noise_model",
    "estimate_noise_sigma",
]

DENOISE_METHODS = ("nlm", "nlm_subpixel", "nlm_hsure", "nlm_vst", "nlm_plain", "nlm_opencv", "none")
_NLM_METHODS = DENOISE_METHODS[:-1]
#: Default h (in units of the noise σ) per method.
_STRENGTH = {"nlm": 1.0, "nlm_subpixel": 1.0, "nlm_hsure": 1.0, "nlm_vst": 0.8,
             "nlm_plain": 0.8, "nlm_opencv": 1.0}
#: The strengths (× h) that ``"nlm_hsure"`` lets SURE choose between.
_HSURE_STRENGTHS = (1.0, 2.0)


def estimate_noise_sigma(image) -> float:
    """Standard deviation of the image's noise (in [0, 1] grey units).

    Donoho & Johnstone's robust median estimator on the finest diagonal wavelet band
    (``skimage.restoration.estimate_sigma``): insensitive to the image's own structure.
    """
    image = check_image(image)
    return float(estimate_sigma(image.astype(np.float64), channel_axis=None))


def _clip_levels(image: np.ndarray) -> tuple[float | None, float | None]:
    """Which ends of [0, 1] the image is saturated at (≥ 0.1 % of its pixels there)."""
    share = 1e-3 * image.size
    low = 0.0 if np.count_nonzero(image <= 0.0) >= share else None
    high = 1.0 if np.count_nonzero(image >= 1.0) >= share else None
    return low, high


def _nlm_core(values: np.ndarray, method: str, noise: float, strength: float,
              clipped: np.ndarray | None = None) -> np.ndarray:
    """Step 3 on an image with white noise of σ = ``noise`` (none where ``clipped``)."""
    if method in ("nlm", "nlm_subpixel", "nlm_hsure"):
        share = None if clipped is None else np.where(clipped, 0.0, 1.0)
        h = (tuple(strength * k for k in _HSURE_STRENGTHS) if method == "nlm_hsure"
             else strength)
        return denoise_nlm_sap(values, h=h, sigma=noise, noise_share=share,
                               half_pixel=method == "nlm_subpixel").astype(np.float64)
    if method == "nlm_opencv":
        low, high = float(values.min()), float(values.max())
        scale = 255.0 / max(high - low, 1e-12)
        quantised = np.round((values - low) * scale).astype(np.uint8)
        out = cv2.fastNlMeansDenoising(quantised, None, h=float(strength * noise * scale),
                                       templateWindowSize=7, searchWindowSize=21)
        return out.astype(np.float64) / scale + low
    return denoise_nl_means(values, h=strength * noise, sigma=noise, fast_mode=True,
                            patch_size=5, patch_distance=6, channel_axis=None)


def denoise_nlm(
    image,
    *,
    method: Literal["nlm", "nlm_subpixel", "nlm_hsure", "nlm_vst", "nlm_plain",
                    "nlm_opencv"] = "nlm",
    sigma: float | None = None,
    model: NoiseModel | None = None,
    strength: float | None = None,
    frame: int | None = None,
) -> np.ndarray:
    """Non-local-means denoising of a grey image in [0, 1].

    Parameters
    ----------
    image : array_like, shape (H, W)
    method : {"nlm", "nlm_subpixel", "nlm_hsure", "nlm_vst", "nlm_plain", "nlm_opencv"}
        See the module notes. All but ``"nlm_plain"`` fall back to a single σ where no
        signal-dependent model can be fitted.
    sigma : float, optional
        Force one noise standard deviation (grey units) instead of a noise model.
    model : NoiseModel, optional
        Use this noise model instead of estimating one (e.g. one fitted to a whole series).
    strength : float, optional
        h as a multiple of the noise σ (defaults: 1.0 for ``"nlm"`` and ``"nlm_opencv"``,
        0.8 for the scikit-image methods; ``"nlm_hsure"`` uses 1 and 2 times it).
    frame : int, optional
        Names the frame in error messages.

    Returns
    -------
    ndarray, shape (H, W), float32 in [0, 1]
    """
    image = check_image(image, frame)
    if method not in _NLM_METHODS:
        raise ConfigError(f"method must be one of {_NLM_METHODS}, got {method!r}.")
    if sigma is not None and not (np.isfinite(sigma) and sigma >= 0):
        raise ConfigError(f"sigma must be a non-negative number, got {sigma!r}.")
    if strength is not None and not (np.isfinite(strength) and strength > 0):
        raise ConfigError(f"strength must be a positive number, got {strength!r}.")
    strength = _STRENGTH[method] if strength is None else float(strength)
    values = image.astype(np.float64)
    if sigma is None and model is None and method != "nlm_plain":
        model = estimate_noise_model(values)
    if sigma is None and model is not None:
        low, high = _clip_levels(image)
        clipped = None
        if low is not None or high is not None:
            clipped = (image <= (-1.0 if low is None else low)) | (
                image >= (2.0 if high is None else high))
        out = _nlm_core(model.stabilise(values), method, 1.0, strength, clipped)
        out = model.unclip(model.unstabilise(out), low=low, high=high)
    else:
        noise = estimate_noise_sigma(image) if sigma is None else float(sigma)
        if noise == 0:
            return image.copy()
        out = _nlm_core(values, method, noise, strength)
    return np.clip(out, 0.0, 1.0).astype(np.float32)


def denoise_image(image, *, method: Literal["nlm", "nlm_subpixel", "nlm_hsure", "nlm_vst",
                                            "nlm_plain", "nlm_opencv", "none"] = "nlm",
                  frame: int | None = None) -> np.ndarray:
    """Dispatch on ``method``; ``"none"`` returns the image unchanged (as float32)."""
    if method not in DENOISE_METHODS:
        raise ConfigError(f"denoise method must be one of {DENOISE_METHODS}, got {method!r}.")
    if method == "none":
        return check_image(image, frame).copy()
    return denoise_nlm(image, method=method, frame=frame)
