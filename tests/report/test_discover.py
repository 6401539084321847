import re

import numpy as np
import pytest

from semrecon.report import ReportError, discover_parts
from semrecon.report.readers import flatten_metrics, load_table
from tests.report.synthetic import (
    PIXEL_NM,
    write_demo,
    write_epi_run,
    write_nerf_run,
    write_tiny_dataset,
    write_tracking_log,
)


def _only(parts):
    assert len(parts) == 1, [p.label for p in parts]
    return parts[0]


def test_dataset_with_truth_is_one_dataset_part(tmp_path):
    part = _only(discover_parts(write_tiny_dataset(tmp_path / "ds")))
    assert part.kinds == ("dataset",)
    assert part.dataset is not None and len(part.dataset.frames) == 4
    assert part.specimen == "cantilever" and part.pixel_size_nm == PIXEL_NM
    # The per-frame truth and the truth mesh belong to the dataset sections, not to the
    # generic depth-map and 3-D lists.
    assert part.depth_arrays == [] and part.models == []


def test_acquisition_is_told_from_its_tracking_log(tmp_path):
    root = write_tracking_log(write_tiny_dataset(tmp_path / "acq", acquisition=True))
    part = _only(discover_parts(root))
    assert part.kinds == ("acquisition", "dataset")
    [(source, table)] = part.tracking
    assert source == "tracking.csv" and set(table) == {"angle_deg", "error_um", "error_px"}
    # The log's mean error becomes a metric the papers' table can use.
    assert part.flat_metrics["tracking.mean_error_um"] == pytest.approx(
        np.mean(table["error_um"]))


def test_nerf_run_finds_renders_history_turntable_and_linked_dataset(tmp_path):
    dataset = write_tiny_dataset(tmp_path / "ds", specimen="nanotube")
    part = _only(discover_parts(write_nerf_run(tmp_path / "run", dataset=dataset)))
    assert part.kinds == ("nerf",)
    assert [(t.name, r.name) for t, r in part.render_pairs] == [
        ("view_001_gt.png", "view_001_render.png"), ("view_003_gt.png", "view_003_render.png")]
    assert [p.name for p in part.figures["animation"]] == ["turntable.gif"]
    [(path, series)] = part.histories
    assert path.name == "history.json" and set(series) == {"train", "probe"}
    assert set(series["probe"]) == {"iteration", "time_s", "psnr"}
    assert [p.name for p in part.models] == ["mesh.ply"]
    assert [p.name for p in part.depth_arrays] == ["depth_view_001.npy"]
    # config.json names the dataset: its specimen and pixel size come through.
    assert part.linked_dataset is not None
    assert part.specimen == "nanotube" and part.pixel_size_nm == PIXEL_NM
    assert part.flat_metrics["psnr"] == 33.5 and part.flat_metrics["truth.psnr"] == 34.0


def test_acquisition_journal_and_frame_extras_become_tracking_tables(tmp_path):
    root = write_tiny_dataset(tmp_path / "acq", acquisition=True, journal=True)
    part = _only(discover_parts(root))  # acquisition/ is the dataset's, not a part
    assert part.kinds == ("acquisition", "dataset")
    sources = dict(part.tracking)
    assert set(sources) == {"acquisition/frames (journal)", "dataset.json (frames' extra)"}
    journal = sources["acquisition/frames (journal)"]
    assert journal["frame"].tolist() == [0, 1, 2, 3]
    assert journal["tracking.error_um"].tolist() == pytest.approx([0.1, 0.2, 0.3, 0.4])
    extras = sources["dataset.json (frames' extra)"]
    assert extras["angle_deg"].tolist() == [0, 90, 180, 270]
    assert part.flat_metrics["dataset.mean_true_error_um"] == pytest.approx(0.25)
    assert part.flat_metrics["frames.mean_error_um"] == pytest.approx(0.25)
    # The journal's header is how the acquisition ran: a setting, not a result.
    assert [p.name for p, _ in part.settings] == ["header.json"] and part.metrics == []


def test_epi_run(tmp_path):
    part = _only(discover_parts(write_epi_run(tmp_path / "cube-epi")))
    assert part.kinds == ("epi",)
    assert sorted(p.name for p in part.models) == ["mesh.ply", "points.ply"]
    assert [p.name for p in part.depth_arrays] == ["depth.npy"]
    assert part.specimen == "cube"


def test_demo_folder_splits_into_its_parts(tmp_path):
    parts = discover_parts(write_demo(tmp_path / "demo"))
    assert {p.label: p.kinds for p in parts} == {
        "cantilever-data": ("acquisition", "dataset"),
        "cantilever-nerf": ("nerf",),
        "cube-epi": ("epi",),
    }


