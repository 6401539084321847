"""Training: a tiny grid model overfits, checkpoints resume exactly, bad checkpoints are refused."""

import json
from dataclasses import replace

import numpy as np
import pytest
import torch

from semrecon.core.errors import CheckpointError, ConfigError
from semrecon.metrics.image import psnr
from semrecon.nerf.checkpoint import CHECKPOINT_FILE, load_checkpoint
from semrecon.nerf.config import TrainConfig
from semrecon.nerf.model import RayBatch
from semrecon.nerf.render import packed_render_weights
from semrecon.nerf.retrack import anchor_axes_scene
from semrecon.nerf.run import load_run
from semrecon.nerf.scene import SceneBox, frame_rays, load_target
from semrecon.nerf.train import train_run

from .synthetic import make_rotation_dataset

TINY = dict(batch_rays=512, probe_rays=0, threads=1, growth_at=(), lr=0.3)


@pytest.fixture(scope="module")
def two_views(tmp_path_factory):
    root = tmp_path_factory.mktemp("two") / "ds"
    return make_rotation_dataset(root, size=16, views=2, angles=[0.0, 90.0],
                                 split=["train", "train"])


def test_tiny_grid_model_overfits_two_views(two_views, tmp_path):
    train_run(two_views.root, tmp_path / "run", TrainConfig(iters=150, **TINY))
    run = load_run(tmp_path / "run")
    for index in (0, 1):
        rendered = run.render_view(index)["intensity"]
        assert psnr(rendered, load_target(two_views, index)) >= 35.0


def _state(run_dir):
    state = load_checkpoint(run_dir / CHECKPOINT_FILE)
    field = state["model_state"]["field"]
    head = state["model_state"]["head"]
    return state, [field["density"], field["features"], *head.values()]


def test_a_killed_run_resumes_from_its_checkpoint_to_the_same_result(two_views, tmp_path):
    # A growth and an anchor re-tracking before the kill, so resuming must restore both.
    config = TrainConfig(iters=24, **{**TINY, "growth_at": (0.3,), "retrack_at": (0.25,)})
    train_run(two_views.root, tmp_path / "straight", config)
    interrupted = train_run(two_views.root, tmp_path / "resumed", config,
                            stop_after_iterations=10)
    assert interrupted.iterations == 10
    assert json.loads((tmp_path / "resumed" / "run.json").read_text())["status"] == "interrupted"
    resumed = train_run(two_views.root, tmp_path / "resumed", config, resume=True)
    assert resumed.iterations == 24
    straight, straight_tensors = _state(tmp_path / "straight")
    again, again_tensors = _state(tmp_path / "resumed")
    assert straight["model_state"]["stage"] == again["model_state"]["stage"] == 1
    for a, b in zip(straight_tensors, again_tensors, strict=True):
        assert torch.equal(a, b)
    assert torch.equal(straight["rng_state"], again["rng_state"])


