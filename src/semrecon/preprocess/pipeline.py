"""The preprocessing chain of NanoNeRF Sec. II-B/III-C as one dataset → dataset step.

Order (each optional): frame averaging (frames with ``raw_frames``) → NLM denoising →
anchor tracking or registration *on the denoised images* ("the anchor point was tracked
again after denoising images to align camera posture", Sec. IV-A) → background
segmentation, intersected with a user mask (the paper's manual removal) → background
nulling → cropping (a fixed box, or an anchor-centred box per frame = registration).

The input dataset is never modified: a new folder is written through a staging folder
(:func:`semrecon.core.write_dataset`) with the processed images, ``masks/``, each frame's
updated ``anchor_px`` and camera, the provenance in ``metadata["preprocess"]``, simulated
truth carried over (cropped alike) and ``contact_sheet.png`` (before / after).
"""

from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Literal

import numpy as np

from semrecon import __version__
from semrecon.core.config import option
from semrecon.core.dataset import read_dataset, write_dataset
from semrecon.core.errors import ConfigError, DatasetError
from semrecon.core.images import read_image, read_mask, write_image
from semrecon.core.progress import progress
from semrecon.core.records import AffineCamera, Dataset
from semrecon.geometry import default_anchor_px
from semrecon.preprocess.averaging import average_frames
from semrecon.preprocess.crop import check_crop_box, crop_anchor, crop_camera, crop_image
from semrecon.preprocess.denoise import DENOISE_METHODS, denoise_image, estimate_noise_sigma
from semrecon.preprocess.model_tracking import (
    MODEL_COMPARISONS,
    MODEL_MOTIONS,
    model_specimen,
    render_model_views,
    track_with_model,
)
from semrecon.preprocess.registration import drift_table, register_series, registered_boxes
from semrecon.preprocess.segment import (
    SegmentationError,
    combine_with_user_mask,
    null_background,
    segment_foreground,
)
from semrecon.sem import SemSettings
from semrecon.sem.specimens import SPECIMEN_ALIASES, SPECIMEN_NAMES, parse_overrides
from semrecon.tracking import TrackingConfig

__all__ = ["PreprocessConfig", "PreprocessResult", "preprocess_dataset"]

LOCATE_METHODS = ("template", "circle", "model")
_TRUTH_FIELDS = ("truth_depth", "truth_mask", "truth_normals", "truth_image")


@dataclass(frozen=True)
class PreprocessConfig:
    """Options of :func:`preprocess_dataset` (``semrecon preprocess``, ``semrecon register``)."""

    denoise: Literal["nlm", "nlm_subpixel", "nlm_hsure", "nlm_vst", "nlm_plain", "nlm_opencv",
                     "none"] = option(
        "nlm", "denoising: shape-adaptive NLM on variance-stabilised grey levels (NLM-SAP), "
        "the same with half-pixel candidates (4x the time), the same with SURE also "
        "choosing h (1 or 2 σ; twice the time), the same with "
        "scikit-image's square-patch NLM (about 10x faster), plain NLM with one σ (the "
        "paper's), the OpenCV variant, or none")
    segment: Literal["canny", "threshold", "none"] = option(
        "canny", "background segmentation: the paper's Canny-based one, Otsu, or none")
    mask: Path | None = option(  # noqa: RUF009
        None, "user mask (PNG, white = specimen may be here) for every frame, or a folder with "
        "one PNG per frame named like the images; intersected with the segmentation",
        metavar="FILE")
    null_background: bool = option(True, "set the background to 0 (the paper's nulling)")
    track: bool = option(True, "track the anchor in the denoised frames and set anchor_px")
    anchor: tuple[float, float] | None = option(
        None, "anchor (u, v) in the reference frame (px); default that frame's anchor_px",
        metavar=("U", "V"))
    reference: int | None = option(
        None, "frame the anchor search starts from; default 0 (rotation) or the middle (tilt)",
        metavar="K")
    locate: Literal["template", "circle", "model"] | None = option(
        None, "how the anchor is found: a tracked template, the centre of a round "
        "specimen's outline (pollen, beads), or each frame aligned to a render of the "
        "specimen's untextured model at its pose (model); default: as the input was "
        "registered (`semrecon register`), else model for a rotation series that records "
        "its specimen (simulated, acquired), else template")
    model: str | None = option(
        None, "locate=model: the specimen model, a registered name (`semrecon specimens`); "
        "default: the dataset's own specimen record", metavar="NAME")
    model_options: tuple[str, ...] = option(
        (), "locate=model: the model's parameters as NAME=VALUE (e.g. tip_height_um=15)",
        metavar="NAME=VALUE")
    model_motion: Literal["euclidean", "translation"] = option(
        "euclidean", "locate=model: fit a shift and an in-plane turn (absorbs small pose "
        "errors of a calibrated robot), or the shift alone")
    model_compare: Literal["intensity", "silhouette"] = option(
        "intensity", "locate=model: compare grey levels with the render, or only the "
        "segmented silhouettes (less dependent on the SE model)")
    crop: tuple[int, int, int, int] | None = option(
        None, "crop every frame to this box (px)", metavar=("U0", "V0", "W", "H"))
    follow_anchor: tuple[int, int] | None = option(
        None, "crop a W×H box centred on each frame's anchor (registration)", metavar=("W", "H"))
    segment_sigma_px: float = option(1.5, "smoothing of the Canny detector (px)", metavar="PX")
    closing_radius_px: int = option(2, "closing radius that bridges edge gaps (px)",
                                    metavar="PX")
    overwrite: bool = option(False, "replace an existing output folder")

    def __post_init__(self) -> None:
        for name, allowed in (("denoise", DENOISE_METHODS),
                              ("segment", ("canny", "threshold", "none")),
                              ("locate", (*LOCATE_METHODS, None)),
                              ("model_compare", MODEL_COMPARISONS),
                              ("model_motion", MODEL_MOTIONS)):
            if getattr(self, name) not in allowed:
                raise ConfigError(f"{name} must be one of {allowed}, got "
                                  f"{getattr(self, name)!r}.")
        if self.crop is not None and self.follow_anchor is not None:
            raise ConfigError("give either crop or follow_anchor, not both.")
        if self.follow_anchor is not None and (len(self.follow_anchor) != 2
                                               or min(self.follow_anchor) <= 0):
            raise ConfigError(f"follow_anchor must be two positive sizes W H, got "
                              f"{self.follow_anchor!r}.")


