"""Circle registration of the real pollen tilt series: consistency, and a check of the drift.

Imports the seven Zeiss TIFFs (``../shared/data/pollen-tilt``), fits the grain's outline in
every frame (:func:`semrecon.preprocess.registration.fit_round_outline`) and prints (and
with ``--json FILE`` writes):

* per frame the centre, radius, outline residual (RMS) and coverage;
* **crop invariance**: the same fit on a ``--crop`` px box centred on the first fit, moved
  back to the full frame — how far the centre moves with what else the field holds;
* **denoising invariance**: the fit on the frame denoised by ``--denoise`` (default
  ``nlm_vst``, the fast one);
* **drift check along the tilt axis**: a tilt about the image's v axis moves no point of
  the specimen along v (but for foreshortening), so the grain's v step between neighbouring
  frames from phase correlation of the whole grain (``cv2.phaseCorrelate``, a soft disc of
  0.9 R as window) is an independent measure of the circle's v step. Across the axis (u)
  the correlation follows the surface, which moves against the centre by parallax
  (≈ R·sin ΔT near the top), so only v is compared.

Run under the CPU lock: ``flock /tmp/semrecon-cpu.lock python benchmarks/bench_register.py``.
"""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

import cv2
import numpy as np

from semrecon.preprocess.crop import anchor_centred_box
from semrecon.preprocess.denoise import denoise_image
from semrecon.preprocess.registration import fit_round_outline
from semrecon.sem.readers import import_sem_files

POLLEN = Path(__file__).resolve().parents[2] / "shared" / "data" / "pollen-tilt"


def grain_step_by_correlation(image_a, image_b, centre, radius) -> tuple[float, float]:
    """(du, dv) px from a to b: phase correlation of the grain within a soft 0.9 R disc."""
    rows, cols = np.mgrid[0:image_a.shape[0], 0:image_a.shape[1]]
    window = (np.hypot(cols - centre[0], rows - centre[1]) <= 0.9 * radius).astype(np.float32)
    window = cv2.GaussianBlur(window, (0, 0), 20)
    a = (image_a - image_a.mean()) * window
    b = (image_b - image_b.mean()) * window
    (du, dv), _ = cv2.phaseCorrelate(a.astype(np.float64), b.astype(np.float64))
    return float(du), float(dv)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=POLLEN, help="the pollen-tilt folder")
    parser.add_argument("--crop", type=int, default=1200, help="crop box edge (px)")
    parser.add_argument("--denoise", default="nlm_vst", help="denoising method to compare")
    parser.add_argument("--json", help="also write the figures to this file")
    args = parser.parse_args()
    files = sorted(args.data.glob("*.tif"))
    if not files:
        raise SystemExit(f"no TIFFs in '{args.data}'; pass --data.")
    with tempfile.TemporaryDirectory() as folder:
        dataset = import_sem_files(files, Path(folder) / "pollen")
        images = [np.asarray(dataset.load_image(i), dtype=np.float32)
                  for i in range(len(dataset))]
    fits = [fit_round_outline(image, frame=i) for i, image in enumerate(images)]
    rows = []
    for index, (image, fit) in enumerate(zip(images, fits, strict=True)):
        u0, v0, _, _ = anchor_centred_box(fit.centre_uv, (args.crop, args.crop),
                                          (image.shape[1], image.shape[0]), frame=index)
        cropped = fit_round_outline(image[v0:v0 + args.crop, u0:u0 + args.crop], frame=index)
        denoised = fit_round_outline(denoise_image(image, method=args.denoise, frame=index),
                                     frame=index)
        rows.append({
            "frame": index, "tilt_deg": dataset.frames[index].tilt_deg,
            "centre_uv": list(fit.centre_uv), "radius_px": fit.radius_px,
            "rms_px": fit.rms_px, "coverage": fit.coverage,
            "crop_shift_px": float(np.hypot(cropped.centre_uv[0] + u0 - fit.centre_uv[0],
                                            cropped.centre_uv[1] + v0 - fit.centre_uv[1])),
            "denoised_shift_px": float(np.hypot(denoised.centre_uv[0] - fit.centre_uv[0],
                                                denoised.centre_uv[1] - fit.centre_uv[1])),
        })
    steps = []
    for index in range(len(images) - 1):
        du, dv = grain_step_by_correlation(images[index], images[index + 1],
                                           fits[index].centre_uv, fits[index].radius_px)
        circle = np.subtract(fits[index + 1].centre_uv, fits[index].centre_uv)
        steps.append({"frames": [index, index + 1], "circle_du_px": float(circle[0]),
                      "circle_dv_px": float(circle[1]), "correlation_du_px": du,
                      "correlation_dv_px": dv, "dv_difference_px": float(dv - circle[1])})
    print("frame  tilt°   centre u   centre v   radius  rms px  coverage  crop Δ px  "
          f"{args.denoise} Δ px")
    for row in rows:
        print(f"{row['frame']:5d}  {row['tilt_deg']:5g}  {row['centre_uv'][0]:9.2f}  "
              f"{row['centre_uv'][1]:9.2f}  {row['radius_px']:7.1f}  {row['rms_px']:6.2f}  "
              f"{row['coverage']:8.2f}  {row['crop_shift_px']:9.3f}  "
              f"{row['denoised_shift_px']:8.3f}")
    print("step   circle du   circle dv   correlation du   correlation dv   dv difference")
    for step in steps:
        print(f"{step['frames'][0]}→{step['frames'][1]}   {step['circle_du_px']:9.2f}   "
              f"{step['circle_dv_px']:9.2f}   {step['correlation_du_px']:14.2f}   "
              f"{step['correlation_dv_px']:14.2f}   {step['dv_difference_px']:13.2f}")
    worst = max(abs(s["dv_difference_px"]) for s in steps)
    print(f"crop Δ ≤ {max(r['crop_shift_px'] for r in rows):.3f} px, {args.denoise} Δ ≤ "
          f"{max(r['denoised_shift_px'] for r in rows):.3f} px, v steps agree to "
          f"{worst:.2f} px")
    if args.json:
        Path(args.json).write_text(json.dumps({"frames": rows, "steps": steps}, indent=2)
                                   + "\n", encoding="utf-8")


if __name__ == "__main__":
    main()
