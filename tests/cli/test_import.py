"""``semrecon import`` end to end: real and synthetic series, every bad input refused."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
import tifffile

from semrecon.cli import main
from semrecon.core import read_dataset
from semrecon.geometry import rotation_about_axis
from tests.sem.test_readers import sample_indices, write_zeiss_tiff


def _zeiss_series(folder: Path, tilts=(3, -3, 0), **fields) -> list[Path]:
    """Zeiss files at the given tilts, written in that (unsorted) order."""
    folder.mkdir(parents=True, exist_ok=True)
    return [write_zeiss_tiff(folder / f"tilt_{i}.tif", sample_indices(seed=i),
                             ap_stage_at_t=f"{t:.1f} °", **fields)
            for i, t in enumerate(tilts)]


def _info(path: Path, capsys) -> dict:
    capsys.readouterr()
    assert main(["info", str(path), "--json"]) == 0
    return json.loads(capsys.readouterr().out)


def _nothing_left(out: Path) -> bool:
    """No dataset folder and no staging or retired leftovers beside it."""
    leftovers = [p for p in out.parent.iterdir() if p.name.startswith(f".{out.name}.")]
    return not out.exists() and not leftovers


def _refused(capsys, *needles: str) -> str:
    """The one error line on stderr; it names every needle."""
    err = capsys.readouterr().err
    errors = [line for line in err.splitlines() if ": error: " in line]
    assert len(errors) == 1, err
    line = errors[0]
    assert line.startswith("semrecon import: error: ") or line.startswith(
        "semrecon info: error: ")
    assert line.endswith("."), line
    for needle in needles:
        assert needle in line, (needle, line)
    return line


# --------------------------------------------------------------------------- success


def test_import_pollen_then_info_json(pollen_dir, tmp_path, capsys):
    files = sorted(str(p) for p in pollen_dir.glob("*.tif"))
    out = tmp_path / "pollen-ds"
    assert main(["import", *files, "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "tilt series of 7 frames" in printed and "quarter turn" in printed
    summary = _info(out, capsys)
    assert summary["kind"] == "tilt" and summary["count"] == 7
    assert [f["tilt_deg"] for f in summary["frames"]] == [-9.0, -6.0, -3.0, 0.0, 3.0, 6.0, 9.0]
    assert all(f["pixel_size_nm"] == pytest.approx(55.82) for f in summary["frames"])
    assert [f["file"] for f in summary["frames"]] == [f"images/{i:03d}.png" for i in range(7)]
    assert [Path(f["source_file"]).name for f in summary["frames"]] == [
        f"pot_0{i}.tif" for i in range(7)]
    assert (summary["camera"]["width"], summary["camera"]["height"]) == (1536, 2048)
    dataset = read_dataset(out)
    # 16-bit PNG holds the 8-bit data exactly (v · 257)
    png = cv2.imread(str(out / "images/003.png"), cv2.IMREAD_UNCHANGED)
    assert png.dtype == np.uint16
    assert np.array_equal(png, tifffile.imread(pollen_dir / "pot_03.tif").astype(np.uint16) * 257)
    frame = dataset.frames[0]
    assert frame.measured.tilt_deg == -9.0 and frame.measured.y_nm == pytest.approx(65.7522e6)
    assert frame.magnification == 1000.0 and frame.working_distance_mm == 6.2
    assert frame.beam_kv == 1.0 and frame.detector == "SE2"
    assert frame.anchor_px == (767.5, 1023.5)
    assert frame.extra["vendor_metadata"]["ap_stage_at_t"] == ["Stage at T", -9.0, "°"]
    assert dataset.metadata["vendor"] == "zeiss"
    assert dataset.metadata["tilt_axis_image_deg"] == 90.0
    np.testing.assert_allclose(dataset.rotation_axis, [1.0, 0.0, 0.0])


def test_import_sorts_by_tilt_and_keeps_records(tmp_path, capsys):
    paths = _zeiss_series(tmp_path / "raw", tilts=(3, -3, 0))
    out = tmp_path / "ds"
    assert main(["import", *map(str, paths), "--out", str(out)]) == 0
    summary = _info(out, capsys)
    assert [f["tilt_deg"] for f in summary["frames"]] == [-3.0, 0.0, 3.0]
    assert [Path(f["source_file"]).name for f in summary["frames"]] == [
        "tilt_1.tif", "tilt_2.tif", "tilt_0.tif"]
    dataset = read_dataset(out)
    stack = dataset.load_stack()
    assert np.array_equal(stack[0], (sample_indices(seed=1) / 255.0).astype(np.float32))
    # poses: rotation about the tilt axis x of {M} by the opposite angle (eq. 5, H(−θ))
    for frame in dataset.frames:
        expected = rotation_about_axis([1, 0, 0], -math.radians(frame.tilt_deg))
        np.testing.assert_allclose(frame.pose.rotation, expected, atol=1e-12)
    assert dataset.camera.pixel_size_nm == pytest.approx(250.0)


def _plain_frames(folder, count: int) -> list:
    """``count`` PNG frames without SEM metadata in ``folder``."""
    paths = [folder / f"frame{i}.png" for i in range(count)]
    for i, path in enumerate(paths):
        cv2.imwrite(str(path), sample_indices(seed=i))
    return paths


def test_import_files_without_metadata_with_command_line_values(tmp_path, capsys):
    paths = _plain_frames(tmp_path, 3)
    out = tmp_path / "ds"
    code = main(["import", *map(str, paths), "--out", str(out), "--pixel-size-nm", "12.5",
                 "--tilt-start", "-5", "--tilt-step", "5"])
    assert code == 0
    err = capsys.readouterr().err
    assert err.count("warning:") == 3 and "no SEM metadata" in err
    summary = _info(out, capsys)
    assert [f["tilt_deg"] for f in summary["frames"]] == [-5.0, 0.0, 5.0]
    assert all(f["pixel_size_nm"] == 12.5 for f in summary["frames"])
    assert read_dataset(out).metadata["tilt_axis_from"] == "assumed (no metadata)"


def test_import_rotation_series_from_metadata(tmp_path, capsys):
    folder = tmp_path / "raw"
    folder.mkdir()
    paths = [write_zeiss_tiff(folder / f"r{i}.tif", ap_stage_at_r=f"{r:.1f} °",
                              ap_stage_at_t="30.0 °")
             for i, r in enumerate((90, 0, 45))]
    out = tmp_path / "ds"
    assert main(["import", *map(str, paths), "--out", str(out), "--kind", "rotation"]) == 0
    summary = _info(out, capsys)
    assert summary["kind"] == "rotation"
    assert [f["angle_deg"] for f in summary["frames"]] == [0.0, 45.0, 90.0]
    dataset = read_dataset(out)
    # the rotation stage sits on the tilted cradle: its axis is z turned 30° about x
    axis = rotation_about_axis([1, 0, 0], math.radians(30.0)) @ [0.0, 0.0, 1.0]
    np.testing.assert_allclose(dataset.rotation_axis, axis, atol=1e-12)


def test_overwrite(tmp_path, capsys):
    paths = list(map(str, _zeiss_series(tmp_path / "raw")))
    out = tmp_path / "ds"
    assert main(["import", *paths, "--out", str(out)]) == 0
    assert main(["import", *paths, "--out", str(out)]) == 1
    _refused(capsys, str(out), "already exists")
    assert main(["import", *paths, "--out", str(out), "--overwrite"]) == 0


def test_import_via_subprocess(tmp_path):
    paths = list(map(str, _zeiss_series(tmp_path / "raw")))
    out = tmp_path / "ds"
    result = subprocess.run(
        [sys.executable, "-m", "semrecon.cli.main", "import", *paths, "--out", str(out)],
        capture_output=True, text=True, check=False,
        env={**os.environ, "SEMRECON_PROGRESS": "0"},
    )
    assert result.returncode == 0, result.stderr
    assert "tilt series of 3 frames" in result.stdout
    assert read_dataset(out).kind == "tilt"
    bad = subprocess.run(
        [sys.executable, "-m", "semrecon.cli.main", "import", paths[0], "--out",
         str(tmp_path / "ds2"), "--tilt-deg", "1", "2"],
        capture_output=True, text=True, check=False, env={**os.environ, "SEMRECON_PROGRESS": "0"},
    )
    assert bad.returncode == 2 and "--tilt-deg got 2 angles for 1 files" in bad.stderr


# ----------------------------------------------------------------------- bad input


def test_truncated_tiff(tmp_path, capsys):
    paths = _zeiss_series(tmp_path / "raw")
    whole = paths[1].read_bytes()
    paths[1].write_bytes(whole[: len(whole) // 2])
    out = tmp_path / "ds"
    assert main(["import", *map(str, paths), "--out", str(out)]) == 1
    _refused(capsys, "tilt_1.tif", "truncated")
    assert _nothing_left(out)


def test_file_that_is_not_an_image(tmp_path, capsys):
    paths = _zeiss_series(tmp_path / "raw")
    notes = tmp_path / "raw" / "notes.txt"
    notes.write_text("tilts: -3 0 3\n")
    out = tmp_path / "ds"
    assert main(["import", *map(str, paths), str(notes), "--out", str(out)]) == 1
    _refused(capsys, "notes.txt", "is not an image")
    assert _nothing_left(out)


def test_tiff_without_metadata_and_no_pixel_size(tmp_path, capsys):
    path = tmp_path / "plain.tif"
    tifffile.imwrite(path, sample_indices())
    out = tmp_path / "ds"
    assert main(["import", str(path), "--out", str(out), "--tilt-deg", "0"]) == 1
    line = _refused(capsys, "plain.tif", "records no pixel size", "--pixel-size-nm")
    assert "warning" not in line
    assert _nothing_left(out)


def test_tiff_without_metadata_and_no_angles(tmp_path, capsys):
    path = tmp_path / "plain.tif"
    tifffile.imwrite(path, sample_indices())
    out = tmp_path / "ds"
    assert main(["import", str(path), "--out", str(out), "--pixel-size-nm", "5"]) == 1
    _refused(capsys, "plain.tif", "records no stage tilt", "--tilt-deg")
    assert _nothing_left(out)


def test_frames_of_mismatched_size(tmp_path, capsys):
    paths = _zeiss_series(tmp_path / "raw", tilts=(0, 3))
    write_zeiss_tiff(paths[1], sample_indices(width=80, height=48), ap_stage_at_t="3.0 °",
                     dp_image_store="80 * 48")
    out = tmp_path / "ds"
    assert main(["import", *map(str, paths), "--out", str(out)]) == 1
    _refused(capsys, "tilt_1.tif", "80×48 px", "tilt_0.tif", "64×48 px")
    assert _nothing_left(out)


def test_frames_of_different_pixel_size(tmp_path, capsys):
    paths = _zeiss_series(tmp_path / "raw", tilts=(0,))
    paths += _zeiss_series(tmp_path / "raw2", tilts=(3,), ap_image_pixel_size="300 nm")
    out = tmp_path / "ds"
    assert main(["import", *map(str, paths), "--out", str(out)]) == 1
    _refused(capsys, "300 nm", "250 nm", "one magnification")
    assert _nothing_left(out)


def test_tilt_series_with_changing_rotation(tmp_path, capsys):
    paths = _zeiss_series(tmp_path / "raw", tilts=(0,))
    paths += _zeiss_series(tmp_path / "raw2", tilts=(3,), ap_stage_at_r="10.0 °")
    out = tmp_path / "ds"
    assert main(["import", *map(str, paths), "--out", str(out)]) == 1
    _refused(capsys, "stage rotation", "one series needs one stage rotation")
    assert _nothing_left(out)


def test_dataset_naming_a_missing_frame(tmp_path, capsys):
    paths = _zeiss_series(tmp_path / "raw")
    out = tmp_path / "ds"
    assert main(["import", *map(str, paths), "--out", str(out)]) == 0
    (out / "images" / "001.png").unlink()
    capsys.readouterr()
    assert main(["info", str(out)]) == 1
    _refused(capsys, "images/001.png", "does not exist")


def test_failure_while_writing_leaves_nothing(tmp_path, capsys, monkeypatch):
    """A crash after some images were written still leaves no partial folder."""
    import semrecon.core.dataset as dataset_module

    paths = _zeiss_series(tmp_path / "raw")
    written = []

    def failing_write(path, image):
        if written:
            raise OSError(f"disk full while writing '{path.name}'")
        written.append(path)
        cv2.imwrite(str(path), np.zeros((2, 2), np.uint16))

    monkeypatch.setattr(dataset_module, "write_image", failing_write)
    out = tmp_path / "ds"
    assert main(["import", *map(str, paths), "--out", str(out)]) == 1
    assert "disk full" in capsys.readouterr().err
    assert written and _nothing_left(out)


@pytest.mark.parametrize("extra", [
    ["--tilt-deg", "0", "1"],  # 2 angles for 3 files
    ["--tilt-deg", "0", "1", "2", "--tilt-start", "0", "--tilt-step", "1"],
    ["--tilt-start", "0"],
    ["--pixel-size-nm", "-1"],
])
def test_inconsistent_options_are_usage_errors(tmp_path, capsys, extra):
    paths = list(map(str, _zeiss_series(tmp_path / "raw")))
    out = tmp_path / "ds"
    assert main(["import", *paths, "--out", str(out), *extra]) == 2
    assert "semrecon import: error:" in capsys.readouterr().err
    assert _nothing_left(out)


def test_missing_out_is_a_usage_error(tmp_path):
    with pytest.raises(SystemExit) as done:
        main(["import", str(tmp_path / "a.tif")])
    assert done.value.code == 2


def test_written_dataset_has_the_usual_permissions(tmp_path):
    """Files and folders follow the umask, not mkstemp's private 0600 / 0700."""
    out = tmp_path / "ds"
    assert main(["import", *map(str, _zeiss_series(tmp_path / "raw")), "--out", str(out)]) == 0
    mask = os.umask(0o022)
    os.umask(mask)
    assert (out / "dataset.json").stat().st_mode & 0o777 == 0o666 & ~mask
    assert (out / "images" / "000.png").stat().st_mode & 0o777 == 0o666 & ~mask
    assert out.stat().st_mode & 0o777 == 0o777 & ~mask


def test_tilt_outside_the_sane_range(tmp_path, capsys):
    paths = list(map(str, _zeiss_series(tmp_path / "raw", tilts=(0, 3))))
    out = tmp_path / "ds"
    assert main(["import", *paths, "--out", str(out), "--tilt-deg", "0", "95"]) == 1
    _refused(capsys, "tilt_1.tif", "95°", "−90…90°")
    assert _nothing_left(out)


def test_a_tilt_axis_given_on_the_command_line_replaces_the_assumption(tmp_path, capsys):
    paths = _plain_frames(tmp_path, 2)
    out = tmp_path / "ds"
    code = main(["import", *map(str, paths), "--out", str(out), "--pixel-size-nm", "12.5",
                 "--tilt-start", "-5", "--tilt-step", "10", "--tilt-axis-deg", "30"])
    assert code == 0
    capsys.readouterr()
    metadata = read_dataset(out).metadata
    assert metadata["tilt_axis_from"] == "command line"
    assert metadata["tilt_axis_image_deg"] == 30.0
    assert not [note for note in metadata["notes"] if "tilt axis" in note]
