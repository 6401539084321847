"""Evaluation helpers: the sub-pixel shift behind the anchor re-tracking of held-out views."""

import numpy as np
import scipy.ndimage as ndi

from semrecon.nerf.evaluate import fill_enclosed_voids
from semrecon.nerf.retrack import image_shift_px


def test_lucas_kanade_steps_recover_a_sub_pixel_shift():
    rng = np.random.default_rng(0)
    image = ndi.gaussian_filter(rng.random((64, 64)), 2.0)
    true = np.array([0.6, -0.3])  # (du, dv): fixed(u, v) = image(u - du, v - dv)
    fixed = ndi.shift(image, (true[1], true[0]), order=3, mode="nearest")
    found = np.zeros(2)
    for _ in range(3):
        moving = ndi.shift(image, (found[1], found[0]), order=3, mode="nearest")
        found = found + image_shift_px(moving, fixed)
    assert np.allclose(found, true, atol=0.02)
    assert np.allclose(image_shift_px(image, image), 0.0, atol=1e-9)


def test_enclosed_voids_are_filled_and_open_ones_kept():
    """A shell round a cavity (no ray reaches it): the cavity is filled; a cup whose hollow
    reaches the border keeps it."""
    z, y, x = np.mgrid[:21, :21, :21] - 10.0
    radius = np.sqrt(x * x + y * y + z * z)
    shell = np.where((radius <= 8) & (radius >= 4), 3.0, 0.0).astype(np.float32)
    filled = fill_enclosed_voids(shell, 1.0)
    assert np.all(filled[radius < 4] == 2.0) and np.array_equal(filled[radius >= 4],
                                                                 shell[radius >= 4])
    cup = shell.copy()
    cup[:, 8:13, 8:13][z[:, 8:13, 8:13] >= -2] = 0.0
    assert np.array_equal(fill_enclosed_voids(cup, 1.0), cup)
