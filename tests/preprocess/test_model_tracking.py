"""Model-based anchor tracking: frames aligned to renders of the untextured specimen model."""

import cv2
import numpy as np
import pytest

from semrecon.core import PAPER_JACOBIAN_PX_PER_NM, AffineCamera, CentralCamera, ConfigError
from semrecon.core.errors import ShapeError
from semrecon.geometry import PAPER_ROTATION_AXIS, default_t0_nm, rotation_series_pose
from semrecon.preprocess.model_tracking import (
    align_to_model,
    model_specimen,
    render_model_views,
    track_with_model,
)
from semrecon.sem import SemSettings, get_specimen, render_view
from semrecon.sem.specimens import specimen_record
from semrecon.tracking import TrackingError

SIZE = 96


@pytest.fixture(scope="module")
def scene():
    camera = AffineCamera(PAPER_JACOBIAN_PX_PER_NM, SIZE, SIZE)
    pose = rotation_series_pose(40.0, PAPER_ROTATION_AXIS, default_t0_nm(camera))
    model = model_specimen(specimen_record(get_specimen("cantilever")))
    reference = render_model_views(model, camera, [pose])[0]
    return camera, pose, model, reference


def test_model_specimen_keeps_the_shape_and_drops_the_texture():
    textured = get_specimen("cantilever", tip_height_um=15.0, seed=4)
    model = model_specimen(specimen_record(textured))
    smooth = get_specimen("cantilever", tip_height_um=15.0, texture=0.0)
    points = np.random.default_rng(0).uniform(-20, 40, size=(500, 3))
    assert model.parameters["tip_height_um"] == 15.0 and model.parameters["texture"] == 0.0
    assert np.array_equal(model.sdf(points), smooth.sdf(points))
    assert not np.allclose(model.sdf(points), textured.sdf(points))


@pytest.mark.parametrize(("compare", "tolerance_px"), [("intensity", 0.05),
                                                      ("silhouette", 0.1)])
def test_a_known_sub_pixel_translation_is_found(scene, compare, tolerance_px):
    # Moving the anchor of an affine view translates the whole image by exactly as much.
    # Measured: (0.399, -0.779) and (0.389, -0.729). With a finer render (hit tolerance
    # 0.005 px) whole-pixel moves are found to 0.001 px, sub-pixel ones still 0.01-0.04 px
    # off: the 0.6 px beam leaves the samples slightly aliased, so interpolating between
    # them cannot reproduce a sub-pixel move exactly.
    camera, pose, model, reference = scene
    centre = (SIZE - 1) / 2
    shift = (0.37, -0.81)
    moved = render_view(model, camera, pose, anchor_px=(centre + shift[0], centre + shift[1]),
                        settings=SemSettings(), rng=0).clean
    for motion in ("translation", "euclidean"):
        found = align_to_model(moved, reference, motion=motion, compare=compare)
        assert np.allclose(found.shift_px, shift, atol=tolerance_px)
        assert abs(found.rotation_deg) < 0.1 and found.score > 0.99  # measured ≤ 0.056°


def test_a_known_turn_about_the_anchor_is_found_and_does_not_move_it(scene):
    # An in-plane turn about the anchor (what a slightly wrong rotation axis looks like
    # after half a turn) leaves the anchor where it is; the euclidean motion says so, a
    # translation alone trades the turn for a shift.
    _, _, _, reference = scene
    anchor = np.array([(SIZE - 1) / 2 + 3.0, (SIZE - 1) / 2 - 2.0])
    turn = cv2.getRotationMatrix2D(tuple(anchor), -0.6, 1.0)  # +0.6° from +u towards +v
    turn[:, 2] += (0.4, 0.25)
    turned = cv2.warpAffine(reference, turn, (SIZE, SIZE), flags=cv2.INTER_CUBIC,
                            borderMode=cv2.BORDER_REPLICATE)
    found = align_to_model(turned, reference, anchor)
    # Measured: (0.396, 0.248) px and 0.563° (2.004° for a 2° turn).
    assert np.allclose(found.shift_px, (0.4, 0.25), atol=0.03)
    assert found.rotation_deg == pytest.approx(0.6, abs=0.06)
    shifted = align_to_model(turned, reference, anchor, motion="translation")
    assert shifted.rotation_deg == 0.0


def test_a_textured_noisy_frame_is_tracked_within_the_issue_target(scene):
    # Texture (its own realisation) and noise are what the model lacks; they average out
    # over the view. Measured 0.18 px here (96x96 px; 0.09-0.16 px RMS over 128 px series).
    camera, pose, _, reference = scene
    centre = (SIZE - 1) / 2
    anchor = (centre - 1.3, centre + 0.6)
    frame = render_view(get_specimen("cantilever", seed=2), camera, pose, anchor_px=anchor,
                        settings=SemSettings(), rng=5).image
    (result,) = track_with_model([frame], reference[None], [(centre, centre)])
    assert np.hypot(result.u - anchor[0], result.v - anchor[1]) < 0.3
    assert 0.9 < result.confidence <= 1.0


def test_bad_input_is_refused_with_the_frame_named(scene):
    _, pose, model, reference = scene
    with pytest.raises(TrackingError, match="frame 3: the image is blank"):
        align_to_model(np.zeros_like(reference), reference, frame=3)
    with pytest.raises(TrackingError, match="frame 1: the model's render is blank"):
        align_to_model(reference, np.zeros_like(reference), frame=1)
    with pytest.raises(ShapeError, match=r"frame 0: the image \(96, 95\)"):
        align_to_model(reference[:, 1:], reference, frame=0)
    with pytest.raises(ConfigError, match="compare must be one of"):
        align_to_model(reference, reference, compare="edges")
    with pytest.raises(ConfigError, match="motion must be one of"):
        align_to_model(reference, reference, motion="affine")
    with pytest.raises(ConfigError, match="max_shift_px=45"):
        align_to_model(reference, reference, max_shift_px=45)
    far = np.roll(reference, 12, axis=1)
    with pytest.raises(TrackingError, match="beyond max_shift_px=5"):
        align_to_model(far, reference, max_shift_px=5)
    with pytest.raises(TrackingError, match=r"below min_confidence=0\.999"):
        track_with_model([reference + np.random.default_rng(1).normal(0, 0.2, reference.shape)],
                         reference[None], [(47.5, 47.5)], min_confidence=0.999)
    with pytest.raises(ShapeError, match="2 frames but 1 model renders"):
        track_with_model([reference, reference], reference[None], [(0, 0), (0, 0)])
    with pytest.raises(ConfigError, match="a record with a 'name'"):
        model_specimen({"parameters": {}})
    with pytest.raises(ConfigError, match="affine SEM camera"):
        render_model_views(model, CentralCamera(1000.0, (47.5, 47.5), SIZE, SIZE, 100.0), [pose])
