"""The demo's stages: each calls one pipeline's Python API and writes one folder atomically.

A stage's folder appears only when the stage is complete, so a killed demo resumes at the
first missing folder:

* the acquisitions journal every frame and resume by themselves
  (:mod:`semrecon.acquire.journal`: the frames so far wait in ``.NAME.acquiring``);
* preprocessing writes through a staging folder (:func:`semrecon.core.write_dataset`);
* the radiance field trains in ``.NAME.partial`` with checkpoints, continues from the last
  one, is evaluated there and then renamed into place;
* the EPI run and its cube check are written to ``.NAME.partial`` and renamed.

No algorithm lives here: the settings come from the :class:`~semrecon.demo.DemoConfig`, the
work from :mod:`semrecon.acquire`, :mod:`semrecon.preprocess`, :mod:`semrecon.nerf`,
:mod:`semrecon.epi` and :mod:`semrecon.metrics`.
"""

from __future__ import annotations

import json
import os
import shutil
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from semrecon.core.atomic import atomic_write_json
from semrecon.core.dataset import DATASET_FILE
from semrecon.core.errors import SemreconError
from semrecon.demo.config import DemoConfig

__all__ = ["CUBE_CHECK_FILE", "STAGES", "Stage", "partial_folder"]

#: ``semrecon measure RUN --cube --json`` output, saved in the EPI run (the report reads it).
CUBE_CHECK_FILE = "cube_check.json"


@dataclass(frozen=True)
class Stage:
    """One step of the demo.

    Attributes
    ----------
    folder : str
        Its folder, relative to the demo folder.
    done_file : str
        The file (relative to ``folder``) whose presence means the stage is complete.
    describe : callable
        ``config → str``: what the stage does, with its sizes, for the progress line.
    run : callable
        ``(config, demo folder) → None``: does the work and writes ``folder``.
    """

    folder: str
    done_file: str
    describe: Callable[[DemoConfig], str]
    run: Callable[[DemoConfig, Path], None]

    def is_done(self, root: Path) -> bool:
        return (root / self.folder / self.done_file).is_file()


def partial_folder(folder: Path) -> Path:
    """Where a stage builds ``folder`` before renaming it into place."""
    return folder.with_name(f".{folder.name}.partial")


def _size(size) -> str:
    return f"{size[0]}×{size[1]} px"


# ------------------------------------------------------------------- the cantilever

CANTILEVER_ACQUIRED = "cantilever/1-acquisition"
CANTILEVER_PREPROCESSED = "cantilever/2-preprocessed"
CANTILEVER_FIELD = "cantilever/3-radiance-field"


def _acquire_cantilever(config: DemoConfig, root: Path) -> None:
    from semrecon.acquire import AcquireConfig, acquire

    views = config.rotation_views
    acquire(AcquireConfig(out=root / CANTILEVER_ACQUIRED, series="rotation", count=views,
                          step_deg=config.rotation_span_deg / views,
                          train_views=config.rotation_train_views, size=config.rotation_size,
                          frames=config.rotation_frames, calibrate=config.calibrate,
                          seed=config.seed))


def _describe_cantilever(config: DemoConfig) -> str:
    calibration = ("calibrates J, f and X0 against the SEM, then" if config.calibrate
                   else "(nominal J, f and X0, no calibration)")
    return (f"the nanorobot {calibration} turns the AFM cantilever through "
            f"{config.rotation_span_deg:g}° in {config.rotation_views} steps, keeping its tip "
            f"in view ({_size(config.rotation_size)}, {config.rotation_frames} fast-scan "
            "frames averaged per image)")


def _preprocess_cantilever(config: DemoConfig, root: Path) -> None:
    from semrecon.preprocess.pipeline import PreprocessConfig, preprocess_dataset

    # The paper's chain (NLM, the anchor located again after denoising, Canny masks,
    # nulling). The anchor is located on the cantilever's model at each feedback pose:
    # 0.17 px RMS from the truth on this series, against 0.39 px for the tip's corner
    # tracked from view to view (docs/preprocessing.md).
    preprocess_dataset(root / CANTILEVER_ACQUIRED, root / CANTILEVER_PREPROCESSED,
                       PreprocessConfig(locate="model"))


