"""The fast CPU field: a sparse voxel grid with post-activation density and a small view head.

Why this representation (from profiling during development; the end-to-end figures are in
``benchmarks/bench_nerf.py``): the cost of a grid radiance field on a CPU is the trilinear
lookup of every sample and, above all, its backward pass and the optimiser. PyTorch's
``grid_sample`` backward scatters into a dense gradient of the whole grid, and Adam then
touches every voxel; factorised (TensoRF VM) and hash-grid encodings do several times more
gathers per sample. Here the grid values live only on the vertices of occupied cells (the
visual hull, later pruned by the learned density), as rows of two tables; a training step
gathers the rows its samples touch, differentiates only those, and a lazy Adam updates only
them (like DVGO's masked Adam or PyTorch's SparseAdam), so a step costs O(samples), not O(grid).

* Density is **post-activation** (DVGO): the raw value is interpolated trilinearly and then
  passed through softplus, which lets one voxel hold a sharp surface.
* Intensity = sigmoid(f₀ + MLP(f, γ(d))): a view-independent part f₀ plus a small MLP on the
  interpolated features f and the encoded beam direction d — SE contrast depends on the angle
  between the surface and the beam.
* Coarse-to-fine: :meth:`VoxelGridField.regrid` re-samples the field on a finer lattice.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

from semrecon.nerf.encoding import PositionalEncoding
from semrecon.nerf.occupancy import Lattice, OccupancyGrid

__all__ = ["LazyRowAdam", "SphericalHarmonicsHead", "ViewHead", "VoxelGridField", "make_head"]

#: Corner offsets of a cell in C order, and a raw density for "no vertex here".
_CORNERS = torch.tensor([[i, j, k] for i in (0, 1) for j in (0, 1) for k in (0, 1)])
EMPTY_RAW_DENSITY = -30.0


class _TrilinearRows(torch.autograd.Function):
    """Weighted sum of 8 table rows per point; backward scatters into the table.

    ``embedding_bag`` is PyTorch's fast kernel for the forward pass; its own backward sorts
    the indices, so the gradient is accumulated with ``index_add_`` on a channel-major copy,
    which measured several times faster on the CPU. The weights get a gradient only when
    they need one (the sample positions of the anchor refinement).
    """

    @staticmethod
    def forward(ctx, table, rows, weights):
        ctx.save_for_backward(table, rows, weights)
        return F.embedding_bag(rows, table, per_sample_weights=weights, mode="sum")

    @staticmethod
    def backward(ctx, grad_output):
        table, rows, weights = ctx.saved_tensors
        grad_table = grad_weights = None
        if ctx.needs_input_grad[0]:
            channels = grad_output.shape[1]
            grad_table = torch.zeros(channels, table.shape[0], dtype=grad_output.dtype,
                                     device=grad_output.device)
            spread = grad_output.T[:, :, None] * weights[None]  # (C, P, 8)
            grad_table.index_add_(1, rows.reshape(-1), spread.reshape(channels, -1))
            grad_table = grad_table.T
        if ctx.needs_input_grad[2]:
            # d/dw_k of Σ_k w_k table[row_k] · g = table[row_k] · g
            grad_weights = (table[rows] * grad_output[:, None, :]).sum(-1)
        return grad_table, None, grad_weights


class ViewHead(nn.Module):
    """Intensity from grid features and the view direction: sigmoid(f₀ + MLP([f, γ(d)]))."""

    def __init__(self, features: int, *, hidden: int = 64, direction_frequencies: int = 2):
        super().__init__()
        self.encoding = PositionalEncoding(3, direction_frequencies)
        self.net = nn.Sequential(
            nn.Linear(features + self.encoding.output_dims, hidden), nn.ReLU(),
            nn.Linear(hidden, hidden), nn.ReLU(),
            nn.Linear(hidden, 1),
        )

    def forward(self, features: torch.Tensor, directions: torch.Tensor) -> torch.Tensor:
        residual = self.net(torch.cat([features, self.encoding(directions)], dim=-1))
        return torch.sigmoid(features[:, 0] + residual[:, 0])


class SphericalHarmonicsHead(nn.Module):
    """Intensity = sigmoid(Σₖ fₖ Yₖ(d)): 9 features as real spherical-harmonic coefficients
    (degree 2, as Plenoxels) of the intensity logit over the beam direction d.

    No weights of its own: the view dependence lives in the grid, smooth in d by
    construction, and costs one dot product per sample.
    """

    features = 9
    #: Constant term Y₀ (the intensity logit of channel 0 is f₀·Y₀).
    Y0 = 0.28209479177387814

    def forward(self, features: torch.Tensor, directions: torch.Tensor) -> torch.Tensor:
        x, y, z = directions.unbind(-1)
        c1, c2 = 0.4886025119029199, 1.0925484305920792
        basis = torch.stack([
            torch.full_like(x, self.Y0), -c1 * y, c1 * z, -c1 * x,
            c2 * x * y, -c2 * y * z, 0.31539156525252005 * (2 * z * z - x * x - y * y),
            -c2 * x * z, 0.5462742152960396 * (x * x - y * y),
        ], dim=-1)
        return torch.sigmoid((features * basis).sum(-1))


def make_head(kind: str, features: int) -> nn.Module:
    """``"mlp"``: :class:`ViewHead`; ``"sh"``: :class:`SphericalHarmonicsHead` (9 features)."""
    return SphericalHarmonicsHead() if kind == "sh" else ViewHead(features)


def intensity_logit_scale(head: nn.Module) -> float:
    """Factor from channel 0 to the intensity logit (1 for the MLP head, Y₀ for SH)."""
    return SphericalHarmonicsHead.Y0 if isinstance(head, SphericalHarmonicsHead) else 1.0


class LazyRowAdam:
    """Adam on the rows of dense tables that a step actually touched.

    Rows that no sample touched keep their value and moments (lazy Adam, as PyTorch's
    ``SparseAdam``); bias correction uses the global step count.
    """

    def __init__(self, tables: list[torch.Tensor], *, betas=(0.9, 0.99), eps: float = 1e-15):
        self.tables = tables
        self.first = [torch.zeros_like(t) for t in tables]
        self.second = [torch.zeros_like(t) for t in tables]
        self.betas = betas
        self.eps = eps
        self.steps = 0

    def step(self, rows: torch.Tensor, gradients: list[torch.Tensor], learning_rates) -> None:
        """Update ``rows`` (unique indices) of every table with their gradients."""
        self.steps += 1
        beta1, beta2 = self.betas
        correction1 = 1.0 - beta1 ** self.steps
        correction2 = 1.0 - beta2 ** self.steps
        for table, first, second, grad, lr in zip(self.tables, self.first, self.second,
                                                  gradients, learning_rates, strict=True):
            if grad is None:
                continue
            m = first.index_select(0, rows).mul_(beta1).add_(grad, alpha=1.0 - beta1)
            v = second.index_select(0, rows).mul_(beta2).addcmul_(grad, grad, value=1.0 - beta2)
            first.index_copy_(0, rows, m)
            second.index_copy_(0, rows, v)
            update = (m / correction1) / ((v / correction2).sqrt_().add_(self.eps))
            table.index_add_(0, rows, update, alpha=-lr)

    def state_dict(self) -> dict:
        return {"first": self.first, "second": self.second, "steps": self.steps}

    def load_state_dict(self, state: dict) -> None:
        for mine, saved in zip(self.first + self.second, state["first"] + state["second"],
                               strict=True):
            mine.copy_(saved)
        self.steps = int(state["steps"])


class VoxelGridField:
    """Density and features on the vertices of the occupied cells of a lattice.

    Parameters
    ----------
    lattice : Lattice
        The cells (scene units).
    occupancy : OccupancyGrid
        On the same lattice: which cells get vertices.
    features : int
        Feature channels per vertex (channel 0 is the view-independent intensity logit).
    density_scale : float
        σ = softplus(raw) · density_scale (1 / scene unit); fixed across re-gridding so the
        field stays continuous (the inverse of the finest voxel edge is a good choice).
    init_alpha : float
        Opacity of one voxel (at ``density_scale``) that the occupied region starts with.
    """

    def __init__(self, lattice: Lattice, occupancy: OccupancyGrid, *, features: int = 12,
                 density_scale: float, init_alpha: float = 0.05,
                 device: torch.device | str = "cpu"):
        self.lattice = lattice
        self.device = torch.device(device)
        self.density_scale = float(density_scale)
        self.feature_count = features
        self._set_lattice(lattice)
        self.row_of_vertex = self._vertex_rows(occupancy.occupied.to(self.device))
        rows = int(self.row_of_vertex.max().item()) + 1
        # Row 0 is the shared empty vertex: no density, no features, never updated.
        raw = math.log(math.expm1(-math.log1p(-init_alpha) / (density_scale * lattice.voxel)))
        self.density = torch.full((rows, 1), raw, device=self.device)
        self.density[0] = EMPTY_RAW_DENSITY
        self.features = torch.zeros((rows, features), device=self.device)

    # ------------------------------------------------------------------ construction

    def _set_lattice(self, lattice: Lattice) -> None:
        self.lattice = lattice
        self.vertex_shape = tuple(n + 1 for n in lattice.resolution)
        strides = torch.tensor([self.vertex_shape[1] * self.vertex_shape[2],
                                self.vertex_shape[2], 1], device=self.device)
        self._vertex_strides = strides
        self._corner_offsets = (_CORNERS.to(self.device) * strides).sum(-1)

    def _vertex_rows(self, occupied: torch.Tensor) -> torch.Tensor:
        """Row index of every vertex that is a corner of an occupied cell (0 elsewhere)."""
        corner = F.max_pool3d(F.pad(occupied[None, None].float(), (1, 1, 1, 1, 1, 1)),
                              kernel_size=2, stride=1)[0, 0] > 0
        rows = torch.zeros(self.vertex_shape, dtype=torch.long, device=self.device)
        rows[corner] = torch.arange(1, int(corner.sum()) + 1, device=self.device)
        return rows.reshape(-1)

    @property
    def rows(self) -> int:
        """Stored vertices (plus the empty row)."""
        return int(self.density.shape[0])

    # ---------------------------------------------------------------------- lookups

    def corners(self, points: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Table rows (P, 8) and trilinear weights (P, 8) of points (P, 3) in scene units.

        The weights are differentiable with respect to ``points`` (the rows are not).
        """
        cells = self.lattice.cell_coordinates(points)
        resolution = torch.tensor(self.lattice.resolution, device=points.device)
        base = torch.minimum(cells.detach().floor().clamp_min(0.0),
                             (resolution - 1).to(cells.dtype))
        fraction = (cells - base).clamp(0.0, 1.0)
        vertex = (base.long() * self._vertex_strides).sum(-1)[:, None] + self._corner_offsets
        fx, fy, fz = fraction.unbind(-1)
        wx = torch.stack([1.0 - fx, fx], -1)
        wy = torch.stack([1.0 - fy, fy], -1)
        wz = torch.stack([1.0 - fz, fz], -1)
        weights = (wx[:, :, None, None] * wy[:, None, :, None] * wz[:, None, None, :])
        rows = self.row_of_vertex.index_select(0, vertex.reshape(-1)).reshape(vertex.shape)
        return rows, weights.reshape(-1, 8)

    @staticmethod
    def interpolate(table: torch.Tensor, rows: torch.Tensor, weights: torch.Tensor
                    ) -> torch.Tensor:
        """Σ_corners weight · table[row] for a (N, C) table: shape (P, C)."""
        return _TrilinearRows.apply(table, rows, weights)

    def unique_rows(self, rows: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Sorted unique rows and each entry's position among them (like ``torch.unique``).

        Marks a flag per table row instead of sorting: O(rows + entries).
        """
        flags = torch.zeros(self.rows, dtype=torch.bool, device=rows.device)
        flags[rows.reshape(-1)] = True
        unique = flags.nonzero().squeeze(1)
        position = torch.zeros(self.rows, dtype=torch.long, device=rows.device)
        position[unique] = torch.arange(len(unique), device=rows.device)
        return unique, position.index_select(0, rows.reshape(-1)).reshape(rows.shape)

    def sigma_from_raw(self, raw: torch.Tensor) -> torch.Tensor:
        """Post-activation density σ (1 / scene unit)."""
        return F.softplus(raw) * self.density_scale

    @torch.no_grad()
    def query_density(self, points: torch.Tensor) -> torch.Tensor:
        """σ at points (P, 3), without gradients."""
        rows, weights = self.corners(points)
        return self.sigma_from_raw(self.interpolate(self.density, rows, weights)[:, 0])

    # ------------------------------------------------------------------ re-gridding

    @torch.no_grad()
    def cell_max_alpha(self, step: float) -> torch.Tensor:
        """Per cell, an upper bound of the opacity one ``step`` can have inside it.

        Trilinear interpolation never exceeds its corners, and softplus is monotonic, so
        the largest corner value bounds the post-activation density in the cell.
        """
        raw = self.density[self.row_of_vertex, 0].reshape(self.vertex_shape)
        corner_max = F.max_pool3d(raw[None, None], kernel_size=2, stride=1)[0, 0]
        return -torch.expm1(-self.sigma_from_raw(corner_max) * step)

    @torch.no_grad()
    def hidden_cells(self, termination: float, max_depth_cells: int) -> torch.Tensor:
        """Per cell, whether no ray from outside can reach it with transmittance above
        ``termination``: it lies deep enough in dense material.

        A ray from outside the (2k + 1)³ cells round a cell to the cell itself runs at least
        k voxels through them; sampled at half-voxel steps it has at least 2k − 1 samples
        there, each of density at least the neighbourhood's smallest σ (trilinear
        interpolation never falls below its corners; softplus is monotonic), so its
        transmittance is below exp(−(k − ½) σ_min voxel). A cell is hidden if that bound is
        below ``termination`` for some k ≤ ``max_depth_cells``. Such cells only ever hold
        samples that early termination drops: pruning them changes no rendering, but rays
        no longer march through a thick specimen's body. Cells outside the lattice count as
        empty.
        """
        raw = self.density[self.row_of_vertex, 0].reshape(self.vertex_shape)
        corner_min = -F.max_pool3d(-raw[None, None], kernel_size=2, stride=1)
        neighbourhood = self.sigma_from_raw(corner_min)
        needed = -math.log(termination) / self.lattice.voxel
        hidden = torch.zeros(neighbourhood.shape[2:], dtype=torch.bool, device=raw.device)
        for depth in range(1, int(max_depth_cells) + 1):
            # Grow the neighbourhood by one cell: a separable minimum over 3 cells per axis.
            for axis in range(3):
                size = [1, 1, 1]
                size[axis] = 3
                padding = [0, 0, 0, 0, 0, 0]
                padding[4 - 2 * axis:6 - 2 * axis] = [1, 1]
                neighbourhood = -F.max_pool3d(-F.pad(neighbourhood, padding, value=0.0),
                                              kernel_size=size, stride=1)
            hidden |= neighbourhood[0, 0] * (depth - 0.5) >= needed
        return hidden

    @torch.no_grad()
    def regrid(self, lattice: Lattice, occupancy: OccupancyGrid, *,
               chunk: int = 1 << 18) -> VoxelGridField:
        """This field re-sampled (trilinearly) on the occupied vertices of another lattice."""
        new = VoxelGridField.__new__(VoxelGridField)
        new.lattice = lattice
        new.device = self.device
        new.density_scale = self.density_scale
        new.feature_count = self.feature_count
        new._set_lattice(lattice)
        new.row_of_vertex = new._vertex_rows(occupancy.occupied.to(self.device))
        vertices = (new.row_of_vertex > 0).nonzero().squeeze(1)
        rows = int(new.row_of_vertex.max().item()) + 1
        new.density = torch.full((rows, 1), EMPTY_RAW_DENSITY, device=self.device)
        new.features = torch.zeros((rows, self.feature_count), device=self.device)
        shape = torch.tensor(new.vertex_shape, device=self.device)
        lower = torch.tensor(lattice.lower, device=self.device)
        for start in range(0, len(vertices), chunk):
            flat = vertices[start:start + chunk]
            index = torch.stack([flat // (shape[1] * shape[2]), (flat // shape[2]) % shape[1],
                                 flat % shape[2]], dim=-1)
            points = lower + index.float() * lattice.voxel
            old_rows, weights = self.corners(points)
            target = new.row_of_vertex[flat]
            new.density[target] = self.interpolate(self.density, old_rows, weights)
            new.features[target] = self.interpolate(self.features, old_rows, weights)
        return new

    # ----------------------------------------------------------------- persistence

    def state_dict(self) -> dict:
        return {"lattice": self.lattice.to_dict(), "density_scale": self.density_scale,
                "row_of_vertex": self.row_of_vertex.cpu(), "density": self.density.cpu(),
                "features": self.features.cpu()}

    @classmethod
    def from_state_dict(cls, state: dict, device="cpu") -> VoxelGridField:
        field = cls.__new__(cls)
        field.lattice = Lattice.from_dict(state["lattice"])
        field.device = torch.device(device)
        field.density_scale = float(state["density_scale"])
        field._set_lattice(field.lattice)
        field.row_of_vertex = state["row_of_vertex"].to(field.device)
        field.density = state["density"].to(field.device).clone()
        field.features = state["features"].to(field.device).clone()
        field.feature_count = int(field.features.shape[1])
        return field
