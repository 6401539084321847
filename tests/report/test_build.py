import base64
import json
import re

import numpy as np
import pytest

from semrecon.cli import main
from semrecon.report import ReportConfig, assemble_report, build_report
from semrecon.report.papers import PAPER_FIGURES
from tests.report.synthetic import write_demo, write_nerf_run, write_tiny_dataset

#: Attributes and CSS that would make the browser fetch something from outside the file.
EXTERNAL = re.compile(r"""(?:src|href|poster|data)\s*=\s*["']?\s*(?:https?:)?//"""
                      r"""|url\(\s*["']?\s*(?:https?:)?//|@import""", re.IGNORECASE)


@pytest.fixture(scope="module")
def demo_report(tmp_path_factory):
    root = write_demo(tmp_path_factory.mktemp("demo") / "demo")
    return root, assemble_report(root)


def test_page_is_self_contained(demo_report):
    for outside in ('<img src="https://cdn.example/x.png">', "<script src='//cdn/x.js'>",
                    "background: url( http://x/y.png)", '@import "x.css"'):
        assert EXTERNAL.search(outside), outside
    _, report = demo_report
    page = report.html
    assert not EXTERNAL.search(page)
    assert "http://" not in page and "https://" not in page
    # Every picture is inlined, the script and style are in the page.
    sources = re.findall(r'<(?:img|video)[^>]*\bsrc="([^"]*)"', page)
    assert sources and all(s.startswith("data:image/") or s.startswith("data:video/")
                           for s in sources)
    assert "<script src" not in page and '<link rel="stylesheet"' not in page
    assert "function Viewer(" in page and "canvas.sr-viewer" in page


def test_papers_numbers_stand_beside_ours(demo_report):
    _, report = demo_report
    page = report.html
    for figure in PAPER_FIGURES:
        assert f"<td>{figure.text}</td>" in page, figure
    papers = page.split('id="papers"', 1)[1].split("</table>", 1)[0]
    rows = re.findall(r"<tr>(.*?)</tr>", papers)
    cantilever_psnr = next(r for r in rows if "AFM cantilever" in r and "PSNR" in r)
    assert "33.5" in cantilever_psnr and "better" in cantilever_psnr
    nanotube_psnr = next(r for r in rows if "nanotube" in r and "PSNR" in r)
    assert nanotube_psnr.endswith("<td>—</td>")  # no nanotube run here
    tracking = next(r for r in rows if "tracking error" in r)
    assert "0.3" in tracking and "tracking.mean_error_um" in tracking
    cube = next(r for r in rows if "mean error (%)" in r)
    assert "2.9" in cube


def test_every_kind_of_section_is_there(demo_report):
    _, report = demo_report
    titles = {(part.label, s.title) for part, s in report.sections if s.present}
    assert {
        ("cantilever-data", "Dataset"), ("cantilever-data", "Tracking error"),
        ("cantilever-data", "Ground-truth depth"), ("cantilever-data", "3-D view: the true mesh"),
        ("cantilever-nerf", "Metrics"), ("cantilever-nerf", "Held-out renders beside ground truth"),
        ("cantilever-nerf", "Training curves"), ("cantilever-nerf", "Turntable"),
        ("cantilever-nerf", "Depth maps"), ("cantilever-nerf", "3-D view"),
        ("cube-epi", "Metrics"), ("cube-epi", "Depth maps"), ("cube-epi", "3-D view"),
    } <= titles
    assert not report.left_out
    assert "could not be built" not in report.html
    # Four 3-D views: the truth mesh, the run's mesh, the EPI mesh and point cloud.
    assert len(re.findall(r'<canvas class="sr-viewer" data-model="model-\d+"', report.html)) == 4
    assert report.html.count("data:image/gif;base64,") == 1


def test_viewer_payload_decodes_to_the_model(demo_report):
    _, report = demo_report
    blocks = re.findall(r'<script type="application/json" id="(model-\d+)">(.*?)</script>',
                        report.html)
    assert [b[0] for b in blocks] == ["model-0", "model-1", "model-2", "model-3"]
    payload = json.loads(blocks[0][1])
    positions = np.frombuffer(base64.b64decode(payload["positions"]), "<f4").reshape(-1, 3)
    indices = np.frombuffer(base64.b64decode(payload["indices"]), "<u4").reshape(-1, 3)
    colors = np.frombuffer(base64.b64decode(payload["colors"]), np.uint8).reshape(-1, 3)
    assert payload["kind"] == "mesh" and len(positions) == len(colors) == 162
    assert len(indices) == 320 and indices.max() == 161
    # Centred on the box centre, the icosphere's radius (4000 nm) survives.
    assert np.allclose(np.linalg.norm(positions, axis=1), 4000.0, rtol=1e-4)


def test_demo_folder_is_summarised_and_its_eval_joins_the_run(tmp_path):
    root = write_demo(tmp_path / "demo", summary=True)
    report = assemble_report(root)
    labels = [part.label for part in report.parts]
    assert "cantilever-nerf/eval" not in labels  # the evaluation is part of its run
    demo = report.parts[0]
    assert demo.label == "." and demo.kinds == ("demo",)
    assert "demo — semrecon demo" in report.html
    assert "radiance-field run" not in report.html.split("cantilever-data")[0].split(
        "Against the papers")[-1]
    assert not report.left_out, report.left_out
    assert "left out" not in report.html
    section = next(s for p, s in report.sections if p is demo)
    assert section.title == "The demo" and "12.3 s" in section.body
    assert "no outline found." in section.body and "96 × 72" in section.body
    nerf = next(p for p in report.parts if p.label == "cantilever-nerf")
    assert "nerf" in nerf.kinds and nerf.flat_metrics["psnr"] == 33.5
    # The demo's own summary is not a run of its own in the papers' table.
    papers = report.html.split('id="papers"', 1)[1].split("</table>", 1)[0]
    assert "(.:" not in papers and "(cantilever-nerf: psnr)" in papers


