"""The sparse voxel grid: exact trilinear lookups, their gradient, lazy Adam, re-gridding."""

import math

import torch

from semrecon.nerf.fields.grid import LazyRowAdam, VoxelGridField
from semrecon.nerf.occupancy import Lattice, OccupancyGrid


def _field(resolution=(6, 5, 4), voxel=0.25, occupied=None):
    lattice = Lattice((-0.75, -0.6, -0.5), voxel, resolution)
    mask = torch.ones(resolution, dtype=torch.bool) if occupied is None else occupied
    return VoxelGridField(lattice, OccupancyGrid(lattice, mask), features=3,
                          density_scale=4.0)


def _vertex_positions(field):
    shape = torch.tensor(field.vertex_shape)
    flat = (field.row_of_vertex > 0).nonzero().squeeze(1)
    index = torch.stack([flat // (shape[1] * shape[2]), (flat // shape[2]) % shape[1],
                         flat % shape[2]], -1)
    return flat, torch.tensor(field.lattice.lower) + index.float() * field.lattice.voxel


def test_trilinear_lookup_reproduces_a_linear_field_exactly():
    field = _field()
    flat, positions = _vertex_positions(field)
    linear = positions @ torch.tensor([1.5, -2.0, 0.5]) + 0.25
    field.density[field.row_of_vertex[flat], 0] = linear
    lower = torch.tensor(field.lattice.lower, dtype=torch.float32)
    upper = torch.tensor(field.lattice.upper, dtype=torch.float32)
    points = torch.rand(200, 3) * (upper - lower - 0.01) + lower
    rows, weights = field.corners(points)
    assert torch.allclose(weights.sum(-1), torch.ones(200))
    values = VoxelGridField.interpolate(field.density, rows, weights)[:, 0]
    assert torch.allclose(values, points @ torch.tensor([1.5, -2.0, 0.5]) + 0.25, atol=1e-5)


def test_lookup_gradient_matches_autograd_of_the_plain_formula():
    field = _field()
    table = torch.randn(field.rows, 3, dtype=torch.float64, requires_grad=True)
    points = torch.rand(50, 3) * 0.5 - 0.25
    rows, weights = field.corners(points)
    weights = weights.double()
    upstream = torch.randn(50, 3, dtype=torch.float64)
    (VoxelGridField.interpolate(table, rows, weights) * upstream).sum().backward()
    reference = table.detach().clone().requires_grad_()
    ((reference[rows] * weights[..., None]).sum(1) * upstream).sum().backward()
    assert torch.allclose(table.grad, reference.grad)


def test_lazy_adam_equals_adam_on_the_rows_it_touches_and_leaves_the_rest():
    torch.manual_seed(0)
    table = torch.randn(10, 2)
    reference = table[:4].clone().requires_grad_()
    adam = torch.optim.Adam([reference], lr=0.1, betas=(0.9, 0.99), eps=1e-15)
    lazy = LazyRowAdam([table])
    rows = torch.arange(4)
    untouched = table[4:].clone()
    for _ in range(5):
        grad = torch.randn(4, 2)
        reference.grad = grad.clone()
        adam.step()
        lazy.step(rows, [grad], [0.1])
    assert torch.allclose(table[:4], reference.detach(), atol=1e-6)
    assert torch.equal(table[4:], untouched)


def test_only_corners_of_occupied_cells_are_stored_and_regrid_keeps_a_linear_field():
    occupied = torch.zeros(6, 5, 4, dtype=torch.bool)
    occupied[2:4, 1:3, 1:3] = True
    field = _field(occupied=occupied)
    assert field.rows - 1 == 3 * 3 * 3  # the 2×2×2 cells have 3×3×3 vertices
    flat, positions = _vertex_positions(field)
    field.density[field.row_of_vertex[flat], 0] = positions.sum(-1)
    finer = Lattice(field.lattice.lower, field.lattice.voxel / 2, (12, 10, 8))
    fine_occupied = occupied.repeat_interleave(2, 0).repeat_interleave(2, 1).repeat_interleave(
        2, 2)
    new = field.regrid(finer, OccupancyGrid(finer, fine_occupied))
    flat, positions = _vertex_positions(new)
    assert torch.allclose(new.density[new.row_of_vertex[flat], 0], positions.sum(-1), atol=1e-5)
    assert float(new.cell_max_alpha(0.1).max()) > 0


def test_lookup_gradient_in_the_sample_positions_matches_the_plain_formula():
    """The anchor refinement differentiates the lookups in the points: d/dp of the trilinear
    interpolant, through the weights, as autograd gives it for the plain formula."""
    field = _field()
    table = torch.randn(field.rows, 3, dtype=torch.float64)
    points = (torch.rand(50, 3, dtype=torch.float64) * 0.5 - 0.25).requires_grad_()
    upstream = torch.randn(50, 3, dtype=torch.float64)
    rows, weights = field.corners(points)
    (VoxelGridField.interpolate(table, rows, weights) * upstream).sum().backward()
    reference = points.detach().clone().requires_grad_()
    rows_ref, weights_ref = field.corners(reference)
    ((table[rows_ref] * weights_ref[..., None]).sum(1) * upstream).sum().backward()
    assert torch.allclose(points.grad, reference.grad)
    assert points.grad.abs().sum() > 0


def test_hidden_cells_are_those_no_ray_reaches_above_the_termination():
    """Uniform σ with σ·voxel = 1 on a 20³ lattice (outside it: empty): a cell is hidden
    once a neighbourhood of k cells, with (k − ½)·σ·voxel ≥ −ln(10⁻³) (k = 8), fits inside
    the lattice round it — the 4³ cells 8…11 on every axis, and no other."""
    field = _field(resolution=(20, 20, 20), voxel=0.25)
    wanted = 1.0 / (field.lattice.voxel * field.density_scale)  # softplus(raw) for σ·voxel = 1
    field.density[1:, 0] = math.log(math.expm1(wanted))
    hidden = field.hidden_cells(1e-3, max_depth_cells=16)
    expected = torch.zeros(20, 20, 20, dtype=torch.bool)
    expected[8:12, 8:12, 8:12] = True
    assert torch.equal(hidden, expected)
    assert not field.hidden_cells(1e-3, max_depth_cells=7).any()  # k = 8 is needed


def test_cell_total_variation_is_the_mean_squared_difference_over_the_twelve_edges():
    from semrecon.nerf.grid_model import _cell_total_variation

    generator = torch.Generator().manual_seed(3)
    table = torch.randn(50, 4, generator=generator, dtype=torch.float64, requires_grad=True)
    cells = torch.randint(50, (7, 8), generator=generator)
    # The plain definition: corners a < b (C order of the (x, y, z) bits) one bit apart.
    edges = [(a, b) for a in range(8) for b in range(8)
             if a < b and bin(a ^ b).count("1") == 1]
    assert len(edges) == 12
    plain = torch.stack([(table[cells[:, a]] - table[cells[:, b]]).square()
                         for a, b in edges]).mean()
    fast = _cell_total_variation(table, cells)
    assert torch.allclose(fast, plain, rtol=1e-12)
    (grad_plain,) = torch.autograd.grad(plain, table)
    (grad_fast,) = torch.autograd.grad(fast, table)
    assert torch.allclose(grad_fast, grad_plain, rtol=1e-10, atol=1e-14)
