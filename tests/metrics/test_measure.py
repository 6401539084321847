"""Distances between picks and the micro-cube check of Ding's Table 2."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from semrecon.core.errors import ConfigError
from semrecon.core.records import CentralCamera
from semrecon.epi.synthetic import Box, render_box_stack
from semrecon.geometry import linear_series_pose
from semrecon.metrics import (
    CUBE_EDGES,
    edge_errors,
    fit_plane,
    locate_pixel,
    measure_cube,
    measure_pairs,
    surface_segments,
)

FOCAL, PIXEL, EDGE = 66_000.0, 397.0, 30_000.0


def _cube_scene(noise_nm=0.0, seed=0):
    """Depth (Z) and an SE-like image of a 30 µm cube with a blind hole, top view."""
    half = EDGE / 2
    scene = render_box_stack(count=3, size=(160, 120), focal_px=FOCAL, pixel_size_nm=PIXEL,
                             boxes=(Box((-half, half), (-half, half), EDGE),), noise_sigma=0.0,
                             texture_contrast=0.0, base_intensity=(0.3, 0.5))
    depth = scene.depth_nm.copy()
    image = scene.stack[scene.reference].copy()
    top = depth < FOCAL * PIXEL - 0.5 * EDGE
    rows, cols = np.nonzero(top)
    # A blind hole, 10 µm deep, dark in the image.
    hole = np.zeros_like(top)
    hole[rows.min() + 12: rows.min() + 28, cols.min() + 12: cols.min() + 28] = True
    depth[hole] += 10_000.0
    image[hole] = 0.15
    # The edge line: one bright pixel wide along the outline.
    outline = top & ~cv2.erode(top.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
    image[outline] = 0.95
    rng = np.random.default_rng(seed)
    depth += rng.normal(0.0, noise_nm, depth.shape)
    camera = CentralCamera.from_pivot_distance(FOCAL * PIXEL, PIXEL, 160, 120)
    pose = linear_series_pose(0.0, [1, 0, 0], camera.pivot_distance_nm)
    return depth, image, camera, pose


def test_robust_plane_ignores_a_minority_on_one_side():
    rng = np.random.default_rng(0)
    xy = rng.uniform(-1000, 1000, (2000, 2))
    z = 5.0 + 0.01 * xy[:, 0] + rng.normal(0, 0.1, 2000)
    z[:400] -= 300.0  # holes
    plane = fit_plane(np.column_stack([xy, z]))
    assert plane.count == pytest.approx(1600, abs=30)
    assert abs(plane.normal @ np.array([-0.01, 0.0, 1.0])) / np.linalg.norm([-0.01, 0, 1]) \
        == pytest.approx(1.0, abs=1e-6)
    with pytest.raises(ConfigError, match="at least 3"):
        fit_plane(np.zeros((2, 3)))


def test_plane_along_the_line_of_sight_survives_depth_noise_beyond_the_spread():
    # A depth map's plane: z = 5 + 0.1 x, lateral spread ±1 (σ 0.58), depth noise σ 2.
    rng = np.random.default_rng(1)
    xy = rng.uniform(-1.0, 1.0, (20_000, 2))
    z = 5.0 + 0.1 * xy[:, 0] + rng.normal(0.0, 2.0, len(xy))
    points = np.column_stack([xy, z])
    true_normal = np.array([-0.1, 0.0, 1.0]) / np.linalg.norm([-0.1, 0.0, 1.0])
    tilt = np.degrees(np.arccos(abs(fit_plane(points).normal @ true_normal)))
    assert tilt > 45  # total least squares turns the noise into the plane
    plane = fit_plane(points, along=(0.0, 0.0, 1.0))
    # Least squares along z: slope error σ/(spread·√N) ≈ 0.025 (3σ bound below).
    slope = -plane.normal[0] / plane.normal[2]
    assert slope == pytest.approx(0.1, abs=0.075)
    assert abs(plane.normal[1] / plane.normal[2]) < 0.075
    assert plane.offset / plane.normal[2] == pytest.approx(5.0, abs=0.1)
    # Noise-free, any direction of the errors gives the exact plane.
    exact = np.column_stack([xy, 5.0 + 0.1 * xy[:, 0]])
    for along in ((0.0, 0.0, 1.0), (0.3, -0.2, 1.0)):
        fitted = fit_plane(exact, along=along)
        assert abs(fitted.normal @ true_normal) == pytest.approx(1.0, abs=1e-9)


def test_pixel_and_plane_picks_and_pairs():
    depth, _, camera, _ = _cube_scene(noise_nm=500.0)
    labels = surface_segments(depth, max_jump_nm=3000.0)
    assert labels.max() >= 1
    ground_pixel, top_pixel = (10.0, 10.0), (80.0, 40.0)
    for snap in ("plane", "pixel"):
        ground, _ = locate_pixel(depth, camera, ground_pixel, snap=snap, labels=labels)
        top, info = locate_pixel(depth, camera, top_pixel, snap=snap, labels=labels)
        assert ground[2] - top[2] == pytest.approx(EDGE, abs=600.0 if snap == "pixel" else 60.0)
        assert info["depth_nm"] == pytest.approx(top[2])
    lengths = measure_pairs({"A": np.zeros(3), "B": np.array([3.0, 4.0, 0.0])}, ["AB", "A-B"])
    assert lengths == {"AB": 5.0, "A-B": 5.0}
    with pytest.raises(ConfigError, match="not picked"):
        measure_pairs({"A": np.zeros(3)}, ["AZ"])
    with pytest.raises(ConfigError, match="outside"):
        locate_pixel(depth, camera, (500.0, 5.0))


def test_edge_errors_groups():
    errors = edge_errors({"AB": 48.0, "AE": 45.0}, 47.0, {"lateral": ("AB",),
                                                          "vertical": ("AE",)})
    assert errors["signed_pct"]["AE"] == pytest.approx(-200 / 47)
    assert errors["groups"]["all"]["max_pct"] == pytest.approx(200 / 47)
    assert errors["groups"]["lateral"]["mean_pct"] == pytest.approx(100 / 47)


@pytest.mark.parametrize("use_image", [True, False])
def test_the_cube_check_measures_ding_s_nine_edges(use_image):
    depth, image, camera, pose = _cube_scene(noise_nm=800.0)
    result = measure_cube(depth, camera, pose=pose, true_edge_nm=EDGE,
                          image=image if use_image else None)
    assert set(result.lengths_nm) == set(CUBE_EDGES["lateral"] + CUBE_EDGES["vertical"])
    groups = result.errors["groups"]
    assert groups["vertical"]["max_pct"] < 1.0
    assert groups["lateral"]["max_pct"] < (2.0 if use_image else 3.0)
    # A lies top-left in the image, E straight below it on the ground ({W}: z = 0).
    assert result.pixels_uv["A"][0] < result.pixels_uv["B"][0]
    assert result.pixels_uv["A"][1] < result.pixels_uv["C"][1]
    assert result.vertices_nm["E"][2] == pytest.approx(0.0, abs=300.0)
    assert result.vertices_nm["A"][2] == pytest.approx(EDGE, abs=300.0)


def test_the_cube_check_refuses_a_hopeless_map():
    _, image, camera, pose = _cube_scene()
    noise = np.random.default_rng(1).normal(26e6, 5e6, (120, 160))
    with pytest.raises(ConfigError):
        measure_cube(noise, camera, pose=pose, image=image)