def test_a_mesh_copied_into_two_folders_is_drawn_once(tmp_path):
    root = write_demo(tmp_path / "demo")
    truth = root / "cantilever-data" / "truth" / "mesh.ply"
    (root / "cantilever-nerf" / "mesh.ply").write_bytes(truth.read_bytes())
    page = assemble_report(root).html
    assert len(re.findall(r'<canvas class="sr-viewer" data-model="model-\d+"', page)) == 3
    assert "mesh.ply: the same file as cantilever-data/truth/mesh.ply, drawn there." in page


def test_photographs_are_inlined_as_jpeg_and_small_ones_stay_exact():
    from semrecon.report.figures import image_png, photo_uri

    rng = np.random.default_rng(0)
    photo = np.clip(0.4 + 0.1 * rng.standard_normal((300, 400)), 0, 1)  # a noisy SEM image
    uri = photo_uri(photo, max_side_px=720)
    assert uri.startswith("data:image/jpeg;base64,")
    assert len(base64.b64decode(uri.split(",", 1)[1])) < 0.6 * len(image_png(photo))
    # Enlarged tiny images keep their pixels exact (PNG).
    assert photo_uri(photo[:20, :30]).startswith("data:image/png;base64,")


def test_missing_sections_are_noted_not_fatal(tmp_path):
    run = write_nerf_run(tmp_path / "run", full=False)  # metrics and settings only
    report = assemble_report(run)
    notes = "\n".join(report.left_out)
    for title in ("Held-out renders beside ground truth", "Training curves", "Turntable",
                  "Depth maps", "3-D view"):
        assert f"{title} — " in notes
        assert f"{title}: left out — " in report.html
    assert "Metrics" in {s.title for _, s in report.sections if s.present}


def test_unreadable_inputs_become_notes(tmp_path):
    run = write_nerf_run(tmp_path / "run")
    (run / "mesh.ply").write_bytes(b"ply\nformat binary_little_endian 1.0\ngarbage")
    np.save(run / "depth_view_001.npy", np.zeros(5))  # not a map
    report = assemble_report(run)
    assert "does not read as a mesh or point cloud" in report.html
    assert "not a 2-D map" in report.html
    assert "could not be built" not in report.html


def test_build_writes_atomically_where_asked(tmp_path):
    root = write_tiny_dataset(tmp_path / "ds")
    written = build_report(root)
    assert written == root / "report.html" and written.read_text().startswith("<!DOCTYPE html>")
    other = build_report(root, out=tmp_path / "elsewhere" / "page.html",
                         config=ReportConfig(title="my title"))
    assert "<title>my title</title>" in other.read_text()
    assert not [p for p in (root, other.parent) for q in p.iterdir() if q.name.startswith(".")]
    # A second report of the same folder does not report the first one.
    again = assemble_report(root)
    assert "report.html" not in again.html


def test_cli_report(tmp_path, capsys):
    run = write_nerf_run(tmp_path / "run", full=False)
    assert main(["report", str(run), "--max-points", "1000"]) == 0
    captured = capsys.readouterr()
    assert (run / "report.html").is_file() and "wrote" in captured.out
    assert "left out:" in captured.err
    assert main(["report", str(run), "--out", str(tmp_path / "r.html")]) == 0
    assert (tmp_path / "r.html").is_file()


def test_cli_bad_input_exits_1_with_one_line(tmp_path, capsys):
    assert main(["report", str(tmp_path / "nope")]) == 1
    error = capsys.readouterr().err
    assert error.count("\n") == 1 and "does not exist" in error
    (tmp_path / "empty").mkdir()
    assert main(["report", str(tmp_path / "empty")]) == 1
    assert "holds nothing semrecon can report" in capsys.readouterr().err


def test_config_is_checked():
    from semrecon.core import ConfigError

    with pytest.raises(ConfigError, match="max_points must be a positive integer"):
        ReportConfig(max_points=0)


def test_cube_check_of_semrecon_measure_fills_dings_rows(tmp_path):
    from tests.report.synthetic import write_epi_run

    run = write_epi_run(tmp_path / "cube-epi")
    metrics = json.loads((run / "metrics.json").read_text())
    for key in ("mean_error_pct", "min_error_pct", "max_error_pct", "mean_side_um"):
        del metrics[key]
    (run / "metrics.json").write_text(json.dumps(metrics))
    # What `semrecon measure RUN --cube --json` prints, saved beside the run.
    groups = {"lateral": {"mean_pct": 1.5, "min_pct": 0.2, "max_pct": 3.0,
                          "mean_length_nm": 46500.0},
              "all": {"mean_pct": 2.5, "min_pct": 0.2, "max_pct": 6.0,
                      "mean_length_nm": 45900.0}}
    (run / "cube_check.json").write_text(json.dumps(
        {"lengths_um": {"AB": 46.1}, "errors": {"signed_pct": {"AB": -1.9},
                                                "groups": groups}}))
    page = assemble_report(run).html
    papers = page.split('id="papers"', 1)[1].split("</table>", 1)[0]
    rows = {re.search(r"<td>([^<]*\((?:µm|%)\))</td>", r).group(1): r
            for r in re.findall(r"<tr>(.*?)</tr>", papers) if "micro-cube" in r}
    assert "45.9" in rows["mean side length (µm)"]  # 45 900 nm shown in µm
    assert "2.5" in rows["mean error (%)"] and "errors.groups.all.mean_pct" in rows[
        "mean error (%)"]
    assert "0.2" in rows["min error (%)"] and "6 " in rows["max error (%)"]