@dataclass(frozen=True)
class PreprocessResult:
    """What :func:`preprocess_dataset` wrote and measured."""

    dataset: Dataset
    drift: list[dict]
    noise_sigma_before: list[float]
    noise_sigma_after: list[float]


def _where(dataset: Dataset, index: int) -> str:
    return f"frame {index} ('{dataset.frames[index].image}')"


def _load_frame(dataset: Dataset, index: int) -> np.ndarray:
    """The frame's image (the average of its raw fast-scan frames where it lists them)."""
    frame = dataset.frames[index]
    if frame.raw_frames:
        image = average_frames([read_image(dataset.path_of(p)) for p in frame.raw_frames])
    else:
        image = dataset.load_image(index)
    if float(np.ptp(image)) < 1e-6:
        raise DatasetError(f"{_where(dataset, index)}: the image is blank (every pixel is "
                           f"{float(image.flat[0]):.3g}); nothing can be preprocessed.")
    return image


def _user_masks(path: Path | None, dataset: Dataset):
    """A function index → user mask (or None), reading a file or a folder of files."""
    if path is None:
        return lambda index: None
    path = Path(path)
    if path.is_dir():
        def per_frame(index: int) -> np.ndarray:
            name = Path(dataset.frames[index].image).name
            candidate = path / name
            if not candidate.is_file():
                raise DatasetError(f"mask folder '{path}' has no mask '{name}' for "
                                   f"{_where(dataset, index)}.")
            return read_mask(candidate)
        return per_frame
    if not path.is_file():
        raise DatasetError(f"mask file '{path}' does not exist.")
    shared = read_mask(path)
    return lambda index: shared


def _reference(config: PreprocessConfig, dataset: Dataset) -> int:
    if config.reference is not None:
        if not 0 <= config.reference < len(dataset):
            raise ConfigError(f"reference must lie in 0…{len(dataset) - 1}, got "
                              f"{config.reference}.")
        return int(config.reference)
    return len(dataset) // 2 if dataset.kind == "tilt" else 0


def _resolve_locate(config: PreprocessConfig, dataset: Dataset) -> PreprocessConfig:
    """``locate=None``: the method that registered the input; else the specimen's model for
    a rotation series that records a registered specimen; else a tracked template.

    A series registered on a round specimen's outline (``--locate circle``) has the outline's
    centre as its anchor; a template of the surface there would follow the surface instead,
    which under tilt moves across the outline (on the pollen grain ~20 px per 3°), and lose it.
    A series the virtual SEM or nanorobot made records its specimen, and on the model the
    anchor is found 2–3× more accurately than by a template (0.170 against 0.386 px RMS on
    the demo's acquired series; ``docs/preprocessing.md``).
    """
    if config.locate is not None:
        return config
    earlier = (dataset.metadata.get("preprocess") or {}).get("config") or {}
    method = earlier.get("locate")
    if not earlier.get("track") or method not in LOCATE_METHODS:
        method = "model" if _has_model(dataset) else "template"
    return replace(config, locate=method)


