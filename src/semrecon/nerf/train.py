"""The training loop: time or iteration budget, held-out probes, checkpoints, exact resume.

``train_run(dataset_dir, run_dir, config)`` writes into ``run_dir``:

* ``run.json`` — the configuration, the dataset (path and SHA-256 of its ``dataset.json``),
  the split, the scene box, the device and, at the end, the totals;
* ``checkpoint.pt`` — written atomically every ``checkpoint_minutes`` and at the end;
* ``history.json`` — the training curve (loss, batch PSNR) and the held-out probe PSNR over
  training time.

Training is deterministic given the seed: rays, jitter and the TV cells come from one
``torch.Generator`` whose state is checkpointed with the model and its optimisers, so a run
killed at any moment and resumed from its last checkpoint repeats exactly the steps it lost.
Only training steps count towards the time budget and the curves' time axis; probes and
checkpoints do not.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from semrecon.core.atomic import atomic_write_json
from semrecon.core.dataset import read_dataset
from semrecon.core.errors import CheckpointError, ConfigError
from semrecon.core.progress import progress
from semrecon.core.records import AffineCamera
from semrecon.metrics.image import psnr_from_mse
from semrecon.nerf.checkpoint import (
    CHECKPOINT_FILE,
    dataset_fingerprint,
    load_checkpoint,
    save_checkpoint,
)
from semrecon.nerf.config import TrainConfig, paper_learning_rate
from semrecon.nerf.data import TrainingScene, prepare_scene
from semrecon.nerf.grid_model import GridModel
from semrecon.nerf.model import RadianceModel, RayBatch
from semrecon.nerf.nanonerf import NanoNerfModel
from semrecon.nerf.retrack import anchor_axes_scene, apply_shifts, retrack_training_views

__all__ = ["RUN_FILE", "TrainResult", "build_model", "render_batch", "select_device",
           "train_run"]

RUN_FILE = "run.json"
HISTORY_FILE = "history.json"
#: Training seconds between two points of the logged training curve.
LOG_SECONDS = 2.0


def select_device(name: str) -> torch.device:
    """``auto`` → CUDA when present, else the CPU."""
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name.startswith("cuda") and not torch.cuda.is_available():
        raise ConfigError(f"device {name!r} was asked for but CUDA is not available.")
    return torch.device(name)


def build_model(config: TrainConfig, scene: TrainingScene, dataset, generator,
                device) -> RadianceModel:
    """The model named by ``config.model``, freshly initialised."""
    if config.model == "grid":
        axes = None
        if config.anchor_lr > 0:
            if not isinstance(dataset.camera, AffineCamera):
                raise ConfigError("anchor_lr needs an affine camera (a central camera's "
                                  f"anchor is not a free translation); {dataset.root} has a "
                                  f"{type(dataset.camera).__name__}.")
            axes = torch.as_tensor(np.stack([
                anchor_axes_scene(dataset, index, scene.box.scale_nm)
                for index, _, _ in scene.frame_rows]), dtype=torch.float32)
        return GridModel(config, scene.hull, scene.pixel_scene, generator, device,
                         intensity_init=scene.foreground_mean, anchor_axes=axes)
    specimen = (dataset.specimen or {}).get("name")
    learning_rate = config.lr if config.lr is not None else paper_learning_rate(
        specimen, config.loss)
    return NanoNerfModel(config, learning_rate, generator, device)


def render_batch(model: RadianceModel, batch: RayBatch, device, chunk: int = 16384
                 ) -> dict[str, torch.Tensor]:
    """Render rays in chunks (no gradients); results on the CPU."""
    outputs: dict[str, list[torch.Tensor]] = {"intensity": [], "depth": [], "opacity": []}
    for start in range(0, len(batch), chunk):
        result = model.render(batch.slice(start, start + chunk).to(device))
        for key in outputs:
            outputs[key].append(result[key].cpu())
    return {k: torch.cat(v) if v else torch.zeros(0) for k, v in outputs.items()}


@dataclass
class TrainResult:
    """What a finished (or interrupted) training run reports."""

    run_dir: Path
    iterations: int
    train_seconds: float
    history: dict = field(default_factory=dict)

    @property
    def probe(self) -> list[dict]:
        return self.history.get("probe", [])


def _probe_psnr(model, scene: TrainingScene, device) -> float | None:
    if len(scene.probe) == 0:
        return None
    result = render_batch(model, scene.probe, device)
    mse = float((result["intensity"] - scene.probe.targets).square().mean())
    return psnr_from_mse(mse)


def _check_run_dir(run_dir: Path, resume: bool) -> None:
    checkpoint = run_dir / CHECKPOINT_FILE
    if resume and not checkpoint.is_file():
        raise CheckpointError(f"cannot resume: '{run_dir}' holds no {CHECKPOINT_FILE}.")
    if not resume and run_dir.exists() and any(run_dir.iterdir()):
        raise ConfigError(f"run folder '{run_dir}' already exists and is not empty; pass "
                          "--resume to continue it or choose another --out.")


def train_run(dataset_dir: str | os.PathLike, run_dir: str | os.PathLike,
              config: TrainConfig, *, resume: bool = False,
              stop_after_iterations: int | None = None) -> TrainResult:
    """Train a radiance field on a dataset folder (see the module notes).

    Parameters
    ----------
    dataset_dir : path-like
        A dataset folder (rotation or tilt series).
    run_dir : path-like
        Where the run is written; must be new or empty unless ``resume``.
    config : TrainConfig
        On resume, the stored configuration is used and ``config`` may only extend the
        budget (``minutes`` / ``iters``).
    resume : bool
        Continue from ``run_dir/checkpoint.pt``.
    stop_after_iterations : int, optional
        Stop (with a checkpoint) after this many iterations of *this call*, as if killed —
        for tests of the resume path.
    """
    dataset_dir = Path(dataset_dir).resolve()
    run_dir = Path(run_dir)
    _check_run_dir(run_dir, resume)
    fingerprint = dataset_fingerprint(dataset_dir)
    checkpoint = None
    if resume:
        checkpoint = load_checkpoint(run_dir / CHECKPOINT_FILE, fingerprint=fingerprint)
        stored = TrainConfig.from_dict(checkpoint["config"])
        config = TrainConfig.from_dict({**stored.to_dict(), "minutes": config.minutes
                                        if config.minutes is not None else stored.minutes,
                                        "iters": config.iters if config.iters is not None
                                        else stored.iters})
    dataset = read_dataset(dataset_dir)
    device = select_device(config.device)
    if device.type == "cpu":
        torch.set_num_threads(config.threads)
    scene = prepare_scene(dataset, config, seed=config.seed)
    generator = torch.Generator(device=device)
    generator.manual_seed(config.seed)
    model = build_model(config, scene, dataset, generator, device)
    rays = scene.rays.to(device)
    if len(rays) == 0:
        raise ConfigError(f"dataset '{dataset_dir}' gives no training ray.")
    iteration, elapsed = 0, 0.0
    history: dict = {"train": [], "probe": []}
    anchor_shifts: dict = {}  # frame -> [du, dv] px from re-tracking (grid only)
    if checkpoint is not None:
        if checkpoint["model"] != config.model:
            raise CheckpointError(f"checkpoint holds a {checkpoint['model']!r} model but the "
                                  f"run trains {config.model!r}.")
        try:
            model.load_state_dict(checkpoint["model_state"])
        except (KeyError, RuntimeError, ValueError) as error:
            raise CheckpointError(f"checkpoint '{run_dir / CHECKPOINT_FILE}' does not fit "
                                  f"this model ({error}).") from None
        generator.set_state(checkpoint["rng_state"])
        iteration, elapsed = int(checkpoint["iteration"]), float(checkpoint["elapsed_s"])
        history = checkpoint.get("history", history)
        anchor_shifts = {int(k): v for k, v in checkpoint.get("anchor_shifts", {}).items()}
        apply_shifts(scene, dataset, rays, anchor_shifts)
    run_dir.mkdir(parents=True, exist_ok=True)
    run_info = {
        "format": "semrecon-nerf-run", "version": 1, "model": config.model,
        "dataset": str(dataset_dir), "dataset_sha256": fingerprint,
        "config": config.to_dict(), "box": scene.box.to_dict(), "clip": scene.clip.to_dict(),
        "train_frames": scene.train_frames, "test_frames": scene.test_frames,
        "training_rays": len(rays), "silhouettes": scene.silhouettes_used,
        "device": str(device), "status": "training",
    }
    atomic_write_json(run_dir / RUN_FILE, run_info)

    def save() -> None:
        save_checkpoint(run_dir / CHECKPOINT_FILE, {
            "model": config.model, "config": config.to_dict(), "dataset_sha256": fingerprint,
            "iteration": iteration, "elapsed_s": elapsed, "rng_state": generator.get_state(),
            "model_state": model.state_dict(), "history": history,
            "anchor_shifts": anchor_shifts,
        })
        atomic_write_json(run_dir / HISTORY_FILE, history)

    kind, budget = config.budget
    batch_size = config.rays_per_batch
    last_checkpoint = time.perf_counter()
    last_log = elapsed
    next_probe = (history["probe"][-1]["time_s"] + config.probe_seconds
                  if history["probe"] else 0.0)
    done = (iteration >= budget) if kind == "iters" else (elapsed >= budget)
    bar = progress(total=int(budget) if kind == "iters" else round(budget),
                   desc=f"train {config.model}", unit="it" if kind == "iters" else "s",
                   initial=iteration if kind == "iters" else int(elapsed))
    calls = 0
    window: list[float] = []
    try:
        while not done:
            if elapsed >= next_probe:
                value = _probe_psnr(model, scene, device)
                if value is not None:
                    history["probe"].append({"iteration": iteration, "time_s": elapsed,
                                             "psnr": value})
                next_probe = elapsed + config.probe_seconds
            fraction = iteration / budget if kind == "iters" else elapsed / budget
            if config.model == "grid" and len(history.setdefault("retrack", [])) < sum(
                    fraction >= r for r in config.retrack_at):
                # Part of training: its time counts towards the budget.
                started = time.perf_counter()
                rms = retrack_training_views(model, scene, dataset, rays, anchor_shifts, device)
                elapsed += time.perf_counter() - started
                history["retrack"].append({"iteration": iteration, "time_s": elapsed,
                                           "shift_px_rms": rms})
            started = time.perf_counter()
            pick = torch.randint(len(rays), (batch_size,), generator=generator, device=device)
            batch = rays.index(pick)
            stats = model.train_step(batch, min(fraction, 1.0))
            spent = time.perf_counter() - started
            elapsed += spent
            iteration += 1
            calls += 1
            window.append(stats["mse"])
            if elapsed - last_log >= LOG_SECONDS or iteration == 1:
                mse = float(np.mean(window))
                history["train"].append({"iteration": iteration, "time_s": elapsed,
                                         "loss": stats["loss"], "psnr": psnr_from_mse(mse)})
                bar.set_postfix(loss=f"{stats['loss']:.4g}", psnr=f"{psnr_from_mse(mse):.2f}")
                window = []
                last_log = elapsed
            bar.update(1 if kind == "iters" else int(elapsed) - bar.n)
            done = (iteration >= budget) if kind == "iters" else (elapsed >= budget)
            if time.perf_counter() - last_checkpoint >= 60.0 * config.checkpoint_minutes:
                save()
                last_checkpoint = time.perf_counter()
            if stop_after_iterations is not None and calls >= stop_after_iterations:
                break
    except KeyboardInterrupt:
        save()
        raise
    finally:
        bar.close()
    if done:
        value = _probe_psnr(model, scene, device)
        if value is not None:
            history["probe"].append({"iteration": iteration, "time_s": elapsed, "psnr": value})
    save()
    learnt = model.anchor_shifts_px() if config.model == "grid" else None
    if learnt is not None:  # the anchor refinement's shifts, px, per training frame
        learnt = learnt.detach().cpu().numpy()
        anchor_shifts = {index: learnt[position].tolist()
                         for position, (index, _, _) in enumerate(scene.frame_rows)}
    run_info.update(status="done" if done else "interrupted", iterations=iteration,
                    train_seconds=elapsed,
                    anchor_shifts_px={str(k): v for k, v in sorted(anchor_shifts.items())})
    atomic_write_json(run_dir / RUN_FILE, run_info)
    return TrainResult(run_dir=run_dir, iterations=iteration, train_seconds=elapsed,
                       history=history)
