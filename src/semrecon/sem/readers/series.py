"""SEM files of one stage series → a semrecon dataset (kind ``tilt`` or ``rotation``).

Geometry of an imported stage series (docs/conventions.md, NanoNeRF eq. 5):

* {M} is the microscope stage: **x along the stage tilt axis**, pointing so that a positive
  tilt turns the specimen right-handed about +x; z up, against the beam; y = z × x. (For a
  Zeiss stage tilting "in X" that is ± the stage's X; the stage readings in each frame's
  ``measured`` are kept in the stage's own coordinates, as read.)
* The camera is affine (high magnification) with ``J = diag(1/p, −1/p, 1/p) · R_z(α)``: the
  non-mirrored top view of :meth:`AffineCamera.from_pixel_size` turned so that +x appears at
  α = the tilt axis direction on screen (:func:`camera_for_tilt_axis`). The stored pixels are
  never resampled; the orientation lives in J.
* Tilt series: frame pose = ``rotation_series_pose(T, x̂, T₀)``, T the stage tilt.
  Rotation series (constant tilt T): the rotation stage sits on the tilt cradle, so its axis
  is ``R(x̂, T)·ẑ``; pose = ``rotation_series_pose(R, that axis, T₀)``, R the stage rotation
  (taken as right-handed about the stage's up axis; not verified on real rotation data).
* ``anchor_px`` is the image centre: registering the drifting specimen (a non-eucentric
  stage) is the job of :mod:`semrecon.preprocess`.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np

from semrecon import __version__
from semrecon.core.config import option
from semrecon.core.dataset import write_dataset
from semrecon.core.errors import ConfigError, DatasetError, SemFileError
from semrecon.core.progress import progress
from semrecon.core.records import AffineCamera, Dataset, Frame
from semrecon.geometry.poses import default_t0_nm, rotation_series_pose
from semrecon.geometry.projection import default_anchor_px
from semrecon.geometry.rotations import rotation_about_axis
from semrecon.sem.readers.tiff import SemImage, read_sem_image

__all__ = [
    "ImportConfig",
    "build_sem_dataset",
    "camera_for_tilt_axis",
    "import_sem_files",
    "series_angles",
]

#: Frames whose pixel sizes differ by more than this fraction are not one series.
PIXEL_SIZE_TOLERANCE = 1e-3
#: Readings of the angle that must stay constant (rotation in a tilt series, tilt in a
#: rotation series) may differ by this much (degrees).
CONSTANT_ANGLE_TOLERANCE_DEG = 0.05

TILT_AXIS = np.array([1.0, 0.0, 0.0])


def _finite(value, name: str) -> None:
    if value is not None and not math.isfinite(value):
        raise ConfigError(f"{name} must be a finite number, got {value!r}.")


@dataclass(frozen=True)
class ImportConfig:
    """How to turn SEM files into a dataset; every field overrides what the files say."""

    kind: Literal["tilt", "rotation"] = option(
        "tilt", "series kind: the stage tilts (tilt) or rotates (rotation) between files")
    pixel_size_nm: float | None = option(
        None, "pixel edge on the specimen (nm); needed for files without metadata")
    tilt_deg: tuple[float, ...] | None = option(
        None, "stage tilt of each file, in FILES order (deg)", metavar="DEG")
    tilt_start_deg: float | None = option(
        None, "tilt of the first file (deg), with --tilt-step", flag="--tilt-start",
        metavar="DEG")
    tilt_step_deg: float | None = option(
        None, "tilt increment from one file to the next (deg)", flag="--tilt-step",
        metavar="DEG")
    rotation_deg: tuple[float, ...] | None = option(
        None, "stage rotation of each file, in FILES order (deg)", metavar="DEG")
    rotation_start_deg: float | None = option(
        None, "rotation of the first file (deg), with --rotation-step", flag="--rotation-start",
        metavar="DEG")
    rotation_step_deg: float | None = option(
        None, "rotation increment from one file to the next (deg)", flag="--rotation-step",
        metavar="DEG")
    tilt_axis_deg: float | None = option(
        None, "direction of the positive stage tilt axis in the image, degrees counter-"
        "clockwise from the image's +u (rightward) axis; default: from the metadata",
        metavar="DEG")

    def __post_init__(self) -> None:
        if self.kind not in ("tilt", "rotation"):
            raise ConfigError(f"kind must be 'tilt' or 'rotation', got {self.kind!r}.")
        if self.pixel_size_nm is not None and not (
            math.isfinite(self.pixel_size_nm) and self.pixel_size_nm > 0
        ):
            raise ConfigError(f"pixel_size_nm must be positive, got {self.pixel_size_nm!r}.")
        _finite(self.tilt_axis_deg, "tilt_axis_deg")
        for name in ("tilt", "rotation"):
            values = getattr(self, f"{name}_deg")
            start = getattr(self, f"{name}_start_deg")
            step = getattr(self, f"{name}_step_deg")
            _finite(start, f"--{name}-start")
            _finite(step, f"--{name}-step")
            for value in values or ():
                _finite(value, f"--{name}-deg")
            if values is not None and (start is not None or step is not None):
                raise ConfigError(f"give either --{name}-deg or --{name}-start/--{name}-step, "
                                  "not both.")
            if (start is None) != (step is None):
                raise ConfigError(f"--{name}-start and --{name}-step go together; got only "
                                  f"--{name}-{'start' if step is None else 'step'}.")

    def check_file_count(self, count: int) -> None:
        """Refuse per-file angle lists whose length is not the number of files."""
        for name in ("tilt", "rotation"):
            series_angles(self, name, count)


def series_angles(config: ImportConfig, name: Literal["tilt", "rotation"],
                  count: int) -> tuple[float, ...] | None:
    """The angles the user gave for ``count`` files (``None`` if none were given)."""
    values = getattr(config, f"{name}_deg")
    if values is not None:
        if len(values) != count:
            raise ConfigError(f"--{name}-deg got {len(values)} angles for {count} files; give "
                              "one per file.")
        return tuple(float(v) for v in values)
    start = getattr(config, f"{name}_start_deg")
    if start is None:
        return None
    step = getattr(config, f"{name}_step_deg")
    return tuple(float(start + i * step) for i in range(count))


def camera_for_tilt_axis(pixel_size_nm: float, width: int, height: int,
                         tilt_axis_deg: float) -> AffineCamera:
    """The affine camera whose {M} x axis (the tilt axis) appears at ``tilt_axis_deg``.

    ``J = diag(1/p, −1/p, 1/p) · R_z(α)``: a displacement along +x of {M} moves the image
    point by (cos α, −sin α)/p pixels in (u, v), i.e. at α counter-clockwise from +u on
    screen; y is 90° further round; the beam stays along −z (J keeps z's row).
    """
    alpha = math.radians(tilt_axis_deg)
    turn = np.array([[math.cos(alpha), -math.sin(alpha), 0.0],
                     [math.sin(alpha), math.cos(alpha), 0.0],
                     [0.0, 0.0, 1.0]])
    base = AffineCamera.from_pixel_size(pixel_size_nm, width, height)
    jacobian = base.jacobian_px_per_nm @ turn
    jacobian[np.abs(jacobian) < 1e-15] = 0.0  # exact zeros for multiples of 90°
    return AffineCamera(jacobian, width, height)


def _one_value(images: Sequence[SemImage], values, what: str, tolerance: float,
               wrap: float | None = None) -> float | None:
    """The common value of a per-file reading, or a SemFileError naming two files."""
    known = [(image, v) for image, v in zip(images, values, strict=True) if v is not None]
    if not known:
        return None
    first_image, first = known[0]
    for image, value in known[1:]:
        difference = abs(value - first)
        if wrap is not None:
            difference = min(difference % wrap, -difference % wrap)
        if difference > tolerance:
            raise SemFileError(f"'{image.path}' has {what} {value:g} but '{first_image.path}' "
                               f"has {first:g}; one series needs one {what}.")
    return float(first)


def _pixel_size(images: Sequence[SemImage], config: ImportConfig) -> tuple[float, str]:
    if config.pixel_size_nm is not None:
        return float(config.pixel_size_nm), "command line"
    for image in images:
        if image.pixel_size_nm is None:
            raise SemFileError(f"'{image.path}' records no pixel size; give it with "
                               "--pixel-size-nm.")
    first = images[0]
    for image in images[1:]:
        if abs(image.pixel_size_nm - first.pixel_size_nm) > PIXEL_SIZE_TOLERANCE * (
            first.pixel_size_nm
        ):
            raise SemFileError(
                f"'{image.path}' has {image.pixel_size_nm:g} nm pixels but '{first.path}' has "
                f"{first.pixel_size_nm:g} nm; one series needs one magnification."
            )
    return float(first.pixel_size_nm), "metadata"


def _angles(images: Sequence[SemImage], config: ImportConfig,
            name: Literal["tilt", "rotation"]) -> tuple[list[float], str]:
    given = series_angles(config, name, len(images))
    if given is not None:
        return list(given), "command line"
    values = []
    for image in images:
        value = getattr(image, f"{name}_deg")
        if value is None:
            raise SemFileError(f"'{image.path}' records no stage {name}; give one per file "
                               f"with --{name}-deg or --{name}-start/--{name}-step.")
        values.append(float(value))
    return values, "metadata"


def build_sem_dataset(
    images: Sequence[SemImage], config: ImportConfig | None = None
) -> tuple[Dataset, list[np.ndarray]]:
    """Build the dataset record of one tilt or rotation series (not yet written).

    Parameters
    ----------
    images : sequence of SemImage
        One per file, in the order the angles given in ``config`` refer to.
    config : ImportConfig, optional

    Returns
    -------
    dataset : Dataset
        Frames sorted by the series angle, images named ``images/NNN.png``.
    arrays : list of ndarray
        The frames' float32 images, in the dataset's order.

    Raises
    ------
    SemFileError
        Files of different sizes or pixel sizes, a file without the pixel size or angle the
        series needs, or a reading that must be constant and is not.
    """
    config = config or ImportConfig()
    if not images:
        raise SemFileError("no SEM files were given.")
    first = images[0]
    for image in images[1:]:
        if image.image.shape != first.image.shape:
            raise SemFileError(
                f"'{image.path}' is {image.width}×{image.height} px but '{first.path}' is "
                f"{first.width}×{first.height} px; one series needs one image size."
            )
    pixel_size, pixel_from = _pixel_size(images, config)
    if config.tilt_axis_deg is not None:
        tilt_axis_deg, axis_from = float(config.tilt_axis_deg), "command line"
    else:
        tilt_axis_deg = _one_value(images, [i.tilt_axis_deg for i in images],
                                   "tilt axis direction", 1e-6, wrap=360.0)
        axis_from = "metadata" if first.vendor else "assumed (no metadata)"
    camera = camera_for_tilt_axis(pixel_size, first.width, first.height, tilt_axis_deg)
    t0 = default_t0_nm(camera)

    if config.kind == "tilt":
        angles, angles_from = _angles(images, config, "tilt")
        for image, angle in zip(images, angles, strict=True):
            if not -90.0 <= angle <= 90.0:
                raise SemFileError(f"'{image.path}' has a stage tilt of {angle:g}°; a tilt "
                                   "must lie within −90…90°.")
        _one_value(images, [i.rotation_deg for i in images], "stage rotation",
                   CONSTANT_ANGLE_TOLERANCE_DEG, wrap=360.0)
        axis = TILT_AXIS
    else:
        angles, angles_from = _angles(images, config, "rotation")
        given_tilts = series_angles(config, "tilt", len(images))
        tilts = given_tilts or [i.tilt_deg for i in images]
        tilt = _one_value(images, tilts, "stage tilt", CONSTANT_ANGLE_TOLERANCE_DEG) or 0.0
        axis = rotation_about_axis(TILT_AXIS, math.radians(tilt)) @ np.array([0.0, 0.0, 1.0])

    order = sorted(range(len(images)), key=lambda i: angles[i])
    anchor = default_anchor_px(camera)
    frames, arrays = [], []
    for number, index in enumerate(order):
        image = images[index]
        angle = angles[index]
        frames.append(Frame(
            image=f"images/{number:03d}.png",
            pose=rotation_series_pose(angle, axis, t0),
            pixel_size_nm=pixel_size,
            anchor_px=anchor,
            tilt_deg=angle if config.kind == "tilt" else None,
            angle_deg=angle if config.kind == "rotation" else None,
            magnification=image.magnification,
            working_distance_mm=image.working_distance_mm,
            beam_kv=image.beam_kv,
            detector=image.detector,
            measured=image.stage,
            source_file=str(Path(image.path).resolve()),
            extra={
                "vendor": image.vendor,
                "orientation": image.orientation,
                "acquired_size": None if image.acquired_size is None
                else list(image.acquired_size),
                "notes": list(image.notes),
                "vendor_metadata": image.metadata,
            },
        ))
        arrays.append(image.image)
    notes = list(dict.fromkeys(note for image in images for note in image.notes))
    if config.tilt_axis_deg is not None:  # the command line settles the axis: no guesses
        notes = [note for note in notes if "tilt axis" not in note]
    dataset = Dataset(
        kind=config.kind,
        camera=camera,
        frames=tuple(frames),
        rotation_axis=axis,
        t0_nm=t0,
        metadata={
            "source": "semrecon import",
            "semrecon_version": __version__,
            "vendor": first.vendor,
            "instrument": first.instrument,
            "orientation": first.orientation,
            "tilt_axis_image_deg": tilt_axis_deg,
            "tilt_axis_from": axis_from,
            "pixel_size_from": pixel_from,
            "angles_from": angles_from,
            "notes": notes,
        },
    )
    return dataset, arrays


def import_sem_files(
    paths: Sequence[str | os.PathLike],
    out: str | os.PathLike,
    config: ImportConfig | None = None,
    *,
    overwrite: bool = False,
) -> Dataset:
    """Read SEM files, build their series and write it as a dataset folder.

    The folder is written through a staging folder and renamed into place
    (:func:`semrecon.core.dataset.write_dataset`): any failure leaves nothing behind.

    Parameters
    ----------
    paths : sequence of path-like
        The image files; angles given in ``config`` refer to this order.
    out : path-like
        The dataset folder to create.
    config : ImportConfig, optional
    overwrite : bool
        Replace an existing folder at ``out``.

    Returns
    -------
    Dataset
        The dataset as read back from ``out``.
    """
    config = config or ImportConfig()
    config.check_file_count(len(paths))
    out = Path(out)
    if out.exists() and (not out.is_dir() or any(out.iterdir())) and not overwrite:
        # write_dataset refuses it too, but only after all files have been read
        raise DatasetError(f"output folder '{out}' already exists; choose another or allow "
                           "overwriting (--overwrite).")
    images = [read_sem_image(path)
              for path in progress(paths, desc="reading SEM files", unit="file")]
    dataset, arrays = build_sem_dataset(images, config)
    return write_dataset(dataset, out, images=arrays, overwrite=overwrite)