def test_subfolders_without_their_own_json_belong_to_the_run_above(tmp_path):
    run = write_nerf_run(tmp_path / "run")
    plots = run / "plots"
    plots.mkdir()
    (plots / "loss_curve.png").write_bytes((run / "renders" / "view_001_gt.png").read_bytes())
    part = _only(discover_parts(run))
    assert [p.name for p in part.figures["curve"]] == ["loss_curve.png"]


def test_a_folder_of_numbered_records_is_one_table_of_the_run_above(tmp_path):
    run = write_nerf_run(tmp_path / "run", full=False)
    (run / "log").mkdir()
    for i in range(5):
        (run / "log" / f"{i:03d}.json").write_text(
            f'{{"angle_deg": {10 * i}, "error_um": {0.1 * i}, "psnr": 30}}')
    part = _only(discover_parts(run))
    [(source, table)] = part.tracking
    assert source == "log (journal)" and table["error_um"].tolist() == pytest.approx(
        [0, 0.1, 0.2, 0.3, 0.4])


def test_a_broken_dataset_json_is_reported_not_raised(tmp_path):
    root = write_tiny_dataset(tmp_path / "ds")
    (root / "dataset.json").write_text("{not json")
    part = _only(discover_parts(root))
    assert part.dataset is None and "not valid JSON" in part.dataset_problem


@pytest.mark.parametrize(
    ("make", "message"),
    [
        (lambda p: p / "missing", r"run folder '.*missing' does not exist\.$"),
        (lambda p: (p / "file.txt").write_text("x") and p / "file.txt",
         r"'.*file\.txt' is a file; semrecon report expects a run or dataset folder\.$"),
        (lambda p: (p / "empty").mkdir() or p / "empty", r"holds nothing semrecon can report"),
        (lambda p: ((p / "notes").mkdir(), (p / "notes" / "a.txt").write_text("hi"))
         and p / "notes", r"holds nothing semrecon can report"),
    ],
)
def test_bad_input_is_one_sentence(tmp_path, make, message):
    with pytest.raises(ReportError, match=message) as caught:
        discover_parts(make(tmp_path))
    text = str(caught.value)
    assert text.endswith(".") and "\n" not in text
    assert len(re.findall(r"\.\s", text)) == 0  # one sentence


def test_readers_accept_the_common_table_shapes(tmp_path):
    (tmp_path / "a.jsonl").write_text('{"step": 1, "loss": 0.5}\n{"step": 2, "loss": 0.25}\n')
    (tmp_path / "b.json").write_text('{"history": {"iter": [1, 2, 3], "psnr": [20, 21, 22]}}')
    (tmp_path / "c.csv").write_text("step,loss,note\n1,0.5,a\n2,0.4,b\n")
    assert load_table(tmp_path / "a.jsonl")["loss"].tolist() == [0.5, 0.25]
    assert load_table(tmp_path / "b.json")["psnr"].tolist() == [20, 21, 22]
    assert set(load_table(tmp_path / "c.csv")) == {"step", "loss"}
    assert flatten_metrics({"a": 1, "b": {"c": 2.5, "d": True, "e": [1, 2]}}) == {
        "a": 1.0, "b.c": 2.5}


def test_tracking_errors_in_pixels_are_also_given_in_micrometres(tmp_path):
    from semrecon.report.discover import RunPart
    from semrecon.report.papers import PAPER_FIGURES, find_metric

    table = {"angle_deg": np.array([0.0, 5.0, 10.0]),
             "coarse_error_px": np.array([1.0, 2.0, 3.0])}
    part = RunPart(root=tmp_path, label=".", settings=[(tmp_path / "run.json",
                                                        {"pixel_size_nm": 200.0})],
                   tracking=[("dataset.json (frames' extra)", table)])
    metrics = part.flat_metrics
    assert metrics["dataset.mean_coarse_error_px"] == pytest.approx(2.0)
    assert metrics["dataset.mean_coarse_error_um"] == pytest.approx(0.4)
    assert metrics["dataset.max_coarse_error_um"] == pytest.approx(0.6)
    tracking = next(f for f in PAPER_FIGURES if "tracking" in f.quantity)
    assert find_metric(metrics, tracking.keys) == ("dataset.mean_coarse_error_um",
                                                   pytest.approx(0.4))
    # Without a pixel size there is no µm figure to invent.
    bare = RunPart(root=tmp_path, label=".", tracking=[("t.csv", table)])
    assert "t.mean_coarse_error_um" not in bare.flat_metrics
