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
* NLM time per 640×480 frame (a 640×480 view of the same cantilever).

``--cases`` picks any of segmentation, tracking, psnr, speed (default all). The issue's
full-turn tracking figure: ``--step-deg 1 --views 360 --cases tracking``; the series of
``tests/preprocess/test_simulated.py``: ``--step-deg 20 --views 18 --seed 11``. Run under the CPU
lock: ``flock /tmp/semrecon-cpu.lock python benchmarks/bench_preprocess.py [--json FILE]``.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from semrecon.core import PAPER_JACOBIAN_PX_PER_NM, AffineCamera
from semrecon.geometry import PAPER_ROTATION_AXIS, default_t0_nm, rotation_series_pose
from semrecon.preprocess.denoise import DENOISE_METHODS, denoise_nlm
from semrecon.preprocess.segment import mask_iou, segment_foreground
from semrecon.sem import SemSettings, frame_rng, get_specimen, render_view
from semrecon.tracking import TrackingConfig, track_series

CASES = ("segmentation", "tracking", "psnr", "speed")


def render_series(count: int, step_deg: float, start_deg: float, size: int, seed: int = 0):
    """Views of the default cantilever with anchors displaced like the robot leaves them."""
    specimen = get_specimen("cantilever")
    camera = AffineCamera(PAPER_JACOBIAN_PX_PER_NM, size, size)
    t0 = default_t0_nm(camera)
    rng = np.random.default_rng(seed)
    centre = (size - 1) / 2.0
    anchors = centre + np.clip(rng.normal(0.0, 0.8, size=(count, 2)), -2.0, 2.0)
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


def measure(views, anchors, cases) -> dict:
    raw = [v.image for v in views]
    results: dict = {"frames": len(views)}
    denoised = [denoise_nlm(image) for image in raw] if {"segmentation", "tracking"} & cases \
        else None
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
    parser.add_argument("--cases", nargs="+", default=list(CASES), choices=CASES,
                        help="what to measure (each can run on its own)")
    parser.add_argument("--json", help="also write the figures to this file")
    args = parser.parse_args()
    report = {"settings": {"specimen": "cantilever (defaults)", "camera": "paper J, 1000x",
                           "size_px": args.size, "views": args.views, "seed": args.seed,
                           "sem": "SemSettings() defaults", "anchor_error_px": "N(0,0.8) "
                           "clipped to ±2"}, "series": {}}
    cases = set(args.cases)
    if cases - {"speed"}:
        for step in args.step_deg:
            views, anchors = render_series(args.views, step, args.start_deg, args.size,
                                           args.seed)
            report["series"][f"step_{step:g}deg"] = measure(views, anchors, cases)
    if "speed" in cases:
        report["nlm_640x480"] = nlm_speed()
    print(json.dumps(report, indent=2))
    if args.json:
        with open(args.json, "w", encoding="utf-8") as handle:
            json.dump(report, handle, indent=2)


if __name__ == "__main__":
    main()
