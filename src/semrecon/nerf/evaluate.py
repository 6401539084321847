"""``semrecon eval RUN``: held-out metrics, pictures, novel views, turntable and mesh.

Metrics follow physics.md §8 (PSNR = 10·log10(1/MSE) on [0, 1]; SSIM with an 11×11 Gaussian
window, σ = 1.5, K1 = 0.01, K2 = 0.03), per held-out view and their mean, against the
held-out images as stored in the dataset — i.e. after the same preprocessing as the training
images (NLM, background nulling), as the paper evaluates. For simulated data the same
figures are also given against the simulator's noise-free image (``truth``), with its
background nulled by the true mask, since the training images' background is nulled too.

Outputs in ``RUN/eval/``: ``metrics.json``; ``heldout_*.png`` (image | render | error ×4 |
depth) and, per drawn view, ``view_NNNN_render.png`` / ``view_NNNN_gt.png`` /
``view_NNNN_depth.png`` with ``depth_NNNN.npy`` (nm along the ray); ``orbit_images.png``
and ``orbit_depth.png`` (novel views round the full orbit and off the rotation axis,
NanoNeRF Fig. 9); ``turntable.gif``; ``mesh.ply`` (marching cubes of
the density, nm) compared with the simulator's true mesh by Chamfer distance and F-score,
and the held-out renders' first surface (their depth maps in {W}) by its distance to that
mesh (``visible_surface``).
"""

from __future__ import annotations

import dataclasses
import math
import os
import time
from pathlib import Path

import numpy as np
import torch
import trimesh
from scipy import ndimage

from semrecon.core.atomic import atomic_write_json, save_npy_atomic
from semrecon.core.images import read_image, read_mask
from semrecon.core.progress import progress
from semrecon.core.records import Dataset
from semrecon.geometry import project_points
from semrecon.mesh.marching import density_to_mesh
from semrecon.mesh.ply import read_ply, write_ply
from semrecon.metrics.geometry import mesh_metrics, surface_point_metrics
from semrecon.metrics.image import image_metrics
from semrecon.nerf.config import EvalConfig
from semrecon.nerf.orbit import orbit_views
from semrecon.nerf.pictures import colour_depth, contact_sheet, panel, write_gif, write_png
from semrecon.nerf.retrack import image_shift_px
from semrecon.nerf.run import LoadedRun, load_run
from semrecon.nerf.scene import crop_uv, frame_rays_nm, load_target

__all__ = ["EvalConfig", "align_anchor", "density_mesh", "evaluate_run", "fill_enclosed_voids",
           "heldout_metrics", "observed_box_nm", "surface_points_nm", "visible_surface"]

CONVENTION = ("PSNR = 10 log10(1/MSE), images in [0, 1]; SSIM: 11x11 Gaussian window, "
              "sigma 1.5, K1 0.01, K2 0.03 (scikit-image, population covariance); mean over "
              "the held-out views")


def _spread(items: list[int], count: int | None) -> list[int]:
    if count is None or count >= len(items):
        return list(items)
    picks = np.linspace(0, len(items) - 1, count).round().astype(int)
    return [items[i] for i in sorted(set(picks))]


def _truth_target(dataset: Dataset, index: int, region) -> np.ndarray | None:
    """The noise-free image with its background nulled by the true mask."""
    frame = dataset.frames[index]
    if frame.truth_image is None:
        return None
    image = read_image(dataset.path_of(frame.truth_image))
    if frame.truth_mask is not None:
        path = dataset.path_of(frame.truth_mask)
        mask = np.load(path) > 0 if path.suffix == ".npy" else read_mask(path)
        image = np.where(mask, image, 0.0).astype(np.float32)
    if region is not None:
        u0, v0, w, h = region
        image = image[v0:v0 + h, u0:u0 + w]
    return image


