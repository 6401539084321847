"""``semrecon preprocess`` and ``semrecon register`` end to end on tiny datasets."""

import json
import re

import cv2
import numpy as np
import pytest

from semrecon.cli import main
from semrecon.core import AffineCamera, Dataset, Frame, read_dataset, write_dataset
from semrecon.geometry import default_t0_nm, rotation_series_pose
from semrecon.preprocess.segment import mask_iou
from tests.preprocess.synthetic import blob_scene, specimen_scene


def _specimen_dataset(root, count=4, blank=None):
    """A rotation-like series of the analytic specimen, shifting right by 0.75 px a frame."""
    camera = AffineCamera.from_pixel_size(200.0, 160, 120)
    t0 = default_t0_nm(camera)
    images, truths, frames = [], [], []
    for index in range(count):
        image, truth = specimen_scene(noise=0.03, seed=index)
        shift = round(0.75 * index)
        image, truth = np.roll(image, shift, axis=1), np.roll(truth, shift, axis=1)
        if index == blank:
            image = np.zeros_like(image)
        images.append(image)
        truths.append(truth)
        frames.append(Frame(image=f"images/{index:03d}.png",
                            pose=rotation_series_pose(2.0 * index, [0, 1, 0], t0),
                            pixel_size_nm=200.0, angle_deg=2.0 * index,
                            anchor_px=(0.25 * 160, 60.0) if index == 0 else None))
    dataset = Dataset(kind="rotation", camera=camera, frames=frames,
                      rotation_axis=[0.0, 1.0, 0.0], t0_nm=t0)
    write_dataset(dataset, root, images=np.stack(images))
    return truths


def test_preprocess_writes_a_new_dataset_and_leaves_the_input_alone(tmp_path, capsys):
    source = tmp_path / "raw"
    truths = _specimen_dataset(source)
    before = (source / "dataset.json").read_bytes()
    code = main(["preprocess", str(source), "--out", str(tmp_path / "pre"), "--crop", "10",
                 "5", "140", "110", "--half-size-px", "8", "--refine", "translation"])
    assert code == 0
    assert (source / "dataset.json").read_bytes() == before
    out = read_dataset(tmp_path / "pre")
    assert (out.camera.width, out.camera.height) == (140, 110)
    assert (out.root / "contact_sheet.png").stat().st_size > 1000
    masks = [cv2.imread(str(out.path_of(f.mask)), 0) > 0 for f in out.frames]
    for mask, truth in zip(masks, truths, strict=True):
        assert mask_iou(mask, truth[5:115, 10:150]) > 0.95
    # The anchor was tracked (it moves with the specimen) and shifted by the crop.
    anchors = np.array([f.anchor_px for f in out.frames])
    assert anchors[0] == pytest.approx((40.0 - 10, 60.0 - 5))
    assert anchors[-1][0] - anchors[0][0] == pytest.approx(2.0, abs=0.6)
    image = out.load_image(1)
    assert image[~masks[1]].max() == 0.0  # background nulled
    assert out.metadata["preprocess"]["config"]["crop"] == [10, 5, 140, 110]
    assert "step px" in capsys.readouterr().out


