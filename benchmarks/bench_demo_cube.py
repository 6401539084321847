"""Spread of the quick demo's cube check over acquisition seeds.

``semrecon demo --quick`` acquires the micro-cube at half Ding's resolution (56 views, 1 µm
steps, 320×240 px at 794 nm/px, 20 frames averaged, default noise, texture and control
errors) and measures Ding's nine edges on its EPI depth. There the cube's 47 µm height is
below the per-pixel depth noise, so its vertical edges are a draw of that noise. This script
repeats the demo's cube stages for several seeds and prints, per seed, the signed mean error
of the lateral and the vertical edges, the fitted ground plane's tilt and the depth RMSE
against the truth, then their mean and standard deviation.

    flock /tmp/semrecon-cpu.lock python benchmarks/bench_demo_cube.py --seeds 0 1 2 3 4
    SEMRECON_SEGMENT_TRACING=0 python benchmarks/bench_demo_cube.py ...   # plain sphere tracing

Each seed takes about 35 s on the 2-core machine (the acquisition; the EPI and the check
take about a second). Acquisitions are kept under ``--work`` and reused.
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

import numpy as np

from semrecon.acquire import AcquireConfig, acquire
from semrecon.core.images import read_image
from semrecon.demo.config import PRESETS
from semrecon.epi import EpiConfig, load_linear_series, reconstruct_linear_series, write_run
from semrecon.metrics.measure import measure_cube

CUBE_EDGE_NM = 47000.0


def run_seed(work: Path, seed: int) -> dict:
    """The quick demo's cube stages for one seed: acquire (cached), EPI, cube check."""
    quick = PRESETS["quick"]
    tracing = "plain" if os.environ.get("SEMRECON_SEGMENT_TRACING", "1") == "0" else "segment"
    root = work / f"{tracing}_seed{seed}"
    start = time.perf_counter()
    if not (root / "acquisition" / "dataset.json").exists():
        acquire(AcquireConfig(out=root / "acquisition", series="linear",
                              count=quick["linear_count"], size=quick["linear_size"],
                              pixel_size_nm=quick["linear_pixel_size_nm"],
                              step_um=quick["linear_step_um"], frames=quick["linear_frames"],
                              seed=seed))
    acquired_s = time.perf_counter() - start
    series = load_linear_series(root / "acquisition")
    result = reconstruct_linear_series(series, EpiConfig(method="trace_fit"))
    write_run(result, root / "epi", overwrite=True)
    cube = measure_cube(np.load(root / "epi" / "depth_nm.npy"), series.camera,
                        pose=series.reference_pose, true_edge_nm=CUBE_EDGE_NM,
                        image=read_image(root / "epi" / "reference.png"))
    groups = cube.errors["groups"]
    metrics = json.loads((root / "epi" / "metrics.json").read_text())
    return {"seed": seed, "tracing": tracing, "acquisition_s": acquired_s,
            "lateral_signed_pct": groups["lateral"]["mean_signed_pct"],
            "vertical_signed_pct": groups["vertical"]["mean_signed_pct"],
            "all_mean_pct": groups["all"]["mean_pct"],
            "ground_tilt_deg": cube.details["ground_tilt_deg"],
            "depth_rmse_um": metrics["truth"]["depth_rmse_nm"] / 1000.0,
            "predicted_depth_sigma_um": metrics["predicted_depth_sigma_nm"] / 1000.0}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    parser.add_argument("--work", type=Path, default=None,
                        help="folder for the acquisitions (default: a temporary one)")
    parser.add_argument("--json", type=Path, default=None, help="also write the rows here")
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as scratch:
        work = args.work or Path(scratch)
        rows = []
        print(f"{'seed':>4} {'tracing':>8} {'lateral %':>10} {'vertical %':>11} "
              f"{'all mean %':>11} {'tilt °':>7} {'RMSE µm':>8} {'σ µm':>6}")
        for seed in args.seeds:
            row = run_seed(work, seed)
            rows.append(row)
            print(f"{seed:>4} {row['tracing']:>8} {row['lateral_signed_pct']:>+10.2f} "
                  f"{row['vertical_signed_pct']:>+11.2f} {row['all_mean_pct']:>11.2f} "
                  f"{row['ground_tilt_deg']:>7.1f} {row['depth_rmse_um']:>8.1f} "
                  f"{row['predicted_depth_sigma_um']:>6.1f}", flush=True)
    for key in ("lateral_signed_pct", "vertical_signed_pct", "all_mean_pct"):
        values = np.array([row[key] for row in rows])
        spread = values.std(ddof=1) if len(values) > 1 else float("nan")
        print(f"{key}: mean {values.mean():+.2f}, standard deviation {spread:.2f} "
              f"over {len(values)} seeds")
    if args.json is not None:
        args.json.write_text(json.dumps(rows, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
