"""Averaging, denoising, segmentation, nulling and cropping on analytic images."""

import numpy as np
import pytest
from scipy import ndimage

from semrecon.core import AffineCamera, CentralCamera, ConfigError
from semrecon.preprocess.averaging import average_frames, estimate_shift
from semrecon.preprocess.crop import (
    anchor_centred_box,
    check_crop_box,
    crop_anchor,
    crop_camera,
    crop_image,
)
from semrecon.preprocess.denoise import (
    NoiseModel,
    denoise_nlm,
    estimate_noise_model,
    estimate_noise_sigma,
)
from semrecon.preprocess.segment import (
    SegmentationError,
    combine_with_user_mask,
    mask_iou,
    null_background,
    segment_foreground,
)
from tests.preprocess.synthetic import blob_scene, specimen_scene


def _psnr(a, b):
    return 10 * np.log10(1.0 / np.mean((np.asarray(a, float) - b) ** 2))


def test_averaging_lowers_noise_by_root_n_and_align_undoes_drift():
    clean = blob_scene((64, 80))
    rng = np.random.default_rng(0)
    frames = clean + rng.normal(0, 0.05, (16, 64, 80))
    averaged = average_frames(frames)
    assert np.std(averaged - clean) == pytest.approx(0.05 / 4, rel=0.1)
    drifting = np.stack([blob_scene((64, 80), (0.4 * k, -0.3 * k)) for k in range(8)])
    assert estimate_shift(drifting[0], drifting[5]) == pytest.approx((2.0, -1.5), abs=0.2)
    sharp = average_frames(drifting, align=True)
    blurred = average_frames(drifting)
    inner = np.s_[8:-8, 8:-8]
    assert np.abs(sharp - drifting[0])[inner].mean() < 0.3 * np.abs(blurred - drifting[0])[
        inner].mean()
    with pytest.raises(ConfigError, match="method must be one of"):
        average_frames(frames, method="mode")


def test_noise_model_recovers_poisson_plus_gaussian_noise():
    clean, _ = specimen_scene((120, 160), noise=0.0)
    rng = np.random.default_rng(1)
    electrons = 300.0  # counts per unit grey level: var = x / 300 + 1e-5
    noisy = rng.poisson(clean * electrons) / electrons + rng.normal(0, np.sqrt(1e-5), clean.shape)
    model = estimate_noise_model(noisy)
    assert isinstance(model, NoiseModel)
    assert model.slope == pytest.approx(1 / electrons, rel=0.25)
    assert model.sigma(0.5) == pytest.approx(np.sqrt(0.5 / electrons + 1e-5), rel=0.15)
    # The one-σ estimate sees mostly the dark background and misses the specimen's noise.
    assert estimate_noise_sigma(noisy) < 0.6 * model.sigma(0.5)


def test_nlm_with_variance_stabilisation_beats_one_sigma_nlm_on_shot_noise():
    clean, _ = specimen_scene((120, 160), noise=0.0)
    rng = np.random.default_rng(2)
    noisy = np.clip(rng.poisson(clean * 300.0) / 300.0, 0, 1).astype(np.float32)
    before = _psnr(noisy, clean)
    stabilised = _psnr(denoise_nlm(noisy), clean) - before
    plain = _psnr(denoise_nlm(noisy, method="nlm_plain"), clean) - before
    opencv = _psnr(denoise_nlm(noisy, method="nlm_opencv"), clean) - before
    assert stabilised > 6.0 and stabilised > plain + 1.0 and opencv > 3.0


def test_nlm_on_gaussian_noise_uses_the_estimated_sigma():
    clean = blob_scene((96, 96))
    noisy = clean + np.random.default_rng(3).normal(0, 0.05, clean.shape).astype(np.float32)
    assert estimate_noise_sigma(noisy) == pytest.approx(0.05, rel=0.15)
    gain = _psnr(denoise_nlm(noisy, method="nlm_plain"), clean) - _psnr(noisy, clean)
    assert gain > 5.0


