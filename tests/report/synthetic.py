"""Tiny synthetic folders of every kind the report knows, built by the tests themselves.

The layouts mimic what the stages write (a dataset with ``truth/``, a radiance-field run
with metrics, renders, a history and a turntable, an EPI run with depth and PLY files, an
acquisition with a tracking log) but are deliberately small: a few kilobytes each.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import trimesh
from PIL import Image

from semrecon.core import AffineCamera, Dataset, Frame, Pose, StageReading, write_dataset
from semrecon.core.images import write_image

SIZE = (24, 16)  # width, height (px)
PIXEL_NM = 500.0


def sphere_depth(width: int = SIZE[0], height: int = SIZE[1]) -> np.ndarray:
    """A hemisphere's depth map (nm), NaN off the specimen."""
    v, u = np.mgrid[0:height, 0:width]
    r2 = ((u - width / 2) ** 2 + (v - height / 2) ** 2) * PIXEL_NM**2
    radius = 0.4 * min(width, height) * PIXEL_NM
    depth = 1e5 - np.sqrt(np.clip(radius**2 - r2, 0, None))
    depth[r2 > radius**2] = np.nan
    return depth.astype(np.float32)


def write_tiny_dataset(root: Path, *, specimen: str = "cantilever", count: int = 4,
                       truth: bool = True, acquisition: bool = False,
                       journal: bool = False) -> Path:
    """A rotation dataset of ``count`` frames, with ``truth/`` depth and mesh when asked.

    ``acquisition`` adds commanded and measured readings; ``journal`` an acquisition log
    (``acquisition/header.json``, ``acquisition/frames/NNNN.json`` with tracking errors)
    and true errors in each frame's ``extra``, as :mod:`semrecon.acquire` keeps them.
    """
    width, height = SIZE
    camera = AffineCamera.from_pixel_size(PIXEL_NM, width, height)
    rng = np.random.default_rng(1)
    frames, images, truth_arrays = [], [], {}
    for i in range(count):
        depth_name = f"truth/depth_{i:03d}.npy" if truth else None
        frames.append(Frame(
            image=f"images/{i:03d}.png", pose=Pose.identity(), pixel_size_nm=PIXEL_NM,
            angle_deg=float(90 * i), split="train" if i % 2 == 0 else "test",
            truth_depth=depth_name,
            commanded=StageReading(rotation_deg=float(90 * i)) if acquisition else None,
            measured=StageReading(rotation_deg=float(90 * i) + 0.01) if acquisition else None,
            extra={"true_error_um": 0.1 * (i + 1), "note": "x"} if journal else {},
        ))
        images.append(np.clip(0.2 + 0.6 * rng.random((height, width)), 0, 1))
        if truth:
            truth_arrays[depth_name] = sphere_depth()
    extra = {}
    if journal:
        extra["acquisition/header.json"] = json.dumps(
            {"fingerprint": {"seed": 0}, "calibration": {"error_px": 0.5}}).encode()
        for i in range(count):
            entry = {"index": i, "angle_deg": 90.0 * i,
                     "tracking": {"error_px": 0.2 * (i + 1), "error_um": 0.1 * (i + 1)}}
            extra[f"acquisition/frames/{i:04d}.json"] = json.dumps(entry).encode()
    if truth:
        extra["truth/mesh.ply"] = trimesh.creation.icosphere(2, radius=4000.0).export(
            file_type="ply")
    metadata = {"acquisition": {"controller": "pid"}} if acquisition else {}
    dataset = Dataset(kind="rotation", camera=camera, frames=frames,
                      truth_mesh="truth/mesh.ply" if truth else None,
                      specimen={"name": specimen, "dimensions_um": {"length": 240.0}},
                      metadata=metadata)
    write_dataset(dataset, root, images=np.stack(images), truth_arrays=truth_arrays,
                  extra_files=extra)
    return root


