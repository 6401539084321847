"""Radiance-field figures of issue 6: both models, both scenes, and the L1/MSE ablation.

Cases are ``SCENE:MODEL:LOSS[:retrack]`` (scenes ``cantilever``, ``nanotube``; models ``grid``,
``nanonerf``; losses ``mse``, ``l1``). Each case trains for ``--minutes`` of training time
(probes and checkpoints excluded, as ``semrecon train`` counts it) on a preprocessed
360-view series, then evaluates it with ``semrecon eval``'s code on a stated subset of the
held-out views, and reports:

* held-out PSNR / SSIM / MSE (physics.md §8) against the held-out images after the same
  preprocessing as the training images (the paper's convention), and against the
  simulator's noise-free images;
* Chamfer distance (µm; accuracy + completeness over 2) and F-score at ``--tau-um`` of the
  marching-cubes mesh against ``truth/mesh.ply``, both cropped to the box every training
  view images;
* wall time of training and of evaluation, the process's peak resident memory over the case
  (``VmHWM``, reset before each case);
* the training time at which the held-out probe (4096 fixed random held-out pixels of 24
  held-out views, every 20 s of training; nanonerf: 1024 pixels every 60 s) first reaches
  ``--psnr-goal`` dB (28), linearly interpolated between probes, and per scene the ratio
  nanonerf / grid.

The data (run these first, each under the CPU lock; the virtual SEM's defaults — noise,
texture, control errors — are kept; 20 fast-scan frames averaged per image)::

    semrecon acquire --specimen cantilever --series rotation --step-deg 1 --frames 20 \
        --size 300x300 --out runs/acq_cantilever300
    semrecon preprocess runs/acq_cantilever300 --out runs/nerf_cantilever300 --no-track
    semrecon acquire --specimen nanotube --series rotation --step-deg 1 --frames 20 \
        --size 640x480 --tracking-refine translation --template-half-px 40 \
        --anchor-on-axis --out runs/acq_nanotube360
    semrecon preprocess runs/acq_nanotube360 --out runs/nerf_nanotube640 --no-track  # 21 min

``--no-track`` keeps the anchors the acquisition's tracker measured (0.35 px RMS against the
truth on the cantilever); re-tracking them in the denoised frames with the default template
refinement drifted to 4.4 px RMS. The nanotube turns about its own axis, so its anchor (on
the axis, at the fracture) is tracked with ``--anchor-on-axis``: the row from the
silhouette's midline, the column from an 81×81 px template during the calibration and from
the outline's free end after it (see :mod:`semrecon.tracking.silhouette_axis`); the corner
tracker of the cantilever would follow the outline's corner, which is no material point.

The nanotube is trained on the whole 640×480 frames and scored on the paper's 300×300
rendered region (``--nanotube-region``, default 170,90,300,300: the region round the tracked
anchor that the paper renders). Trained on that crop alone, the field had no limb of the
60 µm tube against the background in any view (the region is 59.8 µm high at 199.4 nm/px),
so nothing fixed the body's radius: its rendered surface lay 3.47 µm (median) from the true
one, against 0.82 µm trained on whole frames, and it scored 24.57 against 27.24 dB on the
same ten held-out views (docs/nerf.md). The held-out probe that times "PSNR 28" then covers
whole frames.

Then every case, one after the other in one process (or a few with ``--case``, merging into
the same JSON; the table printed covers every case in it)::

    flock /tmp/semrecon-cpu.lock python benchmarks/bench_nerf.py --json runs/bench_nerf.json

The grid trains with its default loss, L1 (the MSE cases are Table I's ablation), and the
nanotube's grid with ``SCENE_GRID_SETTINGS``: 3 px voxels (stages of 12, 6 and 3 px; 2137
iterations in 10 minutes where 2 px voxels made 1226 before ``march_until_opaque``, and
higher held-out scores) and ``init_alpha`` 0.999, which starts the first surface on the
hull. docs/nerf.md has the comparison.

Real data (``--case pollen``): the seven Zeiss pollen tilts, imported and registered round the
grain's centre, then trained on six and scored on the 0° view (see :func:`run_pollen`)::

    semrecon import ../shared/data/pollen-tilt/*.tif --out runs/pollen-ds
    semrecon register runs/pollen-ds --out runs/pollen-reg1200 --locate circle \
        --follow-anchor 1200 1200 --segment none --no-null-background
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import os
import time
from pathlib import Path

import numpy as np

from semrecon.core.atomic import atomic_write_json
from semrecon.core.dataset import read_dataset
from semrecon.nerf.config import TrainConfig

SCENES = ("cantilever", "nanotube")
MODELS = ("grid", "nanonerf")
LOSSES = ("mse", "l1")
#: The grid's default loss (``TrainConfig.loss``: L1): its headline cases; the other loss
#: is Table I's ablation.
GRID_LOSS = TrainConfig(model="grid").loss
ABLATION_LOSS = next(loss for loss in LOSSES if loss != GRID_LOSS)
DEFAULT_CASES = (f"cantilever:grid:{GRID_LOSS}", f"nanotube:grid:{GRID_LOSS}",
                 "cantilever:nanonerf:mse", "nanotube:nanonerf:mse",
                 f"cantilever:grid:{ABLATION_LOSS}", f"nanotube:grid:{ABLATION_LOSS}")
#: The grid's settings per scene where they differ from the model's defaults (the flags
#: ``--voxel-px`` and ``--init-alpha`` override them for every scene): the 60 µm tube at
#: 3 px voxels (1 px: 15 M voxels, 23x the cantilever's) started nearly opaque on its hull.
SCENE_GRID_SETTINGS = {"nanotube": {"voxel_px": 3.0, "init_alpha": 0.999}}
TARGETS = {"cantilever": {"psnr": 33.0, "ssim": 0.98}, "nanotube": {"psnr": 29.0, "ssim": 0.93}}
PAPER = {"cantilever": {"psnr": 32.82, "ssim": 0.9788, "mse": 6.733e-4},
         "nanotube": {"psnr": 28.13, "ssim": 0.9167, "mse": 0.0017}}
POLLEN_CASE = "pollen"
DATA = {"cantilever": Path("runs/nerf_cantilever300"), "nanotube": Path("runs/nerf_nanotube640")}
#: The paper's 300×300 rendered region of the nanotube's 640×480 frames (U0, V0, W, H), px.
NANOTUBE_REGION = "170,90,300,300"


def _reset_peak_memory() -> None:
    """Reset the kernel's peak-RSS counter of this process (Linux: clear_refs 5)."""
    with contextlib.suppress(OSError):
        Path("/proc/self/clear_refs").write_text("5")


