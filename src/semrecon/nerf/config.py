"""The one configuration of a radiance-field training run (``semrecon train`` is built from it)."""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields
from typing import Literal

from semrecon.core.config import option
from semrecon.core.errors import ConfigError

__all__ = ["EvalConfig", "TrainConfig", "paper_learning_rate", "parse_frames", "parse_region"]


def parse_region(text: str) -> tuple[int, int, int, int]:
    """``"U0,V0,WIDTH,HEIGHT"`` (pixels) → a tuple of four ints."""
    try:
        values = tuple(int(v) for v in text.replace("x", ",").split(","))
    except ValueError:
        values = ()
    if len(values) != 4:
        raise ConfigError(f"region must look like U0,V0,WIDTH,HEIGHT in pixels, got {text!r}.")
    return values  # type: ignore[return-value]


def parse_frames(text: str) -> tuple[int, ...]:
    """``"3"`` or ``"3,10,17"`` → frame indices."""
    try:
        return tuple(int(v) for v in text.split(",") if v.strip())
    except ValueError:
        raise ConfigError(f"frames must be comma-separated indices, got {text!r}.") from None


def paper_learning_rate(specimen: str | None, loss: str) -> float:
    """NanoNeRF Sec. IV-B: 5e-4 for the nanotube; 5e-5 (L1) or 5e-7 (MSE) for the cantilever.

    Any other specimen gets the nanotube's 5e-4 (NeRF's own default).
    """
    if specimen == "cantilever":
        return 5e-5 if loss == "l1" else 5e-7
    return 5e-4


