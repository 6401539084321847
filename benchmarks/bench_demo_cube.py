"""Spread of the quick demo's cube check over acquisition seeds.

``semrecon demo --quick`` acquires the micro-cube at half Ding's resolution (56 views, 1 µm
steps, 320×240 px at 794 nm/px, 20 frames averaged, default noise, texture and control
errors) and measures Ding's nine edges on its EPI depth. There the cube's 47 µm height is
below the per-pixel depth noise, so its vertical edges are a draw of that noise. This script
repeats the demo's own cube stages (``semrecon.demo.stages``) for several seeds and prints,
per seed, the signed mean error of the lateral and the vertical edges, the fitted ground
plane's tilt and the depth RMSE against the truth, then their mean and standard deviation.

    flock /tmp/semrecon-cpu.lock python benchmarks/bench_demo_cube.py --seeds 0 1 2 3 4
    SEMRECON_SEGMENT_TRACING=0 python benchmarks/bench_demo_cube.py ...   # plain sphere tracing

Each seed takes about 35 s on the 2-core machine (the acquisition; the EPI and the check
take about a second). Acquisitions are kept under ``--work`` and reused.
"""

from __future__ import annotations

import argparse
import json
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np

from semrecon.demo.config import DemoConfig
from semrecon.demo.stages import CUBE_ACQUIRED, CUBE_CHECK_FILE, CUBE_EPI, STAGES
from semrecon.sem.scene import segment_tracing_enabled


def run_seed(work: Path, seed: int) -> dict:
    """The quick demo's own cube stages for one seed: acquire (kept), EPI and cube check."""
    tracing = "segment" if segment_tracing_enabled() else "plain"
    root = work / f"{tracing}_seed{seed}"
    config = DemoConfig(preset="quick", out=root, seed=seed).resolved()
    stages = {stage.folder: stage for stage in STAGES}
    start = time.perf_counter()
    if not (root / CUBE_ACQUIRED / stages[CUBE_ACQUIRED].done_file).exists():
        stages[CUBE_ACQUIRED].run(config, root)
    acquired_s = time.perf_counter() - start
    shutil.rmtree(root / CUBE_EPI, ignore_errors=True)  # the stage renames its folder in
    stages[CUBE_EPI].run(config, root)
    check = json.loads((root / CUBE_EPI / CUBE_CHECK_FILE).read_text())
    if "failed" in check:
        raise SystemExit(f"bench_demo_cube: seed {seed}: the cube check failed: "
                         f"{check['failed']}")
    groups = check["errors"]["groups"]
    metrics = json.loads((root / CUBE_EPI / "metrics.json").read_text())
    return {"seed": seed, "tracing": tracing, "acquisition_s": acquired_s,
            "lateral_signed_pct": groups["lateral"]["mean_signed_pct"],
            "vertical_signed_pct": groups["vertical"]["mean_signed_pct"],
            "all_mean_pct": groups["all"]["mean_pct"],
            "ground_tilt_deg": check["details"]["ground_tilt_deg"],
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