def _peak_memory_mb() -> float | None:
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        return None
    return None


def time_to_psnr(probe: list[dict], goal: float) -> float | None:
    """Training seconds at which the probe PSNR first reaches ``goal`` (linear between probes)."""
    previous = None
    for point in probe:
        if point["psnr"] >= goal:
            if previous is None or previous["psnr"] >= goal:
                return float(point["time_s"])
            share = (goal - previous["psnr"]) / (point["psnr"] - previous["psnr"])
            return float(previous["time_s"] + share * (point["time_s"] - previous["time_s"]))
        previous = point
    return None


def dataset_settings(root: Path) -> dict:
    """What the benchmark ran on: size, frames averaged, noise settings, preprocessing."""
    dataset = read_dataset(root, check_files=False)
    meta = dataset.metadata or {}
    sem = meta.get("sem_settings") or {}
    source = (meta.get("preprocess") or {}).get("source")
    if not sem and source and (Path(source) / "dataset.json").is_file():
        sem = (read_dataset(source, check_files=False).metadata or {}).get("sem_settings", {})
    keys = ("dose", "frames", "amplifier_sigma", "blur_sigma_px", "gain", "offset")
    return {"dataset": str(root), "frames": len(dataset.frames),
            "size_px": [dataset.camera.width, dataset.camera.height],
            "specimen": (dataset.specimen or {}).get("name"),
            "sem": {k: sem[k] for k in keys if k in sem},
            "preprocess": ((meta.get("preprocess") or {}).get("config")),
            "acquired_from": source}


