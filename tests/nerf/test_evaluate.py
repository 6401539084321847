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


def test_the_mesh_level_follows_a_grid_coarser_than_the_pixels():
    # σ = ln 2 per pixel of path for NanoNeRF and pixel-sized voxels; per voxel edge for a
    # coarser grid, whose trilinear surfaces spread over a voxel.
    from types import SimpleNamespace

    from semrecon.nerf.config import TrainConfig
    from semrecon.nerf.run import LoadedRun

    def length(**config):
        run = SimpleNamespace(config=TrainConfig(**config), pixel_scene=0.01)
        return LoadedRun.surface_length_scene.fget(run)

    assert np.isclose(length(model="grid", voxel_px=4.0), 0.04)
    assert np.isclose(length(model="grid", voxel_px=1.0), 0.01)
    assert np.isclose(length(model="grid", voxel_px=0.5), 0.01)
    assert np.isclose(length(model="nanonerf", voxel_px=4.0), 0.01)