def _has_model(dataset: Dataset) -> bool:
    """Whether ``locate="model"`` can run on its own: a rotation series, the affine camera
    and a specimen record naming a registered specimen."""
    record = dataset.specimen or {}
    return (dataset.kind == "rotation" and isinstance(dataset.camera, AffineCamera)
            and record.get("name") in SPECIMEN_NAMES + tuple(SPECIMEN_ALIASES))


def _locate_anchors(config, dataset, images, tracking):
    """Per-frame anchors (N, 2) and per-frame diagnostics, or the recorded ones."""
    recorded = [f.anchor_px for f in dataset.frames]
    if not config.track:
        return recorded, [{} for _ in recorded]
    if config.locate == "model":
        return _model_anchors(config, dataset, images)
    reference = _reference(config, dataset)
    start = config.anchor if config.anchor is not None else recorded[reference]
    if config.locate == "template" and start is None:
        raise ConfigError(f"frame {reference} has no anchor_px to start tracking from; give "
                          "the anchor's pixel with --anchor U V.")
    registration = register_series(np.stack(images), method=config.locate, anchor_px=start,
                                   reference=reference, tracking=tracking)
    anchors = [tuple(float(c) for c in a) for a in registration.anchors_px]
    return anchors, registration.details


def _model_anchors(config, dataset, images):
    """``locate="model"``: each frame aligned to the model's render at the frame's pose.

    The renders put the anchor where the frame's ``anchor_px`` says (the image centre where
    none is recorded) and use the dataset's SE settings (``metadata["sem_settings"]``, the
    virtual SEM's defaults where there are none).
    """
    if config.model is not None:
        record = {"name": config.model,
                  "parameters": parse_overrides(config.model, config.model_options)}
    elif dataset.specimen:
        record = dict(dataset.specimen)
        if config.model_options:
            record["parameters"] = {**dict(record.get("parameters") or {}),
                                    **parse_overrides(record["name"], config.model_options)}
    else:
        raise ConfigError("locate=model needs the specimen's shape and this dataset records "
                          "none; name a model (--model NAME, see `semrecon specimens`).")
    settings = SemSettings.from_dict(dataset.metadata.get("sem_settings") or {})
    centre = default_anchor_px(dataset.camera)
    priors = np.array([centre if f.anchor_px is None else f.anchor_px for f in dataset.frames])
    references = render_model_views(model_specimen(record), dataset.camera,
                                    [f.pose for f in dataset.frames], anchors_px=priors,
                                    settings=settings)
    results = track_with_model(images, references, priors, motion=config.model_motion,
                               compare=config.model_compare)
    return ([r.uv for r in results],
            [{"confidence": r.confidence, "model": record["name"],
              "rotation_deg": float(np.degrees(np.arctan2(r.deformation[2], r.deformation[0])))}
             for r in results])


#: Margin of the outline's disc beyond the fitted radius, in RMS residuals of the outline
#: points (the pollen grain's reticulate rim: 6–7 px), at least ``OUTLINE_MARGIN_PX``.
OUTLINE_MARGIN_RMS = 3.0
OUTLINE_MARGIN_PX = 8.0


def _outline_regions(config, anchors, details, shape) -> list[tuple[np.ndarray, int] | None]:
    """Where a round specimen can be: the disc of its fitted outline (``locate="circle"``).

    Canny on the textured, debris-strewn substrate beside a pollen grain keeps substrate and
    drops the grain's shadowed rim; within this region, whose outline closes the contours
    as a drawn mask does, it keeps the grain alone, and the boundary is re-thresholded at
    the half maximum across the margin (``docs/preprocessing.md``). Per frame: the region
    and that band's half-width (px), or ``None``.
    """
    regions: list[tuple[np.ndarray, int] | None] = [None] * len(details)
    if config.locate != "circle" or not config.track:
        return regions
    rows, cols = np.mgrid[0:shape[0], 0:shape[1]]
    for index, (anchor, info) in enumerate(zip(anchors, details, strict=True)):
        if anchor is None or "radius_px" not in info:
            continue
        margin = max(OUTLINE_MARGIN_PX, OUTLINE_MARGIN_RMS * info["rms_px"])
        disc = np.hypot(cols - anchor[0], rows - anchor[1]) <= info["radius_px"] + margin
        regions[index] = (disc, int(np.ceil(margin)) + 2)
    return regions


