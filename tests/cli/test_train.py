"""End to end on a tiny synthetic series: train, evaluate, export to nerfstudio and back."""

import json

import numpy as np

from semrecon.cli import main
from tests.nerf.synthetic import make_rotation_dataset

FAST = ["--batch-rays", "256", "--probe-rays", "64", "--threads", "1", "--growth-at", "0.5"]


def test_train_eval_export_from_the_command_line(tmp_path, capsys):
    dataset = make_rotation_dataset(tmp_path / "ds", size=16, views=12)
    run = tmp_path / "run"
    assert main(["train", str(dataset.root), "--out", str(run), "--iters", "30", *FAST]) == 0
    assert "grid model, 30 iterations" in capsys.readouterr().out
    info = json.loads((run / "run.json").read_text())
    assert info["status"] == "done" and info["train_frames"] == [0, 6]  # the paper's 1 in 6
    assert main(["train", str(dataset.root), "--out", str(run), "--resume", "--iters", "40",
                 *FAST]) == 0
    assert "40 iterations" in capsys.readouterr().out

    assert main(["eval", str(run), "--json", "--orbit", "4", "--tilts-deg", "20",
                 "--pictures", "1", "--mesh-voxel-px", "1"]) == 0
    metrics = json.loads(capsys.readouterr().out)
    assert {"psnr", "ssim", "mse", "views", "truth", "geometry", "orbit", "aligned"} <= set(
        metrics)
    assert len(metrics["views"]) == 10 and metrics["views"][0]["frame"] == 1
    assert all({"psnr", "ssim", "mse"} <= set(v) for v in metrics["views"])
    eval_dir = run / "eval"
    for name in ("metrics.json", "orbit_images.png", "orbit_depth.png", "turntable.gif",
                 metrics["pictures"][0]):
        assert (eval_dir / name).is_file()
    drawn = int(metrics["pictures"][0][len("heldout_"):-len(".png")])
    for suffix in ("render", "gt", "depth"):
        assert (eval_dir / f"view_{drawn:04d}_{suffix}.png").is_file()
    if "chamfer_um" in metrics["geometry"]:
        assert (eval_dir / "mesh.ply").is_file() and metrics["geometry"]["tau_um"] == 1.0
    # The held-out renders' first surface against the synthetic series' true mesh.
    visible = metrics["visible_surface"]
    assert visible["points"] > 0 and 0 <= visible["median_um"] <= visible["p90_um"]

    assert main(["export", str(dataset.root), "--out", str(tmp_path / "ns")]) == 0
    assert main(["export", str(tmp_path / "ns"), "--out", str(tmp_path / "back")]) == 0
    capsys.readouterr()
    assert main(["info", str(tmp_path / "back"), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["count"] == 12


def test_bad_use_gets_one_clear_line(tmp_path, capsys):
    dataset = make_rotation_dataset(tmp_path / "ds", size=16, views=2)
    (tmp_path / "busy").mkdir()
    (tmp_path / "busy" / "x").write_text("")
    assert main(["train", str(dataset.root), "--out", str(tmp_path / "busy"), "--iters",
                 "1"]) == 1
    error = capsys.readouterr().err.strip()
    assert error.count("\n") == 0 and "already exists" in error
    assert main(["eval", str(tmp_path / "nothing")]) == 1
    assert "not a training run" in capsys.readouterr().err
    try:
        main(["train", str(dataset.root), "--out", str(tmp_path / "r"), "--minutes", "1",
              "--iters", "2"])
    except SystemExit as done:
        assert done.code == 2


def test_eval_scores_a_region_other_than_the_trained_one(tmp_path, capsys):
    """A field trained on whole frames is scored on a sub-region (as the paper's 300×300 of
    the nanotube's 640×480 frames); a region outside the frames is refused in one line."""
    dataset = make_rotation_dataset(tmp_path / "ds", size=24, views=6)
    run = tmp_path / "run"
    assert main(["train", str(dataset.root), "--out", str(run), "--iters", "10", *FAST]) == 0
    capsys.readouterr()
    assert main(["eval", str(run), "--json", "--orbit", "0", "--pictures", "1", "--no-mesh",
                 "--align-px", "0", "--region", "4,2,12,14"]) == 0
    metrics = json.loads(capsys.readouterr().out)
    assert metrics["region"] == [4, 2, 12, 14]
    drawn = int(metrics["pictures"][0][len("heldout_"):-len(".png")])
    assert np.load(run / "eval" / f"depth_{drawn:04d}.npy").shape == (14, 12)
    assert main(["eval", str(run), "--orbit", "0", "--region", "16,16,12,12"]) == 1
    error = capsys.readouterr().err.strip()
    assert error.count("\n") == 0 and "must lie inside the 24×24 px frames" in error
