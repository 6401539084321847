"""Preprocessing figures of issue 5 on the virtual SEM's default cantilever, and NLM speed.

Renders a NanoNeRF-like rotation series with the simulator's *default* noise and texture
(``SemSettings()``): the ATEC-FM cantilever under the paper's J at 1000×, one view per
``--step-deg`` starting at ``--start-deg``, the tip apex (the anchor) displaced in each view
by the robot's in-situ error (N(0, 0.8 px) per axis, clipped to the paper's ±2 px). Then:

* segmentation IoU against the true masks (``RenderedView.mask``): Canny (the paper's) and
  Otsu, on raw and on denoised (default NLM-SAP) frames;
* anchor tracking RMS error (px) against the true anchor pixels, started from the known
  anchor of the first view, for the refinements ``corner``, ``affine``, ``translation``,
  on the denoised frames (as in the paper);
* PSNR gain (dB) of each NLM method against the noise-free twin (``RenderedView.clean``):
  NLM-SAP (default), NLM-SAP with half-pixel candidates (``nlm_subpixel``, the issue's
  6 dB), NLM-SAP with SURE also choosing h (``nlm_hsure``), square-patch NLM after the same
  stabilisation, the paper's plain NLM with one σ (``nlm_plain``), OpenCV's NLM;
* ``model``: the same RMS error for model-based tracking (``--locate model``): each denoised
  frame aligned by ECC to a render of the *untextured* cantilever at its pose, by a shift and
  an in-plane turn (``euclidean``, the default) or a shift alone (``translation``),
  comparing grey levels (``intensity``) or segmented silhouettes (``silhouette``); the
  renders use the
  data's SE settings, then deliberately wrong ones (edge gain 1 instead of 2, secant
  exponent 1.3 instead of 1, an in-lens detector (detector weight 0 instead of 0.35), beam
  σ 0.4 px instead of 0.6), then the right ones at rotation angles off by ±0.1° and ±0.5°
  (alternating); with the corner refinement of the same frames beside them;
* NLM time per 640×480 frame (a 640×480 view of the same cantilever);
* ``apex`` (diagnostic, not in the default cases): where the *visible* tip ends against the
  anchor, on noise-free, unblurred views magnified ``--apex-zoom`` times around the anchor
  (the simulator's centre-ray masks): the silhouette's extreme point along the tip's axis
  (to ±1/(2·zoom) px) and where its two edge lines meet (fitted 1–3 px from the anchor, and
  2–``--apex-line-reach-px`` px), for the default texture and for the smooth CAD tip. What
  the image shows of the apex, against the nominal apex.

``--cases`` picks any of segmentation, tracking, model, psnr, speed, apex (default all but
apex).
``--specimen-seed`` draws another texture realisation of the same cantilever (default 0, the
simulator's). The issue's
full-turn tracking figure: ``--step-deg 1 --views 360 --cases tracking``; the series of
``tests/preprocess/test_simulated.py``: ``--step-deg 20 --views 18 --seed 11``. Run under the CPU
lock: ``flock /tmp/semrecon-cpu.lock python benchmarks/bench_preprocess.py [--json FILE]``.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
from skimage.measure import find_contours

from semrecon.core import PAPER_JACOBIAN_PX_PER_NM, AffineCamera
from semrecon.geometry import PAPER_ROTATION_AXIS, default_t0_nm, rotation_series_pose
from semrecon.preprocess.denoise import DENOISE_METHODS, denoise_nlm
from semrecon.preprocess.model_tracking import (
    MODEL_COMPARISONS,
    MODEL_MOTIONS,
    model_specimen,
    render_model_views,
    track_with_model,
)
from semrecon.preprocess.segment import mask_iou, segment_foreground
from semrecon.sem import SemSettings, frame_rng, get_specimen, render_view
from semrecon.sem.specimens import specimen_record
from semrecon.tracking import TrackingConfig, track_series

CASES = ("segmentation", "tracking", "model", "psnr", "speed", "apex")
DEFAULT_CASES = ("segmentation", "tracking", "model", "psnr", "speed")

#: The model's SE settings in the ``model`` case: the data's, then wrong ones.
MODEL_SETTINGS = {"data's": {}, "edge gain 1": {"edge_gain": 1.0},
                  "secant 1.3": {"secant_exponent": 1.3}, "in-lens": {"detector_weight": 0.0},
                  "beam 0.4 px": {"blur_sigma_px": 0.4}}
MODEL_ANGLE_ERRORS_DEG = (0.1, 0.5)


def anchor_offsets(count: int, size: int, seed: int) -> np.ndarray:
    """(count, 2) anchor pixels: the image centre plus N(0, 0.8 px) clipped to ±2 px."""
    rng = np.random.default_rng(seed)
    return (size - 1) / 2.0 + np.clip(rng.normal(0.0, 0.8, size=(count, 2)), -2.0, 2.0)


def render_series(count: int, step_deg: float, start_deg: float, size: int, seed: int = 0,
                  specimen_seed: int = 0):
    """Views of the default cantilever with anchors displaced like the robot leaves them."""
    specimen = get_specimen("cantilever", seed=specimen_seed)
    camera = AffineCamera(PAPER_JACOBIAN_PX_PER_NM, size, size)
    t0 = default_t0_nm(camera)
    anchors = anchor_offsets(count, size, seed)
    views = []
    for index in range(count):
        pose = rotation_series_pose(start_deg + index * step_deg, PAPER_ROTATION_AXIS, t0)
        views.append(render_view(specimen, camera, pose, anchor_px=tuple(anchors[index]),
                                 settings=SemSettings(), rng=frame_rng(seed, index)))
    return views, anchors


def psnr(image, reference) -> float:
    """PSNR (dB) of images in [0, 1] (physics.md §8)."""
    mse = float(np.mean((np.asarray(image, float) - np.asarray(reference, float)) ** 2))
    return 10.0 * np.log10(1.0 / mse)


def _rms_px(found, anchors) -> dict:
    error = np.linalg.norm(np.asarray(found)[1:] - anchors[1:], axis=1)
    return {"rms_px": float(np.sqrt(np.mean(error ** 2))), "max_px": float(error.max())}


def model_tracking(denoised, anchors, angles_deg, size: int, variants=None) -> dict:
    """RMS anchor error of model-based tracking, right and wrong SE models and angles.

    ``variants``: names from :data:`MODEL_SETTINGS` and ``angles ±E°`` to run (all if None).
    """
    camera = AffineCamera(PAPER_JACOBIAN_PX_PER_NM, size, size)
    t0 = default_t0_nm(camera)
    model = model_specimen(specimen_record(get_specimen("cantilever")))
    centre = np.full((len(denoised), 2), (size - 1) / 2.0)
    runs = [(name, changes, 0.0) for name, changes in MODEL_SETTINGS.items()]
    runs += [(f"angles ±{error:g}°", {}, error) for error in MODEL_ANGLE_ERRORS_DEG]
    results = {}
    for name, changes, angle_error in runs:
        if variants is not None and name not in variants:
            continue
        signs = np.where(np.arange(len(angles_deg)) % 2, 1.0, -1.0)
        poses = [rotation_series_pose(angle, PAPER_ROTATION_AXIS, t0)
                 for angle in np.asarray(angles_deg) + angle_error * signs]
        start = time.perf_counter()
        references = render_model_views(model, camera, poses,
                                        settings=SemSettings().with_changes(**changes))
        rendering = time.perf_counter() - start
        results[name] = {"render_seconds": rendering}
        for motion in MODEL_MOTIONS:
            for compare in MODEL_COMPARISONS:
                start = time.perf_counter()
                key = f"{motion} {compare}"
                try:
                    found = [r.uv for r in track_with_model(
                        denoised, references, centre, motion=motion, compare=compare,
                        min_confidence=0.0)]
                    results[name][key] = {**_rms_px(found, anchors),
                                          "seconds": time.perf_counter() - start}
                except Exception as problem:  # a lost frame is a result too
                    results[name][key] = {"failed": str(problem)}
    config = TrackingConfig(half_size_px=10, search_radius_px=6, refine="corner",
                            update="every", min_confidence=0.3)
    results["corner (for comparison)"] = _rms_px(
        [r.uv for r in track_series(denoised, tuple(anchors[0]), config)], anchors)
    return results


def measure(views, anchors, cases, angles_deg=None, model_variants=None) -> dict:
    raw = [v.image for v in views]
    results: dict = {"frames": len(views)}
    denoised = ([denoise_nlm(image) for image in raw]
                if {"segmentation", "tracking", "model"} & cases else None)
    if "segmentation" in cases:
        iou = {}
        for name, images in (("raw", raw), ("nlm", denoised)):
            for method in ("canny", "threshold"):
                values = [mask_iou(segment_foreground(im, method=method), v.mask)
                          for im, v in zip(images, views, strict=True)]
                iou[f"{method}_{name}"] = {"mean": float(np.mean(values)),
                                           "min": float(np.min(values)),
                                           "argmin": int(np.argmin(values))}
        results["segmentation_iou"] = iou
    if "tracking" in cases:
        tracking = {}
        for refine in ("corner", "affine", "translation"):
            config = TrackingConfig(half_size_px=10, search_radius_px=6, refine=refine,
                                    update="every" if refine == "corner" else "drift_corrected",
                                    min_confidence=0.3)
            try:
                found = np.array([r.uv for r in track_series(denoised, tuple(anchors[0]),
                                                             config)])
                error = np.linalg.norm(found[1:] - anchors[1:], axis=1)
                tracking[refine] = {"rms_px": float(np.sqrt(np.mean(error ** 2))),
                                    "max_px": float(error.max()), "update": config.update}
            except Exception as problem:  # a lost track is a result too
                tracking[refine] = {"failed": str(problem)}
        results["tracking"] = tracking
    if "model" in cases:
        results["model_tracking"] = model_tracking(denoised, anchors, angles_deg,
                                                   raw[0].shape[0], model_variants)
    if "psnr" in cases:
        gains = {}
        for method in [m for m in DENOISE_METHODS if m != "none"]:
            values = [psnr(denoise_nlm(v.image, method=method), v.clean)
                      - psnr(v.image, v.clean) for v in views]
            gains[method] = {"mean_db": float(np.mean(values)), "min_db": float(np.min(values)),
                             "max_db": float(np.max(values))}
        results["psnr_gain"] = gains
        results["noisy_psnr_db"] = float(np.mean([psnr(v.image, v.clean) for v in views]))
    return results


def visible_apex(count: int, step_deg: float, start_deg: float, size: int, *,
                 zoom: int = 16, reach_px: float = 3.0, line_reach_px: float = 12.0,
                 specimen_seed: int = 0) -> dict:
    """How far the visible tip reaches beyond the anchor (the nominal apex), per texture.

    Each view of the series is rendered again ``zoom`` times magnified around the anchor
    (the paper's J scaled by ``zoom``), without beam blur and without noise; its centre-ray
    mask samples the textured silhouette every 1/zoom px. Within ``reach_px`` of the anchor
    the tip's axis is the direction to the centroid of the foreground, and the protrusion
    is how far the foreground reaches beyond the anchor along −axis (px of the series'
    camera; positive = the visible apex lies beyond the nominal one), located to ±1/(2 zoom)
    px on the iso-line of the mask. ``edge_lines_corner_rms_px``: the distance from the
    anchor of where the two silhouette lines (fitted between 1 px and ``reach_px``) meet,
    the apex a sharp-wedge model of the same exact edges would find;
    ``long_edge_lines_corner_rms_px`` the same for lines fitted between 2 px and
    ``line_reach_px``, where the texture's offsets of the edges (1 µm correlation, ≈ 5 px)
    average over more of each edge.
    """
    camera = AffineCamera(PAPER_JACOBIAN_PX_PER_NM, size, size)
    t0 = default_t0_nm(camera)
    side = 2 * int(np.ceil(max(reach_px, line_reach_px) * zoom)) + 2
    fine = AffineCamera(np.asarray(PAPER_JACOBIAN_PX_PER_NM) * zoom, side, side)
    centre = (side - 1) / 2.0
    rows, cols = np.mgrid[0:side, 0:side]
    offsets = np.stack([cols - centre, rows - centre], axis=-1) / zoom  # series px
    near = np.hypot(offsets[..., 0], offsets[..., 1]) <= reach_px
    settings = SemSettings(blur_sigma_px=0.0)
    figures = {"zoom": zoom, "reach_px": reach_px, "line_reach_px": line_reach_px,
               "nm_per_px": float(1.0 / np.linalg.norm(np.asarray(PAPER_JACOBIAN_PX_PER_NM)[0]))}
    for texture in (1.0, 0.0):
        specimen = get_specimen("cantilever", texture=texture, seed=specimen_seed)
        protrusion, corners, long_corners = [], [], []
        for index in range(count):
            pose = rotation_series_pose(start_deg + index * step_deg, PAPER_ROTATION_AXIS, t0)
            view = render_view(specimen, fine, pose, anchor_px=(centre, centre),
                               settings=settings, rng=0)
            axis = offsets[view.mask & near].mean(axis=0)
            axis /= np.linalg.norm(axis)
            # The silhouette midway between inside and outside centre rays (±1/(2 zoom) px).
            edge = np.vstack(find_contours(np.pad(view.mask, 1).astype(float), 0.5))
            edge = (edge[:, ::-1] - 1 - centre) / zoom
            distance = np.hypot(edge[:, 0], edge[:, 1])
            long_corners.append(_edge_lines_corner(edge[distance <= line_reach_px], axis,
                                                   inner_px=2.0))
            edge = edge[distance <= reach_px]
            protrusion.append(float(-np.min(edge @ axis)))
            corners.append(_edge_lines_corner(edge, axis, inner_px=1.0))
        values, corners = np.array(protrusion), np.array(corners)
        long_corners = np.array(long_corners)
        figures[f"texture_{texture:g}"] = {
            "protrusion_px": [round(v, 3) for v in values],
            "mean_px": float(values.mean()), "min_px": float(values.min()),
            "max_px": float(values.max()), "rms_px": float(np.sqrt(np.mean(values ** 2))),
            "edge_lines_corner_rms_px": float(np.sqrt(np.mean(np.sum(corners ** 2, axis=1)))),
            "long_edge_lines_corner_rms_px": float(np.sqrt(np.mean(np.sum(long_corners ** 2,
                                                                          axis=1))))}
    return figures


def _edge_lines_corner(edge: np.ndarray, axis: np.ndarray, inner_px: float) -> np.ndarray:
    """Intersection (px from the anchor) of the lines fitted to either side of the tip.

    ``edge`` (N, 2) are silhouette points within the reach; those beyond ``inner_px`` are
    split by the side of the tip's axis they lie on and fitted by total least squares.
    """
    edge = edge[np.hypot(edge[:, 0], edge[:, 1]) >= inner_px]
    side = edge[:, 0] * axis[1] - edge[:, 1] * axis[0] > 0
    lines = []
    for points in (edge[side], edge[~side]):
        mean = points.mean(axis=0)
        direction = np.linalg.svd(points - mean)[2][0]
        lines.append((mean, direction))
    (m1, d1), (m2, d2) = lines
    t = np.linalg.solve(np.array([d1, -d2]).T, m2 - m1)
    return m1 + t[0] * d1


def nlm_speed(repeats: int = 2) -> dict:
    camera = AffineCamera(PAPER_JACOBIAN_PX_PER_NM, 640, 480)
    view = render_view(get_specimen("cantilever"), camera,
                       rotation_series_pose(30.0, PAPER_ROTATION_AXIS, default_t0_nm(camera)),
                       settings=SemSettings(), rng=0)
    speed = {}
    for method in [m for m in DENOISE_METHODS if m != "none"]:
        start = time.perf_counter()
        for _ in range(repeats):
            out = denoise_nlm(view.image, method=method)
        speed[method] = {"seconds_per_frame": (time.perf_counter() - start) / repeats,
                         "psnr_gain_db": psnr(out, view.clean) - psnr(view.image, view.clean)}
    return speed


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--size", type=int, default=128, help="image edge (px)")
    parser.add_argument("--views", type=int, default=24, help="views per series")
    parser.add_argument("--step-deg", type=float, nargs="+", default=[1.0, 3.0],
                        help="rotation steps to measure (deg)")
    parser.add_argument("--start-deg", type=float, default=0.0)
    parser.add_argument("--seed", type=int, default=7)
    parser.add_argument("--specimen-seed", type=int, default=0,
                        help="texture realisation of the cantilever (0 = the simulator's)")
    parser.add_argument("--apex-zoom", type=int, default=16,
                        help="magnification of the apex case's unblurred views")
    parser.add_argument("--apex-line-reach-px", type=float, default=12.0,
                        help="apex case: the long silhouette lines reach this far (px)")
    parser.add_argument("--cases", nargs="+", default=list(DEFAULT_CASES), choices=CASES,
                        help="what to measure (each can run on its own)")
    parser.add_argument("--model-variants", nargs="+", metavar="NAME",
                        help="model case: only these of the SE models and angle errors "
                        "(e.g. \"data's\"; default all)")
    parser.add_argument("--json", help="also write the figures to this file")
    args = parser.parse_args()
    report = {"settings": {"specimen": "cantilever (defaults)", "camera": "paper J, 1000x",
                           "size_px": args.size, "views": args.views, "seed": args.seed,
                           "sem": "SemSettings() defaults", "anchor_error_px": "N(0,0.8) "
                           "clipped to ±2", "specimen_seed": args.specimen_seed},
              "series": {}}
    cases = set(args.cases)
    for step in args.step_deg:
        key = f"step_{step:g}deg"
        if cases - {"speed", "apex"}:
            views, anchors = render_series(args.views, step, args.start_deg, args.size,
                                           args.seed, args.specimen_seed)
            angles = args.start_deg + step * np.arange(args.views)
            report["series"][key] = measure(views, anchors, cases, angles,
                                            args.model_variants)
        if "apex" in cases:
            report["series"].setdefault(key, {})["visible_apex"] = visible_apex(
                args.views, step, args.start_deg, args.size, zoom=args.apex_zoom,
                line_reach_px=args.apex_line_reach_px, specimen_seed=args.specimen_seed)
    if "speed" in cases:
        report["nlm_640x480"] = nlm_speed()
    print(json.dumps(report, indent=2))
    if args.json:
        with open(args.json, "w", encoding="utf-8") as handle:
            json.dump(report, handle, indent=2)


if __name__ == "__main__":
    main()
