"""Model-based anchor tracking: each frame aligned to a render of the specimen's CAD model.

A template cut from one image and carried through a rotation stops looking like the
anchor as the specimen turns, and the anchor's own neighbourhood cannot pin it down
finely: on the textured cantilever tip the corner refinement of :mod:`semrecon.tracking`
stays at 0.30–0.44 px RMS, because the surface roughness moves the visible apex by about
as much (``docs/preprocessing.md``). What a whole view does pin down is the silhouette and
the facets of the *entire* specimen in the field. Where the specimen's shape is known — a
commercial AFM cantilever is made to a drawing, as model-based visual tracking in the SEM
assumes — and the robot's feedback gives each view's rotation, the virtual SEM renders
the untextured model at that pose with the anchor at a known pixel. The frame then
differs from the render by the in-situ error, which under the affine camera (eq. 8) is a
pure image translation, and by texture and noise, which average out over the view.

The alignment is found by enhanced correlation coefficient maximisation (ECC, Evangelidis
& Psarakis 2008; OpenCV's ``findTransformECC``), started from the best whole-pixel shift
of the render's centre over the frame; ECC's score is invariant to the detector's gain and
offset and is the frame's confidence. The anchor is where the fitted warp carries the
render's anchor pixel. Two motions:

``"euclidean"`` (default)
    A translation and an in-plane turn. Poses from a calibrated robot are slightly off
    (the demo's calibrated axis by 0.14°), which after half a turn shows as a small turn of
    the view; a translation alone then trades it against the shift over the lever arm of
    the whole field (0.35 px RMS on the demo's series against 0.17 px with the turn).
``"translation"``
    The in-situ error alone, exact for exact poses; slightly better there (0.128 against
    0.141 px mean RMS over seven texture realisations), worse with 0.5° angle errors (0.40
    against 0.29 px).

Two comparisons:

``"intensity"``
    Grey levels. Uses the facets' contrast as well as the outline, so it needs the
    render's SE model to be close to the microscope's (:class:`semrecon.sem.SemSettings`).
``"silhouette"``
    The background segmentation (:func:`~semrecon.preprocess.segment.segment_foreground`)
    of the frame against that of the render, both smoothed by ``silhouette_sigma_px``:
    only the outline counts, so it depends less on the SE model.

On the issue-5 test series (default cantilever, texture and noise, 18 views 20° apart,
128×128 px, exact poses) this tracks the apex to 0.102 px RMS (euclidean, intensity),
0.10–0.17 px over seven texture realisations and 0.127 px over a 1° full turn, where the
corner refinement gives 0.30–0.44 px; on the demo's acquired series (feedback poses,
calibrated camera) 0.170 px against 0.386 px. Those renders use the data's SE settings;
with a wrong SE model (edge gain 1 instead of 2, secant exponent 1.3 instead of 1, an
in-lens detector, beam σ 0.4 px instead of 0.6) it gives 0.13–0.37 px
(``benchmarks/bench_preprocess.py --cases model``, ``benchmarks/bench_locate_acquired.py``,
``docs/preprocessing.md``).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Literal

import cv2
import numpy as np
from scipy import ndimage

from semrecon.core import AffineCamera
from semrecon.core.errors import ConfigError, ShapeError
from semrecon.core.progress import progress
from semrecon.geometry import default_anchor_px
from semrecon.preprocess.segment import segment_foreground
from semrecon.sem import SemSettings, get_specimen, render_view
from semrecon.tracking import TrackingError, TrackResult

__all__ = [
    "MODEL_COMPARISONS",
    "MODEL_MOTIONS",
    "ModelAlignment",
    "align_to_model",
    "model_specimen",
    "render_model_views",
    "track_with_model",
]

MODEL_COMPARISONS = ("intensity", "silhouette")
MODEL_MOTIONS = ("euclidean", "translation")
_ECC_MOTIONS = {"euclidean": cv2.MOTION_EUCLIDEAN, "translation": cv2.MOTION_TRANSLATION}

#: ECC iterations and the step (px) below which it stops.
ECC_ITERATIONS = 200
ECC_EPSILON_PX = 1e-6
#: Side of the Gaussian ECC smooths both images with before its gradients (px, odd).
ECC_SMOOTHING_PX = 3


def model_specimen(record: Mapping[str, Any]):
    """The untextured model of a specimen from its dataset record (``dataset.json``).

    Parameters
    ----------
    record : mapping
        ``{"name": ..., "parameters": {...}}`` as :func:`semrecon.sem.specimens.specimen_record`
        writes it; the texture (roughness, grains) is switched off, the shape kept.

    Returns
    -------
    Specimen
    """
    if not isinstance(record, Mapping) or "name" not in record:
        raise ConfigError(f"the specimen model must be a record with a 'name' (and "
                          f"'parameters'), got {record!r}.")
    parameters = {key: tuple(value) if isinstance(value, list) else value
                  for key, value in dict(record.get("parameters") or {}).items()}
    parameters.pop("seed", None)
    parameters["texture"] = 0.0
    return get_specimen(str(record["name"]), **parameters)


def render_model_views(specimen, camera, poses: Sequence, *, anchors_px=None,
                       settings=None) -> np.ndarray:
    """Noise-free virtual-SEM renders of ``specimen`` at each pose: the reference images.

    Parameters
    ----------
    specimen : Specimen
        The model (untextured, e.g. from :func:`model_specimen`).
    camera : AffineCamera
    poses : sequence of Pose
        Each view's camera pose, e.g. from the robot's feedback.
    anchors_px : array (N, 2), optional
        Where each render puts the anchor (px); the image centre if omitted. A prior such
        as the frames' recorded ``anchor_px`` keeps the render's field like the frame's.
    settings : SemSettings, optional
        The SE model of the render (the defaults if omitted).

    Returns
    -------
    array (N, H, W) float32
        Grey levels in [0, 1].
    """
    if not isinstance(camera, AffineCamera):
        raise ConfigError(f"model tracking needs the affine SEM camera (eq. 8), got "
                          f"{type(camera).__name__}.")
    anchors = (np.tile(default_anchor_px(camera), (len(poses), 1)) if anchors_px is None
               else np.asarray(anchors_px, dtype=np.float64))
    if anchors.shape != (len(poses), 2):
        raise ShapeError(f"anchors_px must be ({len(poses)}, 2) like the poses, got "
                         f"{anchors.shape}.")
    settings = settings or SemSettings()
    views = [render_view(specimen, camera, pose, anchor_px=tuple(anchor), settings=settings,
                         rng=0).clean
             for pose, anchor in progress(list(zip(poses, anchors, strict=True)),
                                          desc="rendering the model", unit="view")]
    return np.stack(views).astype(np.float32)


def _comparable(image: np.ndarray, compare: str, sigma_px: float) -> np.ndarray:
    if compare == "intensity":
        return image.astype(np.float32)
    mask = segment_foreground(image).astype(np.float32)
    return ndimage.gaussian_filter(mask, sigma_px).astype(np.float32)


def _ecc(model: np.ndarray, moving: np.ndarray, start: tuple[int, int], motion: str,
         where: str) -> tuple[float, np.ndarray]:
    """ECC's score and 2×3 warp (render pixel → frame pixel), from the shift ``start``."""
    warp = np.array([[1, 0, start[0]], [0, 1, start[1]]], dtype=np.float32)
    criteria = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, ECC_ITERATIONS,
                ECC_EPSILON_PX)
    try:
        score, warp = cv2.findTransformECC(model, moving, warp, _ECC_MOTIONS[motion],
                                           criteria, None, ECC_SMOOTHING_PX)
    except cv2.error as error:
        raise TrackingError(f"{where}the alignment with the model's render did not converge "
                            f"({str(error).strip().splitlines()[-1]}).") from None
    return float(score), warp.astype(np.float64)