def write_nerf_run(root: Path, *, dataset: Path | None = None, full: bool = True) -> Path:
    """A radiance-field run: metrics, and when ``full`` renders, history, GIF and mesh."""
    root.mkdir(parents=True, exist_ok=True)
    metrics = {"psnr": 33.5, "ssim": 0.981, "mse": 4.5e-4,
               "truth": {"psnr": 34.0, "ssim": 0.985, "mse": 4.0e-4},
               "chamfer_um": 1.2, "views": [{"psnr": 33.0}, {"psnr": 34.0}]}
    (root / "metrics.json").write_text(json.dumps(metrics))
    settings = {"format": "semrecon-nerf-run", "model": "grid", "iterations": 200}
    if dataset is not None:
        settings["dataset"] = str(dataset)
    (root / "run.json").write_text(json.dumps(settings))
    if not full:
        return root
    rng = np.random.default_rng(2)
    (root / "renders").mkdir()
    for view in (1, 3):
        truth = np.clip(0.3 + 0.4 * rng.random(SIZE[::-1]), 0, 1)
        write_image(root / "renders" / f"view_{view:03d}_gt.png", truth)
        write_image(root / "renders" / f"view_{view:03d}_render.png",
                    np.clip(truth + 0.02 * rng.standard_normal(truth.shape), 0, 1))
    # semrecon.nerf.train's history.json: batch curve and held-out probes.
    history = {"train": [{"iteration": int(s), "time_s": s / 10, "loss": 0.1 / (1 + s / 20),
                          "psnr": 20 + s / 20} for s in range(0, 200, 20)],
               "probe": [{"iteration": int(s), "time_s": s / 10, "psnr": 19 + s / 25}
                         for s in range(0, 200, 50)]}
    (root / "history.json").write_text(json.dumps(history))
    frames = [Image.fromarray((rng.random((16, 24)) * 255).astype(np.uint8)) for _ in range(4)]
    frames[0].save(root / "turntable.gif", save_all=True, append_images=frames[1:], loop=0,
                   duration=100)
    # Not the truth mesh's size: a copy of the same file would be drawn only once.
    trimesh.creation.icosphere(2, radius=3600.0).export(root / "mesh.ply")
    np.save(root / "depth_view_001.npy", sphere_depth())
    return root


def write_epi_run(root: Path, *, specimen: str = "cube") -> Path:
    """An EPI run: depth NPY, a point cloud with intensity, a mesh and metrics.json."""
    root.mkdir(parents=True, exist_ok=True)
    depth = sphere_depth()
    np.save(root / "depth.npy", depth)
    v, u = np.nonzero(np.isfinite(depth))
    points = np.column_stack([u * PIXEL_NM, v * PIXEL_NM, -depth[v, u]])
    header = ("ply\nformat ascii 1.0\ncomment units nm\n"
              f"element vertex {len(points)}\nproperty float x\nproperty float y\n"
              "property float z\nproperty uchar intensity\nend_header\n")
    rows = "".join(f"{x:.1f} {y:.1f} {z:.1f} {i % 256}\n" for i, (x, y, z) in enumerate(points))
    (root / "points.ply").write_text(header + rows)
    box = trimesh.creation.box(extents=(47000.0, 47000.0, 47000.0))
    box.export(root / "mesh.ply")
    metrics = {"specimen": specimen, "method": "ding", "depth_rmse_nm": 120.0,
               "depth_mae_nm": 80.0, "mean_error_pct": 2.9, "min_error_pct": 0.3,
               "max_error_pct": 7.5, "mean_side_um": 46.2}
    (root / "metrics.json").write_text(json.dumps(metrics))
    return root


def write_tracking_log(root: Path) -> Path:
    """The acquisition's per-angle tracking log (CSV)."""
    angles = np.arange(0, 360, 10)
    error = 0.3 + 0.1 * np.sin(np.radians(angles))
    lines = ["angle_deg,error_um,error_px"] + [
        f"{a},{e:.4f},{e * 1000 / PIXEL_NM:.4f}" for a, e in zip(angles, error, strict=True)]
    (root / "tracking.csv").write_text("\n".join(lines) + "\n")
    return root


def write_demo(root: Path, *, summary: bool = False) -> Path:
    """A demo-like folder: an acquisition dataset, a radiance-field run, an EPI run; with
    ``summary`` also ``semrecon demo``'s ``demo_summary.json`` and the run's metrics in
    ``eval/`` (as the demo writes them)."""
    dataset = write_tiny_dataset(root / "cantilever-data", acquisition=True)
    write_tracking_log(dataset)
    nerf = write_nerf_run(root / "cantilever-nerf", dataset=dataset)
    write_epi_run(root / "cube-epi")
    if summary:
        (nerf / "eval").mkdir()
        (nerf / "metrics.json").rename(nerf / "eval" / "metrics.json")
        payload = {"format": "semrecon-demo", "settings": {"preset": "tiny", "seed": 0,
                                                           "rotation_size": [96, 72]},
                   "stage_seconds": {"cantilever-data": 3.5, "cantilever-nerf": 12.3},
                   "results": {"cantilever": {"psnr": 33.5, "ssim": 0.981},
                               "cube": {"cube_check_failed": "no outline found."}},
                   "stage_seconds_total": 15.8, "this_call_wall_seconds": 17.0}
        (root / "demo_summary.json").write_text(json.dumps(payload))
    return root
