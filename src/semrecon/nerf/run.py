"""A trained run, loaded back: its dataset, boxes, split and model, and rendering of views."""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from semrecon.core.dataset import read_dataset
from semrecon.core.errors import CheckpointError, DatasetError
from semrecon.core.records import Dataset, Pose
from semrecon.nerf.checkpoint import CHECKPOINT_FILE, dataset_fingerprint, load_checkpoint
from semrecon.nerf.config import TrainConfig, paper_learning_rate
from semrecon.nerf.data import pixel_size_nm
from semrecon.nerf.grid_model import GridModel
from semrecon.nerf.model import RadianceModel, RayBatch
from semrecon.nerf.nanonerf import NanoNerfModel
from semrecon.nerf.occupancy import Lattice, OccupancyGrid
from semrecon.nerf.scene import SceneBox, frame_rays
from semrecon.nerf.train import RUN_FILE, render_batch, select_device

__all__ = ["LoadedRun", "load_run"]


@dataclass
class LoadedRun:
    """Everything :mod:`semrecon.nerf.evaluate` needs from a run folder."""

    root: Path
    info: dict
    config: TrainConfig
    dataset: Dataset
    box: SceneBox
    clip: SceneBox
    model: RadianceModel
    device: torch.device
    checkpoint: dict

    @property
    def train_frames(self) -> list[int]:
        return list(self.info["train_frames"])

    @property
    def test_frames(self) -> list[int]:
        return list(self.info["test_frames"])

    @property
    def pixel_scene(self) -> float:
        return pixel_size_nm(self.dataset) / self.box.scale_nm

    @property
    def surface_length_scene(self) -> float:
        """The shortest path (scene units) over which the field can turn from empty to
        opaque: one pixel, or the grid model's finest voxel edge where that is coarser
        (trilinear interpolation spreads a surface over at least one voxel)."""
        voxel_px = self.config.voxel_px if self.config.model == "grid" else 1.0
        return max(voxel_px, 1.0) * self.pixel_scene

    def render_view(self, index: int, pose: Pose | None = None, *,
                    anchor_px=None) -> dict[str, np.ndarray]:
        """Intensity, opacity and depth (nm along the ray, NaN where opacity < 0.5) images.

        ``index`` names the frame whose pose (unless ``pose`` is given) and anchor (unless
        ``anchor_px`` is given) are used.
        """
        rays = frame_rays(self.dataset, index, self.box, region=self.config.region,
                          pose=pose, clip=self.clip, anchor_px=anchor_px)
        batch = RayBatch(rays.origins, rays.directions, rays.lengths)
        result = render_batch(self.model, batch, self.device)
        opacity = result["opacity"].numpy()
        with np.errstate(invalid="ignore", divide="ignore"):
            depth_scene = result["depth"].numpy() / opacity
        depth_nm = rays.near_nm.numpy() + depth_scene * self.box.scale_nm
        depth_nm = np.where(opacity >= 0.5, depth_nm, np.nan)
        shape = rays.shape
        return {"intensity": np.clip(result["intensity"].numpy(), 0, 1).reshape(shape),
                "opacity": opacity.reshape(shape),
                "depth_nm": depth_nm.reshape(shape).astype(np.float32)}


def load_run(run_dir: str | os.PathLike, *, device: str | None = None) -> LoadedRun:
    """Read ``run.json`` and the checkpoint, rebuild the model and its dataset.

    Raises
    ------
    CheckpointError
        If the run has no readable checkpoint or the checkpoint does not fit its dataset.
    DatasetError
        If the run's dataset folder is gone.
    """
    root = Path(run_dir)
    info_path = root / RUN_FILE
    if not info_path.is_file():
        raise CheckpointError(f"'{root}' is not a training run: it has no {RUN_FILE}.")
    info = json.loads(info_path.read_text(encoding="utf-8"))
    dataset_dir = Path(info["dataset"])
    if not dataset_dir.is_dir():
        raise DatasetError(f"the dataset of run '{root}' is gone: '{dataset_dir}' does not "
                           "exist.")
    config = TrainConfig.from_dict(info["config"])
    checkpoint = load_checkpoint(root / CHECKPOINT_FILE, model=config.model,
                                 fingerprint=dataset_fingerprint(dataset_dir))
    dataset = read_dataset(dataset_dir, check_files=False)
    torch_device = select_device(device or config.device)
    box = SceneBox.from_dict(info["box"])
    clip = SceneBox.from_dict(info["clip"])
    generator = torch.Generator(device=torch_device)
    state = checkpoint["model_state"]
    if config.model == "grid":
        hull = OccupancyGrid(Lattice.from_dict(state["hull"]["lattice"]),
                             state["hull"]["occupied"])
        model = GridModel(config, hull, pixel_size_nm(dataset) / box.scale_nm, generator,
                          torch_device)
    else:
        specimen = (dataset.specimen or {}).get("name")
        model = NanoNerfModel(config, paper_learning_rate(specimen, config.loss), generator,
                              torch_device)
    try:
        model.load_state_dict(state)
    except (KeyError, RuntimeError, ValueError) as error:
        raise CheckpointError(f"checkpoint of run '{root}' does not fit its model "
                              f"({error}).") from None
    return LoadedRun(root=root, info=info, config=config, dataset=dataset, box=box,
                     clip=clip, model=model, device=torch_device, checkpoint=checkpoint)
