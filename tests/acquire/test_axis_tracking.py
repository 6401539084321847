"""A body turning about its own axis: the anchor's row from the silhouette's midline."""

from __future__ import annotations

import numpy as np
import pytest

from semrecon.acquire import AcquireConfig, ImageAnchorSensor, make_bench
from semrecon.tracking import TrackingError
from semrecon.tracking.silhouette_axis import body_side, silhouette_midline


def band_image(centre_v: float, half_width: float, end_u: float, *, slope: float = 0.0,
               size=(480, 640), side: int = 1, seed: int = 0) -> np.ndarray:
    """A bright band (a tube seen from the side) with exact sub-pixel edges and noise.

    Each pixel's grey level is the band's area fraction in it (box-filtered coverage),
    so the half-way crossings of the edges lie exactly at the edges.
    """
    height, width = size
    rows = np.arange(height)[:, None].astype(float)
    cols = np.arange(width)[None, :].astype(float)
    centre = centre_v + slope * (cols - end_u)
    top, bottom = centre - half_width, centre + half_width
    coverage = np.clip(rows + 0.5 - top, 0, 1) - np.clip(rows + 0.5 - bottom, 0, 1)
    # the broken end: a rough edge at end_u (its roughness must not bias the midline)
    rough = end_u + 12.0 * np.sin(rows / 9.0)
    body = (cols >= rough) if side > 0 else (cols <= rough)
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
