"""The fast CPU model: sparse voxel grid + occupancy-grid ray marching + TV on sampled cells.

One training step (``GridModel.train_step``):

1. march the batch's rays at half-voxel steps, keeping samples in occupied cells only (the
   occupancy starts as the visual hull), with a cheap gradient-free density look that
   carries every sample's transmittance along the ray and stops the ray where it drops
   below ``termination`` (early ray termination,
   :func:`~semrecon.nerf.sampling.march_until_opaque`: a window of steps at a time, so the
   samples behind that point are never laid);
2. the surviving samples gather the grid rows they touch, the field and the view head give
   σ and c, eq. 6–7's quadrature renders the rays, and the loss (L1 or MSE) plus total
   variation over the edges of the sampled cells is differentiated with respect to those
   rows only;
3. a lazy Adam updates those rows; the view head has its own Adam.

With ``anchor_lr`` > 0 the training views' anchors (u₀, v₀) are learnt too: each view's rays
move by J's image axes times a per-view shift (px), and the loss's gradient reaches the
shift through the sample positions (the trilinear weights are differentiable in them) —
pose refinement in the manner of BARF (Lin et al. 2021), here only the two parameters the
affine camera's tracker measures (eq. 9's principal point). The part of the shifts that a
translation of the whole scene would explain is removed, so the recorded anchors keep fixing
the frame.

Coarse to fine: the voxels halve at the fractions ``growth_at`` of training; each time the
field is re-sampled and the occupancy grid is pruned where the learned density is empty.
"""

from __future__ import annotations

import math
from dataclasses import replace

import torch

from semrecon.nerf.config import TrainConfig
from semrecon.nerf.fields.grid import (
    LazyRowAdam,
    VoxelGridField,
    intensity_logit_scale,
    make_head,
)
from semrecon.nerf.model import RayBatch, photometric_loss
from semrecon.nerf.occupancy import Lattice, OccupancyGrid, occupancy_at_scale
from semrecon.nerf.render import (
    packed_composite,
    packed_distortion_loss,
    packed_render_weights,
)
from semrecon.nerf.sampling import march_until_opaque

__all__ = ["GridModel"]

#: How many sampled cells a step regularises with total variation.
TV_CELLS = 8192
#: How deep (cells) :meth:`~semrecon.nerf.fields.grid.VoxelGridField.hidden_cells` looks
#: for cells that no ray reaches, pruned at each growth.
HIDDEN_DEPTH_CELLS = 16


