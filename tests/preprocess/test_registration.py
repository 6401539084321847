"""Circle registration of a round specimen (the pollen grain's case) on analytic scenes."""

import numpy as np
import pytest
from scipy import ndimage

from semrecon.preprocess.denoise import denoise_image
from semrecon.preprocess.registration import (
    RegistrationError,
    fit_round_outline,
    register_series,
)


def grain_scene(centre_uv, radius_px=180.0, shape=(600, 720), *, seed=0, debris_above=True):
    """A textured bright disc on a noisy substrate strewn with debris; exact centre known.

    The disc's edge is area-integrated (4×4 samples per pixel) and blurred by σ = 0.8 px;
    its face carries a smooth random texture and a shading ramp, the substrate shot-like
    noise and small bright particles — a dense field of them just above the disc, as
    beside the pollen grain of ``../shared/data/pollen-tilt``.
    """
    rng = np.random.default_rng(seed)
    height, width = shape
    fine = 4
    v, u = (np.mgrid[0:height * fine, 0:width * fine] + 0.5) / fine - 0.5
    inside = ((u - centre_uv[0]) ** 2 + (v - centre_uv[1]) ** 2 <= radius_px ** 2)
    disc = inside.reshape(height, fine, width, fine).mean(axis=(1, 3))
    rows, cols = np.mgrid[0:height, 0:width]
    texture = ndimage.gaussian_filter(rng.normal(size=shape), 3.0)
    face = 0.62 + 2.5 * texture + 0.15 * (cols - centre_uv[0]) / radius_px
    substrate = np.full(shape, 0.30)
    spots = rng.uniform((0, 0), (width, height), size=(400, 2))
    if debris_above:
        field = rng.uniform((-1.0, -1.6), (1.0, -1.1), size=(300, 2)) * radius_px
        spots = np.vstack([spots, np.asarray(centre_uv) + field])
    for su, sv in spots:
        if np.hypot(su - centre_uv[0], sv - centre_uv[1]) > radius_px + 6:
            substrate += 0.3 * np.exp(-((cols - su) ** 2 + (rows - sv) ** 2)
                                      / (2 * rng.uniform(1.0, 2.5) ** 2))
    image = substrate * (1 - disc) + face * disc
    image = ndimage.gaussian_filter(image, 0.8) + rng.normal(0.0, 0.03, size=shape)
    return np.clip(image, 0.0, 1.0).astype(np.float32)


def test_circle_fit_finds_the_outline_centre_to_a_fraction_of_a_pixel():
    errors = []
    for seed, centre in enumerate([(360.3, 300.6), (343.8, 316.25), (380.0, 283.5)]):
        fit = fit_round_outline(grain_scene(centre, seed=seed))
        errors.append(np.hypot(fit.centre_uv[0] - centre[0], fit.centre_uv[1] - centre[1]))
        assert fit.radius_px == pytest.approx(180.0, abs=0.5)
        assert fit.coverage > 0.95
    print("centre errors px", np.round(errors, 3))
    assert max(errors) < 0.3


def test_circle_fit_is_the_same_in_a_crop_and_after_denoising():
    image = grain_scene((360.3, 300.6))
    full = fit_round_outline(image)
    crop = fit_round_outline(image[40:570, 120:620])
    assert crop.centre_uv[0] + 120 == pytest.approx(full.centre_uv[0], abs=0.05)
    assert crop.centre_uv[1] + 40 == pytest.approx(full.centre_uv[1], abs=0.05)
    denoised = fit_round_outline(denoise_image(image, method="nlm_vst"))
    shift = np.subtract(denoised.centre_uv, full.centre_uv)
    print("denoised - raw px", np.round(shift, 3))
    assert np.hypot(*shift) < 0.3


def test_circle_registration_recovers_the_drift_of_a_series():
    drift = np.array([(0.0, 0.0), (-24.4, 1.7), (-50.0, 0.9), (-63.6, -2.2)])
    start = np.array([395.0, 298.0])
    stack = np.stack([grain_scene(start + d, seed=k) for k, d in enumerate(drift)])
    registration = register_series(stack, method="circle", reference=0)
    found = registration.anchors_px - registration.anchors_px[0]
    print("drift error px", np.round(found - drift, 3))
    np.testing.assert_allclose(found, drift, atol=0.6)  # measured: 0.47 px at most
    assert registration.confidence.min() > 0.95


def test_a_scene_without_a_round_specimen_is_refused():
    rng = np.random.default_rng(3)
    flat = np.clip(0.3 + rng.normal(0, 0.03, (200, 240)), 0, 1).astype(np.float32)
    with pytest.raises(RegistrationError, match="frame 4: no round specimen"):
        fit_round_outline(flat, frame=4)