def align_anchor(run: LoadedRun, index: int, render: dict, target: np.ndarray,
                 max_shift_px: float, rounds: int = 3) -> tuple[dict, np.ndarray]:
    """Re-render frame ``index`` with its anchor moved so the render lines up with its image.

    Under the affine SEM a shift of the anchor (u₀, v₀) (eq. 9) translates the whole
    rendering, so this is anchor tracking against the model's own rendering instead of a
    template: it uses the held-out image exactly as the tracker that measured the recorded
    anchor did, and nothing else. Shifts beyond ``max_shift_px`` are refused (the recorded
    anchor and its render are returned).
    """
    recorded = np.asarray(run.dataset.frames[index].anchor_px, dtype=float)
    anchor, best = recorded.copy(), render
    for _ in range(rounds):
        shift = image_shift_px(best["intensity"], target)
        if not np.all(np.isfinite(shift)) or np.hypot(*(anchor + shift - recorded)) > \
                max_shift_px:
            break
        anchor = anchor + shift
        best = run.render_view(index, anchor_px=anchor)
    return best, anchor - recorded


#: Rendered surface points kept per held-out view for :func:`visible_surface`.
_SURFACE_POINTS_PER_VIEW = 20_000


def surface_points_nm(run: LoadedRun, index: int, depth_nm: np.ndarray) -> np.ndarray:
    """The rendered first surface of frame ``index`` in {W} (nm), (N, 3), finite depths only.

    ``depth_nm`` is :meth:`LoadedRun.render_view`'s depth (H, W of the run's region) along
    the frame's own rays (recorded pose and anchor, eq. 8–9).
    """
    origins, directions = frame_rays_nm(run.dataset, index, region=run.config.region)
    depth = np.asarray(depth_nm, dtype=np.float64).ravel()
    seen = np.isfinite(depth)
    return origins[seen] + depth[seen, None] * directions[seen]