def _masks(config, dataset, images, regions):
    user_mask = _user_masks(config.mask, dataset)
    masks = []
    for index in progress(range(len(images)), desc="segmenting", unit="frame"):
        user = user_mask(index)
        if user is not None and user.shape != images[index].shape:
            raise SegmentationError(f"{_where(dataset, index)}: the user mask is "
                                    f"{user.shape[1]}×{user.shape[0]} px but the image is "
                                    f"{images[index].shape[1]}×{images[index].shape[0]} px.")
        if user is not None and not user.any():
            combine_with_user_mask(None, user, frame=index,
                                   source=f"user mask '{config.mask}'")  # raises: empty
        automatic = None
        if config.segment != "none":
            # The user's region also closes contours (the paper's manual step, Sec. II-B).
            region, band = user, 2
            if regions[index] is not None:
                disc, band = regions[index]
                region = disc if user is None else disc & user
            automatic = segment_foreground(images[index], method=config.segment,
                                           sigma_px=config.segment_sigma_px,
                                           closing_radius_px=config.closing_radius_px,
                                           region=region, refine_band_px=band, frame=index)
        if user is None:
            masks.append(automatic)
            continue
        masks.append(combine_with_user_mask(automatic, user, frame=index,
                                            source=f"user mask '{config.mask}'"))
    return masks


def _boxes(config, dataset, anchors):
    width, height = dataset.camera.width, dataset.camera.height
    if config.crop is not None:
        box = check_crop_box(config.crop, width, height)
        return [box] * len(dataset)
    if config.follow_anchor is not None:
        if not isinstance(dataset.camera, AffineCamera):
            raise ConfigError("follow_anchor crops each frame differently, which only the "
                              "affine camera (per-frame anchor_px) can describe.")
        if any(a is None for a in anchors):
            raise ConfigError("follow_anchor needs every frame's anchor; turn tracking on.")
        return registered_boxes(anchors, config.follow_anchor, (width, height))
    return [None] * len(dataset)


def _truth(dataset: Dataset, frame, box) -> dict[str, Any]:
    """The frame's truth files, cropped like the image; relative path → array or bytes."""
    arrays: dict[str, Any] = {}
    for name in _TRUTH_FIELDS:
        relative = getattr(frame, name)
        if relative is None:
            continue
        path = dataset.path_of(relative)
        data = np.load(path, allow_pickle=False) if path.suffix == ".npy" else read_image(path)
        if box is not None:
            u0, v0, w, h = box
            data = data[v0:v0 + h, u0:u0 + w]
        arrays[relative] = data
    return arrays


def _png_bytes(image: np.ndarray) -> bytes:
    import tempfile

    with tempfile.TemporaryDirectory() as folder:
        target = Path(folder) / "truth.png"
        write_image(target, image)
        return target.read_bytes()


def _sheet(before, after, masks, indices) -> bytes:
    from semrecon.sem.contact_sheet import contact_sheet_png

    tiles, labels = [], []
    for index in indices:
        tiles.append(before[index])
        labels.append(f"#{index} before")
    for index in indices:
        shown = after[index]
        if masks[index] is not None:  # dim what was removed rather than hide it
            shown = np.where(masks[index], shown, 0.25 * before[index])
        tiles.append(shown)
        labels.append(f"#{index} after")
    shape = tiles[-1].shape
    tiles = [t if t.shape == shape else _fit(t, shape) for t in tiles]
    return contact_sheet_png(tiles, labels, columns=len(indices))


def _fit(image: np.ndarray, shape) -> np.ndarray:
    import cv2

    return cv2.resize(image, (shape[1], shape[0]), interpolation=cv2.INTER_AREA)


