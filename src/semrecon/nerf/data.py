"""Everything a training run derives from its dataset: split, box, hull, rays, probes.

Built once per run (and again, identically, on resume): the ray bank holds one ray per
training pixel in scene units, converted to torch once. For the grid model the silhouettes
are carved into a visual hull first; rays of pixels that the hull cannot reach (the nulled
background around each silhouette) render exactly zero whatever the field, so they are left
out of the bank — their loss is zero and they carry no gradient.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
import torch

from semrecon.core.errors import DatasetError
from semrecon.core.progress import progress
from semrecon.core.records import Dataset
from semrecon.nerf.config import TrainConfig
from semrecon.nerf.model import RayBatch
from semrecon.nerf.occupancy import OccupancyGrid, carve_visual_hull
from semrecon.nerf.scene import (
    SceneBox,
    frame_rays,
    load_silhouette,
    load_target,
    scene_box_for,
    split_frames,
)

__all__ = ["TrainingScene", "pixel_size_nm", "prepare_scene"]


def pixel_size_nm(dataset: Dataset) -> float:
    """The lateral pixel size (nm) of the dataset's camera."""
    return float(getattr(dataset.camera, "pixel_size_nm", dataset.frames[0].pixel_size_nm))


@dataclass
class TrainingScene:
    """The derived data of a run.

    Attributes
    ----------
    box : SceneBox
        Normalisation box (the dataset's bounds): scene units.
    clip : SceneBox
        Where rays start and stop: the hull's bounds for the grid model, ``box`` otherwise.
    train_frames, test_frames : list of int
    rays : RayBatch
        The ray bank (targets included).
    probe : RayBatch
        Fixed random held-out rays for the PSNR probe during training (may be empty).
    hull : OccupancyGrid or None
        The visual hull (grid model), cropped to its bounds.
    pixel_scene : float
        One pixel in scene units.
    frame_rows : list of (frame, start, stop)
        Which rows of ``rays`` belong to which training frame.
    """

    box: SceneBox
    clip: SceneBox
    train_frames: list[int]
    test_frames: list[int]
    rays: RayBatch
    probe: RayBatch
    hull: OccupancyGrid | None
    pixel_scene: float
    silhouettes_used: int
    frame_rows: list[tuple[int, int, int]]

    @property
    def foreground_mean(self) -> float:
        """Mean training intensity on the silhouettes (or over all rays without them)."""
        inside = self.rays.masks > 0.5
        values = self.rays.targets[inside] if bool(inside.any()) else self.rays.targets
        return float(values.mean()) if len(values) else 0.5


def _concat(parts: list[RayBatch]) -> RayBatch:
    if not parts:
        empty = torch.zeros((0, 3))
        return RayBatch(empty, empty.clone(), torch.zeros(0), torch.zeros(0), torch.zeros(0))
    views = (torch.cat([p.views for p in parts])
             if all(p.views is not None for p in parts) else None)
    return RayBatch(torch.cat([p.origins for p in parts]),
                    torch.cat([p.directions for p in parts]),
                    torch.cat([p.lengths for p in parts]),
                    torch.cat([p.targets for p in parts]),
                    torch.cat([p.masks for p in parts]), views)


def _hull(dataset, config, box, train, silhouettes, pixel_nm):
    """Visual hull on the lattice of the second-finest stage, cropped to its bounds."""
    levels = 1 if config.growth_at else 0
    voxel_nm = config.voxel_px * pixel_nm * 2 ** levels
    hull = carve_visual_hull(dataset, train, silhouettes, box, voxel_nm=voxel_nm,
                             margin_px=config.hull_margin_px, region=config.region,
                             votes=config.hull_votes)
    bounds = hull.bounds()
    if bounds is None:
        raise DatasetError(f"{dataset.root}: the training silhouettes carve away the whole "
                           "scene box; check the masks, the poses and bounds_nm.")
    index = hull.occupied.nonzero()
    low, high = index.min(0).values, index.max(0).values + 1
    cropped = hull.occupied[low[0]:high[0], low[1]:high[1], low[2]:high[2]]
    lattice = type(hull.lattice)(tuple(float(v) for v in bounds[0]), hull.lattice.voxel,
                                 tuple(int(n) for n in cropped.shape))
    return OccupancyGrid(lattice, cropped.clone()), bounds, voxel_nm