def _coarse_shift(moving: np.ndarray, model: np.ndarray, max_shift_px: float,
                  where: str) -> tuple[int, int]:
    """Whole-pixel shift of ``model`` onto ``moving`` within ±max_shift_px (ECC's start).

    ECC converges only from within a few pixels. Phase correlation, the usual start, wraps
    around: a beam running out of the field matched 61 px away on the test series. The
    model's centre part slid over the frame by ZNCC (``cv2.matchTemplate``) cannot.
    """
    reach = int(np.ceil(max_shift_px))
    height, width = model.shape
    if height <= 2 * reach + 8 or width <= 2 * reach + 8:
        raise ConfigError(f"{where}max_shift_px={max_shift_px} leaves too little of the "
                          f"{width}×{height} px render to match; use a smaller one.")
    centre = model[reach:height - reach, reach:width - reach]
    if np.ptp(centre) == 0:
        raise TrackingError(f"{where}the centre of the model's render is blank; the specimen "
                            f"lies within {reach} px of the image border.")
    scores = cv2.matchTemplate(moving, centre, cv2.TM_CCOEFF_NORMED)
    row, col = np.unravel_index(int(np.nanargmax(scores)), scores.shape)
    return int(col) - reach, int(row) - reach


@dataclass(frozen=True)
class ModelAlignment:
    """How a frame lies against the model's render.

    Attributes
    ----------
    shift_px : (float, float)
        (du, dv): where the render's anchor pixel lies in the frame, less that pixel (px).
    rotation_deg : float
        In-plane turn of the frame against the render about the anchor, from +u towards
        +v (``motion="euclidean"``; 0 for ``"translation"``).
    score : float
        ECC's correlation coefficient in [−1, 1].
    """

    shift_px: tuple[float, float]
    rotation_deg: float
    score: float


