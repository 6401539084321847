"""The noise model (Poisson–Gaussian fit, GAT and its exact unbiased inverse, unclipping)
and NLM-SAP (per-shape NLM, its SURE, the risk-weighted blend) against analytic cases."""

import numpy as np
import pytest
from scipy import ndimage

from semrecon.core.errors import ConfigError
from semrecon.preprocess.nlm_sap import DEFAULT_SHAPES, denoise_nlm_sap, nlm_sure
from semrecon.preprocess.noise import NoiseModel, estimate_noise_model

from .synthetic import specimen_scene


def _poisson_gaussian(clean, slope, black, amplifier, seed):
    """x = black + slope·Poisson((clean − black)/slope) + N(0, amplifier²)."""
    rng = np.random.default_rng(seed)
    counts = rng.poisson(np.maximum(clean - black, 0.0) / slope)
    return black + slope * counts + rng.normal(0.0, amplifier, clean.shape)


def test_noise_model_is_fitted_from_one_image():
    clean, _ = specimen_scene((160, 200), noise=0.0, seed=3)
    slope, black, amplifier = 2e-3, 0.03, 0.01
    noisy = _poisson_gaussian(clean.astype(np.float64), slope, black, amplifier, 1)
    model = estimate_noise_model(np.clip(noisy, 0, 1))
    assert model is not None
    assert model.slope == pytest.approx(slope, rel=0.25)
    # var(x) = a·x + b with b = s² − a·μ: check the predicted σ at two grey levels.
    for grey in (0.05, 0.6):
        truth = np.sqrt(slope * (grey - black) + amplifier ** 2)
        assert model.sigma(grey) == pytest.approx(truth, rel=0.15)
    assert estimate_noise_model(np.full((64, 64), 0.3, np.float32)) is None


def test_noise_model_is_fitted_on_a_small_specimen():
    # A tip crop: the bright specimen is 5 % of the image (~800 px), too few for 12 bins of
    # 120 px; the bins shrink to fit instead of giving up (the foreground went unfiltered).
    rows, cols = np.mgrid[0:128, 0:128]
    disk = (rows - 64.0) ** 2 + (cols - 60.0) ** 2 <= 16.0 ** 2
    clean = np.where(disk, 0.3 + 0.25 * (cols - 44) / 32.0, 0.03)
    slope = 1e-3
    noisy = _poisson_gaussian(clean, slope, 0.02, 0.003, 7)
    model = estimate_noise_model(np.clip(noisy, 0, 1))
    assert model is not None
    assert model.slope == pytest.approx(slope, rel=0.3)


def test_exact_unbiased_inverse_removes_the_low_count_bias():
    model = NoiseModel(slope=0.01, intercept=0.01 ** 2 - 0.01 * 0.0, black_level=0.0)
    rng = np.random.default_rng(0)
    for mean_counts in (0.5, 2.0, 20.0):
        x = 0.01 * rng.poisson(mean_counts, 400_000) + rng.normal(0, 0.01, 400_000)
        expected = np.mean(model.stabilise(x))   # what an ideal denoiser returns: E[GAT]
        exact = float(model.unstabilise(np.array([expected]))[0])
        algebraic = float(model.unstabilise_algebraic(np.array([expected]))[0])
        assert exact == pytest.approx(0.01 * mean_counts, abs=0.02 * 0.01 * mean_counts + 2e-4)
        if mean_counts <= 2.0:   # the algebraic inverse is biased where counts are low
            assert abs(algebraic - 0.01 * mean_counts) > 5 * abs(exact - 0.01 * mean_counts)


def test_unclip_recovers_the_mean_behind_a_saturated_average():
    model = NoiseModel(slope=1e-3, intercept=1e-4, black_level=0.0)
    rng = np.random.default_rng(2)
    for truth in (0.97, 1.0, 1.02):
        samples = np.minimum(rng.normal(truth, model.sigma(truth), 200_000), 1.0)
        recovered = float(model.unclip(np.array([samples.mean()]), low=None, high=1.0)[0])
        assert recovered == pytest.approx(min(truth, 1.0), abs=3e-3)


@pytest.mark.parametrize("half_pixel", [False, True])
def test_nlm_sure_divergence_matches_finite_differences(half_pixel):
    rng = np.random.default_rng(4)
    values = rng.normal(0.0, 1.0, (14, 14)) + np.where(np.arange(14) < 7, 0.0, 4.0)
    estimates, risks = nlm_sure(values, search_radius=3, half_pixel=half_pixel)
    for row, col in ((7, 6), (6, 7)):
        step = 1e-2
        plus, minus = values.copy(), values.copy()
        plus[row, col] += step
        minus[row, col] -= step
        numeric = (nlm_sure(plus, search_radius=3, half_pixel=half_pixel)[0][:, row, col]
                   - nlm_sure(minus, search_radius=3, half_pixel=half_pixel)[0][:, row, col]
                   ) / (2 * step)
        for s in range(len(DEFAULT_SHAPES)):
            divergence = (risks[s, row, col] - (values[row, col] - estimates[s, row, col]) ** 2
                          + 1.0) / 2.0
            assert divergence == pytest.approx(numeric[s], abs=2e-3)


