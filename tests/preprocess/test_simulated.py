"""Issue 5's figures on the virtual SEM (default noise and texture, small sizes).

One series serves all three: the default ATEC-FM cantilever under the paper's J at 1000×,
18 views over 360° (20° apart), 128×128 px, the tip apex (the anchor) displaced in each
view by an in-situ error of N(0, 0.8 px) per axis clipped to ±2 px (the paper's fine
positioning keeps it within 2 px). ``benchmarks/bench_preprocess.py`` prints the same
figures for other step sizes and for the paper's 300×300 crops.
"""

import numpy as np
import pytest

from semrecon.core import PAPER_JACOBIAN_PX_PER_NM, AffineCamera
from semrecon.geometry import PAPER_ROTATION_AXIS, default_t0_nm, rotation_series_pose
from semrecon.preprocess import TrackingConfig, track_series
from semrecon.preprocess.denoise import denoise_nlm
from semrecon.preprocess.model_tracking import model_specimen, render_model_views, track_with_model
from semrecon.preprocess.segment import mask_iou, segment_foreground
from semrecon.sem import SemSettings, frame_rng, get_specimen, render_view
from semrecon.sem.specimens import specimen_record

SIZE, VIEWS, STEP_DEG, SEED = 128, 18, 20.0, 11


@pytest.fixture(scope="module")
def series():
    specimen = get_specimen("cantilever")
    camera = AffineCamera(PAPER_JACOBIAN_PX_PER_NM, SIZE, SIZE)
    t0 = default_t0_nm(camera)
    rng = np.random.default_rng(SEED)
    anchors = (SIZE - 1) / 2 + np.clip(rng.normal(0.0, 0.8, size=(VIEWS, 2)), -2.0, 2.0)
    views = [render_view(specimen, camera,
                         rotation_series_pose(k * STEP_DEG, PAPER_ROTATION_AXIS, t0),
                         anchor_px=tuple(anchors[k]), settings=SemSettings(),
                         rng=frame_rng(SEED, k)) for k in range(VIEWS)]
    denoised = [denoise_nlm(v.image) for v in views]
    return views, denoised, anchors


def _psnr(image, reference):
    return 10 * np.log10(1.0 / np.mean((np.asarray(image, float) - reference) ** 2))


def test_segmentation_matches_the_true_masks(series):
    views, denoised, _ = series
    ious = np.array([mask_iou(segment_foreground(d), v.mask)
                     for d, v in zip(denoised, views, strict=True)])
    # The issue's target, in every frame. Measured: mean 0.986, min 0.961 (frame 13, a thin
    # edge-on wedge with a saturated rim; 0.946 with half of the clipped peak as the level).
    assert ious.min() >= 0.95
    assert ious.mean() >= 0.98


def _tracking_rms(denoised, anchors, refine):
    config = TrackingConfig(half_size_px=10, search_radius_px=6, refine=refine,
                            min_confidence=0.3)
    found = np.array([r.uv for r in track_series(denoised, tuple(anchors[0]), config)])
    return float(np.sqrt(np.mean(np.sum((found[1:] - anchors[1:]) ** 2, axis=1))))


def test_corner_tracking_follows_the_apex_where_template_alignment_drifts(series):
    _, denoised, anchors = series
    corner = _tracking_rms(denoised, anchors, "corner")
    # A template refined by affine alignment alone drifts off the apex of a turning tip
    # (measured 3.1 px against 0.30 px for the corner refinement).
    assert corner <= 0.5
    assert _tracking_rms(denoised, anchors, "affine") >= 3 * corner


def test_anchor_tracking_meets_the_issue_target(series):
    # Issue 5's target, met by aligning each frame with a render of the untextured model at
    # its pose (the robot's rotation): the whole view pins the anchor down, where the
    # corner refinement is held at 0.30-0.44 px by the texture moving the visible apex
    # (docs/preprocessing.md). Measured (euclidean, the default): 0.102 px RMS comparing
    # grey levels, 0.175 px comparing silhouettes; corner 0.305 px. The renders use the
    # data's SE settings; with a wrong SE model it is 0.13-0.37 px (bench_preprocess
    # --cases model).
    _, denoised, anchors = series
    camera = AffineCamera(PAPER_JACOBIAN_PX_PER_NM, SIZE, SIZE)
    t0 = default_t0_nm(camera)
    poses = [rotation_series_pose(k * STEP_DEG, PAPER_ROTATION_AXIS, t0) for k in range(VIEWS)]
    model = model_specimen(specimen_record(get_specimen("cantilever")))
    references = render_model_views(model, camera, poses)
    centre = np.full((VIEWS, 2), (SIZE - 1) / 2)
    rms = {}
    for compare in ("intensity", "silhouette"):
        found = np.array([r.uv for r in track_with_model(denoised, references, centre,
                                                         compare=compare)])
        rms[compare] = float(np.sqrt(np.mean(np.sum((found[1:] - anchors[1:]) ** 2, axis=1))))
    assert rms["intensity"] <= 0.3 and rms["silhouette"] <= 0.3
    assert rms["intensity"] <= 0.5 * _tracking_rms(denoised, anchors, "corner")


def test_nlm_raises_psnr_against_the_noise_free_twin(series):
    views, denoised, _ = series
    gains = np.array([_psnr(d, v.clean) - _psnr(v.image, v.clean)
                      for d, v in zip(denoised, views, strict=True)])
    square = np.array([_psnr(denoise_nlm(v.image, method="nlm_vst"), v.clean)
                       - _psnr(v.image, v.clean) for v in views])
    plain = np.array([_psnr(denoise_nlm(v.image, method="nlm_plain"), v.clean)
                      - _psnr(v.image, v.clean) for v in views])
    hsure = np.array([_psnr(denoise_nlm(v.image, method="nlm_hsure"), v.clean)
                      - _psnr(v.image, v.clean) for v in views])
    # Measured here: 5.34 dB on average over the turn (4.0-7.8 dB per view) for the default
    # NLM-SAP, 4.9 dB for square patches, both after variance stabilisation; 5.56 dB when
    # SURE also chooses h between 1 and 2 σ.
    assert gains.mean() >= 5.0 and gains.min() >= 3.5
    assert gains.mean() >= square.mean() + 0.2
    assert gains.mean() >= plain.mean() + 3.0
    assert hsure.mean() >= gains.mean() + 0.1


def test_nlm_meets_the_issue_target(series):
    # Issue 5's target, met by NLM-SAP with half-pixel candidates ('nlm_subpixel'; the
    # default 'nlm' gains 5.34 dB here). Measured: 6.02 dB mean, 4.7-9.1 dB per view.
    views, _, _ = series
    gains = [_psnr(denoise_nlm(v.image, method="nlm_subpixel"), v.clean)
             - _psnr(v.image, v.clean) for v in views]
    assert np.mean(gains) >= 6.0