def align_to_model(image, reference, anchor_px=None, *,
                   motion: Literal["euclidean", "translation"] = "euclidean",
                   compare: Literal["intensity", "silhouette"] = "intensity",
                   max_shift_px: float = 20.0, silhouette_sigma_px: float = 1.0,
                   frame: int | None = None) -> ModelAlignment:
    """Where the render's anchor lies in ``image``: ECC alignment of ``reference`` with it.

    Parameters
    ----------
    image, reference : array (H, W)
        The frame and the model's render at the same pose.
    anchor_px : (float, float), optional
        Where the render put the anchor (px); the image centre if omitted.
    motion : {"euclidean", "translation"}
        What the alignment may do besides translating (see the module notes).
    compare : {"intensity", "silhouette"}
        See the module notes.
    max_shift_px : float
        Refuse a shift longer than this (px): the render does not show this frame.
    silhouette_sigma_px : float
        Smoothing of the masks for ``compare="silhouette"`` (px).
    frame : int, optional
        Index named in error messages.

    Returns
    -------
    ModelAlignment
    """
    where = "" if frame is None else f"frame {frame}: "
    for name, value, allowed in (("compare", compare, MODEL_COMPARISONS),
                                 ("motion", motion, MODEL_MOTIONS)):
        if value not in allowed:
            raise ConfigError(f"{name} must be one of {allowed}, got {value!r}.")
    image = np.asarray(image, dtype=np.float32)
    reference = np.asarray(reference, dtype=np.float32)
    if image.ndim != 2 or image.shape != reference.shape:
        raise ShapeError(f"{where}the image {image.shape} and the model's render "
                         f"{reference.shape} must be 2-D and of the same shape.")
    if not np.isfinite(image).all() or np.ptp(image) == 0:
        raise TrackingError(f"{where}the image is blank or not finite; nothing to align.")
    if np.ptp(reference) == 0:
        raise TrackingError(f"{where}the model's render is blank: the specimen is not in the "
                            "field at this pose.")
    height, width = image.shape
    anchor = (np.array([(width - 1) / 2.0, (height - 1) / 2.0]) if anchor_px is None
              else np.asarray(anchor_px, dtype=np.float64))
    moving = _comparable(image, compare, silhouette_sigma_px)
    model = _comparable(reference, compare, silhouette_sigma_px)
    # One ECC run. Moving the render by the whole-pixel estimate and running ECC for the
    # remainder on the part both images show (three passes) was tried: no more accurate,
    # 0.142 against 0.128 px RMS over seven texture realisations (translation).
    score, warp = _ecc(model, moving, _coarse_shift(moving, model, max_shift_px, where),
                       motion, where)
    du, dv = warp[:, :2] @ anchor + warp[:, 2] - anchor
    if not np.hypot(du, dv) <= max_shift_px:
        raise TrackingError(f"{where}the frame matches the model's render {np.hypot(du, dv):.1f}"
                            f" px away, beyond max_shift_px={max_shift_px}; check the poses "
                            "and the specimen model.")
    rotation = float(np.degrees(np.arctan2(warp[1, 0], warp[0, 0])))
    return ModelAlignment((float(du), float(dv)), rotation, score)


def track_with_model(images, references, anchors_px, *,
                     motion: Literal["euclidean", "translation"] = "euclidean",
                     compare: Literal["intensity", "silhouette"] = "intensity",
                     max_shift_px: float = 20.0, min_confidence: float = 0.5,
                     silhouette_sigma_px: float = 1.0) -> list[TrackResult]:
    """The anchor in every frame, from the frame's alignment with the model's render.

    Parameters
    ----------
    images : sequence of arrays (H, W)
        The (denoised) frames.
    references : array (N, H, W)
        The model's render of each frame (:func:`render_model_views`).
    anchors_px : array (N, 2)
        Where each render put the anchor (px).
    motion, compare, max_shift_px, silhouette_sigma_px
        See :func:`align_to_model`.
    min_confidence : float
        Refuse a frame whose ECC score is below this.

    Returns
    -------
    list of TrackResult
        ``confidence`` is the ECC score, ``deformation`` the in-plane rotation matrix;
        frames are tracked independently, so one frame's error does not carry into the next.
    """
    if len(images) != len(references):
        raise ShapeError(f"{len(images)} frames but {len(references)} model renders.")
    anchors = np.asarray(anchors_px, dtype=np.float64)
    if anchors.shape != (len(images), 2):
        raise ShapeError(f"anchors_px must be ({len(images)}, 2), got {anchors.shape}.")
    results = []
    for index, (image, reference) in enumerate(
            progress(list(zip(images, references, strict=True)), desc="tracking on the model",
                     unit="frame")):
        found = align_to_model(image, reference, anchors[index], motion=motion,
                               compare=compare, max_shift_px=max_shift_px,
                               silhouette_sigma_px=silhouette_sigma_px, frame=index)
        turn = np.radians(found.rotation_deg)
        result = TrackResult(u=float(anchors[index, 0] + found.shift_px[0]),
                             v=float(anchors[index, 1] + found.shift_px[1]),
                             confidence=found.score, frame=index,
                             deformation=(float(np.cos(turn)), float(-np.sin(turn)),
                                          float(np.sin(turn)), float(np.cos(turn))))
        if found.score < min_confidence:
            raise TrackingError(f"frame {index}: the frame matches the model's render with ECC "
                                f"score {found.score:.2f}, below min_confidence="
                                f"{min_confidence}.", result)
        results.append(result)
    return results