def test_sure_predicts_the_true_error_and_half_patches_win_at_a_tip():
    # A bright wedge (a tip) on a dark background, 12 σ of contrast, white noise σ = 1.
    rows, cols = np.mgrid[0:96, 0:128]
    clean = 12.0 * ((cols > 30) & (np.abs(rows - 48) < 0.4 * (cols - 30)))
    noisy = clean + np.random.default_rng(6).normal(0.0, 1.0, clean.shape)
    estimates, risks = nlm_sure(noisy)
    errors = [np.mean((estimate - clean) ** 2) for estimate in estimates]
    for s in range(len(DEFAULT_SHAPES)):
        # SURE is unbiased but as noisy as the data: one pixel's SURE scatters by ≈ √2 σ²,
        # so the mean over 12 288 pixels by ≈ 0.013 σ²; allow about three times that.
        assert np.mean(risks[s]) == pytest.approx(errors[s], abs=0.04)
    blended = np.mean((denoise_nlm_sap(noisy) - clean) ** 2)
    # Measured: 0.029 against 0.042 for the 5×5 square alone and ≥ 0.033 for any one shape.
    assert blended < 0.8 * errors[0] and blended < min(errors)


def test_sure_chooses_the_strength_locally_with_several_h():
    # Left a smooth ramp, right a texture of 1.2 σ (white noise σ = 1): the large h flattens
    # the ramp better, the small h keeps the texture; with both, SURE picks per region, so
    # the blend beats h = 1 on the ramp and h = 2 on the texture (measured: ramp 0.0093
    # against 0.0125 for h = 1, texture 0.289 against 0.321 for h = 2).
    rows, cols = np.mgrid[0:96, 0:128]
    texture = 10.0 + 1.2 * np.sin(2 * np.pi * cols / 7.0) * np.sin(2 * np.pi * rows / 9.0)
    clean = np.where(cols < 64, 10.0 + 0.02 * cols, texture)
    noisy = clean + np.random.default_rng(3).normal(0.0, 1.0, clean.shape)
    ramp, textured = np.s_[:, :60], np.s_[:, 68:]
    errors = {h: (denoise_nlm_sap(noisy, h=h) - clean) ** 2 for h in (1.0, 2.0, (1.0, 2.0))}
    assert np.mean(errors[(1.0, 2.0)][ramp]) < 0.85 * np.mean(errors[1.0][ramp])
    assert np.mean(errors[(1.0, 2.0)][textured]) < 0.95 * np.mean(errors[2.0][textured])
    assert np.array_equal(denoise_nlm_sap(noisy[:32, :32], h=(1.0,)),
                          denoise_nlm_sap(noisy[:32, :32], h=1.0))
    with pytest.raises(ConfigError, match="h"):
        denoise_nlm_sap(noisy, h=(1.0, -1.0))


def test_half_pixel_candidates_find_more_twins_along_a_blurred_edge():
    # A bright wedge with sub-pixel (area-sampled, blurred) diagonal edges, 12 σ of
    # contrast: the candidates sampled half a pixel off add twins whose edge lies where
    # the pixel's does. Measured: blended MSE 0.0234 against 0.0277 (seed 6).
    fine_rows, fine_cols = np.mgrid[0:96 * 8, 0:128 * 8] / 8.0
    wedge = 12.0 * ((fine_cols > 30) & (np.abs(fine_rows - 48) < 0.4 * (fine_cols - 30)))
    clean = ndimage.gaussian_filter(wedge.reshape(96, 8, 128, 8).mean(axis=(1, 3)), 0.6)
    noisy = clean + np.random.default_rng(6).normal(0.0, 1.0, clean.shape)
    estimates, risks = nlm_sure(noisy, half_pixel=True)
    for s in range(len(DEFAULT_SHAPES)):   # SURE stays unbiased with the new candidates
        assert np.mean(risks[s]) == pytest.approx(np.mean((estimates[s] - clean) ** 2),
                                                  abs=0.04)
    whole = np.mean((denoise_nlm_sap(noisy) - clean) ** 2)
    half = np.mean((denoise_nlm_sap(noisy, half_pixel=True) - clean) ** 2)
    assert half < 0.92 * whole