def truth_anchors_px(root: Path) -> np.ndarray | None:
    """The simulator's true anchor (u₀, v₀) of every frame in this dataset's pixels, or None.

    The acquisition records it in the full frame; each preprocessing step that cropped
    (``extra.preprocess.crop_box``, followed back through ``metadata.preprocess.source``)
    moved the origin.
    """
    dataset = read_dataset(root, check_files=False)
    truth = [(f.extra or {}).get("truth", {}).get("anchor_px") for f in dataset.frames]
    if any(t is None for t in truth):
        return None
    offset = np.zeros((len(truth), 2))
    step = dataset
    while step is not None:
        for i, frame in enumerate(step.frames[:len(truth)]):
            box = ((frame.extra or {}).get("preprocess") or {}).get("crop_box")
            if box:
                offset[i] += box[:2]
        source = ((step.metadata or {}).get("preprocess") or {}).get("source")
        step = (read_dataset(source, check_files=False)
                if source and (Path(source) / "dataset.json").is_file() else None)
    return np.asarray(truth, dtype=float) - offset


def anchor_errors(data: Path, run_dir: Path) -> dict | None:
    """The training views' anchors against the truth (px), as recorded and as trained with.

    RMS per axis (u, v) and the mean, over the training frames; "trained" adds the run's
    learnt (or re-tracked) shifts. None for data without a true anchor.
    """
    truth = truth_anchors_px(data)
    if truth is None:
        return None
    info = json.loads((run_dir / "run.json").read_text())
    dataset = read_dataset(data, check_files=False)
    frames = info["train_frames"]
    recorded = np.array([dataset.frames[i].anchor_px for i in frames]) - truth[frames]
    shifts = info.get("anchor_shifts_px") or {}
    trained = recorded + np.array([shifts.get(str(i), [0.0, 0.0]) for i in frames])

    def summary(error):
        return {"rms_px": np.sqrt(np.mean(np.square(error), axis=0)).tolist(),
                "mean_px": error.mean(0).tolist(),
                "rms_about_mean_px": error.std(0).tolist()}

    return {"frames": len(frames), "recorded": summary(recorded), "trained": summary(trained)}


