"""Anchor location on a series the virtual nanorobot acquired, against the simulator's truth.

``semrecon preprocess`` runs on the acquired dataset (never modified) once per way of
locating the anchor, each into a temporary folder, and every frame's ``anchor_px`` is
compared with where the true anchor projects (``extra.truth.anchor_px``, which the
acquisition records). Unlike ``bench_preprocess.py``'s series, the poses and the camera here
are what the robot knows: its feedback and its calibration (J, the rotation axis f, X0),
with their errors. The ways:

* ``corner``: the demo's chain (a template tracked from frame 0, corner refinement);
* ``model euclidean`` / ``model translation``: ``--locate model`` with each motion.

Make the input with ``semrecon demo`` (its ``cantilever/1-acquisition``) or ``semrecon
acquire --specimen cantilever --series rotation``; run under the CPU lock::

    flock /tmp/semrecon-cpu.lock python benchmarks/bench_locate_acquired.py DIR [--json FILE]
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np

from semrecon.core import read_dataset
from semrecon.preprocess.pipeline import PreprocessConfig, preprocess_dataset
from semrecon.tracking import TrackingConfig

WAYS = {
    "corner": (PreprocessConfig(locate="template", segment="none"),
               TrackingConfig(refine="corner")),
    "model euclidean": (PreprocessConfig(locate="model", model_motion="euclidean",
                                         segment="none"), None),
    "model translation": (PreprocessConfig(locate="model", model_motion="translation",
                                           segment="none"), None),
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("dataset", type=Path, help="an acquired rotation dataset")
    parser.add_argument("--json", type=Path, help="also write the figures to this file")
    args = parser.parse_args()
    source = read_dataset(args.dataset)
    try:
        truth = np.array([f.extra["truth"]["anchor_px"] for f in source.frames])
    except (KeyError, TypeError):
        raise SystemExit(f"{args.dataset}: the frames record no extra.truth.anchor_px; this "
                         "needs a series the virtual nanorobot acquired.") from None
    calibration = source.metadata.get("acquisition", {}).get("calibration_vs_truth")
    report = {"dataset": str(args.dataset), "frames": len(source),
              "camera": source.camera.__class__.__name__,
              "size_px": [source.camera.width, source.camera.height],
              "calibration": calibration, "ways": {}}
    with tempfile.TemporaryDirectory() as scratch:
        for name, (config, tracking) in WAYS.items():
            start = time.perf_counter()
            out = Path(scratch) / name.replace(" ", "_")
            preprocess_dataset(source, out, config, tracking=tracking)
            found = np.array([f.anchor_px for f in read_dataset(out).frames])
            error = np.linalg.norm(found - truth, axis=1)
            report["ways"][name] = {"rms_px": float(np.sqrt(np.mean(error ** 2))),
                                    "max_px": float(error.max()),
                                    "worst_frame": int(np.argmax(error)),
                                    "seconds": time.perf_counter() - start}
    text = json.dumps(report, indent=2)
    print(text)
    if args.json:
        args.json.write_text(text + "\n")


if __name__ == "__main__":
    main()
