"""Settings of an automated acquisition on the virtual bench (``semrecon acquire``).

One config serves both series; options that only one series uses default to ``None`` and
take that series' value (the virtual SEM's own series defaults: the cantilever at the
paper's J for a rotation, Ding's micro-cube at 500× for a linear path).
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np

from semrecon.core.atomic import json_default
from semrecon.core.config import option, parse_size
from semrecon.core.errors import ConfigError
from semrecon.core.units import NM_PER_UM
from semrecon.geometry import PAPER_ROTATION_AXIS, normalize_axis
from semrecon.robot.control import CONTROL_METHODS

__all__ = ["PAPER_CANTILEVER_ANCHOR_NM", "PAPER_NANOTUBE_ANCHOR_NM", "AcquireConfig"]

#: The cantilever anchor's calibrated start position, NanoNeRF Sec. IV-A (nm).
PAPER_CANTILEVER_ANCHOR_NM = (396123.0, 0.0, 214680.0)
#: The nanotube's calibrated initial anchor X₀ in NanoNeRF Sec. IV-A (nm).
PAPER_NANOTUBE_ANCHOR_NM = (214680.0, 0.0, 214680.0)


def _parse_pair(text: str) -> tuple[float, float]:
    parts = text.replace(",", " ").split()
    try:
        u, v = (float(p) for p in parts)
    except ValueError:
        raise ConfigError(f"anchor_px must be two numbers 'U,V' (pixels), got {text!r}.") from None
    return (u, v)


@dataclass(frozen=True)
class AcquireConfig:
    """An automated acquisition: the nanorobot and the virtual SEM → a dataset folder."""

    out: Path | None = option(None, "dataset folder to create; an interrupted "  # noqa: RUF009
                              "acquisition resumes when the same command is run again",
                              metavar="DIR")
    series: Literal["rotation", "linear"] = option(
        "rotation", "rotation: 360° in-situ rotation, affine camera (NanoNeRF); linear: "
        "fixed steps along x, central camera (Ding et al.)")
    specimen: str | None = option(None, "specimen name (default: cantilever for rotation, "
                                  "the micro-cube for linear)")
    specimen_options: tuple[str, ...] = option(
        (), "specimen parameters as NAME=VALUE", metavar="NAME=VALUE")
    size: tuple[int, int] = option((640, 480), "full-frame size WIDTHxHEIGHT (px; the "
                                   "papers' SEMs: 640x480)", parse=parse_size, metavar="WxH")
    frames: int = option(20, "fast-scan frames averaged into each saved image (NanoNeRF: 20)")
    count: int | None = option(None, "images to acquire (default: 360/step-deg for rotation, "
                               "130 for linear)")
    seed: int = option(0, "seed of every simulated noise source")
    overwrite: bool = option(False, "replace an existing dataset folder")
    finish_partial: bool = option(False, "write the frames acquired so far (after a stop) as "
                                  "a dataset instead of continuing")
    # ---- rotation
    step_deg: float = option(1.0, "rotation: rotary step between images (degrees); a step "
                             "the positioners cannot follow in one move is taken in "
                             "several control steps")
    train_views: int | None = option(None, "rotation: frames marked 'train', evenly spread "
                                     "(default: one in six, NanoNeRF's 60 of 360)")
    control: Literal["pid", "feedforward"] = option(
        "feedforward", "rotation: coarse control, the paper's Kalman+PID (eq. 3) or the "
        "calibrated-model feed-forward; fine positioning (eq. 4) follows either")
    tolerance_px: float = option(2.0, "rotation: fine positioning stops within this image "
                                 "error (px; NanoNeRF: 2)")
    control_frames: int = option(2, "rotation: fast-scan frames per reduced-area control scan")
    min_confidence: float = option(0.5, "rotation: stop when the tracking confidence (ZNCC) "
                                   "falls below this")
    tracking_refine: Literal["corner", "affine", "translation", "quadratic"] = option(
        "corner", "rotation: the tracker's sub-pixel step (corner: re-locate a tip apex in "
        "each image; affine/translation: align the template)")
    template_half_px: int = option(
        12, "rotation: half-size of the anchor's square template (px; 12 → 25×25 px, right "
        "for a tip apex; a blunt end like the nanotube's needs more of its outline)")
    anchor_on_axis: bool = option(
        False, "rotation: the anchor lies on the axis of a body turning about itself (the "
        "nanotube): its row comes from the silhouette's midline, its column from the template "
        "during the calibration and from the outline's free end after it")
    calibrate: bool = option(True, "rotation: calibrate J, f and X0 against the SEM first "
                             "(else use the nominal values given here)")
    misalignment_um: float | None = option(
        None, "rotation: distance of the anchor from the rotation axis (µm; default the "
        "paper's calibrated anchor: cantilever [396123, 0, 214680] nm, 451 µm; nanotube "
        "[214680, 0, 214680] nm, 304 µm)")
    axis: tuple[float, float, float] = option(
        tuple(float(c) for c in PAPER_ROTATION_AXIS),
        "rotation: the true rotation axis f of the virtual robot (default the paper's)")
    anchor_px: tuple[float, float] | None = option(
        None, "rotation: where the anchor is in the first image, U,V (px; default the "
        "image centre, where the virtual bench puts it)", parse=_parse_pair, metavar="U,V")
    # ---- linear
    step_um: float = option(0.5, "linear: stage step between images (µm; Ding et al.: 0.5)")
    pixel_size_nm: float | None = option(
        None, "pixel size (nm); rotation: an ideal affine camera instead of the paper's J; "
        "linear: on the reference plane (default 397, Ding at 500×)")
    working_distance_mm: float = option(21.2, "linear: working distance (mm)")
    pivot_offset_mm: float = option(5.0, "linear: scan pivot above the working distance (mm)")
    # ---- positioners (realistic defaults; physics.md §2)
    repeatability_nm: float = option(50.0, "linear positioners' repeatability (nm, 1σ)")
    rotary_repeatability_deg: float = option(1e-3, "rotary positioner's repeatability "
                                             "(degrees, 1σ)")
    sem: Any = option(None, "image formation settings (semrecon.sem.SemSettings)",  # noqa: RUF009
                      cli=False)

    def __post_init__(self) -> None:
        if self.series not in ("rotation", "linear"):
            raise ConfigError(f"series must be 'rotation' or 'linear', got {self.series!r}.")
        if self.tracking_refine not in ("corner", "affine", "translation", "quadratic"):
            raise ConfigError(f"tracking_refine must be corner, affine, translation or "
                              f"quadratic, got {self.tracking_refine!r}.")
        if self.control not in CONTROL_METHODS:
            raise ConfigError(f"control must be one of {CONTROL_METHODS}, got {self.control!r}.")
        for name in ("frames", "control_frames", "template_half_px"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ConfigError(f"{name} must be a positive integer, got {value!r}.")
        if self.count is not None and (not isinstance(self.count, int) or self.count < 1):
            raise ConfigError(f"count must be a positive integer, got {self.count!r}.")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ConfigError(f"seed must be a non-negative integer, got {self.seed!r}.")
        for name in ("step_deg", "step_um", "tolerance_px", "working_distance_mm"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ConfigError(f"{name} must be positive, got {value!r}.")
        for name in ("repeatability_nm", "rotary_repeatability_deg", "pivot_offset_mm"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 0):
                raise ConfigError(f"{name} must be ≥ 0, got {value!r}.")
        if self.misalignment_um is not None and not self.misalignment_um > 0:
            raise ConfigError(f"misalignment_um must be positive, got {self.misalignment_um!r}.")
        if self.pixel_size_nm is not None and not self.pixel_size_nm > 0:
            raise ConfigError(f"pixel_size_nm must be positive, got {self.pixel_size_nm!r}.")
        if not -1.0 <= self.min_confidence <= 1.0:
            raise ConfigError(f"min_confidence must lie in [-1, 1], got {self.min_confidence!r}.")
        normalize_axis(self.axis, name="axis")
        if self.train_views is not None and not 0 <= self.train_views <= self.frame_count:
            raise ConfigError(f"train_views must lie between 0 and the frame count "
                              f"({self.frame_count}), got {self.train_views!r}.")
        if self.sem is not None:
            from semrecon.sem.settings import SemSettings

            if not isinstance(self.sem, SemSettings):
                raise ConfigError(f"sem must be a SemSettings, got {type(self.sem).__name__}.")

    # ------------------------------------------------------------- resolved values

    @property
    def frame_count(self) -> int:
        """Images to acquire."""
        if self.count is not None:
            return self.count
        if self.series == "rotation":
            return max(1, round(360.0 / self.step_deg))
        return 130

    @property
    def train_count(self) -> int:
        """Rotation frames marked 'train' (NanoNeRF: 60 of 360)."""
        if self.train_views is not None:
            return self.train_views
        return max(1, round(self.frame_count / 6))

    @property
    def specimen_name(self) -> str:
        if self.specimen is not None:
            return self.specimen
        if self.series == "rotation":
            return "cantilever"
        from semrecon.sem.series import LinearSeriesConfig

        return LinearSeriesConfig().specimen

    @property
    def sem_settings(self):
        from semrecon.sem.settings import SemSettings

        settings = self.sem if self.sem is not None else SemSettings()
        return dataclasses.replace(settings, frames=self.frames)

    @property
    def anchor0_nm(self) -> np.ndarray:
        """The virtual robot's true X₀ (nm)."""
        from semrecon.robot.kinematics import RobotGeometry

        if self.misalignment_um is None:
            return np.array(PAPER_NANOTUBE_ANCHOR_NM if self.specimen_name == "nanotube"
                            else PAPER_CANTILEVER_ANCHOR_NM)
        return RobotGeometry.with_misalignment(self.misalignment_um * NM_PER_UM,
                                               self.axis).anchor0_nm

    def fingerprint(self) -> dict[str, Any]:
        """What must not change between an interrupted run and its resumption."""
        values = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)
                  if f.name not in ("out", "overwrite", "finish_partial", "sem")}
        values["sem"] = self.sem_settings.to_dict()
        # through JSON and back: the fingerprint compares equal to the journal's copy
        return json.loads(json.dumps(values, default=json_default))