def run_case(case: str, args, previous: dict | None = None) -> dict:
    import torch

    from semrecon.nerf.config import EvalConfig, parse_region
    from semrecon.nerf.evaluate import evaluate_run
    from semrecon.nerf.train import TrainResult, train_run

    scene, model, loss, *variant = case.split(":")
    # ":retrack": the grid model re-tracks the training views' anchors at 30 % and 60 %.
    retrack = {"retrack_at": (0.3, 0.6)} if variant == ["retrack"] else {}
    data = {"cantilever": args.cantilever, "nanotube": args.nanotube}[scene]
    if not (data / "dataset.json").is_file():
        raise SystemExit(f"bench_nerf: dataset '{data}' is missing; see the commands in "
                         "this script's docstring.")
    torch.set_num_threads(2)
    run_dir = args.work / case.replace(":", "_")
    _reset_peak_memory()
    # NanoNeRF needs seconds per 1024 rays on 2 cores: it probes fewer rays, less often, so
    # that the probes (not counted as training time) do not dominate its wall time.
    probe_settings = {} if model == "grid" else {"probe_rays": 1024, "probe_seconds": 60.0}
    # --voxel-px: the grid's finest voxel (a 60 µm tube fills 15 M voxels of 1 px, 23× the
    # cantilever's, and its grid work and 2.9 GB checkpoints then dominate the iterations)
    grid_settings = {}
    if model == "grid":
        grid_settings.update(SCENE_GRID_SETTINGS.get(scene, {}))
        if args.voxel_px is not None:
            grid_settings["voxel_px"] = args.voxel_px
        if args.anchor_lr is not None:
            grid_settings["anchor_lr"] = args.anchor_lr
        if args.init_alpha is not None:
            # --init-alpha: a denser start puts the first surface where the hull is, and the
            # rays stop there (the nanotube's body: 47 → 18 samples per ray at 2 px voxels).
            grid_settings["init_alpha"] = args.init_alpha
    train_config = TrainConfig(model=model, loss=loss, minutes=args.minutes, threads=2,
                               **probe_settings, **retrack, **grid_settings)
    if args.eval_only:  # re-score a finished run of an earlier call
        earlier = (previous or {}).get(case, {})
        info = json.loads((run_dir / "run.json").read_text())
        history = json.loads((run_dir / "history.json").read_text())
        result = TrainResult(run_dir, info["iterations"], info["train_seconds"], history)
        train_config = TrainConfig.from_dict(info["config"])
        train_wall, train_peak = earlier.get("train_wall_s"), earlier.get("peak_memory_mb")
    else:
        if run_dir.exists():
            import shutil
            shutil.rmtree(run_dir)
        started = time.perf_counter()
        result = train_run(data, run_dir, train_config)
        train_wall = time.perf_counter() - started
        train_peak = _peak_memory_mb()
    # NanoNeRF renders 192 MLP samples per pixel: minutes per 300x300 view on 2 cores, so it
    # is scored on fewer views, without orbits or re-tracked anchors (each of up to three
    # re-tracking rounds renders the view again), and meshed on a coarser lattice.
    fast = model == "grid"
    region = parse_region(args.nanotube_region) if scene == "nanotube" else None
    eval_config = EvalConfig(max_views=args.views if fast else args.nerf_views,
                             pictures=6 if fast else args.nerf_views,
                             orbit=24 if fast else 0, mesh=True,
                             mesh_voxel_px=1.0 if fast else 8.0, tau_um=args.tau_um,
                             align_px=2.0 if fast else 0.0, region=region)
    started = time.perf_counter()
    metrics = evaluate_run(run_dir, eval_config)
    eval_wall = time.perf_counter() - started
    geometry = metrics.get("geometry") or {}
    probe = result.history.get("probe", [])
    return {
        "case": case, "scene": scene, "model": model, "loss": loss,
        "data": dataset_settings(data), "run": str(run_dir),
        "train_config": train_config.to_dict(),
        "iterations": result.iterations, "train_seconds": result.train_seconds,
        "train_wall_s": train_wall, "eval_wall_s": eval_wall,
        "peak_memory_mb": max(filter(None, [train_peak, _peak_memory_mb()]), default=None),
        "peak_memory_note": "VmHWM over training and evaluation (training only if --eval-only "
                            "re-scored it)",
        "scored_region": list(region) if region else None,
        "heldout_views_scored": metrics["views_scored"],
        "heldout_frames": [v["frame"] for v in metrics["views"]],
        "psnr": metrics["psnr"], "ssim": metrics["ssim"], "mse": metrics["mse"],
        "truth": metrics.get("truth"), "aligned": metrics.get("aligned"),
        "probe_final_psnr": probe[-1]["psnr"] if probe else None,
        "time_to_goal_s": time_to_psnr(probe, args.psnr_goal), "psnr_goal": args.psnr_goal,
        "probe": [{"time_s": p["time_s"], "psnr": p["psnr"]} for p in probe],
        "chamfer_um": geometry.get("chamfer_um"), "accuracy_um": geometry.get("accuracy_um"),
        "completeness_um": geometry.get("completeness_um"), "fscore": geometry.get("fscore"),
        "tau_um": geometry.get("tau_um", args.tau_um), "geometry_note": geometry.get("error"),
        "eval_dir": str(run_dir / "eval"),
        "training_anchor_error": anchor_errors(data, run_dir),
    }


