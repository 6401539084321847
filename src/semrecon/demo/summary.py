"""The demo's results, read back from the files its stages wrote, beside the papers' numbers.

Everything here is read from the stage folders (never kept in memory from the run), so a
resumed demo summarises exactly what a straight one would.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

from semrecon.core.dataset import read_dataset
from semrecon.core.errors import SemreconError
from semrecon.demo.stages import (
    CANTILEVER_ACQUIRED,
    CANTILEVER_FIELD,
    CUBE_CHECK_FILE,
    CUBE_EPI,
)
from semrecon.report.papers import PAPER_FIGURES

__all__ = ["collect_results", "format_duration", "summary_lines"]


def _json(path: Path) -> dict:
    try:
        payload = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {}
    return payload if isinstance(payload, dict) else {}


def _cantilever(root: Path) -> dict[str, Any]:
    results: dict[str, Any] = {}
    try:
        dataset = read_dataset(root / CANTILEVER_ACQUIRED, check_files=False)
    except SemreconError:
        return results
    acquisition = dataset.metadata.get("acquisition") or {}
    pixel_um = dataset.camera.pixel_size_nm / 1000.0
    results["views"] = len(dataset)
    results["pixel_size_nm"] = dataset.camera.pixel_size_nm
    if "mean_coarse_error_px" in acquisition:
        # NanoNeRF Fig. 7a: the anchor's distance from its target after each rotation step
        # (before fine positioning), as the SEM sees it, in µm on the specimen.
        results["mean_tracking_error_um"] = acquisition["mean_coarse_error_px"] * pixel_um
        results["max_tracking_error_um"] = acquisition["max_coarse_error_px"] * pixel_um
        results["mean_fine_steps"] = acquisition.get("mean_fine_steps")
        results["control"] = acquisition.get("control")
    calibration = acquisition.get("calibration_vs_truth") or {}
    if calibration and (acquisition.get("calibration") or {}).get("method") == "measured":
        results["calibration_jacobian_error_pct"] = 100.0 * calibration["jacobian_rel_error"]
        results["calibration_axis_error_deg"] = calibration["axis_error_deg"]
        results["calibration_x0_error_um"] = calibration["anchor0_error_nm"] / 1000.0
    metrics = _json(root / CANTILEVER_FIELD / "eval" / "metrics.json")
    for key in ("psnr", "ssim", "mse", "views_scored", "iterations", "train_seconds"):
        if metrics.get(key) is not None:
            results[key] = metrics[key]
    truth = metrics.get("truth") or {}
    for key in ("psnr", "ssim"):
        if truth.get(key) is not None:
            results[f"truth_{key}"] = truth[key]
    geometry = metrics.get("geometry") or {}
    for key in ("chamfer_um", "fscore", "tau_um"):
        if geometry.get(key) is not None:
            results[f"mesh_{key}"] = geometry[key]
    return results


def _cube(root: Path) -> dict[str, Any]:
    results: dict[str, Any] = {}
    metrics = _json(root / CUBE_EPI / "metrics.json")
    if metrics:
        results["method"] = metrics.get("method")
        results["views"] = metrics.get("views")
        results["valid_fraction"] = metrics.get("valid_fraction")
        truth = metrics.get("truth") or {}
        if truth.get("depth_rmse_nm") is not None:
            results["depth_rmse_um"] = truth["depth_rmse_nm"] / 1000.0
            results["depth_mae_um"] = truth["depth_mae_nm"] / 1000.0
        if metrics.get("predicted_depth_sigma_nm") is not None:
            results["predicted_depth_sigma_um"] = metrics["predicted_depth_sigma_nm"] / 1000.0
    check = _json(root / CUBE_EPI / CUBE_CHECK_FILE)
    if check.get("failed"):
        results["cube_check_failed"] = check["failed"]
    overall = ((check.get("errors") or {}).get("groups") or {}).get("all") or {}
    if overall:
        results["true_edge_um"] = check.get("true_edge_um")
        results["mean_edge_um"] = overall["mean_length_nm"] / 1000.0
        results["edge_error_mean_pct"] = overall["mean_pct"]
        results["edge_error_min_pct"] = overall["min_pct"]
        results["edge_error_max_pct"] = overall["max_pct"]
        groups = check["errors"]["groups"]
        for group in ("lateral", "vertical"):
            if group in groups:
                results[f"{group}_edge_error_signed_pct"] = groups[group]["mean_signed_pct"]
    return results


def collect_results(root: str | Path) -> dict[str, dict[str, Any]]:
    """Headline figures of a demo folder: ``{"cantilever": {...}, "cube": {...}}``.

    Figures whose files are missing are left out.
    """
    root = Path(root)
    return {"cantilever": _cantilever(root), "cube": _cube(root)}


def format_duration(seconds: float) -> str:
    """``"9 min 05 s"`` or ``"42 s"``."""
    seconds = round(seconds)
    return f"{seconds // 60} min {seconds % 60:02d} s" if seconds >= 60 else f"{seconds} s"


def _paper(quantity: str, experiment_word: str) -> str:
    for figure in PAPER_FIGURES:
        if figure.quantity == quantity and experiment_word in figure.experiment:
            return figure.text
    return "—"


def _number(value: Any, digits: int = 3) -> str:
    """Three significant digits (four below 100), scientific notation for tiny values."""
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "—"
    if isinstance(value, int):
        return str(value)
    if value != 0 and abs(value) < 1e-2:
        return f"{value:.{digits - 1}e}"
    return f"{value:.{digits}g}" if abs(value) >= 100 else f"{value:.{digits + 1}g}"


def summary_lines(results: dict[str, dict[str, Any]]) -> list[str]:
    """The end-of-demo table: our figures beside the papers' (their data are real SEM
    images, ours simulated with exact truth)."""
    cantilever, cube = results.get("cantilever", {}), results.get("cube", {})
    rows: list[tuple[str, str, str] | str] = []  # a str is a heading or a note

    def row(label: str, value: str, paper: str = "—") -> None:
        rows.append((label, value, paper))

    rows.append("the cantilever: in-situ rotation → grid radiance field  [this demo | NanoNeRF]")
    row("held-out views: PSNR (dB)", _number(cantilever.get("psnr")),
        _paper("PSNR (dB)", "cantilever"))
    row("held-out views: SSIM", _number(cantilever.get("ssim")), _paper("SSIM", "cantilever"))
    row("held-out views: MSE", _number(cantilever.get("mse")), _paper("MSE", "cantilever"))
    if "truth_psnr" in cantilever:
        row("vs the noise-free truth: PSNR (dB) / SSIM",
            f"{_number(cantilever['truth_psnr'])} / {_number(cantilever.get('truth_ssim'))}")
    if "mesh_chamfer_um" in cantilever:
        row(f"mesh vs true surface: Chamfer (µm) / F@{cantilever.get('mesh_tau_um', 1):g} µm",
            f"{_number(cantilever['mesh_chamfer_um'])} / "
            f"{_number(cantilever.get('mesh_fscore'))}")
    row("in-situ control: mean anchor error after a turn (µm)",
        _number(cantilever.get("mean_tracking_error_um")),
        _paper("mean tracking error (µm)", "in-situ") + " (PID)")
    if "calibration_jacobian_error_pct" in cantilever:
        row("calibration vs truth: J (%) / axis (°) / X0 (µm)",
            " / ".join(_number(cantilever[k], 2) for k in (
                "calibration_jacobian_error_pct", "calibration_axis_error_deg",
                "calibration_x0_error_um")))
    rows.append(f"the micro-cube: linear path → EPI depth ({cube.get('method', '?')})  "
                "[this demo | Ding et al.]")
    if cube.get("cube_check_failed"):
        rows.append(f"cube check failed: {cube['cube_check_failed']}")
    else:
        row(f"mean edge length (µm; true {_number(cube.get('true_edge_um'))})",
            _number(cube.get("mean_edge_um")), _paper("mean side length (µm)", "cube"))
        row("edge error mean / min / max (%)",
            " / ".join(_number(cube.get(k), 2) for k in (
                "edge_error_mean_pct", "edge_error_min_pct", "edge_error_max_pct")),
            " / ".join(_paper(q, "cube") for q in ("mean error (%)", "min error (%)",
                                                   "max error (%)")))
        if "vertical_edge_error_signed_pct" in cube:
            # The vertical edges are the cube's height, read from depth alone: below the
            # per-pixel depth noise they are a draw of it (docs/walkthrough.md).
            row("signed error: lateral / vertical edges (%)",
                " / ".join(_number(cube.get(f"{g}_edge_error_signed_pct"), 2)
                           for g in ("lateral", "vertical")))
    if "depth_rmse_um" in cube:
        row("depth vs truth: RMSE / MAE (µm)",
            f"{_number(cube['depth_rmse_um'])} / {_number(cube.get('depth_mae_um'))}")
    if "predicted_depth_sigma_um" in cube:
        row("depth noise per pixel, predicted σ (µm)",
            _number(cube["predicted_depth_sigma_um"]))
    table = [r for r in rows if isinstance(r, tuple)]
    width = max(len(r[0]) for r in table)
    value_width = max(len(r[1]) for r in table)
    lines = []
    for entry in rows:
        if isinstance(entry, str):
            lines.append(f"  {entry}" if entry.startswith("the ") else f"    {entry}")
        else:
            label, value, paper = entry
            lines.append(f"    {label:<{width}}  {value:>{value_width}}  {paper}".rstrip())
    return lines