def test_register_reports_drift_and_writes_anchor_centred_frames(tmp_path):
    camera = AffineCamera.from_pixel_size(100.0, 128, 96)
    t0 = default_t0_nm(camera)
    drift = [(0.0, 0.0), (3.25, -1.5), (6.5, -2.75)]
    images = np.stack([blob_scene((96, 128), d) for d in drift])
    frames = [Frame(image=f"images/{i:03d}.png", pose=rotation_series_pose(t, [1, 0, 0], t0),
                    pixel_size_nm=100.0, tilt_deg=t, anchor_px=(60.0, 45.0))
              for i, t in enumerate((-3.0, 0.0, 3.0))]
    write_dataset(Dataset(kind="tilt", camera=camera, frames=frames, rotation_axis=[1, 0, 0],
                          t0_nm=t0), tmp_path / "tilt", images=images)
    report = tmp_path / "drift.json"
    code = main(["register", str(tmp_path / "tilt"), "--out", str(tmp_path / "reg"),
                 "--anchor", "63.25", "43.5", "--follow-anchor", "64", "48",
                 "--half-size-px", "12", "--drift-json", str(report),
                 "--gif", str(tmp_path / "reg.gif")])
    assert code == 0
    rows = json.loads(report.read_text())
    steps = [(r["step_du_px"], r["step_dv_px"]) for r in rows]
    assert steps[1] == pytest.approx((3.25, -1.5), abs=0.05)
    assert steps[2] == pytest.approx((3.25, -1.25), abs=0.05)
    assert rows[2]["total_um"] == pytest.approx(np.hypot(6.5, 2.75) * 0.1, abs=0.01)
    out = read_dataset(tmp_path / "reg")
    for frame in out.frames:  # the anchor sits at the centre pixel of every crop
        assert frame.anchor_px == pytest.approx((32.0, 24.0), abs=0.51)
    assert (tmp_path / "reg.gif").stat().st_size > 0


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--crop", "100", "0", "100", "50"], "reaches outside the 160×120 px image"),
        (["--anchor", "-5", "10"], r"frame 0: the anchor \(u, v\) = \(-5.0, 10.0\) px lies "
                                   "outside"),
    ],
)
def test_bad_options_exit_1_with_one_sentence(tmp_path, capsys, extra, message):
    source = tmp_path / "raw"
    _specimen_dataset(source, count=2)
    code = main(["preprocess", str(source), "--out", str(tmp_path / "pre"), *extra])
    assert code == 1
    error = capsys.readouterr().err
    assert re.search(message, error), error
    assert not (tmp_path / "pre").exists()


def test_all_black_frame_and_empty_mask_are_refused(tmp_path, capsys):
    source = tmp_path / "raw"
    _specimen_dataset(source, count=3, blank=2)
    assert main(["preprocess", str(source), "--out", str(tmp_path / "a")]) == 1
    assert "frame 2 ('images/002.png'): the image is blank" in capsys.readouterr().err
    source2 = tmp_path / "raw2"
    _specimen_dataset(source2, count=2)
    empty = tmp_path / "empty.png"
    cv2.imwrite(str(empty), np.zeros((120, 160), np.uint8))
    assert main(["preprocess", str(source2), "--out", str(tmp_path / "b"), "--mask",
                 str(empty), "--no-track"]) == 1
    assert f"frame 0: user mask '{empty}' is empty" in capsys.readouterr().err
    assert not (tmp_path / "a").exists() and not (tmp_path / "b").exists()


def test_preprocess_of_a_circle_registered_series_locates_the_circle_again(tmp_path):
    from tests.preprocess.test_registration import grain_scene

    camera = AffineCamera.from_pixel_size(100.0, 720, 600)
    t0 = default_t0_nm(camera)
    drift = [(0.0, 0.0), (-24.4, 1.7), (-50.0, 0.9)]
    images = np.stack([grain_scene((420.0 + du, 300.0 + dv), seed=k)
                       for k, (du, dv) in enumerate(drift)])
    frames = [Frame(image=f"images/{i:03d}.png", pose=rotation_series_pose(t, [0, 1, 0], t0),
                    pixel_size_nm=100.0, tilt_deg=t) for i, t in enumerate((-3.0, 0.0, 3.0))]
    write_dataset(Dataset(kind="tilt", camera=camera, frames=frames, rotation_axis=[0, 1, 0],
                          t0_nm=t0), tmp_path / "tilt", images=images)
    assert main(["register", str(tmp_path / "tilt"), "--out", str(tmp_path / "reg"),
                 "--locate", "circle", "--follow-anchor", "480", "480"]) == 0
    # No --locate: as the input was registered. A template of the surface at the centre
    # would follow the surface, not the outline.
    assert main(["preprocess", str(tmp_path / "reg"), "--out", str(tmp_path / "pre"),
                 "--denoise", "nlm_vst"]) == 0
    out = read_dataset(tmp_path / "pre")
    record = out.metadata["preprocess"]
    assert record["config"]["locate"] == "circle"
    assert record["previous"]["config"]["follow_anchor"] == [480, 480]
    steps = [(r["step_du_px"], r["step_dv_px"]) for r in record["previous"]["drift"]]
    assert steps[1] == pytest.approx((-24.4, 1.7), abs=0.6)
    registered = read_dataset(tmp_path / "reg")
    rows, cols = np.mgrid[0:480, 0:480]
    for index, (frame, before) in enumerate(zip(out.frames, registered.frames, strict=True)):
        # found again, in the denoised crop, where the registration centred it
        assert frame.anchor_px == pytest.approx(before.anchor_px, abs=0.3)
        # the grain's mask: Canny within the outline's disc, not the debris around it
        u0, v0 = before.extra["preprocess"]["crop_box"][:2]
        truth = np.hypot(cols - (420.0 + drift[index][0] - u0),
                         rows - (300.0 + drift[index][1] - v0)) <= 180.0
        mask = cv2.imread(str(out.path_of(frame.mask)), 0) > 0
        assert mask_iou(mask, truth) > 0.97