def remeasure_geometry(case: str, args, previous: dict) -> dict:
    """Only the mesh of a finished case again (``--geometry-only``): Chamfer and F-score
    after a change to the meshing; everything else of the stored figures is kept."""
    from semrecon.nerf.config import EvalConfig, parse_region
    from semrecon.nerf.evaluate import _geometry, _truth_mesh_nm
    from semrecon.nerf.run import load_run

    entry = dict(previous[case])
    run = load_run(args.work / case.replace(":", "_"))
    fast = entry["model"] == "grid"
    config = EvalConfig(mesh_voxel_px=1.0 if fast else 8.0, tau_um=args.tau_um)
    if entry["scene"] == "nanotube":  # the mesh is cropped to the scored region's box
        run.config = dataclasses.replace(run.config,
                                         region=parse_region(args.nanotube_region))
    out = run.root / "eval"
    started = time.perf_counter()
    geometry = _geometry(run, config, out, _truth_mesh_nm(run.dataset)) or {}
    metrics_path = out / "metrics.json"
    if metrics_path.is_file():
        metrics = json.loads(metrics_path.read_text())
        metrics["geometry"] = geometry
        atomic_write_json(metrics_path, metrics)
    entry.update({k: geometry.get(k) for k in ("chamfer_um", "accuracy_um",
                                               "completeness_um", "fscore")})
    entry["geometry_note"] = geometry.get("error")
    entry["geometry_remeasured_s"] = time.perf_counter() - started
    return entry


