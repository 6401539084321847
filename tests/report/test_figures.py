import io

import numpy as np
import pytest
import trimesh
from matplotlib.figure import Figure
from PIL import Image

from semrecon.report import ReportError
from semrecon.report.figures import add_scale_bar, depth_figure, image_png, nice_length
from semrecon.report.viewer import cluster_vertices, load_page_model


@pytest.mark.parametrize(("limit", "expected"), [(7.3, 5.0), (2.0, 2.0), (19.9, 10.0),
                                                 (0.034, 0.02), (150.0, 100.0)])
def test_nice_length_is_the_largest_1_2_5_not_above(limit, expected):
    assert nice_length(limit) == pytest.approx(expected)


def test_scale_bar_spans_its_length_in_pixels():
    figure = Figure()
    axes = figure.add_subplot()
    axes.imshow(np.zeros((100, 400)))
    # 400 px of 250 nm = 100 µm wide; a quarter is 25 µm, so the bar is 20 µm = 80 px.
    length_um = add_scale_bar(axes, 250.0, 400)
    assert length_um == 20.0
    bar = axes.artists[-1]
    rectangle = bar.size_bar.get_children()[0]
    assert rectangle.get_width() == pytest.approx(80.0)
    assert bar.txt_label.get_text() == "20 µm"


def test_depth_figure_is_a_png_with_nan_background():
    depth = np.full((30, 40), np.nan, dtype=np.float32)
    depth[5:25, 5:35] = np.linspace(1e5, 1.2e5, 30)
    png = depth_figure(depth, pixel_size_nm=200.0, title="t")
    image = Image.open(io.BytesIO(png))
    assert image.format == "PNG" and image.width > image.height


def test_image_png_fits_the_page():
    big = image_png(np.random.default_rng(0).random((100, 3000)), max_side_px=600)
    assert Image.open(io.BytesIO(big)).size == (600, 20)
    tiny = image_png(np.zeros((8, 12)), min_side_px=100)
    assert Image.open(io.BytesIO(tiny)).size == (108, 72)  # a whole factor (9)


def test_vertex_clustering_thins_a_mesh_and_keeps_its_shape():
    sphere = trimesh.creation.icosphere(5, radius=10.0)  # 20480 faces
    vertices, faces = cluster_vertices(sphere.vertices, sphere.faces, 1.5)
    assert len(faces) < len(sphere.faces) / 4
    assert faces.max() < len(vertices)
    assert np.all(faces[:, 0] != faces[:, 1]) and np.all(faces[:, 1] != faces[:, 2])
    # Merged vertices lie within a cell diagonal of the surface.
    radius = np.linalg.norm(vertices, axis=1)
    assert np.all(np.abs(radius - 10.0) < 1.5 * np.sqrt(3))


def test_page_model_respects_the_limits(tmp_path):
    sphere = trimesh.creation.icosphere(5, radius=10.0)
    sphere.export(tmp_path / "fine.ply")
    mesh = load_page_model(tmp_path / "fine.ply", max_faces=3000)
    assert mesh.kind == "mesh" and 0.3 * 3000 < len(mesh.indices) <= 3000
    assert mesh.source_faces == 20480
    points = np.random.default_rng(1).random((5000, 3))
    trimesh.PointCloud(points).export(tmp_path / "cloud.ply")
    cloud = load_page_model(tmp_path / "cloud.ply", max_points=1000)
    assert cloud.kind == "points" and len(cloud.positions) == 1000
    assert cloud.source_vertices == 5000
    # The same subset every time (a seeded choice).
    again = load_page_model(tmp_path / "cloud.ply", max_points=1000)
    assert np.array_equal(cloud.positions, again.positions)


def test_a_coloured_mesh_is_thinned_with_its_colours(tmp_path):
    sphere = trimesh.creation.icosphere(5, radius=10.0)
    # Red above the equator, blue below: clustering must average each side's colour.
    upper = sphere.vertices[:, 2] > 0
    colours = np.where(upper[:, None], [255, 0, 0, 255], [0, 0, 255, 255]).astype(np.uint8)
    trimesh.Trimesh(sphere.vertices, sphere.faces, vertex_colors=colours,
                    process=False).export(tmp_path / "coloured.ply")
    model = load_page_model(tmp_path / "coloured.ply", max_faces=3000)
    assert model.kind == "mesh" and len(model.indices) <= 3000
    assert model.colored_by == "vertex colours" and len(model.colors) == len(model.positions)
    top = model.positions[:, 2] > 2.0  # cells wholly above the equator stay pure red
    assert np.all(model.colors[top] == [255, 0, 0])
    assert np.all(model.colors[model.positions[:, 2] < -2.0] == [0, 0, 255])


def test_ply_units_and_intensity_are_read(tmp_path):
    header = ("ply\nformat ascii 1.0\ncomment units nm\nelement vertex 3\nproperty float x\n"
              "property float y\nproperty float z\nproperty uchar intensity\nend_header\n")
    (tmp_path / "p.ply").write_text(header + "0 0 0 0\n1 0 0 128\n0 1 0 255\n")
    model = load_page_model(tmp_path / "p.ply")
    assert model.units == "nm" and model.colored_by == "intensity"
    assert model.colors[:, 0].tolist() == [64, 160, 255]  # grey from 0.25 up


def test_broken_model_raises_one_sentence(tmp_path):
    (tmp_path / "bad.ply").write_bytes(b"not a ply at all")
    with pytest.raises(ReportError, match=r"3-D file '.*bad\.ply' does not read"):
        load_page_model(tmp_path / "bad.ply")


def test_first_view_frames_the_bulk_not_the_outliers(tmp_path):
    points = np.random.default_rng(2).random((2000, 3))
    points[:5] *= 1000.0  # a few wild points, as a noisy reconstruction leaves
    trimesh.PointCloud(points).export(tmp_path / "noisy.ply")
    model = load_page_model(tmp_path / "noisy.ply")
    assert model.extent.max() > 500  # the caption's box still holds everything
    assert model.frame_radius < 2.0  # the view frames the unit cube of real points