def _cantilever_dataset(root, anchors, *, record=True):
    """Three views of the textured, noisy cantilever, 20° apart, the anchor displaced by
    ``anchors`` while every frame records the image centre (the robot's prior)."""
    from semrecon.core import PAPER_JACOBIAN_PX_PER_NM
    from semrecon.geometry import PAPER_ROTATION_AXIS
    from semrecon.sem import SemSettings, get_specimen, render_view
    from semrecon.sem.specimens import specimen_record

    size = 96
    camera = AffineCamera(PAPER_JACOBIAN_PX_PER_NM, size, size)
    t0 = default_t0_nm(camera)
    specimen = get_specimen("cantilever", seed=3)
    centre = (size - 1) / 2
    frames, images = [], []
    for index, (du, dv) in enumerate(anchors):
        pose = rotation_series_pose(20.0 * index, PAPER_ROTATION_AXIS, t0)
        images.append(render_view(specimen, camera, pose, anchor_px=(centre + du, centre + dv),
                                  settings=SemSettings(), rng=index).image)
        frames.append(Frame(image=f"images/{index:03d}.png", pose=pose,
                            pixel_size_nm=camera.pixel_size_nm, angle_deg=20.0 * index,
                            anchor_px=(centre, centre)))
    write_dataset(Dataset(kind="rotation", camera=camera, frames=frames,
                          rotation_axis=PAPER_ROTATION_AXIS, t0_nm=t0,
                          specimen=specimen_record(specimen) if record else None,
                          metadata={"sem_settings": SemSettings().to_dict()}),
                  root, images=np.stack(images))
    return np.array(anchors) + centre


def test_preprocess_locates_the_anchor_on_the_specimen_model(tmp_path, capsys):
    truth = _cantilever_dataset(tmp_path / "in", [(0.0, 0.0), (1.4, -0.7), (-1.1, 1.6)])
    assert main(["preprocess", str(tmp_path / "in"), "--out", str(tmp_path / "out"),
                 "--locate", "model", "--segment", "none"]) == 0
    out = read_dataset(tmp_path / "out")
    found = np.array([f.anchor_px for f in out.frames])
    # Measured: 0.18 px per axis at most; the template tracker with its default (affine)
    # refinement is 11.0 px off by the third frame.
    assert np.abs(found - truth).max() < 0.3
    assert out.metadata["preprocess"]["config"]["locate"] == "model"
    assert all(f.extra["preprocess"]["confidence"] > 0.9 for f in out.frames)
    # A rotation series that records a registered specimen is located on it by default.
    assert main(["preprocess", str(tmp_path / "in"), "--out", str(tmp_path / "default"),
                 "--segment", "none"]) == 0
    again = read_dataset(tmp_path / "default")
    assert again.metadata["preprocess"]["config"]["locate"] == "model"
    assert [f.anchor_px for f in again.frames] == [f.anchor_px for f in out.frames]
    # Without a specimen record the model must be named; the sentence says how.
    _cantilever_dataset(tmp_path / "bare", [(0.0, 0.0)], record=False)
    assert main(["preprocess", str(tmp_path / "bare"), "--out", str(tmp_path / "b"),
                 "--locate", "model"]) == 1
    assert "records none; name a model (--model NAME" in capsys.readouterr().err
    assert main(["preprocess", str(tmp_path / "bare"), "--out", str(tmp_path / "b"),
                 "--locate", "model", "--model", "cantilever", "--segment", "none"]) == 0