@pytest.mark.parametrize("noise", [0.02, 0.08])
def test_canny_segmentation_finds_a_specimen_that_leaves_the_frame(noise):
    image, truth = specimen_scene(noise=noise)
    mask = segment_foreground(image)
    assert mask_iou(mask, truth) > 0.97
    coarse = segment_foreground(image, refine_boundary=False)  # edge pixels as boundary
    assert mask_iou(mask, truth) > mask_iou(coarse, truth)
    assert mask_iou(segment_foreground(image, method="threshold"), truth) > 0.95


def test_user_mask_removes_what_segmentation_kept_and_is_refused_when_empty():
    image, truth = specimen_scene()
    automatic = segment_foreground(image)
    keep_left = np.zeros_like(truth)
    keep_left[:, :80] = True
    combined = combine_with_user_mask(automatic, keep_left, frame=2)
    assert combined.any() and not combined[:, 80:].any()
    with pytest.raises(SegmentationError, match="frame 2: user mask is empty"):
        combine_with_user_mask(automatic, np.zeros_like(truth), frame=2)
    with pytest.raises(SegmentationError, match=r"frame 2: .* do not overlap"):
        combine_with_user_mask(automatic, ~automatic, frame=2)
    assert combine_with_user_mask(None, keep_left).sum() == keep_left.sum()


def _tube_with_a_gap_in_its_outline(seed=0):
    """A tube running from its silhouette (left) out of the top, right and bottom borders of
    a 96×96 frame; about row 48 its rim rises over up to 61 px instead of 1, so Canny finds
    no edge there for 5 rows (wider than the closing bridges) and the outline has a gap."""
    v, u = np.mgrid[:96, :96]
    depth = u - 30 - 4 * np.sin(v / 9.0)  # px inside the silhouette
    truth = depth >= 0
    image = np.where(truth, 0.45 + 0.05 * np.sin(u / 5.0) * np.cos(v / 7.0), 0.02)
    width = 1.0 + 60.0 * np.exp(-(((v - 48) / 10.0) ** 2))
    image = 0.02 + (image - 0.02) * np.clip(depth / width, 0.0, 1.0)
    image = ndimage.gaussian_filter(image, 0.8)
    image = image + np.random.default_rng(seed).normal(0, 0.003, image.shape)
    return image.astype(np.float32), truth


def test_a_gap_in_the_outline_does_not_lose_the_specimen():
    # Without the bright-region rescue (_leaked_regions) the fill runs out through the gap
    # and nothing is found (measured: SegmentationError); with it IoU 0.977 (the slow rim's
    # faint part is below the background level and stays out).
    image, truth = _tube_with_a_gap_in_its_outline()
    assert mask_iou(segment_foreground(image), truth) >= 0.95


def _body_with_a_saturated_band(ramp_px=16, seed=0):
    """A grey body (rows 10–59, from column 24 out of the right border) above a band at the
    clip level (rows 60–71) whose left end fades out over ``ramp_px`` px, so no edge closes
    it there: the frame-285 case of the nanotube, where the fill stopped at the band's inner
    edge. True mask: the body and the band where it is at least half bright."""
    v, u = np.mgrid[:96, :96]
    body = (u >= 24) & (v >= 10) & (v < 60)
    image = np.where(body, 0.45 + 0.05 * np.sin(u / 5.0) * np.cos(v / 7.0), 0.02)
    band = (v >= 60) & (v < 72) & (u >= 24 - ramp_px)
    level = np.clip((u - (24 - ramp_px)) / ramp_px, 0.0, 1.0)
    image = np.where(band, 0.02 + 0.98 * level, image)
    image = ndimage.gaussian_filter(image, 0.8)
    image = image + np.random.default_rng(seed).normal(0, 0.003, image.shape)
    truth, flat = body | (band & (level >= 0.5)), band & (level >= 1)
    return np.clip(image, 0, 1).astype(np.float32), truth, flat


def test_a_saturated_band_outside_the_filled_outline_is_kept():
    # Before _grow_into_bright: IoU 0.827, 20 % of the flat band kept (the fill's inner
    # edge); with it IoU 0.987 and all of it.
    image, truth, flat = _body_with_a_saturated_band()
    mask = segment_foreground(image)
    assert mask[flat].all()
    assert mask_iou(mask, truth) >= 0.97


