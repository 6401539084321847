"""From a dataset to training rays: the scene box, the split, silhouettes and one ray per pixel.

Rays come from :func:`semrecon.geometry.generate_rays` (NanoNeRF eq. 8–9 for the affine SEM,
the pivot rays for the central camera) and their near/far from
:func:`semrecon.geometry.ray_box_bounds`, so the reconstruction and the virtual SEM agree
about geometry. They are converted to torch once per dataset, in *scene units*: {W} shifted
to the box centre and divided by half the box's longest edge, so the box fits [−1, 1]³.
Each ray starts where it enters the box; ``near_nm`` keeps the distance from the ray's own
origin, so depths convert back to the dataset's ``ray_t_nm`` convention.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from semrecon.core.errors import ConfigError, DatasetError
from semrecon.core.images import read_image, read_mask
from semrecon.core.records import Dataset
from semrecon.geometry import generate_rays, pixel_grid, ray_box_bounds

__all__ = [
    "FrameRays",
    "SceneBox",
    "crop_uv",
    "frame_rays",
    "frame_rays_nm",
    "load_silhouette",
    "load_target",
    "load_truth_image",
    "scene_box_for",
    "split_frames",
]


@dataclass(frozen=True)
class SceneBox:
    """An axis-aligned box in {W} and the map between nanometres and scene units.

    Parameters
    ----------
    lower_nm, upper_nm : ndarray (3,)
        Corners of the box in {W} (nm).
    """

    lower_nm: np.ndarray
    upper_nm: np.ndarray

    def __post_init__(self) -> None:
        lower = np.asarray(self.lower_nm, dtype=np.float64).reshape(3)
        upper = np.asarray(self.upper_nm, dtype=np.float64).reshape(3)
        if not (np.all(np.isfinite(lower)) and np.all(np.isfinite(upper))
                and np.all(upper > lower)):
            raise ConfigError(f"scene box must have upper > lower corners, got {lower.tolist()} "
                              f"and {upper.tolist()} nm.")
        object.__setattr__(self, "lower_nm", lower)
        object.__setattr__(self, "upper_nm", upper)

    @property
    def centre_nm(self) -> np.ndarray:
        return 0.5 * (self.lower_nm + self.upper_nm)

    @property
    def scale_nm(self) -> float:
        """Nanometres per scene unit: half the longest edge."""
        return float(0.5 * np.max(self.upper_nm - self.lower_nm))

    @property
    def lower(self) -> np.ndarray:
        """Lower corner in scene units."""
        return (self.lower_nm - self.centre_nm) / self.scale_nm

    @property
    def upper(self) -> np.ndarray:
        """Upper corner in scene units."""
        return (self.upper_nm - self.centre_nm) / self.scale_nm

    def to_scene(self, points_nm) -> np.ndarray:
        """Points (N, 3) from {W} (nm) to scene units."""
        return (np.asarray(points_nm, dtype=np.float64) - self.centre_nm) / self.scale_nm

    def to_nm(self, points) -> np.ndarray:
        """Points (N, 3) from scene units to {W} (nm)."""
        return np.asarray(points, dtype=np.float64) * self.scale_nm + self.centre_nm

    def shrink_to(self, lower, upper) -> SceneBox:
        """A box with corners given in scene units (clipped to this box)."""
        lower_nm = np.maximum(self.to_nm(np.asarray(lower)[None])[0], self.lower_nm)
        upper_nm = np.minimum(self.to_nm(np.asarray(upper)[None])[0], self.upper_nm)
        return SceneBox(lower_nm, upper_nm)

    def to_dict(self) -> dict:
        return {"lower_nm": self.lower_nm.tolist(), "upper_nm": self.upper_nm.tolist()}

    @classmethod
    def from_dict(cls, entry: dict) -> SceneBox:
        return cls(np.array(entry["lower_nm"]), np.array(entry["upper_nm"]))


def scene_box_for(dataset: Dataset, margin_px: float = 0.0) -> SceneBox:
    """The dataset's ``bounds_nm`` grown by ``margin_px`` pixels, or a box the series sees.

    Simulated bounds hug the specimen in its own frame (the cantilever's tip apex lies
    within 0.1 µm of them), but the reconstruction lives in the frame of the *calibrated*
    poses and tracked anchors, which differ from it by their errors; the margin keeps such
    parts inside. Without bounds, the specimen stays in view over the whole series, so it
    lies within half the smaller image side of the anchor in every direction: a cube of
    that half-size (no margin).
    """
    if dataset.bounds_nm is not None:
        pad = margin_px * float(getattr(dataset.camera, "pixel_size_nm",
                                        dataset.frames[0].pixel_size_nm))
        return SceneBox(np.asarray(dataset.bounds_nm[0]) - pad,
                        np.asarray(dataset.bounds_nm[1]) + pad)
    camera = dataset.camera
    half = 0.5 * min(camera.width, camera.height) * dataset.frames[0].pixel_size_nm
    return SceneBox(np.full(3, -half), np.full(3, half))


def split_frames(dataset: Dataset, *, train_every: int = 6,
                 holdout: tuple[int, ...] = ()) -> tuple[list[int], list[int]]:
    """Training and held-out frame indices.

    ``holdout`` (frame indices) wins; otherwise the frames' own ``split`` fields; otherwise
    the paper's split, one view in ``train_every`` for training (60 of 360) and the rest
    held out.
    """
    count = len(dataset.frames)
    if holdout:
        bad = [i for i in holdout if not 0 <= i < count]
        if bad:
            raise ConfigError(f"holdout frames {bad} are outside 0…{count - 1}.")
        test = sorted(set(holdout))
        return [i for i in range(count) if i not in test], test
    if any(frame.split is not None for frame in dataset.frames):
        train, test = dataset.split_indices("train"), dataset.split_indices("test")
    else:
        if train_every < 1:
            raise ConfigError(f"train_every must be at least 1, got {train_every}.")
        train = list(range(0, count, train_every))
        test = [i for i in range(count) if i % train_every]
    if not train:
        raise DatasetError(f"{dataset.root}: no frame is marked for training.")
    return train, test


def crop_uv(width: int, height: int, region: tuple[int, int, int, int] | None) -> np.ndarray:
    """Pixel centres (u, v) of the image or of ``region`` = (u0, v0, w, h), row-major."""
    if region is None:
        return pixel_grid(width, height)
    u0, v0, w, h = region
    if u0 < 0 or v0 < 0 or w <= 0 or h <= 0 or u0 + w > width or v0 + h > height:
        raise ConfigError(f"region {region} (u0, v0, width, height) must lie inside the "
                          f"{width}×{height} px frames.")
    return pixel_grid(w, h) + np.array([u0, v0], dtype=np.float64)


def _crop(image: np.ndarray, region) -> np.ndarray:
    if region is None:
        return image
    u0, v0, w, h = region
    return image[v0:v0 + h, u0:u0 + w]


@dataclass
class FrameRays:
    """The rays of one view in scene units (float32 tensors).

    Attributes
    ----------
    origins : tensor (P, 3)
        Where each ray enters the box (scene units).
    directions : tensor (P, 3)
        Unit directions.
    lengths : tensor (P,)
        Length of the ray's path through the box (scene units; 0 where it misses).
    near_nm : tensor (P,)
        Distance from the dataset's ray origin to the box entry (nm).
    shape : (int, int)
        (height, width) of the image region the rays cover, row-major.
    """

    origins: torch.Tensor
    directions: torch.Tensor
    lengths: torch.Tensor
    near_nm: torch.Tensor
    shape: tuple[int, int]


def frame_rays_nm(dataset: Dataset, index: int, *,
                  region: tuple[int, int, int, int] | None = None, pose=None,
                  anchor_px=None) -> tuple[np.ndarray, np.ndarray]:
    """Ray origins (P, 3; nm, {W}) and unit directions (P, 3) of frame ``index``'s pixels
    (or of ``region``), row-major: eq. 8–9 on the frame's recorded pose and anchor unless
    ``pose`` / ``anchor_px`` replace them."""
    frame = dataset.frames[index]
    camera = dataset.camera
    uv = crop_uv(camera.width, camera.height, region)
    return generate_rays(camera, frame.pose if pose is None else pose, uv,
                         anchor_px=frame.anchor_px if anchor_px is None
                         else tuple(float(c) for c in anchor_px))


def frame_rays(dataset: Dataset, index: int, box: SceneBox, *,
               region: tuple[int, int, int, int] | None = None,
               pose=None, clip: SceneBox | None = None, anchor_px=None) -> FrameRays:
    """All rays of frame ``index`` (or of a novel ``pose`` with that frame's anchor).

    ``box`` defines the scene units; ``clip`` (default ``box``) where rays start and stop;
    ``anchor_px`` (u₀, v₀) replaces the frame's recorded anchor (eq. 9's principal point).
    """
    camera = dataset.camera
    origins_nm, directions = frame_rays_nm(dataset, index, region=region, pose=pose,
                                           anchor_px=anchor_px)
    clip = box if clip is None else clip
    near, far = ray_box_bounds(origins_nm, directions,
                               np.stack([clip.lower_nm, clip.upper_nm]))
    hit = far > near
    near = np.where(hit, near, 0.0)
    entry = box.to_scene(origins_nm + near[:, None] * directions)
    lengths = np.where(hit, (far - near) / box.scale_nm, 0.0)
    shape = (camera.height, camera.width) if region is None else (region[3], region[2])
    return FrameRays(
        origins=torch.from_numpy(entry.astype(np.float32)),
        directions=torch.from_numpy(directions.astype(np.float32)),
        lengths=torch.from_numpy(lengths.astype(np.float32)),
        near_nm=torch.from_numpy(near.astype(np.float32)),
        shape=shape,
    )


def load_target(dataset: Dataset, index: int, region=None) -> np.ndarray:
    """The frame's image (as preprocessed in the dataset), cropped to ``region``."""
    return _crop(dataset.load_image(index), region)


def load_truth_image(dataset: Dataset, index: int, region=None) -> np.ndarray | None:
    """The simulator's noise-free image of the frame, or ``None`` for real data."""
    relative = dataset.frames[index].truth_image
    if relative is None:
        return None
    return _crop(read_image(dataset.path_of(relative)), region)


def load_silhouette(dataset: Dataset, index: int, region=None) -> np.ndarray | None:
    """The specimen's silhouette in frame ``index``, or ``None`` if it is unknown.

    The frame's mask (the preprocessing's Canny segmentation) if it has one; otherwise,
    when the background was nulled (at least 5 % of the pixels exactly 0, the paper's
    preprocessing), the non-zero pixels; otherwise unknown.
    """
    frame = dataset.frames[index]
    if frame.mask is not None:
        return _crop(read_mask(dataset.path_of(frame.mask)), region)
    image = load_target(dataset, index, region)
    zero = image <= 0.0
    if zero.mean() >= 0.05:
        return ~zero
    return None
