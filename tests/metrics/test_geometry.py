"""Chamfer accuracy/completeness and F-score on shapes with known answers."""

import numpy as np
import pytest
import trimesh

from semrecon.core.errors import ShapeError
from semrecon.metrics.geometry import (
    chamfer_fscore,
    crop_mesh_to_box,
    mesh_metrics,
    surface_point_metrics,
)


def test_identical_point_sets_score_perfectly():
    points = np.random.default_rng(0).random((500, 3))
    result = chamfer_fscore(points, points, tau=0.01)
    assert result["chamfer"] == 0 and result["fscore"] == 1.0


def test_shifted_plane_has_the_shift_as_accuracy_and_completeness():
    rng = np.random.default_rng(1)
    truth = np.column_stack([rng.random((4000, 2)), np.zeros(4000)])
    shifted = truth + np.array([0, 0, 0.05])
    result = chamfer_fscore(shifted, truth, tau=0.1)
    assert result["accuracy"] == pytest.approx(0.05, abs=1e-9)
    assert result["completeness"] == pytest.approx(0.05, abs=1e-9)
    assert result["fscore"] == 1.0
    assert chamfer_fscore(shifted, truth, tau=0.04)["fscore"] == 0.0


def test_missing_half_lowers_completeness_not_accuracy():
    rng = np.random.default_rng(2)
    truth = np.column_stack([rng.random((6000, 2)), np.zeros(6000)])
    half = truth[truth[:, 0] < 0.5]
    result = chamfer_fscore(half, truth, tau=0.02)
    assert result["accuracy"] < 0.01 < result["completeness"]
    assert result["precision"] == 1.0 and result["recall"] == pytest.approx(0.5, abs=0.03)


def test_mesh_metrics_in_micrometres_for_spheres_of_different_radius():
    truth = trimesh.creation.icosphere(subdivisions=4, radius=10_000.0)  # nm
    bigger = trimesh.creation.icosphere(subdivisions=4, radius=10_500.0)
    result = mesh_metrics(bigger, truth, tau_um=1.0, samples=20_000)
    assert result["accuracy_um"] == pytest.approx(0.5, abs=0.02)
    assert result["completeness_um"] == pytest.approx(0.5, abs=0.02)
    assert result["fscore"] == 1.0 and result["tau_um"] == 1.0
    cropped = crop_mesh_to_box(truth, [-1e5, -1e5, 0], [1e5, 1e5, 1e5])
    assert 0.4 < len(cropped.faces) / len(truth.faces) < 0.6


def test_bad_inputs_are_refused():
    with pytest.raises(ShapeError, match=r"\(N, 3\)"):
        chamfer_fscore(np.zeros((0, 3)), np.zeros((3, 3)), tau=1)
    with pytest.raises(ShapeError, match="tau"):
        chamfer_fscore(np.zeros((3, 3)), np.zeros((3, 3)), tau=0)


def test_surface_points_off_a_sphere_by_a_known_radius():
    """Points on a sphere of radius 10.5 µm against a true 10 µm sphere are 0.5 µm off,
    to within the true surface's sampling (half its spacing) and the facets' sag."""
    truth = trimesh.creation.icosphere(subdivisions=5, radius=10_000.0)  # nm
    directions = np.random.default_rng(3).normal(size=(3000, 3))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    for radius_nm, expected_um in ((10_000.0, 0.0), (10_500.0, 0.5), (12_000.0, 2.0)):
        points = radius_nm * directions
        result = surface_point_metrics(points, truth, tau_um=1.0, samples=200_000)
        slack = result["sample_spacing_um"]
        assert result["median_um"] == pytest.approx(expected_um, abs=slack)
        assert result["p90_um"] == pytest.approx(expected_um, abs=slack)
        assert result["within_tau"] == (1.0 if expected_um < 1.0 else 0.0)
        assert result["points"] == 3000


def test_surface_points_refuse_empty_or_misshapen_input():
    truth = trimesh.creation.icosphere(subdivisions=2, radius=1000.0)
    with pytest.raises(ShapeError, match="no finite surface point"):
        surface_point_metrics(np.full((4, 3), np.nan), truth, tau_um=1.0, samples=1000)
    with pytest.raises(ShapeError, match=r"shape \(N, 3\)"):
        surface_point_metrics(np.zeros((4, 2)), truth, tau_um=1.0, samples=1000)
