"""Virtual SEM: time per frame of every pipeline specimen, series times, noise beside real images.

Prints (and with ``--json FILE`` writes):

* the median time per 640×480 frame, with the default settings (20 fast-scan frames
  averaged, texture on), of every specimen the pipelines image, each at its pipeline's
  camera:

  - the AFM cantilever and the carbon nanotube (NanoNeRF): rotation views about the
    paper's axis under its affine J at 1000× (≈199 nm/px), 9 views over 360°;
  - Ding's multihole cube: the central projection at Ding's settings (L = 21.2 + 5 mm,
    397 nm/px), 5 positions over the 65 µm path of the 130-image linear series;
  - the pillar array: the central projection of ``bench_epi.py``'s pillar series
    (L = 12.8 + 5 mm, 198.4 nm/px), 5 positions over its 60 µm path;

  and the cantilever at 300×300 (NanoNeRF's crops);
* the wall time of ``simulate_rotation_series`` for 360 frames of the cantilever at 300×300,
  including the truth mesh, all truth files, the contact sheet and validation (one process);
* the wall time of ``simulate_linear_series`` for Ding's 130 frames of the cube at 640×480
  with two worker processes (both cores), i.e. the throughput per frame;
* the noise level: the wavelet estimate σ (``skimage.restoration.estimate_sigma``) on flat
  substrate of the real Zeiss SE2 pollen images and of a simulated flat substrate with the
  default settings, each as σ / signal.

Targets (issue 3, on the 2-core machine): ≤ 1 s per 640×480 frame, the 360-frame series in
≤ 3 minutes. Run under the CPU lock::

    flock /tmp/semrecon-cpu.lock python benchmarks/bench_simulate.py --json bench.json

Rays march by segment tracing where a specimen bounds its SDF's slope along rays (the
nanotube, the pillars, the multihole cube's pixel rays;
:func:`semrecon.sem.marching.segment_trace`), else by sphere tracing.
``--compare-plain`` also times every 640×480 view with plain sphere tracing
(``SEMRECON_SEGMENT_TRACING=0``) and prints how much the noise-free images differ between
the two (max and RMS |Δ| of the clean image, beside the noise σ of the recorded one).

``--frames-only`` skips the series and the noise (the per-frame figures alone);
``--figure PNG`` also writes one simulated 640×480 frame of each pipeline specimen (and of
the surface particles) beside crops of the real pollen SE2 images at the same display scale,
for looking at them side by side.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import tempfile
import time
from pathlib import Path

import numpy as np
from skimage.restoration import estimate_sigma

from semrecon.core import PAPER_JACOBIAN_PX_PER_NM, AffineCamera, CentralCamera
from semrecon.geometry import (
    PAPER_ROTATION_AXIS,
    default_t0_nm,
    linear_series_pose,
    rotation_series_pose,
)
from semrecon.sem import (
    LinearSeriesConfig,
    RotationSeriesConfig,
    SemSettings,
    render_view,
    simulate_linear_series,
    simulate_rotation_series,
)
from semrecon.sem.settings import NOISE_CALIBRATION
from semrecon.sem.specimens import get_specimen

POLLEN = Path(__file__).resolve().parents[2] / "shared" / "data" / "pollen-tilt"
#: Flat substrate patches (row, column) of the pollen images, 128 × 128 px, away from the
#: grain and from visible particles (checked by eye in pot_03).
POLLEN_PATCHES = [(1200, 1300), (1700, 1200), (300, 1300), (1800, 200)]


def time_frames(specimen, camera, poses, anchor_px=None, repeats: int = 1) -> list[float]:
    """Seconds per ``render_view`` call, one per pose (after one warm-up call)."""
    render_view(specimen, camera, poses[0], rng=0, roi=(0, 0, 16, 16))
    seconds = []
    for index, pose in enumerate(poses):
        for _ in range(repeats):
            start = time.perf_counter()
            render_view(specimen, camera, pose, anchor_px=anchor_px, rng=index)
            seconds.append(time.perf_counter() - start)
    return seconds


def compare_tracing(specimen, camera, poses) -> dict:
    """Seconds per frame with plain sphere tracing, and the clean images' difference from
    segment tracing's (same poses, same noise seeds)."""
    previous = os.environ.get("SEMRECON_SEGMENT_TRACING")
    seconds, largest, squares, pixels, noise = [], 0.0, 0.0, 0, []
    try:
        for index, pose in enumerate(poses):
            views = {}
            for flag in ("0", "1"):
                os.environ["SEMRECON_SEGMENT_TRACING"] = flag
                start = time.perf_counter()
                views[flag] = render_view(specimen, camera, pose, rng=index)
                if flag == "0":
                    seconds.append(time.perf_counter() - start)
            difference = views["1"].clean.astype(np.float64) - views["0"].clean
            largest = max(largest, float(np.abs(difference).max()))
            squares += float(np.sum(difference ** 2))
            pixels += difference.size
            noise.append(float(np.std(views["1"].image.astype(np.float64) - views["1"].clean)))
    finally:
        if previous is None:
            os.environ.pop("SEMRECON_SEGMENT_TRACING", None)
        else:
            os.environ["SEMRECON_SEGMENT_TRACING"] = previous
    return {"plain_median": float(np.median(seconds)), "plain_frames": len(seconds),
            "clean_max_abs_difference": largest,
            "clean_rms_difference": (squares / pixels) ** 0.5,
            "noise_sigma": float(np.median(noise))}