def _train_and_evaluate(config: DemoConfig, root: Path) -> None:
    from semrecon.nerf import EvalConfig, TrainConfig, evaluate_run, train_run

    final = root / CANTILEVER_FIELD
    # Trained runs are renamed into place before the evaluation, so that what the evaluation
    # records (its metrics name the run's folder) is the final path; a demo killed during
    # the evaluation finds the trained run in place and evaluates it again.
    if _run_status(final) != "done":
        partial = partial_folder(final)
        resume = (partial / "checkpoint.pt").is_file()
        if partial.exists() and not resume:
            shutil.rmtree(partial)  # killed before its first checkpoint: nothing to keep
        train = TrainConfig(model="grid", minutes=config.train_minutes,
                            iters=config.train_iters, seed=config.seed)
        if not (resume and _run_status(partial) == "done"):
            train_run(root / CANTILEVER_PREPROCESSED, partial, train, resume=resume)
        if final.exists():
            shutil.rmtree(final)  # not a finished run (no run.json saying done)
        os.replace(partial, final)
    evaluate_run(final, EvalConfig(max_views=config.eval_views,
                                   pictures=min(4, config.eval_views),
                                   orbit=config.orbit_views))


def _run_status(run: Path) -> str | None:
    try:
        return json.loads((run / "run.json").read_text(encoding="utf-8")).get("status")
    except (OSError, ValueError):
        return None


def _describe_training(config: DemoConfig) -> str:
    budget = (f"{config.train_iters} iterations" if config.train_iters is not None
              else f"{config.train_minutes:g} min")
    return (f"a grid radiance field trains on {config.rotation_train_views} views for "
            f"{budget}, then renders the {config.eval_views} held-out views it is scored on, "
            f"{config.orbit_views} novel views round the orbit and its mesh")


# ------------------------------------------------------------------- the micro-cube

CUBE_ACQUIRED = "cube/1-acquisition"
CUBE_EPI = "cube/2-epi"


def _acquire_cube(config: DemoConfig, root: Path) -> None:
    from semrecon.acquire import AcquireConfig, acquire

    acquire(AcquireConfig(out=root / CUBE_ACQUIRED, series="linear", count=config.linear_count,
                          size=config.linear_size, pixel_size_nm=config.linear_pixel_size_nm,
                          step_um=config.linear_step_um, frames=config.linear_frames,
                          seed=config.seed))


def _describe_cube(config: DemoConfig) -> str:
    return (f"the nanorobot steps Ding's multihole micro-cube along a line, "
            f"{config.linear_count} images {config.linear_step_um:g} µm apart "
            f"({_size(config.linear_size)} at "
            f"{config.linear_pixel_size_nm:g} nm/px, {config.linear_frames} frames averaged)")


def _epi_and_cube_check(config: DemoConfig, root: Path) -> None:
    from semrecon.core.images import read_image
    from semrecon.epi import EpiConfig, load_linear_series, reconstruct_linear_series, write_run
    from semrecon.metrics.measure import measure_cube

    series = load_linear_series(root / CUBE_ACQUIRED)
    result = reconstruct_linear_series(series, EpiConfig(method=config.epi_method))
    final = root / CUBE_EPI
    partial = partial_folder(final)
    write_run(result, partial, overwrite=True)
    specimen = (series.dataset.specimen or {}) if series.dataset is not None else {}
    edge_um = (specimen.get("parameters") or {}).get("edge_um")
    # What `semrecon measure RUN --cube --json` reads and prints, from the files just written.
    try:
        cube = measure_cube(np.load(partial / "depth_nm.npy"), series.camera,
                            pose=series.reference_pose,
                            true_edge_nm=None if edge_um is None else 1000.0 * edge_um,
                            image=read_image(partial / "reference.png"))
        payload = {"vertices_um": {k: (v / 1000).tolist() for k, v in cube.vertices_nm.items()},
                   "pixels_uv": {k: v.tolist() for k, v in cube.pixels_uv.items()},
                   "lengths_um": {k: v / 1000 for k, v in cube.lengths_nm.items()},
                   "errors": cube.errors, "details": cube.details,
                   "true_edge_um": edge_um}
    except SemreconError as error:
        payload = {"failed": str(error), "true_edge_um": edge_um}
    atomic_write_json(partial / CUBE_CHECK_FILE, payload)
    os.replace(partial, final)


def _describe_epi(config: DemoConfig) -> str:
    return (f"EPI depth of the middle view by {config.epi_method} over all "
            f"{config.linear_count} views, its point cloud and mesh, and Ding's cube check "
            f"(nine edges against the true 47 µm)")


STAGES: tuple[Stage, ...] = (
    Stage(CANTILEVER_ACQUIRED, DATASET_FILE, _describe_cantilever, _acquire_cantilever),
    Stage(CANTILEVER_PREPROCESSED, DATASET_FILE,
          lambda c: "NLM denoising, the tip located on the cantilever's model in every view, "
                    "Canny background masks "
                    "and background nulling (NanoNeRF Sec. II-B)", _preprocess_cantilever),
    Stage(CANTILEVER_FIELD, "eval/metrics.json", _describe_training, _train_and_evaluate),
    Stage(CUBE_ACQUIRED, DATASET_FILE, _describe_cube, _acquire_cube),
    Stage(CUBE_EPI, CUBE_CHECK_FILE, _describe_epi, _epi_and_cube_check),
)