def run_pollen(args) -> dict:
    """Real data: train on six of the seven registered pollen tilts, predict the 0° view.

    Scored on the grain (a disk of 0.95 × the fitted outline radius round the registered
    anchor) against the held-out image, beside the trivial predictor "nearest training view,
    registered" (the registration crops every tilt round the grain's centre, so the nearest
    tilt's image is that predictor as it stands; both ±3° neighbours are scored).
    """
    import torch

    from semrecon.metrics.image import image_metrics
    from semrecon.nerf.pictures import colour_depth, panel, write_png
    from semrecon.nerf.run import load_run
    from semrecon.nerf.scene import load_target
    from semrecon.nerf.train import train_run

    data = args.pollen
    if not (data / "dataset.json").is_file():
        raise SystemExit(f"bench_nerf: dataset '{data}' is missing; see the commands in "
                         "this script's docstring.")
    torch.set_num_threads(2)
    dataset = read_dataset(data)
    tilts = [f.tilt_deg for f in dataset.frames]
    held = int(np.argmin(np.abs(tilts)))
    run_dir = args.work / "pollen_grid"
    if run_dir.exists():
        import shutil
        shutil.rmtree(run_dir)
    _reset_peak_memory()
    # No silhouettes (the grain sits on a substrate that fills every image): the occupancy
    # starts as the whole box, so it starts nearly transparent and the rays reach the surface.
    config = TrainConfig(model="grid", minutes=args.pollen_minutes, holdout=(held,),
                         voxel_px=args.pollen_voxel_px, init_alpha=0.05, threads=2)
    started = time.perf_counter()
    result = train_run(data, run_dir, config)
    train_wall = time.perf_counter() - started
    # No evaluate_run here: its orbits at 1200×1200 px (12 views on each of three tilts)
    # ran > 20 min after a 10-min render of the held-out view on 2 cores (this stop), and
    # the one view this case scores is rendered below, with its depth, for the panel.
    run = load_run(run_dir)
    render = run.render_view(held)
    target = load_target(dataset, held)
    frame = dataset.frames[held]
    radius = 0.95 * float(frame.extra["preprocess"]["radius_px"])
    rows, columns = np.mgrid[:target.shape[0], :target.shape[1]]
    grain = np.hypot(columns - frame.anchor_px[0], rows - frame.anchor_px[1]) <= radius
    scores = {"nerf": image_metrics(render["intensity"], target, grain)}
    train = [i for i in range(len(tilts)) if i != held]
    gap = min(abs(tilts[i] - tilts[held]) for i in train)
    nearest = [i for i in train if abs(abs(tilts[i] - tilts[held]) - gap) < 1e-6]
    for index in nearest:
        scores[f"nearest_{tilts[index]:+.0f}deg"] = image_metrics(
            load_target(dataset, index), target, grain)
    best = max((k for k in scores if k != "nerf"), key=lambda k: scores[k]["psnr"])
    out = run_dir / "eval"
    error = np.clip(4 * np.abs(render["intensity"] - target), 0, 1)
    trivial = load_target(dataset, nearest[0])
    tiles = [(target, f"held-out {tilts[held]:+.0f} deg"), (render["intensity"], "render"),
             (error, "|render error| x4"),
             (trivial, f"nearest {tilts[nearest[0]]:+.0f} deg"),
             (np.clip(4 * np.abs(trivial - target), 0, 1), "|nearest error| x4"),
             (colour_depth(render["depth_nm"]), "depth")]
    small = [(t[::2, ::2], c) for t, c in tiles]
    write_png(out / "pollen_heldout.png", panel(small))
    write_png(out / f"view_{held:04d}_render.png", render["intensity"])
    write_png(out / f"view_{held:04d}_gt.png", target)
    return {
        "case": f"pollen:grid:{config.loss}", "scene": "pollen", "model": "grid",
        "loss": config.loss,
        "data": {"dataset": str(data), "frames": len(tilts), "tilts_deg": tilts,
                 "size_px": [dataset.camera.width, dataset.camera.height]},
        "held_out_frame": held, "held_out_tilt_deg": tilts[held],
        "grain_mask": f"disk r = {radius:.0f} px round the registered anchor "
                      f"({int(grain.sum())} px)",
        "train_config": config.to_dict(), "iterations": result.iterations,
        "train_seconds": result.train_seconds, "train_wall_s": train_wall,
        "peak_memory_mb": _peak_memory_mb(), "scores": scores, "trivial_best": best,
        "beats_trivial": bool(scores["nerf"]["psnr"] > scores[best]["psnr"]
                              and scores["nerf"]["ssim"] > scores[best]["ssim"]),
        "pictures": [str(out / "pollen_heldout.png")], "eval_dir": str(out),
    }


def _fmt(value, spec: str) -> str:
    return "—" if value is None else format(value, spec)


