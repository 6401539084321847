"""Occupancy grids for empty-space skipping, and the visual hull that initialises them.

A radiance field of an SEM specimen is mostly empty space: the specimen covers a fraction of
each image and a thin shell in depth. An :class:`OccupancyGrid` marks the cells that may hold
matter; ray marching evaluates the field only there. The first occupancy grid comes free from
the preprocessing: the background masks are silhouettes, and carving them from all training
views (a voxel survives only if it projects into the silhouette of every view that sees it)
gives the visual hull, which contains the specimen whatever its concavities.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np
import torch
import torch.nn.functional as F

from semrecon.core.errors import ConfigError
from semrecon.core.records import Dataset
from semrecon.geometry import project_points
from semrecon.nerf.scene import SceneBox

__all__ = ["Lattice", "OccupancyGrid", "carve_visual_hull", "occupancy_at_scale"]


@dataclass(frozen=True)
class Lattice:
    """A regular grid of cubic cells in scene units.

    Parameters
    ----------
    lower : tuple of 3 floats
        Corner of cell (0, 0, 0).
    voxel : float
        Cell edge (scene units).
    resolution : tuple of 3 ints
        Cells along x, y, z.
    """

    lower: tuple[float, float, float]
    voxel: float
    resolution: tuple[int, int, int]

    @classmethod
    def covering(cls, lower, upper, voxel: float) -> Lattice:
        """The lattice of cells of edge ``voxel`` that covers the box [lower, upper]."""
        lower = np.asarray(lower, dtype=np.float64)
        extent = np.asarray(upper, dtype=np.float64) - lower
        resolution = tuple(int(max(1, math.ceil(e / voxel - 1e-9))) for e in extent)
        return cls(tuple(float(v) for v in lower), float(voxel), resolution)

    @property
    def upper(self) -> np.ndarray:
        return np.asarray(self.lower) + self.voxel * np.asarray(self.resolution)

    @property
    def cell_count(self) -> int:
        return int(np.prod(self.resolution))

    def cell_coordinates(self, points: torch.Tensor) -> torch.Tensor:
        """Continuous cell coordinates (N, 3): cell i spans [i, i + 1)."""
        lower = torch.as_tensor(self.lower, dtype=points.dtype, device=points.device)
        return (points - lower) / self.voxel

    def centres(self, device=None) -> torch.Tensor:
        """Centres of all cells in C order (x slowest), shape (cells, 3), scene units."""
        axes = [torch.arange(n, dtype=torch.float32, device=device) for n in self.resolution]
        grid = torch.stack(torch.meshgrid(*axes, indexing="ij"), dim=-1).reshape(-1, 3)
        lower = torch.tensor(self.lower, dtype=torch.float32, device=device)
        return lower + (grid + 0.5) * self.voxel

    def to_dict(self) -> dict:
        return {"lower": list(self.lower), "voxel": self.voxel,
                "resolution": list(self.resolution)}

    @classmethod
    def from_dict(cls, entry: dict) -> Lattice:
        return cls(tuple(entry["lower"]), float(entry["voxel"]), tuple(entry["resolution"]))


class OccupancyGrid:
    """Which cells of a :class:`Lattice` may hold matter.

    Parameters
    ----------
    lattice : Lattice
    occupied : bool tensor, shape ``lattice.resolution``
    """

    def __init__(self, lattice: Lattice, occupied: torch.Tensor):
        if tuple(occupied.shape) != tuple(lattice.resolution):
            raise ConfigError(f"occupancy of shape {tuple(occupied.shape)} does not match the "
                              f"lattice {lattice.resolution}.")
        self.lattice = lattice
        self.occupied = occupied.to(torch.bool).contiguous()
        self._flat = self.occupied.reshape(-1)
        self._strides = torch.tensor([lattice.resolution[1] * lattice.resolution[2],
                                      lattice.resolution[2], 1], device=occupied.device)
        self._lookouts: dict[int, OccupancyGrid] = {}

    @classmethod
    def full(cls, lattice: Lattice, device=None) -> OccupancyGrid:
        return cls(lattice, torch.ones(lattice.resolution, dtype=torch.bool, device=device))

    def to(self, device) -> OccupancyGrid:
        return OccupancyGrid(self.lattice, self.occupied.to(device))

    @property
    def fraction(self) -> float:
        """Share of the cells that are occupied."""
        return float(self.occupied.float().mean())

    def query(self, points: torch.Tensor) -> torch.Tensor:
        """True for points (N, 3) in scene units that fall in an occupied cell."""
        cells = self.lattice.cell_coordinates(points).floor().long()
        resolution = torch.tensor(self.lattice.resolution, device=points.device)
        inside = ((cells >= 0) & (cells < resolution)).all(-1)
        flat = (cells.clamp_min(0).minimum(resolution - 1) * self._strides).sum(-1)
        return self._flat.index_select(0, flat) & inside

    def lookout(self, levels: int) -> OccupancyGrid:
        """This grid with cells 2^levels times larger, dilated by one cell: the quick look
        of :func:`~semrecon.nerf.sampling.occupied_spans`, computed once per grid (the grid
        is not changed in place; every batch of rays asks for it)."""
        if levels not in self._lookouts:
            self._lookouts[levels] = occupancy_at_scale(self, levels).dilated(1)
        return self._lookouts[levels]

    def dilated(self, cells: int = 1) -> OccupancyGrid:
        """Grow the occupied region by ``cells`` in every direction."""
        if cells <= 0:
            return self
        grown = F.max_pool3d(self.occupied[None, None].float(), 2 * cells + 1, stride=1,
                             padding=cells)[0, 0] > 0
        return OccupancyGrid(self.lattice, grown)

    def intersect(self, other: torch.Tensor) -> OccupancyGrid:
        return OccupancyGrid(self.lattice, self.occupied & other)

    def resampled(self, lattice: Lattice) -> OccupancyGrid:
        """This grid looked up at the cell centres of another lattice (nearest cell)."""
        centres = lattice.centres(self.occupied.device)
        return OccupancyGrid(lattice, self.query(centres).reshape(lattice.resolution))

    def bounds(self) -> tuple[np.ndarray, np.ndarray] | None:
        """Lower and upper corners (scene units) of the occupied cells, or ``None``."""
        index = self.occupied.nonzero()
        if len(index) == 0:
            return None
        lower = np.asarray(self.lattice.lower) + index.min(0).values.cpu().numpy() * \
            self.lattice.voxel
        upper = np.asarray(self.lattice.lower) + (index.max(0).values.cpu().numpy() + 1) * \
            self.lattice.voxel
        return lower, upper


def occupancy_at_scale(grid: OccupancyGrid, levels: int) -> OccupancyGrid:
    """The occupancy on a lattice with the same corner and voxels 2^levels times larger.

    Coarser cells (levels > 0) are occupied if any cell inside is; finer ones inherit their
    parent's state.
    """
    lattice = grid.lattice
    occupied = grid.occupied
    if levels > 0:
        factor = 2 ** levels
        pad = [(-n) % factor for n in lattice.resolution]
        padded = F.pad(occupied[None, None].float(), (0, pad[2], 0, pad[1], 0, pad[0]))
        occupied = F.max_pool3d(padded, factor)[0, 0] > 0
    elif levels < 0:
        factor = 2 ** -levels
        for axis in range(3):
            occupied = occupied.repeat_interleave(factor, dim=axis)
    voxel = lattice.voxel * 2.0 ** levels
    return OccupancyGrid(Lattice(lattice.lower, voxel, tuple(occupied.shape)), occupied)


def _distance_outside(silhouette: np.ndarray) -> np.ndarray:
    """Per pixel, the distance (px) to the nearest silhouette pixel (0 inside)."""
    outside = np.where(silhouette, 0, 255).astype(np.uint8)
    return cv2.distanceTransform(outside, cv2.DIST_L2, 5)


def carve_visual_hull(
    dataset: Dataset,
    frames: Sequence[int],
    silhouettes: Sequence[np.ndarray | None],
    box: SceneBox,
    *,
    voxel_nm: float,
    margin_px: float = 3.0,
    region: tuple[int, int, int, int] | None = None,
    coarsest_cells: int = 48,
    votes: int = 1,
) -> OccupancyGrid:
    """Carve the silhouettes of ``frames`` out of ``box``: the visual hull as occupancy.

    A cell survives if, in every view with a silhouette that sees it, it projects within
    ``margin_px`` plus its own projected radius of the silhouette (a conservative test that
    tolerates pose and mask errors of a few pixels), and if at least one view sees it at all
    (cells no training view sees can never be fitted). Carving runs coarse to fine: each
    level subdivides only the survivors of the one before.

    Parameters
    ----------
    dataset : Dataset
    frames : sequence of int
        The training frames.
    silhouettes : sequence of bool arrays (H, W) or None
        One per frame (``None``: that view carves nothing but still counts as seeing).
    box : SceneBox
    voxel_nm : float
        Edge of the finest cells (nm).
    margin_px : float
        Extra tolerance around each silhouette (px).
    region : (u0, v0, w, h), optional
        The image region the silhouettes cover.
    coarsest_cells : int
        Cells along the longest edge at the first level.
    votes : int
        How many silhouettes must exclude a cell to carve it: 1 is the classic hull; 2 or
        more tolerate a mask that misses a thin part (a segmentation that clips a sharp tip
        in one view would otherwise remove it for all).

    Returns
    -------
    OccupancyGrid
        On the lattice of ``voxel_nm`` cells covering the box (scene units).
    """
    if voxel_nm <= 0:
        raise ConfigError(f"voxel_nm must be positive, got {voxel_nm!r}.")
    voxel = voxel_nm / box.scale_nm
    fine = Lattice.covering(box.lower, box.upper, voxel)
    levels = max(0, math.ceil(math.log2(max(fine.resolution) / coarsest_cells)))
    u0, v0 = (0, 0) if region is None else region[:2]
    distance_maps = [None if s is None else _distance_outside(s) for s in silhouettes]
    pixel_size = dataset.camera.pixel_size_nm if hasattr(dataset.camera, "pixel_size_nm") \
        else dataset.frames[0].pixel_size_nm

    cells = None  # integer coordinates of the candidate cells at the current level
    for level in range(levels, -1, -1):
        size = voxel * 2 ** level  # cell edge at this level (scene units)
        resolution = np.ceil(np.asarray(fine.resolution) / 2 ** level).astype(int)
        if cells is None:
            cells = np.stack(np.meshgrid(*[np.arange(n) for n in resolution], indexing="ij"),
                             axis=-1).reshape(-1, 3)
        else:
            offsets = np.stack(np.meshgrid([0, 1], [0, 1], [0, 1], indexing="ij"),
                               axis=-1).reshape(-1, 3)
            cells = (2 * cells[:, None, :] + offsets[None]).reshape(-1, 3)
            cells = cells[np.all(cells < resolution, axis=1)]
        centres = np.asarray(fine.lower) + (cells + 0.5) * size
        radius_px = 0.5 * math.sqrt(3.0) * size * box.scale_nm / pixel_size
        keep = np.ones(len(cells), dtype=bool)
        outside = np.zeros(len(cells), dtype=np.int32)
        seen = np.zeros(len(cells), dtype=bool)
        points_nm = box.to_nm(centres)
        for index, distance in zip(frames, distance_maps, strict=True):
            frame = dataset.frames[index]
            uv, _ = project_points(dataset.camera, frame.pose, points_nm[keep],
                                   anchor_px=frame.anchor_px)
            columns = np.rint(uv[:, 0] - u0)
            rows = np.rint(uv[:, 1] - v0)
            height, width = (distance.shape if distance is not None else
                             (region[3], region[2]) if region is not None else
                             (dataset.camera.height, dataset.camera.width))
            # A cell is seen by a view if its projection (with its radius) touches the image.
            visible = ((columns >= -radius_px) & (columns < width + radius_px)
                       & (rows >= -radius_px) & (rows < height + radius_px))
            indices = np.flatnonzero(keep)
            seen[indices[visible]] = True
            if distance is None:
                continue
            inside = ((columns >= 0) & (columns < width) & (rows >= 0) & (rows < height))
            within = np.ones(len(indices), dtype=bool)
            r = rows[inside].astype(int)
            c = columns[inside].astype(int)
            within[inside] = distance[r, c] <= margin_px + radius_px
            outside[indices[~within]] += 1
            keep[indices[~within]] = outside[indices[~within]] < votes
        cells = cells[keep & seen]
    occupied = torch.zeros(fine.resolution, dtype=torch.bool)
    if len(cells):
        occupied[tuple(torch.from_numpy(cells).T)] = True
    return OccupancyGrid(fine, occupied)
