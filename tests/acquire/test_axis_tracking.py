"""A body turning about its own axis: the anchor's row from the silhouette's midline."""

from __future__ import annotations

import numpy as np
import pytest

from semrecon.acquire import AcquireConfig, ImageAnchorSensor, make_bench
from semrecon.core.errors import ConfigError
from semrecon.tracking import TrackingError
from semrecon.tracking.silhouette_axis import EndOrbit, body_side, outline_end, silhouette_midline


def band_image(centre_v: float, half_width: float, end_u: float, *, slope: float = 0.0,
               size=(480, 640), side: int = 1, seed: int = 0) -> np.ndarray:
    """A bright band (a tube seen from the side) with exact sub-pixel edges and noise.

    Each pixel's grey level is the band's area fraction in it (box-filtered coverage, also
    across the end), so the half-way crossings of the edges lie exactly at the edges.
    """
    height, width = size
    rows = np.arange(height)[:, None].astype(float)
    cols = np.arange(width)[None, :].astype(float)
    centre = centre_v + slope * (cols - end_u)
    top, bottom = centre - half_width, centre + half_width
    coverage = np.clip(rows + 0.5 - top, 0, 1) - np.clip(rows + 0.5 - bottom, 0, 1)
    # the broken end: a rough edge at end_u (its roughness must not bias the midline)
    rough = end_u + 12.0 * np.sin(rows / 9.0)
    body = np.clip(cols + 0.5 - rough, 0, 1) if side > 0 else np.clip(rough + 0.5 - cols, 0, 1)
    image = 0.05 + 0.6 * coverage * body
    return (image + np.random.default_rng(seed).normal(0, 0.02, size)).astype(np.float32)


@pytest.mark.parametrize("slope", [0.0, 0.02])
def test_the_midline_of_a_band_lies_halfway_between_its_exact_edges(slope):
    image = band_image(241.3, 150.4, 300.0, slope=slope)
    midline = silhouette_midline(image, 300.0, side=1)
    assert midline.v_mid_px == pytest.approx(241.3, abs=0.05)
    assert midline.v_bottom_px - midline.v_top_px == pytest.approx(300.8, abs=0.1)
    assert midline.columns > 150


def test_the_body_side_is_where_the_band_continues():
    assert body_side(band_image(240, 150, 300, side=1), (300, 240)) == 1
    assert body_side(band_image(240, 150, 300, side=-1), (300, 240)) == -1
    mirrored = band_image(240.7, 150, 340, side=-1)
    assert silhouette_midline(mirrored, 340, side=-1).v_mid_px == pytest.approx(240.7, abs=0.05)


def test_a_body_that_left_the_window_is_refused():
    image = band_image(240, 150, 600.0)  # only 40 columns of body beside the anchor
    with pytest.raises(TrackingError, match="has left the scanned window"):
        silhouette_midline(image, 600.0, side=1)
    with pytest.raises(TrackingError, match="no contrast"):
        silhouette_midline(np.full((100, 300), 0.3, np.float32), 50.0, side=1)


def test_the_sensor_takes_the_row_from_the_midline_and_scans_full_height():
    """On the virtual nanotube (paper's J, tube along u): a move across the axis is seen."""
    bench = make_bench(AcquireConfig(specimen="nanotube", size=(600, 400), frames=4))
    first = bench.microscope.scan(frames=4)
    anchor = bench.true_anchor_px()
    sensor = ImageAnchorSensor.from_scan(bench.microscope, first.image, anchor,
                                         half_size_px=40, on_axis=True, refine="translation",
                                         search_radius_px=8.0)
    assert sensor.axis is not None and sensor.axis[0] == 1
    bench.robot.move_linear([600.0, 0.0, 0.0])  # ≈ 3 px across the axis (v ≈ x)
    observation = sensor.observe(anchor)
    assert sensor.last_scan.roi[3] == 400  # full height: both edges in view
    assert np.linalg.norm(observation.uv - bench.true_anchor_px()) < 0.5
    state = sensor.state_dict()
    assert state["axis"] == list(sensor.axis)


def test_the_outline_end_is_the_band_ends_furthest_point():
    image = band_image(240.0, 150.0, 300.0)  # end at u = 300 + 12 sin(v / 9): furthest 288
    end = outline_end(image, side=1)
    rows = np.arange(480)
    inside = np.abs(rows - 240.0) < 149
    furthest = np.min(300.0 + 12.0 * np.sin(rows[inside] / 9.0))
    assert end.u_px == pytest.approx(furthest, abs=0.1)
    assert 12.0 * np.sin(end.v_px / 9.0) == pytest.approx(-12.0, abs=0.2)
    mirrored = outline_end(band_image(240.0, 150.0, 300.0, side=-1), side=-1)
    assert mirrored.u_px == pytest.approx(312.0, abs=0.1)


def test_the_end_orbit_predicts_a_turning_points_column_from_its_rows():
    """Δ(θ) = J₂ R(f, θ − θ₀) q exactly: q from the rows and the first column alone."""
    from semrecon.geometry import PAPER_ROTATION_AXIS, rotation_about_axis

    jacobian = np.array([[0.0, 5e-3, 0.0], [5e-3, 0.0, 1e-4]])  # u ≈ y, v ≈ x (px/nm)
    axis = np.array(PAPER_ROTATION_AXIS)
    q = np.array([-5800.0, -8300.0, -28300.0])  # the nanotube's end from its anchor (nm)

    def offset(angle):
        return jacobian @ rotation_about_axis(axis, np.deg2rad(angle - 10.0)) @ q

    orbit = EndOrbit(jacobian, axis, (10.0, *offset(10.0)))
    for angle in np.arange(11.0, 70.0, 1.5):
        orbit.add(angle, offset(angle)[1] + (25.0 if angle == 40.0 else 0.0))  # one outlier
    for angle in (30.0, 120.0, 250.0):
        assert orbit.du_px(angle) == pytest.approx(offset(angle)[0], abs=0.02)
    # the column itself varies by several pixels: a constant offset would be wrong
    assert abs(offset(120.0)[0] - offset(10.0)[0]) > 2.0


def test_the_sensor_keeps_the_ends_record_and_refuses_an_orbit_without_it():
    bench = make_bench(AcquireConfig(specimen="nanotube", size=(600, 400), frames=4))
    first = bench.microscope.scan(frames=4)
    anchor = bench.true_anchor_px()
    angle = [0.0]
    sensor = ImageAnchorSensor.from_scan(bench.microscope, first.image, anchor,
                                         half_size_px=40, on_axis=True, refine="translation",
                                         angle_source=lambda: angle[0])
    reference = sensor.end_reference
    assert reference is not None and reference[0] == 0.0
    assert reference[1] < -10  # the free end lies beyond the anchor, towards −u
    angle[0] = 2.0
    sensor.observe(anchor)
    assert set(sensor.end_observations) == {2.0}
    restored = ImageAnchorSensor(bench.microscope, sensor.template, angle_source=lambda: 2.0)
    restored.load_state_dict(sensor.state_dict())
    assert restored.end_reference == reference
    assert restored.end_observations == sensor.end_observations
    with pytest.raises(ConfigError, match="attach_orbit needs"):
        ImageAnchorSensor.from_scan(bench.microscope, first.image, anchor, half_size_px=40,
                                    on_axis=True).attach_orbit(np.eye(3), (0, 1, 0))