def table(cases: dict) -> str:
    """The benchmark table of every case in the JSON, with targets and the paper."""
    pollen = cases.get(POLLEN_CASE)
    cases = {k: v for k, v in cases.items() if k != POLLEN_CASE}
    lines = ["case                              iters  train s  PSNR   SSIM    MSE       "
             "truth PSNR/SSIM   aligned PSNR/SSIM  Chamfer µm  F@τ    t→PSNR28 s  peak MB  "
             "views"]
    for key in sorted(cases, key=lambda k: (k.split(":")[0], k.split(":")[1], k)):
        c = cases[key]
        truth = c.get("truth") or {}
        aligned = c.get("aligned") or {}
        lines.append(
            f"{key:32s} {c['iterations']:6d} {c['train_seconds']:7.0f}  "
            f"{_fmt(c['psnr'], '5.2f')}  {_fmt(c['ssim'], '.4f')}  {_fmt(c['mse'], '.2e')}  "
            f"{_fmt(truth.get('psnr'), '5.2f')}/{_fmt(truth.get('ssim'), '.4f')}     "
            f"{_fmt(aligned.get('psnr'), '5.2f')}/{_fmt(aligned.get('ssim'), '.4f')}      "
            f"{_fmt(c['chamfer_um'], '7.3f')}    {_fmt(c['fscore'], '.3f')}  "
            f"{_fmt(c['time_to_goal_s'], '8.0f')}    {_fmt(c['peak_memory_mb'], '6.0f')}  "
            f"{c['heldout_views_scored']}")
    lines.append("")
    for scene in SCENES:
        grid = cases.get(f"{scene}:grid:{GRID_LOSS}")
        nerf = cases.get(f"{scene}:nanonerf:mse")
        target, paper = TARGETS[scene], PAPER[scene]
        for name in (f"{scene}:grid:{GRID_LOSS}", f"{scene}:grid:{GRID_LOSS}:retrack"):
            run = cases.get(name)
            if not run:
                continue
            for label, figures in (("held-out anchors as recorded", run),
                                   ("held-out anchors re-tracked on the render",
                                    run.get("aligned"))):
                if not figures:
                    continue
                met = figures["psnr"] >= target["psnr"] and figures["ssim"] >= target["ssim"]
                lines.append(f"{name}, {label}: PSNR {figures['psnr']:.2f} / SSIM "
                             f"{figures['ssim']:.4f} in {run['train_seconds'] / 60:.1f} min; "
                             f"target ≥ {target['psnr']} / ≥ {target['ssim']}: "
                             f"{'MET' if met else 'NOT MET'} (paper {paper['psnr']} / "
                             f"{paper['ssim']} after 14 h on a GPU)")
        if grid and nerf:
            tg, tn = grid["time_to_goal_s"], nerf["time_to_goal_s"]
            if tg is not None and tn is not None:
                ratio = f"nanonerf/grid = {tn / tg:.1f}x"
            elif tg is not None:
                ratio = (f"nanonerf did not reach it in {nerf['train_seconds']:.0f} s: ratio "
                         f"> {nerf['train_seconds'] / tg:.0f}x")
            else:
                ratio = "grid did not reach it"
            lines.append(f"{scene}: time to held-out probe PSNR {grid['psnr_goal']:g} dB: grid "
                         f"{_fmt(tg, '.0f')} s, nanonerf {_fmt(tn, '.0f')} s; {ratio}")
        mse, l1 = (cases.get(f"{scene}:grid:{loss}") for loss in ("mse", "l1"))
        if mse and l1:
            lines.append(f"{scene}: Table I ablation (grid): MSE {mse['psnr']:.2f} dB / "
                         f"{mse['ssim']:.4f}, L1 {l1['psnr']:.2f} dB / {l1['ssim']:.4f}")
    if pollen:
        nerf = pollen["scores"]["nerf"]
        lines.append(f"pollen (real, held-out {pollen['held_out_tilt_deg']:+.0f}° view, "
                     f"{pollen['grain_mask']}): grid PSNR {nerf['psnr']:.2f} / SSIM "
                     f"{nerf['ssim']:.4f} after {pollen['train_seconds'] / 60:.1f} min")
        for name, score in pollen["scores"].items():
            if name != "nerf":
                lines.append(f"  trivial {name}: PSNR {score['psnr']:.2f} / SSIM "
                             f"{score['ssim']:.4f}")
        lines.append(f"  beats the best trivial predictor on both: {pollen['beats_trivial']}")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--json", type=Path, help="merge the figures into this JSON file")
    parser.add_argument("--case", action="append", default=None,
                        help="SCENE:MODEL:LOSS, e.g. cantilever:grid:l1 (repeatable; "
                             "default: all six)")
    parser.add_argument("--minutes", type=float, default=10.0,
                        help="training minutes per case (default 10)")
    parser.add_argument("--views", type=int, default=30,
                        help="held-out views scored for the grid model, evenly spread "
                             "(default 30 of the 300)")
    parser.add_argument("--nerf-views", type=int, default=1,
                        help="held-out views scored for nanonerf (default 1: minutes each)")
    parser.add_argument("--voxel-px", type=float, default=None,
                        help="the grid model's finest voxel for every scene (px; default "
                             "the model's, 1, and 3 for the nanotube)")
    parser.add_argument("--init-alpha", type=float, default=None,
                        help="the grid model's initial opacity of one coarsest voxel inside "
                             "the hull for every scene (default the model's, 0.9, and 0.999 "
                             "for the nanotube)")
    parser.add_argument("--anchor-lr", type=float, default=None,
                        help="the grid model's anchor refinement (px per step; default the "
                             "model's, 0: off)")
    parser.add_argument("--tau-um", type=float, default=1.0, help="F-score threshold (µm)")
    parser.add_argument("--psnr-goal", type=float, default=28.0)
    parser.add_argument("--cantilever", type=Path, default=DATA["cantilever"])
    parser.add_argument("--nanotube", type=Path, default=DATA["nanotube"])
    parser.add_argument("--nanotube-region", default=NANOTUBE_REGION, metavar="U0,V0,W,H",
                        help="pixel region of the nanotube's frames that is scored (default "
                             "the paper's 300x300, %(default)s)")
    parser.add_argument("--work", type=Path, default=Path("runs/bench_nerf"),
                        help="where the runs are written")
    parser.add_argument("--pollen", type=Path, default=Path("runs/pollen-reg1200"),
                        help="the registered pollen tilt series (case 'pollen')")
    parser.add_argument("--pollen-minutes", type=float, default=8.0,
                        help="training minutes for the pollen case (default 8)")
    parser.add_argument("--pollen-voxel-px", type=float, default=4.0,
                        help="finest voxel of the pollen case (px; default 4)")
    parser.add_argument("--eval-only", action="store_true",
                        help="re-evaluate the finished runs of the cases (no training)")
    parser.add_argument("--geometry-only", action="store_true",
                        help="re-measure only the meshes (Chamfer, F-score) of the finished "
                             "runs of the cases")
    parser.add_argument("--table-only", action="store_true",
                        help="print the table of --json and run nothing")
    args = parser.parse_args()
    cases = list(args.case or DEFAULT_CASES)
    for case in cases:
        if case == POLLEN_CASE:
            continue
        parts = case.split(":")
        if len(parts) not in (3, 4) or parts[0] not in SCENES or parts[1] not in MODELS \
                or parts[2] not in LOSSES or parts[3:] not in ([], ["retrack"]):
            parser.error(f"--case must be SCENE:MODEL:LOSS[:retrack] with SCENE in {SCENES}, "
                         f"MODEL in {MODELS}, LOSS in {LOSSES}; got {case!r}")
    stored = {}
    if args.json and args.json.is_file():
        stored = json.loads(args.json.read_text()).get("cases", {})
    if not args.table_only:
        os.environ.setdefault("SEMRECON_PROGRESS", "0")
        args.work.mkdir(parents=True, exist_ok=True)
        for case in cases:
            print(f"== {case}: {args.minutes:g} min of training", flush=True)
            if args.geometry_only:
                stored[case] = remeasure_geometry(case, args, stored)
            else:
                stored[case] = (run_pollen(args) if case == POLLEN_CASE
                                else run_case(case, args, stored))
            if args.json:  # merge with what other processes wrote meanwhile
                latest = (json.loads(args.json.read_text()).get("cases", {})
                          if args.json.is_file() else {})
                stored = {**latest, **{k: v for k, v in stored.items() if k in cases}}
                atomic_write_json(args.json, {
                    "benchmark": "bench_nerf", "machine": f"{os.cpu_count()} CPUs visible, "
                    "torch threads 2", "convention": "PSNR = 10 log10(1/MSE) on [0, 1]; SSIM "
                    "11x11 Gaussian sigma 1.5 K1 0.01 K2 0.03; held-out views after the same "
                    "preprocessing as the training images", "cases": stored})
            summary = {k: stored[case].get(k) for k in ("psnr", "ssim", "mse", "chamfer_um",
                                                         "fscore", "time_to_goal_s",
                                                         "scores")}
            print(json.dumps({case: summary}, default=float), flush=True)
    print(table(stored))


if __name__ == "__main__":
    main()