def rotation_poses(camera, count: int) -> list:
    angles = np.linspace(0.0, 360.0, count, endpoint=False) + 7.0
    return [rotation_series_pose(a, PAPER_ROTATION_AXIS, default_t0_nm(camera)) for a in angles]


def linear_poses(camera, path_um: float, count: int) -> list:
    """``count`` positions spread over a linear series' path of ``path_um`` (centred)."""
    positions = np.linspace(-0.5, 0.5, count) * path_um * 1e3
    return [linear_series_pose(x, [1, 0, 0], camera.pivot_distance_nm) for x in positions]


def pipeline_views() -> list[tuple[str, str, object, object, str]]:
    """The pipelines' 640×480 views: (name, specimen, camera, poses(camera, count), what)."""
    affine = AffineCamera(PAPER_JACOBIAN_PX_PER_NM, 640, 480)
    ding = CentralCamera.from_pivot_distance(26.2e6, 397.0, 640, 480)
    pillars = CentralCamera.from_pivot_distance(17.8e6, 198.4, 640, 480)
    return [
        ("cantilever_rotation_640x480", "cantilever", affine, rotation_poses,
         "affine, paper's J at 1000× (≈199 nm/px), views over 360° about the paper's axis"),
        ("nanotube_rotation_640x480", "nanotube", affine, rotation_poses,
         "affine, paper's J at 1000× (≈199 nm/px), views over 360° about the paper's axis"),
        ("multihole_cube_linear_640x480", "multihole_cube", ding,
         lambda camera, count: linear_poses(camera, 64.5, count),
         "central, L = 26.2 mm, 397 nm/px (Ding et al.), positions over the 64.5 µm path"),
        ("pillars_linear_640x480", "pillars", pillars,
         lambda camera, count: linear_poses(camera, 59.0, count),
         "central, L = 17.8 mm, 198.4 nm/px (bench_epi's pillar series), positions over "
         "the 59 µm path"),
    ]


def noise_of_pollen() -> dict:
    """σ / signal of flat substrate in the real SE2 images (if the data are present)."""
    if not POLLEN.is_dir():
        return {"available": False}
    from semrecon.sem.readers import read_sem_image

    ratios, sigmas, means = [], [], []
    for path in sorted(POLLEN.glob("pot_0[0-6].tif")):
        image = read_sem_image(path).image
        for row, col in POLLEN_PATCHES:
            patch = image[row:row + 128, col:col + 128].astype(np.float64)
            sigma = float(estimate_sigma(patch))
            sigmas.append(sigma)
            means.append(float(patch.mean()))
            ratios.append(sigma / float(patch.mean()))
    return {"available": True, "patches": len(ratios), "sigma": float(np.median(sigmas)),
            "grey_level": float(np.median(means)),
            "sigma_over_signal": float(np.median(ratios)),
            "dwell_us": 12.85, "beam_kv": 1.0, "detector": "Zeiss SE2, 8-bit"}