@dataclass(frozen=True)
class TrainConfig:
    """Settings of ``semrecon train``; grid-only settings are ignored by ``nanonerf``."""

    model: Literal["grid", "nanonerf"] = option(
        "grid", "radiance field: 'grid' (fast CPU default) or 'nanonerf' (the paper's MLP)")
    minutes: float | None = option(None, "training time budget in minutes (default 10 when "
                                   "--iters is not given)")
    iters: int | None = option(None, "number of training iterations (deterministic given the "
                               "seed; overrides --minutes)")
    loss: Literal["mse", "l1"] | None = option(
        None, "photometric loss (NanoNeRF Table I: L1 or MSE; default: grid l1, which scored "
        "higher than MSE on both benchmark scenes, nanonerf mse, as the paper trained it)")
    seed: int = option(0, "random seed (ray order, jitter, initialisation)")
    batch_rays: int | None = option(None, "rays per iteration (default: grid 4096, nanonerf "
                                    "1024 as in the paper)")
    lr: float | None = option(None, "learning rate (default: grid 0.1 for the voxels; "
                              "nanonerf the paper's 5e-4, or 5e-5 / 5e-7 for the cantilever)")
    train_every: int = option(6, "without splits in the dataset, train on every N-th view "
                              "(6: 60 of 360 as in the paper)")
    holdout: tuple[int, ...] = option((), "hold out these frames and train on all others, "
                                      "e.g. 3 or 3,10", parse=parse_frames, metavar="I[,J...]")
    region: tuple[int, int, int, int] | None = option(
        None, "train and render only this pixel region U0,V0,WIDTH,HEIGHT of every frame",
        parse=parse_region, metavar="U0,V0,W,H")
    box_margin_px: float = option(8.0, "grow the dataset's bounds_nm by this many pixels on "
                                  "every side (the poses' calibration errors move the "
                                  "reconstruction against the simulator's exact bounds)")
    device: str = option("auto", "torch device: auto (CUDA when present), cpu or cuda")
    threads: int = option(2, "CPU threads for torch")
    checkpoint_minutes: float = option(2.0, "minutes between checkpoints")
    probe_rays: int = option(4096, "held-out rays whose PSNR is logged during training "
                             "(0: none)")
    probe_seconds: float = option(20.0, "training seconds between held-out probes")
    # --- grid model -------------------------------------------------------------------
    voxel_px: float = option(1.0, "grid: finest voxel edge in pixels")
    growth_at: tuple[float, ...] = option((0.1, 0.3), "grid: fractions of training at which "
                                          "the voxels halve (coarse to fine: one growth "
                                          "each, so the first voxels are 2^count times "
                                          "the finest)")
    head: Literal["sh", "mlp"] = option("mlp", "grid: view-dependent intensity: features + "
                                        "a small MLP on the beam direction, or degree-2 "
                                        "spherical harmonics per voxel")
    features: int = option(12, "grid: feature channels per voxel for the MLP head (the SH "
                           "head uses 9)")
    hull_margin_px: float = option(3.0, "grid: tolerance of the visual hull around the "
                                   "silhouettes (px)")
    hull_votes: int = option(2, "grid: silhouettes that must exclude a cell to carve it from "
                             "the visual hull (1: the classic hull; 2 survives one mask that "
                             "misses a thin part)")
    init_alpha: float = option(0.9, "grid: initial opacity of one (first, coarsest) voxel "
                               "inside the hull")
    tv_density: float = option(1e-3, "grid: total-variation weight on the density "
                               "(sampled cells)")
    tv_features: float = option(1e-4, "grid: total-variation weight on the features")
    distortion: float = option(1e-4, "grid: weight of the distortion loss (Mip-NeRF 360), "
                               "which gathers each ray's weights into a thin surface; "
                               "distances in pixels")
    mask_weight: float = option(0.1, "grid: weight of the silhouette loss (opacity 1 on the "
                                "masks, 0 off them); 0 turns it off")
    prune_alpha: float = option(1e-3, "grid: cells whose opacity bound falls below this are "
                                "pruned from the occupancy grid at each growth")
    termination: float = option(1e-2, "grid: stop a ray once its transmittance is below "
                                "this (1e-2: a fifth of the trained nanotube's samples "
                                "lay behind it)")
    colour_threshold: float = option(1e-3, "grid: samples whose rendering weight is below "
                                     "this get no intensity and skip the view head (DVGO's "
                                     "fast_color_thres; 1e-3: a third of the trained "
                                     "nanotube's samples, 0.55 % of its rendering weight)")
    anchor_lr: float = option(0.0, "grid: learn a shift (px) of every training view's "
                              "anchor (u0, v0) with the field, at this Adam learning rate "
                              "(px per step, decayed with the voxels'; affine cameras); 0: "
                              "keep the recorded anchors")
    retrack_at: tuple[float, ...] = option((), "grid: fractions of training at which every "
                                           "training view's anchor is re-tracked against the "
                                           "model's rendering (sub-pixel, at most 2 px) and "
                                           "its rays moved; empty: keep the recorded anchors")

    def __post_init__(self) -> None:
        if self.model not in ("grid", "nanonerf"):
            raise ConfigError(f"model must be 'grid' or 'nanonerf', got {self.model!r}.")
        if self.loss is None:  # the model's default, stored resolved (run.json, checkpoints)
            object.__setattr__(self, "loss", "l1" if self.model == "grid" else "mse")
        if self.loss not in ("mse", "l1"):
            raise ConfigError(f"loss must be 'mse' or 'l1', got {self.loss!r}.")
        if self.minutes is not None and not self.minutes > 0:
            raise ConfigError(f"minutes must be positive, got {self.minutes!r}.")
        if self.iters is not None and self.iters < 1:
            raise ConfigError(f"iters must be at least 1, got {self.iters!r}.")
        if self.batch_rays is not None and self.batch_rays < 1:
            raise ConfigError(f"batch_rays must be at least 1, got {self.batch_rays!r}.")
        if self.probe_rays < 0:
            raise ConfigError(f"probe_rays must be 0 or more, got {self.probe_rays!r}.")
        if not self.voxel_px > 0:
            raise ConfigError(f"voxel_px must be positive, got {self.voxel_px!r}.")
        if any(not 0 <= g < 1 for g in self.growth_at) or list(self.growth_at) != sorted(
                self.growth_at):
            raise ConfigError(f"growth_at must be increasing fractions in [0, 1), got "
                              f"{self.growth_at}.")
        if any(not 0 < r < 1 for r in self.retrack_at):
            raise ConfigError(f"retrack_at must be fractions in (0, 1), got {self.retrack_at}.")
        if not self.anchor_lr >= 0:
            raise ConfigError(f"anchor_lr must be 0 or more, got {self.anchor_lr!r}.")
        if self.anchor_lr > 0 and self.retrack_at:
            raise ConfigError("anchor_lr and retrack_at both move the training views' "
                              "anchors; choose one.")
        if self.hull_votes < 1:
            raise ConfigError(f"hull_votes must be at least 1, got {self.hull_votes!r}.")
        if self.box_margin_px < 0:
            raise ConfigError(f"box_margin_px must be 0 or more, got {self.box_margin_px!r}.")
        if not 0 <= self.colour_threshold < 1:
            raise ConfigError(f"colour_threshold must lie in [0, 1), got "
                              f"{self.colour_threshold!r}.")
        if not 0 < self.init_alpha < 1:
            raise ConfigError(f"init_alpha must lie in (0, 1), got {self.init_alpha!r}.")
        if self.device not in ("auto", "cpu", "cuda") and not self.device.startswith("cuda:"):
            raise ConfigError(f"device must be auto, cpu or cuda, got {self.device!r}.")

    @property
    def feature_channels(self) -> int:
        return 9 if self.head == "sh" else self.features

    @property
    def rays_per_batch(self) -> int:
        if self.batch_rays is not None:
            return self.batch_rays
        return 4096 if self.model == "grid" else 1024

    @property
    def budget(self) -> tuple[str, float]:
        """("iters", N) or ("seconds", S)."""
        if self.iters is not None:
            return "iters", float(self.iters)
        return "seconds", 60.0 * (10.0 if self.minutes is None else self.minutes)

    def to_dict(self) -> dict:
        return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self).items()}

    @classmethod
    def from_dict(cls, entry: dict) -> TrainConfig:
        known = {f.name for f in fields(cls)}
        values = {k: tuple(v) if isinstance(v, list) else v for k, v in entry.items()
                  if k in known}
        return cls(**values)


@dataclass(frozen=True)
class EvalConfig:
    """What ``semrecon eval`` computes and draws."""

    max_views: int | None = option(None, "score at most this many held-out views, evenly "
                                   "spread (default: all)")
    pictures: int = option(6, "held-out views drawn beside their images")
    orbit: int = option(36, "novel views per orbit (0: no novel views)")
    tilts_deg: tuple[float, ...] = option((-30.0, 30.0), "tilts of the off-axis orbits "
                                          "(degrees)")
    mesh: bool = option(True, "extract the density as a mesh and compare it with the truth")
    mesh_voxel_px: float = option(1.0, "density sampling for marching cubes (pixels)")
    tau_um: float = option(1.0, "F-score threshold (µm)")
    align_px: float = option(2.0, "also score each held-out view with its anchor re-tracked "
                             "against the model's render, by up to this many pixels (0: "
                             "only the recorded anchors)")
    region: tuple[int, int, int, int] | None = option(
        None, "score, draw and compare geometry in this pixel region U0,V0,WIDTH,HEIGHT of "
        "the frames instead of the training region (e.g. the paper's 300×300 of a field "
        "trained on whole frames)", parse=parse_region, metavar="U0,V0,W,H")