def preprocess_dataset(
    source: str | os.PathLike | Dataset,
    out: str | os.PathLike,
    config: PreprocessConfig | None = None,
    *,
    tracking: TrackingConfig | None = None,
) -> PreprocessResult:
    """Run the preprocessing chain on a dataset and write the result as a new dataset.

    Parameters
    ----------
    source : path-like or Dataset
        The input dataset folder (never modified).
    out : path-like
        The new dataset folder.
    config : PreprocessConfig, optional
    tracking : TrackingConfig, optional
        Options of the anchor tracker (``locate="template"``).

    Returns
    -------
    PreprocessResult
        The written dataset, the anchor drift per frame and the noise levels.
    """
    config = config or PreprocessConfig()
    dataset = source if isinstance(source, Dataset) else read_dataset(source)
    config = _resolve_locate(config, dataset)
    out = Path(out)
    if dataset.root is not None and out.resolve() == Path(dataset.root).resolve():
        raise ConfigError(f"the output folder '{out}' is the input dataset; preprocessing "
                          "never modifies its input, choose another folder.")
    if out.exists() and (not out.is_dir() or any(out.iterdir())) and not config.overwrite:
        raise DatasetError(f"output folder '{out}' already exists; choose another or allow "
                           "overwriting (--overwrite).")
    originals = [_load_frame(dataset, i)
                 for i in progress(range(len(dataset)), desc="reading", unit="frame")]
    sigma_before = [estimate_noise_sigma(image) for image in originals]
    images = [denoise_image(image, method=config.denoise, frame=i)
              for i, image in enumerate(progress(originals, desc="denoising", unit="frame"))]
    sigma_after = [estimate_noise_sigma(image) for image in images]
    anchors, details = _locate_anchors(config, dataset, images, tracking)
    masks = _masks(config, dataset, images,
                   _outline_regions(config, anchors, details, images[0].shape))
    if config.null_background:
        images = [image if mask is None else null_background(image, mask)
                  for image, mask in zip(images, masks, strict=True)]
    boxes = _boxes(config, dataset, anchors)

    frames, out_images, out_masks, truth_arrays, extra_files = [], [], [], {}, {}
    for index, frame in enumerate(dataset.frames):
        box = boxes[index]
        image, mask, anchor = images[index], masks[index], anchors[index]
        if box is not None:
            image = crop_image(image, box, frame=index)
            mask = None if mask is None else crop_image(mask, box, frame=index)
            anchor = crop_anchor(anchor, box)
        for relative, data in _truth(dataset, frame, box).items():
            if relative.endswith(".npy"):
                truth_arrays[relative] = data
            else:
                extra_files[relative] = _png_bytes(data)
        info = {"noise_sigma_before": sigma_before[index],
                "noise_sigma_after": sigma_after[index],
                "crop_box": None if box is None else list(box), **details[index]}
        frames.append(replace(
            frame, anchor_px=anchor, raw_frames=(),
            mask=None if mask is None else f"masks/{Path(frame.image).stem}.png",
            extra={**frame.extra, "preprocess": info}))
        out_images.append(image)
        out_masks.append(mask)
    camera = dataset.camera if boxes[0] is None else crop_camera(dataset.camera, boxes[0])
    if dataset.truth_mesh is not None:
        extra_files[dataset.truth_mesh] = dataset.path_of(dataset.truth_mesh).read_bytes()
    picks = sorted(set(np.linspace(0, len(dataset) - 1, min(4, len(dataset)))
                       .round().astype(int).tolist()))
    display = [crop_image(o, b) if b is not None else o for o, b in zip(originals, boxes,
                                                                         strict=True)]
    extra_files["contact_sheet.png"] = _sheet(display, out_images, out_masks, picks)
    pixel_size = dataset.frames[0].pixel_size_nm
    angles = [f.tilt_deg if dataset.kind == "tilt" else f.angle_deg for f in dataset.frames]
    drift = drift_table([a if a is not None else (np.nan, np.nan) for a in anchors],
                        pixel_size, None if None in angles else angles)
    metadata = {**dataset.metadata, "preprocess": {
        "source": None if dataset.root is None else str(Path(dataset.root).resolve()),
        "semrecon_version": __version__,
        "config": _jsonable(dataclasses.asdict(config)),
        "tracking": None if tracking is None else _jsonable(dataclasses.asdict(tracking)),
        "drift": drift,
        # A registered input's record (its drift in the original frames) is kept.
        "previous": dataset.metadata.get("preprocess"),
    }}
    record = replace(dataset, camera=camera, frames=tuple(frames), root=None,
                     metadata=metadata)
    written = write_dataset(record, out, images=out_images, masks=out_masks,
                            truth_arrays=truth_arrays, extra_files=extra_files,
                            overwrite=config.overwrite)
    return PreprocessResult(written, drift, sigma_before, sigma_after)


def _jsonable(value):
    if isinstance(value, dict):
        return {k: _jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_jsonable(v) for v in value]
    if isinstance(value, Path):
        return str(value)
    return value
