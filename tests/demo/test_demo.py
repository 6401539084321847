"""``semrecon demo`` end to end at the ``tiny`` preset (toy sizes: seconds, not the real run).

One demo is run through the command line into a module-wide folder; the tests then check
its files, that its figures are finite and sane for what the toy sizes allow, that a second
call resumes (keeps every finished stage and re-runs only a missing one), and that foreign
or differently-configured folders are refused with one sentence.
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import shutil

import numpy as np
import pytest

from semrecon.cli.main import main
from semrecon.core.dataset import read_dataset
from semrecon.core.errors import ConfigError
from semrecon.demo import PRESETS, STAGES, SUMMARY_FILE, DemoConfig, run_demo, summary_lines
from semrecon.demo.stages import CANTILEVER_FIELD, CUBE_ACQUIRED, CUBE_EPI


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    """The tiny demo, run by ``semrecon demo --preset tiny --out DIR``; (folder, stdout)."""
    root = tmp_path_factory.mktemp("demo") / "semrecon-demo"
    stdout, stderr = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(stdout), contextlib.redirect_stderr(stderr):
        code = main(["demo", "--preset", "tiny", "--out", str(root)])
    assert code == 0, stderr.getvalue()
    return root, stdout.getvalue()


def _json(path):
    return json.loads(path.read_text(encoding="utf-8"))


def test_every_stage_and_the_report_are_written(demo):
    root, stdout = demo
    for stage in STAGES:
        assert stage.is_done(root), stage.folder
    assert not list(root.rglob(".*.partial")), "a staging folder was left behind"
    for name in ("report.html", SUMMARY_FILE,
                 f"{CANTILEVER_FIELD}/eval/metrics.json", f"{CANTILEVER_FIELD}/eval/mesh.ply",
                 f"{CUBE_EPI}/depth_nm.npy", f"{CUBE_EPI}/mesh.ply", f"{CUBE_EPI}/points.ply"):
        assert (root / name).is_file(), name
    page = (root / "report.html").read_text(encoding="utf-8")
    assert "<canvas" in page and "Against the papers" in page
    assert "report:" in stdout and "held-out views: PSNR (dB)" in stdout
    # The demo folder is a demo, each stage a part, nothing expected is missing.
    assert f"<h2>{root.name} — semrecon demo</h2>" in page
    assert "left out" not in page and "could not be built" not in page


def test_the_evaluation_records_the_final_run_folder(demo):
    root, _ = demo
    metrics = _json(root / CANTILEVER_FIELD / "eval" / "metrics.json")
    assert metrics["run"] == str(root / CANTILEVER_FIELD)
    assert ".partial" not in json.dumps(metrics)


def test_summary_records_the_settings_and_stage_times(demo):
    root, _ = demo
    summary = _json(root / SUMMARY_FILE)
    assert summary["format"] == "semrecon-demo"
    assert summary["settings"]["preset"] == "tiny"
    assert summary["settings"]["rotation_views"] == PRESETS["tiny"]["rotation_views"]
    assert set(summary["stage_seconds"]) == {s.folder for s in STAGES}
    assert all(seconds >= 0 for seconds in summary["stage_seconds"].values())


def test_cantilever_figures_are_finite_and_sane(demo):
    root, _ = demo
    results = _json(root / SUMMARY_FILE)["results"]["cantilever"]
    tiny = PRESETS["tiny"]
    assert results["views"] == tiny["rotation_views"]
    assert results["iterations"] == tiny["train_iters"]
    assert results["views_scored"] == tiny["eval_views"]
    for key in ("psnr", "ssim", "mse", "truth_psnr", "mesh_chamfer_um",
                "mean_tracking_error_um"):
        assert math.isfinite(results[key]), key
    assert math.isclose(results["psnr"], -10 * math.log10(results["mse"]), rel_tol=1e-6)
    assert 0 < results["ssim"] <= 1 and 0 <= results["mesh_fscore"] <= 1
    # The toy field has barely trained, but the scoring must compare the right pictures:
    # no worse than predicting the nulled background (0) everywhere, and the noisy image
    # and the noise-free truth must score alike.
    held_out = _json(root / CANTILEVER_FIELD / "eval" / "metrics.json")["views"][0]["frame"]
    dataset = read_dataset(root / "cantilever/2-preprocessed")
    from semrecon.core.images import read_image

    image = read_image(root / "cantilever/2-preprocessed" / dataset.frames[held_out].image)
    black_psnr = -10 * math.log10(float(np.mean(image ** 2)))
    assert results["psnr"] > black_psnr - 0.5, (results["psnr"], black_psnr)
    assert abs(results["truth_psnr"] - results["psnr"]) < 1.0
    # The robot kept the tip within a few pixels of its target after every turn.
    assert results["max_tracking_error_um"] < 5 * results["pixel_size_nm"] / 1000


def test_cube_figures_are_finite_and_sane(demo):
    root, _ = demo
    results = _json(root / SUMMARY_FILE)["results"]["cube"]
    metrics = _json(root / CUBE_EPI / "metrics.json")
    assert results["views"] == PRESETS["tiny"]["linear_count"]
    assert results["valid_fraction"] > 0.5
    assert math.isfinite(results["depth_rmse_um"]) and results["depth_rmse_um"] > 0
    # The disparity is the stage step in pixels of the reference plane (within the
    # cube's relief and the toy sizes' noise).
    dataset = read_dataset(root / CUBE_ACQUIRED, check_files=False)
    assert dataset.step_nm == pytest.approx(1000.0 * PRESETS["tiny"]["linear_step_um"])
    expected_px = dataset.step_nm / dataset.camera.pixel_size_nm
    assert metrics["median_disparity_px"] == pytest.approx(expected_px, rel=0.15)
    # The cube check either measured its edges or said, in one sentence, why it could not.
    if "cube_check_failed" in results:
        assert results["cube_check_failed"].endswith(".")
    else:
        assert math.isfinite(results["edge_error_mean_pct"])
        # The summary splits the error into the lateral edges and the height (vertical).
        assert {"lateral_edge_error_signed_pct", "vertical_edge_error_signed_pct"} <= set(results)
    assert results["predicted_depth_sigma_um"] > 0


def test_summary_table_shows_ours_beside_the_papers(demo):
    root, _ = demo
    lines = summary_lines(_json(root / SUMMARY_FILE)["results"])
    psnr = next(line for line in lines if "held-out views: PSNR" in line)
    assert "32.82" in psnr  # NanoNeRF's cantilever PSNR stands beside ours


def test_second_call_keeps_finished_stages_and_redoes_a_missing_one(demo, tmp_path):
    source, _ = demo
    root = tmp_path / "copy"
    shutil.copytree(source, root)
    config = DemoConfig(preset="tiny", out=root)
    again = run_demo(config, log=lambda line: None)
    assert again.ran == [] and again.kept == [s.folder for s in STAGES]
    before = _json(root / SUMMARY_FILE)["results"]

    shutil.rmtree(root / CUBE_EPI)  # as if killed before the EPI stage ended
    resumed = run_demo(config, log=lambda line: None)
    assert resumed.ran == [CUBE_EPI]
    assert _json(root / SUMMARY_FILE)["results"] == before  # deterministic EPI

    # Killed during the evaluation: the trained run is in place and is evaluated again,
    # not trained again.
    shutil.rmtree(root / CANTILEVER_FIELD / "eval")
    resumed = run_demo(config, log=lambda line: None)
    assert resumed.ran == [CANTILEVER_FIELD]
    again = _json(root / SUMMARY_FILE)["results"]["cantilever"]
    assert again["iterations"] == before["cantilever"]["iterations"]
    assert again["train_seconds"] == before["cantilever"]["train_seconds"]


def test_other_settings_and_foreign_folders_are_refused(demo, tmp_path):
    source, _ = demo
    root = tmp_path / "copy"
    shutil.copytree(source, root)
    with pytest.raises(ConfigError, match=r"other settings.*linear_count 9 → 11"):
        run_demo(DemoConfig(preset="tiny", out=root, linear_count=11), log=lambda line: None)
    foreign = tmp_path / "foreign"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("mine")
    with pytest.raises(ConfigError, match="not a semrecon demo folder"):
        run_demo(DemoConfig(preset="tiny", out=foreign, overwrite=True), log=lambda line: None)
    assert (foreign / "notes.txt").read_text() == "mine"


@pytest.mark.parametrize("options, message", [
    ({"rotation_views": 6, "rotation_train_views": 6}, "rotation_train_views must lie"),
    ({"linear_count": 2}, "linear_count must be at least 3"),
    ({"linear_step_um": 0.0}, "linear_step_um must be a positive number"),
    ({"train_minutes": -1.0}, "train_minutes must be positive"),
])
def test_config_errors_are_one_sentence(options, message):
    with pytest.raises(ConfigError, match=message):
        DemoConfig(**options)


def test_cli_quick_flag_and_bad_options(tmp_path, capsys):
    from semrecon.cli.main import build_parser

    args = build_parser().parse_args(["demo", "--quick", "--out", str(tmp_path / "q")])
    assert args.preset == "quick"
    file = tmp_path / "a-file"
    file.write_text("")
    assert main(["demo", "--preset", "tiny", "--out", str(file)]) == 1
    error = capsys.readouterr().err.strip().splitlines()
    assert len(error) == 1 and "is a file" in error[0]