def test_growing_into_bright_pixels_adds_bands_not_rims():
    from semrecon.preprocess.segment import _grow_into_bright

    smoothed = np.full((40, 40), 0.02)
    smoothed[5:20, 5:35] = 0.5  # the mask's body
    smoothed[20:30, 5:35] = 1.0  # a 10 px band the mask missed
    smoothed[5:20, 35] = 1.0  # a 1 px rim (the blur past an edge)
    mask = np.zeros((40, 40), bool)
    mask[5:20, 5:35] = True
    grown = _grow_into_bright(mask, smoothed, 0.02)
    assert grown[mask].all() and not grown[:, 35].any()
    # All of the band but a few pixels at its four corners, which the opening's disk misses
    # (the boundary refinement re-thresholds there later).
    missed = np.argwhere(~grown[20:30, 5:35])
    assert len(missed) <= 12
    assert np.all((np.minimum(missed[:, 0], 9 - missed[:, 0]) <= 1)
                  & (np.minimum(missed[:, 1], 29 - missed[:, 1]) <= 1))
    assert grown.sum() == mask.sum() + 10 * 30 - len(missed)


def test_border_pieces_close_as_a_whole():
    from semrecon.preprocess.segment import _close_along_border

    # A top row crossed by an edge at column 4: left of it dark (outside), right of it
    # bright but for a dark stretch (a shadow inside the specimen): the whole right piece
    # closes, the left one stays open.
    edges = np.zeros((6, 12), bool)
    edges[:, 4] = True
    bright = np.zeros((6, 12), bool)
    bright[:, 5:] = True
    bright[0, 6:8] = False
    closed = _close_along_border(edges, bright)
    assert closed[0, 5:].all() and not closed[0, :4].any()


def test_blank_image_and_nothing_found_are_refused_by_frame():
    with pytest.raises(SegmentationError, match=r"frame 4: the image is blank \(every pixel "
                                                 r"is 0\)"):
        segment_foreground(np.zeros((32, 32), np.float32), frame=4)
    noise = np.random.default_rng(0).normal(0.3, 0.01, (64, 64)).astype(np.float32)
    with pytest.raises(SegmentationError, match="frame 1: background segmentation found no"):
        segment_foreground(noise, frame=1)


def test_null_background():
    image = np.full((4, 5), 0.6, np.float32)
    mask = np.zeros((4, 5), bool)
    mask[1:3, 1:4] = True
    nulled = null_background(image, mask)
    assert nulled[mask].min() == pytest.approx(0.6) and nulled[~mask].max() == 0.0


def test_crop_moves_the_anchor_and_the_principal_point():
    image = np.arange(48.0).reshape(6, 8)
    box = (2, 1, 4, 3)
    assert crop_image(image, box)[0, 0] == image[1, 2]
    assert crop_anchor((5.3, 2.7), box) == pytest.approx((3.3, 1.7))
    affine = crop_camera(AffineCamera.from_pixel_size(100.0, 8, 6), box)
    assert (affine.width, affine.height) == (4, 3)
    central = crop_camera(CentralCamera.from_pivot_distance(1e7, 100.0, 8, 6), box)
    assert central.principal_point_px == pytest.approx((3.5 - 2, 2.5 - 1))
    centred = anchor_centred_box((5.4, 3.6), (4, 4), (8, 6))
    assert centred == (3, 2, 4, 4)
    assert crop_anchor((5.4, 3.6), centred) == pytest.approx((2.4, 1.6))


@pytest.mark.parametrize("box", [(5, 0, 4, 3), (-1, 0, 2, 2), (0, 4, 8, 3)])
def test_crop_outside_the_frame_is_refused(box):
    with pytest.raises(ConfigError, match=r"frame 3: the crop \(U0, V0, W, H\) = .* reaches "
                                          r"outside the 8×6 px image"):
        check_crop_box(box, 8, 6, frame=3)


