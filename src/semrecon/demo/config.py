"""The one configuration of ``semrecon demo``, with its presets.

Every size that decides the demo's run time — views, image sizes, fast-scan frames, training
minutes, the EPI frame count — is a field. A field left at ``None`` takes the value of the
chosen preset (:data:`PRESETS`): ``full`` fits the 10-minute budget on a 2-core machine,
``quick`` the 2-minute one at lower resolution, ``tiny`` is a seconds-long smoke run at toy
sizes for the tests (its numbers mean nothing). :meth:`DemoConfig.resolved` fills them in.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from semrecon.core.config import option, parse_size
from semrecon.core.errors import ConfigError

__all__ = ["PRESETS", "DemoConfig"]

#: Preset values of the fields that default to ``None``. ``full`` and ``quick`` were sized by
#: runs under the CPU lock on the 2-core machine (their wall times: README and
#: docs/walkthrough.md). Their rotation steps (5°) stay below the 5.72° the positioners
#: follow in one move; larger ones are taken in several control steps
#: (:func:`semrecon.acquire.insitu.step_to_angle`).
#:
#: The micro-cube: depth from a linear path is weak at low magnification — a 47 µm step at
#: 26.2 mm from the scan pivot changes the trace displacement over the whole path by
#: D·ΔZ/Z = 0.18 % of D (physics.md §4), so only a long path in pixels (D = count · step /
#: pixel) with many views measures it. ``full`` is Ding's own series (130 views, 0.5 µm,
#: 640×480 at 397 nm/px: D = 164 px); a frame there costs about as much as a 320×240 one,
#: since the cube's edges, holes and shadow dominate the render. ``quick`` sees Ding's
#: 254 × 190 µm field at half his resolution (794 nm/px) and steps 1 µm, which keeps his
#: 1.26 px of disparity per view (the EPI lines have his slope) over fewer views.
PRESETS: dict[str, dict[str, Any]] = {
    "full": {
        "rotation_views": 72, "rotation_span_deg": 360.0, "rotation_train_views": 36,
        "rotation_size": (320, 240), "rotation_frames": 20, "calibrate": True,
        "train_minutes": 2.5, "train_iters": None, "eval_views": 8, "orbit_views": 12,
        "linear_count": 130, "linear_size": (640, 480), "linear_pixel_size_nm": 397.0,
        "linear_step_um": 0.5, "linear_frames": 20,
    },
    "quick": {
        "rotation_views": 64, "rotation_span_deg": 360.0, "rotation_train_views": 32,
        "rotation_size": (160, 120), "rotation_frames": 8, "calibrate": False,
        "train_minutes": 0.4, "train_iters": None, "eval_views": 4, "orbit_views": 6,
        "linear_count": 56, "linear_size": (320, 240), "linear_pixel_size_nm": 794.0,
        "linear_step_um": 1.0, "linear_frames": 20,
    },
    "tiny": {
        "rotation_views": 6, "rotation_span_deg": 30.0, "rotation_train_views": 3,
        "rotation_size": (96, 72), "rotation_frames": 2, "calibrate": False,
        "train_minutes": None, "train_iters": 15, "eval_views": 1, "orbit_views": 2,
        "linear_count": 9, "linear_size": (96, 72), "linear_pixel_size_nm": 1588.0,
        "linear_step_um": 2.0, "linear_frames": 2,
    },
}


@dataclass(frozen=True)
class DemoConfig:
    """``semrecon demo``: both papers' pipelines on the virtual SEM and nanorobot, one report."""

    out: Path = option(Path("semrecon-demo"), "folder the demo writes (created; an "  # noqa: RUF009
                       "interrupted demo resumes there)", metavar="DIR")
    preset: Literal["full", "quick", "tiny"] = option(
        "full", "sizes: full (≤ 10 min on 2 cores), quick (≤ 2 min, lower resolution) or "
        "tiny (seconds, toy sizes for tests; its numbers mean nothing)")
    overwrite: bool = option(False, "replace an existing demo folder instead of resuming it")
    seed: int = option(0, "seed of every simulated noise source and of the training")
    # ---- the cantilever: 360° in-situ rotation → radiance field (NanoNeRF)
    rotation_views: int | None = option(
        None, "views over 360° of the cantilever rotation (NanoNeRF: 360); default: the "
        "preset's")
    rotation_span_deg: float | None = option(
        None, "the turn the views are spread over (degrees; 360 but in the tiny preset)")
    rotation_train_views: int | None = option(
        None, "of those, views the radiance field trains on, evenly spread; the rest are "
        "held out (NanoNeRF: 60 of 360)")
    rotation_size: tuple[int, int] | None = option(
        None, "rotation image size WIDTHxHEIGHT (px) at the paper's J (199 nm/px): a "
        "smaller image sees less of the cantilever around its tip (640x480: 127 × 95 µm)",
        parse=parse_size, metavar="WxH")
    rotation_frames: int | None = option(
        None, "fast-scan frames averaged into each rotation image (NanoNeRF: 20)")
    calibrate: bool | None = option(
        None, "calibrate J, the rotation axis f and X0 against the SEM before turning "
        "(NanoNeRF Sec. III-A); off, the robot uses the nominal values")
    train_minutes: float | None = option(
        None, "training time of the grid radiance field (minutes)")
    train_iters: int | None = option(
        None, "train for this many iterations instead of a time budget (deterministic)")
    eval_views: int | None = option(
        None, "held-out views scored against their images and the noise-free truth")
    orbit_views: int | None = option(
        None, "novel views rendered round the orbit (turntable)")
    # ---- the micro-cube: linear path → EPI depth (Ding et al.)
    linear_count: int | None = option(
        None, "images along the linear path of the micro-cube (Ding: 130)")
    linear_step_um: float | None = option(
        None, "stage step between the linear-series images (µm; Ding: 0.5)")
    linear_size: tuple[int, int] | None = option(
        None, "linear-series image size WIDTHxHEIGHT (px; Ding: 640x480)", parse=parse_size,
        metavar="WxH")
    linear_pixel_size_nm: float | None = option(
        None, "linear-series pixel size on the reference plane (nm; Ding at 500×: 397)")
    linear_frames: int | None = option(
        None, "fast-scan frames averaged into each linear-series image")
    epi_method: Literal["trace_fit", "ding", "structure_tensor"] = option(
        "trace_fit", "EPI disparity estimator: trace_fit (most precise), ding (the paper's) "
        "or structure_tensor")

    def __post_init__(self) -> None:
        if self.preset not in PRESETS:
            raise ConfigError(f"preset must be one of {tuple(PRESETS)}, got {self.preset!r}.")
        if self.epi_method not in ("trace_fit", "ding", "structure_tensor"):
            raise ConfigError(f"epi_method must be trace_fit, ding or structure_tensor, got "
                              f"{self.epi_method!r}.")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ConfigError(f"seed must be a non-negative integer, got {self.seed!r}.")
        for name in ("rotation_views", "rotation_train_views", "rotation_frames", "train_iters",
                     "eval_views", "orbit_views", "linear_count", "linear_frames"):
            value = getattr(self, name)
            if value is not None and (isinstance(value, bool) or not isinstance(value, int)
                                      or value < 1):
                raise ConfigError(f"{name} must be a positive integer, got {value!r}.")
        for name in ("linear_pixel_size_nm", "linear_step_um"):
            value = getattr(self, name)
            if value is not None and (isinstance(value, bool) or not math.isfinite(value)
                                      or not value > 0):
                raise ConfigError(f"{name} must be a positive number, got {value!r}.")
        if self.train_minutes is not None and not self.train_minutes > 0:
            raise ConfigError(f"train_minutes must be positive, got {self.train_minutes!r}.")
        resolved = self._values()
        views, train = resolved["rotation_views"], resolved["rotation_train_views"]
        if views < 2:
            raise ConfigError(f"rotation_views must be at least 2 (one to train on, one to "
                              f"hold out), got {views}.")
        if not 1 <= train < views:
            raise ConfigError(f"rotation_train_views must lie between 1 and rotation_views − 1 "
                              f"({views - 1}), got {train}.")
        span = resolved["rotation_span_deg"]
        if not 0 < span <= 360:
            raise ConfigError(f"rotation_span_deg must lie in (0, 360], got {span!r}.")
        if resolved["linear_count"] < 3:
            raise ConfigError(f"linear_count must be at least 3 (EPI lines need views on "
                              f"both sides of the reference), got {resolved['linear_count']}.")

    def _values(self) -> dict[str, Any]:
        preset = PRESETS[self.preset]
        values = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        for name, value in preset.items():
            if values[name] is None:
                values[name] = value
        if self.train_iters is not None:  # an iteration budget replaces the preset's minutes
            values["train_minutes"] = None
        elif self.train_minutes is not None:
            values["train_iters"] = None
        return values

    def resolved(self) -> DemoConfig:
        """This config with every ``None`` field set to the preset's value."""
        return DemoConfig(**self._values())

    def settings(self) -> dict[str, Any]:
        """The resolved settings that decide the demo's results (what a resume must match)."""
        values = self._values()
        return {name: list(value) if isinstance(value, tuple) else value
                for name, value in values.items() if name not in ("out", "overwrite")}