def prepare_scene(dataset: Dataset, config: TrainConfig, *, seed: int = 0) -> TrainingScene:
    """Split the frames, carve the hull (grid), build the ray bank and the probe rays."""
    train, test = split_frames(dataset, train_every=config.train_every, holdout=config.holdout)
    box = scene_box_for(dataset, config.box_margin_px)
    pixel_nm = pixel_size_nm(dataset)
    clip = box
    hull = None
    silhouettes: list[np.ndarray | None] = [None] * len(train)
    if config.model == "grid":
        silhouettes = [load_silhouette(dataset, i, config.region) for i in train]
        hull, bounds, _ = _hull(dataset, config, box, train, silhouettes, pixel_nm)
        clip = box.shrink_to(*bounds)
    used = sum(s is not None for s in silhouettes)
    reach_px = config.hull_margin_px + 0.87 * 2 * config.voxel_px + 1.0  # margin + cell radius
    parts, frame_rows, start = [], [], 0
    for position, index in enumerate(progress(train, desc="rays", unit="view")):
        rays = frame_rays(dataset, index, box, region=config.region, clip=clip)
        target = torch.from_numpy(load_target(dataset, index, config.region).reshape(-1).copy())
        keep = rays.lengths > 0
        silhouette = silhouettes[position]
        mask = torch.full_like(target, -1.0)
        if config.model == "grid" and silhouette is not None:
            reach = _dilate(silhouette, reach_px)
            keep &= torch.from_numpy(reach.reshape(-1))
            mask = torch.from_numpy(silhouette.reshape(-1).astype(np.float32))
        else:
            keep = torch.ones_like(keep)  # NanoNeRF trains on every pixel (misses render 0)
        count = int(keep.sum())
        parts.append(RayBatch(rays.origins[keep], rays.directions[keep], rays.lengths[keep],
                              target[keep], mask[keep],
                              torch.full((count,), position, dtype=torch.long)))
        frame_rows.append((index, start, start + len(parts[-1])))
        start += len(parts[-1])
    probe = _probe_rays(dataset, test, box, clip, config, seed)
    return TrainingScene(box=box, clip=clip, train_frames=train, test_frames=test,
                         rays=_concat(parts), probe=probe, hull=hull,
                         pixel_scene=pixel_nm / box.scale_nm, silhouettes_used=used,
                         frame_rows=frame_rows)


def _dilate(mask: np.ndarray, radius_px: float) -> np.ndarray:
    size = 2 * int(np.ceil(radius_px)) + 1
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (size, size))
    return cv2.dilate(mask.astype(np.uint8), kernel) > 0


def _probe_rays(dataset, test, box, clip, config, seed) -> RayBatch:
    """``probe_rays`` random pixels of the held-out views (fixed by the seed)."""
    if not test or config.probe_rays <= 0:
        return _concat([])
    rng = np.random.default_rng(seed + 7919)
    frames = np.sort(rng.choice(test, size=min(len(test), 24), replace=False))
    per_frame = int(np.ceil(config.probe_rays / len(frames)))
    parts = []
    for index in frames:
        rays = frame_rays(dataset, int(index), box, region=config.region, clip=clip)
        target = load_target(dataset, int(index), config.region).reshape(-1)
        pick = torch.from_numpy(rng.choice(len(target), size=per_frame, replace=False))
        parts.append(RayBatch(rays.origins[pick], rays.directions[pick], rays.lengths[pick],
                              torch.from_numpy(target[pick.numpy()].copy()),
                              torch.full((per_frame,), -1.0)))
    return _concat(parts).slice(0, config.probe_rays)