def test_corrupt_or_mismatched_checkpoints_are_refused(two_views, tmp_path):
    config = TrainConfig(iters=3, **TINY)
    train_run(two_views.root, tmp_path / "run", config)
    checkpoint = tmp_path / "run" / CHECKPOINT_FILE
    with pytest.raises(CheckpointError, match="holds a 'grid' model"):
        load_checkpoint(checkpoint, model="nanonerf")
    with pytest.raises(CheckpointError, match="different dataset"):
        load_checkpoint(checkpoint, fingerprint="0" * 64)
    other = make_rotation_dataset(tmp_path / "other", size=16, views=2, angles=[0.0, 45.0],
                                  split=["train", "train"])
    with pytest.raises(CheckpointError, match="different dataset"):
        train_run(other.root, tmp_path / "run", config, resume=True)
    data = checkpoint.read_bytes()
    checkpoint.write_bytes(data[: len(data) // 2])
    with pytest.raises(CheckpointError, match="corrupt or truncated"):
        train_run(two_views.root, tmp_path / "run", config, resume=True)
    checkpoint.write_bytes(b"not a checkpoint at all")
    with pytest.raises(CheckpointError, match="corrupt or truncated"):
        load_checkpoint(checkpoint)


def test_run_folder_rules(two_views, tmp_path):
    with pytest.raises(CheckpointError, match=r"holds no checkpoint\.pt"):
        train_run(two_views.root, tmp_path / "empty", TrainConfig(iters=1, **TINY), resume=True)
    (tmp_path / "busy").mkdir()
    (tmp_path / "busy" / "note.txt").write_text("x")
    with pytest.raises(ConfigError, match="already exists"):
        train_run(two_views.root, tmp_path / "busy", TrainConfig(iters=1, **TINY))


def test_nanonerf_trains_and_resumes(two_views, tmp_path):
    config = TrainConfig(model="nanonerf", iters=4, batch_rays=32, probe_rays=0, threads=1)
    result = train_run(two_views.root, tmp_path / "nerf", config, stop_after_iterations=2)
    assert result.iterations == 2
    result = train_run(two_views.root, tmp_path / "nerf", config, resume=True)
    assert result.iterations == 4
    run = load_run(tmp_path / "nerf")
    assert run.model.learning_rate == pytest.approx(5e-4)  # the paper's, for a non-cantilever
    assert run.model.render_chunk == 1024
    image = run.render_view(0)["intensity"]
    assert image.shape == (16, 16) and float(image.min()) >= 0.0


def test_retracking_finds_a_misrecorded_anchor(tmp_path):
    dataset = make_rotation_dataset(tmp_path / "ds", size=24, views=8, split=["train"] * 8)
    record = json.loads((dataset.root / "dataset.json").read_text())
    record["frames"][3]["anchor_px"][1] += 0.7  # the image stays; its record is 0.7 px off
    (dataset.root / "dataset.json").write_text(json.dumps(record))
    # Exact poses and bounds here: no box margin, in which floaters could explain the offset.
    config = TrainConfig(iters=160, **{**TINY, "retrack_at": (0.5, 0.75), "box_margin_px": 0})
    result = train_run(dataset.root, tmp_path / "run", config)
    shifts = json.loads((tmp_path / "run" / "run.json").read_text())["anchor_shifts_px"]
    assert len(result.history["retrack"]) == 2 and len(shifts) == 8
    assert shifts["3"][1] < -0.25  # moved back towards the true anchor
    assert max(abs(v) for key, shift in shifts.items() if key != "3" for v in shift) < 0.2


def test_anchor_refinement_learns_misrecorded_anchors(tmp_path):
    dataset = make_rotation_dataset(tmp_path / "ds", size=24, views=8, split=["train"] * 8)
    record = json.loads((dataset.root / "dataset.json").read_text())
    # The images stay; two records are off along the axis's image direction (v here; the
    # nanotube's tracker errs along its axis too).
    recorded_error = np.zeros((8, 2))
    recorded_error[3, 1], recorded_error[5, 1] = 0.7, -0.5
    for index in (3, 5):
        record["frames"][index]["anchor_px"][1] += recorded_error[index, 1]
    (dataset.root / "dataset.json").write_text(json.dumps(record))
    # MSE: the refinement was made and measured with it (with L1 the spread falls to 0.69×)
    config = TrainConfig(iters=200, **{**TINY, "anchor_lr": 0.02, "box_margin_px": 0,
                                       "loss": "mse"})
    train_run(dataset.root, tmp_path / "run", config)
    shifts = json.loads((tmp_path / "run" / "run.json").read_text())["anchor_shifts_px"]
    learnt = np.array([shifts[str(i)] for i in range(8)])
    # What a translation δ of the whole scene does to each view's anchor (px per scene unit)
    scale = SceneBox(*dataset.bounds_nm).scale_nm
    basis = np.stack([-np.linalg.pinv(anchor_axes_scene(dataset, i, scale).T)
                      for i in range(8)])

    def without_translation(error):  # a translation of the whole scene changes no loss
        fit = np.linalg.lstsq(basis.reshape(16, 3), error.reshape(16), rcond=None)[0]
        return error - basis @ fit

    assert np.allclose(without_translation(learnt), learnt, atol=1e-4)

    def spread(error):
        return float(np.sqrt(np.mean(np.square(without_translation(error)), axis=0))[1])

    assert spread(recorded_error + learnt) < 0.6 * spread(recorded_error)
    assert learnt[3, 1] < -0.25 and learnt[5, 1] > 0.2
    assert float(np.sqrt(np.mean(np.square(learnt[:, 0])))) < 0.2  # u was right all along


def test_anchor_refinement_resumes_and_is_refused_beside_retracking(two_views, tmp_path):
    config = TrainConfig(iters=40, **{**TINY, "anchor_lr": 0.02})
    train_run(two_views.root, tmp_path / "a", config)
    train_run(two_views.root, tmp_path / "b", config, stop_after_iterations=25)
    train_run(two_views.root, tmp_path / "b", config, resume=True)
    shifts = [json.loads((tmp_path / name / "run.json").read_text())["anchor_shifts_px"]
              for name in ("a", "b")]
    assert shifts[0] == shifts[1] and any(v != 0 for s in shifts[0].values() for v in s)
    with pytest.raises(ConfigError, match="choose one"):
        TrainConfig(anchor_lr=0.02, retrack_at=(0.5,))


def test_the_default_loss_is_the_models_and_is_stored_resolved():
    assert TrainConfig().loss == "l1"
    assert TrainConfig(model="nanonerf").loss == "mse"
    assert TrainConfig(loss="mse").loss == "mse"
    stored = TrainConfig(model="nanonerf").to_dict()
    assert stored["loss"] == "mse"
    assert TrainConfig.from_dict(stored).loss == "mse"
    with pytest.raises(ConfigError, match="loss must be"):
        TrainConfig(loss="huber")


def test_samples_below_the_colour_threshold_skip_the_head(two_views, tmp_path):
    train_run(two_views.root, tmp_path / "run", TrainConfig(iters=60, **TINY))
    run = load_run(tmp_path / "run")
    rays = frame_rays(run.dataset, 0, run.box, clip=run.clip)
    batch = RayBatch(rays.origins, rays.directions, rays.lengths)
    model = run.model
    lit_counts = []
    for threshold in (1e-4, 1e-1):
        model.config = replace(model.config, colour_threshold=threshold)
        samples, rows, weights, lit = model._march(batch, False)
        sigma = model.field.sigma_from_raw(
            model.field.interpolate(model.field.density, rows, weights)[:, 0])
        render_weight, _ = packed_render_weights(sigma, samples.step, samples.ray,
                                                 samples.rays)
        expected = (render_weight > threshold).nonzero().squeeze(1)
        assert torch.equal(lit, expected)
        lit_counts.append(len(lit))
    assert 0 < lit_counts[1] < lit_counts[0]
    with pytest.raises(ConfigError, match="colour_threshold"):
        TrainConfig(colour_threshold=1.5)
