"""Rotation acquisition on a tiny virtual bench: validity, resume, safety stop, replay."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from semrecon.acquire import (
    AcquireConfig,
    AcquisitionStopped,
    ReplayMismatchError,
    acquire,
    make_bench,
    replay_rotation,
    staging_folder_for,
)
from semrecon.core.dataset import dataset_to_dict, read_dataset
from semrecon.core.errors import ConfigError
from semrecon.core.images import read_image
from semrecon.geometry import rotation_series_pose
from semrecon.robot import LinearAxisSpec, PositionerSpec

# 96×72 px at the paper's J (199 nm/px): the cantilever tip and a little of the beam.
TINY = {"count": 3, "size": (96, 72), "frames": 2, "calibrate": False}


def _config(out, **changes) -> AcquireConfig:
    return AcquireConfig(out=Path(out), **{**TINY, **changes})


@pytest.fixture(scope="module")
def acquired(tmp_path_factory):
    out = tmp_path_factory.mktemp("rotation") / "series"
    return acquire(_config(out))


def _without_root(dataset):
    payload = dataset_to_dict(dataset)
    return json.loads(json.dumps(payload))


def test_a_rotation_acquisition_writes_a_valid_dataset_with_feedback_poses(acquired):
    dataset = read_dataset(acquired.root)
    assert dataset.kind == "rotation" and len(dataset) == 3
    assert [f.split for f in dataset.frames].count("train") == 1  # one in six, at least one
    for index, frame in enumerate(dataset.frames):
        assert frame.measured is not None and frame.commanded is not None
        assert abs(frame.angle_deg - index) < 0.01  # 1° steps, read back from the encoder
        expected = rotation_series_pose(frame.measured.rotation_deg, dataset.rotation_axis,
                                        dataset.t0_nm)
        np.testing.assert_allclose(frame.pose.matrix, expected.matrix)
        truth = np.array(frame.extra["truth"]["anchor_px"])
        assert np.linalg.norm(np.array(frame.anchor_px) - truth) < 2.0  # tracked ≈ true
        assert frame.extra["final_error_px"] < 2.0
        assert (dataset.root / frame.truth_depth).is_file()
    assert (dataset.root / "truth" / "mesh.ply").is_file()
    assert (dataset.root / "acquisition" / "header.json").is_file()
    assert not staging_folder_for(dataset.root).exists()


def test_a_resumed_acquisition_equals_an_uninterrupted_one(acquired, tmp_path):
    out = tmp_path / "series"

    def interrupt(index):
        if index == 1:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        acquire(_config(out), on_frame=interrupt)
    assert not out.exists()
    staged = staging_folder_for(out) / "acquisition" / "frames"
    assert sorted(p.name for p in staged.iterdir()) == ["0000.json", "0001.json"]
    resumed = acquire(_config(out))
    first, second = _without_root(acquired), _without_root(resumed)
    assert first == second
    for frame in acquired.frames:
        np.testing.assert_array_equal(read_image(acquired.root / frame.image),
                                      read_image(resumed.root / frame.image))
        np.testing.assert_array_equal(np.load(acquired.root / frame.truth_depth),
                                      np.load(resumed.root / frame.truth_depth))


def test_resuming_with_other_settings_is_refused(tmp_path):
    out = tmp_path / "series"

    def interrupt(index):
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        acquire(_config(out), on_frame=interrupt)
    with pytest.raises(ConfigError, match=r"other settings .*step_deg: 1\.0 → 2\.0"):
        acquire(_config(out, step_deg=2.0))


def test_a_travel_limit_stops_the_acquisition_and_keeps_the_frames(tmp_path):
    out = tmp_path / "series"
    config = _config(out, count=6)
    bench = make_bench(config)
    # The compensation of 1° steps about a 451 µm lever drifts x by ~3.7 µm per step.
    bench.spec = PositionerSpec(LinearAxisSpec(travel_nm=(-8_000.0, 8_000.0)))
    with pytest.raises(AcquisitionStopped, match=r"stopped at frame \d of 6: refused .* travel"):
        acquire(config, bench=bench)
    kept = sorted((staging_folder_for(out) / "acquisition" / "frames").glob("*.json"))
    assert 1 <= len(kept) < 6
    partial = acquire(_config(out, count=6, finish_partial=True))
    assert len(partial) == len(kept)
    assert read_dataset(partial.root).frames[0].split == "train"


def test_replay_re_runs_the_recorded_control_loop(acquired, tmp_path):
    report = replay_rotation(acquired.root)
    assert report.frames == 3 and report.commands >= 4
    assert report.largest_difference_nm == 0.0
    # A recording whose first rotation was different makes the controller disagree.
    import shutil

    copy = tmp_path / "copy"
    shutil.copytree(acquired.root, copy)
    entry_path = copy / "acquisition" / "frames" / "0001.json"
    entry = json.loads(entry_path.read_text())
    move = next(e for e in entry["events"] if e["op"] == "move_linear")
    move["delta_nm"][0] += 50.0
    entry_path.write_text(json.dumps(entry))
    with pytest.raises(ReplayMismatchError, match="the controller moved by"):
        replay_rotation(copy)


def test_steps_larger_than_the_positioners_allow_are_taken_in_control_steps(tmp_path):
    # 10° about the paper's 451 µm lever move the tip by 79 µm, beyond one 50 µm linear
    # step: each rotation goes in chords of ≤ 45 µm (5.72°), two control steps per image.
    dataset = acquire(_config(tmp_path / "series", count=2, step_deg=10.0))
    frame = dataset.frames[1]
    assert frame.extra["control_steps"] == 2 and dataset.frames[0].extra["control_steps"] == 1
    assert abs(frame.angle_deg - 10.0) < 0.01
    truth = np.array(frame.extra["truth"]["anchor_px"])
    assert np.linalg.norm(np.array(frame.anchor_px) - truth) < 2.0
    assert frame.extra["final_error_px"] < 2.0
    report = replay_rotation(dataset.root)  # the journal's limits split the replay alike
    assert report.frames == 2 and report.largest_difference_nm == 0.0