def test_crop_box_must_be_integers():
    with pytest.raises(ConfigError, match="crop must be four integers"):
        check_crop_box((0.5, 0, 2, 2), 8, 6)
    with pytest.raises(ConfigError, match="crop size must be positive"):
        check_crop_box((0, 0, 0, 2), 8, 6)


def test_user_region_closes_contours_on_a_textured_substrate():
    """The paper's manual step: on texture everywhere, the drawn region is what is kept."""
    textured = blob_scene((96, 128), count=400)
    v, u = np.mgrid[0:96, 0:128]
    region = (u - 60) ** 2 + (v - 48) ** 2 <= 30 ** 2
    mask = segment_foreground(textured, region=region)
    assert not (mask & ~region).any()
    # Nearly all of it: the half-maximum refinement still trims dark pixels along the
    # drawn outline, which is no real edge here.
    assert mask_iou(mask, region) > 0.9


def _blurred_disk(brightness, radius=12.0, size=64, blur_px=0.7):
    """A disk of the given brightness on a 0.02 background, area-integrated (8×8 samples
    per pixel), beam-blurred and clipped to [0, 1]; and its pixel-centre truth mask."""
    fine = (np.arange(size * 8) + 0.5) / 8 - 0.5
    centre = (size - 1) / 2 + 0.3
    inside = (fine[:, None] - centre) ** 2 + (fine[None, :] - centre) ** 2 <= radius ** 2
    coverage = inside.reshape(size, 8, size, 8).mean(axis=(1, 3))
    image = np.clip(0.02 + brightness * ndimage.gaussian_filter(coverage, blur_px), 0, 1)
    grid = np.arange(size)
    truth = (grid[:, None] - centre) ** 2 + (grid[None, :] - centre) ** 2 <= radius ** 2
    return image.astype(np.float32), truth


def test_boundary_of_a_saturated_rim_is_not_pushed_out_by_the_blur():
    from semrecon.preprocess.segment import _refine_boundary

    # Measured IoU (half of the clipped peak → clip-aware level): B = 0.6: 0.996 → 0.996
    # (nothing clipped, the rule is unchanged); B = 1.5: 0.950 → 0.978; B = 4: 0.868 →
    # 0.917 (there even the saturated disk reaches 0.3 px beyond the edge).
    for brightness, least in ((0.6, 0.99), (1.5, 0.97), (4.0, 0.9)):
        image, truth = _blurred_disk(brightness)
        coarse = ndimage.binary_dilation(truth, iterations=1)
        half_max = mask_iou(_refine_boundary(image.astype(np.float64), coarse, 2), truth)
        aware = mask_iou(segment_foreground(image, noise_sigma=0.005), truth)
        assert aware >= least
        if brightness > 1:
            assert aware >= half_max + 0.02


def test_boundary_band_by_distances_is_the_band_of_disks():
    """The half-maximum band from Euclidean distances equals the one from disk erosion and
    dilation (outside the image counting as background), for masks touching the border."""
    from skimage import morphology

    from semrecon.preprocess.segment import _refine_boundary

    def by_disks(image, mask, band):
        near, far = morphology.disk(band), morphology.disk(3 * band)
        eroded, dilated = ndimage.binary_erosion(mask, near), ndimage.binary_dilation(mask, near)
        outside = ndimage.binary_dilation(mask, far) & ~dilated
        background = float(np.median(image[outside]))
        peak = ndimage.maximum_filter(np.where(dilated, image, -np.inf), size=5)
        refined = mask.copy()
        band_pixels = dilated & ~eroded
        refined[band_pixels] = image[band_pixels] > (0.5 * (peak + background))[band_pixels]
        return ndimage.binary_fill_holes(refined)

    rng = np.random.default_rng(1)
    for k in range(4):
        mask = ndimage.gaussian_filter(rng.normal(size=(120, 160)), 8) > 0.005 * (k - 2)
        mask[:, :3] |= k % 2 == 1
        image = mask * 0.6 + 0.3 + rng.normal(0, 0.05, mask.shape)
        for band in (1, 2, 6):
            assert np.array_equal(_refine_boundary(image, mask, band), by_disks(image, mask, band))