def noise_of_simulation(settings: SemSettings) -> dict:
    """σ / signal on a simulated flat, face-on substrate with the given settings."""
    specimen = get_specimen("plane")
    camera = AffineCamera.from_pixel_size(199.0, 160, 160)
    pose = rotation_series_pose(0.0, PAPER_ROTATION_AXIS, default_t0_nm(camera))
    view = render_view(specimen, camera, pose, settings=settings, rng=1)
    patch = view.image[16:144, 16:144].astype(np.float64)
    signal = float(patch.mean()) - settings.offset
    sigma = float(estimate_sigma(patch))
    return {"sigma": sigma, "grey_level": float(patch.mean()), "signal": signal,
            "sigma_over_signal": sigma / signal,
            "sigma_true": float((view.image - view.clean)[16:144, 16:144].std()),
            "dwell_us_equivalent": settings.frames / (7.0 * 640 * 480) * 1e6}


def comparison_figure(path: Path) -> None:
    """Simulated frames (noisy, default settings) beside real pollen crops, one PNG."""
    import imageio.v3 as iio

    panels, labels = [], []
    if POLLEN.is_dir():
        from semrecon.sem.readers import read_sem_image

        real = read_sem_image(POLLEN / "pot_03.tif").image
        # 640 × 480 crops: the grain's rim over the substrate, and bare substrate with debris
        for row, col, what in ((600, 600, "grain rim"), (60, 500, "substrate, debris")):
            panels.append(np.asarray(real[row:row + 480, col:col + 640], dtype=np.float32))
            labels.append(f"real pollen pot_03 ({what}), 55.8 nm/px")
    views = {name: (specimen, camera, poses) for name, specimen, camera, poses, _ in
             pipeline_views()}
    views["particles_linear_640x480"] = ("particles", *views["pillars_linear_640x480"][1:])
    for specimen_name, camera, poses in views.values():
        pose = poses(camera, 5)[1]
        view = render_view(get_specimen(specimen_name), camera, pose, rng=0)
        panels.append(view.image)
        labels.append(f"simulated {specimen_name}, {camera.pixel_size_nm:.0f} nm/px")
    columns = 2
    rows = -(-len(panels) // columns)
    sheet = np.ones((rows * 490, columns * 650), dtype=np.float32)
    for index, panel in enumerate(panels):
        r, c = divmod(index, columns)
        sheet[r * 490:r * 490 + 480, c * 650:c * 650 + 640] = np.clip(panel, 0, 1)
    iio.imwrite(path, (sheet * 255).round().astype(np.uint8))
    print(f"  figure: {path} (row-major: {'; '.join(labels)})")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", type=Path, help="also write the figures to this file")
    parser.add_argument("--views", type=int, default=360, help="frames of the rotation series")
    parser.add_argument("--count", type=int, default=130, help="frames of the linear series")
    parser.add_argument("--workers", type=int, default=2,
                        help="processes for the linear series (the rotation series uses one)")
    parser.add_argument("--quick", action="store_true",
                        help="fewer frames per timing (a smoke test, not the figures)")
    parser.add_argument("--frames-only", action="store_true",
                        help="only the per-frame timings (no series, no noise)")
    parser.add_argument("--figure", type=Path,
                        help="also write simulated frames beside real pollen crops (PNG)")
    parser.add_argument("--compare-plain", action="store_true",
                        help="also time the 640x480 views with plain sphere tracing and "
                             "compare the images")
    args = parser.parse_args(argv)
    os.environ.setdefault("SEMRECON_PROGRESS", "0")
    settings = SemSettings()
    results: dict = {"machine": {"cpus": os.cpu_count(), "python": platform.python_version()},
                     "settings": settings.to_dict(), "noise_calibration": NOISE_CALIBRATION}

    timings, views, plain = {}, {}, {}
    for name, specimen_name, camera, poses, described in pipeline_views():
        specimen = get_specimen(specimen_name)
        count = (2 if args.quick else 9) if "rotation" in name else (2 if args.quick else 5)
        timings[name] = time_frames(specimen, camera, poses(camera, count))
        views[name] = described
        if args.compare_plain and getattr(specimen, "segment_tracing", False):
            plain[name] = compare_tracing(specimen, camera, poses(camera, count))
    cantilever = get_specimen("cantilever")
    camera = AffineCamera(PAPER_JACOBIAN_PX_PER_NM, 300, 300)
    timings["cantilever_rotation_300x300"] = time_frames(
        cantilever, camera, rotation_poses(camera, 3 if args.quick else 9))
    views["cantilever_rotation_300x300"] = "affine, paper's J at 1000×, 300×300 crops"
    results["frame_seconds"] = {name: {"median": float(np.median(s)), "min": float(np.min(s)),
                                       "max": float(np.max(s)), "frames": len(s),
                                       "view": views[name]}
                                for name, s in timings.items()}
    print("virtual SEM benchmark (default SemSettings: "
          f"{settings.frames} frames averaged, dose {settings.dose} e/px/frame, "
          f"{settings.beam_kv} kV, blur σ {settings.blur_sigma_px} px, texture on)")
    for name, figures in results["frame_seconds"].items():
        print(f"  {name:34s} median {figures['median']:.3f} s/frame "
              f"(min {figures['min']:.3f}, max {figures['max']:.3f}, {figures['frames']} frames)"
              f"  [{figures['view']}]", flush=True)
        if name in plain:
            figures["plain_sphere_tracing"] = other = plain[name]
            print(f"    plain sphere tracing: median {other['plain_median']:.3f} s/frame; "
                  f"clean images differ by max {other['clean_max_abs_difference']:.4f}, RMS "
                  f"{other['clean_rms_difference']:.2e} (noise σ {other['noise_sigma']:.4f})",
                  flush=True)
    if args.figure:
        comparison_figure(args.figure)
    if args.frames_only:
        print("  target: ≤ 1 s per 640×480 frame")
        if args.json:
            args.json.write_text(json.dumps(results, indent=2) + "\n", encoding="utf-8")
        return 0

    with tempfile.TemporaryDirectory() as folder:
        config = RotationSeriesConfig(out=Path(folder) / "cantilever", specimen="cantilever",
                                      views=args.views, size=(300, 300), seed=0)
        start = time.perf_counter()
        dataset = simulate_rotation_series(config)
        series_seconds = time.perf_counter() - start
        size_mb = sum(p.stat().st_size for p in Path(dataset.root).rglob("*")
                      if p.is_file()) / 1e6
    results["rotation_series"] = {"specimen": "cantilever", "views": args.views,
                                  "size": [300, 300], "seconds": series_seconds,
                                  "seconds_per_frame": series_seconds / args.views,
                                  "dataset_mb": size_mb, "workers": 1}
    with tempfile.TemporaryDirectory() as folder:
        config = LinearSeriesConfig(out=Path(folder) / "cube", specimen="multihole_cube",
                                    count=args.count, size=(640, 480), seed=0,
                                    workers=args.workers)
        start = time.perf_counter()
        simulate_linear_series(config)
        linear_seconds = time.perf_counter() - start
    results["linear_series"] = {"specimen": "multihole_cube", "count": args.count,
                                "size": [640, 480], "seconds": linear_seconds,
                                "seconds_per_frame": linear_seconds / args.count,
                                "workers": args.workers}
    results["noise"] = {"pollen": noise_of_pollen(), "simulated": noise_of_simulation(settings)}

    series = results["rotation_series"]
    print(f"  rotation series, cantilever {series['views']} × 300×300, 1 process: "
          f"{series['seconds']:.1f} s ({series['seconds_per_frame']:.3f} s/frame, "
          f"{series['dataset_mb']:.0f} MB)")
    linear = results["linear_series"]
    print(f"  linear series, multihole cube {linear['count']} × 640×480, {linear['workers']} "
          f"workers: {linear['seconds']:.1f} s ({linear['seconds_per_frame']:.3f} s/frame)")
    pollen, simulated = results["noise"]["pollen"], results["noise"]["simulated"]
    if pollen["available"]:
        print(f"  noise, real pollen SE2 (flat substrate, {pollen['patches']} patches): "
              f"σ {pollen['sigma']:.4f} at grey {pollen['grey_level']:.3f}, "
              f"σ/signal {pollen['sigma_over_signal']:.3f} ({pollen['dwell_us']} µs/px)")
    print(f"  noise, simulated flat substrate: σ {simulated['sigma']:.4f} at grey "
          f"{simulated['grey_level']:.3f}, σ/signal {simulated['sigma_over_signal']:.3f} "
          f"({simulated['dwell_us_equivalent']:.1f} µs/px equivalent)")
    print("  targets: ≤ 1 s per 640×480 frame; 360-frame series ≤ 180 s")
    if args.json:
        args.json.write_text(json.dumps(results, indent=2) + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
