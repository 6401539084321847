"""What the trainer and the evaluator need from a radiance model, and the ray batch they share."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import torch

__all__ = ["RadianceModel", "RayBatch", "photometric_loss"]


@dataclass
class RayBatch:
    """Rays in scene units (see :mod:`semrecon.nerf.scene`) and, for training, their targets.

    Attributes
    ----------
    origins, directions : tensor (B, 3)
    lengths : tensor (B,)
        Path length through the scene box (0: the ray misses it).
    targets : tensor (B,) or None
        Pixel intensities in [0, 1].
    masks : tensor (B,) or None
        The silhouette at each ray's pixel: 1 specimen, 0 background, −1 unknown.
    views : tensor (B,) of int64 or None
        For training rays, the position of the ray's frame among the training frames (the
        grid model's anchor refinement moves each view's rays together).
    """

    origins: torch.Tensor
    directions: torch.Tensor
    lengths: torch.Tensor
    targets: torch.Tensor | None = None
    masks: torch.Tensor | None = None
    views: torch.Tensor | None = None

    def __len__(self) -> int:
        return int(self.origins.shape[0])

    def _map(self, fn) -> RayBatch:
        return RayBatch(*(None if value is None else fn(value) for value in (
            self.origins, self.directions, self.lengths, self.targets, self.masks,
            self.views)))

    def slice(self, start: int, stop: int) -> RayBatch:
        return self._map(lambda value: value[start:stop])

    def index(self, rows: torch.Tensor) -> RayBatch:
        """The rays at ``rows`` (an int64 index tensor)."""
        return self._map(lambda value: value.index_select(0, rows))

    def to(self, device) -> RayBatch:
        return self._map(lambda value: value.to(device))


def photometric_loss(prediction: torch.Tensor, target: torch.Tensor, kind: str) -> torch.Tensor:
    """NanoNeRF Table I's two losses: mean absolute ("l1") or mean squared ("mse") error."""
    if kind == "l1":
        return (prediction - target).abs().mean()
    return (prediction - target).square().mean()


class RadianceModel(Protocol):
    """A trainable radiance field with its own optimiser state."""

    name: str

    def train_step(self, batch: RayBatch, progress: float) -> dict[str, float]:
        """One optimisation step; ``progress`` ∈ [0, 1] is the share of training done.

        Returns at least ``loss`` and ``mse`` (of the rendered intensity).
        """

    @torch.no_grad()
    def render(self, batch: RayBatch) -> dict[str, torch.Tensor]:
        """``intensity``, ``depth`` (Σ wᵢtᵢ, scene units from the box entry) and ``opacity``."""

    @torch.no_grad()
    def density(self, points: torch.Tensor) -> torch.Tensor:
        """σ (1 / scene unit) at points (N, 3) in scene units."""

    def state_dict(self) -> dict:
        """Everything needed to resume: parameters, optimiser state, schedule position."""

    def load_state_dict(self, state: dict) -> None:
        """Restore :meth:`state_dict`'s output."""