class GridModel:
    """Sparse voxel radiance field trained coarse to fine (see the module notes).

    Parameters
    ----------
    config : TrainConfig
    hull : OccupancyGrid
        The visual hull (or a full grid) on the lattice of the *second-finest* stage, cropped
        to its occupied bounds (scene units).
    pixel_scene : float
        One pixel's edge in scene units (the voxels are multiples of it).
    generator : torch.Generator
        Source of the sample jitter and the TV cell choice (its state is checkpointed by
        the trainer).
    """

    name = "grid"

    def __init__(self, config: TrainConfig, hull: OccupancyGrid, pixel_scene: float,
                 generator: torch.Generator, device: torch.device, *,
                 intensity_init: float = 0.5, anchor_axes: torch.Tensor | None = None):
        self.config = config
        self.device = device
        self.generator = generator
        self.hull = hull.to(device)
        self.stages = len(config.growth_at) + 1
        self.finest_voxel = config.voxel_px * pixel_scene
        self.pixel_scene = pixel_scene
        # The hull lives one stage above the finest (level +1 relative to it).
        self.hull_level = 1 if self.stages > 1 else 0
        self.stage = 0
        self.occupancy = self._hull_at_stage(0)
        self.field = VoxelGridField(self.occupancy.lattice, self.occupancy,
                                    features=config.feature_channels,
                                    density_scale=1.0 / self.finest_voxel,
                                    init_alpha=config.init_alpha, device=device)
        # Start the emitted intensity at the specimen's mean brightness, so that the first
        # steps need not dim the rays by making them transparent.
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(config.seed)
            self.head = make_head(config.head, config.feature_channels).to(device)
        level = min(max(intensity_init, 0.02), 0.98)
        self.field.features[1:, 0] = math.log(level / (1.0 - level)) / intensity_logit_scale(
            self.head)
        # anchor_axes (views, 2, 3): how a view's ray origins move per pixel of Δu₀ and Δv₀.
        self.anchor_axes = None if anchor_axes is None else anchor_axes.to(device)
        self.anchor_shift = None
        if config.anchor_lr > 0 and anchor_axes is not None:
            self.anchor_shift = torch.zeros((len(anchor_axes), 2), device=device,
                                            requires_grad=True)
        self._make_optimisers()

    # ----------------------------------------------------------------- schedule

    def _levels(self, stage: int) -> int:
        """Voxel scale of ``stage`` relative to the finest, as a power of two."""
        return self.stages - 1 - stage

    def _hull_at_stage(self, stage: int) -> OccupancyGrid:
        return occupancy_at_scale(self.hull, self._levels(stage) - self.hull_level)

    @property
    def step_length(self) -> float:
        """Sample spacing: half the current voxel (scene units)."""
        return 0.5 * self.occupancy.lattice.voxel

    def _make_optimisers(self) -> None:
        self.grid_optimiser = LazyRowAdam([self.field.density, self.field.features])
        parameters = list(self.head.parameters())
        self.head_optimiser = (torch.optim.Adam(parameters, lr=1e-3, betas=(0.9, 0.999))
                               if parameters else None)
        self.anchor_optimiser = (None if self.anchor_shift is None else torch.optim.Adam(
            [self.anchor_shift], lr=self.config.anchor_lr, betas=(0.9, 0.999)))

    def anchor_shifts_px(self) -> torch.Tensor | None:
        """The learnt anchor shifts (views, 2) in pixels, without their gauge part; ``None``
        if not learnt.

        Moving the whole specimen by δ moves every view's image by the same 3-D δ, which
        the anchors' shifts could mimic without changing any loss; that part (the shifts'
        least-squares fit by a translation, :meth:`_translation_images`) is removed, so the
        recorded anchors keep fixing the frame — and the held-out views, which keep their
        recorded anchors, stay in it.
        """
        if self.anchor_shift is None or self.anchor_axes is None:  # axes: training only
            return None
        basis = self._translation_images()  # (views, 2, 3)
        normal = torch.einsum("vij,vik->jk", basis, basis)
        moment = torch.einsum("vij,vi->j", basis, self.anchor_shift)
        translation = torch.linalg.solve(normal, moment)
        return self.anchor_shift - basis @ translation

    def _translation_images(self) -> torch.Tensor:
        """Per view, the anchor shift (px) that mimics a translation of the scene by δ
        (scene units): (views, 2, 3), the pseudo-inverse of the view's anchor axes with the
        sign of moving the scene rather than the rays."""
        return -torch.linalg.pinv(self.anchor_axes.transpose(1, 2))

    def _anchor_offset(self, views: torch.Tensor | None) -> torch.Tensor | None:
        """Each ray's origin offset (B, 3) from its view's anchor shift (with its gradient)."""
        if self.anchor_shift is None or self.anchor_axes is None or views is None:
            return None
        shift = self.anchor_shifts_px()[views]
        return (shift[:, :, None] * self.anchor_axes[views]).sum(1)

    def learning_rates(self, progress: float) -> tuple[float, float]:
        """(voxel lr, head lr), decayed exponentially to a tenth over training (DVGO)."""
        decay = 0.1 ** min(max(progress, 0.0), 1.0)
        base = 0.1 if self.config.lr is None else self.config.lr
        return base * decay, 1e-3 * decay

    def _maybe_grow(self, progress: float) -> None:
        target = sum(progress >= g for g in self.config.growth_at)
        while self.stage < target:
            self.grow()

    @torch.no_grad()
    def grow(self) -> None:
        """Halve the voxels: prune empty cells, re-sample the field, reset its Adam moments."""
        alive = self.field.cell_max_alpha(self.step_length) > self.config.prune_alpha
        # Also the interior, which early termination keeps every ray from reaching: the
        # rays then no longer march through a thick specimen's body.
        alive &= ~self.field.hidden_cells(self.config.termination, HIDDEN_DEPTH_CELLS)
        alive = self.occupancy.intersect(alive).dilated(1)
        self.stage += 1
        hull = self._hull_at_stage(self.stage)
        finer = occupancy_at_scale(alive, -1)
        occupied = hull.occupied & _fit(finer.occupied, hull.lattice.resolution)
        self.occupancy = OccupancyGrid(hull.lattice, occupied)
        self.field = self.field.regrid(hull.lattice, self.occupancy)
        self.grid_optimiser = LazyRowAdam([self.field.density, self.field.features])

    # ----------------------------------------------------------------- rendering

    def _march(self, batch: RayBatch, jitter: bool):
        """Occupied samples in front of each ray's termination point, gradient-free.

        Returns the samples whose transmittance is still above ``termination``
        (:func:`~semrecon.nerf.sampling.march_until_opaque`: the samples behind that point
        are never laid), their corner rows and trilinear weights, and the indices of those
        that carry enough rendering weight to need an intensity (DVGO's "fast colour
        threshold": the others contribute less than ``config.colour_threshold`` each and are
        rendered black).
        """
        def density(points):
            rows, weights = self.field.corners(points)
            raw = VoxelGridField.interpolate(self.field.density, rows, weights)[:, 0]
            return self.field.sigma_from_raw(raw), (rows, weights)

        samples, sigma, (rows, weights), transmittance = march_until_opaque(
            batch.origins, batch.directions, batch.lengths, self.occupancy,
            self.step_length, density, self.config.termination, jitter=jitter,
            generator=self.generator)
        weight = transmittance * -torch.expm1(-sigma * samples.step)
        lit = (weight > self.config.colour_threshold).nonzero().squeeze(1)
        return samples, rows, weights, lit

    def _lit_intensity(self, features, rows, weights, lit, samples, batch):
        """The view head's intensity (N_lit,) of the samples ``lit`` (indices), from their
        trilinear ``features`` (rows of that table at ``rows``) and their rays' beam direction."""
        feats = VoxelGridField.interpolate(features, rows.index_select(0, lit),
                                           weights.index_select(0, lit))
        return self.head(feats, batch.directions.index_select(
            0, samples.ray.index_select(0, lit)))

    def _shade(self, samples, sigma, values, lit):
        """Render the samples; ``values``: the intensity of the samples ``lit`` (indices)."""
        weights, _ = packed_render_weights(sigma, samples.step, samples.ray, samples.rays)
        full = torch.zeros_like(sigma).index_put((lit,), values)
        result = packed_composite(weights, full, samples.t, samples.ray, samples.rays)
        result["weights"] = weights
        return result

    def train_step(self, batch: RayBatch, progress: float) -> dict[str, float]:
        self._maybe_grow(progress)
        grid_lr, head_lr = self.learning_rates(progress)
        if self.head_optimiser is not None:
            for group in self.head_optimiser.param_groups:
                group["lr"] = head_lr
            self.head_optimiser.zero_grad(set_to_none=True)
        offset = self._anchor_offset(batch.views)
        if offset is not None:
            for group in self.anchor_optimiser.param_groups:
                group["lr"] = self.config.anchor_lr * grid_lr / self.learning_rates(0.0)[0]
            self.anchor_optimiser.zero_grad(set_to_none=True)
            batch = replace(batch, origins=batch.origins + offset.detach())
        with torch.no_grad():
            samples, rows, weights, lit = self._march(batch, True)
            unique, inverse = self.field.unique_rows(rows)
        if offset is not None:
            # The same samples, now differentiable in the shift (their value is unchanged).
            moved = samples.points + (offset - offset.detach())[samples.ray]
            weights = self.field.corners(moved)[1]
        density = self.field.density.index_select(0, unique).requires_grad_()
        features = self.field.features.index_select(0, unique).requires_grad_()
        raw = VoxelGridField.interpolate(density, inverse, weights)
        sigma = self.field.sigma_from_raw(raw[:, 0])
        values = self._lit_intensity(features, inverse, weights, lit, samples, batch)
        result = self._shade(samples, sigma, values, lit)
        photometric = photometric_loss(result.intensity, batch.targets, self.config.loss)
        loss = photometric
        if self.config.distortion > 0:
            # Distances in pixels, so the weight does not depend on the scene's size.
            spread = packed_distortion_loss(result["weights"], samples.t / self.pixel_scene,
                                            samples.step / self.pixel_scene, samples.ray,
                                            samples.rays)
            loss = loss + self.config.distortion * spread.mean()
        if self.config.mask_weight > 0 and batch.masks is not None:
            known = batch.masks >= 0
            if bool(known.any()):
                miss = (result.opacity - batch.masks)[known]
                loss = loss + self.config.mask_weight * miss.square().mean()
        if len(inverse) and (self.config.tv_density > 0 or self.config.tv_features > 0):
            count = min(TV_CELLS, len(inverse))
            pick = torch.randint(len(inverse), (count,), generator=self.generator,
                                 device=self.device)
            cells = inverse.index_select(0, pick)
            loss = loss + self.config.tv_density * _cell_total_variation(density, cells)
            loss = loss + self.config.tv_features * _cell_total_variation(features, cells)
        loss.backward()
        if density.grad is not None:
            real = unique > 0  # row 0 is the shared empty vertex
            feature_grad = (features.grad if features.grad is not None
                            else torch.zeros_like(features))
            self.grid_optimiser.step(unique[real], [density.grad[real], feature_grad[real]],
                                     [grid_lr, grid_lr])
        if self.head_optimiser is not None:
            self.head_optimiser.step()
        if offset is not None:
            self.anchor_optimiser.step()
        with torch.no_grad():
            mse = (result.intensity - batch.targets).square().mean()
        return {"loss": float(loss.detach()), "mse": float(mse),
                "samples": float(samples.count), "coloured": float(len(lit))}

    @torch.no_grad()
    def render(self, batch: RayBatch) -> dict[str, torch.Tensor]:
        samples, rows, weights, lit = self._march(batch, False)
        sigma = self.field.sigma_from_raw(
            VoxelGridField.interpolate(self.field.density, rows, weights)[:, 0])
        values = self._lit_intensity(self.field.features, rows, weights, lit, samples, batch)
        result = self._shade(samples, sigma, values, lit)
        return {"intensity": result.intensity, "depth": result.depth,
                "opacity": result.opacity}

    @torch.no_grad()
    def density(self, points: torch.Tensor) -> torch.Tensor:
        sigma = self.field.query_density(points)
        return torch.where(self.occupancy.query(points), sigma, torch.zeros_like(sigma))

    # ---------------------------------------------------------------- persistence

    def state_dict(self) -> dict:
        return {
            "stage": self.stage,
            "hull": {"lattice": self.hull.lattice.to_dict(), "occupied": self.hull.occupied.cpu()},
            "occupancy": {"lattice": self.occupancy.lattice.to_dict(),
                          "occupied": self.occupancy.occupied.cpu()},
            "field": self.field.state_dict(),
            "head": self.head.state_dict(),
            "head_optimiser": (None if self.head_optimiser is None
                               else self.head_optimiser.state_dict()),
            "grid_optimiser": {k: v if not isinstance(v, list) else [t.cpu() for t in v]
                               for k, v in self.grid_optimiser.state_dict().items()},
            "anchor_shift": (None if self.anchor_shift is None
                             else self.anchor_shift.detach().cpu()),
            "anchor_optimiser": (None if self.anchor_optimiser is None
                                 else self.anchor_optimiser.state_dict()),
        }

    def load_state_dict(self, state: dict) -> None:
        self.stage = int(state["stage"])
        self.hull = OccupancyGrid(Lattice.from_dict(state["hull"]["lattice"]),
                                  state["hull"]["occupied"].to(self.device))
        self.occupancy = OccupancyGrid(Lattice.from_dict(state["occupancy"]["lattice"]),
                                       state["occupancy"]["occupied"].to(self.device))
        self.field = VoxelGridField.from_state_dict(state["field"], device=self.device)
        self.head.load_state_dict(state["head"])
        shift = state.get("anchor_shift")
        if shift is None and self.anchor_shift is not None:
            raise ValueError("the checkpoint holds no anchor shifts but anchor_lr > 0")
        unexpected = self.anchor_shift is None and self.anchor_axes is not None
        misfit = self.anchor_shift is not None and shift is not None and (
            shift.shape != self.anchor_shift.shape)
        if shift is not None and (unexpected or misfit):
            raise ValueError("the checkpoint's anchor shifts do not fit this run's views and "
                             "anchor_lr")
        if shift is not None:
            self.anchor_shift = shift.to(self.device).clone().requires_grad_()
        self._make_optimisers()
        if self.anchor_optimiser is not None and state.get("anchor_optimiser") is not None:
            self.anchor_optimiser.load_state_dict(state["anchor_optimiser"])
        if self.head_optimiser is not None:
            self.head_optimiser.load_state_dict(state["head_optimiser"])
        self.grid_optimiser.load_state_dict(state["grid_optimiser"])


def _cell_total_variation(table: torch.Tensor, cells: torch.Tensor) -> torch.Tensor:
    """Mean squared difference of a table's rows along the 12 edges of cells.

    ``cells`` (N, 8) holds each cell's corner rows in C order of their (x, y, z) bits. The
    corners are gathered once (their gradient is one scatter of 8 rows per cell, not two
    of 12), and the 4 edges along each axis are differences of two halves of the corner
    block (slices, no further gather).
    """
    corners = table.index_select(0, cells.reshape(-1)).reshape(len(cells), 2, 2, 2, -1)
    total = sum((corners.narrow(axis, 1, 1) - corners.narrow(axis, 0, 1)).square().sum()
                for axis in (1, 2, 3))
    return total / (12 * len(cells) * table.shape[1])


def _fit(mask: torch.Tensor, shape) -> torch.Tensor:
    """Crop or zero-pad a boolean grid to ``shape`` (both anchored at index 0)."""
    out = torch.zeros(tuple(shape), dtype=torch.bool, device=mask.device)
    nx, ny, nz = (min(a, b) for a, b in zip(mask.shape, shape, strict=True))
    out[:nx, :ny, :nz] = mask[:nx, :ny, :nz]
    return out
