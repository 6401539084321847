"""Occupancy grids and the visual hull carved from silhouettes."""

import numpy as np
import torch

from semrecon.nerf.occupancy import Lattice, OccupancyGrid, carve_visual_hull
from semrecon.nerf.sampling import march_occupied, march_until_opaque
from semrecon.nerf.scene import load_silhouette, scene_box_for

from .synthetic import Sphere, make_rotation_dataset


def test_query_marks_points_in_occupied_cells_only():
    lattice = Lattice((0.0, 0.0, 0.0), 0.5, (2, 2, 2))
    occupied = torch.zeros(2, 2, 2, dtype=torch.bool)
    occupied[1, 0, 1] = True
    grid = OccupancyGrid(lattice, occupied)
    points = torch.tensor([[0.75, 0.25, 0.75], [0.25, 0.25, 0.25], [1.5, 0.2, 0.7]])
    assert grid.query(points).tolist() == [True, False, False]
    assert grid.dilated(1).fraction == 1.0
    lower, upper = grid.bounds()
    assert np.allclose(lower, [0.5, 0.0, 0.5]) and np.allclose(upper, [1.0, 0.5, 1.0])


def test_visual_hull_of_a_sphere_contains_it_and_is_close_to_it(tmp_path):
    radius = 3000.0
    dataset = make_rotation_dataset(tmp_path / "ds", size=32, views=12, pixel_nm=400.0,
                                    shapes=(Sphere((0.0, 0.0, 0.0), radius),))
    box = scene_box_for(dataset)
    frames = list(range(12))
    silhouettes = [load_silhouette(dataset, i) for i in frames]
    hull = carve_visual_hull(dataset, frames, silhouettes, box, voxel_nm=400.0,
                             margin_px=1.0)
    centres = torch.from_numpy(box.to_nm(hull.lattice.centres().numpy()))
    distance = centres.norm(dim=-1)
    inside = hull.occupied.reshape(-1)
    # Every cell centre well inside the sphere survives; none far outside does.
    assert bool(inside[distance < radius - 400].all())
    assert not bool(inside[distance > radius + 3 * 400].any())
    # Twelve views leave a little more than the sphere itself.
    sphere = 4 / 3 * np.pi * radius ** 3 / np.prod(box.upper_nm - box.lower_nm)
    assert sphere < hull.fraction < 2 * sphere


def test_two_votes_keep_what_one_bad_silhouette_misses(tmp_path):
    radius = 3000.0
    dataset = make_rotation_dataset(tmp_path / "ds", size=32, views=12, pixel_nm=400.0,
                                    shapes=(Sphere((0.0, 0.0, 0.0), radius),))
    box = scene_box_for(dataset)
    frames = list(range(12))
    silhouettes = [load_silhouette(dataset, i) for i in frames]
    silhouettes[3] = silhouettes[3].copy()
    silhouettes[3][:, :16] = False  # one mask loses the left half of the sphere
    carve = dict(voxel_nm=400.0, margin_px=1.0)
    strict = carve_visual_hull(dataset, frames, silhouettes, box, **carve)
    robust = carve_visual_hull(dataset, frames, silhouettes, box, votes=2, **carve)
    centres = torch.from_numpy(box.to_nm(strict.lattice.centres().numpy()))
    core = centres.norm(dim=-1) < radius - 400
    assert not bool(strict.occupied.reshape(-1)[core].all())  # the classic hull lost a part
    assert bool(robust.occupied.reshape(-1)[core].all())


def test_march_keeps_samples_in_occupied_cells_only():
    lattice = Lattice((-1.0, -1.0, -1.0), 0.25, (8, 8, 8))
    occupied = torch.zeros(8, 8, 8, dtype=torch.bool)
    occupied[3:5, 3:5, 3:5] = True  # the cube [−0.25, 0.25]³
    grid = OccupancyGrid(lattice, occupied)
    origins = torch.tensor([[0.0, 0.0, -1.0], [0.9, 0.9, -1.0]])
    directions = torch.tensor([[0.0, 0.0, 1.0], [0.0, 0.0, 1.0]])
    samples = march_occupied(origins, directions, torch.tensor([2.0, 2.0]), grid, 0.05,
                             jitter=False)
    assert samples.rays == 2 and torch.all(samples.ray == 0)  # the second ray misses
    assert torch.all((samples.t > 0.75) & (samples.t < 1.25)) and samples.count == 10
    assert torch.all(samples.t[1:] > samples.t[:-1])
    assert torch.allclose(samples.points[:, :2], torch.zeros(10, 2))


def test_march_until_opaque_keeps_exactly_the_samples_in_front_of_termination():
    # A random occupancy and a random density; every ray's samples from march_occupied,
    # cut where the transmittance falls to the threshold, are what the windowed march
    # keeps, with the same transmittance — though it lays fewer samples.
    generator = torch.Generator().manual_seed(3)
    lattice = Lattice((-1.0, -1.0, -1.0), 0.125, (16, 16, 16))
    occupied = torch.rand(16, 16, 16, generator=generator) < 0.6
    grid = OccupancyGrid(lattice, occupied)
    origins = torch.rand(300, 3, generator=generator) * 2 - 1
    origins[:, 2] = -1.0
    directions = torch.nn.functional.normalize(
        torch.rand(300, 3, generator=generator) - torch.tensor([0.5, 0.5, -1.0]), dim=-1)
    lengths = torch.full((300,), 2.0)

    def sigma(points):
        return 5.0 + 1.5 * torch.sin(7 * points).sum(-1)  # positive

    laid = []

    def density(points):
        laid.append(len(points))
        return sigma(points), (points * 2,)

    step, termination = 0.03, 1e-2
    full = march_occupied(origins, directions, lengths, grid, step, jitter=False)
    optical = sigma(full.points) * step
    before = torch.zeros_like(optical)
    for ray in range(300):
        mine = full.ray == ray
        before[mine] = torch.cumsum(optical[mine], 0) - optical[mine]
    expected = torch.exp(-before) > termination
    samples, values, (payload,), transmittance = march_until_opaque(
        origins, directions, lengths, grid, step, density, termination, jitter=False,
        window_steps=5)
    assert torch.equal(samples.ray, full.ray[expected])
    assert torch.allclose(samples.t, full.t[expected], atol=1e-6)
    assert torch.allclose(samples.points, full.points[expected], atol=1e-6)
    assert torch.allclose(payload, 2 * samples.points)
    assert torch.allclose(values, sigma(samples.points))
    assert torch.allclose(transmittance, torch.exp(-before[expected]), rtol=1e-4)
    assert int(expected.sum()) < full.count and sum(laid) < full.count