def heldout_metrics(run: LoadedRun, frames: list[int], *, keep: set[int] = frozenset(),
                    align_px: float = 0.0, surface: list | None = None
                    ) -> tuple[list[dict], dict[int, dict]]:
    """Per-view metrics (and the renders of the frames in ``keep``).

    With ``align_px`` > 0 each row also holds ``aligned``: the same figures after
    :func:`align_anchor` (and the anchor shift it found, px). A ``surface`` list receives
    each view's rendered surface points (nm, at most ``_SURFACE_POINTS_PER_VIEW``, evenly
    strided).
    """
    rows, kept = [], {}
    for index in progress(frames, desc="held-out views", unit="view"):
        render = run.render_view(index)
        if surface is not None:
            points = surface_points_nm(run, index, render["depth_nm"])
            stride = max(1, -(-len(points) // _SURFACE_POINTS_PER_VIEW))
            surface.append(points[::stride])
        target = load_target(run.dataset, index, run.config.region)
        row = {"frame": index, "angle_deg": run.dataset.frames[index].angle_deg,
               "tilt_deg": run.dataset.frames[index].tilt_deg,
               **image_metrics(render["intensity"], target)}
        truth = _truth_target(run.dataset, index, run.config.region)
        if truth is not None:
            row["truth"] = image_metrics(render["intensity"], truth)
        if align_px > 0:
            aligned, shift = align_anchor(run, index, render, target, align_px)
            row["aligned"] = {**image_metrics(aligned["intensity"], target),
                              "shift_px": shift.tolist()}
            if truth is not None:
                row["aligned"]["truth"] = image_metrics(aligned["intensity"], truth)
        rows.append(row)
        if index in keep:
            kept[index] = {**render, "target": target, "truth": truth}
    return rows, kept


def _mean(rows: list[dict], key: str, nested: str | None = None) -> float | None:
    values = [(r[nested] if nested else r)[key] for r in rows if (nested is None or nested in r)]
    return float(np.mean(values)) if values else None


def observed_box_nm(run: LoadedRun) -> tuple[np.ndarray, np.ndarray]:
    """The part of the scene box every training view images (nm): where geometry is judged.

    Found on a 64³ grid of the box: the bounding box of the points that project inside the
    (region of the) image in all training frames.
    """
    dataset, box = run.dataset, run.box
    axes = [np.linspace(lo, hi, 64) for lo, hi in zip(box.lower_nm, box.upper_nm, strict=True)]
    points = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    inside = np.ones(len(points), dtype=bool)
    u0, v0, w, h = run.config.region or (0, 0, dataset.camera.width, dataset.camera.height)
    for index in run.train_frames:
        frame = dataset.frames[index]
        uv, _ = project_points(dataset.camera, frame.pose, points, anchor_px=frame.anchor_px)
        inside &= ((uv[:, 0] >= u0) & (uv[:, 0] <= u0 + w - 1) & (uv[:, 1] >= v0)
                   & (uv[:, 1] <= v0 + h - 1))
    if not inside.any():
        return box.lower_nm, box.upper_nm
    return points[inside].min(0), points[inside].max(0)


def fill_enclosed_voids(volume: np.ndarray, level: float) -> np.ndarray:
    """``volume`` with every region below ``level`` that does not reach the volume's border
    (6-connected) raised to ``2 · level``: the cavities that the solid encloses."""
    below = volume < level
    regions, count = ndimage.label(below)
    if count == 0:
        return volume
    faces = [regions[0], regions[-1], regions[:, 0], regions[:, -1], regions[:, :, 0],
             regions[:, :, -1]]
    open_regions = np.unique(np.concatenate([f.ravel() for f in faces]))
    enclosed = below & ~np.isin(regions, open_regions)
    return np.where(enclosed, np.float32(2.0 * level), volume)


def density_mesh(run: LoadedRun, *, voxel_px: float = 1.0, chunk: int = 1 << 17
                 ) -> trimesh.Trimesh:
    """Marching cubes of the learned density over the run's clip box, vertices in nm.

    The level is σ = ln 2 per :attr:`~semrecon.nerf.run.LoadedRun.surface_length_scene`:
    where one pixel's length of the field is half opaque, or one voxel's for a grid coarser
    than the pixels (its surfaces cannot be sharper than a voxel, so a per-pixel level
    would miss them where they are thin). Voids that the solid encloses entirely are filled
    first: no ray can reach them, so their density is not a measurement (the grid model
    prunes such hidden cells, which would otherwise leave an inner surface in every thick
    specimen).
    """
    clip = run.clip
    lower = run.box.to_scene(clip.lower_nm[None])[0]
    upper = run.box.to_scene(clip.upper_nm[None])[0]
    spacing = voxel_px * run.pixel_scene
    counts = np.maximum(np.ceil((upper - lower) / spacing).astype(int) + 1, 2)
    axes = [torch.linspace(lo, lo + (n - 1) * spacing, int(n), dtype=torch.float32)
            for lo, n in zip(lower, counts, strict=True)]
    grid = torch.stack(torch.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    values = []
    for start in range(0, len(grid), chunk):
        values.append(run.model.density(grid[start:start + chunk].to(run.device)).cpu())
    volume = torch.cat(values).reshape(*counts).numpy()
    level = math.log(2.0) / run.surface_length_scene
    volume = fill_enclosed_voids(volume, level)
    mesh = density_to_mesh(volume, level, origin=lower, spacing=spacing)
    if len(mesh.faces):
        mesh.vertices = run.box.to_nm(mesh.vertices)
    return mesh


def _pictures(run: LoadedRun, kept: dict[int, dict], out: Path) -> list[str]:
    written = []
    for index, item in sorted(kept.items()):
        error = np.clip(4.0 * np.abs(item["intensity"] - item["target"]), 0.0, 1.0)
        angle = run.dataset.frames[index].angle_deg
        title = f"{angle:.0f} deg" if angle is not None else f"frame {index}"
        tiles = [(item["target"], f"held-out {title}"), (item["intensity"], "render"),
                 (error, "|error| x4"), (colour_depth(item["depth_nm"]), "depth")]
        if item["truth"] is not None:
            tiles.insert(1, (item["truth"], "noise-free truth"))
        name = f"heldout_{index:04d}.png"
        write_png(out / name, panel(tiles))
        # The same view as plain images, named so that `semrecon report` pairs them.
        write_png(out / f"view_{index:04d}_render.png", item["intensity"])
        write_png(out / f"view_{index:04d}_gt.png", item["target"])
        write_png(out / f"view_{index:04d}_depth.png", colour_depth(item["depth_nm"]))
        written.append(name)
    return written


def _orbit(run: LoadedRun, config: EvalConfig, out: Path) -> dict:
    views = orbit_views(run.dataset, count=config.orbit, tilts_deg=config.tilts_deg,
                        reference=run.train_frames[0])
    renders = {}
    for view in progress(views, desc="novel views", unit="view"):
        renders[view.name] = (view, run.render_view(view.reference, view.pose))
    all_depth = np.concatenate([r["depth_nm"].ravel() for _, r in renders.values()])
    if np.isfinite(all_depth).any():
        low, high = np.nanpercentile(all_depth, [1, 99])
    else:
        low, high = 0.0, 1.0
    tilts = (0.0, *config.tilts_deg)
    columns = max(1, min(12, config.orbit))
    image_rows, depth_rows = [], []
    for tilt in tilts:
        row_views = [v for v, _ in renders.values() if v.tilt_deg == tilt]
        chosen = _spread(list(range(len(row_views))), columns)
        image_rows.append([(renders[row_views[i].name][1]["intensity"],
                            f"{row_views[i].angle_deg:.0f}/{tilt:+.0f}") for i in chosen])
        depth_rows.append([(colour_depth(renders[row_views[i].name][1]["depth_nm"], low, high),
                            f"{row_views[i].angle_deg:.0f}/{tilt:+.0f}") for i in chosen])
    write_png(out / "orbit_images.png", contact_sheet(image_rows))
    write_png(out / "orbit_depth.png", contact_sheet(depth_rows))
    turntable = [r["intensity"] for v, r in renders.values() if v.tilt_deg == 0.0]
    write_gif(out / "turntable.gif", turntable, seconds_per_frame=0.08)
    return {"views": len(views), "per_orbit": config.orbit, "tilts_deg": list(tilts),
            "depth_range_nm": [float(low), float(high)],
            "files": ["orbit_images.png", "orbit_depth.png", "turntable.gif"]}


def _truth_mesh_nm(dataset: Dataset) -> trimesh.Trimesh | None:
    """The simulator's true mesh of the dataset, vertices in nm (None if it has none)."""
    if dataset.truth_mesh is None:
        return None
    truth = read_ply(dataset.path_of(dataset.truth_mesh))
    scale = 1000.0 if (truth.units or "nm") in ("um", "µm") else 1.0
    return trimesh.Trimesh(truth.vertices * scale, truth.faces, process=False)


def _geometry(run: LoadedRun, config: EvalConfig, out: Path,
              truth_mesh: trimesh.Trimesh | None) -> dict | None:
    mesh = density_mesh(run, voxel_px=config.mesh_voxel_px)
    if len(mesh.faces) == 0:
        return {"error": "the density never reaches the surface level; no mesh"}
    write_ply(out / "mesh.ply", mesh.vertices, mesh.faces, units="nm",
              comments=(f"semrecon radiance field ({run.config.model}), marching cubes at "
                        f"sigma = ln2 per {run.surface_length_scene / run.pixel_scene:g} px",))
    result: dict = {"mesh": "mesh.ply", "vertices": len(mesh.vertices),
                    "triangles": len(mesh.faces)}
    if truth_mesh is None:
        return result
    lower, upper = observed_box_nm(run)
    metrics = mesh_metrics(mesh, truth_mesh, tau_um=config.tau_um, box_nm=(lower, upper))
    result.update(metrics)
    result["compared_box_nm"] = [lower.tolist(), upper.tolist()]
    result["note"] = ("both surfaces cropped to the box every training view images, "
                      "sampled uniformly (200k points each)")
    return result


def visible_surface(points_nm: list[np.ndarray], truth_mesh: trimesh.Trimesh | None,
                    config: EvalConfig) -> dict | None:
    """The held-out renders' first surface (depth where opacity ≥ 0.5) against the true
    mesh (nm): what the images constrain, unlike the density mesh's inside (simulated
    data; None without a true mesh)."""
    if truth_mesh is None or not points_nm:
        return None
    points = np.concatenate(points_nm)
    if len(points) == 0:
        return {"error": "no held-out render reaches opacity 0.5 anywhere"}
    result = surface_point_metrics(points, truth_mesh, tau_um=config.tau_um)
    result["note"] = ("distance from each held-out view's rendered depth (where its opacity "
                      "≥ 0.5, recorded pose and anchor) to the true surface; one-sided")
    return result


def evaluate_run(run_dir: str | os.PathLike, config: EvalConfig | None = None, *,
                 device: str | None = None) -> dict:
    """Evaluate a run and write ``RUN/eval/`` (see the module notes); returns the metrics."""
    config = EvalConfig() if config is None else config
    started = time.perf_counter()
    run = load_run(run_dir, device=device)
    if config.region is not None:  # score another region than the one trained on
        crop_uv(run.dataset.camera.width, run.dataset.camera.height, config.region)  # checks
        run.config = dataclasses.replace(run.config, region=tuple(config.region))
    out = run.root / "eval"
    out.mkdir(parents=True, exist_ok=True)
    frames = _spread(run.test_frames, config.max_views)
    drawn = set(_spread(frames, config.pictures)) if config.pictures else set()
    surface: list[np.ndarray] = []
    rows, kept = heldout_metrics(run, frames, keep=drawn, align_px=config.align_px,
                                 surface=surface if config.mesh else None)
    metrics: dict = {
        "model": run.config.model, "run": str(run.root), "dataset": run.info["dataset"],
        "iterations": run.info.get("iterations"), "train_seconds": run.info.get("train_seconds"),
        "convention": CONVENTION, "views_scored": len(rows),
        "region": None if run.config.region is None else list(run.config.region),
        "psnr": _mean(rows, "psnr"), "ssim": _mean(rows, "ssim"), "mse": _mean(rows, "mse"),
    }
    if any("truth" in r for r in rows):
        metrics["truth"] = {k: _mean(rows, k, "truth") for k in ("psnr", "ssim", "mse")}
    aligned = [r["aligned"] for r in rows if "aligned" in r]
    if aligned:
        metrics["aligned"] = {
            **{k: _mean(aligned, k) for k in ("psnr", "ssim", "mse")},
            "shift_px_rms": float(np.sqrt(np.mean([np.sum(np.square(a["shift_px"]))
                                                   for a in aligned]))),
            "note": "held-out anchors re-tracked against the model's render (align_anchor), "
                    f"shifts up to {config.align_px:g} px",
        }
        if any("truth" in a for a in aligned):
            metrics["aligned"]["truth"] = {k: _mean(aligned, k, "truth")
                                           for k in ("psnr", "ssim", "mse")}
    metrics["views"] = rows
    metrics["pictures"] = _pictures(run, kept, out)
    for index, item in kept.items():
        save_npy_atomic(out / f"depth_{index:04d}.npy", item["depth_nm"])
    if config.orbit > 0:
        metrics["orbit"] = _orbit(run, config, out)
    if config.mesh:
        truth_mesh = _truth_mesh_nm(run.dataset)  # read once: both comparisons use it
        metrics["geometry"] = _geometry(run, config, out, truth_mesh)
        visible = visible_surface(surface, truth_mesh, config)
        if visible is not None:
            metrics["visible_surface"] = visible
    metrics["eval_seconds"] = time.perf_counter() - started
    atomic_write_json(out / "metrics.json", metrics)
    return metrics

